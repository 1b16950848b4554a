//! The gateway on `configs/vcan-cia402.toml` against `ugv-plant --protocol cia402` (two
//! emulated CiA 402 drives) on vcan0, with candump recording the bus: the bring-up over SDO
//! and NMT, the spiral tracked through RPDOs and TPDOs on SYNC, the quick stop, a drive's
//! EMCY, a killed plant, and a SIGKILLed gateway whose drives stop on their heartbeat
//! consumer. Run by `tests/vcan/run.sh` (natively or in its QEMU VM); plain `cargo test`
//! skips it as ignored.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;
mod vcan_bus;

use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use vcan_bus::*;

const RIGHT: u16 = 3;
const LEFT: u16 = 4;

/// The plant with two CiA 402 drives (nodes 3 and 4), τd = (4, 6).
fn plant(iface: &str) -> Reaper {
    let plant_bin = std::env::var("UGV_PLANT").expect("UGV_PLANT: the ugv-plant binary");
    Reaper(
        Command::new(plant_bin)
            .args(["--iface", iface, "--protocol", "cia402", "--tau-d", "4,6"])
            .spawn()
            .unwrap(),
    )
}

/// Our codec's reading of a captured frame, in the form `tests/can/canopen_decode.py`
/// prints canopen's (None for frames canopen is not asked about).
fn our_decoding(id: u16, data: &[u8]) -> Option<serde_json::Value> {
    use serde_json::json;
    use ugv_cia402::nmt::{NmtCommand, NmtState};
    use ugv_cia402::pdo::{Rpdo1, Tpdo1, Tpdo2};
    use ugv_cia402::sdo::{SdoRequest, SdoResponse};
    let id11 = embedded_can::StandardId::new(id)?;
    let frame = <socketcan::CanFrame as embedded_can::Frame>::new(id11, data)?;
    let node = id & 0x7F;
    let ours = node == RIGHT || node == LEFT;
    let value = |d: [u8; 4], len: u8| {
        let mut v = [0; 4];
        v[..usize::from(len)].copy_from_slice(&d[..usize::from(len)]);
        u32::from_le_bytes(v)
    };
    let sdo = |direction: &str, (index, sub): (u16, u8), key: &str, v: serde_json::Value| {
        let mut out = json!({"kind": "sdo", "direction": direction, "node": node,
                             "index": index, "subindex": sub});
        out[key] = v;
        out
    };
    Some(match (id & 0x780, ours) {
        (0x000, _) if id == 0 => {
            let (command, n) = NmtCommand::decode(&frame).ok()?;
            json!({"kind": "nmt", "command": command as u8, "node": n})
        }
        (0x080, _) if id == 0x080 => json!({"kind": "sync"}),
        (0x600, true) => match SdoRequest::decode(&frame).ok()?.1 {
            SdoRequest::Download { object, data, len } => {
                sdo("request", object, "value", json!(value(data, len)))
            }
            SdoRequest::Upload { object } => sdo("request", object, "ack", json!("upload")),
            SdoRequest::Abort { object, code } => sdo("request", object, "abort", json!(code)),
        },
        (0x580, true) => match SdoResponse::decode(&frame).ok()?.1 {
            SdoResponse::Downloaded { object } => {
                sdo("response", object, "ack", json!("downloaded"))
            }
            SdoResponse::Uploaded { object, data, len } => {
                sdo("response", object, "value", json!(value(data, len)))
            }
            SdoResponse::Aborted { object, code } => sdo("response", object, "abort", json!(code)),
        },
        (0x200, true) => {
            let r = Rpdo1::decode(&frame).ok()?.1;
            json!({"kind": "rpdo", "node": node, "cob_id": id,
                   "values": {"Controlword": r.controlword, "Target torque": r.target_torque}})
        }
        (0x180, true) => {
            let t = Tpdo1::decode(&frame).ok()?.1;
            json!({"kind": "tpdo", "node": node, "cob_id": id,
                   "values": {"Statusword": t.statusword, "Torque actual value": t.torque_actual,
                              "Velocity actual value": t.velocity_actual}})
        }
        (0x280, true) => {
            let t = Tpdo2::decode(&frame).ok()?.1;
            json!({"kind": "tpdo", "node": node, "cob_id": id,
                   "values": {"Position actual value": t.position_actual}})
        }
        (0x700, true) => {
            let (_, state) = NmtState::decode(&frame).ok()?;
            json!({"kind": "heartbeat", "node": node, "state": state as u8})
        }
        _ => return None,
    })
}

