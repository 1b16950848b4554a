//! What the CAN back end concludes from the drives' frames, sans-IO: frames and the time go
//! in ([`Monitor::handle`], [`Monitor::poll`]), states, faults and counts come out.
//!
//! - Encoder estimates become (v, ω) and the pose (eq. 3, along exact arcs), published once
//!   per fresh pair so a state never mixes a new wheel with an old one. A NaN, infinite or
//!   absurd value is rejected by the decoder before odometry: counted and fatal.
//! - Heartbeats: error bits are fatal (a watchdog expiry classified apart), except in the
//!   window after a reset in which heartbeats still in flight carry the cleared error; an
//!   axis's window closes early at its first error-free heartbeat (the reset took effect, so
//!   an error after it is new).
//!   While armed, each axis must report closed loop within the feedback timeout and then
//!   keep reporting it: an axis that drops out (a drive reset, a watchdog, someone else's
//!   Set_Axis_State) is fatal, and no torque goes out before both are confirmed. An axis in
//!   closed loop while we are disarmed is asked to go idle.
//! - Heartbeats or encoder estimates older than the timeout are a lost link (fatal while
//!   armed). Arming needs both drives heard, heartbeats within half the timeout and encoder
//!   estimates at [`MIN_ENCODER_HZ`] or faster.

use std::time::{Duration, Instant};

use socketcan::{CanError, CanErrorFrame, CanFrame};
use ugv_backend::{Fault, FaultKind, LinkCounters, StateSample};
use ugv_control::State;
use ugv_odrive_can::{AxisFeedback, DecodeError, DriveProtocol};

use crate::odometry::{self, Geometry};

/// The slowest encoder-estimate rate the gateway arms with, Hz per axis.
pub const MIN_ENCODER_HZ: f64 = 100.0;

/// A mean interval this much above the required one still passes (bus and scheduling
/// jitter around ODrive's default 10 ms encoder period).
const RATE_SLACK: f64 = 1.2;

/// Weight of the newest interval in the running rate estimates.
const RATE_SMOOTHING: f64 = 0.1;

/// What one frame led to.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Outcome {
    /// A new state sample.
    pub state: Option<StateSample>,
    /// A fault to raise (fatal ones latch and stop the drives).
    pub fault: Option<Fault>,
    /// A node in closed loop that must be put idle (we are disarmed).
    pub idle: Option<u8>,
}

/// Arrival times of one kind of frame from one axis and their mean interval.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Arrivals {
    last: Option<Instant>,
    mean_interval_s: Option<f64>,
}

impl Arrivals {
    fn heard(&mut self, now: Instant) {
        if let Some(last) = self.last {
            let dt = now.saturating_duration_since(last).as_secs_f64();
            let mean = self.mean_interval_s.map_or(dt, |m| m + RATE_SMOOTHING * (dt - m));
            self.mean_interval_s = Some(mean);
        }
        self.last = Some(now);
    }

    fn stale(&self, now: Instant, since: Instant, timeout: Duration) -> bool {
        now.saturating_duration_since(self.last.unwrap_or(since)) > timeout
    }
}

/// The back end's view of its two drives.
#[derive(Debug, Clone)]
pub struct Monitor<P> {
    protocol: P,
    nodes: [u8; 2],
    geometry: Geometry,
    timeout: Duration,
    start: Instant,
    heartbeats: [Arrivals; 2],
    encoders: [Arrivals; 2],
    motion: [Option<(Instant, f64)>; 2],
    state: State,
    last: Option<Instant>,
    /// Since when we are armed.
    armed_at: Option<Instant>,
    /// Each axis reported closed loop since we armed.
    confirmed: [bool; 2],
    /// Each axis's post-reset window, until its first error-free status or the timeout.
    clearing_until: [Option<Instant>; 2],
    counters: LinkCounters,
}

