//! The whole closed loop as one ODE, for simulation: plant (eq. 1), reference system
//! (eq. 3) and the law's two adaptive states, so that one integrator (RK4) advances them
//! together. State layout: [x, y, θ, v, ω, xr, yr, θr, ẑ1, ẑ2], where ẑ is τ̂d (laws A, D)
//! or τ̂n (laws B, C). Law E's estimates learn only from measured increments
//! ([`crate::sampled`]): here they stay where they start.
//!
//! Each evaluation costs two sin/cos pairs (θ and θr); sin θe and cos θe follow from them
//! by the angle-difference identities.

use crate::adaptive::{ControlLaw, Output};
use crate::demand::DemandLimits;
use crate::integrate::Ode;
use crate::plant::{self, Disturbance, State};
use crate::reference::{self, Pose, ReferenceInputs, Sample};
use crate::wheel_friction::WheelFriction;
use libm::sincos as sin_cos;

/// Dimension of the closed-loop state.
pub const DIM: usize = 10;

/// The closed-loop state, structured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopState {
    /// The vehicle's state ζ.
    pub plant: State,
    /// The reference pose.
    pub reference: Pose,
    /// The law's adaptive states (τ̂d or τ̂n), N·m.
    pub adaptive: [f64; 2],
}

impl LoopState {
    /// Table 3 of the paper: x = −2, y = 0.5, θ = −0.5, v = ω = 0; xr = −1.5, yr = 0,
    /// θr = 0.4538; adaptive states 10, 10.
    pub const TABLE3: LoopState = LoopState {
        plant: State { x: -2.0, y: 0.5, theta: -0.5, v: 0.0, omega: 0.0 },
        reference: Pose { x: -1.5, y: 0.0, theta: 0.4538 },
        adaptive: [10.0, 10.0],
    };

    /// As the flat ODE state.
    pub fn to_array(&self) -> [f64; DIM] {
        let (p, r, a) = (self.plant, self.reference, self.adaptive);
        [p.x, p.y, p.theta, p.v, p.omega, r.x, r.y, r.theta, a[0], a[1]]
    }

    /// From the flat ODE state.
    pub fn from_array(y: &[f64; DIM]) -> Self {
        LoopState {
            plant: State::from_array([y[0], y[1], y[2], y[3], y[4]]),
            reference: Pose { x: y[5], y: y[6], theta: y[7] },
            adaptive: [y[8], y[9]],
        }
    }
}

/// A control law closed around the plant of eq. (1) with the true uncertainty, tracking a
/// reference driven by `reference`.
#[derive(Debug, Clone, Copy)]
pub struct ClosedLoop<R> {
    /// The controller's law (its vehicle parameters are also the plant's).
    pub law: ControlLaw,
    /// The reference inputs vr(t), ωr(t).
    pub reference: R,
    /// The true uncertainty (τd1, τd2) acting on the plant.
    pub disturbance: Disturbance,
}

impl<R: ReferenceInputs> ClosedLoop<R> {
    /// The controller's output and the closed-loop vector field at (t, y).
    #[inline]
    pub fn evaluate(&self, t: f64, y: &[f64; DIM]) -> (Output, [f64; DIM]) {
        let s = LoopState::from_array(y);
        let trig = sin_cos(s.plant.theta);
        let trig_r = sin_cos(s.reference.theta);
        let r = Sample { pose: s.reference, inputs: self.reference.inputs(t) };
        let out = self.law.evaluate_with_trig(
            &s.plant,
            trig,
            &r,
            trig_r,
            s.adaptive,
            &WheelFriction::NONE,
            &DemandLimits::NONE,
        );
        let p = plant::rate_with_trig(
            self.law.dynamics(),
            &s.plant,
            trig,
            out.tau,
            self.disturbance.at(t),
        );
        let q = reference::pose_rate_with_trig(&r.inputs, trig_r);
        let a = out.adaptive_rate;
        (out, [p[0], p[1], p[2], p[3], p[4], q[0], q[1], q[2], a[0], a[1]])
    }
}

impl<R: ReferenceInputs> Ode<DIM> for ClosedLoop<R> {
    #[inline]
    fn rate(&self, t: f64, y: &[f64; DIM]) -> [f64; DIM] {
        self.evaluate(t, y).1
    }
}
