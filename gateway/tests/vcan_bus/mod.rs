//! What the vcan tests share: the shipped vcan config adapted to the test bus, candump
//! capture and parsing, and helper processes that die with the test.
#![allow(dead_code)] // each test file uses a subset

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::Arc;

use ugv_backend::Lock;

use std::time::Duration;

use crate::common::*;

/// `configs/vcan.toml` on `iface`, HTTP on port 0, no Zenoh, TCG-tolerant timeouts.
pub fn config(iface: &str) -> String {
    adapted("configs/vcan.toml", iface)
}

/// `configs/vcan-cia402.toml`, adapted as [`config`] adapts the ODrive one.
pub fn config_cia402(iface: &str) -> String {
    adapted("configs/vcan-cia402.toml", iface)
}

fn adapted(file: &str, iface: &str) -> String {
    let text = std::fs::read_to_string(workspace().join(file)).unwrap();
    without_recording(&text)
        .replace("bind = \"127.0.0.1:8080\"", "bind = \"127.0.0.1:0\"")
        .replace("iface = \"vcan0\"", &format!("iface = \"{iface}\""))
        .replace("[zenoh]\nenabled = true", "[zenoh]\nenabled = false")
        // Under QEMU/TCG everything runs several times slower: a looser state watchdog.
        .replace("state_timeout_s = 0.1", "state_timeout_s = 0.5")
}

/// candump -L lines: (time s, id, data bytes).
pub fn parse(line: &str) -> Option<(f64, u16, Vec<u8>)> {
    let mut parts = line.split_whitespace();
    let t: f64 = parts.next()?.trim_matches(|c| c == '(' || c == ')').parse().ok()?;
    let (id, hex) = parts.nth(1)?.split_once('#')?;
    let bytes = (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16))
        .collect::<Result<_, _>>()
        .ok()?;
    Some((t, u16::from_str_radix(id, 16).ok()?, bytes))
}

/// The f32 torque of a Set_Input_Torque payload.
pub fn torque(bytes: &[u8]) -> f32 {
    f32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]])
}

/// Kills a helper process however the test ends, so a failure does not leave it on the bus.
pub struct Reaper(pub std::process::Child);

impl Drop for Reaper {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// With `fail`, a qdisc that drops everything: every send on `iface` fails with ENOBUFS;
/// without, back to a queue that never drops (deleting the root qdisc would leave
/// pfifo_fast sized by vcan's txqueuelen of 0, which drops frames sent at the same instant).
pub fn sends_fail(iface: &str, fail: bool) {
    let limit = if fail { 0 } else { 1000 };
    let args = format!("qdisc replace dev {iface} root pfifo limit {limit}");
    let ok = Command::new("tc").args(args.split(' ')).status().unwrap().success();
    assert!(ok, "tc {args}");
}

/// candump's receive buffer, bytes (it forces it as root): the default holds about 200
/// frames, a tenth of a second of this bus, and a TCG stall of candump longer than that
/// drops frames from the capture. With this one it lags instead: see [`caught_up`].
const CANDUMP_BUFFER: &str = "8388608";

/// candump -L on `iface`, its lines collected as they come.
pub fn candump(iface: &str) -> (std::process::Child, Arc<Lock<Vec<String>>>) {
    let capture = Arc::new(Lock::new(Vec::<String>::new()));
    let mut dump = Command::new("candump")
        .args(["-L", "-r", CANDUMP_BUFFER, iface])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let (out, lines) = (dump.stdout.take().unwrap(), capture.clone());
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            lines.lock().push(l);
        }
    });
    (dump, capture)
}

/// The capture once candump has caught up with the bus `settle` from now (a frame stamped
/// later is in it): candump may lag a TCG stall behind, and a capture read before it caught
/// up misses the newest frames. Something is always on the bus: our torque frames go out
/// every tick, armed or not.
pub async fn caught_up(capture: &Lock<Vec<String>>, settle: Duration) -> Vec<String> {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap();
    let until = (now + settle).as_secs_f64();
    let deadline = std::time::Instant::now() + settle + Duration::from_secs(10);
    tokio::time::sleep(settle).await;
    loop {
        let lines = capture.lock().clone();
        let newest = lines.iter().rev().find_map(|l| parse(l)).map(|f| f.0);
        if newest.is_some_and(|t| t >= until) || std::time::Instant::now() > deadline {
            return lines;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Reset from a latched fault, start a straight line and arm; returns once moving.
pub async fn rearm(gw: &Gateway) {
    assert_eq!(post(gw, "/v1/reset").await.1["mode"], "disarmed");
    post_json(
        gw,
        "/v1/trajectories",
        r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#,
    )
    .await;
    let (status, body) = post(gw, "/v1/arm").await;
    assert_eq!(
        (status, body["mode"].as_str()),
        (200, Some("tracking")),
        "re-arm after reset: {body}"
    );
    wait_for(gw, Duration::from_secs(20), "motion", |s| f(s, "v_mps") > 0.3).await;
}

/// The frames captured from line `from` on, once they include every id of `ids` (candump's
/// piped output lags the bus under TCG load) or `timeout` has passed.
pub async fn frames_with(
    capture: &Lock<Vec<String>>,
    from: usize,
    ids: &[u16],
    timeout: Duration,
) -> Vec<(f64, u16, Vec<u8>)> {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        let frames: Vec<_> = capture.lock()[from..].iter().filter_map(|l| parse(l)).collect();
        let all = ids.iter().all(|id| frames.iter().any(|f| f.1 == *id));
        if all || std::time::Instant::now() > deadline {
            return frames;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The spiral after 20 s over a CAN back end, sampled by [`settled`]: within 1 cm with the
/// estimates at the plant's `tau_d` (±0.5) on a loop that kept its rate. Under a loaded
/// QEMU/TCG host a fifth of the ticks can be missed (one CI run: 2312 of 10411, τ̂d1 settled
/// at 12.2; another: 3 cm over CiA 402): the estimate then absorbs the delay, as the paper's
/// lumped τd would, and the error grows. With more than 15 % of the ticks overrun the test
/// asserts tracking within 5 cm only, which a diverged or lost loop is far beyond.
pub async fn assert_settled(gw: &Gateway, label: &str, tau_d: [f64; 2]) {
    let Settled { worst_m, mean_estimate_nm, last } = settled(gw).await;
    let overrun_share = f(&last, "overruns") / f(&last, "ticks");
    println!(
        "vcan: {label}: over 20–22 s |xe|, |ye| <= {worst_m:.2e} m; mean estimates \
         {mean_estimate_nm:?}; {:.1} % of {} ticks overran",
        overrun_share * 100.0,
        last["ticks"]
    );
    if overrun_share < 0.15 {
        assert!(worst_m < 0.01, "{label}: position error {worst_m} m after 20 s");
        for (i, (m, t)) in mean_estimate_nm.iter().zip(tau_d).enumerate() {
            assert!((m - t).abs() < 0.5, "{label}: mean τ̂d{} = {m}, the plant's τd is {t}", i + 1);
        }
    } else {
        assert!(worst_m < 0.05, "{label}: position error {worst_m} m after 20 s (loop overrun)");
        println!("vcan: {label}: estimates not compared, the loop overran");
    }
}
