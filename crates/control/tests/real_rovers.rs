//! Every law on realistic vehicles, sampled as on a vehicle (state at 50–1000 Hz, torque
//! held, clipped and lagging): either the stability check of `ugv_control::stability`
//! refuses the combination, or the run tracks without diverging. The default law and law E
//! with gains derived from loop bandwidths are refused nowhere. The rovers' wheels have
//! Coulomb and viscous friction beside the lumped uncertainty.
#![allow(clippy::unwrap_used)] // tests fail loudly on a broken invariant

use ugv_control::reference::{Generator, PaperReference, Pose};
use ugv_control::sampled_run::{self, Rover};
use ugv_control::{
    ControlLaw, Controller, Disturbance, Gains, Law, State, Tuning, Vehicle, WheelFriction,
    stability,
};

/// Small to heavy: (m kg, J kg·m², per-wheel torque N·m).
const ROVERS: [(f64, f64, f64); 5] =
    [(2.0, 0.05, 1.5), (5.0, 0.2, 3.0), (16.0, 0.7, 8.0), (60.0, 3.0, 30.0), (200.0, 20.0, 100.0)];
const RATES_HZ: [f64; 4] = [50.0, 100.0, 500.0, 1000.0];

/// configs/sim.toml's `[control.tuning]`.
const TUNING: Tuning = Tuning {
    kinematic_bandwidth_radps: 3.0,
    design_speed_mps: 0.9,
    velocity_bandwidth_radps: 20.0,
    estimator_time_constant_s: 0.25,
};

/// The highest speed of the runs, m/s (the sine path's 1 m/s and its catch-up).
const MAX_SPEED_MPS: f64 = 1.5;

/// Gearbox-like friction for a motor of `torque` N·m, uneven between the wheels.
fn friction(torque: f64) -> WheelFriction {
    WheelFriction {
        coulomb_nm: [0.03 * torque, 0.045 * torque],
        viscous_nm_s_per_rad: [0.002 * torque, 0.003 * torque],
    }
}

fn vehicle(m: f64, j: f64) -> Vehicle {
    Vehicle { mass_kg: m, inertia_kg_m2: j, ..Vehicle::PAPER }
}

struct Outcome {
    finite: bool,
    rms_position_m: f64,
    max_yaw_rate: f64,
    saturated_share: f64,
}

/// The sine path at 1 m/s from a 0.3 m / 20° offset start, 20 s; errors over t ≥ 10 s.
fn drive(truth: Vehicle, torque: f64, law: ControlLaw, rate_hz: f64) -> Outcome {
    let rover = Rover {
        vehicle: truth,
        disturbance: Disturbance::constant([-0.3 * truth.mass_kg, -0.05 * truth.inertia_kg_m2]),
        max_wheel_torque_nm: torque,
        motor_lag_s: 0.003,
        wheel_friction: friction(torque),
        wheel_friction_step: None,
    };
    let mut controller = Controller::new(law, [0.0, 0.0]);
    let mut reference = Generator::new(PaperReference::Sine, 0.0, Pose::default());
    let start = State { x: -0.2, y: 0.22, theta: 20f64.to_radians(), v: 0.0, omega: 0.0 };
    let (mut sum, mut n, mut sat, mut all, mut finite, mut max_w) = (0.0, 0, 0, 0, true, 0.0f64);
    sampled_run::run(&mut controller, &rover, &mut reference, start, 1.0 / rate_hz, 20.0, |s| {
        finite &= s.output.is_finite();
        max_w = max_w.max(s.state.omega.abs());
        all += 1;
        sat += usize::from(s.saturated);
        if s.t >= 10.0 {
            let k = &s.output.kinematic;
            sum += k.xe * k.xe + k.ye * k.ye;
            n += 1;
        }
    });
    Outcome {
        finite,
        rms_position_m: (sum / n.max(1) as f64).sqrt(),
        max_yaw_rate: max_w,
        saturated_share: sat as f64 / all as f64,
    }
}

#[test]
fn every_law_is_refused_or_tracks_across_vehicles_and_state_rates() {
    let mut refused = Vec::new();
    for (m, j, torque) in ROVERS {
        let v = vehicle(m, j);
        for rate in RATES_HZ {
            for law in Law::EVERY {
                let control = ControlLaw::new(v, TUNING.gains(&v), law).unwrap();
                let worst = stability::worst(&control, 1.0 / rate, MAX_SPEED_MPS);
                if !worst.stable() {
                    assert!(
                        law != Law::ImprovedIi && law != Law::WheelFriction,
                        "{law:?} refused at {m} kg, {j} kg·m², {rate} Hz: {worst:?}"
                    );
                    refused.push((law, m, rate));
                    continue;
                }
                let o = drive(v, torque, control, rate);
                let case = format!("{law:?} at {m} kg, {j} kg·m², {rate} Hz");
                assert!(
                    o.finite && o.max_yaw_rate < 6.0,
                    "{case}: diverged (|ω| up to {})",
                    o.max_yaw_rate
                );
                assert!(
                    o.rms_position_m < 0.03,
                    "{case}: RMS position error {} m",
                    o.rms_position_m
                );
                assert!(
                    o.saturated_share < 0.05,
                    "{case}: saturated {:.0} %",
                    100.0 * o.saturated_share
                );
            }
        }
    }
    // Only Sontag's formula, whose yaw-rate gain b² no gain of ours sets, is refused.
    assert!(refused.iter().all(|(law, ..)| *law == Law::Sontag), "{refused:?}");
}

#[test]
fn the_default_law_tolerates_a_30_percent_model_error() {
    for (m, j, torque) in ROVERS {
        let model = vehicle(m, j);
        for scale in [0.7, 1.3] {
            let truth = vehicle(m * scale, j * scale);
            let law = ControlLaw::new(model, TUNING.gains(&model), Law::ImprovedIi).unwrap();
            let o = drive(truth, torque, law, 100.0);
            assert!(o.finite && o.rms_position_m < 0.03, "{m} kg ×{scale}: {} m", o.rms_position_m);
        }
    }
}

#[test]
fn the_paper_gains_on_a_light_rover_are_refused_where_their_loop_would_ring() {
    // The rover: J = 0.7 kg·m² at 100 Hz. σ2ρ2/J² = 306 s⁻¹ makes the exact update
    // deadbeat; with a period of delay that rings, so the check refuses it.
    let v = vehicle(16.0, 0.7);
    let paper = ControlLaw::new(v, Gains::FITTED, Law::ImprovedIi).unwrap();
    let worst = stability::worst(&paper, 0.01, MAX_SPEED_MPS);
    assert!(!worst.stable() && worst.name.starts_with("yaw-rate"), "{worst:?}");
    // It no longer diverges without that delay, though: the exact update is a contraction.
    let o = drive(v, 8.0, paper, 100.0);
    assert!(o.finite && o.max_yaw_rate < 6.0, "|ω| up to {}", o.max_yaw_rate);
}
