//! What the service took from any source (HTTP, Zenoh, ROS 2, a ground station), as events
//! for the record: an accepted reference, a mode command and its answer, a teleop setpoint.

use serde::Serialize;
use ugv_planner::TrajectoryRequest;
use ugv_planner::teleop::TeleopSetpoint;

use crate::core::failsafe::{FailsafeAction, FailsafeSource};
use crate::service::SubmitMode;

/// One thing the service took.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum ServiceEvent {
    /// A trajectory accepted.
    Reference {
        /// Its id.
        id: u64,
        /// Replacing the active one, or queued.
        mode: SubmitMode,
        /// The request as sent.
        request: TrajectoryRequest,
    },
    /// A mode command (`arm`, `disarm`, `reset`, `estop`, `stop`) and its answer.
    Command {
        /// The command.
        command: &'static str,
        /// `ok` or the refusal, in words.
        result: String,
    },
    /// An operator failsafe: tripped (with how long the operator had been silent) or cleared
    /// (no `silent_s`: heard again).
    Failsafe {
        /// Whose silence.
        source: FailsafeSource,
        /// What it makes the rover do.
        action: FailsafeAction,
        /// Silent this long when it tripped, s; none when the operator is back.
        silent_s: Option<f64>,
    },
    /// A teleop setpoint handed to the control loop.
    Teleop {
        /// The setpoint.
        setpoint: TeleopSetpoint,
    },
}
