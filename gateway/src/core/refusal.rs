//! Why the control loop refused a request, as a type: one variant per reason, each with the
//! [`Remedy`] that clears it. The words for a remedy belong to the adapter that answers (HTTP
//! says `POST /v1/reset`, Zenoh says `cmd reset`, a ground station, which has no reset of its
//! own, names those two), so the refusal itself states only the fact.

use ugv_backend::FaultKind;

use crate::core::supervisor::Mode;

/// What a refused request asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Arm the drives.
    Arm,
    /// Disarm the drives.
    Disarm,
    /// Clear a latched mode.
    Reset,
    /// Take a trajectory.
    AcceptTrajectory,
    /// Take a teleop setpoint.
    Teleop,
}

impl std::fmt::Display for Action {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Action::Arm => "arm",
            Action::Disarm => "disarm",
            Action::Reset => "reset",
            Action::AcceptTrajectory => "accept a trajectory",
            Action::Teleop => "teleop",
        })
    }
}

/// A request the control loop does not take now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// Fault or EStopped is latched.
    #[error("cannot {action} while {mode:?}")]
    Latched {
        /// What was asked.
        action: Action,
        /// The latched mode.
        mode: Mode,
    },
    /// An arm while already driving.
    #[error("cannot arm while {0:?}: already armed")]
    AlreadyArmed(Mode),
    /// A disarm while disarmed.
    #[error("cannot disarm while Disarmed: already disarmed")]
    AlreadyDisarmed,
    /// A reset with nothing latched.
    #[error("cannot reset while {0:?}: nothing is latched")]
    NothingLatched(Mode),
    /// An arm before the vehicle reported a fresh state.
    #[error("cannot arm while Disarmed: no fresh state from the vehicle yet")]
    NoFreshState,
    /// An arm the back end is not ready for (no link yet, drive feedback too slow).
    #[error("cannot arm while Disarmed: {}", not_ready(*.0))]
    NotReady(FaultKind),
    /// An arm the back end refused with a fatal fault, which latched.
    #[error("cannot arm: the back end refused (see the fault in the log)")]
    BackendFault,
    /// A limit was exceeded and the rover is stopping to a fault.
    #[error("cannot {0} while a limit was exceeded and the rover stops to a fault")]
    Stopping(Action),
    /// A request that needs the drives armed.
    #[error("cannot {action} while {mode:?}: not armed")]
    NotArmed {
        /// What was asked.
        action: Action,
        /// The mode that refused it.
        mode: Mode,
    },
}

fn not_ready(kind: FaultKind) -> &'static str {
    match kind {
        FaultKind::FeedbackTooSlow => {
            "the drives' feedback is too slow (encoder estimates must come at 100 Hz or faster, \
             heartbeats within half of backend.feedback_timeout_s)"
        }
        FaultKind::LinkLost | FaultKind::StateTimeout => "no link to the vehicle yet",
        _ => "the back end is not ready",
    }
}

/// What clears a refusal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Remedy {
    /// Reset the latched mode first.
    Reset,
    /// Arm first.
    Arm,
    /// Ask again once the vehicle reports.
    Retry,
    /// Set the drives up as the docs say (`docs/gateway.md`, "Drive settings the gateway
    /// expects").
    DriveSettings,
    /// Wait for the stop, then reset its fault.
    WaitThenReset,
    /// Nothing to do: the request was already fulfilled, or makes no sense now.
    Nothing,
}

impl Refusal {
    /// What clears it.
    pub fn remedy(&self) -> Remedy {
        match self {
            Refusal::Latched { .. } | Refusal::BackendFault => Remedy::Reset,
            Refusal::NotArmed { .. } => Remedy::Arm,
            Refusal::NoFreshState => Remedy::Retry,
            Refusal::NotReady(FaultKind::FeedbackTooSlow) => Remedy::DriveSettings,
            Refusal::NotReady(_) => Remedy::Retry,
            Refusal::Stopping(_) => Remedy::WaitThenReset,
            Refusal::AlreadyArmed(_) | Refusal::AlreadyDisarmed | Refusal::NothingLatched(_) => {
                Remedy::Nothing
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_refusal_states_the_fact_and_leaves_the_advice_to_the_adapter() {
        let r = Refusal::Latched { action: Action::Arm, mode: Mode::EStopped };
        assert_eq!(r.to_string(), "cannot arm while EStopped");
        assert_eq!(r.remedy(), Remedy::Reset);
        let slow = Refusal::NotReady(FaultKind::FeedbackTooSlow);
        assert!(slow.to_string().contains("100 Hz"), "{slow}");
        assert_eq!(slow.remedy(), Remedy::DriveSettings);
        assert_eq!(Refusal::NotReady(FaultKind::LinkLost).remedy(), Remedy::Retry);
        let teleop = Refusal::NotArmed { action: Action::Teleop, mode: Mode::Disarmed };
        assert_eq!(teleop.to_string(), "cannot teleop while Disarmed: not armed");
        assert_eq!(teleop.remedy(), Remedy::Arm);
        for r in [Refusal::AlreadyDisarmed, Refusal::NothingLatched(Mode::Armed)] {
            assert!(!r.to_string().contains("POST"), "{r}");
            assert_eq!(r.remedy(), Remedy::Nothing);
        }
    }
}
