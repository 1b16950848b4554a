//! MAVLink with pymavlink (PyPI, an independent implementation) as a real peer, signed both
//! ways: a pymavlink rover driven by the gateway's MAVLink back end along the spiral, and a
//! pymavlink ground station uploading a mission to the gateway's ground-station link, which
//! then tracks it on the embedded simulator and reports progress.
//!
//! Needs pymavlink: `tests/run.sh` installs it in `target/pyenv`; elsewhere set
//! `UGV_PYTHON` to an interpreter with `pymavlink` installed.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;
use serde_json::Value;

const KEY: &str = "3f1a6c0e9b2d4f5a8c7e1b0d2f4a6c8e0b1d3f5a7c9e2b4d6f8a0c1e3b5d7f90";

fn python_peer(script: &str, args: &[String]) -> std::process::Child {
    let py = python();
    assert!(py.exists(), "no Python peer at {}: run tests/run.sh or set UGV_PYTHON", py.display());
    Command::new(py)
        .arg(workspace().join("tests/mavlink").join(script))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

/// A `[ground_station]` section on `udpin:` `port`, home at (47.0, 8.0), streams at `hz`.
fn ground_station_at_home(port: u16, hz: f64) -> String {
    format!(
        "\n[ground_station]\nitem_timeout_s = 0.3\nretries = 5\ntelemetry_hz = {hz:.1}\n\
         home_lat_deg = 47.0\nhome_lon_deg = 8.0\n\n\
         [ground_station.link]\naddress = \"udpin:127.0.0.1:{port}\"\nsystem_id = 1\n\
         component_id = 1\n"
    )
}

fn summary(child: std::process::Child) -> Value {
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "python peer failed: {text}");
    serde_json::from_str(text.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("{e}: {text}"))
}

#[tokio::test(flavor = "multi_thread")]
async fn a_pymavlink_rover_is_driven_along_the_spiral_over_a_signed_link() {
    let port = free_udp_port();
    let rover = python_peer(
        "rover.py",
        &[format!("--link=udpin:127.0.0.1:{port}"), "--seconds=24".into(), format!("--key={KEY}")],
    );
    // A Python rover on a loaded machine can pause for more than the 0.1 s state timeouts
    // (seen: a Fault mid-run with three busy loops beside it); this test is about interop —
    // the watchdogs are tested against the Rust sim rover — so they get 0.5 s here.
    let config = mavlink_config(port, free_udp_port())
        .replace("# signing_key = \"64 hex digits\"", &format!("signing_key = \"{KEY}\""))
        .replace("state_timeout_s = 0.1", "state_timeout_s = 0.5");
    assert!(config.contains(KEY));
    assert_eq!(config.matches("state_timeout_s = 0.5").count(), 2, "both state timeouts");
    let gw = Gateway::start_with_text("pymavlink-rover", &config);
    let s = track_spiral(&gw, Duration::from_secs(8), 15.0).await;
    assert_eq!(s["mode"], "tracking", "{s}");
    let (xe, ye) = (f(&s, "xe_m"), f(&s, "ye_m"));
    assert!(xe.abs() < 0.01 && ye.abs() < 0.01, "errors after 15 s: xe {xe}, ye {ye}");
    println!(
        "pymavlink rover: xe {:.2} mm, ye {:.2} mm, estimates {}",
        xe * 1e3,
        ye * 1e3,
        s["estimate_nm"]
    );
    let r = summary(rover);
    println!("pymavlink rover summary: {r}");
    assert!(r["setpoints"].as_u64().unwrap() > 1000, "{r}");
    assert!(r["acks"].as_u64().unwrap() >= 1 && r["armed"] == true, "{r}");
    assert_eq!(r["badsig"], 0, "{r}");
    assert!(
        r["goodsig"].as_u64().unwrap() >= r["setpoints"].as_u64().unwrap(),
        "every setpoint pymavlink took had a signature it verified: {r}"
    );
}

/// These tests are about the ground-station protocol, and three gateways with their Python
/// peers share two cores: a state watchdog of 0.5 s rather than 0.1 s (CI once saw a 0.1 s
/// stall of the embedded simulator latch StaleState mid-mission).
const LOOSE: (&str, &str) = ("state_timeout_s = 0.1", "state_timeout_s = 0.5");

