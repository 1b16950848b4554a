//! Command-line arguments shared by the subcommands that build a scenario.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Args;
use ugv_control::Law;
use ugv_control::reference::SpiralReading;

use crate::scenario::{ReferenceName, Scenario};

/// Where a scenario comes from and what to change in it.
#[derive(Debug, Args)]
pub struct ScenarioArgs {
    /// Gain preset shipped in configs/paper: `fitted` (k1 = k2 = k3 = 10) or `paper-table2`.
    #[arg(long, default_value = "fitted", conflicts_with = "config")]
    pub preset: String,
    /// A scenario TOML file (same schema as configs/paper/*.toml) instead of a preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Reference trajectory.
    #[arg(long, value_enum)]
    pub reference: Option<ReferenceName>,
    /// Spiral reading: S1, S2, S3 or S4.
    #[arg(long, value_parser = parse_spiral)]
    pub spiral: Option<SpiralReading>,
    /// Dynamic loop: lyapunov, sontag, ii, improved-ii.
    #[arg(long, value_parser = parse_law)]
    pub controller: Option<Law>,
    /// RK4 step, s.
    #[arg(long, allow_hyphen_values = true)]
    pub dt: Option<f64>,
    /// Length of the run, s.
    #[arg(long, allow_hyphen_values = true)]
    pub horizon: Option<f64>,
    /// Override one value of Tables 1-3, e.g. `k1=10` (repeatable).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    pub params: Vec<String>,
    /// Friction step `T:TAU1,TAU2`: (τd1, τd2) become (TAU1, TAU2) N·m after T s.
    #[arg(long, value_name = "T:TAU1,TAU2")]
    pub friction_step: Option<String>,
    /// Reproduce the paper's printed "+ xe" inside τ2 (breaks eqs. 14, 29, 33).
    #[arg(long)]
    pub paper_literal: bool,
}

/// Parses a spiral reading name.
pub fn parse_spiral(s: &str) -> anyhow::Result<SpiralReading> {
    Ok(match s.to_ascii_uppercase().as_str() {
        "S1" => SpiralReading::S1,
        "S2" => SpiralReading::S2,
        "S3" => SpiralReading::S3,
        "S4" => SpiralReading::S4,
        _ => bail!("unknown spiral reading {s:?}: expected S1, S2, S3 or S4"),
    })
}

/// Parses a controller name.
pub fn parse_law(s: &str) -> anyhow::Result<Law> {
    Law::ALL.into_iter().find(|l| l.name() == s).with_context(|| {
        let names: Vec<_> = Law::ALL.iter().map(|l| l.name()).collect();
        format!("unknown controller {s:?}: expected one of {}", names.join(", "))
    })
}

fn parse_friction_step(s: &str) -> anyhow::Result<(f64, [f64; 2])> {
    let bad = || format!("--friction-step {s:?}: expected T:TAU1,TAU2, e.g. 10:60,60");
    let (t, taus) = s.split_once(':').with_context(bad)?;
    let (a, b) = taus.split_once(',').with_context(bad)?;
    let num = |v: &str| v.trim().parse::<f64>().with_context(bad);
    Ok((num(t)?, [num(a)?, num(b)?]))
}

impl ScenarioArgs {
    /// The scenario these arguments describe, validated.
    pub fn scenario(&self) -> anyhow::Result<Scenario> {
        let mut s = match &self.config {
            Some(path) => Scenario::load(path)?,
            None => Scenario::preset(&self.preset)?,
        };
        if let Some(r) = self.reference {
            s.run.reference = r;
        }
        if let Some(sp) = self.spiral {
            s.run.spiral = sp;
        }
        if let Some(c) = self.controller {
            s.run.controller = c;
        }
        if let Some(dt) = self.dt {
            s.run.dt_s = dt;
        }
        if let Some(h) = self.horizon {
            s.run.horizon_s = h;
        }
        if let Some(step) = &self.friction_step {
            let (t, after) = parse_friction_step(step)?;
            s.uncertainty.step_time_s = Some(t);
            s.uncertainty.after_nm = Some(after);
        }
        s.gains.paper_literal |= self.paper_literal;
        for p in &self.params {
            let (name, value) =
                p.split_once('=').with_context(|| format!("--param {p:?}: expected NAME=VALUE"))?;
            let value: f64 = value
                .trim()
                .parse()
                .with_context(|| format!("--param {p:?}: {value:?} is not a number"))?;
            s.set_param(name.trim(), value)?;
        }
        s.validate()?;
        Ok(s)
    }
}
