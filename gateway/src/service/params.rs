//! Tunable parameters: the controller's gains (k1…k3 of the kinematic loop, eq. 6; k4, k5,
//! ρ, σ, γ of the adaptive dynamic loop, eqs. 13–21), the torque limits and the teleop
//! limits, as one named table that MAVLink (PARAM_*), HTTP (`/v1/params`) and `docs/gateway.md`
//! share.
//!
//! A change is checked by the config file's own validation (a candidate config with the new
//! values must pass [`Config::validate`], so the same error names the same field), then sent
//! to the control thread, which refuses it where it would be unsafe in the current mode
//! ([`check_live`]) and otherwise applies it between two ticks without allocating. Nothing is
//! written to disk unless the gateway runs with `--params-file`.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;

use ugv_backend::Lock;

use crate::config::{Config, ConfigError};
use crate::core::supervisor::Mode;
pub use crate::core::tunables::{
    LIVE_FACTOR, Live, PARAMS, Param, RetuneError, Tunables, check_live, index_of,
};

/// Why a change was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// No parameter has that name.
    #[error("unknown parameter {0:?}: see GET /v1/params for the list")]
    Unknown(String),
    /// The config file's validation refused the new value.
    #[error("{name}: {error}")]
    Invalid {
        /// The parameter.
        name: &'static str,
        /// The config file's error for its field.
        error: ConfigError,
    },
    /// The control law's own check refused the gains.
    #[error(transparent)]
    Law(#[from] ugv_control::ParamError),
    /// Unsafe in the current mode.
    #[error("{name} may change {why} (now {mode:?})")]
    Unsafe {
        /// The parameter.
        name: &'static str,
        /// The mode that refused it.
        mode: Mode,
        /// What would be allowed.
        why: &'static str,
    },
}

impl ParamError {
    /// The parameter at fault, when known.
    pub fn name(&self) -> Option<&str> {
        match self {
            ParamError::Unknown(n) => Some(n),
            ParamError::Invalid { name, .. } | ParamError::Unsafe { name, .. } => Some(name),
            ParamError::Law(e) => Some(e.name),
        }
    }
}

impl From<RetuneError> for ParamError {
    fn from(e: RetuneError) -> Self {
        match e {
            RetuneError::Unsafe { name, mode, why } => ParamError::Unsafe { name, mode, why },
            RetuneError::Law(e) => ParamError::Law(e),
        }
    }
}

/// The current parameters, owned by the async side; the control thread holds its own copy.
pub struct Params {
    config: Lock<Config>,
    /// Changes applied so far.
    revision: AtomicU64,
    file: Option<PathBuf>,
}

/// One parameter as `GET /v1/params` shows it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct ParamView {
    /// Name (also the MAVLink `param_id`).
    pub name: &'static str,
    /// Current value.
    pub value: f64,
    /// Unit.
    pub unit: &'static str,
    /// Allowed range.
    pub range: &'static str,
    /// When it may change.
    pub live: Live,
    /// The config field it overrides.
    pub config: &'static str,
    /// What it is.
    pub description: &'static str,
}

impl Params {
    /// The parameters of `config`; with `file`, changes are saved there.
    pub fn new(config: Config, file: Option<PathBuf>) -> Self {
        Params { config: Lock::new(config), revision: AtomicU64::new(0), file }
    }

    /// The vehicle model the gateway runs with.
    pub fn vehicle(&self) -> ugv_control::Vehicle {
        self.config.lock().vehicle
    }

    /// The values now.
    pub fn tunables(&self) -> Tunables {
        self.config.lock().tunables()
    }

    /// Changes applied so far (for "has anything changed since").
    pub fn revision(&self) -> u64 {
        self.revision.load(Ordering::Acquire)
    }

    /// Every parameter with its value.
    pub fn view(&self) -> Vec<ParamView> {
        let t = self.tunables();
        PARAMS
            .iter()
            .enumerate()
            .map(|(i, p)| ParamView {
                name: p.name,
                value: t.get(i),
                unit: p.unit,
                range: p.range,
                live: p.live,
                config: p.config,
                description: p.description,
            })
            .collect()
    }

    /// The values with `changes` made, checked by the config file's validation.
    pub fn candidate(&self, changes: &[(usize, f64)]) -> Result<Tunables, ParamError> {
        let mut config = self.config.lock().clone();
        let mut t = config.tunables();
        for &(i, v) in changes {
            t.set(i, v);
        }
        config.set_tunables(&t);
        config.validate().map_err(|error| {
            let name = PARAMS.iter().find(|p| p.config == error.field).map_or("", |p| p.name);
            ParamError::Invalid { name, error }
        })?;
        Ok(t)
    }

