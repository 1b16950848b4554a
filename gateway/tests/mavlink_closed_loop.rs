//! The gateway binary on `configs/mavlink.toml` against the MAVLink sim rover over UDP
//! loopback: the spiral with the improved I&I law, tracked to under 1 cm after 20 s with the
//! friction estimates at the rover's true τd; and a pymavlink ground station arming through the
//! gateway an autopilot that is still coming up, then refuses, then disarms itself.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::time::Duration;

use common::*;
use ugv_mavlink::LinkSettings;
use ugv_mavlink::rover::{self, RoverSettings};

/// The sim rover on `udpin:127.0.0.1:port` with the paper's vehicle and τd = (5, 5).
fn sim_rover(port: u16) -> (std::sync::Arc<rover::RoverHandle>, std::thread::JoinHandle<()>) {
    coming_up_rover(port, 0.0)
}

/// The same, answering mode and arm requests TEMPORARILY_REJECTED for `ready_after_s`.
fn coming_up_rover(
    port: u16,
    ready_after_s: f64,
) -> (std::sync::Arc<rover::RoverHandle>, std::thread::JoinHandle<()>) {
    let link = LinkSettings {
        address: format!("udpin:127.0.0.1:{port}"),
        system_id: 1,
        component_id: 1,
        signing: None,
    };
    rover::spawn(RoverSettings { ready_after_s, ..RoverSettings::shipped(link) })
}

#[tokio::test(flavor = "multi_thread")]
async fn the_spiral_over_mavlink_tracks_to_under_a_centimetre() {
    let port = free_udp_port();
    let (rover, _thread) = sim_rover(port);
    let gw = Gateway::start_with_text("mavlink", &mavlink_config(port, free_udp_port()));
    wait_for(&gw, Duration::from_secs(5), "the first ticks", |s| s["ticks"].as_f64() > Some(10.0))
        .await;
    // Until the rover's first HEARTBEAT the arm is refused (409, nothing latched).
    track_spiral(&gw, Duration::from_secs(5), 20.0).await;
    // Over the next two seconds every sample is under 1 cm and the estimates average τd.
    let Settled { worst_m, mean_estimate_nm, .. } = settled(&gw).await;
    println!(
        "MAVLink spiral: worst |xe|, |ye| over 20–22 s = {:.2} mm, mean τ̂d = {mean_estimate_nm:?}",
        worst_m * 1e3
    );
    assert!(worst_m < 0.01, "worst |xe|, |ye| after 20 s: {worst_m} m");
    for (i, m) in mean_estimate_nm.iter().enumerate() {
        assert!((m - 5.0).abs() < 0.5, "mean τ̂d{} = {m}, the rover's τd is 5", i + 1);
    }
    // The rover falls silent: the back end's 0.1 s state timeout stops it and the gateway
    // latches Fault with zero torque.
    rover.silent.store(true, std::sync::atomic::Ordering::Release);
    let s = wait_for(&gw, Duration::from_secs(2), "Fault after the rover falls silent", |s| {
        s["mode"] == "fault"
    })
    .await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]), "{s}");
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(state(&gw).await["mode"], "fault", "latched");
    rover.stop.store(true, std::sync::atomic::Ordering::Release);
}

/// A sim rover and a gateway driving it with the `velocity-px4` profile.
fn velocity_px4_gateway(name: &str) -> (std::sync::Arc<rover::RoverHandle>, Gateway) {
    let port = free_udp_port();
    let (rover, _thread) = sim_rover(port);
    // The gateway's own state watchdog at 0.3 s (the back end keeps its 0.1 s): two of
    // these tests and two sim rovers share two cores, and a clean-clone run once saw a
    // stall past 0.1 s latch StaleState mid-spiral.
    let config = mavlink_config(port, free_udp_port())
        .replace("profile = \"actuator\"", "profile = \"velocity-px4\"")
        .replacen("\nstate_timeout_s = 0.1\n", "\nstate_timeout_s = 0.3\n", 1);
    assert!(config.contains("velocity-px4") && config.contains("\nstate_timeout_s = 0.3\n"));
    (rover, Gateway::start_with_text(name, &config))
}

