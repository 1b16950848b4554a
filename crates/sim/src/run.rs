//! One closed-loop run of a scenario: RK4 over the whole loop, metrics over every step,
//! samples kept every `sample_every_s` for CSV and figures.

use ugv_control::metrics::{Accumulator, Metrics, Settling};
use ugv_control::simulate::{self, Step};

use crate::scenario::Scenario;

/// Tolerance on max(|xe|, |ye|, |θe|) that defines settling after a friction step, m or rad.
pub const SETTLING_TOLERANCE: f64 = 1e-3;

/// The outcome of a run.
pub struct RunResult {
    /// Samples every `sample_every_s`, first and last step included.
    pub samples: Vec<Step>,
    /// Table-4 metrics over every RK4 step with t ≥ `metrics_from_s`.
    pub metrics: Metrics,
}

/// Runs `scenario` to its horizon.
pub fn run(scenario: &Scenario) -> anyhow::Result<RunResult> {
    scenario.validate()?;
    let system = scenario.closed_loop()?;
    let r = &scenario.run;
    let settling = scenario
        .uncertainty
        .step_time_s
        .map(|step_time| Settling { step_time, tolerance: SETTLING_TOLERANCE });
    let mut metrics = Accumulator::new(r.metrics_from_s, settling);
    let every = ((r.sample_every_s / r.dt_s).round() as usize).max(1);
    let last = simulate::step_count(r.dt_s, r.horizon_s)?;
    let mut samples = Vec::with_capacity(last / every + 2);
    let mut index = 0;
    simulate::run(&system, scenario.initial_state(), r.dt_s, r.horizon_s, |step| {
        metrics.observe(step);
        if index % every == 0 || index == last {
            samples.push(*step);
        }
        index += 1;
    })?;
    Ok(RunResult { samples, metrics: metrics.finish() })
}
