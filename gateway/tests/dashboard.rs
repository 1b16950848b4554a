//! The dashboard in a real Chromium (Debian's `chromium`, driven by `playwright-core` from
//! npm: `tests/browser/dashboard.mjs`) against the gateway on its embedded simulator: it
//! loads with no console error and no request elsewhere, its map follows the rover, four
//! clicks plan a path that is previewed, sent and tracked to the end, the joystick drives
//! and its release or a hidden tab stops, E-stop (button and Space), Reset, a refused Arm
//! in words, a parameter edit, a tablet's width; and with a token, the page asks for it.
//!
//! Needs `chromium` and `tests/browser/node_modules` (tests/run.sh installs both); elsewhere
//! set `UGV_CHROMIUM` to a Chromium or Chrome binary.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::process::Command;

use common::*;
use serde_json::Value;

const NO_ZENOH: (&str, &str) = ("[zenoh]\nenabled = true", "[zenoh]\nenabled = false");
const TOKEN: &str = "correct-horse-battery-staple";

fn browser(gw: &Gateway, scenario: &str, extra: &[String]) -> Value {
    browser_with(gw, scenario, extra, &[])
}

fn browser_with(gw: &Gateway, scenario: &str, extra: &[String], envs: &[(&str, &str)]) -> Value {
    let dir = workspace().join("tests/browser");
    assert!(
        dir.join("node_modules/playwright-core").exists(),
        "run tests/run.sh (npm ci in tests/browser)"
    );
    let out = Command::new("node")
        .current_dir(&dir)
        .arg("dashboard.mjs")
        .args(["--url", gw.url("").trim_end_matches('/'), "--scenario", scenario])
        .args(extra)
        .envs(envs.iter().copied())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "dashboard.mjs {scenario}: {text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(text.lines().last().unwrap()).unwrap_or_else(|e| panic!("{e}: {text}"))
}

#[tokio::test(flavor = "multi_thread")]
async fn the_dashboard_drives_the_rover_in_chromium() {
    let gw = Gateway::start("dashboard", &[NO_ZENOH]);
    let shot = workspace().join("target/dashboard.png");
    let r = browser(&gw, "drive", &["--screenshot".into(), shot.display().to_string()]);
    println!("dashboard in Chromium: {r}");
    assert_eq!(r["console_errors"], serde_json::json!([]), "{r}");
    assert_eq!(r["foreign_requests"], serde_json::json!([]), "{r}");
    assert!(f(&r, "marker_at_rest_m") < 1e-3, "{r}");
    assert!(f(&r, "marker_lag_s") <= 0.05 + 0.02, "the marker is within one 20 Hz period: {r}");
    assert_eq!(r["clicked"], 4);
    assert!(f(&r, "clicked_error_m") < 0.05, "clicks land where the map says: {r}");
    assert!(f(&r, "dragged_error_m") < 0.05, "a dragged point is where it was dropped: {r}");
    assert_eq!(r["after_right_click"], 4, "a right-click deletes the point: {r}");
    let file = r["file_preview_answer"].as_str().unwrap();
    assert!(
        file.starts_with("Preview — ") && file.contains(" m in "),
        "a loaded file planned: {file}"
    );
    assert!(f(&r, "key_speed_mps") > 0.1, "W drives: {r}");
    assert!(r["preview_answer"].as_str().unwrap().starts_with("Preview — "), "{r}");
    assert_eq!(r["mode_after_preview"], "disarmed", "a preview drives nothing");
    assert!(f(&r, "end_error_m") < 0.01 && f(&r, "trail_end_error_m") < 0.01, "{r}");
    assert!(f(&r, "teleop_speed_mps") > 0.1, "{r}");
    // The stop: the teleop deadline (0.5 s) at most, plus the braking within the teleop limits.
    assert!(f(&r, "stop_after_release_s") < 2.0 && f(&r, "stop_after_hidden_s") < 2.0, "{r}");
    assert_eq!(
        (&r["after_estop_button"], &r["after_space"]),
        (&serde_json::json!("e_stopped"), &serde_json::json!("e_stopped"))
    );
    assert_eq!(r["after_reset"], "disarmed");
    assert_eq!(
        r["refused_arm_answer"],
        "Arm — 409: cannot arm while EStopped: POST /v1/reset first"
    );
    assert_eq!(r["k1_after_edit"], 11.0);
    assert_eq!(r["tablet_overflow_px"], 0, "fits 768 px: {r}");
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000, "a screenshot in target/");
}

#[tokio::test(flavor = "multi_thread")]
async fn with_a_token_the_page_asks_refuses_a_wrong_one_and_works_with_the_right_one() {
    let with_token =
        ("# token = \"at-least-16-characters\"", "token = \"correct-horse-battery-staple\"");
    let gw = Gateway::start("dashboard-token", &[NO_ZENOH, with_token]);
    let r = browser(&gw, "token", &["--token".into(), TOKEN.into()]);
    println!("dashboard with a token: {r}");
    assert_eq!(r["asked"], true, "{r}");
    assert_eq!(r["wrong_says"], "wrong bearer token", "{r}");
    assert_eq!(r["closed_after_right_token"], true, "{r}");
    assert_eq!(
        (&r["arm_answer"], &r["mode"]),
        (&serde_json::json!("Arm — now armed"), &serde_json::json!("armed")),
        "{r}"
    );
    assert_eq!(r["stored_for_the_tab"], true);
    assert_eq!(r["foreign_requests"], serde_json::json!([]), "{r}");
    // Teleop with the token drives, and the token was in no URL (a subprotocol carried it).
    assert!(f(&r, "teleop_speed_mps") > 0.1, "{r}");
    assert_eq!((&r["websockets"], &r["token_in_a_url"]), (&1.into(), &false.into()), "{r}");
}

/// The dashboard over HTTPS (`http.tls`, a CA made by the test): Chromium trusts the
/// server's key by its SPKI hash, the page's SSE stream and teleop WebSocket (`wss:`) run
/// over TLS, and the whole drive scenario behaves as over HTTP.
#[tokio::test(flavor = "multi_thread")]
async fn the_dashboard_drives_the_rover_over_https_in_chromium() {
    let dir = temp_dir("dashboard-tls");
    let out = Command::new(python())
        .arg(workspace().join("tests/zenoh/test_certs.py"))
        .arg(&dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "test_certs.py: {}", String::from_utf8_lossy(&out.stderr));
    let file = |name: &str| dir.join(name).display().to_string();
    let tls =
        format!("[http]\ntls = {{ cert = {:?}, key = {:?} }}\n", file("cert.pem"), file("key.pem"));
    let gw = Gateway::start("dashboard-https", &[NO_ZENOH, ("[http]\n", &tls)]);
    assert!(gw.base.starts_with("https://"), "{}", gw.base);
    let r = browser_with(
        &gw,
        "drive",
        &["--cert".into(), file("cert.pem")],
        &[("NODE_EXTRA_CA_CERTS", &file("ca.pem"))],
    );
    println!("dashboard over HTTPS in Chromium: {r}");
    assert_eq!(r["console_errors"], serde_json::json!([]), "{r}");
    assert_eq!(r["foreign_requests"], serde_json::json!([]), "{r}");
    assert!(f(&r, "end_error_m") < 0.01, "{r}");
    assert!(f(&r, "teleop_speed_mps") > 0.1, "teleop over wss: {r}");
    assert!(f(&r, "stop_after_release_s") < 2.0, "{r}");
    assert_eq!(r["after_space"], "e_stopped", "{r}");
}
