//! Liveness a supervisor can act on, on the gateway binary over its embedded simulator: a
//! stalled control thread (the `--inject stall:T` test hook) turns `/healthz` to 503 with
//! the reason and stops the systemd watchdog pings (a `NOTIFY_SOCKET` of the test's own, as
//! systemd passes it with `Type=notify` and `WatchdogSec=`); a panicking one stops the
//! rover and the process exits non-zero.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

use common::*;

const NO_ZENOH: (&str, &str) = ("[zenoh]\nenabled = true", "[zenoh]\nenabled = false");

/// The notify socket's messages received so far.
fn drain(socket: &UnixDatagram) -> Vec<String> {
    let mut buf = [0u8; 512];
    let mut out = Vec::new();
    while let Ok(n) = socket.recv(&mut buf) {
        out.push(String::from_utf8_lossy(&buf[..n]).trim_end().to_string());
    }
    out
}

async fn healthz(gw: &Gateway) -> (u16, serde_json::Value) {
    let r = client().get(gw.url("/healthz")).send().await.unwrap();
    (r.status().as_u16(), r.json().await.unwrap())
}

#[tokio::test(flavor = "multi_thread")]
async fn a_stalled_control_thread_turns_healthz_503_and_stops_the_systemd_watchdog() {
    let dir = temp_dir("notify");
    let path = dir.join("notify.sock");
    let socket = UnixDatagram::bind(&path).unwrap();
    socket.set_nonblocking(true).unwrap();
    let gw = Gateway::start_with(
        "stall",
        &config_text(&[NO_ZENOH]),
        &["--inject", "stall:4"],
        &[("NOTIFY_SOCKET", path.to_str().unwrap()), ("WATCHDOG_USEC", "200000")],
    );
    tokio::time::sleep(Duration::from_millis(1000)).await;
    assert_eq!(healthz(&gw).await.0, 200);
    let before = drain(&socket);
    assert_eq!(before.first().map(String::as_str), Some("READY=1"), "{before:?}");
    let pings = before.iter().filter(|m| *m == "WATCHDOG=1").count();
    // Every 100 ms (half of WatchdogSec) while the loop ticks.
    assert!((5..=15).contains(&pings), "{pings} watchdog pings in the first second: {before:?}");

    // The stall (4 s after the start): 503 with the reason, measured from its log line.
    let deadline = Instant::now() + Duration::from_secs(20);
    while !gw.logged("injected stall") {
        assert!(Instant::now() < deadline, "the stall was never injected");
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    let stalled = Instant::now();
    drain(&socket);
    let body = loop {
        let (status, body) = healthz(&gw).await;
        if status == 503 {
            break body;
        }
        assert!(Instant::now() < deadline, "/healthz still 200 after the stall");
        tokio::time::sleep(Duration::from_millis(5)).await;
    };
    println!(
        "liveness: control stall → /healthz 503 after {:.0} ms (stalled after 100 ms)",
        stalled.elapsed().as_secs_f64() * 1e3
    );
    assert_eq!(body["error"], "not_ticking");
    assert!(body["detail"].as_str().unwrap().contains("last tick"), "{body}");
    // The pings stop: none in the next second (systemd would kill and restart us).
    drain(&socket);
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let after = drain(&socket);
    assert!(!after.iter().any(|m| m == "WATCHDOG=1"), "pings after the stall: {after:?}");
    assert!(gw.logged("systemd watchdog pings stopped"));
}

#[tokio::test(flavor = "multi_thread")]
async fn a_panicking_control_thread_stops_the_rover_and_exits_non_zero() {
    let gw = Gateway::start_with("panic", &config_text(&[NO_ZENOH]), &["--inject", "panic:3"], &[]);
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#;
    submit(&gw, line).await;
    arm_when_ready(&gw, Duration::from_secs(5)).await;
    let log = gw.log_handle();
    let status = gw.exit_status(Duration::from_secs(15));
    assert!(!status.success(), "exit status {status}");
    let logged = |text: &str| log.lock().iter().any(|l| l.contains(text));
    assert!(logged("the control thread panicked"), "{:?}", log.lock());
    assert!(logged("zero_torque_sent=true"), "{:?}", log.lock());
}

/// The shipped unit file is what this test exercised: `Type=notify` with a watchdog, and
/// `systemd-analyze verify` accepts it (with `ExecStart` on this build's binary).
#[test]
fn the_shipped_systemd_unit_is_valid_and_uses_the_notify_watchdog() {
    let unit = std::fs::read_to_string(workspace().join("configs/ugv-gateway.service")).unwrap();
    for line in ["Type=notify", "WatchdogSec=", "Restart=on-failure"] {
        assert!(unit.lines().any(|l| l.starts_with(line)), "{line} missing");
    }
    // systemd-analyze wants a plain path (no spaces or braces, which temp_dir has).
    let dir = std::env::temp_dir().join(format!("ugv-unit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ugv-gateway.service");
    let here = unit.replace("/usr/local/bin/ugv-gateway", env!("CARGO_BIN_EXE_ugv-gateway"));
    std::fs::write(&path, here).unwrap();
    let out = std::process::Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .expect("systemd-analyze (Debian's systemd package)");
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && said.trim().is_empty(), "systemd-analyze: {said}");
}
