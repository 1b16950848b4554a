//! The supervisor's watch over what the vehicle actually does, sans-IO (time is an input):
//! the measured speed and yaw rate against the platform's envelope, and the tracking errors
//! of eq. (5) — position error √(xe² + ye²) and |θe| — against the configured tracking
//! limits. Either one exceeded for longer than its grace time asks for a controlled stop
//! and then a latched fault (`envelope`, `tracking_error`). Teleop has no reference to be
//! far from, so only the envelope applies to it.
//!
//! An exceedance is held for half its grace time: a value that oscillates across its limit
//! (a diverging loop swings through zero) cannot restart the grace by dipping under it, so
//! a runaway is stopped one grace time after it first crossed.

use ugv_control::State;

use crate::core::supervisor::Reason;

/// The limits watched, from `[limits.envelope]` and `[limits.tracking]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WatchLimits {
    /// Top measured speed |v|, m/s.
    pub max_speed_mps: f64,
    /// Top measured yaw rate |ω|, rad/s.
    pub max_yaw_rate_radps: f64,
    /// How long the measured motion may be outside the envelope, s.
    pub envelope_grace_s: f64,
    /// Largest position error √(xe² + ye²), m.
    pub max_position_error_m: f64,
    /// Largest heading error |θe|, rad.
    pub max_heading_error_rad: f64,
    /// How long the tracking errors may exceed their limits, s.
    pub tracking_grace_s: f64,
}

/// Tracking errors of one tick (eq. 5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingErrors {
    /// Along-track error xe, m.
    pub xe: f64,
    /// Cross-track error ye, m.
    pub ye: f64,
    /// Heading error θe, rad.
    pub theta_e: f64,
}

/// One limit's exceedance: since when, and when last seen.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Exceedance {
    since: Option<f64>,
    last: f64,
}

impl Exceedance {
    /// Whether the limit has been exceeded for longer than `grace_s` at `t`, counting a
    /// dip under it shorter than half the grace as still exceeded.
    fn longer_than(&mut self, exceeded: bool, t: f64, grace_s: f64) -> bool {
        if exceeded {
            self.last = t;
            self.since.get_or_insert(t);
        } else if self.since.is_some() && t - self.last > 0.5 * grace_s {
            self.since = None;
        }
        self.since.is_some_and(|since| t - since > grace_s)
    }
}

/// Each limit's exceedance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Watch {
    limits: WatchLimits,
    outside_envelope: Exceedance,
    off_track: Exceedance,
}

/// An angle in (−π, π]: a measured heading wraps where the reference's does not, and the
/// control law sees θe only through its sine and cosine.
fn wrapped(angle: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let a = angle.rem_euclid(TAU);
    if a > PI { a - TAU } else { a }
}

impl Watch {
    /// A watch with nothing exceeded yet.
    pub fn new(limits: WatchLimits) -> Self {
        Watch { limits, outside_envelope: Exceedance::default(), off_track: Exceedance::default() }
    }

    /// Forgets what was exceeded (a new arm, a fault).
    pub fn clear(&mut self) {
        *self = Watch::new(self.limits);
    }

