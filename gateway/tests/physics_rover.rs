//! The gateway on rovers whose physics nobody here wrote: MuJoCo (`tests/physics/
//! mujoco_rover.py`: wheels on hinge joints rolling by contact friction, casters, Coulomb and
//! viscous wheel friction, torque-limited motors with current lag, noisy odometry) driven
//! through the MAVLink back end's `actuator` profile (`physics_rig`), with gains from
//! `[control.tuning]` for a vehicle model that is 15 % off in J. Small, real-sized and heavy
//! rovers at 50, 100 and 500 Hz odometry; an offset start and a friction step. Each run must
//! finish its path with no fault, within the accuracy. `benches/physics_rover.rs`
//! measures the targets on the same rig.
//!
//! Needs mujoco and pymavlink: `tests/run.sh` installs them in `target/pyenv`.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;
mod physics_rig;

use std::process::Command;

use common::*;
use physics_rig::{Case, OFFSET_START, Run, drive};
use ugv_control::{Vehicle, WheelFriction};

/// A MuJoCo rover stepping in real time and its gateway need the two cores: one pair at a
/// time.
static ONE_AT_A_TIME: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// The targets for the default law on the real-sized rover: RMS ≤ 2 cm, max ≤ 6 cm.
const TARGET: (f64, f64) = (0.02, 0.06);
/// Elsewhere in the matrix: tracked, no fault, within a few centimetres.
const TRACKED: (f64, f64) = (0.05, 0.12);

#[tokio::test(flavor = "multi_thread")]
async fn rovers_from_small_to_heavy_track_their_paths_on_mujoco() {
    let _one = ONE_AT_A_TIME.lock().await;
    let cases = [
        // A 0.3 m / 20° offset start.
        (
            Case {
                start_offset: OFFSET_START,
                ..Case::real_sized("physics-real-sized", "slalom.json")
            },
            TARGET,
        ),
        (Case::real_sized("physics-real-sized-eight", "figure-eight.json"), TARGET),
        (
            Case {
                mass_kg: 5.0,
                inertia_kg_m2: 0.2,
                torque_nm: 3.0,
                odom_hz: 50.0,
                ..Case::real_sized("physics-small", "figure-eight.json")
            },
            TRACKED,
        ),
        (
            Case {
                mass_kg: 60.0,
                inertia_kg_m2: 10.0,
                torque_nm: 40.0,
                odom_hz: 500.0,
                // Wheel friction ×3 eight seconds after the arm.
                rover_args: &["--friction-step", "8", "3"],
                ..Case::real_sized("physics-heavy", "slalom.json")
            },
            TRACKED,
        ),
    ];
    for (case, bounds) in &cases {
        check(case, *bounds).await;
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
            rover_args: &["--patch", "4", "6", "-2", "2", "0.3"],
            law,
            ..Case::real_sized("physics-law", "slalom.json")
        };
        if law == "sontag" {
            let file = temp_dir("physics-sontag").join("gateway.toml");
            std::fs::write(&file, physics_rig::config(&case, free_udp_port())).unwrap();
            let out = Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
                .arg("--check-config")
                .arg(&file)
                .output()
                .unwrap();
            let text = String::from_utf8_lossy(&out.stderr);
            assert!(!out.status.success() && text.contains("(Sontag: a², gamma1)"), "{text}");
            continue;
        }
        check(&case, TRACKED).await;
    }
}

/// Drives `case` and checks it against its bounds (RMS and largest position error from 5 s
/// into the path on, m: an offset start must have converged by then).
async fn check(case: &Case, bounds: (f64, f64)) {
    check_run(case, &drive(case).await, bounds);
}

/// Checks `run` of `case` against its bounds, as [`check`].
fn check_run(case: &Case, run: &Run, bounds: (f64, f64)) {
    let (rms, max, heading) = run.errors_from(5.0);
    println!(
        "{} ({}), from 5 s on: {}; estimates {}, wheel friction {}",
        case.name,
        case.law,
        run.summary(5.0),
        run.last["estimate_nm"],
        run.last["wheel_friction"],
    );
    assert_eq!(run.end_mode, "finished", "{}: {}", case.name, run.last);
    assert!(rms < bounds.0 && max < bounds.1, "{}: RMS {rms} m, max {max} m", case.name);
    assert!(heading < 0.05, "{}: RMS heading {heading}", case.name);
    assert!(run.saturated_share() < 0.05, "{}: {}", case.name, run.rover);
    assert!(run.rover["odometry"].as_u64().unwrap() > 100, "{}: {}", case.name, run.rover);
}

/// Law E (`wheel-friction`) on the real-sized rover, its wheels' joint friction (MuJoCo's
/// `frictionloss` 0.3 N·m and `damping` 0.1 N·m·s/rad per wheel) doubled 8 s after the arm:
/// it tracks within the targets, and the friction torque its estimates add up to at
/// the slalom's wheel speed, both wheels together, is MuJoCo's within 15 %, before the step
/// and from 3 s after it. (How it splits between the wheels swings with the turns: the
/// model's J is 15 % off and the casters scrub, and both look like a friction imbalance.)
#[tokio::test(flavor = "multi_thread")]
async fn the_wheel_friction_law_learns_mujocos_friction_and_tracks_through_its_step() {
    let _one = ONE_AT_A_TIME.lock().await;
    let case = Case {
        law: "wheel-friction",
        rover_args: &["--friction-step", "8", "2"],
        ..Case::real_sized("physics-wheel-friction", "slalom.json")
    };
    let run = drive(&case).await;
    // Both wheels' friction torque at the slalom's wheel speed (0.8 m/s), N·m.
    let wheel_speed = 0.8 / Vehicle::PAPER.wheel_radius_m;
    let both = |f: &WheelFriction| {
        (0..2).map(|w| f.coulomb_nm[w] + f.viscous_nm_s_per_rad[w] * wheel_speed).sum::<f64>()
    };
    // The path starts within a second of the arm, so the step is at 7–8 s into it.
    for (t0, t1, factor) in [(4.0, 7.0, 1.0), (11.0, 25.0, 2.0)] {
        let inside: Vec<f64> = run
            .samples
            .iter()
            .filter(|s| s.t >= t0 && s.t < t1)
            .map(|s| both(&s.wheel_friction.unwrap()))
            .collect();
        let ours = inside.iter().sum::<f64>() / inside.len() as f64;
        let mujoco = 2.0 * factor * (0.3 + 0.1 * wheel_speed);
        println!("{t0}–{t1} s: {ours:.3} N·m at 0.8 m/s on both wheels, MuJoCo {mujoco:.3}");
        assert!((ours / mujoco - 1.0).abs() < 0.15, "{t0}–{t1} s: {ours} against {mujoco}");
    }
    check_run(&case, &run, TARGET);
}
