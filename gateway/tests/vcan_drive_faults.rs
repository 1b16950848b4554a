//! When something dies on the CAN side, the rover stops: the gateway binary and `ugv-plant`
//! (two emulated ODrive axes with their watchdogs) on vcan0, measured on the bus from the
//! plant's ground truth (0x7F0 x, y; 0x7F1 θ, v; 0x7F2 applied motor torques). Run by
//! `tests/vcan/run.sh`; plain `cargo test` skips it as ignored.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;
mod vcan_bus;

use std::process::Command;
use std::sync::Arc;
use std::time::Duration;

use ugv_backend::Lock;

use common::*;
use vcan_bus::*;

fn env(name: &str) -> String {
    std::env::var(name).unwrap_or_else(|_| panic!("{name}: set by tests/vcan/run.sh"))
}

fn plant(args: &[&str]) -> Reaper {
    let iface = env("UGV_VCAN");
    // Encoder estimates at the tick rate unless the test sets them.
    let mut all = vec!["--iface", &iface];
    if !args.contains(&"--encoder-hz") {
        all.extend(["--encoder-hz", "500"]);
    }
    all.extend_from_slice(args);
    Reaper(Command::new(env("UGV_PLANT")).args(&all).spawn().unwrap())
}

fn f32_at(d: &[u8], i: usize) -> f64 {
    f64::from(f32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]]))
}

/// The torques of our Set_Input_Torque frames (nodes 0 and 1) among `frames`.
fn our_torques(frames: &[(f64, u16, Vec<u8>)]) -> Vec<f32> {
    let ours = frames.iter().filter(|(_, id, _)| *id == 0x00E || *id == 0x02E);
    ours.map(|(_, _, d)| torque(d)).collect()
}

/// The motor torques the plant applied (its ground truth, 0x7F2) among `frames`.
fn applied_torques(frames: &[(f64, u16, Vec<u8>)]) -> Vec<[f64; 2]> {
    let applied = frames.iter().filter(|(_, id, _)| *id == 0x7F2);
    applied.map(|(_, _, d)| [f32_at(d, 0), f32_at(d, 4)]).collect()
}

/// A line at 0.8 m/s, armed; returns once the rover drives.
async fn drive(gw: &Gateway) {
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.8, "duration_s": 120}"#;
    submit(gw, line).await;
    arm_when_ready(gw, Duration::from_secs(10)).await;
    wait_for(gw, Duration::from_secs(20), "driving", |s| f(s, "v_mps") > 0.6).await;
}

/// candump on the bus, a plant started with `plant_args`, and a gateway driving a line over it.
struct Rig {
    gw: Gateway,
    plant: Reaper,
    capture: Arc<Lock<Vec<String>>>,
    _dump: Reaper,
}

impl Rig {
    async fn driving(name: &str, plant_args: &[&str]) -> Rig {
        Rig::driving_on(name, plant_args, &config(&env("UGV_VCAN")), &[]).await
    }

    /// The same with the gateway on `config_text`, with `gateway_args`.
    async fn driving_on(
        name: &str,
        plant_args: &[&str],
        config_text: &str,
        gateway_args: &[&str],
    ) -> Rig {
        let iface = env("UGV_VCAN");
        let (dump, capture) = candump(&iface);
        let plant = plant(plant_args);
        std::thread::sleep(Duration::from_millis(500));
        let gw = Gateway::start_with(name, config_text, gateway_args, &[]);
        drive(&gw).await;
        Rig { gw, plant, capture, _dump: Reaper(dump) }
    }

    /// The capture from line `from` on, parsed, once candump caught up `settle` from now.
    async fn frames_since(&self, from: usize, settle: Duration) -> Vec<(f64, u16, Vec<u8>)> {
        caught_up(&self.capture, settle).await[from..].iter().filter_map(|l| parse(l)).collect()
    }

    fn captured(&self) -> usize {
        self.capture.lock().len()
    }
}

