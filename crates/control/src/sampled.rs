//! The dual loop on a real vehicle: one update per state sample, stable at any sample period.
//!
//! Between two samples k and k+1, T apart, the vehicle ran under the torque u that was
//! applied (zero-order hold). Each tick first learns from that interval, then evaluates the
//! law (eqs. 13, 28, 31 or Sontag's formula) with the updated estimate.
//!
//! **I&I laws (B, C).** Along eq. (1) the I&I estimate τ̂est = τ̂n + σ α obeys
//! dτ̂est,i/dt = Γi φi (yi − φi τ̂est,i) with Γi = σi ρi, y1 = v̇ − a τ1, y2 = ω̇ − b τ2
//! (the ∂α/∂θ terms cancel): a gradient estimator of y = φ τd. Over the interval, y is
//! measured as Δv/T − a u1 and Δω/T − b u2 (the torque *applied*, so a clipped torque does
//! not wind the estimate up), and the update is the exact solution for φ held over T:
//! τ̂est += gi φi (yi − φi τ̂est,i), gi = (1 − e^(−Γi φi² T)) / φi², so that
//! ξ⁺ = e^(−Γi φi² T) ξ: eq. (20) sampled exactly, a contraction for every T, and
//! gi → Γi T as T → 0 (the paper's continuous law). Forward Euler instead multiplies ξ by
//! 1 − Γi φi² T, which diverges once T > 2 J² / (σ2 ρ2): 33 ms for the paper's J = 15 kg·m²,
//! 6.5 ms for J = 0.7, 0.07 ms for J = 0.05. The improved law's −μ ve φ1, −μ ωe φ2 of
//! eq. (31) are integrated over the same effective interval gi / Γi ≤ T.
//!
//! **Gradient laws (A, D).** τ̂̇d = −γ ve φ (eq. 13) integrated by Euler over T.
//!
//! **Wheel friction (E).** The resistive torque over the interval is measured as
//! y = u − (Δv/(aT), Δω/(bT)) and the estimate of θ = [τd, friction] takes the backward-Euler
//! step of ξ̇ = −Γ Mᵀ W M ξ on it, a contraction at every T, with M at the interval's mean
//! state, plus the cross term over T.
//!
//! The gradient terms stop while the applied torque differs from the law's (saturation or
//! slew limit: their Lyapunov argument assumes the law's torque acted), and every estimate
//! is projected onto |τ̂i| ≤ bound i. `crates/control/docs/discrete-control.md` derives the stability bound
//! that [`crate::stability`] checks.

use libm::{cos, expm1};

use crate::adaptive::{
    ControlLaw, Interval, Law, Output, learn_wheel_friction, parameters, regressor, split,
};
use crate::demand::DemandLimits;
use crate::plant::State;
use crate::reference::Sample;
use crate::wheel_friction::WheelFriction;

/// What the controller keeps of the previous state sample.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Previous {
    state: State,
    /// (ve, ωe) at that sample.
    velocity_errors: [f64; 2],
    /// The law's generalised torque at that sample.
    computed: [f64; 2],
    /// The torque applied since (the law's unless [`Controller::applied`] said otherwise).
    applied: [f64; 2],
}

/// A control law with its estimates, updated once per state sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    law: ControlLaw,
    initial: [f64; 2],
    /// The estimate of (τd1, τd2); None until the first sample (an I&I estimate starts at
    /// τ̂n(0) + σ α of that sample).
    estimate: Option<[f64; 2]>,
    /// Law E's estimate of the wheels' friction (none for the paper's laws).
    wheels: WheelFriction,
    bounds: [f64; 2],
    demand: DemandLimits,
    previous: Option<Previous>,
}

/// (1 − e^(−x)) / x, exact near 0.
fn relative_gain(x: f64) -> f64 {
    if x > 1e-12 { -expm1(-x) / x } else { 1.0 }
}

