//! Is the sampled loop of [`crate::sampled`] stable for this vehicle, these gains and this
//! state period? Each loop is linearised about perfect tracking and sampled at the state
//! period T, with one whole period of transport delay added (the motor's current lag, an
//! EKF's latency): that delay is the stated margin. A loop passes when the spectral radius
//! of its transition matrix is below 1. `crates/control/docs/discrete-control.md` derives the matrices.
//!
//! - Kinematic loop, eq. (6): along-track e⁺ = e − T k1 e₋₁, heading the same with k2.
//! - Velocity loops with their estimators (eqs. 13, 28, 31), channel i with error e (ve or
//!   ωe), estimation error ξ = τ̂ − τd and net acceleration w = k e − φ ξ (k = k4 or k5;
//!   for Sontag's formula the −β part's gain a² or b²):
//!   e⁺ = e − T w₋₁; I&I ξ⁺ = ξ + gφ (w₋₁ − w − φ ξ) − c (g/Γ) φ e with
//!   g = (1 − e^(−Γφ²T))/φ², c = μ for the improved law; gradient ξ⁺ = ξ − T γ φ e.
//! - Law E's loops in the same form, on the error of the resistive torque M_i ξ (φ = a or b):
//!   its backward-Euler estimator decays that error at g_i = w_i M_i Γ M_iᵀ, taken at the
//!   fastest wheel speed of the envelope (straight for the velocity loop, on the spot for
//!   the yaw-rate loop), and ignores the coupling between the two rows.

use libm::{exp, expm1, log};

use crate::adaptive::{ControlLaw, Law, yaw_weight};

/// The least damping ratio a gradient law's velocity loop may have (see [`LoopMargin`]).
pub const MIN_DAMPING: f64 = 0.3;

/// One loop's margin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopMargin {
    /// The loop, with the gains that set it (as the config names them).
    pub name: &'static str,
    /// Spectral radius of its transition matrix with one period of delay: < 1 is stable.
    pub radius: f64,
    /// Damping ratio ζ = k / (2 √(γ φ²)) of a gradient law's (A, D) velocity loop with its
    /// estimator, s² + k s + γ φ² (∞ for the other loops). Below [`MIN_DAMPING`] the loop
    /// rings on every disturbance and, on torque-limited motors, winds into saturation:
    /// Sontag's formula, whose k is the vehicle's own a² or b², on most rovers.
    pub damping: f64,
}

impl LoopMargin {
    /// Stable with the delay margin, and damped enough.
    pub fn stable(&self) -> bool {
        self.radius < 1.0 && self.damping >= MIN_DAMPING
    }
}

type Matrix<const N: usize> = [[f64; N]; N];

fn multiply<const N: usize>(a: &Matrix<N>, b: &Matrix<N>) -> Matrix<N> {
    core::array::from_fn(|i| core::array::from_fn(|j| (0..N).map(|k| a[i][k] * b[k][j]).sum()))
}

/// ρ(A) = lim ‖A^n‖^(1/n), by squaring A 40 times with the scale kept as a logarithm.
pub fn spectral_radius<const N: usize>(a: &Matrix<N>) -> f64 {
    let norm = |m: &Matrix<N>| m.iter().flatten().map(|x| x.abs()).fold(0.0, f64::max);
    let (mut m, mut log_scale, mut power) = (*a, 0.0, 1.0);
    for _ in 0..40 {
        let n = norm(&m);
        if !n.is_finite() {
            return f64::INFINITY;
        }
        if n == 0.0 {
            return 0.0;
        }
        m.iter_mut().flatten().for_each(|x| *x /= n);
        log_scale += log(n) / power;
        m = multiply(&m, &m);
        power *= 2.0;
    }
    exp(log_scale + log(norm(&m)) / power)
}

/// e⁺ = e − T k e₋₁ on the state [e, e₋₁].
fn delayed_gain(k: f64, t: f64) -> f64 {
    spectral_radius(&[[1.0, -t * k], [1.0, 0.0]])
}

/// How a velocity loop's estimator updates ξ each period.
enum Update {
    /// ξ⁺ = ξ − T γ φ e (laws A, D).
    Gradient { gain: f64 },
    /// ξ⁺ = ξ + gφ (w₋₁ − w − φ ξ) − c e (laws B, C, E).
    Observer { g_phi: f64, cross: f64 },
}