/// Prints (never asserts) what the second half of the capture says of the bus: the rate of
/// each CiA 402 frame, and from each TPDO1 to the next RPDO1 (state in → torque out,
/// including the wait for the next tick).
fn report_bus(lines: &[String], rate_hz: u32) {
    let all: Vec<_> = lines.iter().filter_map(|l| parse(l)).collect();
    let half = &all[all.len() / 2..];
    let (Some(first), Some(last)) = (half.first(), half.last()) else { return };
    let span = last.0 - first.0;
    let per_s = |ids: &[u16]| half.iter().filter(|f| ids.contains(&f.1)).count() as f64 / span;
    let mut newest = None;
    let mut ages: Vec<f64> = Vec::new();
    for (t, id, _) in half {
        match *id {
            0x183 => newest = Some(*t),
            0x203 => ages.extend(newest.map(|n| t - n)),
            _ => {}
        }
    }
    ages.sort_by(f64::total_cmp);
    let pct = |p: f64| {
        ages.get(((ages.len().max(1) - 1) as f64 * p) as usize).map_or(f64::NAN, |a| a * 1e3)
    };
    println!(
        "vcan: cia402 at {rate_hz} Hz: TPDO1 → next RPDO1 p50 {:.2} ms, p99 {:.2} ms ({} samples)",
        pct(0.5),
        pct(0.99),
        ages.len()
    );
    println!(
        "vcan: cia402 at {rate_hz} Hz: SYNC {:.0}/s, RPDO1 {:.0}/s, TPDO1 {:.0}/s, TPDO2 {:.0}/s; bus {:.0} frames/s ({:.0} % of a 1 Mbit/s bus's ~7 400)",
        per_s(&[0x080]),
        per_s(&[0x203, 0x204]),
        per_s(&[0x183, 0x184]),
        per_s(&[0x283, 0x284]),
        half.len() as f64 / span,
        half.len() as f64 / span / 7400.0 * 100.0
    );
}

