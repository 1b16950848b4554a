//! The gateway as a newcomer uses it: start it on the embedded simulator, POST a trajectory,
//! arm, and watch it track; e-stop mid-run; shut down on SIGTERM.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::time::Duration;

use common::*;

#[tokio::test(flavor = "multi_thread")]
async fn a_spiral_posted_over_http_is_tracked_to_under_a_millimetre() {
    let gw = Gateway::start("spiral", &[]);
    let (status, body) = post_json(
        &gw,
        "/v1/trajectories",
        r#"{"kind": "primitive", "shape": "spiral", "reading": "S3", "duration_s": 60}"#,
    )
    .await;
    assert_eq!(status, 201, "{body}");
    assert_eq!(body["kind"], "primitive");
    let (status, body) = post(&gw, "/v1/arm").await;
    assert_eq!((status, body["mode"].as_str()), (200, Some("tracking")));
    let s = wait_for(&gw, Duration::from_secs(40), "errors under 1 mm", |s| {
        f(s, "xe_m").abs() < 1e-3
            && f(s, "ye_m").abs() < 1e-3
            && f(s, "thetae_rad").abs() < 1e-3
            && f(s, "trajectory_elapsed_s") > 3.0
    })
    .await;
    assert_eq!(s["mode"], "tracking");
    let current: serde_json::Value = get_json(&gw, "/v1/trajectories/current").await;
    assert_eq!(current["id"], body_id(&s));
    assert!(current["elapsed_s"].as_f64().unwrap() > 3.0);
}

fn body_id(s: &serde_json::Value) -> serde_json::Value {
    s["trajectory_id"].clone()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_waypoint_path_ends_within_a_centimetre_of_its_last_point() {
    let gw = Gateway::start("waypoints", &[]);
    let path = r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 1.5, "y_m": 0.5}, {"x_m": 3, "y_m": 0}],
                   "limits": {"max_speed_mps": 1.0, "max_accel_mps2": 1.0}}"#;
    let (status, body) = post_json(&gw, "/v1/trajectories", path).await;
    assert_eq!(status, 201, "{body}");
    post(&gw, "/v1/arm").await;
    let s =
        wait_for(&gw, Duration::from_secs(30), "the path to finish", |s| s["mode"] == "finished")
            .await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let s2 = state(&gw).await;
    let miss = (f(&s2, "x_m") - 3.0).hypot(f(&s2, "y_m"));
    assert!(miss < 0.01, "{miss} m from the last waypoint; {s} then {s2}");
    assert_eq!(s2["mode"], "finished", "holds the last pose");
    assert!(f(&s2, "v_mps").abs() < 0.01);
}

#[tokio::test(flavor = "multi_thread")]
async fn estop_zeroes_torque_at_once_and_latches() {
    let gw = Gateway::start("estop", &[]);
    post_json(
        &gw,
        "/v1/trajectories",
        r#"{"kind": "primitive", "shape": "circle", "radius_m": 1, "duration_s": 60}"#,
    )
    .await;
    post(&gw, "/v1/arm").await;
    wait_for(&gw, Duration::from_secs(10), "motion", |s| f(s, "v_mps") > 0.5).await;
    let (status, body) = post(&gw, "/v1/estop").await;
    assert_eq!((status, body["mode"].as_str()), (200, Some("e_stopped")), "{body}");
    // The tick that took the e-stop already sent zero torque: the first state that shows
    // the e-stop (telemetry reaches the API within a few ms) has none.
    let s = wait_for(&gw, Duration::from_millis(200), "the e-stop in the state", |s| {
        s["mode"] == "e_stopped"
    })
    .await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]), "{s}");
    let (status, body) = post(&gw, "/v1/arm").await;
    assert_eq!(status, 409, "latched: {body}");
    assert!(body["detail"].as_str().unwrap().contains("reset"));
    wait_for(&gw, Duration::from_secs(5), "the rover to brake to rest", |s| {
        f(s, "v_mps").abs() < 1e-3
    })
    .await;
    assert_eq!(post(&gw, "/v1/reset").await.1["mode"], "disarmed");
    assert_eq!(post(&gw, "/v1/arm").await.1["mode"], "armed");
}

