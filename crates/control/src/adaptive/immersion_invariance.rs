//! (B) Immersion and Invariance adaptive control, eqs. (15)–(19), (28), and (C) its improved
//! form of Theorem 4, eq. (31).
//!
//! The estimate is τ̂est = τ̂n + σ α with tuning functions α1 = ρ1 v cos θ / m and
//! α2 = ρ2 ω / J; the laws for τ̂n make the off-manifold coordinates ξ = τ̂est − τd obey
//! ξ̇1 = −σ1ρ1 cos²θ/m² ξ1, ξ̇2 = −σ2ρ2/J² ξ2 exactly (eq. 20). The improved law adds
//! −μ1 ve φ1 and −μ2 ωe φ2 (μ = 1 in the paper), which gives V̇D of eq. (33).

use super::{LawOutput, Terms};
use crate::adaptive::Gains;
use crate::plant::State;
use crate::vehicle::Dynamics;

/// σ1 α1 = σ1 ρ1 v cos θ / m and σ2 α2 = σ2 ρ2 ω / J, eq. (15).
#[inline]
pub(super) fn tuning_terms(g: &Gains, d: &Dynamics, s: &State, cos_theta: f64) -> [f64; 2] {
    // In the order the golden runs were computed: σ (ρ v φ).
    [g.sigma1 * (g.rho1 * s.v * d.phi1(cos_theta)), g.sigma2 * (g.rho2 * s.omega * d.phi2())]
}

/// Law B (`improved` = false) or C (`improved` = true) with `tau_n` = (τ̂n1, τ̂n2).
#[inline]
pub(super) fn evaluate(t: &Terms, tau_n: [f64; 2], improved: bool) -> LawOutput {
    let (g, d, s) = (t.gains, t.dynamics, t.state);
    let phi1 = d.phi1(t.cos_theta);
    let phi2 = d.phi2();

    let sigma_alpha = tuning_terms(g, d, s, t.cos_theta);
    let estimate = [tau_n[0] + sigma_alpha[0], tau_n[1] + sigma_alpha[1]];
    let tau = t.certainty_equivalent_torques(estimate);

    let dalpha1_dtheta = -g.rho1 * s.v * t.sin_theta * d.inv_mass;
    let dalpha1_dv = g.rho1 * phi1;
    let dalpha2_domega = g.rho2 * phi2;
    let mut rate = [
        -g.sigma1 * dalpha1_dtheta * s.omega
            - g.sigma1 * dalpha1_dv * (d.a * tau[0] + phi1 * estimate[0]),
        -g.sigma2 * dalpha2_domega * (d.b * tau[1] + phi2 * estimate[1]),
    ];
    if improved {
        rate[0] -= g.mu1 * t.ve * phi1;
        rate[1] -= g.mu2 * t.omega_e * phi2;
    }
    LawOutput { tau, estimate, adaptive_rate: rate }
}
