//! `ugv-gateway --check-config`: the shipped config is valid, and a bad one is rejected with
//! the field, the value and the allowed range.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::process::Command;

use common::*;

fn check(text: &str, env_token: Option<&str>) -> (bool, String) {
    let dir = temp_dir("check");
    let file = dir.join("gateway.toml");
    std::fs::write(&file, text).unwrap();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_ugv-gateway"));
    cmd.arg("--check-config").arg(&file).env_remove("UGV_API_TOKEN");
    if let Some(t) = env_token {
        cmd.env("UGV_API_TOKEN", t);
    }
    let out = cmd.output().unwrap();
    (
        out.status.success(),
        format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr)),
    )
}

#[test]
fn every_gateway_config_in_configs_is_valid() {
    let mut n = 0;
    let shipped = std::fs::read_dir(workspace().join("configs")).unwrap();
    let paper = std::fs::read_dir(workspace().join("configs/paper/gateway")).unwrap();
    for entry in shipped.chain(paper) {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let (ok, out) = check(&std::fs::read_to_string(&path).unwrap(), None);
            assert!(ok, "{}: {out}", path.display());
            assert!(out.contains(": ok"));
            n += 1;
        }
    }
    assert!(n >= 1);
}

#[test]
fn bad_configs_name_field_value_and_range() {
    let cases = [
        (
            ("rate_hz = 500", "rate_hz = 0"),
            "control.rate_hz = 0 is out of range: must be in [10, 5000]",
        ),
        (("rate_hz = 500", "rate_hz = nan"), "control.rate_hz = NaN"),
        (
            ("velocity_bandwidth_radps = 20.0", "velocity_bandwidth_radps = -20.0"),
            "control.tuning.velocity_bandwidth_radps = -20",
        ),
        (
            (
                "[control.tuning]",
                "[control.gains]\nk1 = 1.0\nk2 = 1.0\nk3 = 1.0\nk4 = 1.0\nk5 = 1.0\nrho1 = 1.0\n\
                 rho2 = 1.0\nsigma1 = 1.0\nsigma2 = 1.0\ngamma1 = 1.0\ngamma2 = 1.0\n\
                 [control.tuning]",
            ),
            "control.gains = set is out of range: must be either [control.gains] or [control.tuning]",
        ),
        (("inertia_kg_m2 = 0.6", "inertia_kg_m2 = 0.6\n[vehicle.x]"), "unknown field `x`"),
        (("mass_kg = 15.0", "mass_kg = 0.0"), "vehicle.mass_kg = 0"),
        (("state_timeout_s = 0.1", "state_timeout_s = 100.0"), "limits.state_timeout_s = 100"),
        (
            ("deadline_s = 0.5", "deadline_s = 0.0"),
            "limits.teleop.deadline_s = 0 is out of range: must be in (0, 60]",
        ),
        (
            ("max_angular_rate_radps = 1.5", "max_angular_rate_radps = 3.5"),
            "limits.teleop.max_angular_rate_radps = 3.5 is out of range: must be in (0, 3]",
        ),
        (
            ("max_yaw_rate_radps = 3.0", "max_yaw_rate_radps = 0.0"),
            "limits.envelope.max_yaw_rate_radps = 0 is out of range: must be in [0.001, 100]",
        ),
        (
            ("max_position_error_m = 1.0", "max_position_error_m = inf"),
            "limits.tracking.max_position_error_m = inf is out of range: must be in [0.001, 1000]",
        ),
        (
            ("bind = \"127.0.0.1:8080\"", "bind = \"0.0.0.0:8080\""),
            "http.bind = 0.0.0.0:8080 is out of range: must be a loopback address",
        ),
        (
            ("max_wheel_torque_nm = 15.0", "max_wheel_torque_nm = 15.0\nmax_power_w = 5"),
            "unknown field `max_power_w`",
        ),
        (("law = \"improved-ii\"", "law = \"pid\""), "unknown variant `pid`"),
        (("kind = \"sim\"", "kind = \"can\""), "unknown variant `can`"),
        (("robot_id = \"rover1\"", "robot_id = \"rover 1\""), "robot_id"),
        (("# step_time_s = 10.0", "step_time_s = 10.0"), "backend.step_time_s"),
        (
            ("# realtime_priority = 50", "realtime_priority = 0"),
            "control.realtime_priority = 0 is out of range: must be in [1, 99]",
        ),
        (
            ("namespace = \"/rover1\"", "namespace = \"rover1\""),
            "ros2.namespace = \"rover1\" is out of range: must be '/' or '/'-separated names",
        ),
        (("odom = \"odom\"", "odom = \"odom-2\""), "ros2.topics.odom = \"odom-2\""),
        (("node_name = \"ugv_gateway\"", "node_name = \"a/b\""), "ros2.node_name = \"a/b\""),
        (("domain_id = 0", "domain_id = 300"), "ros2.domain_id = 300 is out of range"),
    ];
    for ((from, to), needle) in cases {
        let (ok, out) = check(&config_text(&[(from, to)]), None);
        assert!(!ok, "{to:?} accepted");
        assert!(out.contains(needle), "{to:?}: expected {needle:?} in\n{out}");
        // Each range message says it once: field = value, then the range.
        assert!(out.matches("is out of range").count() <= 1, "{to:?}: garbled: {out}");
        assert!(!out.contains(" =  "), "{to:?}: a message without its value: {out}");
    }
    // With a token, the Zenoh command keys may not stay open to anyone.
    let (ok, out) = check(&config_text(&[]), Some("a-long-enough-secret-token"));
    assert!(!ok && out.contains("zenoh.allow_unauthenticated_commands = false"), "{out}");
    let open = config_text(&[(
        "telemetry_rate_hz = 50.0",
        "telemetry_rate_hz = 50.0\nallow_unauthenticated_commands = true",
    )]);
    let (ok, out) = check(&open, Some("a-long-enough-secret-token"));
    assert!(ok, "{out}");
    let (ok, out) = check(&config_text(&[]), Some("short"));
    assert!(!ok && out.contains("http.token"), "a short UGV_API_TOKEN is rejected: {out}");
    let (ok, _) = check(&open, Some("a-long-enough-secret-token"));
    assert!(ok);
    // Operator failsafes: a timeout in range, and RTL only where a ground station drives.
    for (section, needle) in [
        ("timeout_s = 0.1\naction = \"hold\"", "operator_failsafe.timeout_s = 0.1 is out of range"),
        ("timeout_s = 3.0\naction = \"rtl\"", "operator_failsafe.action = rtl is out of range"),
        ("timeout_s = 3.0\naction = \"land\"", "unknown variant `land`"),
    ] {
        let (ok, out) = check(&(config_text(&[]) + "\n[operator_failsafe]\n" + section), None);
        assert!(!ok && out.contains(needle), "{section:?}: expected {needle:?} in\n{out}");
    }
    let good = config_text(&[]) + "\n[operator_failsafe]\ntimeout_s = 3.0\naction = \"continue\"";
    let (ok, out) = check(&good, None);
    assert!(ok, "{out}");
}