/// The velocity loop with its estimator, on the state [e, ξ, w₋₁].
fn velocity_loop(k: f64, phi: f64, update: Update, t: f64) -> f64 {
    let w = [k, -phi, 0.0];
    let xi = match update {
        Update::Observer { g_phi, cross } => {
            [-g_phi * w[0] - cross, 1.0 - g_phi * (w[1] + phi), g_phi]
        }
        Update::Gradient { gain } => [-t * gain * phi, 1.0, 0.0],
    };
    spectral_radius(&[[1.0, 0.0, -t], xi, w])
}

/// The I&I laws' exact update with gain Γ = `gain` (the improved law's cross term μ).
fn exact_update(gain: f64, phi: f64, mu: Option<f64>, t: f64) -> Update {
    let x = gain * phi * phi * t;
    // g φ and g/Γ with g = (1 − e^(−x))/φ².
    let effective = if x > 1e-12 { -expm1(-x) / (gain * phi * phi) } else { t };
    Update::Observer {
        g_phi: gain * effective * phi,
        cross: mu.map_or(0.0, |m| m * effective * phi),
    }
}

/// Law E's update in channel `i` (0: velocity, 1: yaw rate) at wheel speeds up to
/// `max_speed_mps` / r.
fn wheel_friction_update(law: &ControlLaw, i: usize, max_speed_mps: f64, t: f64) -> Update {
    let (v, d, f) = (law.vehicle(), law.dynamics(), &law.gains().friction);
    let (r, big_r) = (v.wheel_radius_m, v.half_wheelbase_m);
    // Both wheels at the fastest speed, their signs saturated: M_i Γ M_iᵀ's wheel part.
    let wheel_speed = max_speed_mps / r;
    let wheels = 2.0 * (f.gamma_coulomb + f.gamma_viscous * wheel_speed * wheel_speed);
    let (g, phi) = if i == 0 {
        (f.gamma_lumped[0] * r * r + wheels, d.a)
    } else {
        (yaw_weight(v) * (f.gamma_lumped[1] * r * r / (big_r * big_r) + wheels), d.b)
    };
    Update::Observer { g_phi: g * t / (phi * (1.0 + g * t)), cross: f.mu * g * phi * t }
}

/// The margins of every loop of `law` sampled every `state_period_s` at speeds up to
/// `max_speed_mps` (only law E's loops depend on it).
pub fn margins(law: &ControlLaw, state_period_s: f64, max_speed_mps: f64) -> [LoopMargin; 4] {
    let (g, d, t) = (law.gains(), law.dynamics(), state_period_s);
    let (gain1, gain2) = match law.law() {
        Law::Ii | Law::ImprovedIi => (g.sigma1 * g.rho1, g.sigma2 * g.rho2),
        Law::Lyapunov | Law::Sontag | Law::WheelFriction => (g.gamma1, g.gamma2),
    };
    let (k4, k5) = match law.law() {
        Law::Sontag => (d.a * d.a, d.b * d.b),
        _ => (g.k4, g.k5),
    };
    let (n1, n2) = match law.law() {
        Law::Sontag => ("velocity loop (Sontag: a², gamma1)", "yaw-rate loop (Sontag: b², gamma2)"),
        Law::Lyapunov => ("velocity loop (k4, gamma1)", "yaw-rate loop (k5, gamma2)"),
        Law::Ii | Law::ImprovedIi => {
            ("velocity loop (k4, sigma1·rho1)", "yaw-rate loop (k5, sigma2·rho2)")
        }
        Law::WheelFriction => {
            ("velocity loop (k4, friction gains)", "yaw-rate loop (k5, friction gains)")
        }
    };
    let damping = |k: f64, gain: f64, phi: f64| match law.law() {
        Law::Lyapunov | Law::Sontag => k / (2.0 * libm::sqrt(gain * phi * phi)),
        Law::Ii | Law::ImprovedIi | Law::WheelFriction => f64::INFINITY,
    };
    // The acceleration per unit of estimation error: φ for the paper's laws, a or b for E's
    // error of the resistive torque.
    let (p1, p2) = match law.law() {
        Law::WheelFriction => (d.a, d.b),
        _ => (d.inv_mass, d.phi2()),
    };
    let update = |i: usize, gain: f64, phi: f64, mu: f64| match law.law() {
        Law::Lyapunov | Law::Sontag => Update::Gradient { gain },
        Law::Ii => exact_update(gain, phi, None, t),
        Law::ImprovedIi => exact_update(gain, phi, Some(mu), t),
        Law::WheelFriction => wheel_friction_update(law, i, max_speed_mps, t),
    };
    let kinematic =
        |name, k| LoopMargin { name, radius: delayed_gain(k, t), damping: f64::INFINITY };
    [
        kinematic("along-track loop (k1)", g.k1),
        kinematic("heading loop (k2)", g.k2),
        LoopMargin {
            name: n1,
            radius: velocity_loop(k4, p1, update(0, gain1, p1, g.mu1), t),
            damping: damping(k4, gain1, p1),
        },
        LoopMargin {
            name: n2,
            radius: velocity_loop(k5, p2, update(1, gain2, p2, g.mu2), t),
            damping: damping(k5, gain2, p2),
        },
    ]
}

