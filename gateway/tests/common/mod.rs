//! A gateway process for black-box tests: started on a temporary copy of `configs/sim.toml`
//! bound to port 0, its address read from its log, killed when dropped.
#![allow(dead_code)] // each test file uses a subset

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

pub struct Gateway {
    pub base: String,
    child: Child,
    _dir: PathBuf,
    log: std::sync::Arc<ugv_backend::Lock<Vec<String>>>,
}

pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The shipped sim config with `edits` applied (pairs of exact text and its replacement).
pub fn config_text(edits: &[(&str, &str)]) -> String {
    let text =
        std::fs::read_to_string(workspace().join("configs/sim.toml")).expect("configs/sim.toml");
    // Recording off unless a test turns it on (an edit of RECORDING_OFF): tests run side by
    // side on two cores, and only the recording tests need it.
    let mut text = without_recording(&text);
    for (from, to) in edits {
        assert!(text.contains(from), "config has no {from:?}");
        text = text.replace(from, to);
    }
    // Every test client shares one loopback address: no rate limit unless a test sets one.
    text =
        text.replace(SHIPPED_RATE_LIMIT, "rate_limit = { requests_per_s = 1e6, burst = 100000 }");
    // Port 0 for HTTP, and a free port for Zenoh unless an edit chose one.
    text = text.replace("bind = \"127.0.0.1:8080\"", "bind = \"127.0.0.1:0\"");
    let zenoh = format!("listen = [\"tcp/127.0.0.1:{}\"]", free_port());
    text = text.replace("listen = [\"tcp/127.0.0.1:7447\"]", &zenoh);
    text
}

/// The shipped per-client rate limit (`config_text` lifts it unless an edit replaces it).
pub const SHIPPED_RATE_LIMIT: &str = "rate_limit = { requests_per_s = 10.0, burst = 20 }";

/// What `config_text` leaves of the shipped `[recording]`: off.
pub const RECORDING_OFF: &str = "[recording]\nenabled = false";

/// `text` with its `[recording]` off.
pub fn without_recording(text: &str) -> String {
    let on = "enabled = true\n";
    let at = text.find("[recording]").expect("a [recording] section");
    let line = text[at..].find('\n').map_or(at, |n| at + n + 1);
    assert!(text[line..].starts_with(on), "[recording] starts with {on:?}");
    let mut out = text[..at].to_string();
    out.push_str(RECORDING_OFF);
    out.push('\n');
    out.push_str(&text[line + on.len()..]);
    out
}

/// A loopback TCP port nobody listens on right now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// A loopback UDP port nobody listens on right now.
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .expect("a free UDP port")
}

/// `configs/mavlink.toml` aimed at a rover on `rover_port`, HTTP on port 0, no Zenoh, the
/// ground station on `gcs_port`.
pub fn mavlink_config(rover_port: u16, gcs_port: u16) -> String {
    let text = std::fs::read_to_string(workspace().join("configs/mavlink.toml"))
        .expect("configs/mavlink.toml");
    let out = without_recording(&text)
        .replace("bind = \"127.0.0.1:8080\"", "bind = \"127.0.0.1:0\"")
        .replace("udpout:127.0.0.1:14541", &format!("udpout:127.0.0.1:{rover_port}"))
        .replace("udpin:127.0.0.1:14550", &format!("udpin:127.0.0.1:{gcs_port}"))
        .replace("[zenoh]\nenabled = true", "[zenoh]\nenabled = false");
    assert!(out.contains(&format!(":{rover_port}\"")) && out.contains("enabled = false"));
    out
}

