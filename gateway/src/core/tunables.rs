//! The tunable parameters' model: the controller's gains (k1…k3 of the kinematic loop,
//! eq. 6; k4, k5, ρ, σ, γ of the adaptive dynamic loop, eqs. 13–21), the torque limits and
//! the teleop limits, as one named table ([`PARAMS`]), and the control thread's own check of
//! a change against the current mode ([`check_live`]). The store that validates a change
//! against the config file and saves it is `crate::service::params`.

use serde::Serialize;
use ugv_control::Gains;
use ugv_planner::{Limits, TeleopLimits};

use crate::core::supervisor::Mode;

/// When a parameter may change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Live {
    /// Any time; while driving by at most a factor of [`LIVE_FACTOR`] per change.
    Tunable,
    /// Only while disarmed: it bounds the run in progress.
    Disarmed,
    /// Any time, by any step: it shapes the next plan, not the run in progress.
    Plans,
}

/// The largest factor a gain may change by in one step while the rover is driving.
pub const LIVE_FACTOR: f64 = 2.0;

/// The values the control thread runs with (Copy: a change moves no heap memory).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tunables {
    /// The gains of both loops.
    pub gains: Gains,
    /// Per-wheel torque limit, N·m.
    pub max_wheel_torque_nm: f64,
    /// Per-wheel torque slew limit, N·m/s.
    pub max_torque_slew_nm_per_s: f64,
    /// Teleop limits (also the controlled stop's deceleration).
    pub teleop: TeleopLimits,
    /// The speed of a waypoint path whose source names none, m/s.
    pub path_speed_mps: f64,
}

impl Tunables {
    /// The value of parameter `index` of [`PARAMS`].
    pub fn get(&self, index: usize) -> f64 {
        let mut copy = *self;
        *(PARAMS[index].field)(&mut copy)
    }

    /// Sets parameter `index` of [`PARAMS`] to `value`.
    pub fn set(&mut self, index: usize, value: f64) {
        *(PARAMS[index].field)(self) = value;
    }

    /// The planner's limits for a waypoint path whose source names none (a ground-station
    /// mission, a ROS 2 Path): the default ones at [`Tunables::path_speed_mps`].
    pub fn path_limits(&self) -> Limits {
        Limits { max_speed_mps: self.path_speed_mps, ..Limits::default() }
    }
}

/// One parameter.
#[derive(Debug)]
pub struct Param {
    /// The MAVLink `param_id` and HTTP name (at most 16 characters).
    pub name: &'static str,
    /// The config file's field it overrides.
    pub config: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// Range, as the config file's validation states it.
    pub range: &'static str,
    /// When it may change.
    pub live: Live,
    /// What it is.
    pub description: &'static str,
    field: fn(&mut Tunables) -> &mut f64,
}

macro_rules! param {
    ($name:literal, $config:literal, $unit:literal, $range:literal, $live:ident, $what:literal, |$t:ident| $place:expr) => {
        Param {
            name: $name,
            config: $config,
            unit: $unit,
            range: $range,
            live: Live::$live,
            description: $what,
            field: |$t: &mut Tunables| &mut $place,
        }
    };
}