#[tokio::test(flavor = "multi_thread")]
async fn a_pymavlink_ground_station_uploads_a_mission_that_the_gateway_tracks() {
    let gcs_port = free_udp_port();
    let ground_station = format!(
        "\n[ground_station]\nitem_timeout_s = 0.3\nretries = 5\ntelemetry_hz = 10.0\n\n\
         [ground_station.link]\naddress = \"udpin:127.0.0.1:{gcs_port}\"\nsystem_id = 1\n\
         component_id = 1\nsigning_key = \"{KEY}\"\n"
    );
    let gw = Gateway::start_with_text("pymavlink-gcs", &(config_text(&[LOOSE]) + &ground_station));
    // NED waypoints (north, east): the rover starts at the origin facing east (ENU θ = 0)
    // and drives a square back to it, so restarting from item 0 is a turn it can make.
    let points = [[0.0, 1.5], [1.5, 1.5], [1.5, 0.0], [0.0, 0.0]];
    let gcs = python_peer(
        "gcs.py",
        &[
            format!("--link=udpout:127.0.0.1:{gcs_port}"),
            format!("--points={}", serde_json::to_string(&points).unwrap()),
            format!("--key={KEY}"),
        ],
    );
    let r = summary(gcs);
    println!("pymavlink ground station summary: {r}");
    assert_eq!(r["vehicle_type"], 10, "MAV_TYPE_GROUND_ROVER: {r}");
    assert_eq!(r["unknown_command"], serde_json::json!([55555, 3]), "signed UNSUPPORTED: {r}");
    assert_eq!(r["ack"], 0, "MAV_MISSION_ACCEPTED: {r}");
    assert!(r["rerequests"].as_u64().unwrap() >= 1, "the ignored request was asked again: {r}");
    assert_eq!(r["arm_result"], 0, "MAV_RESULT_ACCEPTED: {r}");
    let downloaded: Vec<[f64; 2]> = serde_json::from_value(r["downloaded"].clone()).unwrap();
    assert_eq!(downloaded, points, "the mission reads back as uploaded");
    assert_eq!(r["reached"], serde_json::json!([0, 1, 2, 3]), "every item reached, in order: {r}");
    assert_eq!(r["current"][0], 0, "{r}");
    let [n, e] = [r["position"][0].as_f64().unwrap(), r["position"][1].as_f64().unwrap()];
    let miss = n.hypot(e);
    assert!(miss < 0.01, "LOCAL_POSITION_NED ({n}, {e}) is {miss} m from the last waypoint");
    assert_eq!(r["auto_result"], 0, "DO_SET_MODE AUTO accepted: {r}");
    assert_eq!(r["set_current"], 0, "MISSION_SET_CURRENT answered with MISSION_CURRENT: {r}");
    assert_eq!(r["mode_auto"], 10, "HEARTBEAT custom_mode AUTO: {r}");
    assert!(f(&r, "moved_again") > 0.2, "the mission restarts from item 0: {r}");
    assert_eq!(r["clear_ack"], 0, "MISSION_CLEAR_ALL accepted: {r}");
    assert_eq!(r["mode_after_clear"], 4, "HOLD after the clear: {r}");
    assert!(f(&r, "moved_after_stop") < 0.02, "a controlled stop to rest after the clear: {r}");
    assert_eq!(r["count_after_clear"], 0, "{r}");
    let s = state(&gw).await;
    assert_eq!(s["mode"], "armed", "holding after the controlled stop: {s}");
    assert!(f(&s, "v_mps").abs() < 0.01, "at rest: {s}");
    assert_eq!(r["badsig"], 0, "{r}");
    assert!(r["goodsig"].as_u64().unwrap() > 10, "pymavlink verified our signatures: {r}");
}

