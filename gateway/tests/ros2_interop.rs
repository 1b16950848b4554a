//! The gateway as a ROS 2 node on rmw_zenoh, driven by a peer that plays `ros2 topic list`,
//! `echo` and `pub` the way rmw_zenoh does them (`tests/zenoh/ros2_peer.py`: eclipse-zenoh,
//! rosbags' Jazzy message definitions, CDR and RIHS01 hashes, xxhash GIDs; nothing of ours).
//!
//! Needs the Python peer: `tests/run.sh` installs it in `target/pyenv`; elsewhere set
//! `UGV_PYTHON` to an interpreter with `eclipse-zenoh`, `rosbags` and `xxhash`.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::process::Command;

use common::*;
use serde_json::{Value, json};

#[test]
fn ros2_tools_list_echo_and_drive_the_gateway() {
    let port = free_port();
    let listen = format!("listen = [\"tcp/127.0.0.1:{port}\"]");
    let gw = Gateway::start("ros2", &[("listen = [\"tcp/127.0.0.1:7447\"]", &listen)]);
    // A Path names no speed: it is planned at WP_SPEED (limits.path_speed_mps).
    let patched = tokio::runtime::Runtime::new().unwrap().block_on(async {
        let r = client().patch(gw.url("/v1/params")).json(&json!({"WP_SPEED": 0.25}));
        r.send().await.unwrap().status().as_u16()
    });
    assert_eq!(patched, 200, "WP_SPEED set");
    let out = Command::new(python())
        .arg(workspace().join("tests/zenoh/ros2_peer.py"))
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg(gw.url(""))
        .output()
        .unwrap();
    assert!(out.status.success(), "ros2_peer.py failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("{}", serde_json::to_string_pretty(&r).unwrap());

    // ros2 node list, ros2 topic list -t; every type hash is the one ROS computes.
    assert_eq!(r["nodes"], json!([{"namespace": "/rover1", "name": "ugv_gateway"}]));
    let topics: Vec<(String, String, String)> =
        serde_json::from_value(r["topics"].clone()).unwrap();
    let expected = [
        ("MP", "/rover1/odom", "nav_msgs/msg/Odometry"),
        ("MP", "/rover1/tracking", "std_msgs/msg/Float64MultiArray"),
        ("MS", "/rover1/cmd_vel", "geometry_msgs/msg/Twist"),
        ("MS", "/rover1/cmd_vel", "geometry_msgs/msg/TwistStamped"),
        ("MS", "/rover1/plan", "nav_msgs/msg/Path"),
    ];
    for (role, topic, ty) in expected {
        assert!(
            topics.iter().any(|t| (t.0.as_str(), t.1.as_str(), t.2.as_str()) == (role, topic, ty)),
            "{role} {topic} {ty} missing from {topics:?}"
        );
    }
    assert_eq!(r["hash_mismatches"], json!([]));

    // ros2 topic echo /rover1/odom: 50 Hz, each sample with rmw_zenoh's attachment (sequence
    // +1 each time, the publisher's GID, a fresh source timestamp that the header repeats).
    let odom = &r["odom"];
    let count = odom["count"].as_u64().unwrap();
    assert!((40..=60).contains(&count), "{count} odometry samples in 1 s at 50 Hz");
    assert_eq!(odom["seq_steps"], json!([1]));
    assert_eq!(odom["attachment_lens"], json!([33]));
    assert_eq!(odom["gid_ok"], true);
    assert_eq!(odom["encodings"], json!(["application/cdr"]));
    assert!(odom["max_stamp_age_s"].as_f64().unwrap() < 0.5, "{odom}");
    assert!(odom["header_vs_attachment_s"].as_f64().unwrap() < 1e-6, "{odom}");
    assert_eq!(odom["frames"], json!([["odom", "base_link"]]));
    let labels = "xe_m,ye_m,thetae_rad,ve_mps,omegae_radps,estimate_tau_d1_nm,estimate_tau_d2_nm,\
                  torque_right_nm,torque_left_nm,coulomb_right_nm,coulomb_left_nm,\
                  viscous_right_nm_s_per_rad,viscous_left_nm_s_per_rad";
    assert_eq!(r["tracking"], json!({"labels": [labels], "len": 13}));

    // ros2 topic pub while disarmed, and a payload that is no Twist: both said on errors.
    let errors = r["errors"].as_array().unwrap();
    assert!(
        errors.iter().any(|e| e["error"] == "refused"
            && e["detail"].as_str().unwrap().starts_with("cannot teleop while Disarmed")),
        "{errors:?}"
    );
    assert!(errors.iter().any(|e| e["error"] == "malformed_cdr"), "{errors:?}");
    // Armed, a Twist stream drives the rover, and the odometry shows it.
    let d = &r["driving"];
    assert_eq!(d["mode"], "tracking", "{d}");
    assert_eq!((d["vr_mps"].as_f64(), d["omegar_radps"].as_f64()), (Some(0.4), Some(0.2)), "{d}");
    assert!(f(d, "v_mps") > 0.1 && f(d, "odom_v") > 0.1, "{d}");
    for i in 0..2 {
        let (odom_xy, state_xy) =
            (d["odom_xy"][i].as_f64().unwrap(), d["state_xy"][i].as_f64().unwrap());
        assert!((odom_xy - state_xy).abs() < 0.05, "odometry {odom_xy} vs state {state_xy}: {d}");
    }
    // Without the attachment, or under another type hash: not taken (the first is said).
    assert_eq!(r["not_taken_vr_mps"].as_f64(), Some(0.0), "{r}");
    assert!(errors.iter().any(|e| e["error"] == "invalid_attachment"), "{errors:?}");
    // The stream stops: the teleop deadline stops the rover.
    let a = &r["after_deadline"];
    assert!(f(a, "vr_mps") == 0.0 && f(a, "v_mps").abs() < 0.05, "{a}");
    // TwistStamped on the same topic.
    assert_eq!(r["stamped_vr_mps"].as_f64(), Some(0.3), "{r}");

    // A nav_msgs/Path: in the wrong frame refused by name, in odom tracked as waypoints.
    assert!(
        errors
            .iter()
            .any(|e| e["error"] == "invalid_trajectory" && e["field"] == "header.frame_id"),
        "{errors:?}"
    );
    let plan = &r["plan"];
    assert_eq!((&plan["kind"], &plan["mode"]), (&json!("waypoints"), &json!("tracking")), "{plan}");
    let (x0, y0) = (plan["start"][0].as_f64().unwrap(), plan["start"][1].as_f64().unwrap());
    let waypoints: Vec<[f64; 2]> = serde_json::from_value(plan["waypoints"].clone()).unwrap();
    let square = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
    assert_eq!(waypoints.len(), 4, "{plan}");
    for (w, s) in waypoints.iter().zip(square) {
        assert!((w[0] - x0 - s[0]).abs() < 1e-9 && (w[1] - y0 - s[1]).abs() < 1e-9, "{plan}");
    }
    let mean_speed = plan["length_m"].as_f64().unwrap() / plan["duration_s"].as_f64().unwrap();
    println!("the Path at WP_SPEED 0.25: {mean_speed:.3} m/s on average");
    assert!((0.15..=0.25).contains(&mean_speed), "planned at WP_SPEED: {plan}");
    drop(gw);
}