/// (time, controlword, target torque ‰) of our RPDO1s to either drive.
fn rpdos(frames: &[(f64, u16, Vec<u8>)]) -> Vec<(f64, u16, i16)> {
    frames
        .iter()
        .filter(|(_, id, d)| (*id == 0x200 + RIGHT || *id == 0x200 + LEFT) && d.len() == 4)
        .map(|(t, _, d)| (*t, u16::from_le_bytes([d[0], d[1]]), i16::from_le_bytes([d[2], d[3]])))
        .collect()
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn cia402_drives_track_the_spiral_and_stop_on_quick_stop_emcy_and_plant_loss() {
    let iface = std::env::var("UGV_VCAN").expect("UGV_VCAN");
    let (dump, capture) = candump(&iface);
    let _dump = Reaper(dump);
    let mut plant = plant(&iface);
    std::thread::sleep(Duration::from_millis(300));
    let gw = Gateway::start_with_text("vcan-cia402", &config_cia402(&iface));
    submit(&gw, r#"{"kind": "primitive", "shape": "spiral", "reading": "S3", "duration_s": 120}"#)
        .await;
    let body = arm_when_ready(&gw, Duration::from_secs(15)).await;
    assert_eq!(body["mode"], "tracking", "{body}");
    // The bring-up on the bus: NMT pre-operational, SDOs each answered, NMT start.
    let frames: Vec<_> = capture.lock().iter().filter_map(|l| parse(l)).collect();
    for node in [RIGHT, LEFT] {
        let requests = frames.iter().filter(|f| f.1 == 0x600 + node).count();
        let answers = frames.iter().filter(|f| f.1 == 0x580 + node).count();
        assert!(
            requests >= 25 && answers >= requests,
            "node {node}: {requests} SDOs, {answers} answers"
        );
        let start = frames.iter().position(|f| f.1 == 0 && f.2 == [0x01, node as u8]);
        let pre_op = frames.iter().position(|f| f.1 == 0 && f.2 == [0x80, node as u8]);
        assert!(pre_op < start && start.is_some(), "node {node}: NMT pre-operational, then start");
        let aborted = frames.iter().any(|f| f.1 == 0x580 + node && f.2.first() == Some(&0x80));
        assert!(!aborted, "node {node}: an SDO abort");
    }
    // The bring-up and the first cycles, for the Python `canopen` package to decode on the
    // host (tests/vcan/run.sh), with what our codec read from the same frames.
    let lines = caught_up(&capture, Duration::from_millis(200)).await;
    let start = lines.iter().position(|l| l.contains(" 000#0104")).unwrap_or(0);
    for l in &lines[..(start + 400).min(lines.len())] {
        let Some((_, id, data)) = parse(l) else { continue };
        println!("UGV-CAPTURE {l}");
        if let Some(ours) = our_decoding(id, &data) {
            println!("UGV-EXPECT {ours}");
        }
    }
    wait_for(&gw, Duration::from_secs(90), "20 s of tracking", |s| {
        f(s, "trajectory_elapsed_s") > 20.0
    })
    .await;
    assert_settled(&gw, "cia402", [4.0, 6.0]).await;
    report_bus(&capture.lock(), 500);

    // The quick stop (the operator's e-stop): no nonzero target torque after it.
    let before = capture.lock().len();
    let (status, body) = post(&gw, "/v1/estop").await;
    assert_eq!(status, 200, "{body}");
    let lines = caught_up(&capture, Duration::from_millis(300)).await;
    let after: Vec<_> = lines[before..].iter().filter_map(|l| parse(l)).collect();
    let sent = rpdos(&after);
    let stop = sent.iter().position(|r| r.1 == 0x0002).expect("a quick-stop controlword");
    let late: Vec<_> = sent[stop..].iter().filter(|r| r.2 != 0).collect();
    println!(
        "vcan: cia402: {} RPDOs after the quick stop, {} with torque",
        sent.len() - stop,
        late.len()
    );
    assert!(late.is_empty(), "nonzero target torque after the quick stop: {late:?}");
    assert!(sent[stop..].iter().all(|r| r.1 == 0x0002), "the quick stop holds until the reset");

    // A drive faults (its EMCY, over-current): our Fault, zero torque.
    rearm(&gw).await;
    assert!(Command::new("cansend").args([&iface, "7F3#03"]).status().unwrap().success());
    let s =
        wait_for(&gw, Duration::from_secs(5), "the drive fault", |s| s["mode"] == "fault").await;
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]));
    // The log line reaches our reader thread in its own time (seconds under TCG at worst).
    let logged = Instant::now();
    while !gw.logged("DriveError") && logged.elapsed() < Duration::from_secs(10) {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(gw.logged("DriveError"), "the EMCY is classified as a drive error: {s}");

    // Reset (a fault reset to the drive), re-arm, kill the plant: Fault within the timeout.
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
    let lines = caught_up(&capture, Duration::from_millis(300)).await;
    let later: Vec<_> = lines[before..].iter().filter_map(|l| parse(l)).collect();
    // What falls silent first past the timeout: the drive heartbeat (10 Hz) heard longest
    // ago, then TPDO1 (every tick).
    let earlier: Vec<_> = lines[..before].iter().filter_map(|l| parse(l)).collect();
    let last_of = |id: u16| {
        let times = later.iter().chain(&earlier).filter(|f| f.1 == id).map(|f| f.0);
        times.fold(f64::NEG_INFINITY, f64::max)
    };
    let first_silent = last_of(0x700 + RIGHT).min(last_of(0x700 + LEFT));
    let stop = rpdos(&later).into_iter().find(|r| r.1 == 0x0002 && r.0 > first_silent);
    let stop = stop.expect("our quick stop after the plant died");
    let silent_s = stop.0 - first_silent;
    println!(
        "vcan: cia402: plant killed, fault over HTTP after {took:.3} s; the older of its last heartbeats → our quick stop {:.1} ms (feedback timeout 350 ms)",
        silent_s * 1e3
    );
    assert!(
        (0.35..0.35 + 0.25).contains(&silent_s),
        "{silent_s} s after the plant's last heartbeat"
    );
}