impl Controller {
    /// A controller whose adaptive states start at `initial` (τ̂d(0) for A and D,
    /// τ̂n(0) for B and C; Table 3 uses 10, 10), N·m, with unbounded estimates.
    pub fn new(law: ControlLaw, initial: [f64; 2]) -> Self {
        Controller {
            law,
            initial,
            estimate: None,
            wheels: WheelFriction::NONE,
            bounds: [f64::INFINITY; 2],
            demand: DemandLimits::NONE,
            previous: None,
        }
    }

    /// The same controller with its estimates projected onto |τ̂i| ≤ `bounds[i]`, N·m.
    pub fn with_bounds(self, bounds: [f64; 2]) -> Self {
        Controller { bounds, ..self }
    }

    /// Shapes the kinematic loop's demands to `limits` from the next tick on
    /// ([`crate::demand`]; [`DemandLimits::NONE`] at first).
    pub fn limit_demands(&mut self, limits: DemandLimits) {
        self.demand = limits;
    }

    /// The law this controller runs.
    pub fn law(&self) -> &ControlLaw {
        &self.law
    }

    /// Runs `law` from the next tick on, keeping what was learnt (a gain change is not a
    /// new run).
    pub fn retune(&mut self, law: ControlLaw) {
        self.law = law;
    }

    /// The current estimate of (τd1, τd2), N·m (the initial one before the first tick).
    pub fn estimate(&self) -> [f64; 2] {
        self.estimate.unwrap_or(self.initial)
    }

    /// Law E's current estimate of the wheels' friction (none for the paper's laws).
    pub fn wheel_friction(&self) -> WheelFriction {
        self.wheels
    }

    /// Whether an estimate sits on its bound (a sign that the loop is diverging).
    pub fn at_bound(&self) -> bool {
        self.estimate().iter().zip(&self.bounds).any(|(e, b)| e.abs() >= *b)
    }

    /// The generalised torque (τ1, τ2) that really acted since the last tick, when it is
    /// not the law's own (clipped or slew-limited), N·m.
    pub fn applied(&mut self, tau: [f64; 2]) {
        if let Some(p) = &mut self.previous {
            p.applied = tau;
        }
    }

    /// One tick on a new state sample, `dt` s after the previous one: learns from the
    /// interval, then evaluates the law. A non-finite output or dt learns nothing, so one
    /// bad sample cannot poison the estimates; the caller sees it through
    /// [`Output::is_finite`].
    pub fn tick(&mut self, state: &State, r: &Sample, dt: f64) -> Output {
        let tuning = self.law.tuning_terms(state);
        let (estimate, wheels) = match (self.estimate, self.previous) {
            (Some(e), Some(p)) if dt.is_finite() && dt > 0.0 => self.learn(e, &p, state, dt),
            (Some(e), _) => (e, self.wheels),
            (None, _) => ([self.initial[0] + tuning[0], self.initial[1] + tuning[1]], self.wheels),
        };
        let adaptive = [estimate[0] - tuning[0], estimate[1] - tuning[1]];
        let out = self.law.evaluate_within(state, r, adaptive, &wheels, &self.demand);
        if out.is_finite() && estimate.iter().all(|e| e.is_finite()) {
            self.estimate = Some(estimate);
            self.wheels = wheels;
            self.previous = Some(Previous {
                state: *state,
                velocity_errors: [out.ve, out.omega_e],
                computed: out.tau,
                applied: out.tau,
            });
        } else {
            self.previous = None;
        }
        out
    }

    /// The estimates after the interval from `p` to `now`, T = `dt` s.
    fn learn(
        &self,
        estimate: [f64; 2],
        p: &Previous,
        now: &State,
        dt: f64,
    ) -> ([f64; 2], WheelFriction) {
        let limited = p.applied.iter().zip(&p.computed).any(|(a, c)| (a - c).abs() > 1e-9);
        if self.law.law() == Law::WheelFriction {
            return self.learn_wheel_friction(estimate, p, now, dt, limited);
        }
        (self.learn_lumped(estimate, p, now, dt, limited), self.wheels)
    }

