//! Gateway benchmarks that print numbers (run against a release build):
//!
//!     cargo build --release -p ugv-gateway && cargo run --release -p ugv-gateway --example bench
//!
//! For control rates of 500 Hz and 1 kHz, on the embedded simulator while tracking a
//! circle: tick-period jitter (p50/p99 from the gateway's histogram, and max), overruns,
//! HTTP trajectory POST latency (p50/p99, sequential) and throughput (8 concurrent
//! clients), Zenoh telemetry at 500 Hz to two subscribers at once (messages, distinct
//! ticks, repeats, ticks missed), ROS 2 odometry to a Python rmw_zenoh-style subscriber
//! (`tests/zenoh/odom_rate.py`: rate, latency), the MCAP recorder at the control rate
//! (messages/s, MB/s, drops), the tick's p99 compute time with recording on and off, and
//! the gateway's RSS.
//!
//! `bench gcs [RATE] [SECONDS]` only floods the ground-station link (`udpin:`) with RATE
//! HEARTBEAT datagrams a second (default 14 000, for 5 s) and prints how many the link read
//! and how many the kernel dropped (`ugv_gcs_messages_total`, `ugv_gcs_kernel_drops_total`).
//!
//! `bench fuzz [N]` sends N inputs (default 10⁶; see [`fuzz`]) to a gateway on its embedded
//! simulator, half while it is disarmed and half while it tracks a circle, and prints what
//! came of them.
//!
//! `bench rss [N]` only POSTs N trajectories (default 100 000) and prints the gateway's RSS
//! after the first thousand and at the end: the service keeps records of the newest ones
//! only. `UGV_GATEWAY_BIN` runs another build of the gateway (a debug one, say).

#![allow(clippy::unwrap_used)] // a benchmark tool: a panic is its error report

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

struct Gateway {
    child: Child,
    base: String,
    zenoh: String,
    /// Bytes the gateway logged so far, and its lines that report a panic.
    logged: Arc<(AtomicU64, AtomicU64)>,
}

impl Drop for Gateway {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn recordings_dir() -> std::path::PathBuf {
    std::env::temp_dir().join("ugv-bench-recordings")
}

fn start(rate_hz: u32, recording: bool) -> Gateway {
    start_with(rate_hz, recording, "")
}

fn start_with(rate_hz: u32, recording: bool, extra: &str) -> Gateway {
    let zport = free_port();
    let _ = std::fs::remove_dir_all(recordings_dir());
    let dir = format!("dir = {:?}", recordings_dir().to_str().unwrap());
    let text = std::fs::read_to_string("configs/sim.toml")
        .expect("run from the workspace root")
        .replace("bind = \"127.0.0.1:8080\"", "bind = \"127.0.0.1:0\"")
        .replace("rate_hz = 500\n", &format!("rate_hz = {rate_hz}\n"))
        .replace("telemetry_rate_hz = 50.0", "telemetry_rate_hz = 500.0")
        // One benchmark client is one address: the shipped per-client limit would measure itself.
        .replace(
            "rate_limit = { requests_per_s = 10.0, burst = 20 }",
            "rate_limit = { requests_per_s = 1e6, burst = 100000 }",
        )
        .replace("enabled = true\ndir = \"recordings\"", &format!("enabled = {recording}\n{dir}"))
        .replace(
            "listen = [\"tcp/127.0.0.1:7447\"]",
            &format!("listen = [\"tcp/127.0.0.1:{zport}\"]"),
        );
    let config = std::env::temp_dir().join(format!("ugv-bench-{rate_hz}.toml"));
    std::fs::write(&config, text + extra).unwrap();
    let bin =
        std::env::var("UGV_GATEWAY_BIN").unwrap_or_else(|_| "target/release/ugv-gateway".into());
    let mut child = Command::new(&bin)
        .arg("--config")
        .arg(&config)
        .env("RUST_LOG", "warn,ugv_gateway=info")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{bin} (cargo build --release -p ugv-gateway): {e}"));
    let stdout = child.stdout.take().unwrap();
    let mut lines = BufReader::new(stdout).lines();
    let addr = loop {
        let line = lines.next().expect("the gateway logs its address").unwrap();
        if let Some(rest) = line.split("HTTP on http://").nth(1) {
            break rest.chars().take_while(|c| !c.is_whitespace() && *c != ',').collect::<String>();
        }
    };
    let logged = Arc::new((AtomicU64::new(0), AtomicU64::new(0)));
    let counts = logged.clone();
    std::thread::spawn(move || {
        for line in lines.map_while(Result::ok) {
            counts.0.fetch_add(line.len() as u64 + 1, Ordering::Relaxed);
            if line.contains("panic in thread") {
                counts.1.fetch_add(1, Ordering::Relaxed);
            }
        }
    });
    let (base, zenoh) = (format!("http://{addr}"), format!("tcp/127.0.0.1:{zport}"));
    Gateway { child, base, zenoh, logged }
}

/// A gateway at 500 Hz with a ground-station link on a free `udpin:` port, and the port.
fn start_with_ground_station() -> (Gateway, u16) {
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let section = format!(
        "\n[ground_station]\nitem_timeout_s = 1.0\nretries = 5\ntelemetry_hz = 10.0\n\n\
         [ground_station.link]\naddress = \"udpin:127.0.0.1:{port}\"\nsystem_id = 1\n\
         component_id = 1\n"
    );
    (start_with(500, false, &section), port)
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn rss_kib(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines().find_map(|l| {
                l.strip_prefix("VmRSS:")
                    .map(|v| v.trim().trim_end_matches(" kB").parse().unwrap_or(0))
            })
        })
        .unwrap_or(0)
}

