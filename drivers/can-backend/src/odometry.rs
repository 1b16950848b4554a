//! Wheel odometry: motor velocities → wheel rates → (v, ω) of the unicycle, and the pose
//! integrated along exact arcs between samples (constant v and ω over each interval).

use ugv_control::State;

/// How motor turns map to the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Wheel radius r, m.
    pub wheel_radius_m: f64,
    /// Half the wheelbase R, m.
    pub half_wheelbase_m: f64,
    /// Motor revolutions per wheel revolution.
    pub gear_ratio: f64,
    /// +1 or −1: the sign that makes positive motor motion drive the wheel forward, (right, left).
    pub direction: [f64; 2],
}

impl Geometry {
    /// (v, ω) from motor velocities (right, left), rev/s.
    pub fn body_rates(&self, motor_rev_s: [f64; 2]) -> (f64, f64) {
        let wheel = |i: usize| {
            motor_rev_s[i] * self.direction[i] * core::f64::consts::TAU / self.gear_ratio
        };
        let (r, l) = (wheel(0) * self.wheel_radius_m, wheel(1) * self.wheel_radius_m);
        (0.5 * (r + l), (r - l) / (2.0 * self.half_wheelbase_m))
    }

    /// Motor torque (right, left), N·m, for wheel torques (right, left), N·m.
    pub fn motor_torques(&self, wheel_nm: [f64; 2]) -> [f64; 2] {
        [
            wheel_nm[0] / self.gear_ratio * self.direction[0],
            wheel_nm[1] / self.gear_ratio * self.direction[1],
        ]
    }
}

/// Advances `s` by `dt` seconds along the arc of constant (v, ω) = (`s.v`, `s.omega`).
pub fn advance(s: &State, dt: f64) -> State {
    let dtheta = s.omega * dt;
    let (x, y) = if dtheta.abs() < 1e-9 {
        let (sn, c) = (s.theta + 0.5 * dtheta).sin_cos();
        (s.x + s.v * dt * c, s.y + s.v * dt * sn)
    } else {
        let radius = s.v / s.omega;
        let theta1 = s.theta + dtheta;
        (
            s.x + radius * (theta1.sin() - s.theta.sin()),
            s.y - radius * (theta1.cos() - s.theta.cos()),
        )
    };
    State { x, y, theta: s.theta + dtheta, ..*s }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: Geometry = Geometry {
        wheel_radius_m: 0.127,
        half_wheelbase_m: 0.25,
        gear_ratio: 2.0,
        direction: [1.0, -1.0],
    };

    #[test]
    fn rates_and_torques_follow_the_geometry() {
        // Right motor +2 rev/s, left motor −2 rev/s (mounted mirrored): both wheels forward.
        let (v, w) = G.body_rates([2.0, -2.0]);
        assert!((v - 2.0 / 2.0 * core::f64::consts::TAU * 0.127).abs() < 1e-12);
        assert!(w.abs() < 1e-12);
        let (_, w) = G.body_rates([1.0, 1.0]);
        assert!(w > 0.0, "right forward, left backward turns left");
        assert_eq!(G.motor_torques([4.0, 4.0]), [2.0, -2.0]);
    }

    #[test]
    fn arcs_close_a_circle_exactly() {
        let mut s = State { v: 1.0, omega: 0.5, ..State::default() };
        for _ in 0..1000 {
            s = advance(&s, core::f64::consts::TAU / 0.5 / 1000.0);
        }
        assert!(s.x.abs() < 1e-9 && s.y.abs() < 1e-9, "back at the start: {s:?}");
        assert!((s.theta - core::f64::consts::TAU).abs() < 1e-9);
    }
}
