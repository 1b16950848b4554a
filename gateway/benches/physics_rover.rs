//! Issue 20's targets, measured on the MuJoCo rover (`tests/physics/mujoco_rover.py`) through
//! the MAVLink actuator back end: the gateway on the shipped rover tuning, each run in real
//! time. Prints numbers; asserts nothing about them (a benchmark, not a test).
//!
//! ```sh
//! cargo bench -p ugv-gateway --bench physics_rover   # after tests/run.sh made target/pyenv
//! cargo bench -p ugv-gateway --bench physics_rover -- matrix   # one part: targets | matrix | friction | identify
//! ```
//!
//! 1. The default law on the real-sized rover (16 kg, J 0.7 kg·m², 8 N·m, 100 Hz odometry,
//!    model 15 % off in J): slalom, figure eight, friction step, offset start, 30 % model
//!    error, low-friction patch.
//! 2. The vehicle × rate matrix: small, real-sized and heavy rovers at 50, 100 and 500 Hz
//!    with the default law, each law at 100 Hz, Sontag's formula through the config check.
//! 3. Issue 23's targets for law E (`wheel-friction`): the slalom at 0.8 m/s and a friction
//!    step against `lyapunov` and the default law, its estimates 10 s in against MuJoCo's
//!    joint friction (0.3 N·m Coulomb, 0.1 N·m·s/rad viscous per wheel), J from 0.2 to 10.
//! 4. `POST /v1/identify` on the small, real-sized and heavy rovers, against the rover eq. (1)
//!    sees there: the chassis with its wheels' mass and spin inertia.
#![allow(clippy::unwrap_used)] // a failed run is a loud one

#[path = "../tests/common/mod.rs"]
mod common;
#[path = "../tests/physics_rig/mod.rs"]
mod physics_rig;

use physics_rig::{Case, OFFSET_START, Run, drive};
use ugv_control::{Vehicle, WheelFriction};

/// The friction step: wheel friction ×3, this long after the arm (≈ into the path).
const STEP_S: f64 = 10.0;

/// The three rovers of the matrix: (name, m, J, per-wheel torque).
const ROVERS: [(&str, f64, f64, f64); 3] =
    [("small", 5.0, 0.2, 3.0), ("real-sized", 16.0, 0.7, 8.0), ("heavy", 60.0, 10.0, 40.0)];

fn line(label: &str, run: &Run, from: f64) {
    println!("{label:<34} {}", run.summary(from));
}

/// The time after the step until every 0.5 s window's RMS is back within twice the RMS of
/// the 5 s before it, s.
fn recovery_s(run: &Run) -> (f64, f64) {
    let before = run.rms_between(STEP_S - 5.0, STEP_S);
    let end = run.samples.last().map_or(STEP_S, |s| s.t);
    let windows = ((end - STEP_S) / 0.5).floor() as usize;
    let last_bad = (0..windows)
        .filter(|k| {
            run.rms_between(STEP_S + 0.5 * *k as f64, STEP_S + 0.5 * (*k + 1) as f64) > 2.0 * before
        })
        .max();
    (before, last_bad.map_or(0.0, |k| 0.5 * (k + 1) as f64))
}

fn refused_by_check(case: &Case) -> String {
    let file = common::temp_dir("bench-check").join("gateway.toml");
    std::fs::write(&file, physics_rig::config(case, common::free_udp_port())).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ugv-gateway"))
        .arg("--check-config")
        .arg(&file)
        .env("RUST_BACKTRACE", "0")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    if out.status.success() {
        "accepted".into()
    } else {
        // The innermost cause is the reason (the first line only names the file).
        let reason = text.lines().map(str::trim).rfind(|l| !l.is_empty());
        format!("refused: {}", reason.unwrap_or(""))
    }
}

#[tokio::main(flavor = "multi_thread")]
async fn main() {
    // `cargo bench` passes `--bench`; any other argument names the one part to run.
    let part = std::env::args().skip(1).find(|a| !a.starts_with("--"));
    let runs = |name: &str| part.as_deref().is_none_or(|p| p == name);
    if runs("targets") {
        targets().await;
    }
    if runs("matrix") {
        matrix().await;
    }
    if runs("friction") {
        friction().await;
    }
    if runs("identify") {
        identify().await;
    }
}