#[tokio::test(flavor = "multi_thread")]
async fn sigterm_stops_the_rover_and_exits_cleanly() {
    let gw = Gateway::start("sigterm", &[]);
    post_json(
        &gw,
        "/v1/trajectories",
        r#"{"kind": "primitive", "shape": "line", "duration_s": 60}"#,
    )
    .await;
    post(&gw, "/v1/arm").await;
    wait_for(&gw, Duration::from_secs(10), "motion", |s| f(s, "v_mps") > 0.5).await;
    assert!(gw.terminate().success());
}

#[tokio::test(flavor = "multi_thread")]
async fn curl_can_drive_it() {
    let gw = Gateway::start("curl", &[]);
    let file = workspace().join("configs/paths/slalom.json");
    let out = std::process::Command::new("curl")
        .args(["-sS", "-X", "POST", "-H", "Content-Type: application/json", "--data-binary"])
        .arg(format!("@{}", file.display()))
        .arg(gw.url("/v1/trajectories"))
        .output()
        .unwrap();
    let body: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(body["kind"], "waypoints", "{body}");
    let out = std::process::Command::new("curl")
        .args(["-sS", "-f"])
        .arg(gw.url("/v1/state"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let s: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["trajectory_id"], body["id"]);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_queued_trajectory_follows_the_current_one() {
    let gw = Gateway::start("queue", &[]);
    let first =
        r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 1.5, "y_m": 0}]}"#;
    let second =
        r#"{"kind": "waypoints", "points": [{"x_m": 1.5, "y_m": 0}, {"x_m": 2.5, "y_m": 1}]}"#;
    submit(&gw, first).await;
    let (status, body) = post_json(&gw, "/v1/trajectories?mode=queue", second).await;
    assert_eq!((status, body["queued"].as_bool()), (201, Some(true)), "{body}");
    post(&gw, "/v1/arm").await;
    let s = state(&gw).await;
    assert_eq!((s["trajectory_id"].as_u64(), s["queued"].as_u64()), (Some(1), Some(1)), "{s}");
    wait_for(&gw, Duration::from_secs(20), "the second trajectory", |s| s["trajectory_id"] == 2)
        .await;
    let s =
        wait_for(&gw, Duration::from_secs(20), "the end of the queue", |s| s["mode"] == "finished")
            .await;
    let miss = (f(&s, "x_m") - 2.5).hypot(f(&s, "y_m") - 1.0);
    assert!(miss < 0.02, "{miss} m from the end of the queued path: {s}");
}

#[tokio::test(flavor = "multi_thread")]
async fn a_new_path_takes_over_a_moving_rover_at_its_speed() {
    let gw = Gateway::start("takeover", &[]);
    let straight = r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 20, "y_m": 0}],
                       "limits": {"max_speed_mps": 1.0, "max_accel_mps2": 1.0}}"#;
    submit(&gw, straight).await;
    post(&gw, "/v1/arm").await;
    let s = wait_for(&gw, Duration::from_secs(10), "cruising", |s| f(s, "v_mps") > 0.85).await;
    // A bend to the left from wherever the rover is now, replacing the straight path.
    let x = f(&s, "x_m");
    let bend = format!(
        r#"{{"kind": "waypoints", "points": [{{"x_m": {}, "y_m": 0.5}}, {{"x_m": {}, "y_m": 2}}],
             "start_from_current_pose": true, "limits": {{"max_speed_mps": 1.0, "max_accel_mps2": 1.0}}}}"#,
        x + 3.0,
        x + 5.0
    );
    let (status, body) = post_json(&gw, "/v1/trajectories", &bend).await;
    assert_eq!(status, 201, "{body}");
    // The new reference starts at the rover's speed (from rest it would be ~0 here, then
    // climb at 1 m/s²), and the rover never slows down for the hand-over.
    let first =
        wait_for(&gw, Duration::from_secs(2), "the new path", |s| s["trajectory_id"] == 2).await;
    assert!(
        f(&first, "vr_mps") > 0.7,
        "the new path starts at {} m/s: {first}",
        f(&first, "vr_mps")
    );
    let mut slowest = f64::INFINITY;
    for _ in 0..25 {
        slowest = slowest.min(f(&state(&gw).await, "v_mps"));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(slowest > 0.7, "the rover slowed to {slowest} m/s during the hand-over");
    let s =
        wait_for(&gw, Duration::from_secs(20), "the bend's end", |s| s["mode"] == "finished").await;
    let miss = (f(&s, "x_m") - (x + 5.0)).hypot(f(&s, "y_m") - 2.0);
    assert!(miss < 0.02, "{miss} m from the bend's last point: {s}");
}

