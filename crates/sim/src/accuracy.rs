//! `ugv-sim accuracy`: how coarse a step keeps the whole closed-loop state within 1e-8 of a
//! dt = 1e-5 RK4 reference, and what it costs, for fixed-step RK4 and for the adaptive
//! Dormand–Prince 5(4) of the `ode_solvers` crate (dense output at the same instants).
//! The numbers it prints are the "equal accuracy" comparison of `docs/performance.md`.

use std::time::Instant;

use ode_solvers::dopri5::Dopri5;
use ode_solvers::{SVector, System};
use ugv_control::closed_loop::{ClosedLoop, DIM, LoopState};
use ugv_control::integrate::Ode;
use ugv_control::reference::PaperReference;
use ugv_control::simulate;

use crate::scenario::Scenario;

/// States are compared at multiples of this spacing, s.
const SPACING: f64 = 0.1;
/// The accuracy the comparison asks for: every state within this of the reference.
pub const TOLERANCE: f64 = 1e-8;
/// Sine and cosine pairs per closed-loop evaluation (θ and θr; θe follows by identities).
pub const SINCOS_PER_EVALUATION: usize = 2;

type Vector = SVector<f64, DIM>;

/// The closed loop as an `ode_solvers` system.
struct Adapter<'a>(&'a ClosedLoop<PaperReference>);

impl System<f64, Vector> for Adapter<'_> {
    fn system(&self, t: f64, y: &Vector, dy: &mut Vector) {
        let y: [f64; DIM] = y.as_slice().try_into().expect("DIM components");
        dy.copy_from_slice(&self.0.rate(t, &y));
    }
}

/// RK4 states at every multiple of [`SPACING`].
pub fn rk4_samples(
    sys: &ClosedLoop<PaperReference>,
    init: LoopState,
    dt: f64,
    horizon: f64,
) -> anyhow::Result<Vec<[f64; DIM]>> {
    let every = (SPACING / dt).round() as usize;
    anyhow::ensure!(
        every >= 1 && ((every as f64) * dt - SPACING).abs() < 1e-12,
        "dt = {dt} s does not divide the comparison spacing {SPACING} s"
    );
    let mut out = Vec::new();
    let mut i = 0;
    simulate::run(sys, init, dt, horizon, |s| {
        if i % every == 0 {
            out.push(s.state.to_array());
        }
        i += 1;
    })?;
    Ok(out)
}

/// Dormand–Prince states at every multiple of [`SPACING`], and the number of evaluations.
pub fn dopri5_samples(
    sys: &ClosedLoop<PaperReference>,
    init: LoopState,
    tolerance: f64,
    horizon: f64,
) -> anyhow::Result<(Vec<[f64; DIM]>, u32)> {
    let y0 = Vector::from_column_slice(&init.to_array());
    // ode_solvers 0.6 returns a final dense-output point that is off by ~1e-5 here although
    // every interior point agrees to ~1e-11: integrate one spacing past the horizon and keep
    // the interior points only.
    let end = horizon + SPACING;
    let mut solver = Dopri5::new(Adapter(sys), 0.0, end, SPACING, y0, tolerance, tolerance);
    let stats = solver.integrate().map_err(|e| anyhow::anyhow!("Dormand-Prince failed: {e:?}"))?;
    let keep = (horizon / SPACING).round() as usize + 1;
    let states = solver
        .y_out()
        .iter()
        .take(keep)
        .map(|y| y.as_slice().try_into().expect("DIM components"))
        .collect();
    Ok((states, stats.num_eval))
}

/// Largest |difference| over every state and sample.
pub fn max_deviation(a: &[[f64; DIM]], b: &[[f64; DIM]]) -> f64 {
    let n = a.len().min(b.len());
    a[..n]
        .iter()
        .zip(&b[..n])
        .flat_map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f64::max)
}

fn best_of_three<T>(mut f: impl FnMut() -> anyhow::Result<T>) -> anyhow::Result<(T, f64)> {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..3 {
        let start = Instant::now();
        last = Some(f()?);
        best = best.min(start.elapsed().as_secs_f64());
    }
    Ok((last.expect("ran three times"), best))
}

/// Prints the comparison for the scenario's law and reference over its horizon.
pub fn report(s: &Scenario) -> anyhow::Result<()> {
    let sys = s.closed_loop()?;
    let init = s.initial_state();
    let horizon = s.run.horizon_s;
    println!(
        "controller {}, reference {:?}, horizon {horizon} s; reference run: RK4 dt = 1e-5 s",
        s.run.controller.name(),
        s.reference()
    );
    let reference = rk4_samples(&sys, init, 1e-5, horizon)?;
    println!(
        "{:<28}{:>14}{:>14}{:>12}{:>14}",
        "integrator", "evaluations", "sin/cos pairs", "time ms", "max |dev|"
    );
    for dt in [1e-4, 5e-4, 1e-3, 2e-3, 2.5e-3, 4e-3, 5e-3] {
        let (samples, secs) = best_of_three(|| rk4_samples(&sys, init, dt, horizon))?;
        let evaluations = 4 * (horizon / dt).round() as usize;
        let dev = max_deviation(&samples, &reference);
        print_row(&format!("rk4 dt={dt:e}"), evaluations, secs, dev);
    }
    for tol in [1e-8, 1e-9, 1e-10, 1e-12] {
        let ((samples, evaluations), secs) =
            best_of_three(|| dopri5_samples(&sys, init, tol, horizon))?;
        let dev = max_deviation(&samples, &reference);
        print_row(&format!("dopri5 rtol=atol={tol:e}"), evaluations as usize, secs, dev);
    }
    Ok(())
}

fn print_row(name: &str, evaluations: usize, secs: f64, dev: f64) {
    let verdict = if dev <= TOLERANCE { "ok" } else { "" };
    println!(
        "{name:<28}{evaluations:>14}{:>14}{:>12.2}{dev:>14.2e} {verdict}",
        evaluations * SINCOS_PER_EVALUATION,
        secs * 1e3
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rk4_and_dormand_prince_agree_within_the_tolerance() {
        let s = Scenario::preset("fitted").expect("shipped preset");
        let sys = s.closed_loop().expect("valid");
        let init = s.initial_state();
        let rk4 = rk4_samples(&sys, init, 2.5e-4, 10.0).expect("runs");
        let (dopri, evaluations) = dopri5_samples(&sys, init, 1e-10, 10.0).expect("runs");
        assert_eq!(rk4.len(), 101);
        assert_eq!(dopri.len(), 101);
        let dev = max_deviation(&rk4, &dopri);
        assert!(dev < TOLERANCE, "RK4 and Dormand-Prince differ by {dev:e}");
        assert!(evaluations < 4 * 40_000, "adaptive steps should be fewer: {evaluations}");
        // A coarse RK4 is measurably worse: the comparison can fail.
        let coarse = rk4_samples(&sys, init, 5e-3, 10.0).expect("runs");
        assert!(max_deviation(&coarse, &dopri) > 10.0 * TOLERANCE);
    }
}
