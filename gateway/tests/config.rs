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
    for entry in std::fs::read_dir(workspace().join("configs")).unwrap() {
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
        (("k4 = 30.0", "k4 = -30.0"), "control.gains.k4 = -30"),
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
            ("max_wheel_torque_nm = 100.0", "max_wheel_torque_nm = 100.0\nmax_power_w = 5"),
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
}
