//! The one interface every vehicle back end implements — the embedded simulator, the
//! SocketCAN motor drivers, the MAVLink rover link — so that the gateway's control thread
//! drives them all the same way: the newest timestamped state in, the newest wheel-torque
//! command out, arm and disarm, and a classified fault when something is wrong.
//!
//! Every method is non-blocking and allocation-free: the control thread calls them inside
//! its tick. Back ends with I/O of their own run it elsewhere (a thread or a Tokio task)
//! and exchange values with these methods through latest-value slots.

mod inject;
mod lock;
mod slot;
mod wire;

use std::time::Instant;

pub use inject::{inject_panic, panic_once_in};
pub use lock::Lock;
#[cfg(feature = "lock-count")]
pub use lock::locks_taken;
pub use slot::FaultSlot;
pub use wire::{MAX_MAVLINK_PACKET, WireFrame, WireInbox, WireRecord, WireTap};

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
    /// Messages on the link that did not decode.
    #[error("malformed messages on the link")]
    Malformed,
    /// A drive's own watchdog expired: it got no setpoint within its timeout and went idle.
    #[error("a drive's watchdog expired (no setpoint within its timeout)")]
    WatchdogExpired,
    /// A drive left closed-loop control while armed, or never entered it.
    #[error("a drive is not in closed-loop control")]
    AxisIdle,
    /// A NaN, infinite or physically absurd value from the vehicle, rejected at the decoder.
    #[error("a non-finite or implausible value from the vehicle")]
    BadValue,
    /// The vehicle's feedback comes slower than the gateway needs to control it.
    #[error("the vehicle's feedback is too slow")]
    FeedbackTooSlow,
    /// The vehicle disarmed itself while the gateway had it armed (an autopilot failsafe, a
    /// kill switch, a ground station on another link).
    #[error("the vehicle disarmed itself")]
    VehicleDisarmed,
    /// The vehicle left the mode the gateway put it in (OFFBOARD, GUIDED), so it no longer
    /// follows our setpoints.
    #[error("the vehicle left the mode the gateway asked for")]
    ModeLeft,
}

impl FaultKind {
    /// A stable snake_case name, for APIs and metrics.
    pub const fn code(self) -> &'static str {
        match self {
            FaultKind::StateTimeout => "state_timeout",
            FaultKind::LinkLost => "link_lost",
            FaultKind::DriveError => "drive_error",
            FaultKind::BusError => "bus_error",
            FaultKind::ArmRefused => "arm_refused",
            FaultKind::Malformed => "malformed",
            FaultKind::WatchdogExpired => "watchdog_expired",
            FaultKind::AxisIdle => "axis_idle",
            FaultKind::BadValue => "bad_value",
            FaultKind::FeedbackTooSlow => "feedback_too_slow",
            FaultKind::VehicleDisarmed => "vehicle_disarmed",
            FaultKind::ModeLeft => "mode_left",
        }
    }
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

/// What the vehicle behind a back end closes its own loop on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Actuation {
    /// Wheel torques: the gateway runs both loops (eqs. 6 and 21).
    #[default]
    WheelTorque,
    /// Body velocity (v, ω): the vehicle runs its own inner loop; the gateway runs only the
    /// kinematic loop of eq. (6) and sends its (vd, ωd).
    BodyVelocity,
}

/// One tick's command: a back end uses the part its [`Actuation`] names.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Command {
    /// Wheel torques, N·m.
    pub torques: WheelTorques,
    /// Desired forward speed vd, m/s.
    pub v_mps: f64,
    /// Desired yaw rate ωd (counter-clockwise), rad/s.
    pub omega_radps: f64,
}

impl Command {
    /// Zero torque and zero velocity.
    pub const STOP: Command =
        Command { torques: WheelTorques { right: 0.0, left: 0.0 }, v_mps: 0.0, omega_radps: 0.0 };

    /// A torque command (velocity zero).
    pub fn torque(torques: WheelTorques) -> Command {
        Command { torques, ..Command::STOP }
    }
}

/// A vehicle back end, as the gateway's control thread sees it.
pub trait Backend: Send {
    /// A short name for logs (`sim`, `odrive-can`, `mavlink`).
    fn name(&self) -> &'static str;

    /// The newest state sample, if one has ever arrived. Never blocks.
    fn latest_state(&mut self) -> Option<StateSample>;

    /// What the vehicle takes as its command (wheel torques unless the back end says so).
    fn actuation(&self) -> Actuation {
        Actuation::WheelTorque
    }

    /// Hands over the newest command. Replaces any command not yet sent (a back end never
    /// queues old commands). Never blocks.
    fn command(&mut self, command: Command);

    /// Asks the vehicle to enable its drives.
    fn arm(&mut self) -> Result<(), Fault>;

    /// The vehicle's own mode where it reports one (an autopilot's HEARTBEAT `custom_mode`).
    fn vehicle_mode(&self) -> Option<u32> {
        None
    }

    /// Whether the last arm still waits for the vehicle to confirm it (an autopilot asked
    /// over a link); a refusal ends it as a fault. By default an arm is confirmed at once.
    fn arm_pending(&self) -> bool {
        false
    }

    /// Disables the drives (zero torque, brakes where the vehicle has them).
    fn disarm(&mut self);

    /// The current fault, if any.
    fn fault(&self) -> Option<Fault>;

    /// Clears latched faults (the gateway's reset), asking the drives to clear theirs.
    fn reset(&mut self);

    /// An operator e-stop: zero command and, where the drives have one, their own latched
    /// emergency stop (cleared by [`Backend::reset`]). By default, a disarm.
    fn estop(&mut self) {
        self.disarm();
    }

    /// What the link has counted so far.
    fn counters(&self) -> LinkCounters {
        LinkCounters::default()
    }
}

/// Counts a back end keeps of its link, for `/metrics`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkCounters {
    /// Frames or messages that were malformed or not ours (our own echoes excluded).
    pub malformed: u64,
    /// Values rejected at the decoder as non-finite or implausible.
    pub bad_values: u64,
    /// Commands dropped because the link's send queue was full.
    pub dropped_commands: u64,
}
