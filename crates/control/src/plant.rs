//! The plant, eq. (1): unicycle kinematics driven by second-order dynamics with lumped
//! uncertainty,
//! ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, v̇ = a τ1 + φ1 τd1, ω̇ = b τ2 + φ2 τd2; and the same with
//! each wheel's friction taken off its torque ([`crate::wheel_friction`]).

use crate::vehicle::{Dynamics, Vehicle};
use crate::wheel_friction::{PLANT_SIGN_SMOOTHING_RADPS, WheelFriction};
use libm::sincos as sin_cos;

use crate::integrate::Ode;

/// The plant state ζ = [x, y, θ, v, ω] in the world frame (ENU, θ counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    /// East position x, m.
    pub x: f64,
    /// North position y, m.
    pub y: f64,
    /// Heading θ, rad, continuous (not wrapped).
    pub theta: f64,
    /// Forward speed v, m/s.
    pub v: f64,
    /// Yaw rate ω, rad/s.
    pub omega: f64,
}

impl State {
    /// The state as the array [x, y, θ, v, ω].
    pub fn to_array(self) -> [f64; 5] {
        [self.x, self.y, self.theta, self.v, self.omega]
    }

    /// The state from the array [x, y, θ, v, ω].
    pub fn from_array(a: [f64; 5]) -> Self {
        State { x: a[0], y: a[1], theta: a[2], v: a[3], omega: a[4] }
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|c| c.is_finite())
    }
}

/// The lumped uncertainty (τd1, τd2) of eq. (1), constant or stepping once in time
/// (the paper's friction-step scenario: 5 until t = 10 s, 60 after).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disturbance {
    /// (τd1, τd2) until the step, N·m.
    pub before: [f64; 2],
    /// Time of the step, s, and (τd1, τd2) for t > step time.
    pub step: Option<(f64, [f64; 2])>,
}

impl Disturbance {
    /// A constant uncertainty.
    pub fn constant(tau_d: [f64; 2]) -> Self {
        Disturbance { before: tau_d, step: None }
    }

    /// (τd1, τd2) at time `t`, s.
    pub fn at(&self, t: f64) -> [f64; 2] {
        match self.step {
            Some((t_step, after)) if t > t_step => after,
            _ => self.before,
        }
    }
}

/// ζ̇ of eq. (1) given cos θ and sin θ already computed (the closed loop shares them).
#[inline]
pub(crate) fn rate_with_trig(
    d: &Dynamics,
    state: &State,
    (sin_t, cos_t): (f64, f64),
    tau: [f64; 2],
    tau_d: [f64; 2],
) -> [f64; 5] {
    [
        state.v * cos_t,
        state.v * sin_t,
        state.omega,
        d.a * tau[0] + d.phi1(cos_t) * tau_d[0],
        d.b * tau[1] + d.phi2() * tau_d[1],
    ]
}

/// ζ̇ of eq. (1) for generalised inputs `tau` = (τ1, τ2) and uncertainty `tau_d` = (τd1, τd2).
pub fn rate(vehicle: &Vehicle, state: &State, tau: [f64; 2], tau_d: [f64; 2]) -> [f64; 5] {
    rate_with_trig(&vehicle.dynamics(), state, sin_cos(state.theta), tau, tau_d)
}

/// [`rate`] with the wheels also losing `friction` of their torque.
pub fn rate_with_friction(
    vehicle: &Vehicle,
    state: &State,
    tau: [f64; 2],
    tau_d: [f64; 2],
    friction: &WheelFriction,
) -> [f64; 5] {
    let lost = friction.generalised(vehicle, state, PLANT_SIGN_SMOOTHING_RADPS);
    rate(vehicle, state, [tau[0] - lost[0], tau[1] - lost[1]], tau_d)
}

/// Eq. (1) under generalised inputs held over a step (zero-order hold), as an ODE for RK4:
/// what a real vehicle does between two torque commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldInputs {
    /// The vehicle.
    pub vehicle: Vehicle,
    /// (τ1, τ2) held over the step, N·m.
    pub tau: [f64; 2],
    /// (τd1, τd2) over the step, N·m.
    pub tau_d: [f64; 2],
    /// The wheels' friction.
    pub wheel_friction: WheelFriction,
}

impl Ode<5> for HeldInputs {
    fn rate(&self, _t: f64, y: &[f64; 5]) -> [f64; 5] {
        let state = State::from_array(*y);
        rate_with_friction(&self.vehicle, &state, self.tau, self.tau_d, &self.wheel_friction)
    }
}
