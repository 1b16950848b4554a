//! Tracking metrics of a run, as in the paper's Table 4: RMS and maximum of |xe|, |ye|,
//! |θe|, |ve|, |ωe| over t ≥ t0 (the steady phase, 2 s by default), the final estimation
//! errors (|ξ1|, |ξ2| for the I&I laws, |τ̂d − τd| for the baselines), and the settling time
//! after a friction step.

use crate::simulate::Step;
use libm::sqrt;

/// Names of the five tracking errors, in the order of [`Metrics::rms`] and [`Metrics::max`].
pub const ERROR_NAMES: [&str; 5] = ["xe", "ye", "thetae", "ve", "omegae"];

/// Summary of a run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Metrics {
    /// RMS of xe (m), ye (m), θe (rad), ve (m/s), ωe (rad/s) over t ≥ t0.
    pub rms: [f64; 5],
    /// Maximum absolute value of the same, over t ≥ t0.
    pub max: [f64; 5],
    /// |estimate − τd| at the last step, N·m.
    pub final_estimation_error: [f64; 2],
    /// Time after the friction step until max(|xe|, |ye|, |θe|) stays within the tolerance,
    /// s; `None` without a step, or when it never settles.
    pub settling_time: Option<f64>,
}

/// Settling criterion after a step in the uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settling {
    /// Time of the step, s.
    pub step_time: f64,
    /// Tolerance on max(|xe|, |ye|, |θe|), m or rad.
    pub tolerance: f64,
}

/// Accumulates [`Metrics`] step by step, without storing the run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accumulator {
    t0: f64,
    settling: Option<Settling>,
    count: usize,
    sum_sq: [f64; 5],
    max: [f64; 5],
    last_error: [f64; 2],
    last_violation: Option<f64>,
    last_violates: bool,
}

impl Accumulator {
    /// An accumulator over t ≥ `t0`, s, with an optional settling criterion.
    pub fn new(t0: f64, settling: Option<Settling>) -> Self {
        Accumulator {
            t0,
            settling,
            count: 0,
            sum_sq: [0.0; 5],
            max: [0.0; 5],
            last_error: [0.0; 2],
            last_violation: None,
            last_violates: false,
        }
    }

    /// Takes one step of a run into account.
    pub fn observe(&mut self, step: &Step) {
        let o = &step.output;
        let k = &o.kinematic;
        let e = [k.xe, k.ye, k.theta_e, o.ve, o.omega_e];
        if step.t >= self.t0 {
            self.count += 1;
            for ((sum, max), e) in self.sum_sq.iter_mut().zip(&mut self.max).zip(e) {
                *sum += e * e;
                *max = max.max(e.abs());
            }
        }
        let err = o.estimation_error(step.tau_d);
        self.last_error = [err[0].abs(), err[1].abs()];
        if let Some(s) = self.settling
            && step.t > s.step_time
        {
            let pose_error = e[0].abs().max(e[1].abs()).max(e[2].abs());
            // A NaN error counts as a violation.
            self.last_violates = pose_error.is_nan() || pose_error > s.tolerance;
            if self.last_violates {
                self.last_violation = Some(step.t);
            }
        }
    }

    /// The metrics so far.
    pub fn finish(&self) -> Metrics {
        let n = self.count.max(1) as f64;
        let settling_time = self.settling.and_then(|s| {
            if self.last_violates {
                None
            } else {
                Some(self.last_violation.map_or(0.0, |t| t - s.step_time))
            }
        });
        Metrics {
            rms: core::array::from_fn(|i| sqrt(self.sum_sq[i] / n)),
            max: self.max,
            final_estimation_error: self.last_error,
            settling_time,
        }
    }
}
