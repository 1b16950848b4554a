//! The gateway binary itself on kernel CAN: `ugv-gateway --config configs/vcan.toml` against
//! `ugv-plant` (two emulated ODrive axes) on vcan0, with candump recording the bus. Run by
//! `tests/vcan/run.sh` (natively or in its QEMU VM), which sets `UGV_VCAN` and `UGV_PLANT`;
//! plain `cargo test` skips it as ignored.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;
mod vcan_bus;

use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use vcan_bus::*;

/// Prints (never asserts) what the capture says of the bus: frames per second against a
/// 1 Mbit/s bus's ~7 400 worst-case frames/s, and the age of the newest encoder frame when
/// each torque frame left (state in → torque out, including the wait for the next tick).
fn report_bus(lines: &[String]) {
    let frames: Vec<_> = lines.iter().filter_map(|l| parse(l)).collect();
    let (Some(first), Some(last)) = (frames.first(), frames.last()) else { return };
    let span = last.0 - first.0;
    let mut newest_encoder = None;
    let mut ages = Vec::new();
    for (t, id, _) in &frames {
        match id & 0x1F {
            0x09 => newest_encoder = Some(*t),
            0x0E => {
                if let Some(e) = newest_encoder {
                    ages.push(t - e);
                }
            }
            _ => {}
        }
    }
    ages.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        ages.get(((ages.len().max(1) - 1) as f64 * p) as usize).copied().unwrap_or(f64::NAN) * 1e3
    };
    println!(
        "vcan: bus {:.0} frames/s ({:.0} % of a 1 Mbit/s bus); encoder frame → torque frame p50 {:.2} ms, p99 {:.2} ms ({} samples)",
        frames.len() as f64 / span,
        frames.len() as f64 / span / 7400.0 * 100.0,
        pct(0.5),
        pct(0.99),
        ages.len()
    );
}

