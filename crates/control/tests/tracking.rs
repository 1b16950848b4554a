//! Closed-loop behaviour of the paper's scenarios: the improved I&I law tracks every
//! reference and converges its estimates; the baselines track but do not converge their
//! parameters; the friction step is recovered; RK4 is fourth order on the whole loop; the
//! real-time tick path (ZOH torque, Euler adaptation) tracks too.
#![allow(clippy::unwrap_used)] // tests fail loudly on a broken invariant

mod common;

use common::{paper_loop, pose_error, run_keep};
use ugv_control::closed_loop::LoopState;
use ugv_control::integrate::rk4_step;
use ugv_control::metrics::{Accumulator, Settling};
use ugv_control::reference::{Generator, PaperReference, SpiralReading};
use ugv_control::simulate;
use ugv_control::{ControlLaw, Controller, Disturbance, Gains, Law, State, Vehicle, plant};

const SPIRAL: PaperReference = PaperReference::Spiral(SpiralReading::S3);
const TAU_D: [f64; 2] = [5.0, 5.0];

#[test]
fn improved_ii_tracks_all_four_references_by_20_s() {
    let refs = [PaperReference::Line, PaperReference::Sine, PaperReference::Circle, SPIRAL];
    for r in refs {
        let sys = paper_loop(Law::ImprovedIi, Gains::FITTED, r);
        let steps = run_keep(&sys, LoopState::TABLE3, 1e-3, 30.0, 10);
        let worst = steps.iter().filter(|s| s.t >= 20.0).map(pose_error).fold(0.0, f64::max);
        assert!(worst < 1e-3, "{r:?}: max(|xe|, |ye|, |θe|) = {worst:e} over t ≥ 20 s");
        let early = steps.iter().map(pose_error).fold(0.0, f64::max);
        assert!(early > 0.1, "{r:?}: the run must start off the reference ({early})");
    }
}

fn final_errors(law: Law) -> [f64; 2] {
    let sys = paper_loop(law, Gains::FITTED, SPIRAL);
    let end = simulate::run(&sys, LoopState::TABLE3, 1e-4, 50.0, |_| {}).unwrap();
    let (out, _) = sys.evaluate(50.0, &end.to_array());
    out.estimation_error(TAU_D)
}

#[test]
fn improved_ii_converges_its_estimates_on_the_spiral() {
    let [xi1, xi2] = final_errors(Law::ImprovedIi);
    assert!(xi2.abs() < 1e-12, "|ξ2(50)| = {xi2:e}");
    assert!(xi1.abs() < 1e-4, "|ξ1(50)| = {xi1:e}");
}

#[test]
fn baselines_do_not_converge_their_parameters() {
    for law in [Law::Lyapunov, Law::Sontag] {
        let e = final_errors(law);
        assert!(e[0].abs() > 1.0 && e[1].abs() > 1.0, "{law:?}: final |τ̂ − τd| = {e:?}");
    }
}

#[test]
fn friction_step_is_recovered() {
    let mut sys = paper_loop(Law::ImprovedIi, Gains::FITTED, SPIRAL);
    sys.disturbance = Disturbance { before: TAU_D, step: Some((10.0, [60.0, 60.0])) };
    let mut metrics = Accumulator::new(2.0, Some(Settling { step_time: 10.0, tolerance: 1e-3 }));
    let mut kick = 0.0_f64;
    let mut last = None;
    simulate::run(&sys, LoopState::TABLE3, 1e-4, 50.0, |s| {
        metrics.observe(s);
        if s.t > 10.0 {
            kick = kick.max(pose_error(s));
        }
        last = Some(*s);
    })
    .unwrap();
    let m = metrics.finish();
    let settle = m.settling_time.expect("errors settle again after the step");
    assert!(kick > 1e-3, "the step must disturb the loop (peak {kick:e})");
    assert!(settle > 0.0 && settle < 10.0, "settling time {settle} s");
    let est = last.unwrap().output.estimate;
    assert!((est[0] - 60.0).abs() < 1e-3 && (est[1] - 60.0).abs() < 1e-6, "estimates {est:?}");
}

#[test]
fn rk4_is_fourth_order_on_the_closed_loop() {
    let sys = paper_loop(Law::ImprovedIi, Gains::FITTED, SPIRAL);
    let end = |dt: f64| simulate::run(&sys, LoopState::TABLE3, dt, 10.0, |_| {}).unwrap();
    let reference = end(1e-3 / 16.0).to_array();
    let error = |dt: f64| {
        let y = end(dt).to_array();
        y.iter().zip(&reference).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
    };
    let (coarse, fine) = (error(0.01), error(0.005));
    let ratio = coarse / fine;
    assert!((13.0..19.0).contains(&ratio), "errors {coarse:e} → {fine:e}, ratio {ratio}");
}

#[test]
fn real_time_ticks_track_the_spiral_at_500_hz() {
    let law = ControlLaw::new(Vehicle::PAPER, Gains::FITTED, Law::ImprovedIi).unwrap();
    let init = LoopState::TABLE3;
    let mut controller = Controller::new(law, init.adaptive);
    let mut reference = Generator::new(SPIRAL, 0.0, init.reference);
    let mut state = init.plant;
    let dt = 1.0 / 500.0;
    let mut worst_late = 0.0_f64;
    for i in 0..(30 * 500) {
        let out = controller.tick(&state, &reference.sample(), dt);
        assert!(out.is_finite());
        let t = i as f64 * dt;
        if t >= 20.0 {
            let k = &out.kinematic;
            worst_late = worst_late.max(k.xe.abs().max(k.ye.abs()));
        }
        let held = plant::HeldInputs {
            vehicle: Vehicle::PAPER,
            tau: out.tau,
            tau_d: TAU_D,
            wheel_friction: ugv_control::WheelFriction::NONE,
        };
        state = State::from_array(rk4_step(&held, t, &state.to_array(), dt));
        reference.advance(dt);
    }
    assert!(worst_late < 1e-2, "position error {worst_late:e} m after 20 s");
    let e = controller.estimate();
    let err = [e[0] - TAU_D[0], e[1] - TAU_D[1]];
    assert!(err[0].abs() < 0.1 && err[1].abs() < 0.1, "estimates off by {err:?}");
}