/// The `velocity-px4` profile: the gateway runs only the kinematic loop and streams
/// (vd, ωd); the rover's own PI loop turns them into torque. The gateway commands no torque
/// and estimates nothing, and the spiral is still tracked.
#[tokio::test(flavor = "multi_thread")]
async fn the_velocity_profile_tracks_with_the_kinematic_loop_alone() {
    let (rover, gw) = velocity_px4_gateway("mavlink-velocity");
    let s = track_spiral(&gw, Duration::from_secs(5), 15.0).await;
    let (xe, ye) = (f(&s, "xe_m"), f(&s, "ye_m"));
    println!("velocity-px4 spiral after 15 s: xe {:.2} mm, ye {:.2} mm", xe * 1e3, ye * 1e3);
    assert_eq!(s["mode"], "tracking", "{s}");
    assert!(xe.abs() < 0.01 && ye.abs() < 0.01, "xe {xe}, ye {ye}");
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]), "no torque from the gateway: {s}");
    assert_eq!(s["estimate_nm"], serde_json::json!([0.0, 0.0]), "the dynamic loop is idle: {s}");
    rover.stop.store(true, std::sync::atomic::Ordering::Release);
}

/// An autopilot that stops obeying (it keeps acting on its last setpoint): the rover drifts
/// off the spiral, and the gateway's tracking limits end it in a controlled stop and a
/// latched `tracking_error` fault — not `finished` metres away.
#[tokio::test(flavor = "multi_thread")]
async fn an_autopilot_that_ignores_setpoints_ends_in_a_tracking_error_fault() {
    let (rover, gw) = velocity_px4_gateway("mavlink-disobedient");
    let s = track_spiral(&gw, Duration::from_secs(5), 5.0).await;
    assert_eq!(s["mode"], "tracking", "{s}");
    rover.disobedient.store(true, std::sync::atomic::Ordering::Release);
    let s = wait_for(&gw, Duration::from_secs(20), "the tracking-error fault", |s| {
        s["mode"] == "fault"
    })
    .await;
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(metrics.contains("ugv_faults_total{reason=\"tracking_error\"} 1"), "{metrics}");
    assert!(gw.logged("reason=TrackingError"), "{s}");
    rover.stop.store(true, std::sync::atomic::Ordering::Release);
}

