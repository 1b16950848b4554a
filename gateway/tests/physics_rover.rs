//! The gateway on rovers whose physics nobody here wrote: MuJoCo (`tests/physics/
//! mujoco_rover.py`: wheels on hinge joints rolling by contact friction, casters, Coulomb and
//! viscous wheel friction, torque-limited motors with current lag, noisy odometry) driven
//! through the MAVLink back end's `actuator` profile, with gains from `[control.tuning]` for
//! a vehicle model that is 15 % off in J. Small, real-sized and heavy rovers at 50, 100 and
//! 500 Hz odometry; an offset start and a friction step. Each run must finish its path with
//! no fault, within the accuracy.
//!
//! Needs mujoco and pymavlink: `tests/run.sh` installs them in `target/pyenv`.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use common::*;

/// A MuJoCo rover stepping in real time and its gateway need the two cores: one pair at a
/// time.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// One rover and what it is asked to do.
struct Case {
    name: &'static str,
    mass_kg: f64,
    inertia_kg_m2: f64,
    torque_nm: f64,
    odom_hz: f64,
    path: &'static str,
    /// Extra arguments for the MuJoCo rover (start pose, friction step).
    rover_args: &'static [&'static str],
    /// Largest RMS and largest position error from 5 s on, m.
    bounds_m: (f64, f64),
    /// The dynamic loop (`control.law`).
    law: &'static str,
}

/// The targets for the default law on the real-sized rover: RMS ≤ 2 cm, max ≤ 6 cm.
const TARGET: (f64, f64) = (0.02, 0.06);
/// Elsewhere in the matrix: tracked, no fault, within a few centimetres.
const TRACKED: (f64, f64) = (0.05, 0.12);

/// The gateway's config for `case`: configs/mavlink.toml with its paper gains replaced by
/// the shipped rover tuning and its vehicle by the case's model.
fn config(case: &Case, port: u16) -> String {
    let text = mavlink_config(port, free_udp_port());
    let gains = text.split("[control.gains]").nth(1).unwrap().split("\n\n").next().unwrap();
    let sim = std::fs::read_to_string(workspace().join("configs/sim.toml")).unwrap();
    let tuning = sim.split("[control.tuning]").nth(1).unwrap().split("\n\n").next().unwrap();
    let torque = case.torque_nm;
    let out = text
        .replace(&format!("[control.gains]{gains}"), &format!("[control.tuning]{tuning}"))
        .replace(
            "initial_estimate_nm = [10.0, 10.0]",
            &format!("initial_estimate_nm = [0.0, 0.0]\nstate_rate_hz = {:.1}", case.odom_hz),
        )
        .replace("mass_kg = 15.0", &format!("mass_kg = {:.1}", case.mass_kg.round()))
        .replace("inertia_kg_m2 = 15.0", &format!("inertia_kg_m2 = {}", 1.15 * case.inertia_kg_m2))
        .replace("max_wheel_torque_nm = 100.0", &format!("max_wheel_torque_nm = {torque:.1}"))
        .replace("state_timeout_s = 0.1", "state_timeout_s = 0.5")
        .replace("law = \"improved-ii\"", &format!("law = \"{}\"", case.law));
    assert_eq!(out.matches(&format!("max_wheel_torque_nm = {torque:.1}")).count(), 2, "{out}");
    assert!(out.contains("\n[control.tuning]") && !out.contains("\n[control.gains]"));
    out
}

/// What the run looked like from the gateway's state, sampled every 50 ms.
struct Run {
    rms_m: f64,
    max_m: f64,
    rms_heading_rad: f64,
    last: serde_json::Value,
}