#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn a_sigkilled_gateway_leaves_cia402_drives_to_their_heartbeat_consumer() {
    let iface = std::env::var("UGV_VCAN").expect("UGV_VCAN");
    let (dump, capture) = candump(&iface);
    let _dump = Reaper(dump);
    let _plant = plant(&iface);
    std::thread::sleep(Duration::from_millis(300));
    let mut gw = Gateway::start_with_text("vcan-cia402-kill", &config_cia402(&iface));
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#;
    submit(&gw, line).await;
    arm_when_ready(&gw, Duration::from_secs(15)).await;
    wait_for(&gw, Duration::from_secs(20), "motion", |s| f(s, "v_mps") > 0.3).await;
    let before = capture.lock().len();
    gw.kill();
    let lines = caught_up(&capture, Duration::from_millis(800)).await;
    let after: Vec<_> = lines[before..].iter().filter_map(|l| parse(l)).collect();
    // Our last heartbeat (node 127), then each drive's EMCY 0x8130 (heartbeat lost).
    let all: Vec<_> = lines.iter().filter_map(|l| parse(l)).collect();
    let ours = all.iter().rev().find(|f| f.1 == 0x77F).expect("our heartbeats until the kill");
    for node in [RIGHT, LEFT] {
        let emcy = after
            .iter()
            .find(|f| f.1 == 0x080 + node && f.2.len() == 8 && f.2[..2] == [0x30, 0x81])
            .unwrap_or_else(|| panic!("node {node}: no heartbeat-lost EMCY after the kill"));
        let late_s = emcy.0 - ours.0;
        println!(
            "vcan: cia402: SIGKILL: node {node} stopped {:.1} ms after our last heartbeat (consumer 200 ms)",
            late_s * 1e3
        );
        // The plant stamps every frame of one read pass with the pass's start, which under TCG
        // can be a few ms before a frame came: its consumer once fired 199.0 ms after ours.
        assert!(
            (0.2 - 0.005..0.2 + 0.3).contains(&late_s),
            "node {node} stopped {late_s} s after our last heartbeat"
        );
    }
    // The plant's ground truth (0x7F2: applied motor torques) is zero from then on.
    let emcy_at = after.iter().find(|f| f.2.len() == 8 && f.2[..2] == [0x30, 0x81]).unwrap().0;
    let torques: Vec<f32> = after
        .iter()
        .filter(|f| f.1 == 0x7F2 && f.0 > emcy_at + 0.05)
        .flat_map(|f| [torque(&f.2[..4]), torque(&f.2[4..])])
        .collect();
    assert!(!torques.is_empty() && torques.iter().all(|t| *t == 0.0), "{torques:?}");
}

/// The loop at 1 kHz over CiA 402 (a benchmark: SYNC, two RPDO1 and two TPDO1 per tick): a
/// straight line for 8 s, the bus load and latency printed; tracking asserted where the VM
/// held the rate, else the safe outcome (a latched fault, zero target torque after it).
#[tokio::test(flavor = "multi_thread")]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
async fn cia402_at_one_kilohertz() {
    let iface = std::env::var("UGV_VCAN").expect("UGV_VCAN");
    let (dump, capture) = candump(&iface);
    let _dump = Reaper(dump);
    let _plant = plant(&iface);
    std::thread::sleep(Duration::from_millis(300));
    let text = config_cia402(&iface)
        .replace("rate_hz = 500", "rate_hz = 1000")
        .replace("state_timeout_s = 0.5", "state_timeout_s = 1.0")
        .replace("feedback_timeout_s = 0.35", "feedback_timeout_s = 1.0");
    assert!(text.contains("rate_hz = 1000") && text.contains("feedback_timeout_s = 1.0"));
    let gw = Gateway::start_with_text("vcan-cia402-1k", &text);
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#;
    submit(&gw, line).await;
    arm_when_ready(&gw, Duration::from_secs(15)).await;
    let s = wait_for(&gw, Duration::from_secs(60), "8 s of tracking, or a fault", |s| {
        f(s, "trajectory_elapsed_s") > 8.0 || s["mode"] == "fault"
    })
    .await;
    let overrun_share = f(&s, "overruns") / f(&s, "ticks");
    report_bus(&capture.lock(), 1000);
    if s["mode"] == "fault" {
        assert!(overrun_share > 0.1, "a fault at a rate the machine held: {s}");
        // Only frames after the capture caught up with the fault (candump lags under TCG, and
        // the braking stop before a fault sends torque).
        let from = caught_up(&capture, Duration::from_millis(100)).await.len();
        let lines = caught_up(&capture, Duration::from_millis(200)).await;
        let after: Vec<_> = lines[from..].iter().filter_map(|l| parse(l)).collect();
        let sent = rpdos(&after);
        assert!(!sent.is_empty() && sent.iter().all(|r| r.2 == 0), "torque after the fault");
        println!(
            "vcan: cia402: 1 kHz not held here ({:.0} % of ticks overran): stopped safely, {}",
            overrun_share * 100.0,
            s["latched"]
        );
    } else {
        let e = f(&s, "xe_m").abs().max(f(&s, "ye_m").abs());
        assert!(e < 0.05, "tracking error {e} m at 1 kHz");
        println!(
            "vcan: cia402: 1 kHz tracked ({:.0} % of ticks overran), |error| {e:.2e} m",
            overrun_share * 100.0
        );
    }
}
