//! Every door locked and never jammed, on the gateway binary over its embedded simulator:
//! a web page on another origin cannot command the rover (form POST, WebSocket, DNS
//! rebinding), the e-stop answers while planners are busy with long paths, and the service
//! refuses what it cannot do (a full queue, a trajectory while e-stopped) without changing
//! anything.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::time::{Duration, Instant};

use common::*;

const NO_ZENOH: (&str, &str) = ("[zenoh]\nenabled = true", "[zenoh]\nenabled = false");

/// A client as a browser page would be: no `X-UGV-Client`, and whatever Origin it is given.
fn browser() -> reqwest::Client {
    reqwest::Client::builder().timeout(Duration::from_secs(10)).build().unwrap()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_cross_origin_form_post_and_websocket_are_refused() {
    let gw = Gateway::start("doors-origin", &[NO_ZENOH]);
    let form = |path: &str, origin: Option<&str>| {
        let mut r = browser()
            .post(gw.url(path))
            .header("content-type", "application/x-www-form-urlencoded")
            .body("a=1");
        if let Some(o) = origin {
            r = r.header("origin", o);
        }
        r.send()
    };
    for path in ["/v1/reset", "/v1/arm", "/v1/disarm"] {
        let r = form(path, Some("http://evil.example")).await.unwrap();
        assert_eq!(r.status().as_u16(), 403, "{path}");
        let body: serde_json::Value = r.json().await.unwrap();
        assert_eq!(body["error"], "forbidden_origin", "{body}");
        // Without an Origin (an old browser, a no-cors fetch), the form's type still fails.
        let r = form(path, None).await.unwrap();
        assert_eq!(r.status().as_u16(), 415, "{path}");
    }
    assert_eq!(state(&gw).await["mode"], "disarmed", "nothing reached the control loop");

    // A WebSocket from a foreign page is refused at the handshake; our own page gets one.
    let ws = |origin: &str| {
        use tokio_tungstenite::tungstenite::client::IntoClientRequest;
        let mut request =
            gw.url("/v1/teleop").replace("http://", "ws://").into_client_request().unwrap();
        request.headers_mut().insert("origin", origin.parse().unwrap());
        tokio_tungstenite::connect_async(request)
    };
    let refused = ws("http://evil.example").await;
    assert!(refused.is_err(), "a cross-origin WebSocket was accepted");
    let own = gw.base.clone();
    assert!(ws(&own).await.is_ok(), "the same-origin WebSocket was refused");
}

#[tokio::test(flavor = "multi_thread")]
async fn a_dns_rebinding_host_is_refused() {
    let gw = Gateway::start("doors-host", &[NO_ZENOH]);
    let port = gw.base.rsplit(':').next().unwrap().to_string();
    let get = |host: String| browser().get(gw.url("/v1/state")).header("host", host).send();
    let r = get(format!("evil.example:{port}")).await.unwrap();
    assert_eq!(r.status().as_u16(), 421);
    let body: serde_json::Value = r.json().await.unwrap();
    assert_eq!(body["error"], "unknown_host", "{body}");
    assert_eq!(get(format!("localhost:{port}")).await.unwrap().status().as_u16(), 200);
    assert_eq!(get(format!("127.0.0.1:{port}")).await.unwrap().status().as_u16(), 200);
}

#[tokio::test(flavor = "multi_thread")]
async fn binding_the_network_without_a_token_is_refused_unless_the_config_says_so() {
    let check = |text: &str| {
        let dir = temp_dir("doors-bind");
        let path = dir.join("gateway.toml");
        std::fs::write(&path, text).unwrap();
        std::process::Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
            .arg("--check-config")
            .arg(&path)
            .env_remove("UGV_API_TOKEN")
            .output()
            .unwrap()
    };
    let open = config_text(&[("bind = \"127.0.0.1:8080\"", "bind = \"0.0.0.0:8080\""), NO_ZENOH]);
    let out = check(&open);
    assert!(!out.status.success());
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(said.contains("http.bind") && said.contains("allow_unauthenticated_network"), "{said}");
    let plaintext = "[http]\nallow_plaintext_network = true\n";
    let allowed = open.replace("[http]\n", "[http]\nallow_unauthenticated_network = true\n");
    let allowed = allowed.replace("[http]\n", plaintext);
    assert!(
        check(&allowed).status.success(),
        "{}",
        String::from_utf8_lossy(&check(&allowed).stderr)
    );
    let with_token = open.replace(
        "# token = \"at-least-16-characters\"",
        "token = \"correct-horse-battery-staple\"",
    );
    // A token alone is not enough: it would cross the network in plain text.
    let out = check(&with_token);
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && said.contains("http.tls"), "{said}");
    assert!(said.contains("allow_plaintext_network"), "{said}");
    assert!(check(&with_token.replace("[http]\n", plaintext)).status.success());
    let tls = "[http]\ntls = { cert = \"/etc/ugv/cert.pem\", key = \"/etc/ugv/key.pem\" }\n";
    assert!(check(&with_token.replace("[http]\n", tls)).status.success());
}