/// Every parameter, in MAVLink `param_index` order.
pub static PARAMS: [Param; 19] = [
    param!("K1", "control.gains.k1", "1/s", "> 0", Tunable, "along-track gain (eq. 6)", |t| t
        .gains
        .k1),
    param!("K2", "control.gains.k2", "1/m²", "> 0", Tunable, "cross-track gain (eq. 6)", |t| t
        .gains
        .k2),
    param!("K3", "control.gains.k3", "1/m", "> 0", Tunable, "heading gain (eq. 6)", |t| t.gains.k3),
    param!("K4", "control.gains.k4", "1/s", "> 0", Tunable, "speed-error gain (eq. 13)", |t| t
        .gains
        .k4),
    param!("K5", "control.gains.k5", "1/s", "> 0", Tunable, "yaw-rate-error gain (eq. 13)", |t| t
        .gains
        .k5),
    param!("RHO1", "control.gains.rho1", "-", "> 0", Tunable, "I&I gain ρ1 (eq. 19)", |t| t
        .gains
        .rho1),
    param!("RHO2", "control.gains.rho2", "-", "> 0", Tunable, "I&I gain ρ2 (eq. 19)", |t| t
        .gains
        .rho2),
    param!("SIGMA1", "control.gains.sigma1", "-", "> 0", Tunable, "I&I gain σ1 (eq. 20)", |t| t
        .gains
        .sigma1),
    param!("SIGMA2", "control.gains.sigma2", "-", "> 0", Tunable, "I&I gain σ2 (eq. 20)", |t| t
        .gains
        .sigma2),
    param!(
        "GAMMA1",
        "control.gains.gamma1",
        "-",
        "> 0",
        Tunable,
        "adaptation gain γ1 (eqs. 14, 21)",
        |t| t.gains.gamma1
    ),
    param!(
        "GAMMA2",
        "control.gains.gamma2",
        "-",
        "> 0",
        Tunable,
        "adaptation gain γ2 (eqs. 14, 21)",
        |t| t.gains.gamma2
    ),
    param!(
        "MAX_TORQUE",
        "limits.max_wheel_torque_nm",
        "N·m",
        "[0.001, 100000]",
        Disarmed,
        "per-wheel torque limit",
        |t| t.max_wheel_torque_nm
    ),
    param!(
        "TORQUE_SLEW",
        "limits.max_torque_slew_nm_per_s",
        "N·m/s",
        "[0.001, 1e7]",
        Disarmed,
        "per-wheel torque slew limit",
        |t| t.max_torque_slew_nm_per_s
    ),
    param!(
        "TELEOP_SPEED",
        "limits.teleop.max_speed_mps",
        "m/s",
        "(0, envelope speed]",
        Disarmed,
        "teleop |v| cap",
        |t| t.teleop.max_speed_mps
    ),
    param!(
        "TELEOP_ACCEL",
        "limits.teleop.max_accel_mps2",
        "m/s²",
        "(0, envelope accel]",
        Disarmed,
        "teleop |v̇| cap, also the controlled stop's",
        |t| t.teleop.max_accel_mps2
    ),
    param!(
        "TELEOP_YAW_RATE",
        "limits.teleop.max_angular_rate_radps",
        "rad/s",
        "(0, envelope yaw rate]",
        Disarmed,
        "teleop |ω| cap",
        |t| t.teleop.max_angular_rate_radps
    ),
    param!(
        "TELEOP_YAW_ACC",
        "limits.teleop.max_angular_accel_radps2",
        "rad/s²",
        "(0, 1000]",
        Disarmed,
        "teleop |ω̇| cap",
        |t| t.teleop.max_angular_accel_radps2
    ),
    param!(
        "TELEOP_DEADLINE",
        "limits.teleop.deadline_s",
        "s",
        "(0, 60]",
        Disarmed,
        "teleop stops after this long without a setpoint",
        |t| t.teleop.deadline_s
    ),
    param!(
        "WP_SPEED",
        "limits.path_speed_mps",
        "m/s",
        "(0, envelope speed]",
        Plans,
        "speed of a mission or ROS 2 Path that names none",
        |t| t.path_speed_mps
    ),
];

/// ArduPilot Rover's names for our parameters, for ground stations that look for them
/// (MAVLink only): (theirs, ours).
pub static ALIASES: [(&str, &str); 1] = [("CRUISE_SPEED", "WP_SPEED")];

/// The index of the parameter called `name` (MAVLink names are matched without case).
pub fn index_of(name: &str) -> Option<usize> {
    PARAMS.iter().position(|p| p.name.eq_ignore_ascii_case(name))
}

/// Why the control thread refused new tunables.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RetuneError {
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
    /// The control law's own check refused the gains.
    #[error(transparent)]
    Law(#[from] ugv_control::ParamError),
}

/// Whether the step `from` → `to` may be taken in `mode` (the control thread's check, at a
/// tick boundary): while driving, limits stay as the run began and a gain changes by at most
/// [`LIVE_FACTOR`], so no single step throws the loop far from what it was tracking with.
pub fn check_live(from: &Tunables, to: &Tunables, mode: Mode) -> Result<(), RetuneError> {
    if !mode.driving() {
        return Ok(());
    }
    for (i, p) in PARAMS.iter().enumerate() {
        let (a, b) = (from.get(i), to.get(i));
        if a == b {
            continue;
        }
        let refuse = |why| Err(RetuneError::Unsafe { name: p.name, mode, why });
        match p.live {
            Live::Disarmed => return refuse("only while disarmed"),
            Live::Tunable if b > a * LIVE_FACTOR || b * LIVE_FACTOR < a => {
                return refuse("by at most a factor of 2 at a time while the rover drives");
            }
            Live::Tunable | Live::Plans => {}
        }
    }
    Ok(())
}
