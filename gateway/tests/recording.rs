//! Every arming recorded to MCAP, read back by the `mcap` package from PyPI
//! (`tests/recording/read_mcap.py`): a waypoint run whole, a run cut by SIGKILL, a
//! directory that stays within its bound, and a run over MAVLink with the rover link's
//! packets, decoded again by pymavlink. (The CAN frames of a run over vcan are checked
//! against candump in `vcan_closed_loop.rs`.)
//!
//! Needs the Python peer: `tests/run.sh` installs it in `target/pyenv`; elsewhere set
//! `UGV_PYTHON` to an interpreter with `mcap` and `jsonschema`.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::*;
use serde_json::{Value, json};
use ugv_gateway::sinks::recording::recordings;

/// A gateway recording into a directory of its own, bounded by `max_bytes` and `max_files`.
fn recording_gateway(name: &str, max_bytes: u64, max_files: usize) -> (Gateway, PathBuf) {
    recording_gateway_on(name, &config_text(&[]), max_bytes, max_files)
}

/// The same on the config `text`.
fn recording_gateway_on(
    name: &str,
    text: &str,
    max_bytes: u64,
    max_files: usize,
) -> (Gateway, PathBuf) {
    let dir = temp_dir(name).join("recordings");
    let dir_line = format!("dir = {:?}", dir.to_str().unwrap());
    let bytes_line = format!("max_bytes = {max_bytes}");
    let files_line = format!("max_files = {max_files}");
    let mut text = text.to_string();
    for (from, to) in [
        (RECORDING_OFF, "[recording]\nenabled = true"),
        ("max_bytes = 1073741824", &bytes_line),
        ("max_files = 50", &files_line),
    ] {
        assert!(text.contains(from), "{from:?} in the config");
        text = text.replacen(from, to, 1);
    }
    let section = text.find("[recording]").unwrap();
    let at = section + text[section..].find("dir = ").unwrap();
    let end = at + text[at..].find('\n').unwrap();
    text.replace_range(at..end, &dir_line);
    (Gateway::start_with_text(name, &text), dir)
}