/// `tests/mavlink/arm_acks.py`: the ARM_DISARM COMMAND_ACKs a pymavlink station got.
fn arm_acks(gcs_port: u16) -> serde_json::Value {
    let out = std::process::Command::new(python())
        .arg(workspace().join("tests/mavlink/arm_acks.py"))
        .arg(format!("--link=udpout:127.0.0.1:{gcs_port}"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "arm_acks.py: {text}{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(text.lines().last().unwrap()).unwrap()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_ground_station_arm_is_in_progress_until_the_autopilot_answers_and_its_own_disarm_faults()
{
    let (rover_port, gcs_port) = (free_udp_port(), free_udp_port());
    let (rover, _thread) = coming_up_rover(rover_port, 2.5);
    let config = mavlink_config(rover_port, gcs_port)
        .replace("# set_mode = 6 ", "set_mode = 15")
        .replace("state_timeout_s = 0.1", "state_timeout_s = 0.3");
    assert!(config.contains("set_mode = 15"));
    let gw = Gateway::start_with_text("mavlink-arm-acks", &config);
    wait_for(&gw, Duration::from_secs(5), "a state from the rover", |s| {
        // A 503 "starting" (no tick yet) has no ticks: keep waiting.
        s["ticks"].as_f64().is_some_and(|t| t > 0.0)
    })
    .await;
    // Right after start: IN_PROGRESS (5) while the rover is coming up, then ACCEPTED (0).
    let r = arm_acks(gcs_port);
    println!("arm while the autopilot comes up: {r}");
    assert_eq!(r["acks"], serde_json::json!([5, 0]), "{r}");
    let s = state(&gw).await;
    assert_eq!(
        (&s["mode"], &s["arm_pending"]),
        (&serde_json::json!("armed"), &serde_json::json!(false)),
        "{s}"
    );
    let what = "the autopilot's mode in the state";
    let s = wait_for(&gw, Duration::from_secs(3), what, |s| s["vehicle_mode"] == 15).await;
    assert_eq!(s["backend"], "mavlink", "{s}");
    // The autopilot disarms itself: a classified fault, said on the ground-station link.
    rover.disarm_itself.store(true, std::sync::atomic::Ordering::Release);
    let s = wait_for(&gw, Duration::from_secs(3), "the fault", |s| s["mode"] == "fault").await;
    assert_eq!(
        s["latched"],
        serde_json::json!({"reason": "backend", "fault": "vehicle_disarmed"}),
        "{s}"
    );
    assert_eq!(post(&gw, "/v1/reset").await.0, 200);
    // An autopilot that refuses: IN_PROGRESS, then DENIED (2) and a STATUSTEXT, never ACCEPTED.
    rover.refuse_arm.store(true, std::sync::atomic::Ordering::Release);
    let r = arm_acks(gcs_port);
    println!("arm refused by the autopilot: {r}");
    assert_eq!(r["acks"], serde_json::json!([5, 2]), "{r}");
    assert!(r["texts"].to_string().contains("arming failed"), "{r}");
    let s = state(&gw).await;
    assert_eq!(
        s["latched"],
        serde_json::json!({"reason": "backend", "fault": "arm_refused"}),
        "{s}"
    );
    rover.stop.store(true, std::sync::atomic::Ordering::Release);
}

/// A MAVLink back-end thread that panics while the rover tracks (the `--inject-panic` test
/// hook, 6 s after start): the rover stops with a latched fault and no setpoint asks for
/// motion any more, the panic is counted, and the part stays degraded (it is not restarted:
/// the link is the control's). Returns the latched fault, with the rover's handle.
async fn back_end_thread_panics(
    part: &str,
) -> (serde_json::Value, std::sync::Arc<rover::RoverHandle>, Gateway) {
    let port = free_udp_port();
    let (rover, _thread) = sim_rover(port);
    let text = mavlink_config(port, free_udp_port());
    let panic_at = format!("{part}:6");
    let gw = Gateway::start_with(part, &text, &["--inject-panic", &panic_at], &[]);
    track_spiral(&gw, Duration::from_secs(5), 2.0).await;
    let s = wait_for(&gw, Duration::from_secs(15), "the fault", |s| s["mode"] == "fault").await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]), "{s}");
    assert_eq!(s["degraded"], serde_json::json!([part]), "{s}");
    assert_eq!(failures(&gw, part).await, Some(1));
    assert!(gw.logged(&format!("panic in thread '{part}'")));
    tokio::time::sleep(Duration::from_millis(300)).await;
    let moving = rover.moving_setpoints.load(std::sync::atomic::Ordering::Acquire);
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let later = rover.moving_setpoints.load(std::sync::atomic::Ordering::Acquire);
    assert_eq!(moving, later, "setpoints asking for motion after the fault");
    (s["latched"].clone(), rover, gw)
}

#[tokio::test(flavor = "multi_thread")]
async fn a_mavlink_receive_thread_that_panics_stops_the_rover() {
    let (latched, rover, _gw) = back_end_thread_panics("mavlink-rx").await;
    // No state comes: the back end's own state timeout or the gateway's watchdog, first.
    assert!(latched["reason"] == "stale_state" || latched["fault"] == "state_timeout", "{latched}");
    rover.stop.store(true, std::sync::atomic::Ordering::Release);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_mavlink_send_thread_that_panics_stops_the_rover() {
    let (latched, rover, gw) = back_end_thread_panics("mavlink-tx").await;
    assert_eq!((&latched["reason"], &latched["fault"]), (&"backend".into(), &"link_lost".into()));
    // The state still comes: the rover is seen coming to rest.
    wait_for(&gw, Duration::from_secs(10), "the rover at rest", |s| f(s, "v_mps").abs() < 0.02)
        .await;
    rover.stop.store(true, std::sync::atomic::Ordering::Release);
}
