//! One closed-loop run of a scenario: RK4 over the whole loop, metrics over every step,
//! samples kept every `sample_every_s` for CSV and figures.

use anyhow::Context;
use ugv_control::closed_loop::{ClosedLoop, LoopState};
use ugv_control::metrics::{Accumulator, Metrics, Settling};
use ugv_control::reference::ReferenceInputs;
use ugv_control::simulate::{self, Step};
use ugv_planner::{Bounds, Plan, TrajectoryRequest};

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
    run_system(scenario, &scenario.closed_loop()?, scenario.initial_state())
}

/// Reads a trajectory request (the planner's JSON schema) from `path` and plans it from the
/// scenario's initial rover state.
pub fn load_plan(path: &std::path::Path, scenario: &Scenario) -> anyhow::Result<Plan> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let request: TrajectoryRequest = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a trajectory request", path.display()))?;
    ugv_planner::plan(&request, Some(scenario.initial_state().plant), &Bounds::default())
        .with_context(|| format!("planning {}", path.display()))
}

/// Runs `scenario` with its reference replaced by `plan` (the reference pose starts at the
/// plan's start pose and integrates eq. 3 from the plan's inputs, which reproduces the plan).
pub fn run_plan(scenario: &Scenario, plan: &Plan) -> anyhow::Result<RunResult> {
    scenario.validate()?;
    let paper = scenario.closed_loop()?;
    let system = ClosedLoop {
        law: paper.law,
        reference: |t: f64| plan.sample(t).inputs,
        disturbance: paper.disturbance,
    };
    let initial = LoopState { reference: plan.start_pose(), ..scenario.initial_state() };
    run_system(scenario, &system, initial)
}

fn run_system<R: ReferenceInputs>(
    scenario: &Scenario,
    system: &ClosedLoop<R>,
    initial: LoopState,
) -> anyhow::Result<RunResult> {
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
    simulate::run(system, initial, r.dt_s, r.horizon_s, |step| {
        metrics.observe(step);
        if index % every == 0 || index == last {
            samples.push(*step);
        }
        index += 1;
    })?;
    Ok(RunResult { samples, metrics: metrics.finish() })
}