const PATH: &str = r#"{"kind": "waypoints", "start_from_current_pose": true, "points": [
  {"x_m": 1, "y_m": 0}, {"x_m": 2, "y_m": 1}, {"x_m": 3, "y_m": 0}, {"x_m": 4, "y_m": 1}, {"x_m": 5, "y_m": 0},
  {"x_m": 6, "y_m": 1}, {"x_m": 7, "y_m": 0}, {"x_m": 8, "y_m": 1}, {"x_m": 9, "y_m": 0}, {"x_m": 10, "y_m": 1}]}"#;

/// RSS after the first thousand POSTs and after `n`.
async fn rss_over_posts(http: &reqwest::Client, n: usize) {
    let gw = start(500, false);
    let line = r#"{"kind": "waypoints", "start_from_current_pose": true, "points": [{"x_m": 0.5, "y_m": 0}, {"x_m": 1, "y_m": 0.2}]}"#;
    let mut warm = 0;
    let t = Instant::now();
    for k in 1..=n {
        let r = http
            .post(format!("{}/v1/trajectories", gw.base))
            .header("content-type", "application/json")
            .body(line)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 201, "POST {k}");
        if k == 1000 {
            warm = rss_kib(gw.child.id());
        }
    }
    let end = rss_kib(gw.child.id());
    println!(
        "RSS over {n} POSTs ({:.0} s): {warm} KiB after 1 000, {end} KiB at the end ({:+} KiB)",
        t.elapsed().as_secs_f64(),
        end as i64 - warm as i64
    );
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    let http = reqwest::Client::new();
    let args: Vec<String> = std::env::args().collect();
    if args.get(1).map(String::as_str) == Some("gcs") {
        let rate = args.get(2).map_or(14_000, |n| n.parse().expect("RATE: datagrams a second"));
        let seconds = args.get(3).map_or(5, |n| n.parse().expect("SECONDS"));
        flood_ground_station(&http, rate, seconds).await;
        return;
    }
    if args.get(1).map(String::as_str) == Some("fuzz") {
        let n = args.get(2).map_or(1_000_000, |n| n.parse().expect("N: inputs"));
        fuzz(&http, n).await;
        return;
    }
    if args.get(1).map(String::as_str) == Some("rss") {
        let n = args.get(2).map_or(100_000, |n| n.parse().expect("N: a number of POSTs"));
        rss_over_posts(&http, n).await;
        return;
    }
    for rate in [500, 1000] {
        let gw = start(rate, true);
        let post = |path: &str, body: &'static str| {
            http.post(format!("{}{path}", gw.base))
                .header("content-type", "application/json")
                .header("x-ugv-client", "bench")
                .body(body)
                .send()
        };
        post("/v1/trajectories", CIRCLE).await.unwrap();
        post("/v1/arm", "").await.unwrap();
        tokio::time::sleep(Duration::from_secs(10)).await;
        let m =
            http.get(format!("{}/metrics", gw.base)).send().await.unwrap().text().await.unwrap();
        let b = ugv_gateway::service::telemetry::jitter_buckets(&m);
        println!(
            "control {rate} Hz over 10 s tracking: jitter p50 <= {:.0} us, p99 <= {:.0} us, max {:.0} us, overruns {}, ticks {}, last compute {:.1} us",
            ugv_gateway::service::telemetry::bucket_quantile(&b, 0.5) * 1e6,
            ugv_gateway::service::telemetry::bucket_quantile(&b, 0.99) * 1e6,
            ugv_gateway::service::telemetry::metric(&m, "ugv_tick_jitter_max_seconds") * 1e6,
            ugv_gateway::service::telemetry::metric(&m, "ugv_tick_overruns_total"),
            ugv_gateway::service::telemetry::metric(&m, "ugv_ticks_total"),
            ugv_gateway::service::telemetry::metric(&m, "ugv_tick_compute_seconds") * 1e6,
        );
        if rate != 500 {
            report_recorder(&http, &gw).await;
            println!("  RSS {} KiB", rss_kib(gw.child.id()));
            continue;
        }

        // HTTP: sequential latency, then 8 concurrent clients.
        let mut lat = Vec::new();
        for _ in 0..300 {
            let t = Instant::now();
            let r = post("/v1/trajectories", PATH).await.unwrap();
            assert_eq!(r.status().as_u16(), 201);
            lat.push(t.elapsed().as_secs_f64());
        }
        lat.sort_by(f64::total_cmp);
        let done = Arc::new(AtomicU64::new(0));
        let t = Instant::now();
        let clients: Vec<_> = (0..8)
            .map(|_| {
                let (http, base, done) = (http.clone(), gw.base.clone(), done.clone());
                tokio::spawn(async move {
                    for _ in 0..150 {
                        let r = http
                            .post(format!("{base}/v1/trajectories"))
                            .header("content-type", "application/json")
                            .body(PATH)
                            .send()
                            .await
                            .unwrap();
                        if r.status().as_u16() == 201 {
                            done.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                })
            })
            .collect();
        for c in clients {
            c.await.unwrap();
        }
        println!(
            "  HTTP POST /v1/trajectories (10-waypoint path): p50 {:.2} ms, p99 {:.2} ms sequential; {:.0} req/s with 8 clients",
            percentile(&lat, 0.5) * 1e3,
            percentile(&lat, 0.99) * 1e3,
            done.load(Ordering::Relaxed) as f64 / t.elapsed().as_secs_f64()
        );

        // Zenoh: telemetry at 500 Hz for 5 s to two subscribers at once.
        let (a, b) = tokio::join!(zenoh_telemetry(&gw.zenoh, 5.0), zenoh_telemetry(&gw.zenoh, 5.0));
        for (name, t) in [("first", &a), ("second", &b)] {
            // Each tick at most once: distinct ticks = messages; missed = ticks in the span not seen.
            let (first, last) =
                (t.seqs.first().copied().unwrap_or(0), t.seqs.last().copied().unwrap_or(0));
            let span = last - first + 1;
            println!(
                "  Zenoh telemetry at 500 Hz, {name} of two subscribers: {} received in 5 s ({:.0}/s), {} distinct ticks, {} repeated, {} of {span} ticks in the span missed",
                t.messages,
                t.messages as f64 / 5.0,
                t.seqs.len(),
                t.messages - t.seqs.len() as u64,
                span - t.seqs.len() as u64
            );
        }
        let on = a.compute_p99_us();

        // ROS 2 odometry (50 Hz) to a Python subscriber.
        let odom = Command::new("target/pyenv/bin/python")
            .args(["tests/zenoh/odom_rate.py", &gw.zenoh, "5"])
            .output()
            .expect("target/pyenv (tests/run.sh makes it)");
        println!(
            "  ROS 2 /rover1/odom to Python (rosbags decode): {}",
            String::from_utf8_lossy(&odom.stdout).trim()
        );
        report_recorder(&http, &gw).await;
        println!("  RSS {} KiB", rss_kib(gw.child.id()));
        drop(gw);

        // The tick's compute time with the recorder off, the same load otherwise.
        let gw = start(rate, false);
        post_to(&http, &gw, "/v1/trajectories", CIRCLE).await;
        post_to(&http, &gw, "/v1/arm", "").await;
        tokio::time::sleep(Duration::from_secs(2)).await;
        let off = zenoh_telemetry(&gw.zenoh, 5.0).await.compute_p99_us();
        println!(
            "  tick compute p99 (from 2 500 ticks' compute_s): recording on {on:.1} us, off {off:.1} us"
        );
    }
}

