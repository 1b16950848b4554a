//! A simulation scenario: Tables 1–3 of the paper plus the run settings, loaded from TOML
//! (`configs/paper/*.toml`, strict: unknown fields are errors), overridden by `--param`,
//! validated, and turned into the core's closed loop.

use std::path::Path;

use anyhow::{Context, bail};
use serde::Deserialize;
use ugv_control::closed_loop::{ClosedLoop, LoopState};
use ugv_control::reference::{PaperReference, Pose, SpiralReading};
use ugv_control::{ControlLaw, Disturbance, Gains, Law, State, Vehicle};

/// The gain presets shipped in `configs/paper/`, by name.
pub const PRESETS: [(&str, &str); 2] = [
    ("paper-table2", include_str!("../../../configs/paper/table2.toml")),
    ("fitted", include_str!("../../../configs/paper/fitted.toml")),
];

/// Longest run accepted: 10⁹ RK4 steps (minutes of CPU); the closed loop streams, so memory
/// is bounded by what is kept per sample.
pub const MAX_STEPS: f64 = 1e9;
/// Most samples kept in memory for figures or CSV rows (each sample is ~250 bytes).
pub const MAX_SAMPLES: f64 = 2e7;

/// Which paper reference to track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ReferenceName {
    /// vr = 1, ωr = 0.
    Line,
    /// vr = 1, ωr = sin t.
    Sine,
    /// vr = 1, ωr = 2.
    Circle,
    /// The spiral, in the reading given by `spiral`.
    Spiral,
}

/// The true uncertainty acting on the plant.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Uncertainty {
    /// τd1, N·m.
    pub tau_d1_nm: f64,
    /// τd2, N·m.
    pub tau_d2_nm: f64,
    /// Optional step: at this time, s, (τd1, τd2) become `after_nm`.
    #[serde(default)]
    pub step_time_s: Option<f64>,
    /// (τd1, τd2) after the step, N·m.
    #[serde(default)]
    pub after_nm: Option<[f64; 2]>,
}

/// Initial values, Table 3.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Initial {
    /// x(0), m.
    pub x_m: f64,
    /// y(0), m.
    pub y_m: f64,
    /// θ(0), rad.
    pub theta_rad: f64,
    /// v(0), m/s.
    pub v_mps: f64,
    /// ω(0), rad/s.
    pub omega_radps: f64,
    /// xr(0), m.
    pub xr_m: f64,
    /// yr(0), m.
    pub yr_m: f64,
    /// θr(0), rad.
    pub thetar_rad: f64,
    /// Initial adaptive state 1: τ̂d1(0) for laws A, D; τ̂n1(0) for B, C; N·m.
    pub tau_hat1_nm: f64,
    /// Initial adaptive state 2, N·m.
    pub tau_hat2_nm: f64,
}

/// Run settings.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSettings {
    /// Reference to track.
    pub reference: ReferenceName,
    /// Spiral reading (used when `reference` is spiral).
    pub spiral: SpiralReading,
    /// Dynamic loop.
    pub controller: Law,
    /// RK4 step, s.
    pub dt_s: f64,
    /// Length of the run, s.
    pub horizon_s: f64,
    /// Start of the steady phase for the metrics, s.
    pub metrics_from_s: f64,
    /// Spacing of CSV rows and figure samples, s.
    pub sample_every_s: f64,
}

/// A whole scenario file.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Table 1.
    pub vehicle: Vehicle,
    /// Table 2 and the baselines' γ.
    pub gains: Gains,
    /// The plant's true uncertainty.
    pub uncertainty: Uncertainty,
    /// Table 3.
    pub initial: Initial,
    /// Run settings.
    pub run: RunSettings,
}

impl Scenario {
    /// A shipped preset by name (`paper-table2`, `fitted`).
    pub fn preset(name: &str) -> anyhow::Result<Self> {
        let Some((_, text)) = PRESETS.iter().find(|(n, _)| *n == name) else {
            let names: Vec<_> = PRESETS.iter().map(|(n, _)| *n).collect();
            bail!("unknown preset {name:?}: expected one of {}", names.join(", "));
        };
        Self::parse(text).with_context(|| format!("preset {name}"))
    }

