//! Gains in physical terms: a user sets how fast each loop should be, and the paper's gains
//! (Table 2 names) follow for the configured vehicle. Linearised about straight-line
//! tracking at speed v (`crates/control/docs/discrete-control.md`):
//!
//! - along-track, eq. (6): ẋe ≈ −k1 xe, so **k1 = ωk**;
//! - heading and cross-track: ÿe + k2 ẏe + k3 v² ye ≈ 0, critically damped at ωk:
//!   **k2 = 2 ωk, k3 = ωk² / v²**;
//! - velocity loops, eqs. (13), (31): ėv = −k ev, so **k4 = k5 = ωv**;
//! - I&I estimators, eq. (20): ξ̇i = −σi ρi φi² ξi, a time constant τe at cos θ = 1:
//!   **σ1 ρ1 = m² / τe, σ2 ρ2 = J² / τe** (σ = ρ = √(σρ));
//! - gradient estimators (laws A, D): the slow root of s² + k s + γ φ² is ≈ γ φ² / k, so
//!   **γ1 = m² k4 / τe, γ2 = J² k5 / τe**; the improved law's cross terms couple e and ξ
//!   the same way (s² + k s + μ φ²), so **μ = γ**;
//! - law E's estimator, ξ̇ = −Γ Mᵀ W M ξ: each wheel parameter decays at 1/τe at the
//!   design wheel speed ωd = v/r with the signs saturated, **γc = 1/(τe (1 + w))**,
//!   **γb = γc/ωd²** (w = m R²/J), the lumped terms a hundred times slower,
//!   **γd1 = 1/(100 τe r²), γd2 = R²/(100 τe w r²)**, and the cross term's slow root at 1/τe
//!   or slower in both loops (s² + k s + μ a² g1, s² + k s + μ b² g2, one μ for both),
//!   **μ = min(k4 / (a² g1 τe), k5 / (b² g2 τe))** with g1 τe = M1 Γ M1ᵀ τe ≤ 0.1 + 4/(1 + w)
//!   and g2 τe = w M2 Γ M2ᵀ τe ≤ 0.1 + 4w/(1 + w) at ωd (0.1 bounds the lumped terms' 0.01);
//!   the Coulomb sign is smoothed over **ε = ωd / 50**.

use libm::sqrt;

use crate::adaptive::{FrictionGains, Gains};
use crate::vehicle::{ParamError, Vehicle, require_positive};

/// Loop speeds in physical units (`[control.tuning]`).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Tuning {
    /// Bandwidth ωk of the kinematic loop (position and heading), rad/s.
    pub kinematic_bandwidth_radps: f64,
    /// The speed v the cross-track gain k3 is designed at (the typical path speed), m/s.
    pub design_speed_mps: f64,
    /// Bandwidth ωv of the velocity and yaw-rate loops, rad/s.
    pub velocity_bandwidth_radps: f64,
    /// Time constant τe of the friction estimators, s.
    pub estimator_time_constant_s: f64,
}

impl Tuning {
    /// Checks every value is finite and positive.
    pub fn validate(&self) -> Result<(), ParamError> {
        require_positive("kinematic_bandwidth_radps", self.kinematic_bandwidth_radps)?;
        require_positive("design_speed_mps", self.design_speed_mps)?;
        require_positive("velocity_bandwidth_radps", self.velocity_bandwidth_radps)?;
        require_positive("estimator_time_constant_s", self.estimator_time_constant_s)
    }

    /// The paper's gains for `vehicle`.
    pub fn gains(&self, vehicle: &Vehicle) -> Gains {
        let (wk, wv, te) = (
            self.kinematic_bandwidth_radps,
            self.velocity_bandwidth_radps,
            self.estimator_time_constant_s,
        );
        let (m, j) = (vehicle.mass_kg, vehicle.inertia_kg_m2);
        let (ii1, ii2) = (sqrt(m * m / te), sqrt(j * j / te));
        Gains {
            k1: wk,
            k2: 2.0 * wk,
            k3: wk * wk / (self.design_speed_mps * self.design_speed_mps),
            k4: wv,
            k5: wv,
            rho1: ii1,
            rho2: ii2,
            sigma1: ii1,
            sigma2: ii2,
            gamma1: m * m * wv / te,
            gamma2: j * j * wv / te,
            mu1: m * m * wv / te,
            mu2: j * j * wv / te,
            paper_literal: false,
            friction: self.friction_gains(vehicle),
        }
    }

    /// Law E's estimator gains for `vehicle`.
    fn friction_gains(&self, vehicle: &Vehicle) -> FrictionGains {
        let te = self.estimator_time_constant_s;
        let (r, big_r) = (vehicle.wheel_radius_m, vehicle.half_wheelbase_m);
        let w = vehicle.mass_kg * big_r * big_r / vehicle.inertia_kg_m2;
        let design_wheel_speed = self.design_speed_mps / r;
        let gamma_coulomb = 1.0 / (te * (1.0 + w));
        let d = vehicle.dynamics();
        let (g1, g2) = ((0.1 + 4.0 / (1.0 + w)) / te, (0.1 + 4.0 * w / (1.0 + w)) / te);
        let wv = self.velocity_bandwidth_radps;
        FrictionGains {
            gamma_coulomb,
            gamma_viscous: gamma_coulomb / (design_wheel_speed * design_wheel_speed),
            gamma_lumped: [1.0 / (100.0 * te * r * r), big_r * big_r / (100.0 * te * w * r * r)],
            mu: (wv / (d.a * d.a * g1 * te)).min(wv / (d.b * d.b * g2 * te)),
            sign_smoothing_radps: design_wheel_speed / 50.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimators_run_at_their_time_constant_for_any_vehicle() {
        let t = Tuning {
            kinematic_bandwidth_radps: 2.0,
            design_speed_mps: 1.0,
            velocity_bandwidth_radps: 15.0,
            estimator_time_constant_s: 0.5,
        };
        for (m, j) in [(2.0, 0.05), (15.0, 0.7), (200.0, 20.0)] {
            let v = Vehicle { mass_kg: m, inertia_kg_m2: j, ..Vehicle::PAPER };
            let g = t.gains(&v);
            let d = v.dynamics();
            // ξ̇2 = −σ2ρ2/J² ξ2 (eq. 20) and ξ̇1 = −σ1ρ1/m² ξ1 at cos θ = 1: both 1/τe.
            assert!((g.sigma2 * g.rho2 * d.phi2() * d.phi2() - 2.0).abs() < 1e-9);
            assert!((g.sigma1 * g.rho1 * d.inv_mass * d.inv_mass - 2.0).abs() < 1e-9);
            assert!((g.gamma2 * d.phi2() * d.phi2() / g.k5 - 2.0).abs() < 1e-9);
            assert_eq!((g.k1, g.k2, g.k3, g.k4), (2.0, 4.0, 4.0, 15.0));
            assert!(g.validate().is_ok());
        }
        assert_eq!(
            Tuning { design_speed_mps: 0.0, ..t }.validate().unwrap_err().name,
            "design_speed_mps"
        );
    }
}
