//! HTTPS on the gateway binary (`http.tls`), with certificates of a CA made in the test
//! (trustme, `tests/zenoh/test_certs.py`) and the clients an operator would use: curl with
//! `--cacert`, Python `requests`, client certificates for mTLS, and a certificate swapped on
//! SIGHUP while the rover tracks. (The dashboard over HTTPS in Chromium: `dashboard.rs`.)

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use common::*;

const NO_ZENOH: (&str, &str) = ("[zenoh]\nenabled = true", "[zenoh]\nenabled = false");

/// A fresh CA with a server certificate for 127.0.0.1 and a client certificate, in `dir`.
fn certificates(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let out = Command::new(python())
        .arg(workspace().join("tests/zenoh/test_certs.py"))
        .arg(dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "test_certs.py: {}", String::from_utf8_lossy(&out.stderr));
    dir.to_owned()
}

/// `[http]` with TLS from `dir` (and client certificates of its CA when `mtls`).
fn tls_config(dir: &Path, mtls: bool) -> String {
    let file = |name: &str| dir.join(name).display().to_string();
    let client_ca =
        if mtls { format!(", client_ca = {:?}", file("ca.pem")) } else { String::new() };
    config_text(&[
        NO_ZENOH,
        (
            "[http]\n",
            &format!(
                "[http]\ntls = {{ cert = {:?}, key = {:?}{client_ca} }}\n",
                file("cert.pem"),
                file("key.pem")
            ),
        ),
    ])
}

fn curl(args: &[&str]) -> Output {
    Command::new("curl").args(["-sS", "--max-time", "10"]).args(args).output().unwrap()
}