/// The mission protocol's edges with pymavlink (`tests/mavlink/gcs_edges.py`): legacy float
/// items in the frame ground stations use by default, fence/rally and messages for other
/// systems that leave the mission alone, refusals and restarts that say why.
#[tokio::test(flavor = "multi_thread")]
async fn ground_station_edges_legacy_items_fence_rally_other_systems_and_refusals() {
    let gcs_port = free_udp_port();
    let ground_station = ground_station_at_home(gcs_port, 10.0);
    let gw =
        Gateway::start_with_text("pymavlink-edges", &(config_text(&[LOOSE]) + &ground_station));
    let r = summary(python_peer("gcs_edges.py", &[format!("--link=udpout:127.0.0.1:{gcs_port}")]));
    println!("pymavlink edges: {r}");
    let texts: Vec<String> = serde_json::from_value(r["texts"].clone()).unwrap();
    let said = |needle: &str| texts.iter().any(|t| t.contains(needle));
    assert_eq!(r["legacy_ack"], 0, "a float MISSION_ITEM upload in frame 3 is accepted: {r}");
    assert!(said("item 2 skipped"), "the camera item is skipped and said: {texts:?}");
    assert_eq!(r["current"][1], 4, "MISSION_CURRENT.total: {r}");
    assert_eq!(r["current"][2], 2, "MISSION_STATE_NOT_STARTED: an upload does not drive: {r}");
    assert_eq!(r["download"], serde_json::json!([3, 47.0, 8.0001]), "{r}");
    assert_eq!(r["other_system_answer"], false, "a clear for system 42 is not ours: {r}");
    assert_eq!(r["count_after_other_system"], 4);
    // MAV_MISSION_UNSUPPORTED (3) for fence (1) and rally (2); the mission stays.
    assert_eq!(r["fence_rally"], serde_json::json!([[3, 1], [3, 2], [3, 1]]), "{r}");
    assert_eq!(r["count_after_fence_rally"], 4);
    assert_eq!(r["land_ack"], 3, "NAV_LAND: MAV_MISSION_UNSUPPORTED: {r}");
    assert!(said("mission refused: item 0: MAV_CMD_NAV_LAND"), "{texts:?}");
    assert_eq!(r["off_earth_ack"], 10, "MAV_MISSION_INVALID_PARAM5_X: {r}");
    assert!(said("item 0: lat 95, lon 8 is not on Earth"), "joined from chunks: {texts:?}");
    assert_eq!(r["body_frame_ack"], 2, "MAV_MISSION_UNSUPPORTED_FRAME for a body frame: {r}");
    assert_eq!(r["count_after_refusals"], 4, "a refused upload keeps the mission: {r}");
    // Bad parameters: the value in force is answered, the reason said; nothing moves.
    assert_eq!(r["param_nan"], serde_json::json!(["K1", 3.0]), "{r}");
    assert!(said("param refused: K1: control.gains.k1 = NaN is out of range"), "{texts:?}");
    assert!(said("unknown parameter \"NOPE\""), "{texts:?}");
    assert_eq!(r["param_torque_tracking"], serde_json::json!(["MAX_TORQUE", 15.0]), "{r}");
    assert!(said("MAX_TORQUE may change only while disarmed (now Tracking)"), "{texts:?}");
    assert_eq!(r["param_k1_tracking"], serde_json::json!(["K1", 3.0]), "{r}");
    assert!(said("K1 may change by at most a factor of 2"), "{texts:?}");
    assert!(r["set_current_past_end"].is_u64(), "MISSION_SET_CURRENT 9 is answered: {r}");
    assert!(said("restart at 9 refused"), "{texts:?}");
    assert_eq!(r["do_set_current"], serde_json::json!([224, 0]), "{r}");
    assert_eq!(r["mission_start"], serde_json::json!([300, 0]), "{r}");
    assert_eq!(r["after_start"], serde_json::json!([3, 10]), "ARDUPILOTMEGA in AUTO: {r}");
    assert_eq!(r["steering"], 2, "MAV_RESULT_DENIED for a mode we do not have: {r}");
    assert!(said("mode change refused: mode 3"), "{texts:?}");
    assert_eq!(r["after_hold"], 4, "SET_MODE HOLD: {r}");
    // On the map at home (47.0, 8.0; the rover starts at the origin facing east, 90°).
    assert_eq!(r["home"], serde_json::json!([470_000_000, 80_000_000]), "{r}");
    let g = &r["global"];
    assert!((g[0].as_i64().unwrap() - 470_000_000).abs() < 10, "{r}");
    assert!((g[1].as_i64().unwrap() - 80_000_000).abs() < 10 && g[2] == 9000, "{r}");
    assert_eq!(r["origin"], true);
    assert_eq!(r["nav"], true);
    // SYS_STATUS: rate, yaw, xy control and motor outputs; battery unknown.
    assert_eq!(r["sys_status"], serde_json::json!([1024 | 4096 | 16384 | 32768, 65535, -1]), "{r}");
    assert_eq!(r["landed"], 1, "MAV_LANDED_STATE_ON_GROUND");
    // MISSION_FLOAT | MISSION_INT | COMMAND_INT | MAVLINK2 | PARAM_ENCODE_C_CAST (our params
    // are all REAL32), nothing we do not do.
    assert_eq!(r["capabilities"], 1 | 4 | 8 | 8192 | 131_072, "{r}");
    assert_eq!(r["request_message"], 0);
    assert_eq!(r["set_interval"], 0);
    let n = r["global_in_2s_at_5hz"].as_u64().unwrap();
    assert!((8..=12).contains(&n), "{n} GLOBAL_POSITION_INT in 2 s at 5 Hz");
    assert_eq!(r["set_interval_unknown"], 3, "MAV_RESULT_UNSUPPORTED for a message we do not send");
    assert_eq!(r["set_interval_huge"], 2, "MAV_RESULT_DENIED for 3.4e38 µs: {r}");
    assert_eq!(r["arm_odd"], serde_json::json!([3, 3, 3]), "ARM_DISARM 2, -1, NaN: {r}");
    assert_eq!(r["alive_after"], true, "the link still answers: {r}");
    assert_eq!(r["get_home"], serde_json::json!([410, 0, 470_000_000]), "HOME_POSITION: {r}");
    assert_eq!(r["protocol_version"], serde_json::json!([519, 0, [200, 200, 200]]), "{r}");
    // Ids the dialect does not know: UNSUPPORTED (3) with their own id, only for us.
    let unsupported = [1, 7, 12, 55555, 60000, 65000, 60001].map(|c| serde_json::json!([c, 3]));
    assert_eq!(r["unknown_commands"], serde_json::json!(unsupported), "{r}");
    assert_eq!(r["unknown_other_system"], false, "{r}");
    // The datagram: SET_MESSAGE_INTERVAL (511) of 3.4e38 µs, DENIED (2).
    assert_eq!(r["replayed"], serde_json::json!([511, 2]), "{r}");
    assert!(said("Disarmed -> Armed"), "transitions in words: {texts:?}");
    // RTL: from metres east of home back to it.
    assert!(r["away"][1].as_f64().unwrap() > 0.5, "AUTO drove the mission east: {r}");
    // A RALLY clear while tracking: UNSUPPORTED for RALLY, and the mission drives on.
    assert_eq!(r["rally_clear_tracking"], serde_json::json!([3, 2]), "{r}");
    assert!(f(&r, "moved_after_rally_clear") > 0.5, "still driving after it: {r}");
    assert_eq!((&r["rtl"], &r["rtl_mode"]), (&serde_json::json!(0), &serde_json::json!(11)), "{r}");
    assert!(f(&r, "rtl_home_distance") < 0.05, "RTL ends at home: {r}");
    assert_eq!(state(&gw).await["mode"], "disarmed", "disarmed again: {r}");
    // Counted too: the 7 mission refusals above, 4 parameters, the steering mode, 2 intervals,
    // 3 odd arms, 7 unknown ids (not the other system's), the datagram and the rally clear.
    let counted = refused(&gw, "ground_station").await;
    println!("ground-station refusals counted: {counted}");
    assert_eq!(counted, 25.0, "each refusal counted once");
}