/// What a Zenoh telemetry subscriber saw.
struct Seen {
    messages: u64,
    seqs: std::collections::BTreeSet<u64>,
    compute_s: Vec<f64>,
}

impl Seen {
    fn compute_p99_us(&self) -> f64 {
        let mut c = self.compute_s.clone();
        c.sort_by(f64::total_cmp);
        percentile(&c, 0.99) * 1e6
    }
}

/// `seconds` of `ugv/rover1/telemetry` on a session of its own.
async fn zenoh_telemetry(endpoint: &str, seconds: f64) -> Seen {
    let mut zc = zenoh::Config::default();
    zc.insert_json5("mode", "\"peer\"").unwrap();
    zc.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
    zc.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let session = zenoh::open(zc).await.unwrap();
    let sub = session.declare_subscriber("ugv/rover1/telemetry").await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    while sub.try_recv().ok().flatten().is_some() {}
    let t = Instant::now();
    let mut seen = Seen { messages: 0, seqs: Default::default(), compute_s: Vec::new() };
    while t.elapsed() < Duration::from_secs_f64(seconds) {
        if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(100), sub.recv_async()).await
        {
            let v: serde_json::Value = serde_json::from_slice(&s.payload().to_bytes()).unwrap();
            seen.seqs.insert(v["seq"].as_u64().unwrap());
            seen.compute_s.push(v["compute_s"].as_f64().unwrap());
            seen.messages += 1;
        }
    }
    session.close().await.unwrap();
    seen
}