fn copy_pair(from: &Path, to: &Path) {
    for name in ["cert.pem", "key.pem"] {
        std::fs::copy(from.join(name), to.join(name)).unwrap();
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn curl_and_python_requests_drive_it_over_https_and_sighup_swaps_the_certificate() {
    let dir = temp_dir("https-certs");
    let (a, b, live) = (dir.join("a"), dir.join("b"), dir.join("live"));
    certificates(&a);
    certificates(&b);
    std::fs::create_dir_all(&live).unwrap();
    copy_pair(&a, &live);
    let gw = Gateway::start_with_text("https", &tls_config(&live, false));
    assert!(gw.base.starts_with("https://127.0.0.1:"), "{}", gw.base);
    let (ca_a, ca_b) =
        (a.join("ca.pem").display().to_string(), b.join("ca.pem").display().to_string());

    // curl with the CA: health, then a trajectory and an arm with the documented headers.
    let out = curl(&["--cacert", &ca_a, &gw.url("/healthz")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("\"mode\""));
    let post = |path: &str, body: &str| {
        curl(&[
            "--cacert",
            &ca_a,
            "-o",
            "/dev/null",
            "-w",
            "%{http_code}",
            "-H",
            "content-type: application/json",
            "-d",
            body,
            &gw.url(path),
        ])
    };
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.4, "duration_s": 60}"#;
    assert_eq!(String::from_utf8_lossy(&post("/v1/trajectories", line).stdout), "201");
    assert_eq!(String::from_utf8_lossy(&post("/v1/arm", "{}").stdout), "200");
    // Without the CA, curl refuses the server (code 60: not verified); plain HTTP gets nothing.
    assert_eq!(curl(&[&gw.url("/healthz")]).status.code(), Some(60));
    let plain = curl(&[&gw.url("/healthz").replace("https://", "http://")]);
    assert!(!plain.status.success(), "plain HTTP was answered on the TLS port");

    // Python requests, verifying against the CA: the state, and the SSE stream's first event.
    let script = r#"
import json, sys, requests
base, ca = sys.argv[1], sys.argv[2]
state = requests.get(base + "/v1/state", verify=ca, timeout=10).json()
with requests.get(base + "/v1/telemetry?rate_hz=5", verify=ca, stream=True, timeout=10) as r:
    event = next(l for l in r.iter_lines() if l.startswith(b"data:"))
print(json.dumps({"mode": state["mode"], "event": json.loads(event[5:])}))
"#;
    let out = Command::new(python()).args(["-c", script, &gw.base, &ca_a]).output().unwrap();
    assert!(out.status.success(), "requests: {}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["mode"], "tracking", "{r}");
    assert!(r["event"]["seq"].as_u64().is_some(), "{r}");

    // SIGHUP with CA b's pair in place: new connections get the new certificate; the control
    // loop never stopped (still tracking, ticks on).
    let ticks = state_over_tls(&gw, &ca_a).await["ticks"].as_u64().unwrap();
    copy_pair(&b, &live);
    hangup(&gw);
    let t = Instant::now();
    while !curl(&["--cacert", &ca_b, &gw.url("/healthz")]).status.success() {
        assert!(t.elapsed() < Duration::from_secs(10), "the new certificate never came");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(curl(&["--cacert", &ca_a, &gw.url("/healthz")]).status.code(), Some(60));
    let after = state_over_tls(&gw, &ca_b).await;
    assert_eq!(after["mode"], "tracking", "{after}");
    assert!(after["ticks"].as_u64().unwrap() > ticks, "{after}");

    // A broken key on the next SIGHUP: logged, and the certificate in use stays.
    std::fs::write(live.join("key.pem"), "not a key").unwrap();
    hangup(&gw);
    let t = Instant::now();
    while !gw.logged("TLS reload failed") {
        assert!(t.elapsed() < Duration::from_secs(10), "the failed reload was not logged");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(curl(&["--cacert", &ca_b, &gw.url("/healthz")]).status.success());
}

async fn state_over_tls(gw: &Gateway, ca: &str) -> serde_json::Value {
    let out = curl(&["--cacert", ca, &gw.url("/v1/state")]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn hangup(gw: &Gateway) {
    assert!(Command::new("kill").args(["-HUP", &gw.pid().to_string()]).status().unwrap().success());
}

#[test]
fn with_a_client_ca_only_a_station_with_its_certificate_gets_in() {
    let dir = certificates(&temp_dir("https-mtls"));
    let gw = Gateway::start_with_text("https-mtls", &tls_config(&dir, true));
    let ca = dir.join("ca.pem").display().to_string();
    let without = curl(&["--cacert", &ca, &gw.url("/healthz")]);
    assert!(!without.status.success(), "served without a client certificate");
    let (cert, key) = (dir.join("client.pem"), dir.join("client-key.pem"));
    let (cert, key) = (cert.display().to_string(), key.display().to_string());
    let with = curl(&["--cacert", &ca, "--cert", &cert, "--key", &key, &gw.url("/healthz")]);
    assert!(with.status.success(), "{}", String::from_utf8_lossy(&with.stderr));
    // A certificate of another CA is refused.
    let other = certificates(&temp_dir("https-mtls-other"));
    let (cert, key) = (other.join("client.pem"), other.join("client-key.pem"));
    let (cert, key) = (cert.display().to_string(), key.display().to_string());
    let foreign = curl(&["--cacert", &ca, "--cert", &cert, "--key", &key, &gw.url("/healthz")]);
    assert!(!foreign.status.success(), "a foreign client certificate was accepted");
}

#[test]
fn missing_or_broken_tls_files_stop_the_start_naming_the_file() {
    let dir = certificates(&temp_dir("https-bad"));
    let start = |text: &str| {
        let config = dir.join("gateway.toml");
        std::fs::write(&config, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
            .arg("--config")
            .arg(&config)
            .env_remove("UGV_API_TOKEN")
            .output()
            .unwrap();
        assert!(!out.status.success(), "started with bad TLS files");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let good = tls_config(&dir, false);
    let missing = dir.join("nowhere.pem").display().to_string();
    let said = start(&good.replace(&dir.join("key.pem").display().to_string(), &missing));
    assert!(said.contains("http.tls.key") && said.contains(&missing), "{said}");
    std::fs::write(dir.join("empty.pem"), "").unwrap();
    let empty = dir.join("empty.pem").display().to_string();
    let said = start(&good.replace(&dir.join("cert.pem").display().to_string(), &empty));
    assert!(said.contains("http.tls.cert") && said.contains("no PEM certificate"), "{said}");
    // A key that is not the certificate's.
    let other = certificates(&temp_dir("https-bad-other"));
    let said = start(&good.replace(
        &dir.join("key.pem").display().to_string(),
        &other.join("key.pem").display().to_string(),
    ));
    assert!(said.contains("http.tls") && said.contains("certificate and key"), "{said}");
}
