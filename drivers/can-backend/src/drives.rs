//! The sans-IO drive layer: everything the CAN back end knows about its two drives' protocol,
//! as a state machine with time as an input. Frames and the clock go in
//! ([`Drives::on_frame`], [`Drives::poll`], the gateway's requests), states, faults and the
//! frames to send come out; no socket, no clock, no thread. [`crate::CanBackend`] is the same
//! socket edge for every implementation.
//!
//! The protocol state lives on the receive side only. The control thread gets a plain value,
//! the drives' [`DriveView`], published after every change, and builds each tick's frames
//! from it with its own [`Ticker`]: it never touches, locks or waits for the drives.

use std::time::{Duration, Instant};

use socketcan::CanFrame;
use ugv_backend::{Fault, FaultKind, LinkCounters, StateSample};

/// The most frames one call asks to send.
pub const MAX_FRAMES: usize = 8;

/// Frames to send, in order (a fixed-capacity list: nothing allocates).
#[derive(Debug, Clone, Copy, Default)]
pub struct Frames {
    frames: [Option<CanFrame>; MAX_FRAMES],
    len: usize,
}

impl Frames {
    /// No frames.
    pub fn none() -> Self {
        Frames::default()
    }

    /// Appends `frame` (one beyond [`MAX_FRAMES`] is a programming error, dropped).
    pub fn push(&mut self, frame: CanFrame) {
        if let Some(slot) = self.frames.get_mut(self.len) {
            *slot = Some(frame);
            self.len += 1;
        } else {
            debug_assert!(false, "more than {MAX_FRAMES} frames at once");
        }
    }

    /// The frames, in send order.
    pub fn iter(&self) -> impl Iterator<Item = &CanFrame> {
        self.frames.iter().take(self.len).flatten()
    }

    /// How many.
    pub fn len(&self) -> usize {
        self.len
    }

    /// None at all.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl FromIterator<CanFrame> for Frames {
    fn from_iter<I: IntoIterator<Item = CanFrame>>(iter: I) -> Self {
        let mut frames = Frames::none();
        for f in iter {
            frames.push(f);
        }
        frames
    }
}

/// What a frame or the passing of time led to.
#[derive(Debug, Clone, Copy, Default)]
pub struct Outcome {
    /// A new state sample.
    pub state: Option<StateSample>,
    /// A fault to raise (a fatal one latches, and the edge sends [`Drives::stop`] at once).
    pub fault: Option<Fault>,
    /// Frames to send now.
    pub send: Frames,
}

/// Two drives (right, left wheel) behind one protocol, sans-IO.
pub trait Drives: Send + 'static {
    /// The control thread's view of these drives.
    type View: DriveView;

    /// A short name for logs (`odrive-can`, `cia402`).
    fn name(&self) -> &'static str;

    /// Frames to send once, when the back end opens (e.g. drives left enabled go idle).
    fn open(&mut self, now: Instant) -> Frames;

    /// One frame from the bus, received at `now` and stamped `stamp` by the kernel.
    fn on_frame(&mut self, now: Instant, stamp: Instant, frame: &CanFrame) -> Outcome;

    /// Time passed: the link's health (None when healthy) and anything periodic to send.
    fn poll(&mut self, now: Instant) -> Outcome;

    /// What the control thread needs of the drives' state now.
    fn view(&self, now: Instant) -> Self::View;

    /// The gateway arms: frames that enable both drives.
    fn arm(&mut self, now: Instant) -> Frames;

    /// The gateway disarms: frames that disable both drives.
    fn disarm(&mut self, now: Instant) -> Frames;

    /// The gateway resets from a fault: frames that clear the drives' faults.
    fn reset(&mut self, now: Instant) -> Frames;

    /// The drives stop: zero torque and the protocol's emergency stop to both (the frames
    /// of [`DriveView::stop`]), held until [`Drives::reset`].
    fn stop(&mut self) -> Frames;

    /// The (id, mask) pairs a socket needs to pass exactly the frames of
    /// [`DriveView::is_estop`].
    fn estop_filters(&self) -> Vec<(u32, u32)>;

    /// What was counted so far.
    fn counters(&self) -> LinkCounters;
}

/// The drives' state as the control thread needs it: a plain value taken by
/// [`Drives::view`] on the receive side.
pub trait DriveView: Copy + Send + Sync + 'static {
    /// The frames of one control tick carrying `motor_torques_nm` (right, left) at `now`: they
    /// are what keeps the drives' own watchdogs fed, so they go out every tick, armed or not,
    /// with zero torque unless the view says the drives are driving (armed, and both
    /// confirmed enabled).
    fn setpoints(&self, now: Instant, motor_torques_nm: [f32; 2]) -> Frames;

    /// Zero torque and the protocol's emergency stop to both drives.
    fn stop(&self) -> Frames;

    /// Whether `frame` is an emergency stop for one of our drives (from anyone on the bus).
    fn is_estop(&self, frame: &CanFrame) -> bool;

    /// The master's own heartbeat and its period, where the protocol has one. It goes out
    /// from the control thread, so the drives' heartbeat consumers stop them when it dies.
    fn heartbeat(&self) -> Option<(CanFrame, Duration)>;

    /// Whether arming would have been accepted when the view was taken.
    fn readiness(&self) -> Result<(), FaultKind>;
}

/// The control thread's half: each tick's frames from the newest view, with the master's
/// heartbeat when it is due.
#[derive(Debug, Default)]
pub struct Ticker {
    next_heartbeat: Option<Instant>,
}

impl Ticker {
    /// The frames of one tick at `now` carrying `motor_torques_nm` (right, left).
    pub fn frames<V: DriveView>(&mut self, view: &V, now: Instant, torques: [f32; 2]) -> Frames {
        let mut frames = view.setpoints(now, torques);
        if let Some((beat, period)) = view.heartbeat()
            && self.next_heartbeat.is_none_or(|due| now >= due)
        {
            frames.push(beat);
            self.next_heartbeat = Some(now + period);
        }
        frames
    }
}
