//! (D) Sontag's universal formula, the paper's second baseline (its refs. 14, 15, which give
//! no equations; this instantiation is `docs/control.md`'s). With V = Vk + ½ve² + ½ωe² and the
//! law-A estimates τ̂d in f1 = v̇d − φ1 τ̂d1, f2 = ω̇d − φ2 τ̂d2:
//! LfV = −k1 xe² − (k2/k3) sin²θe + ve (xe + f1) + ωe (sin θe / k3 + f2),
//! β = LgV = [−a ve, −b ωe], τ = −(LfV + √(LfV² + |β|⁴)) / |β|² · β (0 when β = 0),
//! so that V̇ = −√(LfV² + |β|⁴) when τ̂d = τd.

use super::{LawOutput, Terms, traditional};
use libm::sqrt;

/// Law D with estimates `tau_hat` = (τ̂d1, τ̂d2).
#[inline]
pub(super) fn evaluate(t: &Terms, tau_hat: [f64; 2]) -> LawOutput {
    let (g, k, d) = (t.gains, t.kin, t.dynamics);
    let f1 = k.dvd - d.phi1(t.cos_theta) * tau_hat[0];
    let f2 = k.domega_d - d.phi2() * tau_hat[1];
    let lfv = -g.k1 * k.xe * k.xe - g.k2 / g.k3 * k.sin_theta_e * k.sin_theta_e
        + t.ve * (k.xe + f1)
        + t.omega_e * (k.sin_theta_e / g.k3 + f2);
    let beta = [-d.a * t.ve, -d.b * t.omega_e];
    let beta2 = beta[0] * beta[0] + beta[1] * beta[1];
    let tau = if beta2 > 0.0 {
        let scale = -(lfv + sqrt(lfv * lfv + beta2 * beta2)) / beta2;
        [scale * beta[0], scale * beta[1]]
    } else {
        [0.0, 0.0]
    };
    LawOutput { tau, estimate: tau_hat, adaptive_rate: traditional::estimate_rate(t) }
}