/// The check samples the loops at the state rate: a combination whose discrete loop is
/// unstable is refused, naming the loop, its gains and the vehicle; an implausible vehicle
/// is valid but warned about.
#[test]
fn an_unstable_vehicle_gains_and_rate_combination_is_refused() {
    // Sontag's formula on a 10 g·m²-light rover, sampled at the 500 Hz tick (the simulator
    // reports at 1 kHz): its yaw-rate gain b² is 3.9·10⁴ s⁻¹.
    let light = config_text(&[
        ("law = \"improved-ii\"", "law = \"sontag\""),
        ("inertia_kg_m2 = 0.6", "inertia_kg_m2 = 0.01"),
    ]);
    let (ok, out) = check(&light, None);
    assert!(!ok, "accepted: {out}");
    for needle in [
        "control.gains = yaw-rate loop (Sontag: b², gamma2)",
        "vehicle.inertia_kg_m2 = 0.01",
        "500 Hz",
        "radius < 1",
    ] {
        assert!(out.contains(needle), "{needle:?} not in {out}");
    }
    // The paper's fitted gains on the shipped rover at a 100 Hz state rate ring (radius 1).
    let text = config_text(&[("# state_rate_hz = 100", "state_rate_hz = 100")]);
    let tuning = text.split("[control.tuning]").nth(1).unwrap().split("\n\n").next().unwrap();
    let fitted = "\nk1 = 10.0\nk2 = 10.0\nk3 = 10.0\nk4 = 30.0\nk5 = 30.0\nrho1 = 15.0\nrho2 = 15.0\n\
                  sigma1 = 10.0\nsigma2 = 10.0\ngamma1 = 10.0\ngamma2 = 10.0";
    let on_rover =
        text.replace(&format!("[control.tuning]{tuning}"), &format!("[control.gains]{fitted}"));
    let (ok, out) = check(&on_rover, None);
    assert!(
        !ok && out.contains("yaw-rate loop (k5, sigma2·rho2)") && out.contains("100 Hz"),
        "{out}"
    );
    // The same tuning at 100 Hz passes.
    let (ok, out) = check(&config_text(&[("# state_rate_hz = 100", "state_rate_hz = 100")]), None);
    assert!(ok, "{out}");
    // The paper's plant passes, with its two warnings.
    let paper =
        std::fs::read_to_string(workspace().join("configs/paper/gateway/sim.toml")).unwrap();
    let (ok, out) = check(&paper, None);
    assert!(ok && out.contains("warning: vehicle.inertia_kg_m2 = 15 is 16×"), "{out}");
    assert!(out.contains("warning: limits.max_wheel_torque_nm = 100"), "{out}");
}

