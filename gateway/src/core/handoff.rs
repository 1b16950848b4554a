//! What crosses between the control thread and the rest of the gateway, lock-free: a
//! bounded inbox of requests, the teleop setpoint stream, and bounded drop-oldest queues of
//! telemetry and mode transitions that the tick pushes to without blocking or allocating.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use tokio::sync::oneshot;
use ugv_control::reference::Sample;
use ugv_control::{Output, State, WheelTorques};
use ugv_planner::{Plan, TeleopSetpoint};

use crate::core::refusal::Refusal;
use crate::core::supervisor::{Mode, Transition};

/// The reply to a mode request: the new mode and the tick that took it, or why it was
/// refused.
pub type Reply = oneshot::Sender<Result<Answer, Refusal>>;

/// A mode request taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Answer {
    /// The mode it left the rover in.
    pub mode: Mode,
    /// The control tick that took it (its telemetry is the first to show it).
    pub tick: u64,
}

/// Why the control loop did not take a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// A latched mode (Fault, EStopped) takes none until reset.
    Mode(Refusal),
    /// The queue behind the active trajectory is full.
    QueueFull,
}

/// A request to the control thread.
// Retune carries the gains by value: boxed, the control thread would free the box.
#[allow(clippy::large_enum_variant)]
pub enum Request {
    /// Enable the drives.
    Arm(Reply),
    /// Disable the drives.
    Disarm(Reply),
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
        /// The tick that took it, or why it was not taken.
        reply: oneshot::Sender<Result<u64, Rejection>>,
    },
    /// Controlled stop of the current trajectory (brake to rest within the teleop limits).
    Stop,
    /// New parameter values (already validated as a config would be): applied between two
    /// ticks unless unsafe in the current mode.
    Retune {
        /// The values.
        tunables: crate::core::tunables::Tunables,
        /// The tick that applied them, or why not.
        reply: oneshot::Sender<Result<u64, crate::core::tunables::RetuneError>>,
    },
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

/// A copy of one tick, for every consumer of telemetry (the default: before any tick).
#[derive(Debug, Clone, Copy, Default)]
pub struct Telemetry {
    /// Tick number.
    pub seq: u64,
    /// Time since the gateway started, s.
    pub t_s: f64,
    /// Mode after the tick.
    pub mode: Mode,
    /// The back end's name (`sim`, `odrive-can`, `mavlink`).
    pub backend: &'static str,
    /// Why Fault or EStopped latched.
    pub latched: Option<crate::core::supervisor::Latched>,
    /// Armed, and the vehicle has not yet confirmed it (an autopilot being asked).
    pub arm_pending: bool,
    /// Parameter changes applied so far.
    pub param_changes: u64,
    /// The vehicle's own mode, where it reports one (an autopilot's `custom_mode`).
    pub vehicle_mode: Option<u32>,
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
    /// The back end's link counters.
    pub link: ugv_backend::LinkCounters,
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
    /// E-stops asked for, and handled by the control thread: a path beside the inbox that
    /// no request can delay.
    estops_requested: AtomicU64,
    estops_handled: AtomicU64,
    /// When the control thread last finished a tick, ns after `epoch` (0: never).
    heartbeat_ns: AtomicU64,
    /// A heartbeat older than this means a stalled control thread, ns.
    stalled_after_ns: AtomicU64,
    epoch: Instant,
}