/// The (m, J) eq. (1) sees on the MuJoCo rover of `case`: `tests/physics/mujoco_rover.py`'s
/// wheels (0.3 kg, r = 0.127 m, 0.04 m wide, armature 0.002 kg·m², R = 0.25 m) add their mass,
/// their spin inertia J_w/r² each to m, and m_w R², their inertia across and J_w R²/r² to J.
fn mujoco_truth(case: &Case) -> (f64, f64) {
    let (m_w, r_w, width, armature, big_r) = (0.3, 0.127, 0.04, 0.002, 0.25);
    let spin = 0.5 * m_w * r_w * r_w + armature;
    let across = m_w * (3.0 * r_w * r_w + width * width) / 12.0;
    let m = case.mass_kg + 2.0 * m_w + 2.0 * spin / (r_w * r_w);
    let j = case.inertia_kg_m2
        + 2.0 * (m_w * big_r * big_r + across + spin * big_r * big_r / (r_w * r_w));
    (m, j)
}

async fn identify() {
    println!("== POST /v1/identify on MuJoCo (room 1.5 m), against the rover eq. (1) sees there");
    for (rover, m, j, torque) in ROVERS {
        let case = Case {
            mass_kg: m,
            inertia_kg_m2: j,
            torque_nm: torque,
            ..Case::real_sized("bench-identify", "slalom.json")
        };
        let port = common::free_udp_port();
        let sim = physics_rig::mujoco_rover(&case, port, (0.0, 0.0, 0.0), 60.0);
        let mut gw = common::Gateway::start_with_text(case.name, &physics_rig::config(&case, port));
        common::arm_when_ready(&gw, std::time::Duration::from_secs(10)).await;
        let body = r#"{"room_m": 1.5}"#;
        let wait = std::time::Duration::from_secs(90);
        let (status, r) = common::post_json_within(&gw, "/v1/identify", body, wait).await;
        gw.kill();
        let _ = sim.wait_with_output();
        if status != 200 {
            println!("{rover:<12} {status}: {}", r["detail"]);
            continue;
        }
        let (m_true, j_true) = mujoco_truth(&case);
        let value = |v: &serde_json::Value| v["value"].as_f64().unwrap();
        let percent = |ours: f64, truth: f64| 100.0 * (ours / truth - 1.0);
        println!(
            "{rover:<12} m {:.2} kg ({:+.0} % of {m_true:.2}), J {:.3} kg·m² ({:+.0} % of {j_true:.3}), \
             Coulomb R {:.3} L {:.3} N·m (joint 0.3), viscous R {:.3} L {:.3} N·m·s/rad (joint 0.1), {} intervals",
            value(&r["mass_kg"]),
            percent(value(&r["mass_kg"]), m_true),
            value(&r["inertia_kg_m2"]),
            percent(value(&r["inertia_kg_m2"]), j_true),
            value(&r["coulomb_nm"][0]),
            value(&r["coulomb_nm"][1]),
            value(&r["viscous_nm_s_per_rad"][0]),
            value(&r["viscous_nm_s_per_rad"][1]),
            r["samples"],
        );
    }
}

/// Law E's estimates over the samples from `t0` s on, averaged, against MuJoCo's friction
/// times `factor`, in words.
fn estimates_against_mujoco(run: &Run, t0: f64, t1: f64, factor: f64) -> String {
    let inside: Vec<WheelFriction> = run
        .samples
        .iter()
        .filter(|s| s.t >= t0 && s.t < t1)
        .filter_map(|s| s.wheel_friction)
        .collect();
    let n = inside.len().max(1) as f64;
    let mean = |f: &dyn Fn(&WheelFriction) -> f64| inside.iter().map(f).sum::<f64>() / n;
    let wheel_speed = 0.8 / Vehicle::PAPER.wheel_radius_m;
    let (c, b) = (0.3 * factor, 0.1 * factor);
    let percent = |ours: f64, truth: f64| 100.0 * (ours / truth - 1.0);
    let torque = mean(&|f| {
        (0..2).map(|w| f.coulomb_nm[w] + f.viscous_nm_s_per_rad[w] * wheel_speed).sum::<f64>()
    });
    format!(
        "{t0}–{t1} s: Coulomb R {:+.0} % L {:+.0} %, viscous R {:+.0} % L {:+.0} %, \
         both wheels' torque at 0.8 m/s {:+.1} %",
        percent(mean(&|f| f.coulomb_nm[0]), c),
        percent(mean(&|f| f.coulomb_nm[1]), c),
        percent(mean(&|f| f.viscous_nm_s_per_rad[0]), b),
        percent(mean(&|f| f.viscous_nm_s_per_rad[1]), b),
        percent(torque, 2.0 * (c + b * wheel_speed)),
    )
}

