//! The vehicle envelope and the tracking limits on the gateway binary over its embedded
//! simulator: requests above the platform's limits are 422 naming the field and the cap, a
//! queued path that does not start where the one before it ends is refused, and a rover pushed past its top
//! speed ends in a controlled stop and a latched `envelope` fault. (The tracking limits are
//! tested where a vehicle can be held back: a blocked wheel on vcan, an autopilot that
//! ignores its setpoints over MAVLink.)

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::time::Duration;

use common::*;

const NO_ZENOH: (&str, &str) = ("[zenoh]\nenabled = true", "[zenoh]\nenabled = false");

#[tokio::test(flavor = "multi_thread")]
async fn request_limits_above_the_envelope_are_refused_naming_field_and_cap() {
    let gw = Gateway::start("envelope-422", &[NO_ZENOH]);
    let path = |limits: &str| {
        format!(
            r#"{{"kind": "waypoints", "points": [{{"x_m": 0, "y_m": 0}}, {{"x_m": 3, "y_m": 0}}], "limits": {limits}}}"#
        )
    };
    for (limits, field) in [
        (r#"{"max_speed_mps": 1e308}"#, "limits.max_speed_mps"),
        (r#"{"max_speed_mps": 100}"#, "limits.max_speed_mps"),
        (r#"{"max_angular_rate_radps": 10}"#, "limits.max_angular_rate_radps"),
        (r#"{"max_accel_mps2": 50}"#, "limits.max_accel_mps2"),
    ] {
        let (status, body) = post_json(&gw, "/v1/trajectories", &path(limits)).await;
        assert_eq!((status, body["field"].as_str()), (422, Some(field)), "{limits}: {body}");
        assert!(body["detail"].as_str().unwrap().contains("limits.envelope."), "{body}");
    }
    let fast = r#"{"kind": "primitive", "shape": "line", "speed_mps": 30, "duration_s": 5}"#;
    let (status, body) = post_json(&gw, "/v1/trajectories", fast).await;
    assert_eq!((status, body["field"].as_str()), (422, Some("speed_mps")), "{body}");
    // At the caps themselves: accepted.
    let (status, body) =
        post_json(&gw, "/v1/trajectories", &path(r#"{"max_speed_mps": 2.0}"#)).await;
    assert_eq!(status, 201, "{body}");
}

/// A queued path starts where the one before it ends: one that starts elsewhere is refused
/// when it is queued, naming that point (not accepted, then dropped when its turn comes), and
/// one that starts "from the current pose" is planned from there, whatever the rover's pose
/// when it was queued.
#[tokio::test(flavor = "multi_thread")]
async fn a_queued_path_starts_where_the_one_before_it_ends() {
    let gw = Gateway::start("envelope-queue", &[NO_ZENOH]);
    let first =
        r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 1.5, "y_m": 0}]}"#;
    let far = r#"{"kind": "waypoints", "points": [{"x_m": 6.5, "y_m": 0}, {"x_m": 8, "y_m": 0}]}"#;
    let on = r#"{"kind": "waypoints", "points": [{"x_m": 2.5, "y_m": 1}], "start_from_current_pose": true}"#;
    submit(&gw, first).await;
    let (status, body) = post_json(&gw, "/v1/trajectories?mode=queue", far).await;
    assert_eq!((status, &body["error"]), (409, &"start_too_far".into()), "{body}");
    let detail = body["detail"].as_str().unwrap();
    assert!(detail.contains("where the trajectory before it ends (1.500, 0.000)"), "{detail}");
    let (status, body) = post_json(&gw, "/v1/trajectories?mode=queue", on).await;
    assert_eq!((status, body["queued"].as_bool()), (201, Some(true)), "{body}");
    arm_when_ready(&gw, Duration::from_secs(5)).await;
    let mut fastest = 0.0f64;
    let s = wait_for(&gw, Duration::from_secs(30), "the end of the queue", |s| {
        fastest = fastest.max(s["v_mps"].as_f64().unwrap_or(0.0).abs());
        s["mode"] == "finished"
    })
    .await;
    let miss = (f(&s, "x_m") - 2.5).hypot(f(&s, "y_m") - 1.0);
    assert!(miss < 0.02, "{miss} m from the end of the queued path: {s}");
    assert!(fastest < 1.05, "fastest {fastest} m/s on a 1 m/s path");
    assert!(!gw.logged("reason=StartTooFar"), "nothing was dropped");
}

/// A line at 0.8 m/s on the embedded simulator whose true τd steps to `tau_d` per wheel
/// at 3 s; the state once the gateway latched its fault, and whether a controlled stop (the
/// reference braking) came first.
async fn line_with_a_friction_step(
    name: &str,
    tau_d: &str,
    edit: (&str, &str),
) -> (Gateway, serde_json::Value, bool) {
    let step = format!("step_tau_d_nm = [{tau_d}, {tau_d}]");
    let gw = Gateway::start(
        name,
        &[
            NO_ZENOH,
            ("# step_time_s = 10.0", "step_time_s = 3.0"),
            ("# step_tau_d_nm = [-10.0, -1.0]", &step),
            edit,
        ],
    );
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.8, "duration_s": 30}"#;
    submit(&gw, line).await;
    arm_when_ready(&gw, Duration::from_secs(5)).await;
    let mut stopping_seen = false;
    let s = wait_for(&gw, Duration::from_secs(20), "the fault", |s| {
        stopping_seen |= s["mode"] == "tracking" && f(s, "vr_mps") < 0.7 && f(s, "t_s") > 3.0;
        s["mode"] == "fault"
    })
    .await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]), "{s}");
    let (status, body) = post(&gw, "/v1/arm").await;
    assert_eq!(status, 409, "latched until reset: {body}");
    (gw, s, stopping_seen)
}