impl<P> Monitor<P> {
    /// A monitor of `nodes` (right, left) from `start` on.
    pub fn new(
        protocol: P,
        nodes: [u8; 2],
        geometry: Geometry,
        timeout: Duration,
        start: Instant,
    ) -> Self {
        Monitor {
            protocol,
            nodes,
            geometry,
            timeout,
            start,
            heartbeats: [Arrivals::default(); 2],
            encoders: [Arrivals::default(); 2],
            motion: [None; 2],
            state: State::default(),
            last: None,
            armed_at: None,
            confirmed: [false; 2],
            clearing_until: [None; 2],
            counters: LinkCounters::default(),
        }
    }

    /// We asked the drives to enable at `now`.
    pub fn arm(&mut self, now: Instant) {
        self.armed_at = Some(now);
        self.confirmed = [false; 2];
    }

    /// We disabled the drives.
    pub fn disarm(&mut self) {
        self.armed_at = None;
    }

    /// We cleared the drives' errors at `now`: heartbeats still in flight may carry the old
    /// ones for one timeout, or until the axis reports itself error-free.
    pub fn reset(&mut self, now: Instant) {
        self.clearing_until = [Some(now + self.timeout); 2];
    }

    /// Axis `i` (0 right, 1 left) is in its post-reset window at `now`: what it reports may
    /// still be the error we cleared.
    pub fn clearing(&self, i: usize, now: Instant) -> bool {
        self.clearing_until[i].is_some_and(|u| now < u)
    }

    /// Armed, and both axes confirmed in closed loop: torque may go out.
    pub fn driving(&self) -> bool {
        self.armed_at.is_some() && self.confirmed == [true; 2]
    }

    /// What was counted so far.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    fn axis(&self, node: u8) -> Option<usize> {
        self.nodes.iter().position(|&n| n == node)
    }

    fn fatal(kind: FaultKind) -> Option<Fault> {
        Some(Fault { kind, fatal: true })
    }
}

impl<P: DriveProtocol> Monitor<P> {
    /// One frame, received at `now` and stamped `stamp` by the kernel.
    pub fn handle(&mut self, now: Instant, stamp: Instant, frame: &CanFrame) -> Outcome {
        if let CanFrame::Error(e) = frame {
            return Outcome { fault: Some(bus_fault(e)), ..Outcome::default() };
        }
        let decoded = self.protocol.decode(frame);
        self.feedback(now, stamp, decoded)
    }
}

impl<P> Monitor<P> {
    /// One decoded feedback frame (a protocol whose frames carry status and motion together
    /// hands over both), received at `now` and stamped `stamp`.
    pub fn feedback(
        &mut self,
        now: Instant,
        stamp: Instant,
        decoded: Result<AxisFeedback, DecodeError>,
    ) -> Outcome {
        match decoded {
            Ok(AxisFeedback::Status { node, error, enabled, watchdog_expired }) => {
                let Some(i) = self.axis(node) else { return self.foreign() };
                self.status(now, i, error, enabled, watchdog_expired)
            }
            Ok(AxisFeedback::Motion { node, vel_rev_s, .. }) => {
                let Some(i) = self.axis(node) else { return self.foreign() };
                self.motion(stamp, i, f64::from(vel_rev_s))
            }
            Err(DecodeError::BadValue { node, .. }) if self.axis(node).is_some() => {
                self.counters.bad_values += 1;
                Outcome { fault: Self::fatal(FaultKind::BadValue), ..Outcome::default() }
            }
            // Our own commands, looped back by the kernel (or another host's to our drives).
            Err(DecodeError::NotFeedback { node, .. }) if self.axis(node).is_some() => {
                Outcome::default()
            }
            Err(_) => self.foreign(),
        }
    }

    fn foreign(&mut self) -> Outcome {
        self.counters.malformed += 1;
        Outcome::default()
    }

    fn status(
        &mut self,
        now: Instant,
        i: usize,
        error: u32,
        enabled: bool,
        watchdog_expired: bool,
    ) -> Outcome {
        self.heartbeats[i].heard(now);
        if error == 0 {
            self.clearing_until[i] = None;
        }
        let mut out = Outcome::default();
        if error != 0 && !self.clearing(i, now) {
            let kind =
                if watchdog_expired { FaultKind::WatchdogExpired } else { FaultKind::DriveError };
            out.fault = Self::fatal(kind);
        } else if self.armed_at.is_some() {
            if enabled {
                self.confirmed[i] = true;
            } else if self.confirmed[i] {
                out.fault = Self::fatal(FaultKind::AxisIdle);
            }
        } else if enabled {
            out.idle = Some(self.nodes[i]);
        }
        out
    }