/// A loop through `n` points on a circle of 20 m: seconds of planning.
fn long_path(n: usize) -> String {
    let points: Vec<String> = (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            format!(r#"{{"x_m": {:.4}, "y_m": {:.4}}}"#, 20.0 * a.cos(), 20.0 * a.sin())
        })
        .collect();
    format!(r#"{{"kind": "waypoints", "points": [{}]}}"#, points.join(","))
}

/// Prints (a benchmark; asserts only that every e-stop is answered) the e-stop latency while
/// four clients keep the planners busy with 10 000-point paths.
#[tokio::test(flavor = "multi_thread")]
async fn the_estop_answers_while_four_clients_plan_long_paths() {
    let gw = Gateway::start("doors-estop", &[NO_ZENOH]);
    let body = long_path(10_000);
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let planning: Vec<_> = (0..4)
        .map(|_| {
            let (url, body, done) = (gw.url("/v1/trajectories"), body.clone(), done.clone());
            tokio::spawn(async move {
                let mut answers = Vec::new();
                while !done.load(std::sync::atomic::Ordering::Acquire) {
                    let r = client()
                        .post(&url)
                        .header("content-type", "application/json")
                        .body(body.clone())
                        .timeout(Duration::from_secs(60))
                        .send()
                        .await
                        .unwrap();
                    answers.push(r.status().as_u16());
                }
                answers
            })
        })
        .collect();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut took = Vec::new();
    for _ in 0..100 {
        let t = Instant::now();
        let (status, body) = post(&gw, "/v1/estop").await;
        took.push(t.elapsed().as_secs_f64() * 1e3);
        assert_eq!((status, body["mode"].as_str()), (200, Some("e_stopped")), "{body}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let health = client().get(gw.url("/healthz")).send().await.unwrap();
    assert_eq!(health.status().as_u16(), 200, "the loop and the API stay live");
    done.store(true, std::sync::atomic::Ordering::Release);
    let mut answers = Vec::new();
    for p in planning {
        answers.extend(p.await.unwrap());
    }
    took.sort_by(f64::total_cmp);
    let pct = |p: f64| took[((took.len() - 1) as f64 * p).round() as usize];
    println!(
        "doors: e-stop while 4 clients plan 10 000-point paths ({} plans answered meanwhile): p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms over {} e-stops",
        answers.len(),
        pct(0.5),
        pct(0.99),
        pct(1.0),
        took.len()
    );
    // Planned and refused (e-stopped: 409; the start is 20 m away: 409), or over a budget.
    assert!(answers.iter().all(|s| [409, 413, 422].contains(s)), "{answers:?}");
}

#[tokio::test(flavor = "multi_thread")]
async fn the_service_refuses_what_it_cannot_do_and_changes_nothing() {
    let gw = Gateway::start("doors-service", &[NO_ZENOH]);
    let line = |s: f64| {
        format!(r#"{{"kind": "primitive", "shape": "line", "speed_mps": {s}, "duration_s": 60}}"#)
    };
    wait_for(&gw, Duration::from_secs(5), "the first ticks", |s| s["ticks"].as_f64() > Some(10.0))
        .await;
    // A 201 is visible to the very next read, every time.
    for k in 0..30 {
        let (status, info) = post_json(&gw, "/v1/trajectories", &line(0.5)).await;
        assert_eq!(status, 201, "{info}");
        let current: serde_json::Value = get_json(&gw, "/v1/trajectories/current").await;
        assert_eq!(current["id"], info["id"], "try {k}: the GET after the 201 showed {current}");
    }
    arm_when_ready(&gw, Duration::from_secs(5)).await;
    // Sixteen may wait; the seventeenth is 409 and changes nothing.
    for _ in 0..16 {
        assert_eq!(post_json(&gw, "/v1/trajectories?mode=queue", &line(0.5)).await.0, 201);
    }
    let before = state(&gw).await;
    let (status, body) = post_json(&gw, "/v1/trajectories?mode=queue", &line(0.5)).await;
    assert_eq!((status, body["error"].as_str()), (409, Some("queue_full")), "{body}");
    let after = state(&gw).await;
    assert_eq!(after["queued"], 16);
    assert_eq!(after["trajectory_id"], before["trajectory_id"], "the active one stays");
    // While e-stopped a trajectory is refused, not accepted and dropped at reset.
    assert_eq!(post(&gw, "/v1/estop").await.0, 200);
    let (status, body) = post_json(&gw, "/v1/trajectories", &line(0.5)).await;
    assert_eq!((status, body["error"].as_str()), (409, Some("refused")), "{body}");
    assert!(body["detail"].as_str().unwrap().contains("reset"), "{body}");
}

/// A raw HTTP/1.1 connection to the gateway, for what a well-behaved client never does.
struct Raw(tokio::net::TcpStream);

impl Raw {
    async fn connect(gw: &Gateway) -> Raw {
        Raw(tokio::net::TcpStream::connect(gw.base.trim_start_matches("http://")).await.unwrap())
    }

    async fn send(&mut self, text: &str) {
        use tokio::io::AsyncWriteExt;
        self.0.write_all(text.replace('\n', "\r\n").as_bytes()).await.unwrap();
    }

    /// What arrives within `within`, until the server closes (or the time is up).
    async fn read(&mut self, within: Duration) -> (String, bool) {
        use tokio::io::AsyncReadExt;
        let (mut got, mut buf) = (Vec::new(), [0u8; 4096]);
        let deadline = tokio::time::Instant::now() + within;
        loop {
            match tokio::time::timeout_at(deadline, self.0.read(&mut buf)).await {
                Ok(Ok(0)) | Ok(Err(_)) => return (String::from_utf8_lossy(&got).into(), true),
                Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
                Err(_) => return (String::from_utf8_lossy(&got).into(), false),
            }
        }
    }
}

fn request(method: &str, path: &str) -> String {
    format!("{method} {path} HTTP/1.1\nhost: 127.0.0.1\nx-ugv-client: test\ncontent-length: 0\n\n")
}

#[tokio::test(flavor = "multi_thread")]
async fn at_the_connection_limit_the_estop_still_answers_and_slow_clients_are_cut_off() {
    let limits = "body_limit_bytes = 1048576\nmax_connections = 4\nreserved_connections = 2\n\
                  header_timeout_s = 3.0\nbody_timeout_s = 1.0";
    let gw =
        Gateway::start("doors-connections", &[NO_ZENOH, ("body_limit_bytes = 1048576", limits)]);
    wait_for(&gw, Duration::from_secs(5), "the first ticks", |s| s["ticks"].as_f64() > Some(10.0))
        .await;
    // Four telemetry streams hold every connection of the API.
    let mut streams = Vec::new();
    for _ in 0..4 {
        let mut c = Raw::connect(&gw).await;
        c.send(&request("GET", "/v1/telemetry?rate_hz=1")).await;
        let (head, closed) = c.read(Duration::from_millis(1500)).await;
        assert!(head.starts_with("HTTP/1.1 200") && !closed, "{head}");
        streams.push(c);
    }
    // Past the limit: anything but the e-stop is a 503 in words, one request per connection.
    let mut c = Raw::connect(&gw).await;
    c.send(&request("GET", "/v1/state")).await;
    let (answer, closed) = c.read(Duration::from_secs(5)).await;
    assert!(answer.starts_with("HTTP/1.1 503") && answer.contains("at_capacity"), "{answer}");
    assert!(closed, "a reserved connection serves one request");
    // The e-stop gets through.
    let mut c = Raw::connect(&gw).await;
    c.send(&request("POST", "/v1/estop")).await;
    let (answer, _) = c.read(Duration::from_secs(5)).await;
    assert!(answer.starts_with("HTTP/1.1 200") && answer.contains("e_stopped"), "{answer}");
    // Both reserved connections held by silent clients: the next is closed unanswered.
    let (mut idle_a, mut idle_b) = (Raw::connect(&gw).await, Raw::connect(&gw).await);
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut c = Raw::connect(&gw).await;
    let (answer, closed) = c.read(Duration::from_secs(2)).await;
    assert!(closed && answer.is_empty(), "past the reserve: {answer:?}");
    // A client that sends no request head is cut off after header_timeout_s.
    let t = Instant::now();
    let (answer, closed) = idle_a.read(Duration::from_secs(20)).await;
    println!(
        "doors: a silent reserved connection closed after {:.2} s (at most 1 s on the reserve)",
        t.elapsed().as_secs_f64()
    );
    assert!(closed && answer.is_empty(), "{answer:?}");
    assert!(idle_b.read(Duration::from_secs(20)).await.1);

    // Streams closed, the API is back (once the server's next write finds each stream gone,
    // within a second at 1 Hz); a keep-alive connection left idle is closed too.
    drop(streams);
    let deadline = Instant::now() + Duration::from_secs(20);
    let (answer, closed) = loop {
        let mut c = Raw::connect(&gw).await;
        c.send(&request("GET", "/v1/state")).await;
        let (answer, closed) = c.read(Duration::from_secs(20)).await;
        if !answer.contains("at_capacity") || Instant::now() > deadline {
            break (answer, closed);
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(answer.starts_with("HTTP/1.1 200") && closed, "idle keep-alive: {answer:?} {closed}");

    // A body that never finishes is cut off after body_timeout_s with the documented JSON.
    let mut c = Raw::connect(&gw).await;
    c.send(
        "POST /v1/trajectories HTTP/1.1\nhost: 127.0.0.1\ncontent-type: application/json\n\
         content-length: 100\n\n{\"kind\":",
    )
    .await;
    let (answer, _) = c.read(Duration::from_secs(10)).await;
    assert!(answer.starts_with("HTTP/1.1 4") && answer.contains("\"error\""), "{answer}");
    println!("doors: an unfinished body: {}", answer.lines().next().unwrap_or(""));
}

/// What the reserve serves while 1 000 connections sit idle: every API connection and every
/// reserved one taken, the rest closed at once; the reserve's silent holders go within a
/// second, and a monitor's `/healthz`, `/metrics` and the e-stop get through.
#[tokio::test(flavor = "multi_thread")]
async fn a_thousand_idle_connections_leave_health_metrics_and_the_estop_answering() {
    let gw = Gateway::start("doors-idle", &[NO_ZENOH]);
    wait_for(&gw, Duration::from_secs(5), "the first ticks", |s| s["ticks"].as_f64() > Some(10.0))
        .await;
    let mut idle = Vec::new();
    for _ in 0..1000 {
        idle.push(Raw::connect(&gw).await);
    }
    let t = Instant::now();
    let ask = |method: &'static str, path: &'static str| {
        let gw = &gw;
        async move {
            let deadline = Instant::now() + Duration::from_secs(15);
            loop {
                let mut c = Raw::connect(gw).await;
                c.send(&request(method, path)).await;
                let (answer, _) = c.read(Duration::from_secs(5)).await;
                if !answer.is_empty() || Instant::now() > deadline {
                    return answer;
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    };
    let health = ask("GET", "/healthz").await;
    println!(
        "doors: /healthz answered {:.2} s after 1 000 idle connections",
        t.elapsed().as_secs_f64()
    );
    assert!(health.starts_with("HTTP/1.1 200") && health.contains("\"mode\""), "{health:?}");
    let metrics = ask("GET", "/metrics").await;
    assert!(metrics.starts_with("HTTP/1.1 200") && metrics.contains("ugv_mode"), "{metrics:?}");
    // The API itself is still held by the idle connections: the reserve says so in words.
    let api = ask("GET", "/v1/state").await;
    assert!(api.starts_with("HTTP/1.1 503") && api.contains("at_capacity"), "{api:?}");
    let stop = ask("POST", "/v1/estop").await;
    assert!(stop.starts_with("HTTP/1.1 200") && stop.contains("e_stopped"), "{stop:?}");
    drop(idle);
}

/// 100 clients each send a body one byte every 300 ms: every one is answered 408 at the
/// whole-body deadline (`body_timeout_s` = 2), however steadily its bytes come.
#[tokio::test(flavor = "multi_thread")]
async fn a_hundred_trickled_bodies_are_cut_off_at_the_body_deadline() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let timeout =
        ("body_limit_bytes = 1048576", "body_limit_bytes = 1048576\nbody_timeout_s = 2.0");
    let gw = Gateway::start("doors-trickle", &[NO_ZENOH, timeout]);
    let addr = gw.base.trim_start_matches("http://").to_string();
    let start = Instant::now();
    let clients: Vec<_> = (0..100)
        .map(|_| {
            let addr = addr.clone();
            tokio::spawn(async move {
                let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
                let head = "POST /v1/trajectories HTTP/1.1\r\nhost: 127.0.0.1\r\n\
                            content-type: application/json\r\ncontent-length: 1000\r\n\r\n";
                s.write_all(head.as_bytes()).await.unwrap();
                let mut got = Vec::new();
                let mut buf = [0u8; 1024];
                let until = tokio::time::Instant::now() + Duration::from_secs(30);
                while tokio::time::Instant::now() < until {
                    if s.write_all(b" ").await.is_err() {
                        break;
                    }
                    match tokio::time::timeout(Duration::from_millis(300), s.read(&mut buf)).await {
                        Ok(Ok(0)) | Ok(Err(_)) => break,
                        Ok(Ok(n)) => got.extend_from_slice(&buf[..n]),
                        Err(_) => {}
                    }
                }
                (String::from_utf8_lossy(&got).into_owned(), start.elapsed())
            })
        })
        .collect();
    let mut slowest = Duration::ZERO;
    for client in clients {
        let (answer, took) = client.await.unwrap();
        assert!(
            answer.starts_with("HTTP/1.1 408") && answer.contains("body_timeout"),
            "{answer:?}"
        );
        slowest = slowest.max(took);
    }
    println!("doors: 100 trickled bodies all answered 408 within {:.2} s", slowest.as_secs_f64());
    assert!(slowest < Duration::from_secs(25), "a trickled body outlived its deadline");
}

/// One client floods dry-run plans from 127.0.0.1 beside a normal client on 127.0.0.2: the
/// flooder gets its burst, then 429 with `Retry-After`; the other plans as if alone.
#[tokio::test(flavor = "multi_thread")]
async fn a_flooding_client_is_held_to_its_rate_while_another_plans() {
    let rate = (SHIPPED_RATE_LIMIT, "rate_limit = { requests_per_s = 1.0, burst = 5 }");
    let gw = Gateway::start("doors-flood", &[NO_ZENOH, rate]);
    let from = |ip: &str| {
        let mut h = reqwest::header::HeaderMap::new();
        h.insert("x-ugv-client", "flood-test".parse().unwrap());
        reqwest::Client::builder()
            .local_address(ip.parse::<std::net::IpAddr>().unwrap())
            .default_headers(h)
            .timeout(Duration::from_secs(20))
            .build()
            .unwrap()
    };
    let (flooder, other) = (from("127.0.0.1"), from("127.0.0.2"));
    let plan = |c: &reqwest::Client| {
        c.post(gw.url("/v1/trajectories?dry_run=true"))
            .header("content-type", "application/json")
            .body(r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 5}"#)
            .send()
    };
    let (mut ok, mut limited, mut retry_after) = (0, 0, Vec::new());
    let flood = Instant::now();
    for _ in 0..30 {
        let r = plan(&flooder).await.unwrap();
        match r.status().as_u16() {
            200 => ok += 1,
            429 => {
                limited += 1;
                let after = r.headers()["retry-after"].to_str().unwrap().parse::<u64>().unwrap();
                retry_after.push(after);
                let body: serde_json::Value = r.json().await.unwrap();
                assert_eq!(body["error"], "rate_limited", "{body}");
            }
            s => panic!("flooding: {s} {}", r.text().await.unwrap()),
        }
    }
    let took = flood.elapsed().as_secs_f64();
    println!("doors: a flood of 30 plans in {took:.2} s: {ok} planned, {limited} answered 429");
    // The burst, then one a second while the flood lasted (however slowly the host plans).
    let most = 5 + took.ceil() as usize;
    assert!((5..=most).contains(&ok) && limited == 30 - ok, "{ok} planned, {limited} refused");
    assert!(limited > 0, "the flood was never held back");
    assert!(retry_after.iter().all(|s| (1..=2).contains(s)), "Retry-After {retry_after:?}");
    let r = plan(&other).await.unwrap();
    assert_eq!(r.status().as_u16(), 200, "the other client was held back too");
    // Waiting as told, the flooder plans again; reads were never limited.
    assert_eq!(flooder.get(gw.url("/v1/state")).send().await.unwrap().status().as_u16(), 200);
    tokio::time::sleep(Duration::from_secs(retry_after[retry_after.len() - 1])).await;
    assert_eq!(plan(&flooder).await.unwrap().status().as_u16(), 200);
}

/// With `http.token` set, the token holder behind the flooder's own address keeps its own
/// bucket; a wrong token buys none (it shares the flooder's).
#[tokio::test(flavor = "multi_thread")]
async fn behind_one_address_the_token_holder_is_not_drained_by_a_flood() {
    let rate = (SHIPPED_RATE_LIMIT, "rate_limit = { requests_per_s = 0.1, burst = 3 }");
    let token =
        ("# token = \"at-least-16-characters\"", "token = \"correct-horse-battery-staple\"");
    let gw = Gateway::start("doors-flood-token", &[NO_ZENOH, rate, token]);
    let plan = |bearer: Option<&str>| {
        let mut r = client()
            .post(gw.url("/v1/trajectories?dry_run=true"))
            .header("content-type", "application/json")
            .body(r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 5}"#);
        if let Some(t) = bearer {
            r = r.bearer_auth(t);
        }
        async move { r.send().await.unwrap().status().as_u16() }
    };
    // Without the token: through the limiter to the 401, three times, then 429.
    let flood: Vec<u16> = futures::future::join_all((0..6).map(|_| plan(None))).await;
    assert_eq!(flood.iter().filter(|s| **s == 401).count(), 3, "{flood:?}");
    assert_eq!(flood.iter().filter(|s| **s == 429).count(), 3, "{flood:?}");
    assert_eq!(plan(Some("a-made-up-token-of-some-length")).await, 429, "a wrong token");
    assert_eq!(plan(Some("correct-horse-battery-staple")).await, 200, "the operator plans");
}

/// A browser's teleop WebSocket carries the token as a subprotocol (`ugv.bearer.<hex>`), not
/// in its URL: the right one opens the session with `ugv.teleop.v1` selected, a wrong one
/// or none is refused at the handshake.
#[tokio::test(flavor = "multi_thread")]
async fn a_websocket_token_travels_as_a_subprotocol() {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let token = "correct-horse-battery-staple";
    let with_token =
        ("# token = \"at-least-16-characters\"", "token = \"correct-horse-battery-staple\"");
    let gw = Gateway::start("doors-ws-token", &[NO_ZENOH, with_token]);
    let hex = |t: &str| t.bytes().map(|b| format!("{b:02x}")).collect::<String>();
    let open = |protocols: String| {
        let mut request =
            gw.url("/v1/teleop").replace("http://", "ws://").into_client_request().unwrap();
        request.headers_mut().insert("sec-websocket-protocol", protocols.parse().unwrap());
        tokio_tungstenite::connect_async(request)
    };
    let (_, response) = open(format!("ugv.teleop.v1, ugv.bearer.{}", hex(token))).await.unwrap();
    assert_eq!(response.headers()["sec-websocket-protocol"], "ugv.teleop.v1");
    for offered in
        [format!("ugv.teleop.v1, ugv.bearer.{}", hex("not-the-token")), "ugv.teleop.v1".into()]
    {
        let refused = open(offered.clone()).await;
        let status = match refused {
            Err(tokio_tungstenite::tungstenite::Error::Http(r)) => r.status().as_u16(),
            other => panic!("{offered}: {other:?}"),
        };
        assert_eq!(status, 401, "{offered}");
    }
}
