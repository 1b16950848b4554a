//! The supervisor: the gateway's mode machine and its torque limits.
//!
//! Disarmed → Armed (holding its pose) → Tracking → Finished (holding the last pose), with
//! Fault and EStopped latched until an explicit reset. Any fault, e-stop or disarm zeroes
//! the torque at once; otherwise torques are clamped per wheel and slew-limited.

use serde::Serialize;
use ugv_backend::FaultKind;
use ugv_control::WheelTorques;

use crate::core::refusal::{Action, Refusal};

/// The gateway's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Drives off (where every gateway starts).
    #[default]
    Disarmed,
    /// Drives on, holding the pose it armed at.
    Armed,
    /// Following a trajectory (or the teleop stream).
    Tracking,
    /// A trajectory ended; holding its last pose.
    Finished,
    /// A fault stopped the vehicle; latched until reset.
    Fault,
    /// An operator e-stop; latched until reset.
    EStopped,
}

impl Mode {
    /// Whether the drives are enabled and the controller commands torque.
    pub fn driving(self) -> bool {
        matches!(self, Mode::Armed | Mode::Tracking | Mode::Finished)
    }

    /// Numeric code for metrics.
    pub fn code(self) -> u8 {
        self as u8
    }
}

/// Why the mode changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    /// POST /v1/arm (or a Zenoh/MAVLink arm).
    ArmRequested,
    /// POST /v1/disarm.
    DisarmRequested,
    /// POST /v1/estop.
    EStop,
    /// POST /v1/reset.
    Reset,
    /// A trajectory or teleop stream began.
    TrajectoryStarted,
    /// A trajectory reached its end.
    TrajectoryFinished,
    /// A controlled stop (DELETE, teleop deadline) came to rest.
    Stopped,
    /// No fresh state within `limits.state_timeout_s`.
    StaleState,
    /// NaN or infinity in the state or the controller's output.
    NotFinite,
    /// The back end reported a fatal fault, or refused to arm.
    Backend,
    /// The gateway is shutting down.
    Shutdown,
    /// The back end was not ready to arm (no link to the vehicle yet).
    NotReady,
    /// The measured speed or yaw rate left the vehicle envelope (`limits.envelope`).
    Envelope,
    /// The rover stayed too far from its reference (`limits.tracking`).
    TrackingError,
    /// A trajectory about to become active starts farther from the rover than
    /// `limits.max_start_offset_m`: it was dropped.
    StartTooFar,
    /// The adaptive loop diverged: an estimate reached `control.estimate_bound_nm`, or the
    /// wheels were saturated in most of the last two seconds.
    Diverged,
    /// A state the vehicle cannot have reached: a jump of position or heading beyond the
    /// envelope, or a timestamp older than the last.
    ImplausibleState,
}

/// A mode change.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
pub struct Transition {
    /// Mode before.
    pub from: Mode,
    /// Mode after.
    pub to: Mode,
    /// Why.
    pub reason: Reason,
    /// The back end's fault, when `reason` is `backend`.
    #[serde(skip)]
    pub fault: Option<FaultKind>,
}

/// Why the supervisor latched Fault or EStopped (`GET /v1/state` until a reset).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
pub struct Latched {
    /// Why the mode latched.
    pub reason: Reason,
    /// The back end's fault, when `reason` is `backend` (e.g. `vehicle_disarmed`).
    pub fault: Option<&'static str>,
}

/// The mode machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Supervisor {
    mode: Mode,
    latched: Option<Latched>,
}

impl Default for Supervisor {
    fn default() -> Self {
        Supervisor { mode: Mode::Disarmed, latched: None }
    }
}

impl Supervisor {
    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Why the current Fault or EStopped latched; none in the other modes.
    pub fn latched(&self) -> Option<Latched> {
        self.latched
    }

    fn go(&mut self, to: Mode, reason: Reason) -> Transition {
        let from = self.mode;
        self.mode = to;
        Transition { from, to, reason, fault: None }
    }

    /// Arms: only from Disarmed.
    pub fn arm(&mut self) -> Result<Transition, Refusal> {
        match self.mode {
            Mode::Disarmed => Ok(self.go(Mode::Armed, Reason::ArmRequested)),
            mode @ (Mode::Fault | Mode::EStopped) => {
                Err(Refusal::Latched { action: Action::Arm, mode })
            }
            mode => Err(Refusal::AlreadyArmed(mode)),
        }
    }

    /// Disarms from any driving mode; a latched mode stays latched.
    pub fn disarm(&mut self) -> Result<Transition, Refusal> {
        match self.mode {
            m if m.driving() => Ok(self.go(Mode::Disarmed, Reason::DisarmRequested)),
            Mode::Disarmed => Err(Refusal::AlreadyDisarmed),
            mode => Err(Refusal::Latched { action: Action::Disarm, mode }),
        }
    }