/// The vcan config with feedback and state timeouts of `seconds`, for tests that silence the
/// bus.
fn loose_timeouts(iface: &str, seconds: f64) -> String {
    let text = config(iface)
        .replace("feedback_timeout_s = 0.35", &format!("feedback_timeout_s = {seconds:?}"))
        .replace("state_timeout_s = 0.5", &format!("state_timeout_s = {seconds:?}"));
    assert!(text.contains(&format!("feedback_timeout_s = {seconds:?}")));
    text
}

/// What the plant's ground truth says after the gateway died.
struct AfterKill {
    /// From our last torque frame to the first truth frame with both torques zero, s.
    torque_zero_after_s: Option<f64>,
    /// Speed at the end of the capture (2.5 s after the kill), m/s.
    final_speed_mps: f64,
    /// Distance the rover covered from the kill to the end of the capture, m.
    rolled_m: f64,
}

fn after_kill(lines: &[String]) -> AfterKill {
    let frames: Vec<_> = lines.iter().filter_map(|l| parse(l)).collect();
    let killed = frames
        .iter()
        .rev()
        .find(|(_, id, _)| *id == 0x00E || *id == 0x02E)
        .expect("our torque frames")
        .0;
    let later = || frames.iter().filter(move |(t, _, _)| *t > killed);
    let torque_zero_after_s = later()
        .find(|(_, id, d)| *id == 0x7F2 && f32_at(d, 0) == 0.0 && f32_at(d, 4) == 0.0)
        .map(|(t, _, _)| t - killed);
    let final_speed_mps =
        later().rfind(|(_, id, _)| *id == 0x7F1).map(|(_, _, d)| f32_at(d, 4)).unwrap();
    let xy: Vec<(f64, f64)> = later()
        .filter(|(_, id, _)| *id == 0x7F0)
        .map(|(_, _, d)| (f32_at(d, 0), f32_at(d, 4)))
        .collect();
    let rolled_m = xy.windows(2).map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)).sum();
    AfterKill { torque_zero_after_s, final_speed_mps, rolled_m }
}