async fn drive(case: &Case) -> (Run, serde_json::Value) {
    let port = free_udp_port();
    let py = python();
    assert!(py.exists(), "no Python at {}: run tests/run.sh or set UGV_PYTHON", py.display());
    let rover = Command::new(py)
        .arg(workspace().join("tests/physics/mujoco_rover.py"))
        .args([
            format!("--link=udpin:127.0.0.1:{port}"),
            "--seconds=45".into(),
            format!("--mass={}", case.mass_kg),
            format!("--inertia={}", case.inertia_kg_m2),
            format!("--max-torque={}", case.torque_nm),
            format!("--odom-hz={}", case.odom_hz),
        ])
        .args(case.rover_args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut gw = Gateway::start_with_text(case.name, &config(case, port));
    let path = std::fs::read_to_string(workspace().join("configs/paths").join(case.path)).unwrap();
    arm_when_ready(&gw, Duration::from_secs(10)).await;
    let (status, body) = post_json(&gw, "/v1/trajectories", &path).await;
    assert_eq!(status, 201, "{body}");
    // Errors from 5 s into the path on: an offset start must have converged by then.
    let (mut n, mut sum, mut max_m, mut heading) = (0usize, 0.0, 0.0f64, 0.0);
    let s = wait_for(&gw, Duration::from_secs(40), "the path's end", |s| {
        assert!(!matches!(s["mode"].as_str(), Some("fault" | "disarmed")), "{}: {s}", case.name);
        if s["mode"] == "tracking" && f(s, "trajectory_elapsed_s") >= 5.0 {
            let e = f(s, "xe_m").hypot(f(s, "ye_m"));
            n += 1;
            sum += e * e;
            // The back end wraps the measured heading; the reference's is continuous.
            let wrapped = f(s, "thetae_rad").sin().atan2(f(s, "thetae_rad").cos());
            heading += wrapped * wrapped;
            max_m = max_m.max(e);
        }
        s["mode"] == "finished"
    })
    .await;
    gw.kill();
    let out = rover.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let summary = serde_json::from_str(text.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("{e}: {text}"));
    let n = n.max(1) as f64;
    let run =
        Run { rms_m: (sum / n).sqrt(), max_m, rms_heading_rad: (heading / n).sqrt(), last: s };
    (run, summary)
}

#[tokio::test(flavor = "multi_thread")]
async fn rovers_from_small_to_heavy_track_their_paths_on_mujoco() {
    let _one = ONE_AT_A_TIME.lock().await;
    let cases = [
        Case {
            name: "physics-real-sized",
            mass_kg: 16.0,
            inertia_kg_m2: 0.7,
            torque_nm: 8.0,
            odom_hz: 100.0,
            path: "slalom.json",
            // A 0.3 m / 20° offset start.
            rover_args: &["--x=-0.25", "--y=0.15", "--theta=20"],
            bounds_m: TARGET,
            law: "improved-ii",
        },
        Case {
            name: "physics-real-sized-eight",
            mass_kg: 16.0,
            inertia_kg_m2: 0.7,
            torque_nm: 8.0,
            odom_hz: 100.0,
            path: "figure-eight.json",
            rover_args: &[],
            bounds_m: TARGET,
            law: "improved-ii",
        },
        Case {
            name: "physics-small",
            mass_kg: 5.0,
            inertia_kg_m2: 0.2,
            torque_nm: 3.0,
            odom_hz: 50.0,
            path: "figure-eight.json",
            rover_args: &[],
            bounds_m: TRACKED,
            law: "improved-ii",
        },
        Case {
            name: "physics-heavy",
            mass_kg: 60.0,
            inertia_kg_m2: 10.0,
            torque_nm: 40.0,
            odom_hz: 500.0,
            path: "slalom.json",
            // Wheel friction ×3 eight seconds in.
            rover_args: &["--friction-step", "8", "3"],
            bounds_m: TRACKED,
            law: "improved-ii",
        },
    ];
    for case in &cases {
        check(case).await;
    }
}

/// The paper's other laws on the real-sized rover, across a low-friction patch (μ 0.3 where
/// the slalom crosses x = 4–6 m): A and B pass the config check there and track safely;
/// Sontag's formula, whose velocity loop has only a² = 0.24 s⁻¹ of damping against the
/// tuning's γ1 φ1² = 80 s⁻², is refused before it can arm.
#[tokio::test(flavor = "multi_thread")]
async fn every_law_tracks_the_real_sized_rover_across_a_low_friction_patch_or_is_refused() {
    let _one = ONE_AT_A_TIME.lock().await;
    for law in ["lyapunov", "ii", "sontag"] {
        let case = Case {
            name: "physics-law",
            mass_kg: 16.0,
            inertia_kg_m2: 0.7,
            torque_nm: 8.0,
            odom_hz: 100.0,
            path: "slalom.json",
            rover_args: &["--patch", "4", "6", "-2", "2", "0.3"],
            bounds_m: TRACKED,
            law,
        };
        if law == "sontag" {
            let file = temp_dir("physics-sontag").join("gateway.toml");
            std::fs::write(&file, config(&case, free_udp_port())).unwrap();
            let out = Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
                .arg("--check-config")
                .arg(&file)
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success() && text.contains("(Sontag: a², gamma1)"), "{text}");
            continue;
        }
        check(&case).await;
    }
}

/// Drives `case` and checks it against its bounds.
async fn check(case: &Case) {
    let (run, rover) = drive(case).await;
    println!(
        "{} ({}): from 5 s on RMS {:.1} mm, max {:.1} mm, RMS heading {:.4} rad; \
         saturated {:.1} %, max |ω| {:.2} rad/s, estimates {}",
        case.name,
        case.law,
        run.rms_m * 1e3,
        run.max_m * 1e3,
        run.rms_heading_rad,
        100.0 * rover["saturated_share"].as_f64().unwrap(),
        rover["max_yaw_rate"].as_f64().unwrap(),
        run.last["estimate_nm"],
    );
    assert!(
        run.rms_m < case.bounds_m.0 && run.max_m < case.bounds_m.1,
        "{}: RMS {} m, max {} m",
        case.name,
        run.rms_m,
        run.max_m
    );
    assert!(run.rms_heading_rad < 0.05, "{}: RMS heading {}", case.name, run.rms_heading_rad);
    assert!(rover["saturated_share"].as_f64().unwrap() < 0.05, "{}: {rover}", case.name);
    assert!(rover["odometry"].as_u64().unwrap() > 100, "{}: {rover}", case.name);
}