    fn motion(&mut self, stamp: Instant, i: usize, vel_rev_s: f64) -> Outcome {
        self.encoders[i].heard(stamp);
        self.motion[i] = Some((stamp, vel_rev_s));
        let last = self.last;
        let fresh = |m: Option<(Instant, f64)>| m.is_some_and(|(t, _)| last.is_none_or(|l| t > l));
        let [Some((_, vr)), Some((_, vl))] = self.motion else { return Outcome::default() };
        if !(fresh(self.motion[0]) && fresh(self.motion[1])) {
            return Outcome::default();
        }
        let dt = last.map_or(0.0, |l| stamp.saturating_duration_since(l).as_secs_f64());
        self.state = odometry::advance(&self.state, dt);
        (self.state.v, self.state.omega) = self.geometry.body_rates([vr, vl]);
        self.last = Some(stamp);
        Outcome { state: Some(StateSample { stamp, state: self.state }), ..Outcome::default() }
    }

    /// Heartbeats or encoder estimates of either axis older than the timeout.
    fn stale(&self, now: Instant) -> bool {
        let (start, timeout) = (self.start, self.timeout);
        self.heartbeats.iter().chain(&self.encoders).any(|a| a.stale(now, start, timeout))
    }

    /// The link's health at `now`: a lost link (fatal while armed), or axes that did not
    /// enter closed loop within the timeout of an arm. None when healthy.
    pub fn poll(&self, now: Instant) -> Option<Fault> {
        let armed = self.armed_at.is_some();
        if self.stale(now) {
            return Some(Fault { kind: FaultKind::LinkLost, fatal: armed });
        }
        match self.armed_at {
            Some(at) if !self.driving() && now.saturating_duration_since(at) > self.timeout => {
                Self::fatal(FaultKind::AxisIdle)
            }
            _ => None,
        }
    }

    /// Whether the drives' feedback is good enough to arm on: both heard, heartbeats within
    /// half the timeout, encoder estimates at [`MIN_ENCODER_HZ`] or faster (each with 20 %
    /// slack for jitter).
    pub fn readiness(&self, now: Instant) -> Result<(), FaultKind> {
        if self.stale(now) {
            return Err(FaultKind::LinkLost);
        }
        let slower = |a: &Arrivals, most_s: f64| a.mean_interval_s.is_none_or(|m| m > most_s);
        let half = self.timeout.as_secs_f64() / 2.0;
        if self.heartbeats.iter().any(|a| slower(a, half * RATE_SLACK))
            || self.encoders.iter().any(|a| slower(a, RATE_SLACK / MIN_ENCODER_HZ))
        {
            return Err(FaultKind::FeedbackTooSlow);
        }
        Ok(())
    }
}

