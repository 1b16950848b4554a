//! The excitation manoeuvre [`crate::fit`] needs, as reference inputs vr(t), ωr(t) for the
//! controller to track: straight acceleration and braking, forward then back (m, and each
//! wheel's friction over a range of speeds); turning on the spot, left then right (J); and a
//! sweep of speed and yaw rate through zero (Coulomb friction apart from viscous, and both
//! wheels at many speeds in both directions). Every phase is a sin² bump or an enveloped sine
//! that starts and ends at rest, within a speed, yaw-rate and acceleration bound and a
//! distance `room_m` of the start.

use core::f64::consts::PI;

/// What the manoeuvre may ask of the rover.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Largest speed, m/s.
    pub max_speed_mps: f64,
    /// Largest yaw rate, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Largest acceleration, m/s² (the yaw acceleration is bounded at this over 0.25 m).
    pub max_accel_mps2: f64,
    /// Largest distance from the start, m.
    pub room_m: f64,
}

/// One reference sample: time, s; vr, m/s; ωr, rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Input {
    /// Time since the start, s.
    pub t_s: f64,
    /// vr, m/s.
    pub v_mps: f64,
    /// ωr, rad/s.
    pub omega_radps: f64,
}

/// The manoeuvre for some [`Bounds`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Manoeuvre {
    /// Peak speed of the straight bumps, m/s.
    speed: f64,
    /// Duration of one straight bump, s.
    straight_s: f64,
    /// Peak yaw rate of the turns, rad/s.
    yaw_rate: f64,
    /// Duration of one turn on the spot, s.
    turn_s: f64,
    /// The sweep's speed period, s.
    sweep_period_s: f64,
}

/// How many speed periods the sweep lasts.
const SWEEP_CYCLES: f64 = 3.0;

/// The sweep's yaw-rate period over its speed period: incommensurate, so that the two
/// wheels' speeds cover a plane rather than a line.
const SWEEP_YAW_PERIOD_RATIO: f64 = 1.47;

/// The sweep's amplitudes as shares of the peak speed and yaw rate.
const SWEEP_SHARE: f64 = 0.5;

/// v(t) = peak · sin²(π t / T) on [0, T].
fn bump(t: f64, duration: f64, peak: f64) -> f64 {
    if (0.0..=duration).contains(&t) { peak * (PI * t / duration).sin().powi(2) } else { 0.0 }
}

impl Manoeuvre {
    /// The manoeuvre within `b`. A straight bump of peak v over T travels v T / 2 with a peak
    /// acceleration of π v / T; both bounded, v = min(vmax, √(2 a d / π)).
    pub fn new(b: &Bounds) -> Manoeuvre {
        let speed = b.max_speed_mps.min((2.0 * b.max_accel_mps2 * b.room_m / PI).sqrt());
        let straight_s = PI * speed / b.max_accel_mps2;
        let yaw_accel = b.max_accel_mps2 / 0.25;
        let yaw_rate = b.max_yaw_rate_radps;
        let turn_s = (PI * yaw_rate / yaw_accel).max(1.0);
        // The sine's 2π a / P, with 20 % for the envelope's share of the acceleration.
        let sweep_period_s = 1.2 * 2.0 * PI * SWEEP_SHARE * speed / b.max_accel_mps2;
        Manoeuvre { speed, straight_s, yaw_rate, turn_s, sweep_period_s }
    }

    /// The straight bumps' peak speed, m/s (what the room and acceleration leave of the
    /// speed bound).
    pub fn peak_speed_mps(&self) -> f64 {
        self.speed
    }

    /// How long the sweep lasts, s.
    fn sweep_s(&self) -> f64 {
        SWEEP_CYCLES * self.sweep_period_s
    }

    /// How long it lasts, s.
    pub fn duration_s(&self) -> f64 {
        2.0 * self.straight_s + 2.0 * self.turn_s + self.sweep_s()
    }

    /// The reference inputs at `t` s (at rest outside the manoeuvre).
    pub fn at(&self, t: f64) -> Input {
        let (s, w) = (self.straight_s, self.turn_s);
        let (v, omega) = if t < 2.0 * s {
            (bump(t, s, self.speed) - bump(t - s, s, self.speed), 0.0)
        } else if t < 2.0 * s + 2.0 * w {
            let t = t - 2.0 * s;
            (0.0, bump(t, w, self.yaw_rate) - bump(t - w, w, self.yaw_rate))
        } else {
            let t = t - 2.0 * s - 2.0 * w;
            if (0.0..=self.sweep_s()).contains(&t) {
                // A slowly growing envelope: small speeds first, where Coulomb friction shows.
                let envelope = (PI * t / self.sweep_s()).sin();
                let (pv, pw) = (self.sweep_period_s, SWEEP_YAW_PERIOD_RATIO * self.sweep_period_s);
                (
                    SWEEP_SHARE * self.speed * envelope * (2.0 * PI * t / pv).sin(),
                    SWEEP_SHARE * self.yaw_rate * envelope * (2.0 * PI * t / pw).sin(),
                )
            } else {
                (0.0, 0.0)
            }
        };
        Input { t_s: t, v_mps: v, omega_radps: omega }
    }

    /// The inputs every `dt` s from 0 to the end, both included.
    pub fn samples(&self, dt: f64) -> Vec<Input> {
        let n = (self.duration_s() / dt).ceil() as usize;
        (0..=n).map(|k| Input { t_s: k as f64 * dt, ..self.at(k as f64 * dt) }).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOUNDS: Bounds =
        Bounds { max_speed_mps: 0.8, max_yaw_rate_radps: 1.5, max_accel_mps2: 0.5, room_m: 1.5 };

    #[test]
    fn it_stays_within_its_bounds_and_its_room_and_ends_at_rest() {
        for b in [BOUNDS, Bounds { max_speed_mps: 0.3, room_m: 0.5, ..BOUNDS }] {
            let m = Manoeuvre::new(&b);
            assert!(m.duration_s() <= 30.0, "{} s", m.duration_s());
            let dt = 1e-3;
            let (mut x, mut y, mut theta, mut far) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
            let samples = m.samples(dt);
            for w in samples.windows(2) {
                let (a, b2) = (w[0], w[1]);
                assert!(a.v_mps.abs() <= b.max_speed_mps + 1e-12, "{a:?}");
                assert!(a.omega_radps.abs() <= b.max_yaw_rate_radps + 1e-12, "{a:?}");
                let accel = (b2.v_mps - a.v_mps) / dt;
                assert!(accel.abs() <= b.max_accel_mps2 * 1.01, "{accel} m/s² at {} s", a.t_s);
                x += a.v_mps * theta.cos() * dt;
                y += a.v_mps * theta.sin() * dt;
                theta += a.omega_radps * dt;
                far = far.max(x.hypot(y));
            }
            assert!(far <= b.room_m * 1.01, "{far} m from the start");
            let last = samples.last().unwrap();
            assert!(last.v_mps.abs() < 1e-9 && last.omega_radps.abs() < 1e-9, "{last:?}");
        }
    }
}