    /// One driving tick at `t` s: the measured state, and the tracking errors when a
    /// reference is tracked (None for teleop). The reason to stop, once a limit has been
    /// exceeded for longer than its grace time.
    pub fn check(
        &mut self,
        t: f64,
        state: &State,
        errors: Option<TrackingErrors>,
    ) -> Option<Reason> {
        let l = &self.limits;
        let outside =
            !(state.v.abs() <= l.max_speed_mps && state.omega.abs() <= l.max_yaw_rate_radps);
        if self.outside_envelope.longer_than(outside, t, l.envelope_grace_s) {
            return Some(Reason::Envelope);
        }
        let off = errors.is_some_and(|e| {
            let heading = wrapped(e.theta_e).abs();
            !(e.xe.hypot(e.ye) <= l.max_position_error_m && heading <= l.max_heading_error_rad)
        });
        self.off_track.longer_than(off, t, l.tracking_grace_s).then_some(Reason::TrackingError)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: WatchLimits = WatchLimits {
        max_speed_mps: 2.0,
        max_yaw_rate_radps: 3.0,
        envelope_grace_s: 0.2,
        max_position_error_m: 0.5,
        max_heading_error_rad: 1.0,
        tracking_grace_s: 1.0,
    };

    fn moving(v: f64, omega: f64) -> State {
        State { v, omega, ..State::default() }
    }

    fn off_by(m: f64) -> Option<TrackingErrors> {
        Some(TrackingErrors { xe: m, ye: 0.0, theta_e: 0.0 })
    }

    #[test]
    fn leaving_the_envelope_for_longer_than_its_grace_stops() {
        let mut w = Watch::new(LIMITS);
        assert_eq!(w.check(0.0, &moving(2.5, 0.0), None), None);
        assert_eq!(w.check(0.2, &moving(2.5, 0.0), None), None, "within the grace time");
        assert_eq!(w.check(0.21, &moving(2.5, 0.0), None), Some(Reason::Envelope));
        // A brief excursion is forgiven once the motion has been back inside for half
        // the grace: the grace time starts again.
        let mut w = Watch::new(LIMITS);
        w.check(0.0, &moving(0.0, -3.5), None);
        w.check(0.05, &moving(0.0, 1.0), None);
        w.check(0.11, &moving(0.0, 1.0), None);
        assert_eq!(w.check(0.25, &moving(0.0, -3.5), None), None);
        assert_eq!(w.check(0.4, &moving(0.0, 0.0), None), None);
        assert_eq!(w.check(0.5, &moving(f64::NAN, 0.0), None), None, "NaN is outside");
        assert_eq!(w.check(0.71, &moving(f64::NAN, 0.0), None), Some(Reason::Envelope));
    }

    #[test]
    fn a_yaw_rate_oscillating_across_its_cap_is_stopped_one_grace_after_it_first_crossed() {
        // The runaway: ω swinging ±12.9 rad/s at 3 Hz, sampled at 100 Hz, under a
        // 3 rad/s cap. The old watch restarted its grace at every zero crossing.
        let mut w = Watch::new(LIMITS);
        let first = (0..1000)
            .map(|k| f64::from(k) * 0.01)
            .find(|t| {
                w.check(*t, &moving(0.0, 12.9 * (std::f64::consts::TAU * 3.0 * t).sin()), None)
                    .is_some()
            })
            .expect("stopped");
        // It first crossed 3 rad/s at the sample of t = 0.02 s; the grace is 0.2 s: stopped
        // at the first sample past 0.22 s.
        assert!(first > 0.22 && first < 0.235, "stopped at {first} s");
    }

    #[test]
    fn tracking_errors_beyond_their_limits_stop_but_not_for_teleop() {
        let mut w = Watch::new(LIMITS);
        for k in 0..=100 {
            let t = f64::from(k) * 0.01;
            assert_eq!(w.check(t, &moving(1.0, 0.0), off_by(0.6)), None, "at {t} s: within grace");
        }
        assert_eq!(w.check(1.01, &moving(1.0, 0.0), off_by(0.6)), Some(Reason::TrackingError));
        // Teleop (no reference) never trips the tracking limits.
        let mut w = Watch::new(LIMITS);
        for k in 0..=500 {
            assert_eq!(w.check(f64::from(k) * 0.01, &moving(1.0, 0.0), None), None);
        }
        let mut w = Watch::new(LIMITS);
        w.check(0.0, &moving(1.0, 0.0), off_by(0.6));
        assert_eq!(w.check(1.01, &moving(1.0, 0.0), off_by(0.6)), Some(Reason::TrackingError));
        let heading = Some(TrackingErrors { xe: 0.0, ye: 0.0, theta_e: -1.2 });
        w.clear();
        w.check(2.0, &State::default(), heading);
        assert_eq!(w.check(3.01, &State::default(), heading), Some(Reason::TrackingError));
        assert_eq!(w.check(4.0, &State::default(), off_by(0.4)), None);
        // A heading error of a whole turn is no error.
        let turn = Some(TrackingErrors { xe: 0.0, ye: 0.0, theta_e: std::f64::consts::TAU + 0.1 });
        w.check(5.0, &State::default(), turn);
        assert_eq!(w.check(7.0, &State::default(), turn), None);
    }
}
