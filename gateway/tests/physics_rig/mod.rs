//! One run of the gateway on the MuJoCo rover (`tests/physics/mujoco_rover.py`) through the
//! MAVLink back end's `actuator` profile, shared by the test `physics_rover.rs` and the
//! benchmark `benches/physics_rover.rs`. The gateway runs `configs/mavlink.toml` (the shipped
//! rover tuning) with the case's vehicle model.
#![allow(dead_code)] // the test and the benchmark each use a subset

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use crate::common::*;

/// One rover and what it is asked to do.
pub struct Case {
    pub name: &'static str,
    pub mass_kg: f64,
    pub inertia_kg_m2: f64,
    pub torque_nm: f64,
    pub odom_hz: f64,
    pub path: &'static str,
    /// Where the rover starts against the path's own start pose: x, y (m) and heading (deg).
    pub start_offset: (f64, f64, f64),
    /// Extra arguments for the MuJoCo rover (friction step, patch).
    pub rover_args: &'static [&'static str],
    /// The model the gateway is given, as factors on the rover's true (m, J).
    pub model_error: (f64, f64),
    /// The dynamic loop (`control.law`).
    pub law: &'static str,
}

/// The offset start: 0.29 m and 20° off the path's start pose.
pub const OFFSET_START: (f64, f64, f64) = (-0.25, 0.15, 20.0);

impl Case {
    /// The real-sized rover of the issue (16 kg, J 0.7 kg·m², 8 N·m, 100 Hz odometry) on
    /// `path` with the default law and a model 15 % off in J.
    pub const fn real_sized(name: &'static str, path: &'static str) -> Case {
        Case {
            name,
            mass_kg: 16.0,
            inertia_kg_m2: 0.7,
            torque_nm: 8.0,
            odom_hz: 100.0,
            path,
            start_offset: (0.0, 0.0, 0.0),
            rover_args: &[],
            model_error: (1.0, 1.15),
            law: "improved-ii",
        }
    }
}

/// The gateway's config for `case`: configs/mavlink.toml (the shipped rover tuning) with
/// its vehicle model, torque and odometry rate set to the case's.
pub fn config(case: &Case, port: u16) -> String {
    let torque = case.torque_nm;
    let (mass, inertia) =
        (case.model_error.0 * case.mass_kg, case.model_error.1 * case.inertia_kg_m2);
    let out = mavlink_config(port, free_udp_port())
        .replace("mass_kg = 15.0", &format!("mass_kg = {mass:?}"))
        .replace("inertia_kg_m2 = 0.6", &format!("inertia_kg_m2 = {inertia:?}"))
        .replace("max_wheel_torque_nm = 15.0", &format!("max_wheel_torque_nm = {torque:?}"))
        .replace("state_rate_hz = 100 ", &format!("state_rate_hz = {:?} ", case.odom_hz))
        .replace("state_timeout_s = 0.1", "state_timeout_s = 0.5")
        .replace("law = \"improved-ii\"", &format!("law = \"{}\"", case.law));
    assert_eq!(out.matches(&format!("max_wheel_torque_nm = {torque:?}")).count(), 2, "{out}");
    assert!(out.contains(&format!("state_rate_hz = {:?} ", case.odom_hz)), "{out}");
    out
}

/// One state sample of a tracked path: time into the path (s), position error (m) and
/// wrapped heading error (rad).
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    pub t: f64,
    pub position_m: f64,
    pub heading_rad: f64,
    /// The wheel-friction law's estimates (None with the paper's laws).
    pub wheel_friction: Option<ugv_control::WheelFriction>,
}

/// What a run looked like from the gateway's state, sampled every 50 ms, and the rover's
/// own summary (saturated share, peak yaw rate, odometry count).
pub struct Run {
    pub samples: Vec<Sample>,
    /// The mode the run ended in: `finished`, or the first `fault` or `disarmed` seen.
    pub end_mode: String,
    pub last: serde_json::Value,
    pub rover: serde_json::Value,
}

impl Run {
    /// RMS and largest position error, and RMS heading error, from `t0` s into the path on.
    pub fn errors_from(&self, t0: f64) -> (f64, f64, f64) {
        let after: Vec<&Sample> = self.samples.iter().filter(|s| s.t >= t0).collect();
        let n = after.len().max(1) as f64;
        let rms = (after.iter().map(|s| s.position_m.powi(2)).sum::<f64>() / n).sqrt();
        let max = after.iter().map(|s| s.position_m).fold(0.0, f64::max);
        let heading = (after.iter().map(|s| s.heading_rad.powi(2)).sum::<f64>() / n).sqrt();
        (rms, max, heading)
    }

