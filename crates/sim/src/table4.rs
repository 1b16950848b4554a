//! `ugv-sim table4`: the spiral run for the four controllers under both gain presets, beside
//! the paper's Table 4 (RMS and max over t ≥ 2 s, final estimation errors), with the ratio
//! ours/paper in every cell. The paper's I&I row is compared with both of our I&I laws.

use std::collections::BTreeMap;
use std::io::Write;

use ugv_control::Law;
use ugv_control::metrics::{ERROR_NAMES, Metrics};
use ugv_control::reference::SpiralReading;

use crate::run;
use crate::scenario::{PRESETS, ReferenceName, Scenario};

/// One row of the paper's Table 4: RMS (5), max (3 printed), final errors (2).
pub struct PaperRow {
    /// RMS of xe, ye, θe, ve, ωe.
    pub rms: [f64; 5],
    /// Max of |xe|, |ye|, |θe| (the paper prints no max for ve, ωe).
    pub max: [f64; 3],
    /// Final |τ̂ − τd| of τd1, τd2.
    pub final_error: [f64; 2],
}

/// The paper's Table 4 row for a law (none for law E, which is ours).
pub fn paper_row(law: Law) -> Option<PaperRow> {
    Some(match law {
        Law::WheelFriction => return None,
        Law::Ii | Law::ImprovedIi => PaperRow {
            rms: [5.85e-5, 1.54e-4, 1.77e-4, 7.30e-4, 3.44e-4],
            max: [3.77e-4, 1.67e-3, 2.2e-3],
            final_error: [1.90e-6, 1.07e-14],
        },
        Law::Lyapunov => PaperRow {
            rms: [7.79e-4, 1.01e-3, 9.14e-4, 7.89e-3, 1.09e-2],
            max: [1.27e-3, 2.30e-3, 2.10e-3],
            final_error: [4.81, 4.60],
        },
        Law::Sontag => PaperRow {
            rms: [6.70e-4, 9.73e-4, 9.35e-4, 1.04e-2, 8.45e-3],
            max: [3.13e-3, 9.07e-3, 1.34e-2],
            final_error: [4.90, 6.07],
        },
    })
}

/// One preset's runs: its name, its scenario and the metrics per law in [`Law::ALL`] order.
pub struct PresetRuns {
    /// Preset name.
    pub name: String,
    /// The preset's scenario (spiral, horizon and γ as run).
    pub scenario: Scenario,
    /// Metrics per law.
    pub runs: Vec<(Law, Metrics)>,
}

/// Our metrics for every (preset, law).
pub struct Table {
    /// Spiral reading used.
    pub spiral: SpiralReading,
    /// Horizon, s.
    pub horizon: f64,
    /// Every preset's runs.
    pub presets: Vec<PresetRuns>,
}