/// `rate` HEARTBEATs a second for `seconds` at the ground-station link; what it read and
/// what the kernel dropped.
async fn flood_ground_station(http: &reqwest::Client, rate: u64, seconds: u64) {
    let (gw, port) = start_with_ground_station();
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    let heartbeat = mavlink::dialects::common::HEARTBEAT_DATA {
        mavtype: mavlink::dialects::common::MavType::MAV_TYPE_GCS,
        ..Default::default()
    };
    let header = mavlink::MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    raw.serialize_message_data(header, &heartbeat);
    let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let counter = |name: &'static str| {
        let url = format!("{}/metrics", gw.base);
        async move {
            let m = http.get(url).send().await.unwrap().text().await.unwrap();
            ugv_gateway::service::telemetry::metric(&m, name) as u64
        }
    };
    let (read0, dropped0) =
        (counter("ugv_gcs_messages_total").await, counter("ugv_gcs_kernel_drops_total").await);
    let t = Instant::now();
    let mut sent = 0u64;
    while t.elapsed() < Duration::from_secs(seconds) {
        // Paced by the millisecond: as many as the rate allows by now.
        let due = (t.elapsed().as_secs_f64() * rate as f64) as u64;
        while sent < due {
            socket.send_to(raw.raw_bytes(), ("127.0.0.1", port)).unwrap();
            sent += 1;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let took = t.elapsed().as_secs_f64();
    tokio::time::sleep(Duration::from_secs(2)).await; // the drop count is read once a second
    let read = counter("ugv_gcs_messages_total").await - read0;
    let dropped = counter("ugv_gcs_kernel_drops_total").await - dropped0;
    println!(
        "ground station flood: {sent} HEARTBEATs in {took:.1} s ({:.0}/s): {read} read ({:.0}/s), {dropped} dropped by the kernel, {} unaccounted",
        sent as f64 / took,
        read as f64 / took,
        sent.saturating_sub(read + dropped)
    );
}

/// The recorder over 5 s at the control rate: messages/s and MB/s written, records dropped.
async fn report_recorder(http: &reqwest::Client, gw: &Gateway) {
    let metrics = || async {
        let m =
            http.get(format!("{}/metrics", gw.base)).send().await.unwrap().text().await.unwrap();
        let size: u64 = std::fs::read_dir(recordings_dir())
            .map(|d| d.filter_map(|e| e.ok()?.metadata().ok()).map(|m| m.len()).sum())
            .unwrap_or(0);
        (
            ugv_gateway::service::telemetry::metric(&m, "ugv_recording_written_total"),
            size,
            ugv_gateway::service::telemetry::metric(&m, "ugv_recording_dropped_total"),
        )
    };
    let (n0, b0, _) = metrics().await;
    let t = Instant::now();
    tokio::time::sleep(Duration::from_secs(5)).await;
    let (n1, b1, dropped) = metrics().await;
    let secs = t.elapsed().as_secs_f64();
    println!(
        "  MCAP recorder: {:.0} messages/s, {:.2} MB/s written, {dropped} records dropped",
        (n1 - n0) / secs,
        (b1 - b0) as f64 / secs / 1e6
    );
}

const CIRCLE: &str =
    r#"{"kind": "primitive", "shape": "circle", "radius_m": 2, "duration_s": 600}"#;

async fn post_to(http: &reqwest::Client, gw: &Gateway, path: &str, body: &'static str) {
    http.post(format!("{}{path}", gw.base))
        .header("content-type", "application/json")
        .body(body)
        .send()
        .await
        .unwrap();
}

/// A small seeded generator (xorshift64*): the fuzz benchmark's inputs are the same on
/// every run.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }

    /// A float that is plausible, extreme or not a number.
    fn float(&mut self) -> f32 {
        match self.below(4) {
            0 => f32::from_bits(self.next() as u32),
            1 => [f32::NAN, f32::INFINITY, -1.0, 0.0, 3.4e38, 1e-45][self.below(6) as usize],
            _ => (self.below(20_000) as f32 - 10_000.0) / 100.0,
        }
    }
}

