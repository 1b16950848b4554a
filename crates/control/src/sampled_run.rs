//! A sampled-data run, as on a vehicle: the [`Controller`] sees the state once per state
//! period and its torque is held in between (zero-order hold), clipped to the motors' limit
//! and delayed by their current lag (first order), while eq. (1) with the true uncertainty
//! and the wheels' friction ([`crate::wheel_friction`]) is integrated by RK4 in steps of at
//! most 1 ms. What the continuous closed loop of
//! [`crate::closed_loop`] cannot show: the effect of the state rate, saturation and lag.

use libm::ceil;

use crate::adaptive::Output;
use crate::integrate::{Ode, rk4_step};
use crate::plant::{self, Disturbance, State};
use crate::reference::{Generator, ReferenceInputs};
use crate::sampled::Controller;
use crate::vehicle::{Vehicle, WheelTorques};
use crate::wheel_friction::WheelFriction;

/// The vehicle a sampled run drives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rover {
    /// The true vehicle (may differ from the controller's model).
    pub vehicle: Vehicle,
    /// The true uncertainty (τd1, τd2) of eq. (1).
    pub disturbance: Disturbance,
    /// Per-wheel torque limit, N·m.
    pub max_wheel_torque_nm: f64,
    /// Time constant of the motors' torque response, s (0: immediate).
    pub motor_lag_s: f64,
    /// The wheels' friction.
    pub wheel_friction: WheelFriction,
    /// A step of the wheels' friction: its time, s, and the friction after it.
    pub wheel_friction_step: Option<(f64, WheelFriction)>,
}

impl Rover {
    /// The wheels' friction at time `t`, s.
    pub fn wheel_friction_at(&self, t: f64) -> WheelFriction {
        match self.wheel_friction_step {
            Some((t_step, after)) if t > t_step => after,
            _ => self.wheel_friction,
        }
    }
}

/// One state sample of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampledStep {
    /// Time, s.
    pub t: f64,
    /// The state the controller saw.
    pub state: State,
    /// The controller's output.
    pub output: Output,
    /// Whether a wheel's command was clipped to the torque limit.
    pub saturated: bool,
}

/// Eq. (1) with wheel torques lagging their command: [x, y, θ, v, ω, τR, τL].
struct Lagged<'a> {
    rover: &'a Rover,
    command: WheelTorques,
    tau_d: [f64; 2],
    friction: WheelFriction,
}

impl Ode<7> for Lagged<'_> {
    fn rate(&self, _t: f64, y: &[f64; 7]) -> [f64; 7] {
        let lag = self.rover.motor_lag_s;
        let (right, left) =
            if lag > 0.0 { (y[5], y[6]) } else { (self.command.right, self.command.left) };
        let state = State::from_array([y[0], y[1], y[2], y[3], y[4]]);
        let tau = Vehicle::generalised_inputs(WheelTorques { right, left });
        let p =
            plant::rate_with_friction(&self.rover.vehicle, &state, tau, self.tau_d, &self.friction);
        let (dr, dl) = if lag > 0.0 {
            ((self.command.right - y[5]) / lag, (self.command.left - y[6]) / lag)
        } else {
            (0.0, 0.0)
        };
        [p[0], p[1], p[2], p[3], p[4], dr, dl]
    }
}

/// Runs `controller` on `rover` from `start`, tracking `reference`, one state sample every
/// `period_s` up to `horizon_s`; `observe` sees every sample. Stops early at a non-finite
/// output (the caller sees it in the last step).
pub fn run<R: ReferenceInputs>(
    controller: &mut Controller,
    rover: &Rover,
    reference: &mut Generator<R>,
    start: State,
    period_s: f64,
    horizon_s: f64,
    mut observe: impl FnMut(&SampledStep),
) {
    let substeps = ceil(period_s / 1e-3).max(1.0);
    let h = period_s / substeps;
    let limit = rover.max_wheel_torque_nm;
    let mut y = [start.x, start.y, start.theta, start.v, start.omega, 0.0, 0.0];
    let mut t = 0.0;
    let mut dt = 0.0;
    while t <= horizon_s {
        let state = State::from_array([y[0], y[1], y[2], y[3], y[4]]);
        let output = controller.tick(&state, &reference.sample(), dt);
        let wanted = Vehicle::wheel_torques(output.tau);
        let command = WheelTorques {
            right: wanted.right.clamp(-limit, limit),
            left: wanted.left.clamp(-limit, limit),
        };
        let saturated = command != wanted;
        controller.applied(Vehicle::generalised_inputs(command));
        observe(&SampledStep { t, state, output, saturated });
        if !output.is_finite() {
            return;
        }
        let ode = Lagged {
            rover,
            command,
            tau_d: rover.disturbance.at(t),
            friction: rover.wheel_friction_at(t),
        };
        for i in 0..substeps as usize {
            y = rk4_step(&ode, t + i as f64 * h, &y, h);
        }
        reference.advance(period_s);
        t += period_s;
        dt = period_s;
    }
}