/// Prints (never asserts) the control tick's period jitter from the gateway's histogram.
async fn report_jitter(gw: &Gateway, rate_hz: u32) {
    use ugv_gateway::service::telemetry::{bucket_quantile, jitter_buckets, metric};
    let m = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    let b = jitter_buckets(&m);
    println!(
        "vcan: {rate_hz} Hz tick jitter p50 <= {:.0} us, p99 <= {:.0} us, max {:.0} us; {} overruns in {} ticks",
        bucket_quantile(&b, 0.5) * 1e6,
        bucket_quantile(&b, 0.99) * 1e6,
        metric(&m, "ugv_tick_jitter_max_seconds") * 1e6,
        metric(&m, "ugv_tick_overruns_total"),
        metric(&m, "ugv_ticks_total"),
    );
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn the_gateway_tracks_the_spiral_over_vcan_and_stops_on_estop_and_plant_loss() {
    let iface = std::env::var("UGV_VCAN").expect("UGV_VCAN");
    let plant_bin = std::env::var("UGV_PLANT").expect("UGV_PLANT: the ugv-plant binary");
    let (dump, capture) = candump(&iface);
    // Encoder estimates at the tick rate (500 Hz) rather than the plant's default 1 kHz: under
    // QEMU/TCG the halved load keeps the loop's overruns down. The true τd differs per
    // wheel and from the controller's initial estimate (0, 0).
    const TAU_D: [f64; 2] = [4.0, 6.0];
    let mut plant = Reaper(
        Command::new(&plant_bin)
            // The drive watchdog at 1 s: this run is 30 s long, and a TCG stall of the
            // gateway beyond the default 0.1 s expires it (vcan_drive_faults tests the 0.1 s).
            .args(["--iface", &iface, "--encoder-hz", "500", "--tau-d", "4,6"])
            .args(["--watchdog-timeout-s", "1.0"])
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(500));
    let gw = Gateway::start_with_text("vcan", &config(&iface));

    submit(&gw, r#"{"kind": "primitive", "shape": "spiral", "reading": "S3", "duration_s": 120}"#)
        .await;
    let body = arm_when_ready(&gw, Duration::from_secs(10)).await;
    assert_eq!(body["mode"], "tracking", "{body}");
    wait_for(&gw, Duration::from_secs(90), "20 s of tracking", |s| {
        f(s, "trajectory_elapsed_s") > 20.0
    })
    .await;
    assert_settled(&gw, "odrive", TAU_D).await;

    report_bus(&capture.lock());
    report_jitter(&gw, 500).await;

    // An Estop from outside (cansend, node 1 = right wheel): torque to zero within two ticks.
    let before = capture.lock().len();
    assert!(Command::new("cansend").args([&iface, "022#"]).status().unwrap().success());
    let s = wait_for(&gw, Duration::from_secs(5), "the fault", |s| s["mode"] == "fault").await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]));
    let lines = caught_up(&capture, Duration::from_millis(300)).await;
    let after: Vec<_> = lines[before..].iter().filter_map(|l| parse(l)).collect();
    let estop_at =
        after.iter().position(|(_, id, _)| *id == 0x022).expect("the injected Estop on the bus");
    let late: Vec<f64> = after[estop_at..]
        .iter()
        .filter(|(_, id, d)| (*id == 0x00E || *id == 0x02E) && torque(d) != 0.0)
        .map(|(t, _, _)| t - after[estop_at].0)
        .collect();
    let nonzero_after = late.len();
    println!(
        "vcan: {nonzero_after} nonzero torque frames after the injected Estop, the last {:.2} ms after it",
        late.last().map_or(0.0, |t| t * 1e3)
    );
    // Two ticks are four frames. The back end reads Estops in the control thread right
    // before each torque write, so only a tick already past that read can still send one.
    assert!(
        nonzero_after <= 4,
        "{nonzero_after} nonzero torque frames after the Estop (two ticks, two wheels)"
    );

    // The capture decodes to torques within the limit, and there were many.
    let torques: Vec<f32> = lines
        .iter()
        .filter_map(|l| parse(l))
        .filter(|(_, id, _)| *id == 0x00E || *id == 0x02E)
        .map(|(_, _, d)| torque(&d))
        .collect();
    assert!(torques.len() > 10_000, "{} torque frames captured", torques.len());
    assert!(torques.iter().all(|t| t.abs() <= 15.0), "a torque above the 15 N·m limit");
    assert!(torques.iter().filter(|t| **t != 0.0).count() > torques.len() / 2);

    // A drive reporting an axis error (a heartbeat with error bits, injected for node 1):
    // fatal DriveError, and our Estop goes to both drives.
    rearm(&gw).await;
    // Past the back end's post-reset window (feedback_timeout_s) in which drive errors from
    // heartbeats still in flight are ignored.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let before = capture.lock().len();
    // Injected every 100 ms until the fault (the plant's own heartbeats say "no error" in
    // between); how many it took is printed — see `docs/limitations.md`.
    let mut injections = 0;
    let s = loop {
        let s = state(&gw).await;
        if s["mode"] == "fault" {
            break s;
        }
        assert!(injections < 50, "no drive fault after {injections} injected axis errors: {s}");
        let heartbeat = Command::new("cansend").args([&iface, "021#0100000008000000"]).status();
        assert!(heartbeat.unwrap().success());
        injections += 1;
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    println!("vcan: drive fault after {injections} injected axis-error heartbeat(s)");
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]));
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(gw.logged("DriveError"), "the fault is classified as a drive error");
    let after: Vec<u16> = frames_with(&capture, before, &[0x002, 0x022], Duration::from_secs(3))
        .await
        .iter()
        .map(|p| p.1)
        .collect();
    assert!(after.contains(&0x002) && after.contains(&0x022), "our Estop to both axes");

    // Error frames (the error mask accepts them all): a controller warning is transient and
    // the loop keeps tracking; bus-off is fatal.
    rearm(&gw).await;
    assert!(
        Command::new("cansend")
            .args([&iface, "20000004#0004000000000000"])
            .status()
            .unwrap()
            .success()
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert_eq!(state(&gw).await["mode"], "tracking", "a controller warning is transient");
    assert!(
        Command::new("cansend")
            .args([&iface, "20000040#0000000000000000"])
            .status()
            .unwrap()
            .success()
    );
    let s =
        wait_for(&gw, Duration::from_secs(5), "the bus-off fault", |s| s["mode"] == "fault").await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]));
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(gw.logged("BusError"), "bus-off is classified as a bus error");

    // Reset, re-arm, then kill the plant: the back end faults within its timeout.
    rearm(&gw).await;
    let before = capture.lock().len();
    plant.0.kill().unwrap();
    let killed = Instant::now();
    let s = wait_for(&gw, Duration::from_secs(5), "the fault after the plant died", |s| {
        s["mode"] == "fault"
    })
    .await;
    let took = killed.elapsed().as_secs_f64();
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]));
    // On the bus: the plant's heartbeats (10 Hz) are what falls silent first past the
    // timeout; from its last one to our Estop.
    let lines = caught_up(&capture, Duration::from_millis(300)).await;
    let parsed = |lines: &[String]| lines.iter().filter_map(|l| parse(l)).collect::<Vec<_>>();
    let (earlier, later) = (parsed(&lines[..before]), parsed(&lines[before..]));
    let estop = later
        .iter()
        .position(|(_, id, _)| *id == 0x002 || *id == 0x022)
        .expect("our Estop after the plant died");
    let last_heartbeat = later[..estop]
        .iter()
        .rev()
        .chain(earlier.iter().rev())
        .find(|(_, id, _)| *id == 0x001 || *id == 0x021)
        .expect("the plant's heartbeats before it died");
    let silent_s = later[estop].0 - last_heartbeat.0;
    println!(
        "vcan: plant killed, fault seen over HTTP after {took:.3} s; on the bus its last heartbeat → our Estop {:.1} ms (feedback timeout 350 ms)",
        silent_s * 1e3
    );
    // The timeout, plus the receive task's 5 ms read timeout and a TCG stall's worth.
    assert!(
        (0.35..0.35 + 0.25).contains(&silent_s),
        "our Estop came {silent_s} s after the plant's last heartbeat (feedback timeout 0.35 s)"
    );
    drop((dump, plant));
}