/// Commands that are valid motion or mode requests (arm, mode, mission start, set current,
/// reposition): never sent, so that what moves or stops the rover can only be a bug.
const COMMANDS_THAT_MOVE: [u16; 5] = [400, 176, 300, 224, 192];

/// One fuzzed ground-station datagram: a COMMAND_LONG or COMMAND_INT of any id and
/// parameters, a PARAM_SET of any name and value, a mission message with any fields, a
/// valid packet with bytes flipped, or garbage.
fn mavlink_input(rng: &mut Rng) -> Vec<u8> {
    use mavlink::dialects::common::*;
    let target = if rng.below(4) == 0 { rng.below(256) as u8 } else { 1 };
    let command = loop {
        let c = if rng.below(2) == 0 { rng.below(600) as u16 } else { rng.next() as u16 };
        if !COMMANDS_THAT_MOVE.contains(&c) {
            break c;
        }
    };
    let mut raw = mavlink::MAVLinkV2MessageRaw::new();
    let header = mavlink::MavHeader { system_id: 255, component_id: 190, sequence: 0 };
    let placeholder = MavCmd::MAV_CMD_NAV_WAYPOINT;
    let [p1, p2, p3, p4, p5, p6, p7] = [(); 7].map(|()| rng.float());
    let msg = match rng.below(6) {
        0 | 1 => MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            param3: p3,
            param4: p4,
            param5: p5,
            param6: p6,
            param7: p7,
            command: placeholder,
            target_system: target,
            target_component: 1,
            confirmation: 0,
        }),
        2 => {
            let names = ["K1", "K4", "MAX_TORQUE", "TELEOP_SPEED", "NOPE", "", "SIGMA2"];
            let name = names[rng.below(names.len() as u64) as usize];
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: p1,
                target_system: target,
                target_component: 1,
                param_id: name.into(),
                param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
            })
        }
        // At least two items: an upload of one (ArduPilot's home slot) or none is a valid
        // clear, which stops the rover.
        3 => MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: (rng.next() as u16).max(2),
            target_system: target,
            target_component: 1,
            ..MISSION_COUNT_DATA::DEFAULT
        }),
        4 => MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
            param1: p1,
            param2: p2,
            x: rng.next() as i32,
            y: rng.next() as i32,
            z: p3,
            seq: rng.below(8) as u16,
            command: placeholder,
            target_system: target,
            target_component: 1,
            ..MISSION_ITEM_INT_DATA::DEFAULT
        }),
        _ => {
            let mut garbage = vec![0u8; rng.below(300) as usize];
            garbage.iter_mut().for_each(|b| *b = rng.next() as u8);
            return garbage;
        }
    };
    raw.serialize_message(header, &msg);
    let mut bytes = raw.raw_bytes().to_vec();
    if matches!(msg, MavMessage::COMMAND_LONG(_)) {
        // The command id, any u16, over the placeholder (CRC summed again).
        bytes[10 + 28..10 + 30].copy_from_slice(&command.to_le_bytes());
        let end = bytes.len() - 2;
        let extra = <COMMAND_LONG_DATA as mavlink::MessageData>::EXTRA_CRC;
        let crc = mavlink::calculate_crc(&bytes[1..end], extra);
        bytes[end..].copy_from_slice(&crc.to_le_bytes());
    }
    if rng.below(5) == 0 {
        let k = rng.below(bytes.len() as u64) as usize;
        bytes[k] ^= 1 << rng.below(8);
    }
    bytes
}