/// MAVProxy (PyPI) driven from its console as an operator would (`tests/mavlink/
/// mavproxy_session.py`), against the gateway's ground-station link on the embedded
/// simulator: parameters, a QGC WPL 110 plan in `frame` with a DO_CHANGE_SPEED, fence and
/// rally apart from the mission, AUTO, `arm throttle`, every item reached.
async fn mavproxy_flies_a_plan_in_frame(frame: u8) {
    let gcs_port = free_udp_port();
    let ground_station = ground_station_at_home(gcs_port, 5.0);
    let name = format!("mavproxy-frame-{frame}");
    let gw = Gateway::start_with_text(&name, &(config_text(&[LOOSE]) + &ground_station));
    let dir = temp_dir(&name);
    let mavproxy = python().with_file_name("mavproxy.py");
    // (north, east), m: east 1.5, a left turn north, east again.
    let points = [[0.0, 1.5], [1.5, 1.5], [1.5, 3.0]];
    let r = summary(python_peer(
        "mavproxy_session.py",
        &[
            format!("--mavproxy={}", mavproxy.display()),
            format!("--link=udpout:127.0.0.1:{gcs_port}"),
            format!("--http={}", gw.url("")),
            format!("--frame={frame}"),
            format!("--points={}", serde_json::to_string(&points).unwrap()),
            format!("--dir={}", dir.display()),
        ],
    ));
    println!("MAVProxy session, frame {frame}: {r}");
    // configs/sim.toml's [control.tuning] (ωk = 3, v = 0.9, ωv = 20): k1 = ωk, k2 = 2ωk,
    // k3 = ωk²/v², k4 = k5 = ωv; MAVLink carries them as REAL32, MAVProxy prints 6 decimals.
    let shown: std::collections::BTreeMap<String, f64> =
        serde_json::from_value(r["param_show"].clone()).unwrap();
    let expected = [("K1", 3.0), ("K2", 6.0), ("K3", 9.0 / 0.81), ("K4", 20.0), ("K5", 20.0)];
    assert_eq!(shown.len(), expected.len(), "{shown:?}");
    for (name, value) in expected {
        assert!((shown[name] - value).abs() < 1e-5, "{name}: {shown:?}");
    }
    assert_eq!(r["k1_http"], 12.0, "param set K1 12 shows in /v1/params");
    let listed: Vec<String> = serde_json::from_value(r["listed"].clone()).unwrap();
    assert_eq!(listed.len(), 5, "home, DO_CHANGE_SPEED and three waypoints: {listed:?}");
    assert!(
        listed[1].starts_with(&format!("178 {frame} ")) && listed[1].contains("p2=0.5"),
        "{listed:?}"
    );
    assert!(listed[2..].iter().all(|l| l.starts_with(&format!("16 {frame} "))), "{listed:?}");
    let plan = std::fs::read_to_string(dir.join("plan.txt")).unwrap();
    let saved = std::fs::read_to_string(dir.join("way.txt")).unwrap();
    let fields = |t: &str| -> Vec<Vec<f64>> {
        t.lines()
            .skip(1)
            .map(|l| l.split('\t').map(|v| v.trim().parse().unwrap()).collect())
            .collect()
    };
    let (up, down) = (fields(&plan), fields(&saved));
    assert_eq!(up.len(), down.len());
    for ((u, d), l) in up.iter().zip(&down).zip(&listed) {
        // Same command, frame and parameters (way.txt, which MAVProxy writes with 6 decimals);
        // positions within the 1e-7° of MISSION_ITEM_INT (its `wp list` lines show 10).
        assert_eq!(u[..8], d[..8], "{plan}\n{saved}");
        let shown: Vec<f64> = l.split(' ').take(4).map(|v| v.parse().unwrap()).collect();
        assert_eq!((shown[0], shown[1]), (u[3], u[2]), "{l}");
        assert!((u[8] - shown[2]).abs() < 2e-7 && (u[9] - shown[3]).abs() < 2e-7, "{l}\n{plan}");
    }
    assert_eq!(
        r["listed_after_fence_rally"], r["listed"],
        "fence and rally clears leave the mission"
    );
    // MAVProxy's own requests (GET_HOME_POSITION among them) are all served.
    let acks = r["acks"].as_object().unwrap();
    assert!(acks.get("410").is_some_and(|a| a.as_array().unwrap().iter().all(|r| r == 0)), "{r}");
    let unsupported = acks.values().flat_map(|a| a.as_array().unwrap()).any(|r| r == 3);
    assert!(!unsupported, "a command MAVProxy sent was answered UNSUPPORTED: {acks:?}");
    let texts = r["fence_rally_texts"].to_string();
    assert!(
        texts.contains("TYPE_FENCE: UNSUPPORTED") && texts.contains("TYPE_RALLY: UNSUPPORTED"),
        "{texts}"
    );
    // Item 0 is home (ArduPilot's slot, never driven to), 1 the speed change.
    assert_eq!(r["reached"], serde_json::json!([2, 3, 4]), "every waypoint, in order: {r}");
    // Each reported where the rover reached it (LOCAL_POSITION_NED at 5 Hz, in MAVProxy's
    // log), not a waypoint early.
    let at: Vec<[f64; 2]> = serde_json::from_value(r["reached_at"].clone()).unwrap();
    for (seq, (at, point)) in r["reached"].as_array().unwrap().iter().zip(at.iter().zip(&points)) {
        let off = (at[0] - point[0]).hypot(at[1] - point[1]);
        assert!(off < 0.35, "item {seq} reported {off:.2} m from it, at {at:?}");
    }
    let s = &r["state"];
    assert_eq!(s["mode"], "finished", "{s}");
    let miss = (f(s, "x_m") - 3.0).hypot(f(s, "y_m") - 1.5);
    assert!(miss < 0.05, "ends {miss} m from the last waypoint: {s}");
    let fastest = f(&r, "fastest_reference_mps");
    assert!(
        fastest > 0.3 && fastest <= 0.5 + 1e-6,
        "DO_CHANGE_SPEED 0.5 m/s from item 1 on: {fastest}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn mavproxy_uploads_a_relative_altitude_plan_that_the_rover_drives() {
    mavproxy_flies_a_plan_in_frame(3).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn mavproxy_uploads_a_global_frame_plan_that_the_rover_drives() {
    mavproxy_flies_a_plan_in_frame(0).await;
}

/// MAVSDK (the `mavsdk` wheel, 4.1: MAVSDK's C++ library) as a ground tool drives it
/// (`tests/mavlink/mavsdk_session.py`): discovery, position, the param and mission plugins,
/// arm, start, progress to the end, RTL and HOLD by its own mode commands.
#[tokio::test(flavor = "multi_thread")]
async fn mavsdk_flies_a_mission_with_its_own_plugins() {
    let gcs_port = free_udp_port();
    let ground_station = ground_station_at_home(gcs_port, 5.0);
    let gw = Gateway::start_with_text("mavsdk", &(config_text(&[LOOSE]) + &ground_station));
    // East 1.5 m, then north-east to 3 m east, 1.5 m north of home.
    let points = [[47.0, 8.000_019_7], [47.000_013_5, 8.000_039_4]];
    let r = summary(python_peer(
        "mavsdk_session.py",
        &[
            format!("--link=udpout://127.0.0.1:{gcs_port}"),
            format!("--points={}", serde_json::to_string(&points).unwrap()),
            "--speed=0.5".into(),
        ],
    ));
    println!("MAVSDK session: {r}");
    let near = |got: &serde_json::Value, want: [f64; 2], metres: f64| {
        let (dlat, dlon) = (f(got, "0") - want[0], f(got, "1") - want[1]);
        let m = (dlat * 111_320.0).hypot(dlon * 111_320.0 * 47f64.to_radians().cos());
        assert!(m < metres, "{got} is {m} m from {want:?}");
    };
    let pair = |v: &serde_json::Value| serde_json::json!({"0": v[0], "1": v[1]});
    near(&pair(&r["position"]), [47.0, 8.0], 0.01);
    assert_eq!(
        (&r["connection"], &r["mode_before"]),
        (&serde_json::json!(0), &serde_json::json!("HOLD")),
        "{r}"
    );
    assert_eq!(
        (f(&r, "k1"), &r["set_gamma1"], f(&r, "gamma1")),
        (3.0, &serde_json::json!("SUCCESS"), 9.5)
    );
    let params = get_json(&gw, "/v1/params").await;
    let param = |name: &str| {
        let list = params["params"].as_array().unwrap();
        list.iter().find(|p| p["name"] == name).unwrap()["value"].clone()
    };
    assert_eq!(param("GAMMA1"), 9.5, "the param plugin's write is the gateway's value");
    // ArduPilot Rover's CRUISE_SPEED is our WP_SPEED, read and set by that name.
    assert_eq!((f(&r, "cruise_speed"), &r["set_cruise_speed"]), (1.0, &"SUCCESS".into()), "{r}");
    assert!((param("WP_SPEED").as_f64().unwrap() - 0.4).abs() < 1e-6, "{params}");
    assert_eq!(r["upload"], "SUCCESS", "{r}");
    let downloaded: Vec<[f64; 2]> = serde_json::from_value(r["downloaded"].clone()).unwrap();
    assert_eq!(downloaded.len(), 2, "{r}");
    for (d, p) in downloaded.iter().zip(&points) {
        assert!((d[0] - p[0]).abs() < 2e-7 && (d[1] - p[1]).abs() < 2e-7, "{d:?} vs {p:?}");
    }
    assert_eq!(
        (&r["arm"], &r["start"]),
        (&serde_json::json!("SUCCESS"), &serde_json::json!("SUCCESS"))
    );
    let progress = r["progress"].as_array().unwrap();
    assert_eq!(progress.last().unwrap(), &serde_json::json!([2, 2]), "followed to the end: {r}");
    assert!(progress.contains(&serde_json::json!([1, 2])), "{r}");
    assert_eq!(r["mode_in_mission"], "MISSION", "ArduPilot's AUTO, as MAVSDK names it: {r}");
    near(&pair(&r["end"]), points[1], 0.05);
    assert_eq!(
        (&r["rtl"], &r["mode_after_rtl"]),
        (&serde_json::json!("SUCCESS"), &serde_json::json!("RETURN_TO_LAUNCH")),
        "{r}"
    );
    assert_eq!(
        (&r["hold"], &r["disarm"]),
        (&serde_json::json!("SUCCESS"), &serde_json::json!("SUCCESS")),
        "{r}"
    );
    // A second mission after the first finished (MAVSDK arms an armed rover before every
    // start: answered as ArduPilot does), driven to its end again.
    for key in ["second_upload", "second_arm", "second_start"] {
        assert_eq!(r[key], "SUCCESS", "{key}: {r}");
    }
    let progress = r["second_progress"].as_array().unwrap();
    assert_eq!(progress.last().unwrap(), &serde_json::json!([2, 2]), "followed to the end: {r}");
    near(&pair(&r["second_end"]), points[1], 0.05);
    // The mission plugin's clear: cleared, nothing left to download. (mission_raw's clear
    // answers INVALID_ARGUMENT inside MAVSDK 4.1 and sends nothing; printed as raw_clear.)
    assert_eq!((&r["clear"], &r["after_clear"]), (&"SUCCESS".into(), &0.into()), "{r}");
    assert_eq!(state(&gw).await["mode"], "disarmed");
}

/// The ground-station failsafe (`[ground_station.failsafe]`, 1 s, hold) with a pymavlink
/// ground station (`tests/mavlink/gcs_failsafe.py`): heard at 2 Hz while the mission drives,
/// nothing trips; silent, the gateway says so, shows HOLD and brings the rover to rest; heard
/// again, the failsafe clears.
#[tokio::test(flavor = "multi_thread")]
async fn a_silent_ground_station_trips_the_failsafe_into_hold() {
    let gcs_port = free_udp_port();
    let ground_station = ground_station_at_home(gcs_port, 10.0)
        + "\n[ground_station.failsafe]\ntimeout_s = 1.0\naction = \"hold\"\n";
    let gw =
        Gateway::start_with_text("pymavlink-failsafe", &(config_text(&[LOOSE]) + &ground_station));
    let r = summary(python_peer(
        "gcs_failsafe.py",
        &[format!("--link=udpout:127.0.0.1:{gcs_port}"), "--east=8".into(), "--drive=2.5".into()],
    ));
    println!("pymavlink failsafe: {r}");
    assert_eq!((r["mission_ack"].as_u64(), r["auto"].as_u64()), (Some(0), Some(0)), "{r}");
    assert_eq!(r["arm"], 0, "{r}");
    assert_eq!(r["moved"], true, "{r}");
    assert_eq!(r["texts_while_heard"], serde_json::json!([]), "tripped while heard: {r}");
    let after = f(&r, "tripped_after_s");
    assert!((1.0..4.0).contains(&after), "tripped {after} s into a 1 s silence: {r}");
    let texts = r["texts"].to_string();
    assert!(texts.contains("failsafe: no ground station for") && texts.contains("HOLD"), "{r}");
    assert_eq!(r["mode_after"], 4, "HOLD in the HEARTBEAT: {r}");
    assert!(f(&r, "speed_after") < 0.02, "a controlled stop to rest: {r}");
    assert_eq!(r["cleared"], true, "{r}");
    let s = state(&gw).await;
    assert_eq!(s["mode"], "armed", "holding after the controlled stop: {s}");
    assert!(f(&s, "x_m") < 7.0, "stopped short of the mission's end: {s}");
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(metrics.contains("ugv_failsafes_total{source=\"ground_station\"} 1"), "{metrics}");
    // Every datagram read is counted, and none was dropped by the kernel at this rate.
    let read = metrics.lines().find_map(|l| l.strip_prefix("ugv_gcs_messages_total "));
    assert!(read.unwrap().parse::<u64>().unwrap() > 10, "{metrics}");
    assert!(metrics.contains("ugv_gcs_kernel_drops_total 0"), "{metrics}");
}