/// The fastest linear rate of the *continuous* closed loop of `law` (what a fixed-step
/// integrator of [`crate::closed_loop`] must resolve), 1/s, and what sets it: the I&I
/// decay σρφ² of eq. (20), the velocity gains k4, k5 (Sontag: a², b²), the kinematic
/// gains, and the estimator couplings √(γφ²) (laws A, D) or √(μφ²) (law C).
pub fn continuous_stiffness(law: &ControlLaw) -> (&'static str, f64) {
    let (g, d) = (law.gains(), law.dynamics());
    let (p1, p2) = (d.inv_mass * d.inv_mass, d.phi2() * d.phi2());
    let mut rates = [
        ("k1", g.k1),
        ("k2", g.k2),
        ("k4", g.k4),
        ("k5", g.k5),
        ("sigma1·rho1/m²", 0.0),
        ("sigma2·rho2/J²", 0.0),
        ("√(gamma1)/m", libm::sqrt(g.gamma1 * p1)),
        ("√(gamma2)/J", libm::sqrt(g.gamma2 * p2)),
    ];
    match law.law() {
        Law::Ii | Law::ImprovedIi => {
            rates[4].1 = g.sigma1 * g.rho1 * p1;
            rates[5].1 = g.sigma2 * g.rho2 * p2;
            let improved = law.law() == Law::ImprovedIi;
            rates[6] = ("√(mu1)/m", if improved { libm::sqrt(g.mu1 * p1) } else { 0.0 });
            rates[7] = ("√(mu2)/J", if improved { libm::sqrt(g.mu2 * p2) } else { 0.0 });
        }
        Law::Sontag => {
            rates[2] = ("a²", d.a * d.a);
            rates[3] = ("b²", d.b * d.b);
        }
        Law::Lyapunov | Law::WheelFriction => {}
    }
    rates.into_iter().fold(("", 0.0), |a, b| if b.1 > a.1 { b } else { a })
}