/// The loop at 1 kHz over vcan: the plant's encoders at 1 kHz, a straight line for 8 s; the
/// jitter and the bus load are printed (a benchmark), only tracking is asserted.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn the_loop_at_one_kilohertz_over_vcan() {
    let iface = std::env::var("UGV_VCAN").expect("UGV_VCAN");
    let plant_bin = std::env::var("UGV_PLANT").expect("UGV_PLANT: the ugv-plant binary");
    let (dump, capture) = candump(&iface);
    let plant = Reaper(
        Command::new(&plant_bin)
            .args(["--iface", &iface, "--encoder-hz", "1000", "--watchdog-timeout-s", "1.0"])
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(500));
    // TCG stalls a 1 kHz loop for tens of milliseconds now and then (see the printed max
    // jitter): this benchmark allows a second of silence before a watchdog fires (the
    // drives' too, above).
    let text = config(&iface)
        .replace("rate_hz = 500", "rate_hz = 1000")
        .replace("state_timeout_s = 0.5", "state_timeout_s = 1.0")
        .replace("feedback_timeout_s = 0.35", "feedback_timeout_s = 1.0");
    assert!(text.contains("rate_hz = 1000") && text.contains("feedback_timeout_s = 1.0"));
    let gw = Gateway::start_with_text("vcan-1k", &text);
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#;
    submit(&gw, line).await;
    arm_when_ready(&gw, Duration::from_secs(10)).await;
    // A debug build under TCG overruns a third of its 1 kHz ticks or more; where it cannot
    // hold the rate at all, the stalls may push the rover past its envelope: then the
    // outcome asserted is the safe one, a latched fault with zero torque on the bus.
    let s = wait_for(&gw, Duration::from_secs(60), "8 s of tracking, or a fault", |s| {
        f(s, "trajectory_elapsed_s") > 8.0 || s["mode"] == "fault"
    })
    .await;
    let overrun_share = f(&s, "overruns") / f(&s, "ticks");
    report_jitter(&gw, 1000).await;
    report_bus(&capture.lock());
    let mode = s["mode"].clone();
    if mode == "fault" {
        assert!(
            overrun_share > 0.1,
            "a fault at a rate the machine held ({overrun_share:.2} of ticks overran): {s}"
        );
        // Everything on the bus up to now is from before the fault was seen or just after
        // (candump lags under TCG, and the braking stop before a fault sends torque): only
        // frames after that count.
        let from = caught_up(&capture, Duration::from_millis(100)).await.len();
        let torques: Vec<_> = caught_up(&capture, Duration::from_millis(200)).await[from..]
            .iter()
            .filter_map(|l| parse(l))
            .filter(|(_, id, _)| *id == 0x00E || *id == 0x02E)
            .collect();
        assert!(!torques.is_empty(), "the watchdog feed stopped");
        let zero = |d: &[u8]| f32::from_le_bytes([d[0], d[1], d[2], d[3]]) == 0.0;
        assert!(torques.iter().all(|(_, _, d)| zero(d)), "nonzero torque after the fault");
        println!(
            "vcan: 1 kHz not held here ({:.0} % of ticks overran): stopped safely, {}",
            overrun_share * 100.0,
            s["latched"]
        );
    }

    // ENOBUFS: a qdisc that drops everything makes every send fail for 100 ms. The loop
    // keeps running, nothing is queued behind the failures: when the bus is back the
    // torque frames resume at one pair per tick (1 kHz here), not as a burst of stale commands.
    let before = capture.lock().len();
    sends_fail(&iface, true);
    std::thread::sleep(Duration::from_millis(100));
    sends_fail(&iface, false);
    let lines = caught_up(&capture, Duration::from_millis(300)).await;
    let s = state(&gw).await;
    assert_eq!(s["mode"], mode, "ENOBUFS is not a fault: {s}");
    let frames: Vec<_> = lines[before..].iter().filter_map(|l| parse(l)).collect();
    let gap = frames
        .windows(2)
        .enumerate()
        .max_by(|a, b| (a.1[1].0 - a.1[0].0).total_cmp(&(b.1[1].0 - b.1[0].0)))
        .map(|(i, w)| (i + 1, w[1].0 - w[0].0))
        .unwrap();
    assert!(gap.1 > 0.05, "no silent gap on the bus while sends failed: {gap:?}");
    let resumed = frames[gap.0].0;
    let burst = frames[gap.0..]
        .iter()
        .filter(|(t, id, _)| *t < resumed + 0.02 && (*id == 0x00E || *id == 0x02E))
        .count();
    println!(
        "vcan: ENOBUFS for 100 ms: a {:.0} ms gap, {burst} torque frames in the 20 ms after",
        gap.1 * 1e3
    );
    // One pair per tick is 40 in 20 ms at 1 kHz; replaying the 100 ms of failed commands
    // would add 200 more.
    assert!(burst <= 60, "{burst} torque frames in 20 ms after the outage: a backlog");

    // An e-stop while the queue refuses everything for 100 ms: the control thread writes
    // what it can and waits for nothing; the receive task sends both Estops (0x002, 0x022)
    // once the queue takes them again (within its 1 s retry window; tc itself takes a few
    // hundred milliseconds under TCG).
    let before = capture.lock().len();
    sends_fail(&iface, true);
    assert_eq!(post(&gw, "/v1/estop").await.0, 200);
    std::thread::sleep(Duration::from_millis(100));
    sends_fail(&iface, false);
    let lines = caught_up(&capture, Duration::from_millis(300)).await;
    let estops: Vec<u16> = lines[before..]
        .iter()
        .filter_map(|l| parse(l))
        .map(|(_, id, _)| id)
        .filter(|id| *id == 0x002 || *id == 0x022)
        .collect();
    println!("vcan: e-stop into a full queue: {estops:03X?} on the bus once it drained");
    assert!(estops.contains(&0x002) && estops.contains(&0x022), "the Estops were lost");
    drop((dump, plant));
}