/// Bus-off stops the vehicle; other error frames (lost arbitration, protocol and
/// transceiver errors, controller warnings) are transient.
pub fn bus_fault(frame: &CanErrorFrame) -> Fault {
    Fault { kind: FaultKind::BusError, fatal: matches!(frame.into_error(), CanError::BusOff) }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use ugv_odrive_can::odrive::{ODrive, axis_state, error};

    const RIGHT: u8 = 1;
    const LEFT: u8 = 0;
    const G: Geometry = Geometry {
        wheel_radius_m: 0.1,
        half_wheelbase_m: 0.25,
        gear_ratio: 1.0,
        direction: [1.0, 1.0],
    };

    struct Bus {
        m: Monitor<ODrive>,
        t0: Instant,
    }

    impl Bus {
        fn new() -> Self {
            let t0 = Instant::now();
            Bus { m: Monitor::new(ODrive, [RIGHT, LEFT], G, Duration::from_millis(350), t0), t0 }
        }

        fn at(&self, ms: u64) -> Instant {
            self.t0 + Duration::from_millis(ms)
        }

        fn frame(&mut self, ms: u64, f: &CanFrame) -> Outcome {
            let t = self.at(ms);
            self.m.handle(t, t, f)
        }

        fn heartbeat(&mut self, ms: u64, node: u8, error: u32, state: u32) -> Outcome {
            self.frame(ms, &ODrive::heartbeat(node, error, state as u8))
        }

        /// Healthy feedback from `from` to `to` ms: encoders at 500 Hz, heartbeats at 10 Hz
        /// in `state`; the outcomes that carried a fault.
        fn run(&mut self, from: u64, to: u64, state: u32) -> Vec<Outcome> {
            let mut faults = Vec::new();
            for ms in (from..to).step_by(2) {
                for node in [RIGHT, LEFT] {
                    let o = self.frame(ms, &ODrive::encoder_estimates(node, 0.0, 1.0));
                    if ms % 100 == 0 {
                        faults.push(self.heartbeat(ms, node, 0, state));
                    }
                    faults.push(o);
                }
            }
            faults.retain(|o| o.fault.is_some());
            faults
        }
    }

    #[test]
    fn encoder_pairs_become_states_and_bad_values_never_reach_odometry() {
        let mut b = Bus::new();
        assert!(b.frame(0, &ODrive::encoder_estimates(RIGHT, 0.0, 1.0)).state.is_none());
        let s = b.frame(1, &ODrive::encoder_estimates(LEFT, 0.0, 1.0)).state.unwrap();
        assert!((s.state.v - G.wheel_radius_m * std::f64::consts::TAU).abs() < 1e-12);
        // A NaN on either wheel: counted and fatal, and the pose stays finite.
        for (i, node) in [RIGHT, LEFT].into_iter().enumerate() {
            let o = b.frame(2 + i as u64, &ODrive::encoder_estimates(node, 0.0, f32::NAN));
            assert_eq!(o.fault, Some(Fault { kind: FaultKind::BadValue, fatal: true }));
            assert!(o.state.is_none());
        }
        assert_eq!(b.m.counters().bad_values, 2, "one bad frame per wheel, each counted");
        b.frame(10, &ODrive::encoder_estimates(RIGHT, 0.0, 1.0));
        let s = b.frame(10, &ODrive::encoder_estimates(LEFT, 0.0, 1.0)).state.unwrap();
        assert!(s.state.is_finite() && s.state.x > 0.0, "{s:?}");
    }

    #[test]
    fn our_own_commands_are_not_junk_but_foreign_frames_are() {
        let mut b = Bus::new();
        b.frame(0, &ODrive.torque::<CanFrame>(RIGHT, 1.0));
        b.frame(0, &ODrive.disable::<CanFrame>(LEFT));
        assert_eq!(b.m.counters().malformed, 0);
        b.frame(0, &ODrive::encoder_estimates(7, 0.0, 1.0));
        b.frame(0, &ODrive.torque::<CanFrame>(7, 1.0));
        assert_eq!(b.m.counters().malformed, 2);
    }

    #[test]
    fn armed_axes_must_enter_and_stay_in_closed_loop() {
        let mut b = Bus::new();
        assert!(b.run(0, 400, axis_state::IDLE).is_empty());
        assert_eq!(b.m.readiness(b.at(400)), Ok(()));
        b.m.arm(b.at(400));
        // The heartbeats in flight still say idle: not a fault, but no torque yet.
        assert!(b.run(400, 500, axis_state::IDLE).is_empty());
        assert!(!b.m.driving());
        assert!(b.run(500, 1000, axis_state::CLOSED_LOOP_CONTROL).is_empty());
        assert!(b.m.driving());
        assert_eq!(b.m.poll(b.at(1000)), None);
        // A drive restarted with its axis idle: fatal at its first heartbeat.
        let o = b.heartbeat(1000, LEFT, 0, axis_state::IDLE);
        assert_eq!(o.fault, Some(Fault { kind: FaultKind::AxisIdle, fatal: true }));
    }

    #[test]
    fn an_arm_the_drives_never_confirm_faults_after_the_timeout() {
        let mut b = Bus::new();
        b.run(0, 400, axis_state::IDLE);
        b.m.arm(b.at(400));
        b.run(400, 750, axis_state::IDLE);
        assert_eq!(b.m.poll(b.at(750)), None, "within the timeout");
        b.run(750, 800, axis_state::IDLE);
        assert_eq!(b.m.poll(b.at(800)), Some(Fault { kind: FaultKind::AxisIdle, fatal: true }));
    }

    #[test]
    fn a_closed_loop_axis_while_disarmed_is_put_idle() {
        let mut b = Bus::new();
        assert_eq!(b.heartbeat(0, RIGHT, 0, axis_state::CLOSED_LOOP_CONTROL).idle, Some(RIGHT));
        b.m.arm(b.at(1));
        assert_eq!(b.heartbeat(2, RIGHT, 0, axis_state::CLOSED_LOOP_CONTROL).idle, None);
    }

    #[test]
    fn drive_errors_are_classified_and_ignored_just_after_a_reset() {
        let mut b = Bus::new();
        let o = b.heartbeat(0, RIGHT, error::WATCHDOG_TIMER_EXPIRED, axis_state::IDLE);
        assert_eq!(o.fault, Some(Fault { kind: FaultKind::WatchdogExpired, fatal: true }));
        let o = b.heartbeat(0, LEFT, error::ESTOP_REQUESTED, axis_state::IDLE);
        assert_eq!(o.fault, Some(Fault { kind: FaultKind::DriveError, fatal: true }));
        b.m.reset(b.at(10));
        assert_eq!(b.heartbeat(300, LEFT, error::ESTOP_REQUESTED, axis_state::IDLE).fault, None);
        assert!(b.heartbeat(400, LEFT, error::ESTOP_REQUESTED, axis_state::IDLE).fault.is_some());
        // Once an axis reported itself error-free, an error is new even inside the window.
        b.m.reset(b.at(500));
        assert_eq!(b.heartbeat(510, RIGHT, error::ESTOP_REQUESTED, axis_state::IDLE).fault, None);
        assert_eq!(b.heartbeat(520, RIGHT, 0, axis_state::IDLE).fault, None);
        assert!(b.m.clearing(1, b.at(520)) && !b.m.clearing(0, b.at(520)));
        let o = b.heartbeat(530, RIGHT, error::ESTOP_REQUESTED, axis_state::IDLE);
        assert_eq!(o.fault, Some(Fault { kind: FaultKind::DriveError, fatal: true }));
    }

    #[test]
    fn silence_is_a_lost_link_fatal_only_while_armed() {
        let mut b = Bus::new();
        assert_eq!(b.m.poll(b.at(300)), None, "a new link gets one timeout to be heard");
        assert_eq!(b.m.poll(b.at(400)), Some(Fault { kind: FaultKind::LinkLost, fatal: false }));
        b.run(400, 800, axis_state::CLOSED_LOOP_CONTROL);
        b.m.arm(b.at(800));
        b.run(800, 900, axis_state::CLOSED_LOOP_CONTROL);
        assert_eq!(b.m.poll(b.at(1150)), None);
        assert_eq!(b.m.poll(b.at(1250)), Some(Fault { kind: FaultKind::LinkLost, fatal: true }));
    }

    #[test]
    fn arming_needs_feedback_at_the_documented_rates() {
        let mut b = Bus::new();
        assert_eq!(b.m.readiness(b.at(0)), Err(FaultKind::FeedbackTooSlow), "nothing heard yet");
        // Encoders at 50 Hz: too slow.
        for ms in (0..1000).step_by(20) {
            for node in [RIGHT, LEFT] {
                b.frame(ms, &ODrive::encoder_estimates(node, 0.0, 0.0));
                if ms % 100 == 0 {
                    b.heartbeat(ms, node, 0, axis_state::IDLE);
                }
            }
        }
        assert_eq!(b.m.readiness(b.at(1000)), Err(FaultKind::FeedbackTooSlow));
        b.run(1000, 2000, axis_state::IDLE);
        assert_eq!(b.m.readiness(b.at(2000)), Ok(()));
    }
}
