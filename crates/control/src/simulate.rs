//! Closed-loop simulation with fixed-step RK4 over the whole loop of
//! [`crate::closed_loop`]. Streams every step to an observer (no allocation), so it runs
//! on no_std targets and in benchmarks as it runs in the CLI.

use crate::adaptive::Output;
use crate::closed_loop::{ClosedLoop, LoopState};
use crate::integrate::rk4_step_from;
use crate::reference::ReferenceInputs;
use libm::round;

/// Why a simulation cannot start.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SimError {
    /// The step size is not finite and positive.
    #[error("dt = {0} s is out of range: must be finite and > 0")]
    Step(f64),
    /// The horizon is not finite and positive, or shorter than one step.
    #[error("horizon = {horizon} s is out of range: must be finite and ≥ dt = {dt} s")]
    Horizon {
        /// The rejected horizon, s.
        horizon: f64,
        /// The step size, s.
        dt: f64,
    },
    /// A component of the initial closed-loop state is not finite.
    #[error("initial state component {index} = {value} is not finite")]
    Initial {
        /// Index in [x, y, θ, v, ω, xr, yr, θr, ẑ1, ẑ2].
        index: usize,
        /// The rejected value.
        value: f64,
    },
}

/// One observed instant of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Time, s.
    pub t: f64,
    /// Closed-loop state at `t`.
    pub state: LoopState,
    /// The controller's output at `t`.
    pub output: Output,
    /// The true uncertainty (τd1, τd2) at `t`, N·m.
    pub tau_d: [f64; 2],
}

/// Integrates `system` from `initial` at t = 0 over `horizon` seconds with steps of `dt`,
/// calling `observe` at t = 0, dt, 2dt, … up to and including the end. Returns the final state.
pub fn run<R: ReferenceInputs>(
    system: &ClosedLoop<R>,
    initial: LoopState,
    dt: f64,
    horizon: f64,
    mut observe: impl FnMut(&Step),
) -> Result<LoopState, SimError> {
    let steps = step_count(dt, horizon)?;
    let mut y = initial.to_array();
    if let Some((index, &value)) = y.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(SimError::Initial { index, value });
    }
    for i in 0..=steps {
        let t = i as f64 * dt;
        let (output, k1) = system.evaluate(t, &y);
        let state = LoopState::from_array(&y);
        observe(&Step { t, state, output, tau_d: system.disturbance.at(t) });
        if i < steps {
            y = rk4_step_from(system, t, &y, dt, &k1);
        }
    }
    Ok(LoopState::from_array(&y))
}

/// Number of steps of `dt` that cover `horizon` (rounded to the nearest whole step).
pub fn step_count(dt: f64, horizon: f64) -> Result<usize, SimError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(SimError::Step(dt));
    }
    if !(horizon.is_finite() && horizon >= dt) {
        return Err(SimError::Horizon { horizon, dt });
    }
    Ok(round(horizon / dt) as usize)
}
