//! Identification of a differential-drive rover from a driven manoeuvre: its mass m, yaw
//! inertia J and each wheel's friction, by linear least squares (nalgebra's SVD), each value
//! with its standard deviation.
//!
//! The model is eq. (1) (`docs/control.md`) with the lumped τd replaced by physical wheel
//! friction. Wheel i turns at wᵢ = (v ± R ω)/r (right +, left −) and loses
//! fᵢ = cᵢ·tanh(wᵢ/w_ε) + bᵢ·wᵢ of its torque τᵢ to friction (Coulomb cᵢ, smoothed within w_ε
//! of rest, and viscous bᵢ, both at the wheel), so
//!
//! ```text
//! m v̇ = (τR − fR + τL − fL)/r        J ω̇ = R (τR − fR − τL + fL)/r
//! ```
//!
//! The accelerations, differentiated from noisy odometry, are the noisiest measurements, so
//! they are kept on the measured side: divided by m and by J, each equation is linear in its
//! own parameters,
//!
//! ```text
//! v̇ = α F − (α cR sR + α bR wR + α cL sL + α bL wL)/r            α = 1/m, F = (τR + τL)/r
//! ω̇ = β T − R (β cR sR + β bR wR − β cL sL − β bL wL)/r          β = 1/J, T = R (τR − τL)/r
//! ```
//!
//! with sᵢ = tanh(wᵢ/w_ε), and what is not friction kept as the paper keeps its lumped τd:
//! a slope (a force fixed in the world: g_E cos θ + g_N sin θ along the heading, θ the
//! heading) in the first, a constant yaw acceleration in the second. Each is solved in the
//! least-squares sense; the residual's variance σ² = |y − Aθ|²/(n − p) gives the covariance
//! σ² (AᵀA)⁻¹, and m = 1/α, cᵢ = (α cᵢ)/α and
//! so on carry it over to first order. Each wheel's friction is seen by both equations: the
//! two values are averaged by the inverse of their variances. A manoeuvre that does not
//! excite a parameter (no turning leaves J free) is refused, naming it.

pub mod manoeuvre;
pub mod recording;

use nalgebra::{DMatrix, DVector};
use ugv_control::{Vehicle, WheelTorques};

/// One sample of the manoeuvre: the torques at the wheels, the measured motion, and its
/// rate of change (from the odometry, differentiated and filtered by the caller).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Torques applied at the wheels, N·m.
    pub torques: WheelTorques,
    /// Forward speed v, m/s.
    pub v_mps: f64,
    /// Yaw rate ω, rad/s.
    pub omega_radps: f64,
    /// Heading θ, rad (where a slope pulls along it).
    pub heading_rad: f64,
    /// Forward acceleration v̇, m/s².
    pub accel_mps2: f64,
    /// Yaw acceleration ω̇, rad/s².
    pub yaw_accel_radps2: f64,
}

/// A fitted value and its standard deviation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The value.
    pub value: f64,
    /// Its standard deviation (same unit).
    pub std_dev: f64,
}

/// One wheel's friction, at the wheel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelFriction {
    /// Coulomb friction c, N·m.
    pub coulomb_nm: Estimate,
    /// Viscous friction b, N·m per rad/s of wheel speed.
    pub viscous_nm_s_per_rad: Estimate,
}

/// What the manoeuvre tells of the rover.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Identified {
    /// Mass m, kg.
    pub mass_kg: Estimate,
    /// Yaw inertia J, kg·m².
    pub inertia_kg_m2: Estimate,
    /// Right wheel's friction.
    pub right: WheelFriction,
    /// Left wheel's friction.
    pub left: WheelFriction,
    /// Samples fitted.
    pub samples: usize,
}

impl Identified {
    /// `geometry` (its r and R) with the identified mass and inertia.
    pub fn vehicle(&self, geometry: Vehicle) -> Vehicle {
        Vehicle { mass_kg: self.mass_kg.value, inertia_kg_m2: self.inertia_kg_m2.value, ..geometry }
    }
}

/// Why a manoeuvre could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentifyError {
    /// Fewer samples than the fit needs.
    #[error("{got} samples: the fit needs at least {needed}")]
    TooFewSamples {
        /// Samples given.
        got: usize,
        /// Samples needed.
        needed: usize,
    },
    /// A sample holds NaN or infinity.
    #[error("sample {0} is not finite")]
    NotFinite(usize),
    /// The geometry or the smoothing speed is not a positive number.
    #[error("{0} must be finite and > 0")]
    BadSetting(&'static str),
    /// The manoeuvre leaves a parameter undetermined.
    #[error("the manoeuvre does not excite {}: {}", .0, hint(.0))]
    NotExcited(&'static str),
    /// The fit is not a physical rover (the data do not follow the model).
    #[error("the fit gives {name} = {value}, not > 0: the data do not follow the model")]
    Unphysical {
        /// The parameter.
        name: &'static str,
        /// Its fitted value.
        value: f64,
    },
}

fn hint(name: &str) -> &'static str {
    match name {
        "J" => "turn on the spot, speeding up and slowing down",
        "m" => "accelerate and brake in a straight line",
        "slope" => "turn to several headings, at rest and driving",
        _ => "drive each wheel both ways at several speeds",
    }
}