/// A heartbeat older than this many control periods is a stalled control thread …
pub const STALLED_AFTER_PERIODS: f64 = 20.0;
/// … and never less than this, s (a loaded machine delays single ticks by tens of ms).
pub const STALLED_AFTER_MIN_S: f64 = 0.1;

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
            estops_requested: AtomicU64::new(0),
            estops_handled: AtomicU64::new(0),
            heartbeat_ns: AtomicU64::new(0),
            stalled_after_ns: AtomicU64::new(0),
            epoch: Instant::now(),
        })
    }

    /// Asks for an e-stop; returns its number, for [`Shared::estop_done`].
    pub fn request_estop(&self) -> u64 {
        self.estops_requested.fetch_add(1, Ordering::AcqRel) + 1
    }

    /// Whether e-stop number `n` has been handled.
    pub fn estop_done(&self, n: u64) -> bool {
        self.estops_handled.load(Ordering::Acquire) >= n
    }

    /// For the control thread: the newest e-stop number when one is not handled yet.
    pub fn pending_estop(&self) -> Option<u64> {
        let asked = self.estops_requested.load(Ordering::Acquire);
        (asked > self.estops_handled.load(Ordering::Acquire)).then_some(asked)
    }

    /// For the control thread: e-stops up to number `n` are handled (torque is zero).
    pub fn estops_handled(&self, n: u64) {
        self.estops_handled.fetch_max(n, Ordering::AcqRel);
    }

    /// The control thread's heartbeat: a tick finished at `now`.
    pub fn beat(&self, now: Instant) {
        let ns = now.saturating_duration_since(self.epoch).as_nanos().max(1);
        self.heartbeat_ns.store(u64::try_from(ns).unwrap_or(u64::MAX), Ordering::Release);
    }

    /// How long ago the control thread last finished a tick, at `now` (None: never).
    pub fn heartbeat_age(&self, now: Instant) -> Option<Duration> {
        let ns = self.heartbeat_ns.load(Ordering::Acquire);
        (ns > 0).then(|| now.saturating_duration_since(self.epoch + Duration::from_nanos(ns)))
    }

    /// The control thread's tick rate, Hz: sets how old a heartbeat may get.
    pub fn set_tick_rate(&self, rate_hz: f64) {
        let s = (STALLED_AFTER_PERIODS / rate_hz).max(STALLED_AFTER_MIN_S);
        let ns = u64::try_from(Duration::from_secs_f64(s).as_nanos()).unwrap_or(u64::MAX);
        self.stalled_after_ns.store(ns, Ordering::Release);
    }

    /// Whether the control thread is alive at `now`: Err with the reason when it never
    /// ticked, was stopped, or its heartbeat is older than [`STALLED_AFTER_PERIODS`] periods
    /// (at least [`STALLED_AFTER_MIN_S`]).
    pub fn control_alive(&self, now: Instant) -> Result<(), String> {
        if !self.running.load(Ordering::Acquire) {
            return Err("the control loop is stopping".into());
        }
        let limit = Duration::from_nanos(self.stalled_after_ns.load(Ordering::Acquire));
        match self.heartbeat_age(now) {
            None => Err("the control loop has not ticked yet".into()),
            Some(age) if age > limit => Err(format!(
                "the control loop's last tick was {:.0} ms ago (stalled after {:.0} ms)",
                age.as_secs_f64() * 1e3,
                limit.as_secs_f64() * 1e3
            )),
            Some(_) => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_heartbeat_older_than_the_limit_is_a_stall() {
        let shared = Shared::new();
        shared.set_tick_rate(500.0);
        let t0 = Instant::now();
        assert!(shared.control_alive(t0).unwrap_err().contains("not ticked"));
        shared.beat(t0);
        assert_eq!(shared.control_alive(t0 + Duration::from_millis(100)), Ok(()));
        let stalled = shared.control_alive(t0 + Duration::from_millis(101)).unwrap_err();
        assert!(stalled.contains("101 ms ago"), "{stalled}");
        // A slow loop gets twenty of its own periods.
        shared.set_tick_rate(50.0);
        assert_eq!(shared.control_alive(t0 + Duration::from_millis(399)), Ok(()));
        assert!(shared.control_alive(t0 + Duration::from_millis(401)).is_err());
        shared.running.store(false, Ordering::Release);
        assert!(shared.control_alive(t0).unwrap_err().contains("stopping"));
    }
}