    /// Law E's step over the interval.
    fn learn_wheel_friction(
        &self,
        estimate: [f64; 2],
        p: &Previous,
        now: &State,
        dt: f64,
        limited: bool,
    ) -> ([f64; 2], WheelFriction) {
        let (g, d, vehicle) = (self.law.gains(), self.law.dynamics(), self.law.vehicle());
        let mean = State::from_array(core::array::from_fn(|i| {
            0.5 * (p.state.to_array()[i] + now.to_array()[i])
        }));
        let measured = [
            p.applied[0] - (now.v - p.state.v) / dt * d.inv_a,
            p.applied[1] - (now.omega - p.state.omega) / dt * d.inv_b,
        ];
        let interval = Interval {
            regressor: regressor(vehicle, &mean, cos(mean.theta), g.friction.sign_smoothing_radps),
            measured,
            errors: (!limited).then_some(p.velocity_errors),
            dt,
        };
        let next = learn_wheel_friction(&self.law, &interval, &parameters(estimate, &self.wheels));
        let (lumped, wheels) = split(&next);
        (core::array::from_fn(|i| lumped[i].clamp(-self.bounds[i], self.bounds[i])), wheels)
    }

    /// The paper's laws' step over the interval.
    fn learn_lumped(
        &self,
        estimate: [f64; 2],
        p: &Previous,
        now: &State,
        dt: f64,
        limited: bool,
    ) -> [f64; 2] {
        let (g, d) = (self.law.gains(), self.law.dynamics());
        let mean_cos = cos(0.5 * (p.state.theta + now.theta));
        let phi = [d.phi1(mean_cos), d.phi2()];
        let gamma = match self.law.law() {
            Law::Ii | Law::ImprovedIi => [g.sigma1 * g.rho1, g.sigma2 * g.rho2],
            Law::Lyapunov | Law::Sontag | Law::WheelFriction => [g.gamma1, g.gamma2],
        };
        let measured = [
            (now.v - p.state.v) / dt - d.a * p.applied[0],
            (now.omega - p.state.omega) / dt - d.b * p.applied[1],
        ];
        core::array::from_fn(|i| {
            let error = p.velocity_errors[i];
            let next = match self.law.law() {
                Law::Ii | Law::ImprovedIi => {
                    // Effective interval gi / Γi = T (1 − e^(−x)) / x, x = Γi φi² T.
                    let effective = dt * relative_gain(gamma[i] * phi[i] * phi[i] * dt);
                    let observed =
                        gamma[i] * effective * phi[i] * (measured[i] - phi[i] * estimate[i]);
                    let improved = self.law.law() == Law::ImprovedIi && !limited;
                    let mu = [g.mu1, g.mu2][i];
                    let cross = if improved { mu * effective * error * phi[i] } else { 0.0 };
                    estimate[i] + observed - cross
                }
                Law::Lyapunov | Law::Sontag | Law::WheelFriction if limited => estimate[i],
                Law::Lyapunov | Law::Sontag | Law::WheelFriction => {
                    // φ1 at the start of the interval, where the law evaluated it.
                    let phi_k = if i == 0 { d.phi1(cos(p.state.theta)) } else { phi[1] };
                    estimate[i] - dt * gamma[i] * error * phi_k
                }
            };
            next.clamp(-self.bounds[i], self.bounds[i])
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adaptive::Gains;
    use crate::integrate::rk4_step;
    use crate::plant::HeldInputs;
    use crate::reference::Pose;
    use crate::vehicle::Vehicle;
    use std::vec::Vec;

    fn controller(vehicle: Vehicle, law: Law) -> Controller {
        Controller::new(ControlLaw::new(vehicle, Gains::FITTED, law).unwrap(), [10.0, 10.0])
    }

    /// Holds the pose of `state` at rest, so the kinematic loop asks for nothing.
    fn at_rest(state: &State) -> Sample {
        Sample { pose: Pose { x: state.x, y: state.y, theta: state.theta }, ..Sample::default() }
    }

    #[test]
    fn the_i_and_i_error_decays_exactly_as_eq_20_at_any_period() {
        // J = 0.05 kg·m²: Γ2 φ2² = 150 / 0.0025 = 6·10⁴ s⁻¹, so forward Euler at 100 Hz
        // would multiply ξ2 by 1 − 600 each sample.
        let vehicle = Vehicle { inertia_kg_m2: 0.05, ..Vehicle::PAPER };
        let tau_d = [5.0, 5.0];
        for dt in [1e-3, 1e-2, 2e-2] {
            let mut c = controller(vehicle, Law::Ii);
            let mut state = State::default();
            let mut xi = Vec::new();
            for _ in 0..5 {
                let out = c.tick(&state, &at_rest(&state), dt);
                xi.push(out.estimate[1] - tau_d[1]);
                let held = HeldInputs {
                    vehicle,
                    tau: out.tau,
                    tau_d,
                    wheel_friction: WheelFriction::NONE,
                };
                state = State::from_array(rk4_step(&held, 0.0, &state.to_array(), dt));
            }
            let expected = libm::exp(-150.0 / (0.05 * 0.05) * dt);
            for w in xi.windows(2) {
                assert!((w[1] - expected * w[0]).abs() < 1e-6 * (1.0 + w[0].abs()), "{dt}: {xi:?}");
            }
        }
    }

    #[test]
    fn a_clipped_torque_is_learnt_as_applied_and_freezes_the_gradient_terms() {
        let vehicle = Vehicle::PAPER;
        let tau_d = [5.0, 5.0];
        for law in [Law::ImprovedIi, Law::Lyapunov] {
            let mut c = controller(vehicle, law);
            let mut state = State::default();
            let far = Sample { pose: Pose { x: 3.0, y: 1.0, theta: 0.0 }, ..Sample::default() };
            let mut before = c.estimate();
            for k in 0..200 {
                let out = c.tick(&state, &far, 1e-2);
                if k > 0 && law == Law::Lyapunov {
                    assert_eq!(c.estimate(), before, "A's gradient stops while clipped");
                }
                before = c.estimate();
                let tau = [out.tau[0].clamp(-1.0, 1.0), out.tau[1].clamp(-1.0, 1.0)];
                c.applied(tau);
                let held = HeldInputs { vehicle, tau, tau_d, wheel_friction: WheelFriction::NONE };
                state = State::from_array(rk4_step(&held, 0.0, &state.to_array(), 1e-2));
            }
            if law == Law::ImprovedIi {
                // Learnt from the applied torque, ξ2 decays exactly as eq. (20) says,
                // e^(−σ2ρ2/J² t) over the 199 intervals, although the law asked for more.
                let xi2 = c.estimate()[1] - tau_d[1];
                let expected = 5.0 * libm::exp(-150.0 / 225.0 * 1.99);
                assert!((xi2 - expected).abs() < 1e-6, "ξ2 = {xi2}, expected {expected}");
            }
        }
    }

    #[test]
    fn estimates_stay_inside_their_bounds() {
        let mut c = controller(Vehicle::PAPER, Law::Lyapunov).with_bounds([2.0, 3.0]);
        let state = State::default();
        let far = Sample { pose: Pose { x: 5.0, y: 0.0, theta: 0.0 }, ..Sample::default() };
        for _ in 0..1000 {
            c.tick(&state, &far, 1e-2);
        }
        let e = c.estimate();
        assert!(e[0].abs() <= 2.0 && e[1].abs() <= 3.0 && c.at_bound(), "{e:?}");
    }

    #[test]
    fn a_bad_sample_learns_nothing() {
        let mut c = controller(Vehicle::PAPER, Law::ImprovedIi);
        let state = State { v: 0.5, ..State::default() };
        c.tick(&state, &at_rest(&state), 1e-2);
        let before = c.estimate();
        let bad = State { v: f64::NAN, ..state };
        assert!(!c.tick(&bad, &at_rest(&state), 1e-2).is_finite());
        assert_eq!(c.estimate(), before);
        c.tick(&state, &at_rest(&state), f64::NAN);
        assert_eq!(c.estimate(), before, "no interval to learn from after a bad sample");
    }
}