/// What each equation's parameters are called in errors, in θ's order.
const NAMES: (&[&str], &[&str]) =
    (&["m", "cR", "bR", "cL", "bL", "slope", "slope"], &["J", "cR", "bR", "cL", "bL", "yaw bias"]);

/// Singular values below this share of the largest leave their direction undetermined.
const RANK_TOLERANCE: f64 = 1e-9;

/// One equation's least-squares fit: θ and its covariance.
struct Fit {
    theta: DVector<f64>,
    covariance: DMatrix<f64>,
}

impl Fit {
    /// The fit of A θ = y; a direction A leaves undetermined is named from `names`.
    fn of(a: DMatrix<f64>, y: &DVector<f64>, names: &[&'static str]) -> Result<Fit, IdentifyError> {
        let svd = a.clone().svd(true, true);
        let largest = svd.singular_values.max();
        let v_t = svd.v_t.as_ref().ok_or(IdentifyError::NotExcited(names[0]))?;
        for (i, &sv) in svd.singular_values.iter().enumerate() {
            if sv.partial_cmp(&(RANK_TOLERANCE * largest)) != Some(std::cmp::Ordering::Greater) {
                // The undetermined direction: the parameter it moves most.
                let most = (0..names.len())
                    .max_by(|&a, &b| v_t[(i, a)].abs().total_cmp(&v_t[(i, b)].abs()));
                return Err(IdentifyError::NotExcited(names[most.unwrap_or(0)]));
            }
        }
        let theta = svd.solve(y, 0.0).map_err(|_| IdentifyError::NotExcited(names[0]))?;
        let dof = y.len().saturating_sub(names.len()).max(1) as f64;
        let variance = (y - &a * &theta).norm_squared() / dof;
        // (AᵀA)⁻¹ = V Σ⁻² Vᵀ.
        let inverse_squares = svd.singular_values.map(|sv| 1.0 / (sv * sv));
        let covariance =
            v_t.transpose() * DMatrix::from_diagonal(&inverse_squares) * v_t * variance;
        Ok(Fit { theta, covariance })
    }

    /// 1/θ₀ (m or J), to first order.
    fn reciprocal(&self) -> Estimate {
        let k = self.theta[0];
        Estimate { value: 1.0 / k, std_dev: self.covariance[(0, 0)].sqrt() / (k * k) }
    }

    /// θⱼ/θ₀ (a friction parameter), to first order.
    fn ratio(&self, j: usize) -> Estimate {
        let (k, g) = (self.theta[0], self.theta[j]);
        let c = &self.covariance;
        let variance =
            (c[(j, j)] - 2.0 * g / k * c[(0, j)] + (g / k).powi(2) * c[(0, 0)]) / (k * k);
        Estimate { value: g / k, std_dev: variance.max(0.0).sqrt() }
    }
}

/// Two estimates of one value, weighted by the inverse of their variances.
fn combined(a: Estimate, b: Estimate) -> Estimate {
    let (wa, wb) = (1.0 / a.std_dev.powi(2), 1.0 / b.std_dev.powi(2));
    if !(wa.is_finite() && wb.is_finite()) {
        // An exact fit: either is the value.
        return if a.std_dev <= b.std_dev { a } else { b };
    }
    Estimate { value: (wa * a.value + wb * b.value) / (wa + wb), std_dev: (wa + wb).sqrt().recip() }
}

/// Fits `samples` of a rover of wheel radius r and half wheelbase R (`geometry`; its mass
/// and inertia are ignored), with Coulomb friction smoothed within `smoothing_radps` of a
/// wheel at rest.
pub fn fit(
    samples: &[Sample],
    geometry: &Vehicle,
    smoothing_radps: f64,
) -> Result<Identified, IdentifyError> {
    let (r, half) = (geometry.wheel_radius_m, geometry.half_wheelbase_m);
    let settings =
        [("wheel_radius_m", r), ("half_wheelbase_m", half), ("smoothing_radps", smoothing_radps)];
    for (name, v) in settings {
        if !(v.is_finite() && v > 0.0) {
            return Err(IdentifyError::BadSetting(name));
        }
    }
    let needed = NAMES.0.len() + 1;
    if samples.len() < needed {
        return Err(IdentifyError::TooFewSamples { got: samples.len(), needed });
    }
    let n = samples.len();
    let (mut a1, mut a2) = (DMatrix::zeros(n, NAMES.0.len()), DMatrix::zeros(n, NAMES.1.len()));
    let (mut y1, mut y2) = (DVector::zeros(n), DVector::zeros(n));
    for (k, s) in samples.iter().enumerate() {
        let values =
            [s.torques.right, s.torques.left, s.v_mps, s.omega_radps, s.heading_rad, s.accel_mps2];
        if !values.iter().chain([&s.yaw_accel_radps2]).all(|v| v.is_finite()) {
            return Err(IdentifyError::NotFinite(k));
        }
        let w = [(s.v_mps + half * s.omega_radps) / r, (s.v_mps - half * s.omega_radps) / r];
        let sign = w.map(|w| (w / smoothing_radps).tanh());
        a1[(k, 0)] = (s.torques.right + s.torques.left) / r;
        a2[(k, 0)] = half * (s.torques.right - s.torques.left) / r;
        for (wheel, side) in [(0, 1.0), (1, -1.0)] {
            let (c, b) = (1 + 2 * wheel, 2 + 2 * wheel);
            a1[(k, c)] = -sign[wheel] / r;
            a1[(k, b)] = -w[wheel] / r;
            a2[(k, c)] = -side * half * sign[wheel] / r;
            a2[(k, b)] = -side * half * w[wheel] / r;
        }
        (a1[(k, 5)], a1[(k, 6)]) = (s.heading_rad.cos(), s.heading_rad.sin());
        a2[(k, 5)] = 1.0;
        y1[k] = s.accel_mps2;
        y2[k] = s.yaw_accel_radps2;
    }
    let (straight, turning) = (Fit::of(a1, &y1, NAMES.0)?, Fit::of(a2, &y2, NAMES.1)?);
    for (fit, name) in [(&straight, "m"), (&turning, "J")] {
        if fit.theta[0].partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return Err(IdentifyError::Unphysical { name, value: 1.0 / fit.theta[0] });
        }
    }
    let both = |j: usize| combined(straight.ratio(j), turning.ratio(j));
    let wheel = |c: usize| WheelFriction { coulomb_nm: both(c), viscous_nm_s_per_rad: both(c + 1) };
    Ok(Identified {
        mass_kg: straight.reciprocal(),
        inertia_kg_m2: turning.reciprocal(),
        right: wheel(1),
        left: wheel(3),
        samples: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rover with real proportions and its friction (right, left): (c, b) at the wheel.
    const ROVER: Vehicle =
        Vehicle { mass_kg: 12.0, inertia_kg_m2: 0.7, wheel_radius_m: 0.1, half_wheelbase_m: 0.2 };
    const FRICTION: [(f64, f64); 2] = [(0.4, 0.05), (0.5, 0.03)];
    const SMOOTHING: f64 = 0.05;

    /// The motion's rate of change under `torques` at (v, ω), as the model has it.
    fn accelerations(v: f64, omega: f64, t: WheelTorques) -> (f64, f64) {
        let (r, half) = (ROVER.wheel_radius_m, ROVER.half_wheelbase_m);
        let w = [(v + half * omega) / r, (v - half * omega) / r];
        let f = [0, 1].map(|i| FRICTION[i].0 * (w[i] / SMOOTHING).tanh() + FRICTION[i].1 * w[i]);
        let accel = (t.right - f[0] + t.left - f[1]) / (r * ROVER.mass_kg);
        let yaw = half * (t.right - f[0] - t.left + f[1]) / (r * ROVER.inertia_kg_m2);
        (accel, yaw)
    }

    /// The torques of the manoeuvre at time t (30 s): straight acceleration and braking,
    /// turning on the spot both ways, and a speed sweep while turning gently.
    fn manoeuvre(t: f64) -> WheelTorques {
        let (right, left) = match t {
            t if t < 8.0 => {
                let push = if (t % 4.0) < 2.0 { 1.2 } else { -0.8 };
                (push, push)
            }
            t if t < 16.0 => {
                let spin = if (t % 4.0) < 2.0 { 0.9 } else { -0.9 };
                (spin, -spin)
            }
            t => {
                let sweep = 0.8 * (0.9 * (t - 16.0)).sin() + 0.5;
                (sweep + 0.15, sweep - 0.1)
            }
        };
        WheelTorques { right, left }
    }

    /// The manoeuvre driven on the model at 1 kHz, sampled at 100 Hz; `noise` (m/s², rad/s²)
    /// is added to the measured accelerations, reproducibly.
    fn drive(noise: f64, until_s: f64, torques: impl Fn(f64) -> WheelTorques) -> Vec<Sample> {
        let (mut v, mut omega, mut heading, dt) = (0.0, 0.0, 0.0, 1e-3);
        let mut seed: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut uniform = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let mut samples = Vec::new();
        for k in 0..(until_s / dt) as usize {
            let t = torques(k as f64 * dt);
            let (accel, yaw) = accelerations(v, omega, t);
            if k % 10 == 0 {
                samples.push(Sample {
                    torques: t,
                    v_mps: v,
                    omega_radps: omega,
                    heading_rad: heading,
                    accel_mps2: accel + noise * uniform(),
                    yaw_accel_radps2: yaw + noise * uniform(),
                });
            }
            (v, omega, heading) = (v + accel * dt, omega + yaw * dt, heading + omega * dt);
        }
        samples
    }

    fn relative_error(e: Estimate, truth: f64) -> f64 {
        (e.value - truth).abs() / truth
    }

    #[test]
    fn noise_free_data_give_the_true_rover() {
        let fitted = fit(&drive(0.0, 30.0, manoeuvre), &ROVER, SMOOTHING).unwrap();
        assert!(relative_error(fitted.mass_kg, ROVER.mass_kg) < 1e-9, "{fitted:?}");
        assert!(relative_error(fitted.inertia_kg_m2, ROVER.inertia_kg_m2) < 1e-9, "{fitted:?}");
        for (wheel, (c, b)) in [fitted.right, fitted.left].iter().zip(FRICTION) {
            assert!(relative_error(wheel.coulomb_nm, c) < 1e-9, "{wheel:?}");
            assert!(relative_error(wheel.viscous_nm_s_per_rad, b) < 1e-9, "{wheel:?}");
        }
        assert!(fitted.mass_kg.std_dev < 1e-9, "no residual, no doubt: {fitted:?}");
        assert_eq!(fitted.vehicle(Vehicle::PAPER).inertia_kg_m2, fitted.inertia_kg_m2.value);
        assert_eq!(fitted.samples, 3000);
    }

    #[test]
    fn noisy_data_land_within_the_targets_and_their_stated_uncertainty() {
        // 0.1 m/s² and rad/s² of noise on every sample: what differentiated odometry gives.
        let fitted = fit(&drive(0.1, 30.0, manoeuvre), &ROVER, SMOOTHING).unwrap();
        println!("{fitted:#?}");
        let checks = [
            (fitted.mass_kg, ROVER.mass_kg, 0.10),
            (fitted.inertia_kg_m2, ROVER.inertia_kg_m2, 0.10),
            (fitted.right.coulomb_nm, FRICTION[0].0, 0.20),
            (fitted.left.coulomb_nm, FRICTION[1].0, 0.20),
        ];
        for (estimate, truth, target) in checks {
            assert!(relative_error(estimate, truth) < target, "{estimate:?} vs {truth}");
            let off = (estimate.value - truth).abs();
            assert!(off < 4.0 * estimate.std_dev, "{estimate:?} is {off} off {truth}: σ too small");
            assert!(estimate.std_dev > 0.0);
        }
    }

    #[test]
    fn a_manoeuvre_without_turning_leaves_the_inertia_unknown_and_says_so() {
        let straight = |t: f64| {
            let push = 0.8 * (0.7 * t).sin() + 0.6;
            WheelTorques { right: push, left: push }
        };
        let e = fit(&drive(0.0, 20.0, straight), &ROVER, SMOOTHING).unwrap_err();
        assert_eq!(e, IdentifyError::NotExcited("J"));
        assert!(e.to_string().contains("turn on the spot"), "{e}");
    }

    #[test]
    fn bad_input_is_refused_by_name() {
        let mut samples = drive(0.0, 1.0, manoeuvre);
        assert_eq!(
            fit(&samples[..3], &ROVER, SMOOTHING).unwrap_err(),
            IdentifyError::TooFewSamples { got: 3, needed: 8 }
        );
        samples[7].accel_mps2 = f64::NAN;
        assert_eq!(fit(&samples, &ROVER, SMOOTHING).unwrap_err(), IdentifyError::NotFinite(7));
        let flat = Vehicle { wheel_radius_m: 0.0, ..ROVER };
        assert_eq!(
            fit(&samples, &flat, SMOOTHING).unwrap_err(),
            IdentifyError::BadSetting("wheel_radius_m")
        );
    }
}
