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

/// SSE at 50, 200 and 500 Hz of the 500 Hz loop: each tick at most once, spaced as the
/// decimation says (no repeats, no lost ticks), the rate within 2 % in tick time; the
/// wall-clock rate is printed.
#[tokio::test(flavor = "multi_thread")]
async fn telemetry_keeps_the_rate_tick_for_tick_up_to_the_loop_rate() {
    let gw =
        Gateway::start("sse-rates", &[("[zenoh]\nenabled = true", "[zenoh]\nenabled = false")]);
    for rate in [50.0_f64, 200.0, 500.0] {
        let url = gw.url(&format!("/v1/telemetry?rate_hz={rate}"));
        let mut body = client().get(url).send().await.unwrap().bytes_stream();
        let (start, mut text) = (Instant::now(), String::new());
        while start.elapsed() < Duration::from_secs(3) {
            if let Ok(Some(Ok(chunk))) =
                tokio::time::timeout(Duration::from_millis(200), body.next()).await
            {
                text.push_str(&String::from_utf8_lossy(&chunk));
            }
        }
        let wall = start.elapsed().as_secs_f64();
        let seqs: Vec<u64> = text
            .split("event: state\n")
            .skip(1)
            .filter_map(|e| e.lines().find_map(|l| l.strip_prefix("data: ")))
            .filter_map(|d| serde_json::from_str::<serde_json::Value>(d).ok())
            .map(|s| s["seq"].as_u64().unwrap())
            .collect();
        let every = 500.0 / rate;
        // From the second event: the first is the tick current at subscription.
        let seqs = &seqs[1..];
        let gaps: Vec<u64> = seqs.windows(2).map(|w| w[1] - w[0]).collect();
        let (lo, hi) = (every.floor() as u64, every.ceil() as u64);
        assert!(gaps.iter().all(|g| (lo..=hi).contains(g)), "{rate} Hz: gaps {gaps:?}");
        let span_s = (seqs[seqs.len() - 1] - seqs[0]) as f64 / 500.0;
        let in_ticks = (seqs.len() - 1) as f64 / span_s;
        println!(
            "sse: asked {rate} Hz: {} events, {in_ticks:.1} per second of ticks, {:.1} per wall second",
            seqs.len(),
            seqs.len() as f64 / wall
        );
        assert!((in_ticks / rate - 1.0).abs() < 0.02, "{rate} Hz asked, {in_ticks} delivered");
    }
}

/// Inputs at each door's size limit and past it — 50 HTTP bodies of 1 MiB (the body limit)
/// and 20 teleop frames of 1 MiB (the frame limit is 1 KiB: the session ends) — are refused,
/// and, once one such burst has sized the allocator's arenas, two more leave the gateway's
/// memory within 10 MB of where it was (a leak of what they sent would be 140 MB).
#[tokio::test(flavor = "multi_thread")]
async fn a_burst_of_the_largest_inputs_is_refused_and_leaves_memory_where_it_was() {
    let gw = Gateway::start("burst", &[]);
    let url = gw.url("/v1/teleop").replacen("http://", "ws://", 1);
    // Warm up: one of each, so the comparison starts with the buffers a door always has.
    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    ws.send(Message::Text(r#"{"v_mps": 0, "omega_radps": 0}"#.into())).await.unwrap();
    let body = vec![b' '; 1 << 20];
    let post = |body: Vec<u8>| {
        client()
            .post(gw.url("/v1/trajectories"))
            .header("content-type", "application/json")
            .body(body)
            .send()
    };
    post(body.clone()).await.unwrap();
    let (post, body, url) = (&post, &body, &url);
    let burst = || async move {
        for _ in 0..5 {
            let answers = futures::future::join_all((0..10).map(|_| post(body.clone()))).await;
            for a in answers {
                let status = a.unwrap().status().as_u16();
                assert!(matches!(status, 400 | 413), "a 1 MiB body of spaces: {status}");
            }
        }
        for _ in 0..20 {
            let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
            let _ = ws.send(Message::Text("x".repeat(1 << 20).into())).await;
            let end = tokio::time::timeout(Duration::from_secs(5), ws.next()).await.unwrap();
            assert!(
                !matches!(end, Some(Ok(Message::Text(_)))),
                "a 1 MiB teleop frame was read and answered: {end:?}"
            );
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    };
    burst().await;
    let start = rss_kib(gw.pid());
    burst().await;
    burst().await;
    let end = rss_kib(gw.pid());
    println!(
        "burst: RSS {start} KiB after the first burst, {end} KiB after two more ({:+} KiB)",
        end as i64 - start as i64
    );
    assert!(end < start + 10 * 1024, "RSS {start} → {end} KiB");
    assert_eq!(state(&gw).await["mode"], "disarmed", "nothing moved");
    // Each refusal counted once at its door: the 151 bodies, the 60 frames and the warm-up
    // setpoint (teleop while disarmed).
    let counts = [refused(&gw, "http").await, refused(&gw, "teleop").await];
    assert_eq!(counts, [151.0, 61.0], "refusals counted at http and teleop");
    assert_eq!(refused(&gw, "zenoh").await, 0.0, "no Zenoh input came");
}
