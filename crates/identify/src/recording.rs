//! From what a manoeuvre recorded (odometry and the torques applied) to the samples
//! [`crate::fit`] takes, one per interval between two state samples: the torque applied over
//! it (held from the first sample on), the speeds at its middle, and the accelerations as the
//! slope of a straight line fitted to the `2 · half_window` speeds centred on its middle (a
//! first-order Savitzky–Golay filter), which differentiates and smooths the odometry's noise
//! at once. Pairing the torque with the acceleration of the same interval matters: half a
//! sample of misalignment is a lag that the fit reads as more inertia. Edge intervals, without
//! a full window, are left out, and so are those where a wheel turns slower than
//! `min_wheel_speed_radps`: there Coulomb friction holds the wheel with whatever torque it
//! takes (stiction), which no smoothed sign models, and noise flips the sign.

use ugv_control::{Vehicle, WheelTorques};

use crate::Sample;

/// One recorded state sample with the torques applied from it on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recorded {
    /// Time, s.
    pub t_s: f64,
    /// Forward speed v, m/s.
    pub v_mps: f64,
    /// Yaw rate ω, rad/s.
    pub omega_radps: f64,
    /// Heading θ, rad.
    pub heading_rad: f64,
    /// Torques applied at the wheels, N·m.
    pub torques: WheelTorques,
}

/// The slope of the least-squares line through (t, y), 1/s·[y].
fn slope(points: impl Iterator<Item = (f64, f64)> + Clone) -> f64 {
    let n = points.clone().count() as f64;
    let (mt, my) = points.clone().fold((0.0, 0.0), |(a, b), (t, y)| (a + t / n, b + y / n));
    let (num, den) = points.fold((0.0, 0.0), |(num, den), (t, y)| {
        (num + (t - mt) * (y - my), den + (t - mt) * (t - mt))
    });
    num / den
}

/// The fit's samples from `recorded` by a rover of `geometry` (its r and R), one per
/// interval with both wheels faster than `min_wheel_speed_radps`, with accelerations over
/// the `half_window` samples each side of its middle.
pub fn samples(
    recorded: &[Recorded],
    geometry: &Vehicle,
    half_window: usize,
    min_wheel_speed_radps: f64,
) -> Vec<Sample> {
    let h = half_window.max(1);
    let (r, half) = (geometry.wheel_radius_m, geometry.half_wheelbase_m);
    let moving = |s: &Sample| {
        [s.v_mps + half * s.omega_radps, s.v_mps - half * s.omega_radps]
            .iter()
            .all(|v| (v / r).abs() >= min_wheel_speed_radps)
    };
    if recorded.len() < 2 * h {
        return Vec::new();
    }
    // Interval k runs from sample k to k + 1.
    (h - 1..recorded.len() - h)
        .map(|k| {
            let window = &recorded[k + 1 - h..=k + h];
            let (a, b) = (recorded[k], recorded[k + 1]);
            Sample {
                torques: a.torques,
                v_mps: 0.5 * (a.v_mps + b.v_mps),
                omega_radps: 0.5 * (a.omega_radps + b.omega_radps),
                heading_rad: 0.5 * (a.heading_rad + b.heading_rad),
                accel_mps2: slope(window.iter().map(|s| (s.t_s, s.v_mps))),
                yaw_accel_radps2: slope(window.iter().map(|s| (s.t_s, s.omega_radps))),
            }
        })
        .filter(moving)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_interval_gets_its_torque_and_the_acceleration_at_its_middle() {
        // v = 1 + 2t + 3t² sampled every 10 ms: the symmetric window's slope is v̇ exactly.
        let recorded: Vec<Recorded> = (0..50)
            .map(|k| {
                let t = 0.01 * k as f64;
                Recorded {
                    t_s: t,
                    v_mps: 1.0 + 2.0 * t + 3.0 * t * t,
                    omega_radps: -t,
                    heading_rad: 0.0,
                    torques: WheelTorques { right: k as f64, left: 0.0 },
                }
            })
            .collect();
        let out = samples(&recorded, &Vehicle::PAPER, 4, 0.0);
        assert_eq!(out.len(), 49 - 6, "49 intervals less 3 at each end");
        for (i, s) in out.iter().enumerate() {
            let k = i + 3;
            let middle = 0.01 * (k as f64 + 0.5);
            assert!((s.accel_mps2 - (2.0 + 6.0 * middle)).abs() < 1e-9, "{k}: {}", s.accel_mps2);
            assert!((s.yaw_accel_radps2 + 1.0).abs() < 1e-9);
            assert!((s.omega_radps + middle).abs() < 1e-12);
            assert_eq!(s.torques.right, k as f64, "the torque held from the interval's start");
        }
        assert!(samples(&recorded[..7], &Vehicle::PAPER, 4, 0.0).is_empty());
        // v > 1 m/s everywhere, while R ω < 0.5 m/s: both wheels turn at > 3.9 rad/s.
        let r = Vehicle::PAPER.wheel_radius_m;
        assert_eq!(samples(&recorded, &Vehicle::PAPER, 4, 3.9).len(), out.len());
        let fast = samples(&recorded, &Vehicle::PAPER, 4, 1.5 / r);
        assert!(!fast.is_empty() && fast.len() < out.len());
        assert!(fast.iter().all(|s| s.v_mps - 0.25 * s.omega_radps.abs() >= 1.5), "{fast:?}");
    }
}