    /// Reads a scenario TOML file.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("in {}", path.display()))
    }

    fn parse(text: &str) -> anyhow::Result<Self> {
        let s: Scenario = toml::from_str(text)?;
        s.validate()?;
        Ok(s)
    }

    /// Sets one named value of Tables 1–3 (names as in `docs/reproduction.md`, e.g. `k1`,
    /// `tau_d1`, `x0`).
    pub fn set_param(&mut self, name: &str, value: f64) -> anyhow::Result<()> {
        let slot = self.param_slot(name).with_context(|| {
            format!("unknown parameter {name:?}: expected one of {}", PARAM_NAMES.join(", "))
        })?;
        *slot = value;
        self.validate()
    }

    fn param_slot(&mut self, name: &str) -> Option<&mut f64> {
        let (v, g, u, i) =
            (&mut self.vehicle, &mut self.gains, &mut self.uncertainty, &mut self.initial);
        Some(match name {
            "m" => &mut v.mass_kg,
            "J" => &mut v.inertia_kg_m2,
            "r" => &mut v.wheel_radius_m,
            "R" => &mut v.half_wheelbase_m,
            "k1" => &mut g.k1,
            "k2" => &mut g.k2,
            "k3" => &mut g.k3,
            "k4" => &mut g.k4,
            "k5" => &mut g.k5,
            "rho1" => &mut g.rho1,
            "rho2" => &mut g.rho2,
            "sigma1" => &mut g.sigma1,
            "sigma2" => &mut g.sigma2,
            "gamma1" => &mut g.gamma1,
            "gamma2" => &mut g.gamma2,
            "tau_d1" => &mut u.tau_d1_nm,
            "tau_d2" => &mut u.tau_d2_nm,
            "x0" => &mut i.x_m,
            "y0" => &mut i.y_m,
            "theta0" => &mut i.theta_rad,
            "v0" => &mut i.v_mps,
            "omega0" => &mut i.omega_radps,
            "xr0" => &mut i.xr_m,
            "yr0" => &mut i.yr_m,
            "thetar0" => &mut i.thetar_rad,
            "tau_hat1_0" => &mut i.tau_hat1_nm,
            "tau_hat2_0" => &mut i.tau_hat2_nm,
            _ => return None,
        })
    }

    /// Checks every value: parameters positive, initial values finite, run settings sane.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.vehicle.validate()?;
        self.gains.validate()?;
        let i = &self.initial;
        let u = &self.uncertainty;
        let finite = [
            ("initial.x_m", i.x_m),
            ("initial.y_m", i.y_m),
            ("initial.theta_rad", i.theta_rad),
            ("initial.v_mps", i.v_mps),
            ("initial.omega_radps", i.omega_radps),
            ("initial.xr_m", i.xr_m),
            ("initial.yr_m", i.yr_m),
            ("initial.thetar_rad", i.thetar_rad),
            ("initial.tau_hat1_nm", i.tau_hat1_nm),
            ("initial.tau_hat2_nm", i.tau_hat2_nm),
            ("uncertainty.tau_d1_nm", u.tau_d1_nm),
            ("uncertainty.tau_d2_nm", u.tau_d2_nm),
        ];
        for (name, value) in finite {
            if !value.is_finite() {
                bail!("{name} = {value} is out of range: must be finite");
            }
        }
        match (u.step_time_s, u.after_nm) {
            (None, None) => {}
            (Some(t), Some(after)) if t.is_finite() && after.iter().all(|v| v.is_finite()) => {}
            (t, after) => bail!(
                "uncertainty.step_time_s = {t:?} and uncertainty.after_nm = {after:?}: give both, finite, or neither"
            ),
        }
        let r = &self.run;
        if !(r.dt_s.is_finite() && r.dt_s > 0.0) {
            bail!("run.dt_s = {} is out of range: must be finite and > 0", r.dt_s);
        }
        if !(r.horizon_s.is_finite() && r.horizon_s >= r.dt_s) {
            bail!(
                "run.horizon_s = {} is out of range: must be finite and ≥ dt_s = {}",
                r.horizon_s,
                r.dt_s
            );
        }
        // RK4's stability region reaches 2.78 along the real axis and 2.83 along the
        // imaginary one: a step past 2.5 over the loop's fastest rate ends in NaN.
        let law = ControlLaw::new(self.vehicle, self.gains, r.controller)?;
        let (what, rate) = ugv_control::stability::continuous_stiffness(&law);
        if rate * r.dt_s > 2.5 {
            bail!(
                "run.dt_s = {} is out of range: the continuous loop's fastest rate {what} = \
                 {rate:.4} 1/s needs dt_s ≤ {:.3e} s for RK4 (this vehicle's sampled controller, \
                 what the gateway runs, is checked by ugv-gateway --check-config instead)",
                r.dt_s,
                2.5 / rate
            );
        }
        if r.horizon_s / r.dt_s > MAX_STEPS {
            bail!(
                "run.horizon_s = {} with dt_s = {} needs {:.3e} steps: at most {MAX_STEPS:e} allowed",
                r.horizon_s,
                r.dt_s,
                r.horizon_s / r.dt_s
            );
        }
        if !(r.sample_every_s.is_finite() && r.sample_every_s >= r.dt_s) {
            bail!(
                "run.sample_every_s = {} is out of range: must be finite and ≥ dt_s = {}",
                r.sample_every_s,
                r.dt_s
            );
        }
        if r.horizon_s / r.sample_every_s > MAX_SAMPLES {
            bail!(
                "run.horizon_s = {} with sample_every_s = {} keeps {:.3e} samples: too large for memory (at most {MAX_SAMPLES:e})",
                r.horizon_s,
                r.sample_every_s,
                r.horizon_s / r.sample_every_s
            );
        }
        if !r.metrics_from_s.is_finite() || r.metrics_from_s < 0.0 {
            bail!(
                "run.metrics_from_s = {} is out of range: must be finite and ≥ 0",
                r.metrics_from_s
            );
        }
        Ok(())
    }

    /// The reference inputs of this scenario.
    pub fn reference(&self) -> PaperReference {
        match self.run.reference {
            ReferenceName::Line => PaperReference::Line,
            ReferenceName::Sine => PaperReference::Sine,
            ReferenceName::Circle => PaperReference::Circle,
            ReferenceName::Spiral => PaperReference::Spiral(self.run.spiral),
        }
    }

    /// The true uncertainty as the core's disturbance.
    pub fn disturbance(&self) -> Disturbance {
        let u = &self.uncertainty;
        Disturbance { before: [u.tau_d1_nm, u.tau_d2_nm], step: u.step_time_s.zip(u.after_nm) }
    }

    /// The closed loop: the scenario's law around its plant.
    pub fn closed_loop(&self) -> anyhow::Result<ClosedLoop<PaperReference>> {
        Ok(ClosedLoop {
            law: ControlLaw::new(self.vehicle, self.gains, self.run.controller)?,
            reference: self.reference(),
            disturbance: self.disturbance(),
        })
    }

    /// The initial closed-loop state, Table 3.
    pub fn initial_state(&self) -> LoopState {
        let i = &self.initial;
        LoopState {
            plant: State {
                x: i.x_m,
                y: i.y_m,
                theta: i.theta_rad,
                v: i.v_mps,
                omega: i.omega_radps,
            },
            reference: Pose { x: i.xr_m, y: i.yr_m, theta: i.thetar_rad },
            adaptive: [i.tau_hat1_nm, i.tau_hat2_nm],
        }
    }
}

