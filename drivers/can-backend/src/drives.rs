//! The sans-IO drive layer: everything the CAN back end knows about its two drives' protocol,
//! as a state machine with time as an input. Frames and the clock go in
//! ([`Drives::on_frame`], [`Drives::poll`], the gateway's requests), states, faults and the
//! frames to send come out; no socket, no clock, no thread. [`crate::CanBackend`] is the same
//! socket edge for every implementation.

use std::time::Instant;

use socketcan::CanFrame;
use ugv_backend::{Fault, FaultKind, LinkCounters, StateSample};

use crate::plan::Plan;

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

/// The control thread's half of a protocol: one tick's frames from the newest [`Plan`].
pub trait SetpointEncoder: Send + 'static {
    /// The frames of one control tick carrying `motor_torques_nm` (right, left) at `now`:
    /// they are what keeps the drives' own watchdogs fed, so they go out every tick, armed or
    /// not, with zero torque unless `plan.driving`.
    fn frames(&mut self, now: Instant, plan: Plan, motor_torques_nm: [f32; 2]) -> Frames;
}

/// Two drives (right, left wheel) behind one protocol, sans-IO.
pub trait Drives: Send + 'static {
    /// The control thread's half (see [`SetpointEncoder`]).
    type Encoder: SetpointEncoder;

    /// A short name for logs (`odrive-can`, `cia402`).
    fn name(&self) -> &'static str;

    /// Frames to send once, when the back end opens (e.g. drives left enabled go idle).
    fn open(&mut self, now: Instant) -> Frames;

    /// One frame from the bus, received at `now` and stamped `stamp` by the kernel.
    fn on_frame(&mut self, now: Instant, stamp: Instant, frame: &CanFrame) -> Outcome;

    /// Time passed: the link's health (None when healthy) and anything periodic to send.
    fn poll(&mut self, now: Instant) -> Outcome;

    /// The encoder of this protocol's setpoint frames, starting at `now`.
    fn encoder(&self, now: Instant) -> Self::Encoder;

    /// What the next setpoint frames need from the protocol state, as it is now (published
    /// after every change: see [`crate::plan`]).
    fn plan(&self) -> Plan;

    /// The gateway arms: frames that enable both drives.
    fn arm(&mut self, now: Instant) -> Frames;

    /// The gateway disarms: frames that disable both drives.
    fn disarm(&mut self, now: Instant) -> Frames;

    /// The gateway resets from a fault: frames that clear the drives' faults.
    fn reset(&mut self, now: Instant) -> Frames;

    /// Zero torque and the protocol's emergency stop to both drives.
    fn stop(&mut self) -> Frames;

    /// Whether `frame` is an emergency stop for one of our drives (from anyone on the bus).
    fn is_estop(&self, frame: &CanFrame) -> bool;

    /// The (id, mask) pairs a socket needs to pass exactly the frames of [`Drives::is_estop`].
    fn estop_filters(&self) -> Vec<(u32, u32)>;

    /// Armed and both drives confirmed enabled: torque may go out.
    fn driving(&self) -> bool;

    /// Whether arming would be accepted now.
    fn readiness(&self, now: Instant) -> Result<(), FaultKind>;

    /// What was counted so far.
    fn counters(&self) -> LinkCounters;
}