    /// The RMS position error over [t0, t1), m.
    pub fn rms_between(&self, t0: f64, t1: f64) -> f64 {
        let inside: Vec<f64> = self
            .samples
            .iter()
            .filter(|s| s.t >= t0 && s.t < t1)
            .map(|s| s.position_m.powi(2))
            .collect();
        (inside.iter().sum::<f64>() / inside.len().max(1) as f64).sqrt()
    }

    /// The first time after which the position error stays below `bound_m`, s into the path.
    pub fn settled_below(&self, bound_m: f64) -> Option<f64> {
        let last_above = self.samples.iter().rposition(|s| s.position_m >= bound_m);
        match last_above {
            None => self.samples.first().map(|s| s.t),
            Some(k) => self.samples.get(k + 1).map(|s| s.t),
        }
    }

    /// One line of numbers: end mode, errors from `t0` s on, saturation and peak yaw rate.
    pub fn summary(&self, t0: f64) -> String {
        let (rms, max, heading) = self.errors_from(t0);
        format!(
            "{:>9} RMS {:>5.1} mm  max {:>5.1} mm  heading {:.4} rad  saturated {:>4.1} %  \
             max |ω| {:.2} rad/s",
            self.end_mode,
            rms * 1e3,
            max * 1e3,
            heading,
            100.0 * self.saturated_share(),
            self.rover["max_yaw_rate"].as_f64().unwrap(),
        )
    }

    pub fn saturated_share(&self) -> f64 {
        self.rover["saturated_share"].as_f64().unwrap()
    }
}

/// The MuJoCo rover of `case` at `start` (x, y m, heading deg), on MAVLink at UDP `port`,
/// for `seconds` of simulated time.
pub fn mujoco_rover(case: &Case, port: u16, start: (f64, f64, f64), seconds: f64) -> Child {
    let py = python();
    assert!(py.exists(), "no Python at {}: run tests/run.sh or set UGV_PYTHON", py.display());
    Command::new(py)
        .arg(workspace().join("tests/physics/mujoco_rover.py"))
        .args([
            format!("--link=udpin:127.0.0.1:{port}"),
            format!("--seconds={seconds}"),
            format!("--mass={}", case.mass_kg),
            format!("--inertia={}", case.inertia_kg_m2),
            format!("--max-torque={}", case.torque_nm),
            format!("--odom-hz={}", case.odom_hz),
            format!("--x={}", start.0),
            format!("--y={}", start.1),
            format!("--theta={}", start.2),
        ])
        .args(case.rover_args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap()
}

/// Drives `case` from the arm to the end of its path (or its first fault).
pub async fn drive(case: &Case) -> Run {
    let port = free_udp_port();
    let path = std::fs::read_to_string(workspace().join("configs/paths").join(case.path)).unwrap();
    let request: ugv_planner::TrajectoryRequest = serde_json::from_str(&path).unwrap();
    let plan = ugv_planner::plan(&request, None, &ugv_planner::Bounds::default()).unwrap();
    let start = plan.start_pose();
    let (dx, dy, dtheta_deg) = case.start_offset;
    let at = (start.x + dx, start.y + dy, start.theta.to_degrees() + dtheta_deg);
    let rover = mujoco_rover(case, port, at, 45.0);
    let mut gw = Gateway::start_with_text(case.name, &config(case, port));
    arm_when_ready(&gw, Duration::from_secs(10)).await;
    let (status, body) = post_json(&gw, "/v1/trajectories", &path).await;
    assert_eq!(status, 201, "{body}");
    let mut samples = Vec::new();
    let mut end_mode = String::new();
    let last = wait_for(&gw, Duration::from_secs(40), "the path's end", |s| {
        if s["mode"] == "tracking" {
            // The back end wraps the measured heading; the reference's is continuous.
            let wrapped = f(s, "thetae_rad").sin().atan2(f(s, "thetae_rad").cos());
            samples.push(Sample {
                t: f(s, "trajectory_elapsed_s"),
                position_m: f(s, "xe_m").hypot(f(s, "ye_m")),
                heading_rad: wrapped.abs(),
                wheel_friction: serde_json::from_value(s["wheel_friction"].clone()).ok(),
            });
        }
        let mode = s["mode"].as_str().unwrap_or("").to_string();
        let ended = matches!(mode.as_str(), "finished" | "fault" | "disarmed");
        if ended {
            end_mode = mode;
        }
        ended
    })
    .await;
    gw.kill();
    let out = rover.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let rover = serde_json::from_str(text.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("{e}: {text}"));
    Run { samples, end_mode, last, rover }
}