async fn friction() {
    println!("== law E (wheel-friction) against the paper's laws, real-sized rover, 100 Hz");
    for law in ["wheel-friction", "improved-ii", "lyapunov"] {
        let slalom = drive(&Case { law, ..Case::real_sized("bench-e", "slalom.json") }).await;
        line(&format!("slalom 0.8 m/s, {law}"), &slalom, 0.0);
        if law == "wheel-friction" {
            println!("  estimates {}", estimates_against_mujoco(&slalom, 10.0, 20.0, 1.0));
        }
        let step = Case {
            law,
            rover_args: &["--friction-step", "10", "2"],
            ..Case::real_sized("bench-e-step", "slalom.json")
        };
        let run = drive(&step).await;
        line(&format!("slalom, friction ×2 at 10 s, {law}"), &run, 0.0);
        let (before, recovery) = recovery_s(&run);
        println!(
            "  RMS {:.1} mm from the step on; pre-step {:.1} mm, back within 2× it {recovery:.1} s after",
            run.rms_between(STEP_S, 30.0) * 1e3,
            before * 1e3
        );
        if law == "wheel-friction" {
            for (t0, t1) in [(11.0, 13.0), (13.0, 25.0)] {
                println!("  estimates {}", estimates_against_mujoco(&run, t0, t1, 2.0));
            }
        }
    }
    for (rover, m, j, torque) in [ROVERS[0], ("J 10", 60.0, 10.0, 40.0)] {
        let case = Case {
            mass_kg: m,
            inertia_kg_m2: j,
            torque_nm: torque,
            law: "wheel-friction",
            ..Case::real_sized("bench-e-rovers", "slalom.json")
        };
        let label = format!("{rover} J {j}, wheel-friction");
        match refused_by_check(&case) {
            verdict if verdict != "accepted" => println!("{label:<34} {verdict}"),
            _ => {
                let run = drive(&case).await;
                line(&label, &run, 0.0);
                println!("  estimates {}", estimates_against_mujoco(&run, 10.0, 20.0, 1.0));
            }
        }
    }
}

async fn targets() {
    println!("== default law (improved-ii), real-sized rover, 100 Hz odometry");
    for path in ["slalom.json", "figure-eight.json"] {
        let run = drive(&Case::real_sized("bench-target", path)).await;
        line(path, &run, 0.0);
    }
    let step = Case {
        rover_args: &["--friction-step", "10", "3"],
        ..Case::real_sized("bench-step", "slalom.json")
    };
    let run = drive(&step).await;
    line("slalom, friction ×3 at 10 s", &run, 0.0);
    let (before, recovery) = recovery_s(&run);
    println!(
        "  pre-step RMS {:.1} mm; back within 2× it {recovery:.1} s after the step",
        before * 1e3
    );
    let offset =
        Case { start_offset: OFFSET_START, ..Case::real_sized("bench-offset", "slalom.json") };
    let run = drive(&offset).await;
    line("slalom, 0.3 m / 20° offset start", &run, 5.0);
    match run.settled_below(0.02) {
        Some(t) => println!("  below 2 cm for good from {t:.2} s into the path"),
        None => println!("  never below 2 cm for good"),
    }
    let wrong = Case { model_error: (0.7, 1.3), ..Case::real_sized("bench-model", "slalom.json") };
    line("slalom, model m −30 %, J +30 %", &drive(&wrong).await, 0.0);
    let patch = Case {
        rover_args: &["--patch", "4", "6", "-2", "2", "0.3"],
        ..Case::real_sized("bench-patch", "slalom.json")
    };
    line("slalom, μ 0.3 patch at x 4–6 m", &drive(&patch).await, 0.0);
}

async fn matrix() {
    println!("== vehicle × rate matrix, figure eight (errors from 5 s on)");
    for (rover, m, j, torque) in ROVERS {
        for hz in [50.0, 100.0, 500.0] {
            for law in ["improved-ii", "ii", "lyapunov", "sontag"] {
                if law != "improved-ii" && hz != 100.0 {
                    continue;
                }
                let case = Case {
                    mass_kg: m,
                    inertia_kg_m2: j,
                    torque_nm: torque,
                    odom_hz: hz,
                    law,
                    ..Case::real_sized("bench-matrix", "figure-eight.json")
                };
                let label = format!("{rover} J {j} @ {hz} Hz, {law}");
                match refused_by_check(&case) {
                    verdict if verdict != "accepted" => println!("{label:<34} {verdict}"),
                    _ => line(&label, &drive(&case).await, 5.0),
                }
            }
        }
    }
}