/// SIGKILLs a gateway while the rover drives over a plant started with `plant_args`, and
/// reads the 2.5 s after from the bus; the plant is returned still running.
async fn kill_while_driving(plant_args: &[&str]) -> (AfterKill, Reaper) {
    let mut rig = Rig::driving("vcan-kill", plant_args).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    rig.gw.kill();
    tokio::time::sleep(Duration::from_millis(2500)).await;
    (after_kill(&rig.capture.lock()), rig.plant)
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn a_killed_gateway_leaves_the_drives_to_their_watchdogs() {
    // The plant's default: watchdog on, 0.1 s (configs/vcan.toml's drive settings).
    let (w, plant_with) = kill_while_driving(&[]).await;
    drop(plant_with);
    println!(
        "vcan: SIGKILL with the drive watchdog (0.1 s): torque zero {:.1} ms after our last frame, rolled {:.3} m, speed 2.5 s later {:.4} m/s",
        w.torque_zero_after_s.unwrap_or(f64::NAN) * 1e3,
        w.rolled_m,
        w.final_speed_mps
    );
    let zero = w.torque_zero_after_s.expect("the drives stopped applying torque");
    // The timeout, plus one truth period (10 ms) and a TCG stall's worth.
    assert!(zero <= 0.1 + 0.06, "torque zero only {zero} s after the gateway died");
    assert!(w.final_speed_mps.abs() < 0.01, "still moving at {} m/s", w.final_speed_mps);

    // The same without the drive watchdog: the runaway it prevents.
    let (wo, plant_without) = kill_while_driving(&["--no-watchdog"]).await;
    println!(
        "vcan: SIGKILL without the drive watchdog: rolled {:.3} m, speed 2.5 s later {:.3} m/s",
        wo.rolled_m, wo.final_speed_mps
    );
    assert_eq!(wo.torque_zero_after_s, None, "without a watchdog the last torque stays");
    assert!(wo.final_speed_mps > 0.3, "{} m/s", wo.final_speed_mps);
    assert!(wo.rolled_m > 4.0 * w.rolled_m.max(0.1), "{} m vs {} m", wo.rolled_m, w.rolled_m);

    // A gateway that starts while the axes still drive puts them idle.
    let iface = env("UGV_VCAN");
    let (dump, capture) = candump(&iface);
    let gw = Gateway::start_with_text("vcan-restart", &config(&iface));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let lines = capture.lock().clone();
    let frames: Vec<_> = lines.iter().filter_map(|l| parse(l)).collect();
    let last_heartbeats: Vec<u8> = [0x001u16, 0x021]
        .iter()
        .map(|hb| frames.iter().rev().find(|(_, id, _)| id == hb).expect("heartbeats").2[4])
        .collect();
    assert_eq!(last_heartbeats, [1, 1], "both axes idle after the gateway started");
    let torque = frames.iter().rev().find(|(_, id, _)| *id == 0x7F2).unwrap();
    assert_eq!((f32_at(&torque.2, 0), f32_at(&torque.2, 4)), (0.0, 0.0));
    assert_eq!(state(&gw).await["mode"], "disarmed");
    drop((Reaper(dump), plant_without));
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn a_drive_that_drops_out_faults_and_gets_no_torque_until_reset_and_arm() {
    let iface = env("UGV_VCAN");
    // Feedback and state timeouts of 3 s: a plant restart under TCG (a new process) took
    // longer than the shipped 0.35 s once and about 1 s another time, which made it a lost
    // link instead.
    const TIMEOUT_S: f64 = 3.0;
    let mut rig =
        Rig::driving_on("vcan-dropout", &[], &loose_timeouts(&iface, TIMEOUT_S), &[]).await;

    // The plant restarts within the feedback timeout: its axes come back idle.
    let before = rig.captured();
    rig.plant.0.kill().unwrap();
    rig.plant = plant(&[]);
    let gw = &rig.gw;
    let s = wait_for(gw, Duration::from_secs(5), "the fault", |s| s["mode"] == "fault").await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]));
    let frames = rig.frames_since(before, Duration::from_millis(300)).await;
    assert!(gw.logged("AxisIdle"), "classified as an axis that left closed loop");
    let idle_heartbeat = frames
        .iter()
        .find(|(_, id, d)| (*id == 0x001 || *id == 0x021) && d[4] == 1)
        .expect("the restarted plant's idle heartbeat");
    let estop = frames
        .iter()
        .find(|(t, id, _)| *t >= idle_heartbeat.0 && (*id == 0x002 || *id == 0x022))
        .expect("our Estop after the idle heartbeat");
    let took = estop.0 - idle_heartbeat.0;
    println!("vcan: plant restarted idle: its first heartbeat → our Estop {:.1} ms", took * 1e3);
    // The idle heartbeat stopped it, not the lost link: our Estop came before the old
    // plant's silence reached the (loose) feedback timeout.
    // The old plant's frames may all precede `before` (candump kept up): the whole capture.
    let all = rig.frames_since(0, Duration::ZERO).await;
    let old_plant_last = all
        .iter()
        .filter(|(t, id, _)| *t < idle_heartbeat.0 && matches!(*id, 0x009 | 0x029))
        .map(|(t, _, _)| *t)
        .fold(f64::NEG_INFINITY, f64::max);
    let silent = estop.0 - old_plant_last;
    println!("vcan: the old plant's last encoder frame → our Estop {:.0} ms", silent * 1e3);
    assert!(silent < TIMEOUT_S, "our Estop {silent} s after the old plant fell silent");

    // Someone puts both axes back in closed loop from outside: no torque from us.
    for node in [0u16, 1] {
        for (cmd, data) in [(0x18, ""), (0x0B, "0100000001000000"), (0x07, "08000000")] {
            let frame = format!("{:03X}#{data}", node << 5 | cmd);
            assert!(Command::new("cansend").args([&iface, &frame]).status().unwrap().success());
        }
    }
    let before = rig.captured();
    let frames = rig.frames_since(before, Duration::from_millis(1000)).await;
    let ours = our_torques(&frames);
    assert!(ours.len() > 100 && ours.iter().all(|t| *t == 0.0), "our torques: {ours:?}");
    let applied = applied_torques(&frames);
    assert!(applied.len() > 10);
    assert!(applied.iter().all(|t| *t == [0.0, 0.0]), "{applied:?}");
    let speed = frames.iter().filter(|(_, id, _)| *id == 0x7F1).map(|(_, _, d)| f32_at(d, 4).abs());
    assert!(speed.fold(0.0, f64::max) < 0.05, "the rover moved while faulted");
    assert_eq!(state(gw).await["mode"], "fault", "still latched");

    // The operator resets and arms: tracking again.
    rearm(gw).await;
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn bad_values_estops_and_slow_feedback_are_handled_at_the_edge() {
    let iface = env("UGV_VCAN");
    let rig = Rig::driving("vcan-edge", &[]).await;
    let gw = &rig.gw;

    // One encoder frame with a NaN velocity (node 1): rejected before odometry, counted, fatal.
    assert!(
        Command::new("cansend").args([&iface, "029#000000000000C07F"]).status().unwrap().success()
    );
    let s = wait_for(gw, Duration::from_secs(5), "the fault", |s| s["mode"] == "fault").await;
    assert!(f(&s, "x_m").is_finite() && f(&s, "v_mps").is_finite(), "{s}");
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(gw.logged("BadValue"), "classified as a bad value");
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert_eq!(ugv_gateway::service::telemetry::metric(&metrics, "ugv_link_bad_values_total"), 1.0);
    // The source stopped sending them: reset, arm and track work again.
    rearm(gw).await;
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let s = state(gw).await;
    assert_eq!(s["mode"], "tracking", "{s}");
    assert!(f(&s, "xe_m").abs() < 0.05, "{s}");

    // POST /v1/estop reaches the drives: their own Estop, latched until reset.
    let before = rig.captured();
    assert_eq!(post(gw, "/v1/estop").await.1["mode"], "e_stopped");
    // Our Estops, then a heartbeat of each drive after them.
    let estops = frames_with(&rig.capture, before, &[0x002, 0x022], Duration::from_secs(3)).await;
    let ids: Vec<u16> = estops.iter().map(|p| p.1).collect();
    assert!(ids.contains(&0x002) && ids.contains(&0x022), "our Estop to both drives");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let frames =
        frames_with(&rig.capture, before + estops.len(), &[0x001, 0x021], Duration::from_secs(3))
            .await;
    let latched = |id: u16| {
        let error = |d: &[u8]| u32::from_le_bytes([d[0], d[1], d[2], d[3]]);
        frames.iter().rev().find(|(_, i, _)| *i == id).is_some_and(|(_, _, d)| error(d) != 0)
    };
    assert!(latched(0x001) && latched(0x021), "both drives report the Estop error");
    rearm(gw).await;
    drop(rig);

    // Encoder estimates at 50 Hz: arming is refused, with the reason.
    let slow = plant(&["--encoder-hz", "50"]);
    std::thread::sleep(Duration::from_millis(500));
    let gw = Gateway::start_with_text("vcan-slow", &config(&iface));
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let (status, body) = post(&gw, "/v1/arm").await;
    assert_eq!(status, 409, "{body}");
    assert!(body["detail"].as_str().unwrap().contains("too slow"), "{body}");
    drop(slow);
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn a_blocked_wheel_ends_in_a_controlled_stop_and_a_latched_fault() {
    // The right wheel blocks 8 s after the plant starts: by then the rover drives. The law
    // then asks the blocked wheel for more than its motor has: either the saturation share
    // (`diverged`, after about 1.4 s of it) or the tracking error (1 m for 1 s) trips first,
    // by the VM's timing; either way a braking stop, then zero torque and one fault.
    let rig = Rig::driving("vcan-stall", &["--stall-wheel", "right:8"]).await;
    let gw = &rig.gw;
    let s = wait_for(gw, Duration::from_secs(30), "the fault", |s| s["mode"] == "fault").await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]));
    let reason = s["latched"]["reason"].as_str().unwrap().to_string();
    assert!(["diverged", "tracking_error"].contains(&reason.as_str()), "{s}");
    tokio::time::sleep(Duration::from_millis(200)).await;
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    let line = format!("ugv_faults_total{{reason=\"{reason}\"}} 1");
    assert!(metrics.contains(&line), "{metrics}");
}