/// `control.realtime_priority`: the control thread runs on SCHED_FIFO at that priority (read
/// back from /proc), or, where the kernel refuses real-time scheduling to this user, the
/// gateway does not start and says which setting and why.
#[tokio::test(flavor = "multi_thread")]
async fn a_realtime_priority_puts_the_control_thread_on_sched_fifo() {
    let edit = [("# realtime_priority = 50", "realtime_priority = 20")];
    let allowed = std::process::Command::new("chrt")
        .args(["-f", "20", "true"])
        .status()
        .is_ok_and(|s| s.success());
    if !allowed {
        let dir = temp_dir("realtime-refused");
        std::fs::write(dir.join("gw.toml"), config_text(&edit)).unwrap();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
            .arg("--config")
            .arg(dir.join("gw.toml"))
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains("control.realtime_priority = 20"), "{err}");
        return;
    }
    let gw = Gateway::start("realtime", &edit);
    let tasks = format!("/proc/{}/task", gw.pid());
    let control = std::fs::read_dir(&tasks)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|t| std::fs::read_to_string(t.join("comm")).is_ok_and(|c| c.trim() == "control"))
        .expect("a thread named control");
    let stat = std::fs::read_to_string(control.join("stat")).unwrap();
    // Fields after the command name: field 3 (state) first, so rt_priority (40) and policy
    // (41) sit at 37 and 38.
    let fields: Vec<&str> = stat.rsplit_once(')').unwrap().1.split_whitespace().collect();
    assert_eq!((fields[37], fields[38]), ("20", "1"), "rt_priority 20, SCHED_FIFO: {stat}");
    assert!(gw.logged("control thread on SCHED_FIFO"));
    // And it still controls: a short path is tracked to its end.
    let path = r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 1, "y_m": 0}]}"#;
    submit(&gw, path).await;
    post(&gw, "/v1/arm").await;
    wait_for(&gw, Duration::from_secs(20), "the path to finish", |s| s["mode"] == "finished").await;
}

/// The HTTP operator's failsafe (`[operator_failsafe]`, 2 s, hold): heartbeats every 0.25 s
/// keep the rover tracking past the timeout; once they stop, a controlled stop brings it to
/// rest, counted in `/metrics`; a heartbeat clears it.
#[tokio::test(flavor = "multi_thread")]
async fn a_silent_http_operator_trips_the_failsafe_into_a_controlled_stop() {
    let text = config_text(&[]) + "\n[operator_failsafe]\ntimeout_s = 2.0\naction = \"hold\"\n";
    let gw = Gateway::start_with_text("operator-failsafe", &text);
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#;
    submit(&gw, line).await;
    assert_eq!(post(&gw, "/v1/operator/heartbeat").await.0, 200);
    assert_eq!(post(&gw, "/v1/arm").await.1["mode"], "tracking");
    for _ in 0..16 {
        tokio::time::sleep(Duration::from_millis(250)).await;
        let (status, body) = post(&gw, "/v1/operator/heartbeat").await;
        assert_eq!((status, body["mode"].as_str()), (200, Some("tracking")), "heard: {body}");
    }
    let s = wait_for(&gw, Duration::from_secs(10), "the stop after the silence", |s| {
        s["mode"] != "tracking" && f(s, "v_mps").abs() < 0.01
    })
    .await;
    assert_eq!(s["mode"], "armed", "held armed after the controlled stop: {s}");
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(metrics.contains("ugv_failsafes_total{source=\"operator\"} 1"), "{metrics}");
    assert!(gw.logged("failsafe: the operator fell silent"), "logged");
    assert_eq!(post(&gw, "/v1/operator/heartbeat").await.0, 200);
    let logged = std::time::Instant::now();
    while !gw.logged("failsafe: the operator is heard again") {
        assert!(logged.elapsed() < Duration::from_secs(10), "the clear is logged");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}