/// A fresh directory `ugv-gw-<pid>-<name>-<n>` under the system's temp dir (a plain name:
/// curl reads a colon in `--cert` as a pass phrase).
pub fn temp_dir(name: &str) -> PathBuf {
    static MADE: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = MADE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("ugv-gw-{}-{name}-{n}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

impl Gateway {
    pub fn start(name: &str, edits: &[(&str, &str)]) -> Gateway {
        Gateway::start_with_text(name, &config_text(edits))
    }

    /// A gateway on the config `text` (written to a temp dir of its own).
    pub fn start_with_text(name: &str, text: &str) -> Gateway {
        Gateway::start_with(name, text, &[], &[])
    }

    /// A gateway on the config `text` with `extra` arguments and `envs`. With
    /// `WATCHDOG_USEC` among them it is started the way systemd starts it, with
    /// `WATCHDOG_PID` set to its own pid.
    pub fn start_with(name: &str, text: &str, extra: &[&str], envs: &[(&str, &str)]) -> Gateway {
        let dir = temp_dir(name);
        let config = dir.join("gateway.toml");
        std::fs::write(&config, text).expect("write config");
        let gateway = env!("CARGO_BIN_EXE_ugv-gateway");
        let mut command = if envs.iter().any(|(k, _)| *k == "WATCHDOG_USEC") {
            let mut sh = Command::new("sh");
            sh.args(["-c", "WATCHDOG_PID=$$ exec \"$0\" \"$@\"", gateway]);
            sh
        } else {
            Command::new(gateway)
        };
        let mut child = command
            .arg("--config")
            .arg(config)
            .args(extra)
            .envs(envs.iter().copied())
            .env_remove("UGV_API_TOKEN")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("gateway starts");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = std::sync::mpsc::channel();
        let log = std::sync::Arc::new(ugv_backend::Lock::new(Vec::new()));
        let lines = log.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                lines.lock().push(line.clone());
                if let Some(rest) = line.split("HTTP on ").nth(1) {
                    let url: String =
                        rest.chars().take_while(|c| !c.is_whitespace() && *c != ',').collect();
                    let _ = tx.send(url);
                }
            }
        });
        let base = rx.recv_timeout(Duration::from_secs(20)).expect("the gateway logs its address");
        Gateway { base, child, _dir: dir, log }
    }

    /// The gateway's process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The log lines, collected as they come (they outlive the gateway).
    pub fn log_handle(&self) -> std::sync::Arc<ugv_backend::Lock<Vec<String>>> {
        self.log.clone()
    }

    /// Whether any log line so far contains `text`.
    pub fn logged(&self, text: &str) -> bool {
        self.log.lock().iter().any(|l| l.contains(text))
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// SIGKILL: the gateway dies at once, nothing of it runs any more.
    pub fn kill(&mut self) {
        self.child.kill().expect("SIGKILL");
        let _ = self.child.wait();
    }

    /// The exit status once the gateway exits on its own, within `timeout`.
    pub fn exit_status(mut self, timeout: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().expect("wait") {
                return status;
            }
            assert!(Instant::now() < deadline, "the gateway did not exit within {timeout:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGTERM, and the exit status.
    pub fn terminate(mut self) -> std::process::ExitStatus {
        let _ = Command::new("kill").arg("-TERM").arg(self.child.id().to_string()).status();
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(status) = self.child.try_wait().expect("wait") {
                return status;
            }
            assert!(Instant::now() < deadline, "the gateway did not stop on SIGTERM");
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Gateway {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if std::thread::panicking() {
            let log = self.log.lock();
            eprintln!("--- the gateway's log ---\n{}\n---", log.join("\n"));
        }
    }
}

/// The Python with the third-party peers: `target/pyenv` (installed by `tests/run.sh`), or
/// `UGV_PYTHON`.
pub fn python() -> PathBuf {
    std::env::var_os("UGV_PYTHON")
        .map(Into::into)
        .unwrap_or_else(|| workspace().join("target/pyenv/bin/python"))
}

/// An HTTP client as a script would be one: it says so with `X-UGV-Client` (the browser
/// door lets a mutating request through with that header or a JSON content type).
pub fn client() -> reqwest::Client {
    client_within(Duration::from_secs(10))
}

/// [`client`] for requests that take up to `timeout` to answer.
pub fn client_within(timeout: Duration) -> reqwest::Client {
    let mut headers = reqwest::header::HeaderMap::new();
    headers.insert("x-ugv-client", reqwest::header::HeaderValue::from_static("ugv-tests"));
    reqwest::Client::builder().timeout(timeout).default_headers(headers).build().expect("client")
}

pub async fn state(gw: &Gateway) -> Value {
    get_json(gw, "/v1/state").await
}

/// GET `path`, its body as JSON.
pub async fn get_json(gw: &Gateway, path: &str) -> Value {
    client().get(gw.url(path)).send().await.expect("GET").json().await.expect("JSON")
}

/// The inputs `door` refused so far (`ugv_refused_inputs_total` in `/metrics`).
pub async fn refused(gw: &Gateway, door: &str) -> f64 {
    let text = client().get(gw.url("/metrics")).send().await.expect("GET").text().await.unwrap();
    let name = format!("ugv_refused_inputs_total{{door=\"{door}\"}}");
    ugv_gateway::service::telemetry::metric(&text, &name)
}

/// How often `part` failed (`ugv_part_failures_total`), if it is a part at all.
pub async fn failures(gw: &Gateway, part: &str) -> Option<u64> {
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    let line = format!("ugv_part_failures_total{{part=\"{part}\"}} ");
    metrics.lines().find_map(|l| l.strip_prefix(&line)).map(|n| n.parse().unwrap())
}

/// A process's resident memory, KiB.
pub fn rss_kib(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

pub async fn post_json(gw: &Gateway, path: &str, body: &str) -> (u16, Value) {
    post_json_within(gw, path, body, Duration::from_secs(10)).await
}

/// [`post_json`] for a request that takes up to `timeout` to answer (an identification).
pub async fn post_json_within(
    gw: &Gateway,
    path: &str,
    body: &str,
    timeout: Duration,
) -> (u16, Value) {
    let r = client_within(timeout)
        .post(gw.url(path))
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .expect("POST");
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

pub async fn post(gw: &Gateway, path: &str) -> (u16, Value) {
    let r = client().post(gw.url(path)).send().await.expect("POST");
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// POST /v1/arm until it is accepted: a gateway refuses (409) until its vehicle has
/// reported a fresh state. Returns the accepted reply.
pub async fn arm_when_ready(gw: &Gateway, timeout: Duration) -> Value {
    let deadline = Instant::now() + timeout;
    loop {
        let (status, body) = post(gw, "/v1/arm").await;
        if status == 200 {
            return body;
        }
        assert_eq!(status, 409, "{body}");
        assert!(Instant::now() < deadline, "never armed: {body}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// POSTs `trajectory` and returns its answer once accepted (201). A 503 (the planners or the
/// control loop busy, as on a slow VM at 1 kHz) is retried for up to 10 s; any other status
/// fails with the gateway's answer.
pub async fn submit(gw: &Gateway, trajectory: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let (status, body) = post_json(gw, "/v1/trajectories", trajectory).await;
        if status == 201 {
            return body;
        }
        assert!(status == 503 && Instant::now() < deadline, "{status} for {trajectory}: {body}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// POSTs the S3 spiral (50 s), arms once the vehicle is ready (within `arm_within`) and
/// returns the state once `seconds` of it have been tracked.
pub async fn track_spiral(gw: &Gateway, arm_within: Duration, seconds: f64) -> Value {
    let spiral = r#"{"kind": "primitive", "shape": "spiral", "reading": "S3", "duration_s": 50}"#;
    submit(gw, spiral).await;
    arm_when_ready(gw, arm_within).await;
    let what = format!("{seconds} s of tracking");
    wait_for(gw, Duration::from_secs_f64(seconds + 10.0), &what, |s| {
        f(s, "trajectory_elapsed_s") >= seconds
    })
    .await
}

/// Polls the state every 50 ms until `done` holds, or panics after `timeout`.
pub async fn wait_for(
    gw: &Gateway,
    timeout: Duration,
    what: &str,
    mut done: impl FnMut(&Value) -> bool,
) -> Value {
    let deadline = Instant::now() + timeout;
    loop {
        let s = state(gw).await;
        if done(&s) {
            return s;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}; last state {s}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

pub fn f(v: &Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {v}"))
}

/// What two seconds of tracking looked like: the worst |xe|, |ye| and the mean estimate.
pub struct Settled {
    pub worst_m: f64,
    pub mean_estimate_nm: [f64; 2],
    pub last: Value,
}

/// Samples the state every 100 ms for two seconds; every sample must be tracking.
pub async fn settled(gw: &Gateway) -> Settled {
    const N: usize = 20;
    let (mut worst_m, mut mean_estimate_nm, mut last) = (0.0f64, [0.0; 2], Value::Null);
    for _ in 0..N {
        last = state(gw).await;
        assert_eq!(last["mode"], "tracking", "{last}");
        worst_m = worst_m.max(f(&last, "xe_m").abs()).max(f(&last, "ye_m").abs());
        for (i, m) in mean_estimate_nm.iter_mut().enumerate() {
            *m += last["estimate_nm"][i].as_f64().unwrap() / N as f64;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    Settled { worst_m, mean_estimate_nm, last }
}