    /// Records `t` as applied by the control thread (and saves it with `--params-file`).
    pub fn commit(&self, t: Tunables) -> std::io::Result<()> {
        let mut config = self.config.lock();
        let old = config.tunables();
        config.set_tunables(&t);
        for (i, p) in PARAMS.iter().enumerate() {
            if old.get(i) != t.get(i) {
                tracing::info!(
                    name = p.name,
                    old = old.get(i),
                    new = t.get(i),
                    "parameter changed"
                );
            }
        }
        self.revision.fetch_add(1, Ordering::AcqRel);
        drop(config);
        match &self.file {
            Some(path) => save(path, &t),
            None => Ok(()),
        }
    }
}

/// The parameters as a JSON object `{"K1": 10.0, …}`, written whole and renamed into place.
fn save(path: &std::path::Path, t: &Tunables) -> std::io::Result<()> {
    let values: serde_json::Map<String, serde_json::Value> =
        PARAMS.iter().enumerate().map(|(i, p)| (p.name.to_string(), t.get(i).into())).collect();
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, serde_json::to_vec_pretty(&values)?)?;
    std::fs::rename(tmp, path)
}

/// The changes a `--params-file` holds (`{"K1": 12.0, …}`); a missing file is no change.
pub fn load(path: &std::path::Path) -> anyhow::Result<Vec<(usize, f64)>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e.into()),
    };
    let values: std::collections::BTreeMap<String, f64> = serde_json::from_str(&text)?;
    values
        .into_iter()
        .map(|(name, v)| {
            index_of(&name)
                .map(|i| (i, v))
                .ok_or_else(|| anyhow::anyhow!("{}", ParamError::Unknown(name)))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> Config {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/sim.toml");
        Config::load(std::path::Path::new(path)).unwrap()
    }

    #[test]
    fn every_parameter_reads_and_writes_its_own_config_field() {
        let params = Params::new(config(), None);
        for (i, p) in PARAMS.iter().enumerate() {
            assert!(p.name.len() <= 16, "{} is too long for a MAVLink param_id", p.name);
            let old = params.tunables().get(i);
            let t = params.candidate(&[(i, old * 0.75)]).unwrap();
            assert_eq!(t.get(i), old * 0.75, "{}", p.name);
            let others = (0..PARAMS.len()).filter(|&j| j != i);
            assert!(others.clone().all(|j| t.get(j) == params.tunables().get(j)), "{}", p.name);
            let mut c = config();
            c.set_tunables(&t);
            assert_eq!(c.tunables(), t);
        }
    }

    #[test]
    fn the_config_files_validation_refuses_bad_values_and_names_the_parameter() {
        let params = Params::new(config(), None);
        let k1 = index_of("k1").unwrap();
        for bad in [f64::NAN, -1.0, 0.0, f64::INFINITY] {
            let e = params.candidate(&[(k1, bad)]).unwrap_err();
            assert_eq!(e.name(), Some("K1"), "{e}");
            assert!(e.to_string().starts_with("K1: control.gains.k1 = "), "{e}");
        }
        let speed = index_of("TELEOP_SPEED").unwrap();
        let e = params.candidate(&[(speed, 1e3)]).unwrap_err();
        assert!(e.to_string().contains("limits.teleop.max_speed_mps"), "{e}");
    }

    #[test]
    fn while_driving_gains_change_by_at_most_a_factor_of_two_and_limits_not_at_all() {
        let params = Params::new(config(), None);
        let now = params.tunables();
        let k1 = index_of("K1").unwrap();
        let set = |i: usize, v: f64| params.candidate(&[(i, v)]).unwrap();
        let k = now.get(k1);
        assert!(check_live(&now, &set(k1, k * 1.2), Mode::Tracking).is_ok());
        assert!(check_live(&now, &set(k1, k * 2.0), Mode::Armed).is_ok());
        let e = check_live(&now, &set(k1, k * 2.5), Mode::Tracking).unwrap_err();
        assert_eq!(
            e.to_string(),
            "K1 may change by at most a factor of 2 at a time while the rover drives (now Tracking)"
        );
        assert!(check_live(&now, &set(k1, k / 2.5), Mode::Finished).is_err());
        assert!(check_live(&now, &set(k1, k * 5.0), Mode::Disarmed).is_ok());
        let torque = index_of("MAX_TORQUE").unwrap();
        let lower = set(torque, now.get(torque) / 2.0);
        let e = check_live(&now, &lower, Mode::Armed).unwrap_err();
        assert_eq!(e.to_string(), "MAX_TORQUE may change only while disarmed (now Armed)");
        assert!(check_live(&now, &lower, Mode::Fault).is_ok());
    }
}