fn read(file: &Path, killed: bool) -> Value {
    let mut cmd = Command::new(python());
    cmd.arg(workspace().join("tests/recording/read_mcap.py")).arg(file);
    if killed {
        cmd.arg("--killed");
    }
    let out = cmd.output().unwrap();
    assert!(out.status.success(), "read_mcap.py failed:\n{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn only_recording(dir: &Path) -> PathBuf {
    let files = recordings(dir);
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

#[tokio::test(flavor = "multi_thread")]
async fn a_waypoint_run_is_recorded_whole_and_reads_back_in_python() {
    let (gw, dir) = recording_gateway("rec-run", 1 << 30, 10);
    let path = r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 1, "y_m": 0},
                   {"x_m": 1.5, "y_m": 0.5}], "limits": {"max_speed_mps": 0.8}}"#;
    submit(&gw, path).await;
    arm_when_ready(&gw, Duration::from_secs(5)).await;
    let done =
        wait_for(&gw, Duration::from_secs(30), "finished", |s| s["mode"] == "finished").await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let end = state(&gw).await;
    assert_eq!(post(&gw, "/v1/disarm").await.0, 200);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let r = read(&only_recording(&dir), false);
    println!("recording: {r}");

    let channel = |topic: &str, name: &str| json!([topic, "json", name, "jsonschema"]);
    assert_eq!(
        r["channels"],
        json!([
            channel("/events", "ugv.ServiceEvent"),
            json!(["/rover1/odom", "cdr", "nav_msgs/msg/Odometry", "ros2msg"]),
            channel("/telemetry", "ugv.StateReport"),
            channel("/transitions", "ugv.Transition")
        ])
    );
    assert_eq!(r["invalid"], json!([]), "telemetry against its own JSON Schema");
    // Every control tick from the arm to the disarm, none missed.
    assert_eq!(r["telemetry_gaps"], json!([1]), "{}", r["telemetry_gaps"]);
    assert_eq!(r["metadata"]["ugv-gateway"]["dropped_records"], "0");
    let ticks = r["counts"]["/telemetry"].as_u64().unwrap();
    let seconds = f(&done, "trajectory_elapsed_s");
    assert!(ticks as f64 > seconds * 500.0, "{ticks} ticks for {seconds} s at 500 Hz");
    // The ROS 2 odometry as ROS tools decode it: at ros2.rate_hz (50 of 500 Hz), at rest
    // where the telemetry ends.
    let odometry = &r["odometry"];
    let n = odometry["count"].as_u64().unwrap();
    assert!(n.abs_diff(ticks / 10) <= 2, "{n} odometry messages for {ticks} ticks");
    assert_eq!(odometry["frames"], json!([["odom", "base_link"]]));
    for (i, key) in ["x_m", "y_m"].into_iter().enumerate() {
        let (odom, telemetry) = (odometry["last_xy"][i].as_f64().unwrap(), f(&r["last"], key));
        assert!((odom - telemetry).abs() < 1e-3, "{key}: odometry {odom}, telemetry {telemetry}");
    }
    let json_total: u64 =
        r["counts"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(r["statistics"].as_u64(), Some(json_total + n));
    // The reference before the arm opens the file, then the commands and transitions.
    assert_eq!(r["events"], json!(["reference:waypoints", "command:arm", "command:disarm"]));
    let transitions: Vec<(String, String, String)> =
        serde_json::from_value(r["transitions"].clone()).unwrap();
    let modes: Vec<&str> = transitions.iter().map(|t| t.1.as_str()).collect();
    assert_eq!(modes, ["armed", "tracking", "finished", "disarmed"], "{transitions:?}");
    // Its last driving pose is where /v1/state says the rover ended.
    let last = &r["driving_last"];
    for key in ["x_m", "y_m", "theta_rad"] {
        assert!((f(last, key) - f(&end, key)).abs() < 1e-3, "{key}: {last} vs {end}");
    }
    let metrics = client().get(gw.url("/metrics")).send().await.unwrap().text().await.unwrap();
    assert_eq!(ugv_gateway::service::telemetry::metric(&metrics, "ugv_recording_files_total"), 1.0);
    assert_eq!(
        ugv_gateway::service::telemetry::metric(&metrics, "ugv_recording_dropped_total"),
        0.0
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_killed_gateway_leaves_its_recording_readable_up_to_the_last_second() {
    let (mut gw, dir) = recording_gateway("rec-kill", 1 << 30, 10);
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#;
    submit(&gw, line).await;
    arm_when_ready(&gw, Duration::from_secs(5)).await;
    tokio::time::sleep(Duration::from_secs(4)).await;
    let before = f(&state(&gw).await, "seq");
    gw.kill();
    let r = read(&only_recording(&dir), true);
    println!("after SIGKILL: {}", json!({"counts": r["counts"], "cut_off": r["cut_off"]}));
    assert_eq!(r["metadata"], json!({}), "no summary: the writer was killed");
    assert_eq!(r["telemetry_gaps"], json!([1]));
    // Everything up to the last chunk: at most the last second (500 ticks) plus a margin lost.
    let last = f(&r["last"], "seq");
    assert!(last > before - 750.0, "the last recorded tick {last}, the last seen {before}");
    assert!(r["counts"]["/telemetry"].as_u64().unwrap() > 1000, "{}", r["counts"]);
    assert_eq!(r["events"][0], "reference:primitive");
}

#[tokio::test(flavor = "multi_thread")]
async fn the_recording_directory_never_exceeds_its_bound() {
    // Three files of at most 1.33 MB (a few seconds of 500 Hz telemetry each); two old
    // recordings are there first and go first.
    let (max_bytes, max_files) = (4_000_000u64, 3);
    let (gw, dir) = recording_gateway("rec-bound", max_bytes, max_files);
    std::fs::create_dir_all(&dir).unwrap();
    for old in ["rover1-2000-01-01T00-00-00.000Z.mcap", "rover1-2000-01-02T00-00-00.000Z.mcap"] {
        std::fs::write(dir.join(old), vec![0u8; 1_000_000]).unwrap();
    }
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.3, "duration_s": 60}"#;
    submit(&gw, line).await;
    arm_when_ready(&gw, Duration::from_secs(5)).await;
    let (mut largest, mut most, mut names) = (0u64, 0usize, Vec::new());
    let until = Instant::now() + Duration::from_secs(14);
    while Instant::now() < until {
        let files = recordings(&dir);
        let bytes: u64 = files.iter().map(|p| std::fs::metadata(p).map_or(0, |m| m.len())).sum();
        (largest, most) = (largest.max(bytes), most.max(files.len()));
        for f in files {
            if !names.contains(&f) {
                names.push(f);
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(post(&gw, "/v1/disarm").await.0, 200);
    tokio::time::sleep(Duration::from_millis(500)).await;
    println!("bounded recording: at most {largest} B in {most} files; {} files seen", names.len());
    assert!(largest <= max_bytes, "{largest} B in the directory, bound {max_bytes}");
    assert!(most <= max_files, "{most} files, bound {max_files}");
    assert!(names.len() >= 2 + 3, "the arming rolled over into new files: {names:?}");
    let left = recordings(&dir);
    assert!(left.iter().all(|p| !p.to_str().unwrap().contains("2000-01")), "{left:?}");
    // Every file is finished and reads through its summary; all but the newest (cut short
    // by the disarm) were rolled over full.
    for (i, file) in left.iter().enumerate() {
        let r = read(file, false);
        let least = if i + 1 < left.len() { 500 } else { 1 };
        let n = r["counts"]["/telemetry"].as_u64().unwrap();
        assert!(n >= least, "{}: {}", file.display(), r["counts"]);
        assert_eq!(r["telemetry_gaps"], json!([1]), "{}", file.display());
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_mavlink_run_records_the_rover_links_packets_as_pymavlink_reads_them() {
    use ugv_mavlink::LinkSettings;
    use ugv_mavlink::rover::{self, RoverSettings};
    let port = free_udp_port();
    let link = LinkSettings {
        address: format!("udpin:127.0.0.1:{port}"),
        system_id: 1,
        component_id: 1,
        signing: None,
    };
    let (rover, _thread) = rover::spawn(RoverSettings::shipped(link));
    let text = mavlink_config(port, free_udp_port());
    let (gw, dir) = recording_gateway_on("rec-mavlink", &text, 1 << 30, 10);
    let line = r#"{"kind": "primitive", "shape": "line", "speed_mps": 0.5, "duration_s": 60}"#;
    submit(&gw, line).await;
    arm_when_ready(&gw, Duration::from_secs(10)).await;
    wait_for(&gw, Duration::from_secs(10), "tracking", |s| s["mode"] == "tracking").await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert_eq!(post(&gw, "/v1/disarm").await.0, 200);
    tokio::time::sleep(Duration::from_millis(500)).await;
    rover.stop.store(true, std::sync::atomic::Ordering::Release);
    let r = read(&only_recording(&dir), false);
    println!("MAVLink recording: {}", r["mavlink"]);
    let topics: Vec<&str> =
        r["channels"].as_array().unwrap().iter().map(|c| c[0].as_str().unwrap()).collect();
    assert!(topics.contains(&"/mavlink"), "{topics:?}");
    assert!(
        r["channels"].as_array().unwrap().contains(&json!([
            "/mavlink",
            "json",
            "ugv.MavlinkPacket",
            "jsonschema"
        ])),
        "{}",
        r["channels"]
    );
    assert_eq!(r["invalid"], json!([]), "every channel against its JSON Schema");
    let m = &r["mavlink"];
    assert_eq!(m["mismatches"], json!([]), "pymavlink decodes our packets as we do");
    let total = r["counts"]["/mavlink"].as_u64().unwrap();
    assert_eq!(m["decoded_by_pymavlink"].as_u64(), Some(total));
    // Both directions: our heartbeats, arm command and actuator setpoints; the rover's
    // heartbeats, command answers and odometry (at 100 Hz over the ~2.5 s recorded).
    let count = |dir: &str, name: &str| m["by_direction"][dir][name].as_u64().unwrap_or(0);
    for name in ["HEARTBEAT", "SET_ACTUATOR_CONTROL_TARGET"] {
        assert!(count("sent", name) > 0, "sent {name}: {m}");
    }
    for name in ["HEARTBEAT", "ODOMETRY"] {
        assert!(count("received", name) > 0, "received {name}: {m}");
    }
    assert!(count("received", "ODOMETRY") > 150, "{m}");
    assert_eq!(r["metadata"]["ugv-gateway"]["dropped_records"], "0");
}