/// One fuzzed HTTP request body: a trajectory (dry run) or a parameter change, with a value
/// that is wrong in some way.
fn http_input(rng: &mut Rng) -> (&'static str, &'static str, String) {
    let v = rng.float();
    let value = if v.is_finite() { format!("{v}") } else { "null".into() };
    match rng.below(3) {
        0 => (
            "POST",
            "/v1/trajectories?dry_run=true",
            format!(
                r#"{{"kind": "waypoints", "points": [{{"x_m": {value}, "y_m": 0}}, {{"x_m": {value}, "y_m": {value}}}]}}"#
            ),
        ),
        1 => (
            "POST",
            "/v1/trajectories?dry_run=true",
            format!(
                r#"{{"kind": "primitive", "shape": "circle", "radius_m": {value}, "duration_s": {value}, "speed_mps": 1e9}}"#
            ),
        ),
        _ => (
            "PATCH",
            "/v1/params",
            format!(r#"{{"K1": {}, "K4": -1}}"#, if v.is_finite() { 1e12 } else { -1.0 }),
        ),
    }
}

/// `n` fuzzed inputs to a gateway on its embedded simulator: half while it is disarmed, half
/// while it tracks a circle. Ground-station datagrams at about 14 000/s (over `udpin:`) with
/// an HTTP client beside them. Prints the inputs, the refusals answered, the drift while
/// disarmed, the fastest speed then, the tracking error at the end, RSS, log bytes and
/// panics.
async fn fuzz(http: &reqwest::Client, n: u64) {
    let (gw, port) = start_with_ground_station();
    let state = |gw: &Gateway| {
        let url = format!("{}/v1/state", gw.base);
        let http = http.clone();
        async move { http.get(url).send().await.unwrap().json::<serde_json::Value>().await.unwrap() }
    };
    let num = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    let socket = Arc::new(std::net::UdpSocket::bind("127.0.0.1:0").unwrap());
    socket.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let answers = Arc::new(AtomicU64::new(0));
    {
        let (socket, answers) = (socket.clone(), answers.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 512];
            loop {
                let len = socket.recv(&mut buf).unwrap_or(0);
                // COMMAND_ACK 77, MISSION_ACK 47, PARAM_VALUE 22, STATUSTEXT 253
                if len > 10 && buf[0] == 0xFD && matches!(buf[7], 77 | 47 | 22 | 253) {
                    answers.fetch_add(1, Ordering::Relaxed);
                }
            }
        });
    }
    let rss0 = rss_kib(gw.child.id());
    let mut rng = Rng(0x5eed_f022);
    let (mut sent, mut refused_http, mut fastest, mut http_total) = (0u64, 0u64, 0f64, 0u64);
    for phase in ["disarmed", "tracking"] {
        if phase == "tracking" {
            post_to(http, &gw, "/v1/trajectories", CIRCLE).await;
            post_to(http, &gw, "/v1/arm", "").await;
            tokio::time::sleep(Duration::from_secs(3)).await;
        }
        let before = state(&gw).await;
        let t = Instant::now();
        let (mut phase_sent, mut requests) = (0u64, 0u64);
        while phase_sent < n / 2 {
            let due = (t.elapsed().as_secs_f64() * 14_000.0) as u64;
            while phase_sent < due.min(n / 2) {
                let _ = socket.send_to(&mavlink_input(&mut rng), ("127.0.0.1", port));
                phase_sent += 1;
            }
            // An HTTP request every millisecond or so, between the datagrams.
            let (method, path, body) = http_input(&mut rng);
            let method = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
            let r = http
                .request(method, format!("{}{path}", gw.base))
                .header("content-type", "application/json")
                .body(body)
                .send()
                .await
                .unwrap();
            refused_http += u64::from(r.status().is_client_error());
            phase_sent += 1;
            requests += 1;
            if phase == "disarmed" && requests.is_multiple_of(200) {
                fastest = fastest.max(num(&state(&gw).await, "v_mps").abs());
            }
        }
        sent += phase_sent;
        http_total += requests;
        let after = state(&gw).await;
        let drift = (num(&after, "x_m") - num(&before, "x_m"))
            .hypot(num(&after, "y_m") - num(&before, "y_m"));
        let error = num(&after, "xe_m").hypot(num(&after, "ye_m"));
        println!(
            "fuzz {phase}: {phase_sent} inputs in {:.0} s; mode {} after; moved {drift:.4} m; tracking error {error:.4} m",
            t.elapsed().as_secs_f64(),
            after["mode"],
        );
    }
    tokio::time::sleep(Duration::from_secs(2)).await;
    let metrics =
        http.get(format!("{}/metrics", gw.base)).send().await.unwrap().text().await.unwrap();
    let part_failures: f64 = metrics
        .lines()
        .filter(|l| l.starts_with("ugv_part_failures_total{"))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum();
    let metric = |name| ugv_gateway::service::telemetry::metric(&metrics, name);
    println!(
        "fuzz: {sent} inputs; {} ground-station answers (ACKs, PARAM_VALUEs, STATUSTEXTs), {refused_http} HTTP refusals of {http_total} requests; fastest while disarmed {fastest:.3} m/s; {} read, {} dropped by the kernel; RSS {rss0} → {} KiB; {} log bytes; {} panics logged, {part_failures} part failures",
        answers.load(Ordering::Relaxed),
        metric("ugv_gcs_messages_total"),
        metric("ugv_gcs_kernel_drops_total"),
        rss_kib(gw.child.id()),
        gw.logged.0.load(Ordering::Relaxed),
        gw.logged.1.load(Ordering::Relaxed),
    );
}
