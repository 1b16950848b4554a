//! `ugv-sim`: the closed-loop simulator that reproduces the paper's comparison.
//!
//! - `run`: one closed-loop run, metrics on stdout, optional CSV.
//! - `table4`: the spiral for the four controllers and both gain presets beside Table 4.
//! - `figures`: Figures 4–12 as SVG and PNG.
//! - `accuracy`: RK4 step sizes and Dormand–Prince against a fine reference, with timings.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::{Parser, Subcommand};
use ugv_sim::{accuracy, cli, csv_out, figures, mcap_out, run, table4};

#[derive(Parser)]
#[command(version, about = "Closed-loop simulator of the dual-loop adaptive UGV controller")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One closed-loop run: prints its metrics, optionally writes every sample as CSV.
    Run {
        #[command(flatten)]
        scenario: cli::ScenarioArgs,
        /// Write the samples here as CSV.
        #[arg(long)]
        csv: Option<PathBuf>,
        /// Write the samples here as MCAP (the gateway recording's `/telemetry` fields).
        #[arg(long)]
        mcap: Option<PathBuf>,
        /// Spacing of CSV rows and MCAP messages, s (default: the scenario's, 0.01 s).
        #[arg(long)]
        sample_every: Option<f64>,
        /// Track a trajectory request (the planner's JSON schema, e.g. configs/paths/*.json)
        /// instead of the scenario's reference; the horizon defaults to its duration + 5 s.
        #[arg(long)]
        path: Option<PathBuf>,
    },
    /// The spiral for all four controllers and both gain presets, beside the paper's Table 4.
    Table4 {
        /// Emit JSON (preset → controller → metric → value) instead of a table.
        #[arg(long)]
        json: bool,
        /// Spiral reading.
        #[arg(long, default_value = "S3", value_parser = cli::parse_spiral)]
        spiral: ugv_control::reference::SpiralReading,
        /// Length of each run, s.
        #[arg(long, default_value_t = 50.0)]
        horizon: f64,
        /// Baseline adaptation gain γ1 = γ2 (laws A and D).
        #[arg(long)]
        gamma: Option<f64>,
    },
    /// The paper's Figures 4-12 as SVG and PNG.
    Figures {
        /// Output directory (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Gain preset.
        #[arg(long, default_value = "fitted")]
        preset: String,
        /// Also plot this trajectory request planned vs driven (`path_tracking.svg`).
        #[arg(long)]
        path: Option<PathBuf>,
    },
    /// RK4 at several steps and Dormand-Prince 5(4) against a dt = 1e-5 reference.
    Accuracy {
        #[command(flatten)]
        scenario: cli::ScenarioArgs,
    },
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().command {
        Command::Run { scenario, csv, mcap, sample_every, path } => {
            let mut s = scenario.scenario()?;
            if let Some(every) = sample_every {
                s.run.sample_every_s = every;
            }
            let mut out = std::io::stdout().lock();
            let result = match path {
                Some(file) => {
                    let plan = run::load_plan(&file, &s)?;
                    if scenario.horizon.is_none() {
                        s.run.horizon_s = plan.duration() + 5.0;
                    }
                    let result = run::run_plan(&s, &plan)?;
                    let end = result.samples.last().context("a run has samples")?.state.plant;
                    let goal = plan.sample(s.run.horizon_s).pose;
                    writeln!(out, "plan_duration_s {:.3}", plan.duration())?;
                    writeln!(out, "plan_length_m {:.3}", plan.length_m())?;
                    writeln!(
                        out,
                        "final_position_error_m {:.3e}",
                        (end.x - goal.x).hypot(end.y - goal.y)
                    )?;
                    result
                }
                None => run::run(&s)?,
            };
            table4::print_metrics(&mut out, &result.metrics, s.uncertainty.step_time_s.is_some())?;
            if let Some(path) = csv {
                let file = std::fs::File::create(&path)
                    .with_context(|| format!("creating {}", path.display()))?;
                let mut w = std::io::BufWriter::new(file);
                csv_out::write(&mut w, &result.samples)?;
                w.flush()?;
            }
            if let Some(path) = mcap {
                let file = std::fs::File::create(&path)
                    .with_context(|| format!("creating {}", path.display()))?;
                let what = format!("{s:?}");
                mcap_out::write(std::io::BufWriter::new(file), &result.samples, &what)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            Ok(())
        }
        Command::Table4 { json, spiral, horizon, gamma } => {
            let table = table4::compute(spiral, horizon, gamma)?;
            let mut out = std::io::stdout().lock();
            if json {
                serde_json::to_writer_pretty(&mut out, &table4::to_json(&table))?;
                writeln!(out)?;
            } else {
                table4::print(&mut out, &table)?;
            }
            Ok(())
        }
        Command::Figures { out, preset, path } => {
            figures::render_all(&out, &preset, path.as_deref())
        }
        Command::Accuracy { scenario } => accuracy::report(&scenario.scenario()?),
    }
}