/// Our torque frames cannot reach the drives for 150 ms (every send fails, as if the gateway
/// had stalled): their 0.1 s watchdogs expire, and what their heartbeats then say is a
/// classified fault; reset and arm bring them back. The gateway's feedback and state
/// timeouts are 1 s here: the drop silences the plant too, and with tc's own time under TCG
/// and the 10 Hz heartbeat the gap reaches ~0.5 s.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn drives_whose_watchdogs_expired_are_a_classified_fault_that_reset_recovers() {
    let iface = env("UGV_VCAN");
    let rig = Rig::driving_on("vcan-watchdog", &[], &loose_timeouts(&iface, 1.0), &[]).await;
    let gw = &rig.gw;
    tokio::time::sleep(Duration::from_millis(500)).await;
    sends_fail(&iface, true);
    std::thread::sleep(Duration::from_millis(150));
    sends_fail(&iface, false);
    let s =
        wait_for(gw, Duration::from_secs(5), "the watchdog fault", |s| s["mode"] == "fault").await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]));
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(gw.logged("fault=Some(WatchdogExpired)"), "classified as the drives' watchdog");
    rearm(gw).await;
}

/// The CAN receive task panics while the rover drives (the `--inject-panic` test hook, 10 s
/// after start: by then it drives). It is a part the control needs and is not restarted: the
/// state stops, the state watchdog latches `stale_state` and the drives get zero torque, and
/// the part is counted and stays degraded in `/healthz`.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn a_can_receive_task_that_panics_stops_the_rover_and_stays_degraded() {
    let text = config(&env("UGV_VCAN"));
    let panic_at = ["--inject-panic", "can-receive:10"];
    let rig = Rig::driving_on("vcan-receive-panic", &[], &text, &panic_at).await;
    let gw = &rig.gw;
    let s = wait_for(gw, Duration::from_secs(30), "the fault", |s| s["mode"] == "fault").await;
    assert_eq!(s["latched"]["reason"], "stale_state", "{s}");
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]), "{s}");
    assert_eq!(s["degraded"], serde_json::json!(["can-receive"]), "{s}");
    assert!(gw.logged("panic in thread 'can-receive'"));
    let before = rig.captured();
    let frames = rig.frames_since(before, Duration::from_millis(1000)).await;
    let ours = our_torques(&frames);
    assert!(ours.iter().all(|t| *t == 0.0), "our torques after the fault: {ours:?}");
    let applied = applied_torques(&frames);
    assert!(!applied.is_empty() && applied.iter().all(|t| *t == [0.0, 0.0]), "{applied:?}");
    let health = get_json(gw, "/healthz").await;
    assert_eq!(
        (&health["status"], &health["degraded"]),
        (&"degraded".into(), &serde_json::json!(["can-receive"])),
        "{health}"
    );
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert!(metrics.contains("ugv_part_failures_total{part=\"can-receive\"} 1"), "{metrics}");
    println!(
        "vcan: can-receive panicked: {} of our torque frames after the fault, all zero",
        ours.len()
    );
}
