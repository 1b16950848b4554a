//! What crosses between the control thread and the rest of the gateway, lock-free: a
//! bounded inbox of requests, the teleop setpoint stream, and bounded drop-oldest queues of
//! telemetry and mode transitions that the tick pushes to without blocking or allocating.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use crossbeam_queue::ArrayQueue;
use tokio::sync::oneshot;
use ugv_control::reference::Sample;
use ugv_control::{Output, State, WheelTorques};
use ugv_planner::{Plan, TeleopSetpoint};

use crate::supervisor::{Mode, Refusal, Transition};

/// The reply to a mode request: the new mode, or why it was refused.
pub type Reply = oneshot::Sender<Result<Mode, Refusal>>;

/// A request to the control thread.
pub enum Request {
    /// Enable the drives.
    Arm(Reply),
    /// Disable the drives.
    Disarm(Reply),
    /// Latched emergency stop.
    EStop(Reply),
    /// Clear a latched Fault or EStopped.
    Reset(Reply),
    /// A planned trajectory: replace the current one, or follow it when `queue`.
    Submit {
        /// Trajectory id.
        id: u64,
        /// The plan.
        plan: Arc<Plan>,
        /// Queue after the current trajectory instead of replacing it.
        queue: bool,
    },
    /// Controlled stop of the current trajectory (brake to rest within the teleop limits).
    Stop,
}

/// One teleop setpoint and when it arrived.
#[derive(Debug, Clone, Copy)]
pub struct TeleopMessage {
    /// Arrival time.
    pub at: Instant,
    /// The setpoint.
    pub setpoint: TeleopSetpoint,
}

/// Statistics of the control loop so far.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickStats {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks that started later than a whole period after they were due.
    pub overruns: u64,
    /// Last measured period, s.
    pub period_s: f64,
    /// Largest |period − nominal| so far, s.
    pub max_jitter_s: f64,
    /// Compute time of the last tick, s.
    pub compute_s: f64,
    /// Counts of |period − nominal| at or below each of [`JITTER_BUCKETS_S`].
    pub jitter_histogram: [u64; JITTER_BUCKETS_S.len()],
}

/// Upper bounds of the jitter histogram buckets, s (the last one is +∞).
pub const JITTER_BUCKETS_S: [f64; 9] =
    [1e-5, 5e-5, 1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, f64::INFINITY];

/// A copy of one tick, for every consumer of telemetry.
#[derive(Debug, Clone, Copy)]
pub struct Telemetry {
    /// Tick number.
    pub seq: u64,
    /// Time since the gateway started, s.
    pub t_s: f64,
    /// Mode after the tick.
    pub mode: Mode,
    /// Measured state (zero before the first sample).
    pub state: State,
    /// The reference the controller tracked.
    pub reference: Sample,
    /// The controller's output (zero while not driving).
    pub output: Output,
    /// Wheel torques sent, after the supervisor's limits, N·m.
    pub torque: WheelTorques,
    /// Active trajectory id (0 when none).
    pub trajectory_id: u64,
    /// Trajectories waiting in the queue.
    pub queued: usize,
    /// Seconds into the active trajectory.
    pub trajectory_elapsed_s: f64,
    /// Index of the waypoint being approached.
    pub waypoint_index: usize,
    /// Loop statistics.
    pub stats: TickStats,
}

/// Everything shared between the control thread and the async side.
pub struct Shared {
    /// Requests to the control thread.
    pub inbox: ArrayQueue<Request>,
    /// Teleop setpoints (the newest win).
    pub teleop: ArrayQueue<TeleopMessage>,
    /// Telemetry, newest kept when full.
    pub telemetry: ArrayQueue<Telemetry>,
    /// Mode transitions, newest kept when full.
    pub transitions: ArrayQueue<Transition>,
    /// Plans the control thread let go of, dropped on the async side (no free in the tick).
    pub retired: ArrayQueue<Arc<Plan>>,
    /// Cleared to stop the control thread (it zeroes torque and disarms first).
    pub running: AtomicBool,
}

impl Shared {
    /// Empty queues, running.
    pub fn new() -> Arc<Self> {
        Arc::new(Shared {
            inbox: ArrayQueue::new(64),
            teleop: ArrayQueue::new(64),
            telemetry: ArrayQueue::new(4096),
            transitions: ArrayQueue::new(256),
            retired: ArrayQueue::new(64),
            running: AtomicBool::new(true),
        })
    }
}
