//! The operator failsafe, as ArduPilot's FS_GCS: while the rover drives in a mode an operator
//! commanded, an operator silent for the timeout triggers the configured action, once, until
//! the operator is heard again. An operator never heard (no ground station ever connected)
//! never triggers it. Sans-IO: heartbeats and the time go in, a trip comes out; the ground
//! station's link and the HTTP/Zenoh operator heartbeat each own one.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

/// What a silent operator leaves the rover to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FailsafeAction {
    /// A controlled stop along the path, then hold the pose armed (the ground station's
    /// HOLD).
    Hold,
    /// Drive on and only announce it.
    Continue,
    /// Drive home (the local origin), as the ground station's RTL; only where a ground
    /// station is the operator.
    Rtl,
}

/// Whose silence it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FailsafeSource {
    /// Every ground station's HEARTBEAT on the MAVLink link.
    GroundStation,
    /// The HTTP/Zenoh operator heartbeat.
    Operator,
}

/// How often each failsafe tripped (for `/metrics`).
#[derive(Debug, Default)]
pub struct FailsafeCounts {
    ground_station: AtomicU64,
    operator: AtomicU64,
}

impl FailsafeCounts {
    fn of(&self, source: FailsafeSource) -> &AtomicU64 {
        match source {
            FailsafeSource::GroundStation => &self.ground_station,
            FailsafeSource::Operator => &self.operator,
        }
    }

    /// One more trip of `source`'s failsafe.
    pub fn count(&self, source: FailsafeSource) {
        self.of(source).fetch_add(1, Ordering::Relaxed);
    }

    /// Trips of `source`'s failsafe so far.
    pub fn get(&self, source: FailsafeSource) -> u64 {
        self.of(source).load(Ordering::Relaxed)
    }
}

/// Lost or back: what a heartbeat or a poll found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    /// Silent for this long while engaged: act.
    Lost {
        /// Since the last heartbeat, s.
        silent_s: f64,
    },
    /// Heard again after a trip.
    Regained,
}

/// One operator's failsafe.
#[derive(Debug, Clone)]
pub struct Failsafe {
    timeout: Duration,
    last_heard: Option<Instant>,
    tripped: bool,
}

impl Failsafe {
    /// A failsafe that trips after `timeout` of silence.
    pub fn new(timeout: Duration) -> Self {
        Failsafe { timeout, last_heard: None, tripped: false }
    }

    /// The operator's heartbeat at `now`.
    pub fn heard(&mut self, now: Instant) -> Option<Change> {
        self.last_heard = Some(now);
        std::mem::take(&mut self.tripped).then_some(Change::Regained)
    }

    /// At `now`, `engaged` when the rover drives in a mode the operator commanded: a trip
    /// once the operator has been silent for the timeout (once per silence).
    pub fn poll(&mut self, now: Instant, engaged: bool) -> Option<Change> {
        let silent = now.saturating_duration_since(self.last_heard?);
        if !engaged || self.tripped || silent <= self.timeout {
            return None;
        }
        self.tripped = true;
        Some(Change::Lost { silent_s: silent.as_secs_f64() })
    }

    /// Tripped and not heard since.
    pub fn tripped(&self) -> bool {
        self.tripped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(t0: Instant, ms: u64) -> Instant {
        t0 + Duration::from_millis(ms)
    }

    #[test]
    fn a_silent_operator_trips_once_while_engaged_and_is_regained_by_a_heartbeat() {
        let t0 = Instant::now();
        let mut f = Failsafe::new(Duration::from_secs(3));
        assert_eq!(f.poll(at(t0, 10_000), true), None, "never heard: no operator to lose");
        assert_eq!(f.heard(at(t0, 10_000)), None);
        assert_eq!(f.poll(at(t0, 13_000), true), None, "at the timeout, not past it");
        assert_eq!(f.poll(at(t0, 14_000), false), None, "not engaged: nothing to do");
        assert_eq!(f.poll(at(t0, 14_500), true), Some(Change::Lost { silent_s: 4.5 }));
        assert!(f.tripped());
        assert_eq!(f.poll(at(t0, 20_000), true), None, "once per silence");
        assert_eq!(f.heard(at(t0, 21_000)), Some(Change::Regained));
        assert!(!f.tripped());
        assert_eq!(f.heard(at(t0, 21_500)), None, "regained once");
        assert_eq!(f.poll(at(t0, 24_000), true), None);
        assert!(matches!(f.poll(at(t0, 24_600), true), Some(Change::Lost { .. })), "again");
    }
}