/// A recording over vcan (`[recording]` on, as shipped): its `/can` channel holds the bus as
/// candump saw it — the same frames in the same order with the same kernel receive times —
/// short of what the recorder counted as dropped.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn a_recording_over_vcan_holds_the_frames_candump_saw() {
    let iface = std::env::var("UGV_VCAN").expect("UGV_VCAN");
    let plant_bin = std::env::var("UGV_PLANT").expect("UGV_PLANT: the ugv-plant binary");
    let (dump, capture) = candump(&iface);
    let _dump = Reaper(dump);
    let _plant = Reaper(
        Command::new(&plant_bin)
            .args(["--iface", &iface, "--encoder-hz", "500", "--watchdog-timeout-s", "1.0"])
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(500));
    let dir = temp_dir("vcan-rec").join("recordings");
    let text = config(&iface).replace(RECORDING_OFF, "[recording]\nenabled = true").replace(
        "dir = \"/var/lib/ugv-gateway/recordings\"",
        &format!("dir = {:?}", dir.to_str().unwrap()),
    );
    assert!(text.contains(dir.to_str().unwrap()));
    let gw = Gateway::start_with_text("vcan-rec", &text);
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#;
    submit(&gw, line).await;
    arm_when_ready(&gw, Duration::from_secs(10)).await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(post(&gw, "/v1/disarm").await.0, 200);
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    let dropped =
        ugv_gateway::service::telemetry::metric(&metrics, "ugv_recording_dropped_total") as usize;

    // The writer thread opens the file when it takes the arm's transition from its queue:
    // on a loaded VM that can come after the disarm.
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let mut files = ugv_gateway::sinks::recording::recordings(&dir);
    while files.is_empty() && std::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(100)).await;
        files = ugv_gateway::sinks::recording::recordings(&dir);
    }
    assert_eq!(files.len(), 1, "one run, one file: {files:?}");
    // The file is finished CLOSE_GRACE after the disarm, by the writer thread: on a loaded
    // VM that can come after candump has caught up. Wait until it reads whole.
    let whole =
        |b: &[u8]| mcap::MessageStream::new(b).is_ok_and(|s| s.into_iter().all(|m| m.is_ok()));
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let mut bytes = std::fs::read(&files[0]).unwrap();
    while !whole(&bytes) && std::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(100)).await;
        bytes = std::fs::read(&files[0]).unwrap();
    }
    // candump's capture up to after the file was finished: it holds every recorded frame.
    let lines = caught_up(&capture, Duration::from_millis(500)).await;
    let mut recorded = Vec::new();
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let m = message.unwrap();
        if m.channel.topic == "/can" {
            assert_eq!(m.channel.schema.as_ref().unwrap().name, "ugv.CanFrame");
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let data: Vec<u8> = serde_json::from_value(v["data"].clone()).unwrap();
            // candump prints the same kernel time in whole microseconds.
            recorded.push((m.log_time / 1_000, v["id"].as_u64().unwrap() as u16, data));
        }
    }
    assert!(recorded.len() > 2000, "{} frames recorded in ~2 s", recorded.len());
    // The window both saw whole: the recording's span less 10 ms at each end.
    let (from, to) = (recorded[0].0 + 10_000, recorded[recorded.len() - 1].0 - 10_000);
    let within = |f: &(u64, u16, Vec<u8>)| (from..=to).contains(&f.0);
    let on_bus: Vec<_> = lines
        .iter()
        .filter_map(|l| parse(l))
        .map(|(t, id, d)| ((t * 1e6).round() as u64, id, d))
        .filter(within)
        .collect();
    let recorded: Vec<_> = recorded.into_iter().filter(within).collect();
    // Every recorded frame is one candump saw (time, id and data), and candump saw at most
    // `dropped` more.
    let mut seen = std::collections::HashMap::<_, usize>::new();
    for f in &on_bus {
        *seen.entry(f.clone()).or_default() += 1;
    }
    let unseen: Vec<_> = recorded
        .iter()
        .filter(|f| match seen.get_mut(*f) {
            Some(n) if *n > 0 => {
                *n -= 1;
                false
            }
            _ => true,
        })
        .collect();
    let reordered = recorded.iter().zip(&on_bus).position(|(r, b)| r != b);
    println!(
        "vcan: recording holds {} frames of candump's {} over {:.2} s ({dropped} dropped by the recorder); first difference in order at {reordered:?}: {:?}",
        recorded.len(),
        on_bus.len(),
        (to - from) as f64 / 1e6,
        reordered.map(|i| (
            &recorded[i.saturating_sub(1)..(i + 2).min(recorded.len())],
            &on_bus[i.saturating_sub(1)..(i + 2).min(on_bus.len())]
        ))
    );
    assert!(
        unseen.is_empty(),
        "{} recorded frames candump did not see: {:?}",
        unseen.len(),
        &unseen[..unseen.len().min(3)]
    );
    assert!(on_bus.len() - recorded.len() <= dropped, "frames missing from the recording");
}
