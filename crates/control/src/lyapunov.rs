//! Lyapunov functions of the paper and their closed-form derivatives along the closed loop:
//! Vk with V̇k of eq. (8) (kinematic model), VL with V̇L of eq. (14) (law A) and VD with V̇D
//! of eq. (33) (law C). Tests compare each closed form with the directional derivative of
//! V along the implemented vector field; a running controller can log V as a health sign.

use crate::adaptive::{Gains, Output};
use crate::kinematic::Kinematic;
use crate::vehicle::Vehicle;

/// Vk = ½xe² + ½ye² + (1 − cos θe)/k3, eq. (7).
pub fn vk(k: &Kinematic, gains: &Gains) -> f64 {
    0.5 * (k.xe * k.xe + k.ye * k.ye) + (1.0 - k.cos_theta_e) / gains.k3
}

/// V̇k = −k1 xe² − (k2/k3) sin²θe along the kinematic model (v = vd, ω = ωd), eq. (8).
pub fn vk_rate(k: &Kinematic, gains: &Gains) -> f64 {
    -gains.k1 * k.xe * k.xe - gains.k2 / gains.k3 * k.sin_theta_e * k.sin_theta_e
}

fn velocity_part(o: &Output) -> f64 {
    0.5 * (o.ve * o.ve + o.omega_e * o.omega_e)
}

/// VL = Vk + ½ve² + ½ωe² + τ̃1²/(2γ1) + τ̃2²/(2γ2), τ̃ = τd − τ̂d, for law A.
pub fn vl(o: &Output, gains: &Gains, tau_d: [f64; 2]) -> f64 {
    let e = o.estimation_error(tau_d);
    vk(&o.kinematic, gains)
        + velocity_part(o)
        + e[0] * e[0] / (2.0 * gains.gamma1)
        + e[1] * e[1] / (2.0 * gains.gamma2)
}

/// V̇L = −k1 xe² − (k2/k3) sin²θe − k4 ve² − k5 ωe², eq. (14).
pub fn vl_rate(o: &Output, gains: &Gains) -> f64 {
    vk_rate(&o.kinematic, gains) - gains.k4 * o.ve * o.ve - gains.k5 * o.omega_e * o.omega_e
}

/// VD = Vk + ½ve² + ½ωe² + ξ1²/(2μ1) + ξ2²/(2μ2), ξ = τ̂est − τd, for law C (μ = 1 in
/// the paper).
pub fn vd(o: &Output, gains: &Gains, tau_d: [f64; 2]) -> f64 {
    let xi = o.estimation_error(tau_d);
    vk(&o.kinematic, gains)
        + velocity_part(o)
        + 0.5 * (xi[0] * xi[0] / gains.mu1 + xi[1] * xi[1] / gains.mu2)
}

/// V̇D of eq. (33): V̇L − σ1ρ1 cos²θ/(μ1 m²) ξ1² − σ2ρ2/(μ2 J²) ξ2², with `cos_theta` = cos θ.
pub fn vd_rate(
    o: &Output,
    gains: &Gains,
    vehicle: &Vehicle,
    cos_theta: f64,
    tau_d: [f64; 2],
) -> f64 {
    let xi = o.estimation_error(tau_d);
    let (m, j) = (vehicle.mass_kg, vehicle.inertia_kg_m2);
    vl_rate(o, gains)
        - gains.sigma1 * gains.rho1 * cos_theta * cos_theta / (gains.mu1 * m * m) * xi[0] * xi[0]
        - gains.sigma2 * gains.rho2 / (gains.mu2 * j * j) * xi[1] * xi[1]
}
