//! The one interface every vehicle back end implements — the embedded simulator, the
//! SocketCAN motor drivers, the MAVLink rover link — so that the gateway's control thread
//! drives them all the same way: the newest timestamped state in, the newest wheel-torque
//! command out, arm and disarm, and a classified fault when something is wrong.
//!
//! Every method is non-blocking and allocation-free: the control thread calls them inside
//! its tick. Back ends with I/O of their own run it elsewhere (a thread or a Tokio task)
//! and exchange values with these methods through latest-value slots.

use std::time::Instant;

use ugv_control::{State, WheelTorques};

/// A state measurement and when it was taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample {
    /// When the state was measured (the back end's receive time where it has one).
    pub stamp: Instant,
    /// The vehicle state ζ in the world frame (ENU, FLU body).
    pub state: State,
}

/// What went wrong in a back end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FaultKind {
    /// No state sample within the back end's own timeout.
    #[error("no state from the vehicle within the timeout")]
    StateTimeout,
    /// The link to the vehicle is gone (heartbeat lost, peer closed).
    #[error("link to the vehicle lost")]
    LinkLost,
    /// A motor drive reported an error.
    #[error("a motor drive reported an error")]
    DriveError,
    /// The bus is off or reports errors.
    #[error("bus error")]
    BusError,
    /// The vehicle refused to arm.
    #[error("the vehicle refused to arm")]
    ArmRefused,
}

/// A classified fault: fatal ones stop the vehicle and latch; transient ones may clear.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{kind} ({})", if *.fatal { "fatal" } else { "transient" })]
pub struct Fault {
    /// What went wrong.
    pub kind: FaultKind,
    /// Whether the vehicle must stop and the fault latch.
    pub fatal: bool,
}

/// A vehicle back end, as the gateway's control thread sees it.
pub trait Backend: Send {
    /// A short name for logs (`sim`, `odrive-can`, `mavlink`).
    fn name(&self) -> &'static str;

    /// The newest state sample, if one has ever arrived. Never blocks.
    fn latest_state(&mut self) -> Option<StateSample>;

    /// Hands over the newest wheel-torque command, N·m. Replaces any command not yet sent
    /// (a back end never queues old commands). Never blocks.
    fn command(&mut self, torques: WheelTorques);

    /// Asks the vehicle to enable its drives.
    fn arm(&mut self) -> Result<(), Fault>;

    /// Disables the drives (zero torque, brakes where the vehicle has them).
    fn disarm(&mut self);

    /// The current fault, if any.
    fn fault(&self) -> Option<Fault>;

    /// Clears latched faults (the gateway's reset), asking the drives to clear theirs.
    fn reset(&mut self);
}
