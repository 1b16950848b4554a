//! Helpers shared by the closed-loop tests: the paper's setup, and runs that keep samples.
#![allow(dead_code)] // each test file uses a subset

use ugv_control::closed_loop::{ClosedLoop, LoopState};
use ugv_control::reference::PaperReference;
use ugv_control::simulate::{self, Step};
use ugv_control::{ControlLaw, Disturbance, Gains, Law, Vehicle};

/// The paper's closed loop (Table 1 vehicle, τd = 5, 5) for a law, gains and reference.
pub fn paper_loop(law: Law, gains: Gains, reference: PaperReference) -> ClosedLoop<PaperReference> {
    ClosedLoop {
        law: ControlLaw::new(Vehicle::PAPER, gains, law).expect("valid gains"),
        reference,
        disturbance: Disturbance::constant([5.0, 5.0]),
    }
}

/// Runs from `initial` and keeps every step with t in `every` multiples of `keep_every` steps.
pub fn run_keep(
    sys: &ClosedLoop<PaperReference>,
    initial: LoopState,
    dt: f64,
    horizon: f64,
    keep_every: usize,
) -> Vec<Step> {
    let mut kept = Vec::new();
    let mut i = 0;
    simulate::run(sys, initial, dt, horizon, |s| {
        if i % keep_every == 0 {
            kept.push(*s);
        }
        i += 1;
    })
    .expect("valid run");
    kept
}

/// max(|xe|, |ye|, |θe|) of a step.
pub fn pose_error(s: &Step) -> f64 {
    let k = &s.output.kinematic;
    k.xe.abs().max(k.ye.abs()).max(k.theta_e.abs())
}
