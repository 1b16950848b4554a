//! (A) Traditional Lyapunov-based adaptive control, eq. (13): certainty-equivalent torques
//! with gradient estimates τ̂̇d1 = −γ1 ve φ1, τ̂̇d2 = −γ2 ωe φ2, which make
//! V̇L = −k1 xe² − (k2/k3) sin²θe − k4 ve² − k5 ωe² (eq. 14). Law D reuses the estimates.

use super::{LawOutput, Terms};

/// τ̂̇d of eq. (13) for the current velocity errors.
#[inline]
pub(super) fn estimate_rate(t: &Terms) -> [f64; 2] {
    [
        -t.gains.gamma1 * t.ve * t.dynamics.phi1(t.cos_theta),
        -t.gains.gamma2 * t.omega_e * t.dynamics.phi2(),
    ]
}

/// Law A with estimates `tau_hat` = (τ̂d1, τ̂d2).
#[inline]
pub(super) fn evaluate(t: &Terms, tau_hat: [f64; 2]) -> LawOutput {
    LawOutput {
        tau: t.certainty_equivalent_torques(tau_hat),
        estimate: tau_hat,
        adaptive_rate: estimate_rate(t),
    }
}
