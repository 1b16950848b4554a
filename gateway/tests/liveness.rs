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

/// A `[ground_station]` section on `udpin:` `port`.
fn ground_station_section(port: u16) -> String {
    format!(
        "\n[ground_station]\nitem_timeout_s = 0.3\nretries = 5\ntelemetry_hz = 5.0\n\n\
         [ground_station.link]\naddress = \"udpin:127.0.0.1:{port}\"\nsystem_id = 1\n\
         component_id = 1\n"
    )
}

/// A ground station's end of that link (system 255, component 190, unsigned).
fn ground_station(port: u16) -> ugv_mavlink::Link {
    let settings = ugv_mavlink::LinkSettings {
        address: format!("udpout:127.0.0.1:{port}"),
        system_id: 255,
        component_id: 190,
        signing: None,
    };
    ugv_mavlink::Link::open(&settings, Duration::from_millis(100)).unwrap()
}

/// `/v1/metrics`' failure count of `part`, if it is listed.
/// Parts that panic once (the `--inject-panic` test hook) — the ground station's receive and
/// send threads, Foxglove's feed, the recording's feed and its writer — are logged with their
/// names, counted, started again after their backoff, and work again: a ground station's
/// HEARTBEAT is answered with ours.
#[tokio::test(flavor = "multi_thread")]
async fn parts_that_panic_are_logged_counted_and_started_again() {
    let gcs_port = free_udp_port();
    let dir = temp_dir("parts-recordings");
    let text = config_text(&[
        NO_ZENOH,
        (RECORDING_OFF, "[recording]\nenabled = true"),
        ("dir = \"recordings\"", &format!("dir = {:?}", dir.to_str().unwrap())),
        (
            "enabled = false\nbind = \"127.0.0.1:8765\"",
            &format!("enabled = true\nbind = \"127.0.0.1:{}\"", free_port()),
        ),
    ]) + &ground_station_section(gcs_port);
    let parts = ["gcs-rx", "gcs-tx", "foxglove", "recording", "recorder"];
    let gw = Gateway::start_with("parts", &text, &["--inject-panic", &parts.join(",")], &[]);
    let started = Instant::now();
    for part in parts {
        while failures(&gw, part).await != Some(1) {
            assert!(started.elapsed() < Duration::from_secs(20), "{part} never counted");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    // Back after the first backoff (1 s).
    let (status, health) = loop {
        let (status, health) = healthz(&gw).await;
        if health["status"] == "ok" || started.elapsed() > Duration::from_secs(20) {
            break (status, health);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!((status, &health["status"]), (200, &"ok".into()), "{health}");
    for part in parts {
        assert_eq!(failures(&gw, part).await, Some(1), "{part}: once, then running");
        assert!(gw.logged("injected panic in"), "the panic is logged");
    }
    for thread in ["gcs-rx", "gcs-tx", "recorder"] {
        assert!(gw.logged(&format!("panic in thread '{thread}'")), "{thread} named in the log");
    }
    for task in ["gcs-rx", "gcs-tx", "foxglove", "recording"] {
        assert!(gw.logged(&format!("{task} panicked: starting it again")), "{task}");
    }
    // The restarted ground-station threads answer a ground station.
    let link = ground_station(gcs_port);
    let ours = mavlink::dialects::common::MavMessage::HEARTBEAT(
        mavlink::dialects::common::HEARTBEAT_DATA {
            mavtype: mavlink::dialects::common::MavType::MAV_TYPE_GCS,
            ..Default::default()
        },
    );
    let answered = loop {
        link.send(&ours).unwrap();
        let got = link.receive();
        if let Ok(ugv_mavlink::link::Received::Message(h, m)) = &got
            && h.system_id == 1
            && matches!(m, mavlink::dialects::common::MavMessage::HEARTBEAT(_))
        {
            break true;
        }
        if started.elapsed() > Duration::from_secs(30) {
            break false;
        }
    };
    assert!(answered, "no HEARTBEAT from the restarted ground-station link");
}

/// A back end's own thread (the embedded simulator's, here) that panics while the rover
/// tracks is not restarted: the state stops, the state watchdog stops the rover (a latched
/// `stale_state`, zero torque), and the part stays degraded in `/healthz` and `/v1/state`.
#[tokio::test(flavor = "multi_thread")]
async fn a_back_end_thread_that_panics_stops_the_rover_and_stays_degraded() {
    let gw = Gateway::start_with(
        "vital-part",
        &config_text(&[NO_ZENOH]),
        &["--inject-panic", "embedded-sim:6"],
        &[],
    );
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#;
    submit(&gw, line).await;
    let armed = arm_when_ready(&gw, Duration::from_secs(5)).await;
    assert_eq!(armed["mode"], "tracking", "armed before the panic: {armed}");
    let s = wait_for(&gw, Duration::from_secs(20), "the fault", |s| s["mode"] == "fault").await;
    assert_eq!(s["latched"]["reason"], "stale_state", "{s}");
    assert_eq!(s["torque_nm"], serde_json::json!([0.0, 0.0]), "{s}");
    assert_eq!(s["degraded"], serde_json::json!(["embedded-sim"]), "{s}");
    let (status, health) = healthz(&gw).await;
    assert_eq!(status, 200, "the control loop still ticks: {health}");
    assert_eq!(health["status"], "degraded", "{health}");
    assert_eq!(health["degraded"], serde_json::json!(["embedded-sim"]), "{health}");
    assert_eq!(failures(&gw, "embedded-sim").await, Some(1));
    assert!(gw.logged("panic in thread 'embedded-sim'"));
}

/// The log's budget (`[log] max_lines_per_s = 50`): 2 000 refused PARAM_SETs in about a
/// second, each a warning, leave at most 50 lines in any second of the log and a line that
/// counts the rest.
#[tokio::test(flavor = "multi_thread")]
async fn a_flood_of_refusals_cannot_grow_the_log_faster_than_its_budget() {
    let gcs_port = free_udp_port();
    let text = config_text(&[NO_ZENOH])
        + "\n[log]\nmax_lines_per_s = 50\n"
        + &ground_station_section(gcs_port);
    let gw = Gateway::start_with_text("log-budget", &text);
    let link = ground_station(gcs_port);
    let refused = mavlink::dialects::common::MavMessage::PARAM_SET(
        mavlink::dialects::common::PARAM_SET_DATA {
            param_value: f32::NAN,
            target_system: 1,
            target_component: 1,
            param_id: "K1".into(),
            param_type: mavlink::dialects::common::MavParamType::MAV_PARAM_TYPE_REAL32,
        },
    );
    let log = gw.log_handle();
    let before = log.lock().len();
    for _ in 0..2000 {
        link.send(&refused).unwrap();
        std::thread::sleep(Duration::from_micros(300));
    }
    let reported = Instant::now();
    while !gw.logged("lines dropped over the budget of 50 a second") {
        assert!(reported.elapsed() < Duration::from_secs(10), "no report of the dropped lines");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let lines: Vec<String> = log.lock()[before..].to_vec();
    let refusals = lines.iter().filter(|l| l.contains("PARAM_SET refused")).count();
    let dropped: u64 = lines
        .iter()
        .filter_map(|l| l.split("log: ").nth(1)?.split(' ').next()?.parse::<u64>().ok())
        .sum();
    println!("log budget: {refusals} refusals logged, {dropped} dropped, of 2000 sent");
    assert!(refusals > 0 && refusals <= 50 * 3, "{refusals} refusal lines in about 2 s");
    assert!(dropped >= 2000 - 50 * 3 - 100, "dropped {dropped}");
}
