//! The live streams: teleop over WebSocket (with its deadline's controlled stop) and
//! telemetry over Server-Sent Events at the requested rate.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::time::{Duration, Instant};

use common::*;
use futures::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;

#[tokio::test(flavor = "multi_thread")]
async fn teleop_drives_and_a_silent_stream_stops_within_the_limits() {
    let gw = Gateway::start("teleop", &[]);
    post(&gw, "/v1/arm").await;
    let url = gw.url("/v1/teleop").replacen("http://", "ws://", 1);
    let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    // A bad setpoint gets an error frame and changes nothing.
    ws.send(Message::Text(r#"{"v_mps": "fast", "omega_radps": 0}"#.into())).await.unwrap();
    let reply =
        tokio::time::timeout(Duration::from_secs(2), ws.next()).await.unwrap().unwrap().unwrap();
    assert!(reply.to_text().unwrap().contains("invalid_setpoint"), "{reply:?}");
    // 20 Hz setpoints for 3 s.
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(3) {
        ws.send(Message::Text(r#"{"v_mps": 0.6, "omega_radps": 0.3}"#.into())).await.unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let s = state(&gw).await;
    assert_eq!(s["mode"], "tracking");
    assert!(
        (f(&s, "vr_mps") - 0.6).abs() < 1e-9 && (f(&s, "omegar_radps") - 0.3).abs() < 1e-9,
        "{s}"
    );
    assert!((f(&s, "v_mps") - 0.6).abs() < 0.02, "the rover follows: {s}");
    // Silence: past the 0.5 s deadline the reference brakes at 0.5 m/s² (1.2 s from 0.6 m/s).
    let silent = Instant::now();
    let s = wait_for(&gw, Duration::from_secs(5), "the controlled stop", |s| s["mode"] == "armed")
        .await;
    let took = silent.elapsed().as_secs_f64();
    assert!(
        (1.5..3.0).contains(&took),
        "stopped after {took} s (deadline 0.5 s + 1.2 s of braking)"
    );
    assert_eq!(f(&s, "vr_mps"), 0.0);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let held = state(&gw).await;
    assert!(f(&held, "v_mps").abs() < 0.01, "holds at rest: {held}");
}

#[tokio::test(flavor = "multi_thread")]
async fn telemetry_streams_at_the_requested_rate() {
    let gw = Gateway::start("sse", &[]);
    let r = client().get(gw.url("/v1/telemetry?rate_hz=20")).send().await.unwrap();
    assert_eq!(r.headers()["content-type"], "text/event-stream");
    let mut body = r.bytes_stream();
    let start = Instant::now();
    let mut text = String::new();
    while start.elapsed() < Duration::from_millis(2000) {
        if let Ok(Some(Ok(chunk))) =
            tokio::time::timeout(Duration::from_millis(200), body.next()).await
        {
            text.push_str(&String::from_utf8_lossy(&chunk));
        }
    }
    let events = text.matches("event: state").count();
    assert!((30..=45).contains(&events), "{events} state events in 2 s at 20 Hz");
    let first = text.lines().find_map(|l| l.strip_prefix("data: ")).unwrap();
    let s: serde_json::Value = serde_json::from_str(first).unwrap();
    assert_eq!(s["mode"], "disarmed");
    for rate in ["0", "1e-30", "1e9", "nan"] {
        let bad =
            client().get(gw.url(&format!("/v1/telemetry?rate_hz={rate}"))).send().await.unwrap();
        assert_eq!(bad.status().as_u16(), 400, "rate_hz={rate}");
        let body: serde_json::Value = bad.json().await.unwrap();
        assert_eq!(body["field"], "rate_hz", "{body}");
    }
    assert_eq!(client().get(gw.url("/healthz")).send().await.unwrap().status().as_u16(), 200);
}