/// Every range check in `Config::validate`, one value outside it each, in the shipped config
/// that has the field: the message is `field = value is out of range: must be …`, once.
#[test]
fn every_range_message_reads_field_value_then_range() {
    use toml::Value::{Float, Integer};
    let cases: &[(&str, &str, toml::Value)] = &[
        ("sim", "http.body_limit_bytes", Integer(10)),
        ("sim", "http.max_connections", Integer(0)),
        ("sim", "http.reserved_connections", Integer(0)),
        ("sim", "http.header_timeout_s", Float(0.0)),
        ("sim", "http.body_timeout_s", Float(1e9)),
        ("sim", "control.rate_hz", Float(1e9)),
        ("sim", "control.realtime_priority", Integer(0)),
        ("paper/gateway/sim", "control.gains.k1", Float(-1.0)),
        ("sim", "control.tuning.kinematic_bandwidth_radps", Float(-1.0)),
        ("sim", "control.estimate_bound_nm", toml::Value::Array(vec![Float(0.0), Float(1.0)])),
        ("sim", "control.state_rate_hz", Float(0.0)),
        ("sim", "vehicle.mass_kg", Float(-1.0)),
        ("sim", "limits.max_wheel_torque_nm", Float(1e9)),
        ("sim", "limits.max_torque_slew_nm_per_s", Float(0.0)),
        ("sim", "limits.state_timeout_s", Float(1e9)),
        ("sim", "limits.max_start_offset_m", Float(-1.0)),
        ("sim", "limits.envelope.max_speed_mps", Float(1e9)),
        ("sim", "limits.envelope.max_yaw_rate_radps", Float(1e9)),
        ("sim", "limits.envelope.max_accel_mps2", Float(1e9)),
        ("sim", "limits.envelope.grace_s", Float(1e9)),
        ("sim", "limits.teleop.max_speed_mps", Float(1e9)),
        ("sim", "limits.teleop.max_accel_mps2", Float(0.0)),
        ("sim", "limits.teleop.max_angular_rate_radps", Float(1e9)),
        ("sim", "limits.teleop.max_angular_accel_radps2", Float(-1.0)),
        ("sim", "limits.teleop.deadline_s", Float(0.0)),
        ("sim", "limits.tracking.max_position_error_m", Float(1e9)),
        ("sim", "limits.tracking.max_heading_error_rad", Float(1e9)),
        ("sim", "limits.tracking.grace_s", Float(1e9)),
        ("sim", "zenoh.telemetry_rate_hz", Float(1e9)),
        ("sim", "ros2.domain_id", Integer(233)),
        ("sim", "ros2.rate_hz", Float(501.0)),
        ("sim", "backend.rate_hz", Float(1.0)),
        ("sim", "backend.tau_d_nm", toml::Value::Array(vec![Float(0.0), Float(1e9)])),
        ("sim", "backend.x_m", Float(1e9)),
        ("sim", "backend.y_m", Float(1e9)),
        ("sim", "backend.theta_rad", Float(1e9)),
        ("sim", "backend.brake_time_constant_s", Float(1e9)),
        ("sim", "backend.step_time_s", Float(-1.0)),
        ("vcan", "backend.right_node", Integer(64)),
        ("vcan", "backend.gear_ratio", Float(1e9)),
        ("vcan", "backend.max_motor_torque_nm", Float(1e9)),
        ("vcan", "backend.feedback_timeout_s", Float(1e9)),
        ("vcan-cia402", "backend.right_node", Integer(0)),
        ("vcan-cia402", "backend.left_node", Integer(3)),
        ("vcan-cia402", "backend.master_node", Integer(4)),
        ("vcan-cia402", "backend.drive_consumer_ms", Integer(50)),
        ("vcan-cia402", "backend.drive_heartbeat_ms", Integer(500)),
        ("vcan-cia402", "backend.heartbeat_ms", Integer(0)),
        ("mavlink", "backend.target_system", Integer(0)),
        ("mavlink", "backend.max_wheel_torque_nm", Float(1e9)),
        ("mavlink", "backend.cruise_speed_mps", Float(1e9)),
        ("mavlink", "backend.heartbeat_timeout_s", Float(1.0)),
        ("mavlink", "backend.state_timeout_s", Float(1e9)),
        ("mavlink", "backend.ack_timeout_s", Float(1e9)),
        ("mavlink", "backend.command_retries", Integer(21)),
        ("mavlink", "backend.arm_timeout_s", Float(0.0)),
        ("mavlink", "backend.steering_horizon_s", Float(0.0)),
        ("mavlink", "backend.keepalive_hz", Float(1.0)),
        ("mavlink", "backend.max_setpoint_hz", Float(1.0)),
        ("mavlink", "backend.link.system_id", Integer(0)),
        ("mavlink", "ground_station.item_timeout_s", Float(1e9)),
        ("mavlink", "ground_station.retries", Integer(101)),
        ("mavlink", "ground_station.telemetry_hz", Float(1e9)),
        ("mavlink", "ground_station.link.system_id", Integer(0)),
    ];
    for (file, path, value) in cases {
        let text =
            std::fs::read_to_string(workspace().join(format!("configs/{file}.toml"))).unwrap();
        let mut doc: toml::Value = toml::from_str(&text).unwrap();
        let (parents, key) = path.rsplit_once('.').unwrap();
        let mut table = &mut doc;
        for p in parents.split('.') {
            table = table.get_mut(p).unwrap_or_else(|| panic!("{file}: no [{parents}]"));
        }
        table.as_table_mut().unwrap().insert(key.to_string(), value.clone());
        let config: ugv_gateway::config::Config = doc.try_into().unwrap();
        let message = config.validate().expect_err(path).to_string();
        let field = message.split(" = ").next().unwrap();
        assert!(field.starts_with(path), "{path} = {value}: the message names {field}: {message}");
        assert_eq!(message.matches("is out of range: must be ").count(), 1, "{message}");
        let given = message.split(" = ").nth(1).unwrap().split(" is out of range").next().unwrap();
        assert!(!given.trim().is_empty(), "{path}: the message lacks the value: {message}");
    }
    // The ground station's home comes as a pair, each in range.
    let text = std::fs::read_to_string(workspace().join("configs/mavlink.toml")).unwrap();
    for (lat, lon, needle) in [
        ("95.0", "8.0", "ground_station.home_lat_deg = 95 is out of range: must be in [-85, 85]"),
        ("47.0", "181.0", "ground_station.home_lon_deg = 181 is out of range"),
    ] {
        let edited = text
            .replace("# home_lat_deg = 47.3977", &format!("home_lat_deg = {lat}"))
            .replace("# home_lon_deg = 8.5456", &format!("home_lon_deg = {lon}"));
        let config: ugv_gateway::config::Config = toml::from_str(&edited).unwrap();
        let message = config.validate().unwrap_err().to_string();
        assert!(message.contains(needle), "{message}");
    }
}