/// Runs the spiral for every preset and law (runs in parallel, one per core).
pub fn compute(spiral: SpiralReading, horizon: f64, gamma: Option<f64>) -> anyhow::Result<Table> {
    let mut presets = Vec::new();
    for (name, _) in PRESETS {
        let mut s = Scenario::preset(name)?;
        s.run.reference = ReferenceName::Spiral;
        s.run.spiral = spiral;
        s.run.horizon_s = horizon;
        if let Some(g) = gamma {
            s.set_param("gamma1", g)?;
            s.set_param("gamma2", g)?;
        }
        let runs = std::thread::scope(|scope| {
            let handles: Vec<_> = Law::ALL
                .into_iter()
                .map(|law| {
                    let mut one = s;
                    one.run.controller = law;
                    // Metrics only: keep one sample per second.
                    one.run.sample_every_s = 1.0;
                    scope.spawn(move || run::run(&one).map(|r| (law, r.metrics)))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("simulation thread panicked"))
                .collect::<anyhow::Result<Vec<_>>>()
        })?;
        presets.push(PresetRuns { name: name.to_string(), scenario: s, runs });
    }
    Ok(Table { spiral, horizon, presets })
}

/// Prints one run's metrics as `name value` lines; `friction_step` says whether the run had
/// a step, so that a run that never settles says so.
pub fn print_metrics(
    out: &mut impl Write,
    m: &Metrics,
    friction_step: bool,
) -> std::io::Result<()> {
    for (i, name) in ERROR_NAMES.iter().enumerate() {
        writeln!(out, "rms_{name} {:.3e}", m.rms[i])?;
    }
    for (i, name) in ERROR_NAMES.iter().enumerate() {
        writeln!(out, "max_{name} {:.3e}", m.max[i])?;
    }
    writeln!(out, "final_error_tau_d1 {:.3e}", m.final_estimation_error[0])?;
    writeln!(out, "final_error_tau_d2 {:.3e}", m.final_estimation_error[1])?;
    match (friction_step, m.settling_time) {
        (_, Some(t)) => writeln!(out, "settling_time_s {t:.3}")?,
        (true, None) => writeln!(
            out,
            "settling_time_s never (max(|xe|, |ye|, |θe|) > {:e} at the end)",
            run::SETTLING_TOLERANCE
        )?,
        (false, None) => {}
    }
    Ok(())
}

/// (metric name, ours, paper) for every cell of a row.
fn cells(law: Law, m: &Metrics) -> Vec<(String, f64, f64)> {
    let Some(p) = paper_row(law) else { return Vec::new() };
    let mut cells = Vec::new();
    for (i, name) in ERROR_NAMES.iter().enumerate() {
        cells.push((format!("rms_{name}"), m.rms[i], p.rms[i]));
    }
    for (i, name) in ERROR_NAMES.iter().take(3).enumerate() {
        cells.push((format!("max_{name}"), m.max[i], p.max[i]));
    }
    for i in 0..2 {
        cells.push((
            format!("final_error_tau_d{}", i + 1),
            m.final_estimation_error[i],
            p.final_error[i],
        ));
    }
    cells
}

/// Prints the table: for each preset and law, ours / paper / ratio per metric.
pub fn print(out: &mut impl Write, t: &Table) -> std::io::Result<()> {
    for PresetRuns { name, scenario: s, runs } in &t.presets {
        let g = &s.gains;
        writeln!(
            out,
            "preset {name}: spiral {:?}, horizon {} s, dt {:e} s, k1={} k2={} k3={} k4={} k5={}, gamma1={} gamma2={}, metrics over t >= {} s",
            t.spiral,
            t.horizon,
            s.run.dt_s,
            g.k1,
            g.k2,
            g.k3,
            g.k4,
            g.k5,
            g.gamma1,
            g.gamma2,
            s.run.metrics_from_s
        )?;
        write!(out, "{:<13}{:<7}", "controller", "")?;
        for (metric, _, _) in cells(Law::ImprovedIi, &Metrics::default()) {
            write!(out, "{metric:>20}")?;
        }
        writeln!(out)?;
        for (law, m) in runs {
            let row = cells(*law, m);
            for (label, pick) in [("ours", 0), ("paper", 1), ("ratio", 2)] {
                let first = if pick == 0 { law.name() } else { "" };
                write!(out, "{first:<13}{label:<7}")?;
                for (_, ours, paper) in &row {
                    let v = [*ours, *paper, ours / paper][pick];
                    write!(out, "{v:>20.3e}")?;
                }
                writeln!(out)?;
            }
        }
        writeln!(out)?;
    }
    Ok(())
}

/// The table as JSON: preset → controller → metric → {ours, paper, ratio}.
pub fn to_json(t: &Table) -> serde_json::Value {
    let mut root = BTreeMap::new();
    for PresetRuns { name, runs, .. } in &t.presets {
        let mut by_law = BTreeMap::new();
        for (law, m) in runs {
            let metrics: BTreeMap<_, _> = cells(*law, m)
                .into_iter()
                .map(|(metric, ours, paper)| {
                    (
                        metric,
                        serde_json::json!({"ours": ours, "paper": paper, "ratio": ours / paper}),
                    )
                })
                .collect();
            by_law.insert(law.name().to_string(), metrics);
        }
        root.insert(name.clone(), by_law);
    }
    serde_json::json!(root)
}