async fn faults_by(gw: &Gateway, reason: &str) -> f64 {
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    let line = format!("ugv_faults_total{{reason=\"{reason}\"}} ");
    metrics.lines().find_map(|l| l.strip_prefix(&line)).unwrap().parse().unwrap()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_rover_pushed_beyond_its_top_speed_ends_in_an_envelope_fault() {
    // +500 N·m per wheel, far beyond the 15 N·m motors: a runaway no torque can hold. With
    // the estimates unbounded, what trips is the envelope; the stop brakes, then latches.
    let unbounded = ("estimate_bound_nm = [200.0, 50.0]", "estimate_bound_nm = [1e4, 1e4]");
    let (gw, s, stopping_seen) =
        line_with_a_friction_step("envelope-speed", "500.0", unbounded).await;
    assert!(stopping_seen, "a controlled stop came before the fault: {s}");
    assert_eq!(faults_by(&gw, "envelope").await, 1.0);
    assert_eq!(faults_by(&gw, "diverged").await, 0.0);
    assert_eq!(faults_by(&gw, "tracking_error").await, 0.0);
}

#[tokio::test(flavor = "multi_thread")]
async fn an_estimate_driven_to_its_bound_ends_in_a_diverged_fault_after_braking() {
    // The same push with the shipped bounds: the yaw estimate reaches its 50 N·m bound
    // within a few samples, long before the envelope's grace, and that is divergence. The
    // rover brakes without the adaptive law, then the fault latches with zero torque.
    let shipped = ("estimate_bound_nm = [200.0, 50.0]", "estimate_bound_nm = [200.0, 50.0]");
    let (gw, s, stopping_seen) = line_with_a_friction_step("diverged", "500.0", shipped).await;
    assert!(stopping_seen, "a braking stop came before the fault: {s}");
    assert_eq!(s["latched"]["reason"], "diverged", "{s}");
    assert_eq!(faults_by(&gw, "diverged").await, 1.0);
    assert_eq!(faults_by(&gw, "envelope").await, 0.0);
}

/// Every shipped path, tracked to its end on the embedded simulator, trips neither the
/// envelope nor the tracking limits of the shipped config.
#[tokio::test(flavor = "multi_thread")]
async fn every_shipped_path_is_tracked_to_its_end_without_tripping_a_limit() {
    let dir = workspace().join("configs/paths");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    assert!(files.len() >= 3, "{files:?}");
    let runs = files.iter().map(|file| async move {
        let name = file.file_stem().unwrap().to_string_lossy().into_owned();
        // Three gateways at once on two cores: a looser state timeout than the shipped
        // 0.1 s, since a stale state is not what this test is about.
        let loose = ("state_timeout_s = 0.1", "state_timeout_s = 0.5");
        let gw = Gateway::start(&format!("shipped-{name}"), &[NO_ZENOH, loose]);
        let body = std::fs::read_to_string(file).unwrap();
        let (status, info) = post_json(&gw, "/v1/trajectories", &body).await;
        assert_eq!(status, 201, "{name}: {info}");
        arm_when_ready(&gw, Duration::from_secs(5)).await;
        let within = Duration::from_secs_f64(f(&info, "duration_s") + 20.0);
        let s = wait_for(&gw, within, &format!("the end of {name}"), |s| {
            assert!(s["mode"] != "fault", "{name} tripped a limit: {s}");
            s["mode"] == "finished"
        })
        .await;
        assert_eq!(faults_by(&gw, "envelope").await + faults_by(&gw, "tracking_error").await, 0.0);
        println!(
            "{name}: finished after {:.1} s, |xe| {:.1e} m",
            f(&info, "duration_s"),
            f(&s, "xe_m").abs()
        );
    });
    futures::future::join_all(runs).await;
}