/// Every name `--param` accepts.
pub const PARAM_NAMES: [&str; 27] = [
    "m",
    "J",
    "r",
    "R",
    "k1",
    "k2",
    "k3",
    "k4",
    "k5",
    "rho1",
    "rho2",
    "sigma1",
    "sigma2",
    "gamma1",
    "gamma2",
    "tau_d1",
    "tau_d2",
    "x0",
    "y0",
    "theta0",
    "v0",
    "omega0",
    "xr0",
    "yr0",
    "thetar0",
    "tau_hat1_0",
    "tau_hat2_0",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_presets_are_the_core_constants_and_table3() {
        let printed = Scenario::preset("paper-table2").unwrap();
        let fitted = Scenario::preset("fitted").unwrap();
        assert_eq!(printed.gains, Gains::PAPER_TABLE2);
        assert_eq!(fitted.gains, Gains::FITTED);
        for s in [printed, fitted] {
            assert_eq!(s.vehicle, Vehicle::PAPER);
            assert_eq!(s.initial_state(), LoopState::TABLE3);
            assert_eq!(s.disturbance(), Disturbance::constant([5.0, 5.0]));
        }
    }

    #[test]
    fn params_override_and_are_validated() {
        let mut s = Scenario::preset("fitted").unwrap();
        s.set_param("k4", 12.5).unwrap();
        s.set_param("thetar0", 0.1).unwrap();
        assert_eq!(s.gains.k4, 12.5);
        assert_eq!(s.initial_state().reference.theta, 0.1);
        let err = s.set_param("R", 0.0).unwrap_err().to_string();
        assert!(err.contains("half_wheelbase_m") && err.contains("> 0"), "{err}");
        for name in PARAM_NAMES {
            assert!(s.clone().param_slot(name).is_some(), "{name} is documented but not settable");
        }
    }
}