/// The loop with the least margin: a failing one first, then the largest radius.
pub fn worst(law: &ControlLaw, state_period_s: f64, max_speed_mps: f64) -> LoopMargin {
    let key = |m: &LoopMargin| (!m.stable(), m.radius);
    let all = margins(law, state_period_s, max_speed_mps);
    all.into_iter().fold(all[0], |a, b| if key(&b) > key(&a) { b } else { a })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::adaptive::Gains;
    use crate::vehicle::Vehicle;

    #[test]
    fn the_radius_of_known_matrices() {
        assert!((spectral_radius(&[[0.5, 0.0], [0.0, -0.9]]) - 0.9).abs() < 1e-9);
        // A rotation scaled by 0.8, and a Jordan block whose norm grows before it decays.
        let (c, s) = (0.8 * libm::cos(1.0), 0.8 * libm::sin(1.0));
        assert!((spectral_radius(&[[c, -s], [s, c]]) - 0.8).abs() < 1e-9);
        assert!((spectral_radius(&[[0.99, 100.0], [0.0, 0.99]]) - 0.99).abs() < 1e-6);
        assert!(
            (spectral_radius(&[[1.5, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]) - 1.5).abs()
                < 1e-9
        );
    }

    #[test]
    fn the_continuous_loop_of_a_light_vehicle_is_stiff_in_its_i_and_i_decay() {
        let rover = Vehicle { inertia_kg_m2: 0.7, mass_kg: 16.0, ..Vehicle::PAPER };
        let law = ControlLaw::new(rover, Gains::FITTED, Law::ImprovedIi).unwrap();
        let (name, rate) = continuous_stiffness(&law);
        assert_eq!(name, "sigma2·rho2/J²");
        assert!((rate - 150.0 / 0.49).abs() < 1e-9);
        let paper = ControlLaw::new(Vehicle::PAPER, Gains::FITTED, Law::ImprovedIi).unwrap();
        assert_eq!(continuous_stiffness(&paper), ("k4", 30.0));
    }

    #[test]
    fn a_gradient_loop_that_would_ring_is_refused_for_its_damping() {
        // Sontag's formula on a 5 kg rover tuned for 20 rad/s and 0.25 s: s² + a² s + γφ²
        // with a² = 2.5 s⁻¹ against γφ² = 80 s⁻² is stable (radius < 1) but ζ = 0.14.
        let small = Vehicle { mass_kg: 5.0, inertia_kg_m2: 0.2, ..Vehicle::PAPER };
        let tuning = crate::Tuning {
            kinematic_bandwidth_radps: 3.0,
            design_speed_mps: 1.0,
            velocity_bandwidth_radps: 20.0,
            estimator_time_constant_s: 0.25,
        };
        let d = ControlLaw::new(small, tuning.gains(&small), Law::Sontag).unwrap();
        let velocity = margins(&d, 0.01, 1.0)[2];
        assert!(velocity.radius < 1.0, "{velocity:?}");
        let a2 = d.dynamics().a * d.dynamics().a;
        assert!((velocity.damping - a2 / (2.0 * libm::sqrt(80.0))).abs() < 1e-9, "{velocity:?}");
        assert!(!velocity.stable() && !worst(&d, 0.01, 1.0).stable());
        // Law A with the same tuning: ζ = k4 / (2 √(k4/τe)) = 1.12 on any vehicle.
        let a = ControlLaw::new(small, tuning.gains(&small), Law::Lyapunov).unwrap();
        assert!((margins(&a, 0.01, 1.0)[2].damping - 20.0 / (2.0 * libm::sqrt(80.0))).abs() < 1e-9);
        assert!(worst(&a, 0.01, 1.0).stable(), "{:?}", margins(&a, 0.01, 1.0));
    }

    #[test]
    fn a_delayed_loop_is_stable_below_k_t_of_one() {
        // z² − z + kT: complex roots of modulus √(kT) once kT > 1/4.
        assert!((delayed_gain(30.0, 0.02) - libm::sqrt(0.6)).abs() < 1e-9);
        assert!(delayed_gain(30.0, 0.04) > 1.0);
    }

    #[test]
    fn forward_euler_limits_do_not_apply_to_the_exact_i_and_i_update() {
        // J = 0.05 kg·m² at 50 Hz with the paper's σ2 ρ2 = 150: Γ2 φ2² T = 1200, far past
        // Euler's bound of 2. The exact update is deadbeat there, which a whole period of
        // delay makes oscillate (radius 1): refused. Tuned to a 0.2 s estimator it passes.
        let small = Vehicle { inertia_kg_m2: 0.05, mass_kg: 2.0, ..Vehicle::PAPER };
        let paper = ControlLaw::new(small, Gains::FITTED, Law::ImprovedIi).unwrap();
        assert!(!worst(&paper, 0.02, 1.0).stable(), "{:?}", margins(&paper, 0.02, 1.0));
        let tuning = crate::Tuning {
            kinematic_bandwidth_radps: 2.0,
            design_speed_mps: 1.0,
            velocity_bandwidth_radps: 15.0,
            estimator_time_constant_s: 0.2,
        };
        let law = ControlLaw::new(small, tuning.gains(&small), Law::ImprovedIi).unwrap();
        for t in [1e-3, 0.01, 0.02] {
            assert!(worst(&law, t, 1.0).stable(), "{t}: {:?}", margins(&law, t, 1.0));
        }
        // The gradient law with the paper's γ = 10 is not: γ φ2² T = 80 > k5 = 30.
        let a = ControlLaw::new(small, Gains::FITTED, Law::Lyapunov).unwrap();
        assert_eq!(worst(&a, 0.02, 1.0).name, "yaw-rate loop (k5, gamma2)");
        assert!(!worst(&a, 0.02, 1.0).stable());
        // Sontag's formula has a yaw-rate gain of b² ≈ 1550 s⁻¹ there.
        let d = ControlLaw::new(small, Gains::FITTED, Law::Sontag).unwrap();
        assert!(!worst(&d, 1e-3, 1.0).stable());
    }
}