    /// E-stop: from anywhere, latched.
    pub fn estop(&mut self) -> Transition {
        self.latched = Some(Latched { reason: Reason::EStop, fault: None });
        self.go(Mode::EStopped, Reason::EStop)
    }

    /// Clears a latched Fault or EStopped into Disarmed.
    pub fn reset(&mut self) -> Result<Transition, Refusal> {
        match self.mode {
            Mode::Fault | Mode::EStopped => {
                self.latched = None;
                Ok(self.go(Mode::Disarmed, Reason::Reset))
            }
            mode => Err(Refusal::NothingLatched(mode)),
        }
    }

    /// A fault: latches unless already latched.
    pub fn fault(&mut self, reason: Reason, fault: Option<FaultKind>) -> Option<Transition> {
        match self.mode {
            Mode::Fault | Mode::EStopped => None,
            _ => {
                self.latched = Some(Latched { reason, fault: fault.map(FaultKind::code) });
                Some(Transition { fault, ..self.go(Mode::Fault, reason) })
            }
        }
    }

    /// A driving mode changes with the reference: Tracking, Finished or back to Armed.
    pub fn follow(&mut self, to: Mode, reason: Reason) -> Option<Transition> {
        (self.mode.driving() && self.mode != to).then(|| self.go(to, reason))
    }
}

/// Clamps each wheel torque to ±max and its change to ±slew·dt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TorqueLimiter {
    max: f64,
    slew: f64,
    last: WheelTorques,
}

const ZERO: WheelTorques = WheelTorques { right: 0.0, left: 0.0 };

impl TorqueLimiter {
    /// A limiter starting from zero torque.
    pub fn new(max_nm: f64, slew_nm_per_s: f64) -> Self {
        TorqueLimiter { max: max_nm, slew: slew_nm_per_s, last: ZERO }
    }

    /// New limits from the next tick on (the last torque stays, so the slew limit holds).
    pub fn set_limits(&mut self, max_nm: f64, slew_nm_per_s: f64) {
        (self.max, self.slew) = (max_nm, slew_nm_per_s);
    }

    /// The limited torque for `desired` after `dt` seconds.
    pub fn apply(&mut self, desired: WheelTorques, dt: f64) -> WheelTorques {
        let step = self.slew * dt.max(0.0);
        let limit =
            |want: f64, last: f64| want.clamp(-self.max, self.max).clamp(last - step, last + step);
        self.last = WheelTorques {
            right: limit(desired.right, self.last.right),
            left: limit(desired.left, self.last.left),
        };
        self.last
    }

    /// The torque last returned.
    pub fn last(&self) -> WheelTorques {
        self.last
    }

    /// Zero torque now, bypassing the slew limit (fault, e-stop, disarm).
    pub fn zero(&mut self) -> WheelTorques {
        self.last = ZERO;
        ZERO
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_follow_the_documented_machine() {
        let mut s = Supervisor::default();
        assert!(s.reset().is_err());
        assert_eq!(s.arm().unwrap().to, Mode::Armed);
        assert!(s.arm().is_err());
        assert_eq!(s.follow(Mode::Tracking, Reason::TrajectoryStarted).unwrap().to, Mode::Tracking);
        assert_eq!(s.fault(Reason::StaleState, None).unwrap().to, Mode::Fault);
        assert!(s.fault(Reason::NotFinite, None).is_none(), "latched: the first fault stays");
        let refusal = s.arm().unwrap_err();
        assert_eq!(refusal, Refusal::Latched { action: Action::Arm, mode: Mode::Fault });
        assert_eq!(refusal.remedy(), crate::core::refusal::Remedy::Reset);
        assert!(
            s.follow(Mode::Tracking, Reason::TrajectoryStarted).is_none(),
            "no tracking while faulted"
        );
        assert_eq!(s.reset().unwrap().to, Mode::Disarmed);
        s.arm().unwrap();
        assert_eq!(s.estop().to, Mode::EStopped);
        assert!(s.disarm().is_err(), "an e-stop is not undone by disarm");
        assert_eq!(s.reset().unwrap().to, Mode::Disarmed);
    }

    #[test]
    fn torque_limits_clamp_and_slew() {
        let mut l = TorqueLimiter::new(10.0, 100.0);
        let big = WheelTorques { right: 50.0, left: -50.0 };
        assert_eq!(l.apply(big, 0.01), WheelTorques { right: 1.0, left: -1.0 });
        for _ in 0..20 {
            l.apply(big, 0.01);
        }
        assert_eq!(l.apply(big, 0.01), WheelTorques { right: 10.0, left: -10.0 });
        assert_eq!(l.zero(), ZERO);
        assert_eq!(l.apply(big, 0.002), WheelTorques { right: 0.2, left: -0.2 });
    }
}
