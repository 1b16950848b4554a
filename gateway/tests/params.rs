//! `GET/PATCH /v1/params` on the embedded simulator: the table, a live gain change that the
//! control loop applies (and telemetry counts), the config file's validation with the same
//! JSON errors, refusals of unsafe changes while tracking (nothing changes), and
//! `--params-file`, the only way a change outlives the process.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::time::Duration;

use common::*;
use serde_json::{Value, json};

async fn patch(gw: &Gateway, body: &str) -> (u16, Value) {
    let r = client()
        .patch(gw.url("/v1/params"))
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .unwrap();
    (r.status().as_u16(), r.json().await.unwrap())
}

fn value(list: &Value, name: &str) -> f64 {
    let p = list["params"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap();
    p["value"].as_f64().unwrap()
}

#[tokio::test(flavor = "multi_thread")]
async fn gains_change_live_and_bad_or_unsafe_changes_are_refused_with_the_reason() {
    let gw = Gateway::start("params", &[("[zenoh]\nenabled = true", "[zenoh]\nenabled = false")]);
    let list = get_json(&gw, "/v1/params").await;
    let names: Vec<&str> =
        list["params"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names.len(), 19, "{names:?}");
    let wp_speed = list["params"].as_array().unwrap().iter().find(|p| p["name"] == "WP_SPEED");
    let wp_speed = wp_speed.unwrap();
    assert_eq!((&wp_speed["value"], &wp_speed["live"]), (&json!(1.0), &json!("plans")));
    assert_eq!(&names[..3], ["K1", "K2", "K3"]);
    assert_eq!(value(&list, "K1"), 3.0, "configs/sim.toml's k1 (kinematic_bandwidth_radps)");
    let k1 = &list["params"][0];
    assert_eq!(
        (&k1["unit"], &k1["config"], &k1["live"]),
        (&json!("1/s"), &json!("control.gains.k1"), &json!("tunable"))
    );

    // Bad input: the config file's own messages, naming the parameter; nothing changes.
    let (status, e) = patch(&gw, r#"{"K1": -1}"#).await;
    assert_eq!(
        (status, e["error"].as_str(), e["field"].as_str()),
        (422, Some("invalid_request"), Some("K1")),
        "{e}"
    );
    assert!(e["detail"].as_str().unwrap().contains("control.gains.k1 = -1 is out of range"), "{e}");
    let (status, e) = patch(&gw, r#"{"NOPE": 1}"#).await;
    assert_eq!(
        (status, e["error"].as_str(), e["field"].as_str()),
        (422, Some("unknown_parameter"), Some("NOPE")),
        "{e}"
    );
    let (status, e) = patch(&gw, r#"{"K1": "twelve"}"#).await;
    assert_eq!((status, e["error"].as_str()), (422, Some("invalid_request")), "{e}");
    let (status, e) = patch(&gw, r#"{"TELEOP_SPEED": 50}"#).await;
    assert_eq!(status, 422, "teleop beyond the envelope: {e}");
    assert!(e["detail"].as_str().unwrap().contains("limits.teleop.max_speed_mps"), "{e}");
    let (status, e) = patch(&gw, r#"{"K1": 12, "K2": 0}"#).await;
    assert_eq!(status, 422, "all or nothing: {e}");
    let list = get_json(&gw, "/v1/params").await;
    assert_eq!((value(&list, "K1"), list["changes"].as_u64()), (3.0, Some(0)), "{list}");

    // Tracking the spiral: a small gain step is taken live, a large one and a limit are not.
    let s = track_spiral(&gw, Duration::from_secs(5), 3.0).await;
    assert_eq!(s["mode"], "tracking");
    let (status, list) = patch(&gw, r#"{"K1": 3.6}"#).await;
    assert_eq!(status, 200, "{list}");
    assert_eq!((value(&list, "K1"), list["changes"].as_u64()), (3.6, Some(1)));
    let s = state(&gw).await;
    assert_eq!(s["param_changes"], 1, "the change shows in telemetry: {s}");
    for (body, name, why) in [
        (
            r#"{"K1": 30}"#,
            "K1",
            "K1 may change by at most a factor of 2 at a time while the rover drives (now Tracking)",
        ),
        (
            r#"{"MAX_TORQUE": 20}"#,
            "MAX_TORQUE",
            "MAX_TORQUE may change only while disarmed (now Tracking)",
        ),
    ] {
        let (status, e) = patch(&gw, body).await;
        assert_eq!(
            (status, e["error"].as_str(), e["field"].as_str()),
            (409, Some("refused"), Some(name)),
            "{e}"
        );
        assert_eq!(e["detail"], why);
    }
    let list = get_json(&gw, "/v1/params").await;
    assert_eq!(
        (value(&list, "K1"), value(&list, "MAX_TORQUE"), list["changes"].as_u64()),
        (3.6, 15.0, Some(1))
    );
    let s = wait_for(&gw, Duration::from_secs(5), "two more seconds", |s| {
        f(s, "trajectory_elapsed_s") > 5.0
    })
    .await;
    assert_eq!(s["mode"], "tracking", "still tracking after the refusals: {s}");
    assert!(f(&s, "xe_m").abs() < 0.05 && f(&s, "ye_m").abs() < 0.05, "{s}");
    // Disarmed, a limit may change.
    assert_eq!(post(&gw, "/v1/disarm").await.0, 200);
    let (status, list) = patch(&gw, r#"{"MAX_TORQUE": 20}"#).await;
    assert_eq!((status, value(&list, "MAX_TORQUE")), (200, 20.0), "{list}");
}

#[tokio::test(flavor = "multi_thread")]
async fn only_a_params_file_keeps_a_change_across_a_restart() {
    let dir = temp_dir("params-file");
    let file = dir.join("params.json");
    let text = config_text(&[("[zenoh]\nenabled = true", "[zenoh]\nenabled = false")]);
    let with_file = ["--params-file", file.to_str().unwrap()];
    let gw = Gateway::start_with("params-file-1", &text, &with_file, &[]);
    assert_eq!(patch(&gw, r#"{"GAMMA1": 7.5}"#).await.0, 200);
    assert!(gw.terminate().success());
    let saved: Value = serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(saved["GAMMA1"], 7.5, "{saved}");
    let gw = Gateway::start_with("params-file-2", &text, &with_file, &[]);
    assert_eq!(value(&get_json(&gw, "/v1/params").await, "GAMMA1"), 7.5, "read back at start");
    assert!(gw.terminate().success());
    // Without the flag, the config's value: nothing was written elsewhere.
    let gw = Gateway::start_with("params-file-3", &text, &[], &[]);
    // m² k4 / τe of configs/sim.toml's [control.tuning]: 15² · 20 / 0.25.
    assert_eq!(value(&get_json(&gw, "/v1/params").await, "GAMMA1"), 18000.0);
}
