//! Zenoh with the eclipse-zenoh Python client as a real peer: two gateways with different
//! robot ids, one subscriber on `ugv/*/telemetry` seeing both at the configured rate, a
//! reference and commands published from Python, teleop over Zenoh stopping at its
//! deadline, bad input answered on `errors`, queryables and liveliness.
//!
//! Needs the Python peer: `tests/run.sh` installs it in `target/pyenv`; elsewhere set
//! `UGV_PYTHON` to an interpreter with `eclipse-zenoh` installed.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::process::Command;

use common::*;

#[test]
fn the_python_client_sees_two_gateways_and_drives_them() {
    let (pa, pb) = (free_port(), free_port());
    let listen = "listen = [\"tcp/127.0.0.1:7447\"]";
    let a = Gateway::start("zenoh-a", &[(listen, &format!("listen = [\"tcp/127.0.0.1:{pa}\"]"))]);
    let b = Gateway::start(
        "zenoh-b",
        &[
            ("robot_id = \"rover1\"", "robot_id = \"rover2\""),
            (listen, &format!("listen = [\"tcp/127.0.0.1:{pb}\"]")),
        ],
    );
    let py = python();
    assert!(py.exists(), "no Python peer at {}: run tests/run.sh or set UGV_PYTHON", py.display());
    let out = Command::new(&py)
        .arg(workspace().join("tests/zenoh/peer.py"))
        .arg(format!("tcp/127.0.0.1:{pa}"))
        .arg(format!("tcp/127.0.0.1:{pb}"))
        .output()
        .unwrap();
    assert!(out.status.success(), "peer.py failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    // Both robots at the configured 50 Hz, seen by one subscriber on ugv/*/telemetry.
    for robot in ["rover1", "rover2"] {
        let n = r["counts"][robot].as_u64().unwrap_or(0);
        assert!((80..=110).contains(&n), "{robot}: {n} telemetry messages in 2 s at 50 Hz: {r}");
    }
    // The malformed and the empty references were answered on errors, and changed nothing
    // before the good one arrived.
    let errors = r["errors"].as_array().unwrap();
    assert!(errors.iter().any(|e| e["error"] == "malformed_json"), "{errors:?}");
    assert!(
        errors.iter().any(|e| e["error"] == "unplannable" && e["field"] == "points"),
        "{errors:?}"
    );
    assert_eq!(r["rover1"]["mode"], "tracking");
    assert_eq!(r["rover1"]["trajectory_id"], 1, "only the good reference was accepted");
    let status = r["status"].as_array().unwrap();
    assert!(
        status.iter().any(|t| t["to"] == "armed" && t["reason"] == "arm_requested"),
        "{status:?}"
    );
    assert!(status.iter().any(|t| t["to"] == "tracking"), "{status:?}");
    // Teleop over Zenoh, then the deadline's controlled stop.
    assert_eq!(r["teleop"]["mode"], "tracking");
    assert!((r["teleop"]["vr_mps"].as_f64().unwrap() - 0.5).abs() < 1e-9);
    assert_eq!(r["stopped"]["mode"], "armed", "{}", r["stopped"]);
    assert_eq!(r["stopped"]["vr_mps"], 0.0);
    // Queryables and liveliness.
    assert_eq!(r["state"][0]["mode"], "tracking");
    assert_eq!(r["config"][0]["robot_id"], "rover2");
    assert!(r["config"][0].get("http").is_none() && !out.stdout.windows(5).any(|w| w == b"token"));
    assert_eq!(r["alive"], serde_json::json!(["ugv/rover1/alive", "ugv/rover2/alive"]));
    drop((a, b));
}

/// A second gateway with the same robot id on the same Zenoh network does not start: one
/// `arm` must never arm two rovers.
#[test]
fn a_duplicate_robot_id_is_refused_at_start() {
    let pa = free_port();
    let listen = "listen = [\"tcp/127.0.0.1:7447\"]";
    let _first =
        Gateway::start("zenoh-first", &[(listen, &format!("listen = [\"tcp/127.0.0.1:{pa}\"]"))]);
    let text = config_text(&[
        (listen, "listen = []"),
        ("connect = []", &format!("connect = [\"tcp/127.0.0.1:{pa}\"]")),
    ]);
    let dir = temp_dir("zenoh-second");
    let path = dir.join("gateway.toml");
    std::fs::write(&path, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
        .arg("--config")
        .arg(&path)
        .env_remove("UGV_API_TOKEN")
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the second rover1 started");
    assert!(said.contains("another gateway already holds robot_id = \"rover1\""), "{said}");
}

/// `zenoh.config_file` = the shipped `configs/zenoh-acl.json5` (its paths pointed at a test
/// certificate and test users), with `http.token` set: the link is TLS; a peer without
/// credentials cannot join; a `dashboard` user reads telemetry but its `arm`, its `submit`
/// query and its ROS 2 `plan` never arrive; an `operator`'s do.
#[test]
fn access_control_over_tls_lets_a_dashboard_watch_and_only_an_operator_arm() {
    let dir = temp_dir("zenoh-acl");
    let made = Command::new(python())
        .arg(workspace().join("tests/zenoh/test_certs.py"))
        .arg(&dir)
        .status()
        .unwrap();
    assert!(made.success(), "test certificates");
    let users = dir.join("users.txt");
    std::fs::write(&users, "operator:operator-test-secret\ndashboard:dashboard-test-secret\n")
        .unwrap();
    let shipped = std::fs::read_to_string(workspace().join("configs/zenoh-acl.json5")).unwrap();
    let zenoh_config = shipped
        .replace("/etc/ugv-gateway/zenoh-users.txt", users.to_str().unwrap())
        .replace("/etc/ugv-gateway/zenoh-key.pem", dir.join("key.pem").to_str().unwrap())
        .replace("/etc/ugv-gateway/zenoh-cert.pem", dir.join("cert.pem").to_str().unwrap());
    assert_ne!(zenoh_config, shipped);
    let zenoh_file = dir.join("zenoh.json5");
    std::fs::write(&zenoh_file, zenoh_config).unwrap();
    let port = free_port();
    let endpoint = format!("tls/localhost:{port}");
    let gw = Gateway::start(
        "zenoh-acl-gw",
        &[
            ("listen = [\"tcp/127.0.0.1:7447\"]", &format!("listen = [\"{endpoint}\"]")),
            (
                "telemetry_rate_hz = 50.0",
                &format!(
                    "telemetry_rate_hz = 50.0\nconfig_file = {:?}",
                    zenoh_file.to_str().unwrap()
                ),
            ),
            ("# token = \"at-least-16-characters\"", "token = \"correct-horse-battery-staple\""),
        ],
    );
    let out = Command::new(python())
        .arg(workspace().join("tests/zenoh/acl_peer.py"))
        .arg(&endpoint)
        .arg(dir.join("ca.pem"))
        .arg("rover1")
        .output()
        .unwrap();
    assert!(out.status.success(), "acl_peer.py failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("zenoh acl over TLS: {r}");
    assert_eq!(r["anonymous"]["telemetry"], 0, "a peer without credentials joined: {r}");
    assert!(r["dashboard"]["telemetry"].as_u64().unwrap() > 20, "the dashboard reads: {r}");
    assert_eq!(r["dashboard"]["mode_after"], "disarmed", "the dashboard's arm arrived: {r}");
    assert_eq!(r["operator"]["mode_before"], "disarmed", "{r}");
    assert_eq!(r["operator"]["mode_after"], "armed", "the operator's arm: {r}");
    // A trajectory submitted as a query, and a ROS 2 plan: the dashboard's never arrive.
    let d = &r["dashboard"];
    assert_eq!(d["submitted"], serde_json::json!([]), "the dashboard submitted: {r}");
    assert_eq!(
        (&d["trajectory_after_submit"], &d["trajectory_after_plan"]),
        (&0.into(), &0.into()),
        "{r}"
    );
    let o = &r["operator"];
    assert_eq!(o["submitted"], serde_json::json!([1]), "the operator's submit: {r}");
    assert_eq!(
        (&o["trajectory_after_submit"], &o["trajectory_after_plan"]),
        (&1.into(), &2.into()),
        "{r}"
    );
    drop(gw);
}

/// What a fleet relies on (`tests/zenoh/semantics_peer.py`): telemetry at 500, 50 and
/// 200 Hz from one control loop each at 500 Hz — each tick at most once, gaps exactly the
/// decimation's —, JSON Encodings, wildcard queries answered once per robot under its own
/// key, a trajectory submitted as a query, teleop while disarmed refused on `errors`, and
/// `cmd stop` bringing the rover to rest.
#[test]
fn a_fleet_gets_one_reply_per_robot_every_tick_once_and_answers_in_json() {
    let (pa, pb) = (free_port(), free_port());
    let listen = "listen = [\"tcp/127.0.0.1:7447\"]";
    let rate = "telemetry_rate_hz = 50.0";
    let a = Gateway::start(
        "zenoh-fleet-a",
        &[
            (listen, &format!("listen = [\"tcp/127.0.0.1:{pa}\"]")),
            (rate, "telemetry_rate_hz = 500.0"),
        ],
    );
    let b = Gateway::start(
        "zenoh-fleet-b",
        &[
            ("robot_id = \"rover1\"", "robot_id = \"rover2\""),
            (listen, &format!("listen = [\"tcp/127.0.0.1:{pb}\"]")),
        ],
    );
    let pc = free_port();
    let c = Gateway::start(
        "zenoh-fleet-c",
        &[
            ("robot_id = \"rover1\"", "robot_id = \"rover3\""),
            (listen, &format!("listen = [\"tcp/127.0.0.1:{pc}\"]")),
            (rate, "telemetry_rate_hz = 200.0"),
        ],
    );
    let out = Command::new(python())
        .arg(workspace().join("tests/zenoh/semantics_peer.py"))
        .args([pa, pb, pc].map(|p| format!("tcp/127.0.0.1:{p}")))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "semantics_peer.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // 500 Hz (every tick), 50 Hz (every 10th) and 200 Hz (a 500 Hz loop: gaps of 2 and 3).
    for (robot, spacing) in [("rover1", 1), ("rover2", 10)] {
        let seqs: Vec<u64> = serde_json::from_value(r["seqs"][robot].clone()).unwrap();
        let mut distinct = seqs.clone();
        distinct.dedup();
        let gaps: Vec<u64> = seqs.windows(2).map(|w| w[1] - w[0]).collect();
        let odd = gaps.iter().filter(|&&g| g != spacing).count();
        println!(
            "{robot}: {} messages, {} distinct ticks, {odd} gaps other than {spacing}",
            seqs.len(),
            distinct.len()
        );
        assert_eq!(distinct.len(), seqs.len(), "{robot}: a tick sent twice");
        assert!(gaps.iter().all(|&g| g >= spacing && g % spacing == 0), "{robot}: gaps {gaps:?}");
        assert!(seqs.len() as u64 >= 2 * 500 / spacing * 8 / 10, "{robot}: {} in 2 s", seqs.len());
    }
    // 200 Hz of a 500 Hz loop: the ticks where ⌊0.4·seq⌋ changes, gaps 2 and 3 only.
    let seqs: Vec<u64> = serde_json::from_value(r["seqs"]["rover3"].clone()).unwrap();
    let gaps: Vec<u64> = seqs.windows(2).map(|w| w[1] - w[0]).collect();
    println!("rover3: {} messages at 200 Hz, gaps {:?}", seqs.len(), {
        let mut g = gaps.clone();
        g.sort();
        g.dedup();
        g
    });
    assert!(gaps.iter().all(|&g| g == 2 || g == 3), "rover3: gaps {gaps:?}");
    assert!(seqs.windows(2).all(|w| (w[1] as f64 * 0.4).floor() > (w[0] as f64 * 0.4).floor()));
    assert!(seqs.len() >= 2 * 200 * 8 / 10, "rover3: {} in 2 s", seqs.len());
    assert_eq!(r["encodings"]["telemetry"], "application/json", "{r}");
    let states = r["state_replies"].as_array().unwrap();
    let mut keys: Vec<&str> = states.iter().map(|s| s["key"].as_str().unwrap()).collect();
    keys.sort();
    assert_eq!(
        keys,
        ["ugv/rover1/state", "ugv/rover2/state", "ugv/rover3/state"],
        "one reply per robot: {r}"
    );
    for s in states {
        assert_eq!(s["encoding"], "application/json");
        assert_eq!(
            format!("ugv/{}/state", s["ok"]["robot_id"].as_str().unwrap()),
            s["key"].as_str().unwrap()
        );
    }
    let all = r["all_replies"].as_array().unwrap();
    for robot in ["rover1", "rover2", "rover3"] {
        for name in ["state", "config"] {
            assert!(all.contains(&serde_json::json!(format!("ugv/{robot}/{name}"))), "{all:?}");
        }
    }
    // The refusal says what a Zenoh client does about it, not what an HTTP client would.
    assert!(
        r["errors"].as_array().unwrap().iter().any(|e| e["error"] == "refused"
            && e["detail"] == "cannot teleop while Disarmed: not armed: publish arm on cmd first"),
        "{r}"
    );
    assert_eq!(r["encodings"]["errors"], "application/json");
    let submitted = &r["submitted"][0];
    assert_eq!(
        (&submitted["key"], &submitted["ok"]["kind"]),
        (&serde_json::json!("ugv/rover1/submit"), &serde_json::json!("primitive")),
        "{r}"
    );
    assert_eq!(r["refused"][0]["err"]["error"], "unplannable", "{r}");
    assert_eq!(r["moving"]["mode"], "tracking", "{r}");
    assert!(r["moving"]["v_mps"].as_f64().unwrap() > 0.1, "{r}");
    assert_eq!(
        (&r["stopped"]["mode"], &r["stopped"]["trajectory_id"]),
        (&serde_json::json!("armed"), &serde_json::json!(0)),
        "{r}"
    );
    assert!(r["stopped"]["v_mps"].as_f64().unwrap().abs() < 0.01, "cmd stop: at rest: {r}");
    drop((a, b, c));
}

/// With `zenoh.config_file` and a TOML silent on `mode`, `listen`, `connect` and
/// `multicast_scouting`, the file's endpoints are the session's: a client reaches the
/// gateway on the file's `listen` only, and the file's `connect` finds another gateway (a
/// second `rover1` is refused through it). On that link every put on `reference`,
/// `reference/queue` and `cmd` is answered on `ack` (a megabyte `cmd` refused by its size,
/// its answer short), and telemetry names its robot.
#[test]
fn the_config_files_endpoints_are_used_and_every_command_put_is_acknowledged() {
    let listen = "listen = [\"tcp/127.0.0.1:7447\"]";
    let pa = free_port();
    let _a =
        Gateway::start("zenoh-file-a", &[(listen, &format!("listen = [\"tcp/127.0.0.1:{pa}\"]"))]);
    let dir = temp_dir("zenoh-file");
    let with_file = |name: &str, robot: &str, json5: String| {
        let file = dir.join(format!("{name}.json5"));
        std::fs::write(&file, json5).unwrap();
        let file_line = format!(
            "telemetry_rate_hz = 50.0\nconfig_file = {:?}\nallow_unauthenticated_commands = true",
            file.display().to_string()
        );
        config_text(&[
            ("robot_id = \"rover1\"", &format!("robot_id = \"{robot}\"")),
            ("mode = \"peer\"", ""),
            (listen, ""),
            ("connect = []", ""),
            ("multicast_scouting = false", ""),
            ("telemetry_rate_hz = 50.0", &file_line),
        ])
    };
    // The file's connect: a second rover1 finds the first and is refused.
    let text = with_file(
        "connect",
        "rover1",
        format!("{{ connect: {{ endpoints: [\"tcp/127.0.0.1:{pa}\"] }} }}"),
    );
    assert!(!text.contains("\nlisten = [") && !text.contains("\nmode = "), "{text}");
    let config = dir.join("second-rover1.toml");
    std::fs::write(&config, &text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
        .arg("--config")
        .arg(&config)
        .env_remove("UGV_API_TOKEN")
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the second rover1 started: the file's connect was lost");
    assert!(said.contains("another gateway already holds robot_id = \"rover1\""), "{said}");

    // The file's listen: a client of that endpoint alone commands rover3.
    let pb = free_port();
    let text = with_file(
        "listen",
        "rover3",
        format!("{{ listen: {{ endpoints: [\"tcp/127.0.0.1:{pb}\"] }} }}"),
    );
    let _b = Gateway::start_with_text("zenoh-file-b", &text);
    let out = Command::new(python())
        .arg(workspace().join("tests/zenoh/ack_peer.py"))
        .arg(format!("tcp/127.0.0.1:{pb}"))
        .arg("rover3")
        .output()
        .unwrap();
    assert!(out.status.success(), "ack_peer.py failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("zenoh acks: {r}");
    let acks = r["acks"].as_array().unwrap();
    assert_eq!(acks.len(), 9, "one answer per put: {r}");
    assert!(acks.iter().all(|a| a["robot_id"] == "rover3"), "{r}");
    let keys: Vec<_> = acks.iter().map(|a| a["key"].as_str().unwrap()).collect();
    assert_eq!(
        keys,
        ["reference", "reference/queue", "reference", "cmd", "cmd", "cmd", "cmd", "cmd", "cmd"]
    );
    let accepted: Vec<_> = acks.iter().map(|a| a["accepted"].as_bool().unwrap()).collect();
    assert_eq!(accepted, [true, true, false, true, false, true, false, false, true], "{r}");
    let tags: Vec<_> = acks.iter().map(|a| a["request"].as_str()).collect();
    let sent = ["ref-1", "queue-1", "bad-ref", "cmd-arm", "cmd-fly", "cmd-estop"];
    assert_eq!(tags[..6], sent.map(Some), "attachments echoed: {r}");
    assert_eq!(tags[6], None, "no attachment, no request field: {r}");
    assert_eq!(acks[0]["trajectory"]["id"], 1, "{r}");
    assert_eq!(
        (&acks[1]["trajectory"]["id"], &acks[1]["trajectory"]["queued"]),
        (&2.into(), &true.into())
    );
    assert_eq!(acks[2]["error"]["error"], "malformed_json", "{r}");
    assert_eq!(acks[3]["mode"], "tracking", "armed with a trajectory: {r}");
    assert_eq!(acks[4]["error"]["error"], "unknown_command", "{r}");
    assert_eq!(acks[5]["mode"], "e_stopped", "{r}");
    assert!(acks[6]["error"]["detail"].as_str().unwrap().contains("EStopped"), "{r}");
    // A megabyte on cmd: refused by its size, and neither logged nor echoed whole.
    assert_eq!(tags[7], Some("cmd-huge"), "{r}");
    assert_eq!(acks[7]["error"]["error"], "body_too_large", "{r}");
    assert!(acks[7]["error"]["detail"].as_str().unwrap().len() < 100, "{r}");
    // The operator heartbeat is answered with the mode (the failsafe is not configured here).
    assert_eq!((tags[8], &acks[8]["mode"]), (Some("cmd-heartbeat"), &"e_stopped".into()), "{r}");
    assert!(out.stdout.len() < 20_000, "the answers echo the input: {} bytes", out.stdout.len());
    assert_eq!(r["telemetry"][0]["robot_id"], "rover3", "{r}");
    assert!(r["telemetry"][0]["seq"].as_u64().is_some(), "{r}");
}

/// The largest inputs a Zenoh or ROS 2 client can send (`tests/zenoh/burst_peer.py`): ten
/// rounds of a payload at `http.body_limit_bytes` on `reference`, `cmd` and `teleop` and a
/// ROS 2 Path of that size, each answered on `errors` in a few hundred bytes and counted at
/// its door, and 16 MiB on `reference` and the Path topic, which the transport drops unread.
/// The gateway's memory ends within 10 MB of where it was, and the link still takes a command.
#[tokio::test(flavor = "multi_thread")]
async fn a_burst_of_the_largest_zenoh_and_ros2_inputs_leaves_memory_where_it_was() {
    let port = free_port();
    let listen = format!("listen = [\"tcp/127.0.0.1:{port}\"]");
    let gw = Gateway::start("zenoh-burst", &[("listen = [\"tcp/127.0.0.1:7447\"]", &listen)]);
    burst_peer(port, 1, None); // the buffers a door always has
    tokio::time::sleep(std::time::Duration::from_secs(1)).await;
    let start = rss_kib(gw.pid());
    let r = burst_peer(port, 10, None);
    tokio::time::sleep(std::time::Duration::from_secs(2)).await;
    let end = rss_kib(gw.pid());
    println!(
        "zenoh burst: RSS {start} KiB before, {end} KiB after ({:+} KiB)",
        end as i64 - start as i64
    );
    let errors = r["errors"].as_array().unwrap();
    let kinds: std::collections::BTreeSet<_> =
        errors.iter().map(|e| e["error"].as_str().unwrap()).collect();
    println!("errors answered: {} {kinds:?}", errors.len());
    assert_eq!(errors.len(), 40, "one answer per payload the gateway takes in: {kinds:?}");
    assert!(errors.iter().all(|e| e.to_string().len() < 1000), "answers cut short: {r}");
    assert_eq!(r["heartbeat"]["accepted"], true, "the link still takes commands: {r}");
    let counted = [refused(&gw, "zenoh").await, refused(&gw, "ros2").await];
    assert_eq!(counted, [33.0, 11.0], "3 Zenoh keys and the Path, 11 rounds each");
    assert!(end < start + 10 * 1024, "RSS {start} → {end} KiB");
    assert_eq!(state(&gw).await["mode"], "disarmed", "nothing moved");
}

/// Each Zenoh and ROS 2 input handler panics on its first input (the `--inject-panic` test
/// hook): that input alone is lost, the panic is counted under the handler's name, and the
/// next round of inputs (`tests/zenoh/burst_peer.py`) is answered as usual.
#[tokio::test(flavor = "multi_thread")]
async fn an_input_handler_that_panics_loses_only_that_input() {
    let port = free_port();
    let listen = format!("listen = [\"tcp/127.0.0.1:{port}\"]");
    let text = config_text(&[("listen = [\"tcp/127.0.0.1:7447\"]", &listen)]);
    let handlers = ["zenoh-reference", "zenoh-cmd", "zenoh-teleop", "ros2-plan"];
    let gw =
        Gateway::start_with("zenoh-panics", &text, &["--inject-panic", &handlers.join(",")], &[]);
    let r = burst_peer(port, 2, Some(4));
    assert_eq!(r["errors"].as_array().unwrap().len(), 4, "the second round answered: {r}");
    assert_eq!(r["heartbeat"]["accepted"], true, "{r}");
    for part in handlers {
        assert_eq!(failures(&gw, part).await, Some(1), "{part}");
        assert!(gw.logged(&format!("{part}: an input's handling panicked")), "{part} logged");
    }
    let health = get_json(&gw, "/healthz").await;
    assert_eq!(health["status"], "ok", "a guarded handler is never down: {health}");
    let counted = [refused(&gw, "zenoh").await, refused(&gw, "ros2").await];
    assert_eq!(counted, [3.0, 1.0], "the second round's refusals");
}

/// `tests/zenoh/burst_peer.py` against rover1 on `port`: `rounds` rounds of the largest
/// inputs, waiting for `answers` errors (all of them without).
fn burst_peer(port: u16, rounds: u32, answers: Option<u32>) -> serde_json::Value {
    let out = Command::new(python())
        .arg(workspace().join("tests/zenoh/burst_peer.py"))
        .arg(format!("tcp/127.0.0.1:{port}"))
        .args(["rover1", "1048576", &rounds.to_string()])
        .args(answers.map(|n| n.to_string()))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "burst_peer.py failed:\n{stderr}");
    serde_json::from_slice(&out.stdout).unwrap()
}
