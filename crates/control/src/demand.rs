//! Demand shaping: the kinematic loop's virtual control (vd, ωd) of eq. (6) kept within what
//! the vehicle is allowed to do.
//!
//! Eq. (6) grows with the tracking errors: a path that starts 90° off the rover's heading
//! asks for ωd = ωr + k2 sin θe = k2 rad/s at once, whatever the path's own limits. Each
//! demand passes through a soft limit s: the identity up to the limit L, then
//! L + h tanh((|x| − L) / h) with h = [`HEADROOM`] · L, so it never exceeds L + h. The shaped
//! demand is C¹, and its time derivative s′(x) ẋ is exact, so the dynamic loop (eqs. 13,
//! 28, 31) still backsteps on the demand it is given. Inside the limits nothing changes,
//! which keeps the paper's runs and their goldens as they are.
//! `crates/control/docs/discrete-control.md` §6 says what of the stability argument holds.

use libm::tanh;

use crate::kinematic::Kinematic;

/// How far a demand may pass its limit, as a share of it: the feedback's room beyond a
/// reference that runs at its limit.
pub const HEADROOM: f64 = 0.1;

/// The largest |vd| and |ωd| the kinematic loop may ask for before shaping sets in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DemandLimits {
    /// m/s.
    pub speed_mps: f64,
    /// rad/s.
    pub yaw_rate_radps: f64,
}

impl DemandLimits {
    /// No shaping: the paper's eq. (6) as it stands.
    pub const NONE: DemandLimits =
        DemandLimits { speed_mps: f64::INFINITY, yaw_rate_radps: f64::INFINITY };

    /// The smaller of two limits in each channel.
    pub fn min(self, other: DemandLimits) -> DemandLimits {
        DemandLimits {
            speed_mps: self.speed_mps.min(other.speed_mps),
            yaw_rate_radps: self.yaw_rate_radps.min(other.yaw_rate_radps),
        }
    }

    /// Limits whose shaped demands stay within `ceiling`: each ceiling / (1 + HEADROOM).
    pub fn under(ceiling: DemandLimits) -> DemandLimits {
        DemandLimits {
            speed_mps: ceiling.speed_mps / (1.0 + HEADROOM),
            yaw_rate_radps: ceiling.yaw_rate_radps / (1.0 + HEADROOM),
        }
    }

    /// `k` with (vd, v̇d) and (ωd, ω̇d) soft-limited.
    pub fn shape(&self, k: Kinematic) -> Kinematic {
        let (vd, dvd) = soft_limit(k.vd, k.dvd, self.speed_mps);
        let (omega_d, domega_d) = soft_limit(k.omega_d, k.domega_d, self.yaw_rate_radps);
        Kinematic { vd, dvd, omega_d, domega_d, ..k }
    }
}

/// s(x) and s′(x) ẋ for the soft limit `limit` (a non-finite x passes through, for the
/// caller's finiteness check to see).
fn soft_limit(x: f64, dx: f64, limit: f64) -> (f64, f64) {
    if !x.is_finite() || x.abs() <= limit {
        return (x, dx);
    }
    let h = HEADROOM * limit;
    let t = tanh((x.abs() - limit) / h);
    ((limit + h * t).copysign(x), dx * (1.0 - t * t))
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: DemandLimits = DemandLimits { speed_mps: 1.0, yaw_rate_radps: 1.5 };

    fn demand(vd: f64, omega_d: f64) -> Kinematic {
        Kinematic { vd, omega_d, dvd: 2.0, domega_d: -3.0, xe: 0.4, ..Kinematic::default() }
    }

    #[test]
    fn demands_within_their_limits_pass_unchanged() {
        let k = demand(-0.99, 1.49);
        assert_eq!(LIMITS.shape(k), k);
        assert_eq!(DemandLimits::NONE.shape(demand(1e6, -1e6)), demand(1e6, -1e6));
    }

    #[test]
    fn a_demand_beyond_its_limit_stays_under_the_ceiling_with_its_sign() {
        for (omega_d, expected_sign) in [(6.0, 1.0), (-6.0, -1.0), (1e9, 1.0)] {
            let s = LIMITS.shape(demand(0.0, omega_d));
            assert!(s.omega_d.abs() > 1.5 && s.omega_d.abs() <= 1.5 * (1.0 + HEADROOM), "{s:?}");
            assert_eq!(s.omega_d.signum(), expected_sign);
            assert!(s.domega_d.abs() < 3.0);
            assert_eq!(s.xe, 0.4);
        }
        let s = LIMITS.shape(demand(-3.0, 0.0));
        assert!((-1.1..-1.0).contains(&s.vd), "{s:?}");
    }

    /// The shaped demand's derivative is the derivative of the shaped demand (the dynamic
    /// loop backsteps on it), and the shape is C¹ at the limit.
    #[test]
    fn the_shaped_derivative_is_exact() {
        let x = |t: f64| 1.2 + 0.8 * libm::sin(3.0 * t);
        let dx = |t: f64| 2.4 * libm::cos(3.0 * t);
        for k in 0..200 {
            let t = k as f64 * 0.01;
            let h = 1e-6;
            let (_, d) = soft_limit(x(t), dx(t), 1.5);
            let numeric =
                (soft_limit(x(t + h), 0.0, 1.5).0 - soft_limit(x(t - h), 0.0, 1.5).0) / (2.0 * h);
            assert!((d - numeric).abs() < 1e-6, "t {t}: {d} vs {numeric}");
        }
    }

    #[test]
    fn non_finite_demands_pass_through() {
        assert!(LIMITS.shape(demand(f64::NAN, 0.0)).vd.is_nan());
        assert!(LIMITS.shape(demand(0.0, f64::INFINITY)).omega_d.is_infinite());
    }

    #[test]
    fn limits_under_a_ceiling_reach_it_only_asymptotically() {
        let under = DemandLimits::under(DemandLimits { speed_mps: 2.2, yaw_rate_radps: 3.3 });
        assert!(
            (under.speed_mps - 2.0).abs() < 1e-12 && (under.yaw_rate_radps - 3.0).abs() < 1e-12
        );
        assert!(under.shape(demand(50.0, 50.0)).vd <= 2.2);
        assert_eq!(LIMITS.min(under), LIMITS);
    }
}
