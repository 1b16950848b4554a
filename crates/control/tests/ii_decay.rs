//! Eq. (20) along simulated runs of law B: ξ2(t) = ξ2(0)·exp(−σ2ρ2 t/J²) exactly,
//! ξ1(t) = ξ1(0)·exp(−∫σ1ρ1 cos²θ/m² dt), and ξ1 freezes while cos θ = 0.
#![allow(clippy::unwrap_used)] // tests fail loudly on a broken invariant

mod common;

use common::{paper_loop, run_keep};
use ugv_control::closed_loop::{ClosedLoop, DIM, LoopState};
use ugv_control::integrate::{Ode, rk4_step};
use ugv_control::reference::{Inputs, PaperReference, Pose, SpiralReading};
use ugv_control::{ControlLaw, Disturbance, Gains, Law, State, Vehicle};

const SPIRAL: PaperReference = PaperReference::Spiral(SpiralReading::S3);

#[test]
fn xi2_decays_exactly_exponentially() {
    let g = Gains::FITTED;
    let sys = paper_loop(Law::Ii, g, SPIRAL);
    let rate = g.sigma2 * g.rho2 / Vehicle::PAPER.inertia_kg_m2.powi(2);
    let steps = run_keep(&sys, LoopState::TABLE3, 1e-3, 50.0, 100);
    let xi2_0 = steps[0].output.estimation_error([5.0, 5.0])[1];
    assert_eq!(xi2_0, 5.0, "τ̂est2(0) = 10 against τd2 = 5");
    for s in &steps {
        let xi2 = s.output.estimation_error([5.0, 5.0])[1];
        let exact = xi2_0 * (-rate * s.t).exp();
        if s.t <= 15.0 {
            let rel = (xi2 - exact).abs() / exact;
            assert!(rel < 1e-8, "t = {}: ξ2 = {xi2:e}, exact {exact:e}, relative {rel:e}", s.t);
        }
        // Past that, ξ2 is below the rounding of τ̂n2 + σ2ρ2ω/J − τd2 (~1e-15 N·m).
        assert!((xi2 - exact).abs() < 1e-13, "t = {}: ξ2 = {xi2:e}, exact {exact:e}", s.t);
    }
}

/// The law-B closed loop augmented with q̇ = σ1ρ1 cos²θ/m², so that RK4 integrates the
/// exponent of ξ1 to the same accuracy as the loop.
struct WithExponent(ClosedLoop<PaperReference>);

impl Ode<{ DIM + 1 }> for WithExponent {
    fn rate(&self, t: f64, y: &[f64; DIM + 1]) -> [f64; DIM + 1] {
        let inner: [f64; DIM] = std::array::from_fn(|i| y[i]);
        let f = self.0.rate(t, &inner);
        let g = self.0.law.gains();
        let c = g.sigma1 * g.rho1 / self.0.law.vehicle().mass_kg.powi(2);
        std::array::from_fn(|i| if i < DIM { f[i] } else { c * y[2].cos().powi(2) })
    }
}

fn xi1(sys: &ClosedLoop<PaperReference>, t: f64, y: &[f64; DIM + 1]) -> f64 {
    let inner: [f64; DIM] = std::array::from_fn(|i| y[i]);
    sys.evaluate(t, &inner).0.estimation_error(sys.disturbance.at(t))[0]
}

#[test]
fn xi1_follows_the_integrated_excitation() {
    let aug = WithExponent(paper_loop(Law::Ii, Gains::FITTED, SPIRAL));
    let mut y = [0.0; DIM + 1];
    y[..DIM].copy_from_slice(&LoopState::TABLE3.to_array());
    let xi1_0 = xi1(&aug.0, 0.0, &y);
    let dt = 2.5e-4;
    let mut checked = 0;
    for i in 0..120_000 {
        let t = i as f64 * dt;
        if i % 2000 == 0 {
            let predicted = xi1_0 * (-y[DIM]).exp();
            let actual = xi1(&aug.0, t, &y);
            let rel = (actual - predicted).abs() / predicted.abs();
            assert!(rel < 1e-8, "t = {t}: ξ1 = {actual:e}, predicted {predicted:e}");
            checked += 1;
        }
        y = rk4_step(&aug, t, &y, dt);
    }
    assert!(y[DIM] > 5.0, "the spiral excites ξ1: exponent {} after 30 s", y[DIM]);
    assert_eq!(checked, 60);
}

#[test]
fn xi1_freezes_while_heading_north() {
    // A straight line due north (θr = π/2, vr = 1), the vehicle on it with exact ξ2 = 0, so
    // ω stays 0 and cos θ = 0: ξ1 must not move, while ξ2 = 0 stays 0.
    let north = |_t: f64| Inputs { v: 1.0, ..Inputs::default() };
    let sys = ClosedLoop {
        law: ControlLaw::new(Vehicle::PAPER, Gains::FITTED, Law::Ii).unwrap(),
        reference: north,
        disturbance: Disturbance::constant([5.0, 5.0]),
    };
    let heading = std::f64::consts::FRAC_PI_2;
    let start = LoopState {
        plant: State { x: 0.0, y: 0.0, theta: heading, v: 0.5, omega: 0.0 },
        reference: Pose { x: 0.0, y: 0.0, theta: heading },
        adaptive: [10.0, 5.0],
    };
    let mut xi1s = Vec::new();
    ugv_control::simulate::run(&sys, start, 1e-3, 10.0, |s| {
        xi1s.push(s.output.estimation_error([5.0, 5.0])[0]);
    })
    .unwrap();
    let (first, last) = (xi1s[0], *xi1s.last().unwrap());
    assert!((first - 5.0).abs() < 1e-12, "ξ1(0) = {first}");
    assert!((last - first).abs() < 1e-12, "ξ1 moved from {first} to {last} with cos θ = 0");

    // The same start heading east decays ξ1.
    let east = LoopState {
        plant: State { theta: 0.0, ..start.plant },
        reference: Pose { theta: 0.0, ..start.reference },
        ..start
    };
    let mut last_east = 0.0;
    ugv_control::simulate::run(&sys, east, 1e-3, 10.0, |s| {
        last_east = s.output.estimation_error([5.0, 5.0])[0];
    })
    .unwrap();
    assert!(last_east.abs() < 0.5 * first, "heading east ξ1 must decay: {last_east}");
}
