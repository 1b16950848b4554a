//! Law E on a rover whose wheels lose Coulomb and viscous torque, sampled as on a vehicle
//! (the real-sized rover: 100 Hz state, torque held, clipped to 8 N·m, 10 ms motor
//! lag), driving a speed and turn sweep: its estimates find each wheel's friction while it
//! tracks and follow a step of it, and it tracks that step far better than the paper's laws,
//! which see friction only through the lumped τd.
#![allow(clippy::unwrap_used)] // tests fail loudly on a broken invariant

use ugv_control::reference::{Generator, Inputs, Pose};
use ugv_control::sampled_run::{self, Rover};
use ugv_control::{
    ControlLaw, Controller, Disturbance, Law, State, Tuning, Vehicle, WheelFriction,
};

/// configs/sim.toml's `[control.tuning]`.
const TUNING: Tuning = Tuning {
    kinematic_bandwidth_radps: 3.0,
    design_speed_mps: 0.9,
    velocity_bandwidth_radps: 20.0,
    estimator_time_constant_s: 0.25,
};

const ROVER: Vehicle = Vehicle { mass_kg: 16.0, inertia_kg_m2: 0.7, ..Vehicle::PAPER };

/// Uneven between the wheels, as worn gearboxes are.
const FRICTION: WheelFriction =
    WheelFriction { coulomb_nm: [0.3, 0.45], viscous_nm_s_per_rad: [0.02, 0.03] };

/// The Coulomb friction doubled at t = 10 s.
const STEPPED: WheelFriction = WheelFriction { coulomb_nm: [0.6, 0.9], ..FRICTION };

/// A slope-like lumped uncertainty (τd1, τd2) besides the friction, N·m.
const LUMPED: [f64; 2] = [-1.0, 0.05];

struct Sample {
    t: f64,
    state: State,
    estimate: WheelFriction,
}

struct Run {
    samples: Vec<Sample>,
    /// RMS position error over t ≥ 10 s, m.
    rms_after_10_s: f64,
}

/// 0.2–1 m/s and ±0.4 rad/s, so that both wheels' speeds sweep 1–9 rad/s.
fn sweep(t: f64) -> Inputs {
    Inputs {
        v: 0.6 + 0.4 * (0.8 * t).sin(),
        omega: 0.4 * (0.5 * t).sin(),
        dv: 0.32 * (0.8 * t).cos(),
        domega: 0.2 * (0.5 * t).cos(),
    }
}

fn drive(law: Law, lumped: [f64; 2], step: Option<(f64, WheelFriction)>) -> Run {
    let rover = Rover {
        vehicle: ROVER,
        disturbance: Disturbance::constant(lumped),
        max_wheel_torque_nm: 8.0,
        motor_lag_s: 0.01,
        wheel_friction: FRICTION,
        wheel_friction_step: step,
    };
    let law = ControlLaw::new(ROVER, TUNING.gains(&ROVER), law).unwrap();
    let mut controller = Controller::new(law, [0.0, 0.0]);
    let mut reference = Generator::new(sweep, 0.0, Pose::default());
    let (mut samples, mut sum, mut n) = (Vec::new(), 0.0, 0);
    sampled_run::run(&mut controller, &rover, &mut reference, State::default(), 0.01, 20.0, |s| {
        assert!(s.output.is_finite(), "diverged at {} s", s.t);
        // (None with the paper's laws.)
        let estimate = s.output.wheel_friction.unwrap_or_default();
        samples.push(Sample { t: s.t, state: s.state, estimate });
        if s.t >= 10.0 {
            let k = &s.output.kinematic;
            sum += k.xe * k.xe + k.ye * k.ye;
            n += 1;
        }
    });
    Run { samples, rms_after_10_s: (sum / n as f64).sqrt() }
}

/// The RMS and the worst relative error of each wheel's estimated friction torque at the
/// speed it turns at, against `truth`, over the samples from `from` s on.
fn torque_error(run: &Run, truth: &WheelFriction, from: f64) -> (f64, f64) {
    let at = |f: &WheelFriction, s: &State| f.wheel_torques(&ROVER, s, 0.01);
    let errors: Vec<f64> = run
        .samples
        .iter()
        .filter(|s| s.t >= from)
        .flat_map(|s| {
            let (e, t) = (at(&s.estimate, &s.state), at(truth, &s.state));
            [(e[0] - t[0]).abs() / t[0].abs(), (e[1] - t[1]).abs() / t[1].abs()]
        })
        .collect();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    (rms, errors.iter().copied().fold(0.0, f64::max))
}

#[test]
fn the_estimates_find_each_wheels_friction_while_tracking() {
    for (lumped, limits) in [([0.0, 0.0], (0.03, 0.05)), (LUMPED, (0.12, 0.2))] {
        let run = drive(Law::WheelFriction, lumped, None);
        assert!(run.rms_after_10_s < 0.002, "RMS {} m", run.rms_after_10_s);
        // Each wheel's Coulomb friction within 20 % after 10 s; the viscous part trades with it
        // wherever the speed varies little, but the torque they add up to is within 10 %.
        for s in run.samples.iter().filter(|s| s.t >= 10.0) {
            for wheel in 0..2 {
                let (e, t) = (s.estimate.coulomb_nm[wheel], FRICTION.coulomb_nm[wheel]);
                assert!(
                    (e - t).abs() < 0.2 * t,
                    "t = {} s, wheel {wheel}: {e} N·m, truth {t}",
                    s.t
                );
            }
        }
        let (rms, worst) = torque_error(&run, &FRICTION, 10.0);
        println!(
            "{lumped:?}: friction torque after 10 s: RMS {:.1} %, worst {:.1} %",
            100.0 * rms,
            100.0 * worst
        );
        assert!(
            rms < limits.0 && worst < limits.1,
            "friction torque off by {rms} RMS, {worst} at worst"
        );
    }
}

#[test]
fn the_estimates_follow_a_friction_step_within_3_s() {
    let run = drive(Law::WheelFriction, LUMPED, Some((10.0, STEPPED)));
    let (rms, worst) = torque_error(&run, &STEPPED, 13.0);
    println!(
        "friction torque 3 s after the step: RMS {:.1} %, worst {:.1} %",
        100.0 * rms,
        100.0 * worst
    );
    assert!(rms < 0.1 && worst < 0.2, "off by {rms} RMS, {worst} at worst 3 s after the step");
    let before = run.samples.iter().find(|s| s.t >= 9.99).unwrap().estimate;
    let after = run.samples.last().unwrap().estimate;
    assert!(after.coulomb_nm.iter().zip(before.coulomb_nm).all(|(a, b)| *a > 1.3 * b));
}

#[test]
fn it_tracks_a_friction_step_better_than_the_papers_laws() {
    let wheel_friction = drive(Law::WheelFriction, LUMPED, Some((10.0, STEPPED))).rms_after_10_s;
    for law in [Law::Lyapunov, Law::ImprovedIi] {
        let paper = drive(law, LUMPED, Some((10.0, STEPPED))).rms_after_10_s;
        assert!(
            wheel_friction < paper / 5.0,
            "{law:?}: {paper} m, law E: {wheel_friction} m after the step"
        );
    }
}
