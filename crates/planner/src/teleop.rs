//! Live teleoperation: an operator's (v, ω) setpoints at 10–50 Hz become a reference by
//! integrating eq. (3) forward from the current reference pose. The inputs move towards
//! the newest setpoint within acceleration limits, so v̇r, ω̇r stay bounded; past the
//! deadline without a setpoint (default 0.5 s, as ros2_control's `cmd_vel_timeout`) the
//! target becomes rest and the reference decelerates to a stop within the same limits.

use serde::{Deserialize, Serialize};
use ugv_control::integrate::rk4_step;
use ugv_control::reference::{Inputs, Pose, ReferenceSystem, Sample};

use crate::error::{PlanError, finite, positive};

/// One operator setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TeleopSetpoint {
    /// Desired speed, m/s.
    pub v_mps: f64,
    /// Desired yaw rate, rad/s.
    pub omega_radps: f64,
}

/// Limits and deadline of the teleoperation stream.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct TeleopLimits {
    /// |v| cap, m/s.
    pub max_speed_mps: f64,
    /// |v̇| cap, m/s².
    pub max_accel_mps2: f64,
    /// |ω| cap, rad/s.
    pub max_angular_rate_radps: f64,
    /// |ω̇| cap, rad/s².
    pub max_angular_accel_radps2: f64,
    /// Time without a setpoint after which the reference stops, s.
    pub deadline_s: f64,
}

impl Default for TeleopLimits {
    fn default() -> Self {
        TeleopLimits {
            max_speed_mps: 1.0,
            max_accel_mps2: 0.5,
            max_angular_rate_radps: 1.5,
            max_angular_accel_radps2: 3.0,
            deadline_s: 0.5,
        }
    }
}

impl TeleopLimits {
    /// Checks every limit is finite and > 0.
    pub fn validate(&self) -> Result<(), PlanError> {
        positive(|| "max_speed_mps".into(), self.max_speed_mps)?;
        positive(|| "max_accel_mps2".into(), self.max_accel_mps2)?;
        positive(|| "max_angular_rate_radps".into(), self.max_angular_rate_radps)?;
        positive(|| "max_angular_accel_radps2".into(), self.max_angular_accel_radps2)?;
        positive(|| "deadline_s".into(), self.deadline_s).map(|_| ())
    }
}

/// The teleoperation reference, advanced tick by tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Teleop {
    limits: TeleopLimits,
    t: f64,
    pose: Pose,
    v: f64,
    omega: f64,
    /// Rates applied over the last tick (v̇r, ω̇r).
    dv: f64,
    domega: f64,
    target: (f64, f64),
    last_setpoint: f64,
}

impl Teleop {
    /// A stream starting at rest at `start` at time `t0`, s.
    pub fn new(start: Pose, t0: f64, limits: TeleopLimits) -> Self {
        Teleop {
            limits,
            t: t0,
            pose: start,
            v: 0.0,
            omega: 0.0,
            dv: 0.0,
            domega: 0.0,
            target: (0.0, 0.0),
            last_setpoint: t0,
        }
    }

    /// A stream already moving at (`v`, `omega`) that brakes to rest at once within the
    /// limits: the controlled stop of a trajectory cancelled mid-way.
    pub fn stopping(start: Pose, v: f64, omega: f64, t0: f64, limits: TeleopLimits) -> Self {
        Teleop { v, omega, last_setpoint: f64::NEG_INFINITY, ..Teleop::new(start, t0, limits) }
    }

    /// Takes a setpoint received at time `now`, s; clamped to the speed limits. A non-finite
    /// value is rejected and changes nothing.
    pub fn setpoint(&mut self, now: f64, sp: TeleopSetpoint) -> Result<(), PlanError> {
        let v = finite(|| "v_mps".into(), sp.v_mps)?;
        let w = finite(|| "omega_radps".into(), sp.omega_radps)?;
        let (vm, wm) = (self.limits.max_speed_mps, self.limits.max_angular_rate_radps);
        self.target = (v.clamp(-vm, vm), w.clamp(-wm, wm));
        self.last_setpoint = now;
        Ok(())
    }

    /// True when the deadline has passed without a setpoint (the reference is stopping).
    pub fn expired(&self) -> bool {
        self.t - self.last_setpoint > self.limits.deadline_s
    }

    /// True when expired and at rest.
    pub fn stopped(&self) -> bool {
        self.expired() && self.v == 0.0 && self.omega == 0.0
    }

    /// Advances the reference by `dt`, s.
    pub fn advance(&mut self, dt: f64) {
        if !(dt > 0.0 && dt.is_finite()) {
            return;
        }
        let (tv, tw) = if self.expired() { (0.0, 0.0) } else { self.target };
        let step =
            |current: f64, target: f64, rate: f64| ((target - current) / dt).clamp(-rate, rate);
        self.dv = step(self.v, tv, self.limits.max_accel_mps2);
        self.domega = step(self.omega, tw, self.limits.max_angular_accel_radps2);
        // Eq. (3) under the inputs ramping linearly over the tick.
        let (t0, v0, w0, dv, dw) = (self.t, self.v, self.omega, self.dv, self.domega);
        let ramp =
            |t: f64| Inputs { v: v0 + dv * (t - t0), omega: w0 + dw * (t - t0), dv, domega: dw };
        let p = [self.pose.x, self.pose.y, self.pose.theta];
        let [x, y, theta] = rk4_step(&ReferenceSystem(&ramp), t0, &p, dt);
        self.pose = Pose { x, y, theta };
        // Land exactly on the target when the last step reaches it.
        self.v =
            if (self.v + self.dv * dt - tv).abs() < 1e-12 { tv } else { self.v + self.dv * dt };
        self.omega = if (self.omega + self.domega * dt - tw).abs() < 1e-12 {
            tw
        } else {
            self.omega + self.domega * dt
        };
        self.t += dt;
    }

    /// The reference now: pose, inputs and the rates of the last tick.
    pub fn sample(&self) -> Sample {
        Sample {
            pose: self.pose,
            inputs: Inputs { v: self.v, omega: self.omega, dv: self.dv, domega: self.domega },
        }
    }

    /// Current time of the stream, s.
    pub fn time(&self) -> f64 {
        self.t
    }
}
