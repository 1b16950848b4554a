//! Signs that the adaptive loop is diverging, sans-IO (time is an input): an estimate
//! pressed against its configured bound (the projection of `ugv_control::sampled`), or the
//! wheels saturated in more than half of the last two seconds' state samples (the share is
//! an exponential average with a 2 s time constant, so no window is stored). Either is a
//! fatal `diverged` fault, reached through a stop that does not use the adaptive law.
//! And a state the vehicle cannot have reached: a position or heading change over the
//! sample interval beyond what the reported speeds allow (the faster of the two samples
//! plus the envelope's cap, times dt, plus 5 cm or 0.05 rad of noise), or time running
//! backwards, is a fatal `implausible_state` fault at once. A runaway that really moves
//! fast reports its speed too; a pose that jumps does not.

use std::f64::consts::{PI, TAU};

use ugv_control::State;

/// Time constant of the saturation share, s.
const SHARE_WINDOW_S: f64 = 2.0;
/// Largest saturation share before a `diverged` fault.
const MAX_SATURATED_SHARE: f64 = 0.5;

/// The saturation share, and whether an estimate sits on its bound.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Divergence {
    share: f64,
}

impl Divergence {
    /// One state sample `dt` s after the last: whether the wheels were saturated, and
    /// whether an estimate sits on its bound. True when the loop is diverging.
    pub fn check(&mut self, dt: f64, saturated: bool, at_bound: bool) -> bool {
        let weight = -(-dt.max(0.0) / SHARE_WINDOW_S).exp_m1();
        self.share += weight * (f64::from(u8::from(saturated)) - self.share);
        at_bound || self.share > MAX_SATURATED_SHARE
    }

    /// The saturation share of the last two seconds, 0–1.
    pub fn saturated_share(&self) -> f64 {
        self.share
    }
}

/// What motion the vehicle can have beyond what it reports: the envelope's caps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plausible {
    /// Top speed, m/s.
    pub max_speed_mps: f64,
    /// Top yaw rate, rad/s.
    pub max_yaw_rate_radps: f64,
}

impl Plausible {
    /// Whether the vehicle can have gone from `previous` to `next` in `dt` s (negative:
    /// the new sample is older).
    pub fn step(&self, previous: &State, next: &State, dt: f64) -> bool {
        let moved = (next.x - previous.x).hypot(next.y - previous.y);
        // A back end may wrap the heading: a whole turn between samples is no turn.
        let turned = (next.theta - previous.theta + PI).rem_euclid(TAU) - PI;
        let turned = turned.abs();
        let speed = previous.v.abs().max(next.v.abs()) + self.max_speed_mps;
        let rate = previous.omega.abs().max(next.omega.abs()) + self.max_yaw_rate_radps;
        dt >= 0.0 && moved <= speed * dt + 0.05 && turned <= rate * dt + 0.05
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturation_in_most_of_a_second_is_divergence_and_a_moment_of_it_is_not() {
        let mut d = Divergence::default();
        // A 1 s saturated start, then tracking: never more than half.
        for k in 0..500 {
            assert!(!d.check(0.01, k < 100, false), "at sample {k}: share {}", d.saturated_share());
        }
        // Chattering at the limit in 77 % of the samples (the square): diverged
        // within about two seconds (continuous saturation passes ½ after 1.39 s).
        let mut d = Divergence::default();
        let tripped = (0..1000).position(|k| d.check(0.01, k % 100 < 77, false)).expect("tripped");
        assert!((139..250).contains(&tripped), "after {tripped} samples");
        assert!(Divergence::default().check(0.01, false, true), "an estimate on its bound");
    }

    #[test]
    fn a_jump_of_the_reported_pose_or_of_time_backwards_is_implausible() {
        let p = Plausible { max_speed_mps: 2.0, max_yaw_rate_radps: 3.0 };
        let at = |x: f64, theta: f64| State { x, theta, ..State::default() };
        assert!(p.step(&at(0.0, 0.0), &at(0.06, 0.05), 0.01), "2 m/s plus noise");
        let fast = State { x: 0.1, v: 8.0, ..State::default() };
        assert!(p.step(&State { v: 8.0, ..State::default() }, &fast, 0.01), "a real runaway");
        assert!(!p.step(&at(0.0, 0.0), &at(20.0, 0.0), 0.01), "the issue's 20 m jump");
        assert!(!p.step(&at(0.0, 0.0), &at(0.0, 0.5), 0.01), "a heading jump");
        assert!(!p.step(&at(0.0, 0.0), &at(0.0, 0.0), -0.01), "time backwards");
        assert!(p.step(&at(0.0, 0.0), &at(1.0, 1.0), 0.5), "a slow sample moves further");
        assert!(p.step(&at(0.0, PI - 0.01), &at(0.0, 0.01 - PI), 0.01), "a wrapped heading");
    }
}
