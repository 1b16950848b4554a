//! (E) Wheel friction by Immersion and Invariance, beyond the paper (`docs/control.md`,
//! law E). The unknowns are θ = [τd1, τd2, cR, bR, cL, bL]: the paper's lumped uncertainty
//! kept, and each wheel's Coulomb and viscous friction ([`crate::wheel_friction`]). The
//! resistive generalised torque is M(ζ) θ with
//!
//!   M1 = [−r cos θ, 0, sR, ωR, sL, ωL],  M2 = [0, −r/R, sR, ωR, −sL, −ωL],
//!
//! so that eq. (1) reads v̇ = a (τ1 − M1 θ), ω̇ = b (τ2 − M2 θ). The torques are eq. (31)'s
//! with M θ̂ in place of the φ τ̂ terms. The estimate θ̂ = θ̂n + Γ B(ζ) uses the tuning
//! functions B = (r/a) [v cos θ, ω, −F(ωR), −ωR²/2, −F(ωL), −ωL²/2], F(ω) = ε ln cosh(ω/ε),
//! whose gradients ∂B/∂v = −M1ᵀ/a, ∂B/∂ω = −(R/a) M2ᵀ make the off-manifold error ξ = θ̂ − θ
//! obey ξ̇ = −Γ Mᵀ W M ξ, W = diag(1, m R²/J): eq. (20) for a vector of unknowns. The
//! improved law's cross term μ Γ (a ve M1ᵀ + b ωe M2ᵀ) turns eq. (33) into
//! V̇ = V̇L − |W^½ M ξ|²/μ for V = VL + ξᵀ Γ⁻¹ ξ / (2μ).

use super::{ControlLaw, FrictionGains, Terms};
use crate::plant::State;
use crate::vehicle::Vehicle;
use crate::wheel_friction::{WheelFriction, smoothed_sign, wheel_speeds};

/// Number of unknowns in θ.
pub(crate) const UNKNOWNS: usize = 6;

/// θ or its estimate: [τd1, τd2, cR, bR, cL, bL].
pub(crate) type Parameters = [f64; UNKNOWNS];

/// θ from the lumped estimate and the wheels' friction.
pub(crate) fn parameters(lumped: [f64; 2], wheels: &WheelFriction) -> Parameters {
    let w = wheels.to_parameters();
    [lumped[0], lumped[1], w[0], w[1], w[2], w[3]]
}

/// The lumped part and the wheels' part of θ.
pub(crate) fn split(p: &Parameters) -> ([f64; 2], WheelFriction) {
    ([p[0], p[1]], WheelFriction::from_parameters([p[2], p[3], p[4], p[5]]))
}

/// The rows M1, M2 of the regressor at `state`.
pub(crate) fn regressor(
    vehicle: &Vehicle,
    state: &State,
    cos_theta: f64,
    smoothing: f64,
) -> [Parameters; 2] {
    let [wr, wl] = wheel_speeds(vehicle, state);
    let (sr, sl) = (smoothed_sign(wr, smoothing), smoothed_sign(wl, smoothing));
    let r = vehicle.wheel_radius_m;
    [[-r * cos_theta, 0.0, sr, wr, sl, wl], [0.0, -r / vehicle.half_wheelbase_m, sr, wr, -sl, -wl]]
}

/// W = diag(1, m R²/J): the weight that makes Γ B a gradient (`docs/control.md`).
pub(crate) fn yaw_weight(vehicle: &Vehicle) -> f64 {
    vehicle.mass_kg * vehicle.half_wheelbase_m * vehicle.half_wheelbase_m / vehicle.inertia_kg_m2
}

/// Γ = diag(γd1, γd2, γc, γb, γc, γb).
pub(crate) fn adaptation(g: &FrictionGains) -> Parameters {
    let (c, b) = (g.gamma_coulomb, g.gamma_viscous);
    [g.gamma_lumped[0], g.gamma_lumped[1], c, b, c, b]
}

fn dot(a: &Parameters, b: &Parameters) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// (τ1, τ2) for the estimate `estimate` of θ: eq. (31)'s torques with M θ̂ for the φ τ̂ terms.
pub(crate) fn evaluate(t: &Terms, vehicle: &Vehicle, estimate: &Parameters) -> [f64; 2] {
    let m = regressor(vehicle, t.state, t.cos_theta, t.gains.friction.sign_smoothing_radps);
    let base = t.certainty_equivalent_torques([0.0, 0.0]);
    [base[0] + dot(&m[0], estimate), base[1] + dot(&m[1], estimate)]
}

/// What the sampled controller measured over one interval of T = `dt` s.
#[derive(Clone, Copy)]
pub(crate) struct Interval {
    /// The regressor rows over it.
    pub(crate) regressor: [Parameters; 2],
    /// The resistive torque over it: the applied torque less the measured acceleration's.
    pub(crate) measured: [f64; 2],
    /// The velocity errors (ve, ωe) at its start, or None when the law's torque did not act
    /// (the cross term stops, as the paper's do when saturated).
    pub(crate) errors: Option<[f64; 2]>,
    /// T, s.
    pub(crate) dt: f64,
}

/// The estimate of θ after `interval`, for `law` (E).
///
/// Backward Euler of ξ̇ = −Γ Mᵀ W M ξ: ξ⁺ = (I + T Γ Mᵀ W M)⁻¹ ξ, a contraction in the
/// Γ⁻¹ norm at every T, computed as θ̂⁺ = θ̂ + T Γ Mᵀ (I + T W M Γ Mᵀ)⁻¹ W (y − M θ̂) (a 2 × 2
/// solve), plus the cross term over T. Coulomb and viscous estimates are projected onto ≥ 0.
pub(crate) fn learn(law: &ControlLaw, interval: &Interval, estimate: &Parameters) -> Parameters {
    let (g, d) = (&law.gains().friction, law.dynamics());
    let Interval { regressor: m, measured, errors, dt } = *interval;
    let weight = yaw_weight(law.vehicle());
    let gamma = adaptation(g);
    let scaled: [Parameters; 2] =
        core::array::from_fn(|i| core::array::from_fn(|k| gamma[k] * m[i][k]));
    let w = [1.0, weight];
    let s = |i: usize, j: usize| f64::from(u8::from(i == j)) + dt * w[i] * dot(&m[i], &scaled[j]);
    let (s00, s01, s10, s11) = (s(0, 0), s(0, 1), s(1, 0), s(1, 1));
    let det = s00 * s11 - s01 * s10;
    let e =
        [w[0] * (measured[0] - dot(&m[0], estimate)), w[1] * (measured[1] - dot(&m[1], estimate))];
    let z = [(s11 * e[0] - s01 * e[1]) / det, (s00 * e[1] - s10 * e[0]) / det];
    let cross = errors.map_or([0.0; 2], |[ve, we]| [g.mu * d.a * ve, g.mu * d.b * we]);
    core::array::from_fn(|k| {
        let next = estimate[k]
            + dt * (scaled[0][k] * (z[0] + cross[0]) + scaled[1][k] * (z[1] + cross[1]));
        if k >= 2 { next.max(0.0) } else { next }
    })
}

#[cfg(test)]
mod tests {
    //! The continuous law of `docs/control.md` (tuning functions B and θ̂̇n) checked along the
    //! plant with wheel friction written from the physics ([`WheelFriction::generalised`]),
    //! and the sampled update checked against it.
    use super::*;
    use crate::adaptive::{ControlLaw, Gains, Law};
    use crate::kinematic::Kinematic;
    use crate::reference::{Inputs, Pose, Sample};
    use libm::{cos, exp, fabs, log, sin, sincos};

    /// ∫₀^ω s = ε ln cosh(ω/ε), computed without overflow.
    fn smoothed_abs(omega: f64, eps: f64) -> f64 {
        let x = fabs(omega) / eps;
        eps * (x + log(0.5 * (1.0 + exp(-2.0 * x))))
    }

    /// Γ B(ζ), the part of θ̂ that follows the state.
    fn tuning_terms(law: &ControlLaw, state: &State) -> Parameters {
        let (v, g) = (law.vehicle(), &law.gains().friction);
        let [wr, wl] = wheel_speeds(v, state);
        let eps = g.sign_smoothing_radps;
        let b = [
            state.v * cos(state.theta),
            state.omega,
            -smoothed_abs(wr, eps),
            -0.5 * wr * wr,
            -smoothed_abs(wl, eps),
            -0.5 * wl * wl,
        ];
        let gamma = adaptation(g);
        core::array::from_fn(|i| gamma[i] * v.wheel_radius_m * law.dynamics().inv_a * b[i])
    }

    /// θ̂̇n = Γ [M1ᵀ(τ1 − M1 θ̂) + w M2ᵀ(τ2 − M2 θ̂) − ∂B/∂θ ω + μ (a ve M1ᵀ + b ωe M2ᵀ)] for
    /// `tau` applied.
    fn estimator_rate(
        law: &ControlLaw,
        state: &State,
        errors: [f64; 2],
        estimate: &Parameters,
        tau: [f64; 2],
    ) -> Parameters {
        let (v, d, g) = (law.vehicle(), law.dynamics(), &law.gains().friction);
        let m = regressor(v, state, cos(state.theta), g.sign_smoothing_radps);
        let gamma = adaptation(g);
        let w = yaw_weight(v);
        let residual = [tau[0] - dot(&m[0], estimate), tau[1] - dot(&m[1], estimate)];
        // −∂B/∂θ ω: only B1 = (r/a) v cos θ depends on θ.
        let heading = v.wheel_radius_m * d.inv_a * state.v * sin(state.theta) * state.omega;
        core::array::from_fn(|i| {
            let observed = m[0][i] * residual[0] + w * m[1][i] * residual[1];
            let cross = d.a * errors[0] * m[0][i] + d.b * errors[1] * m[1][i];
            let heading = if i == 0 { heading } else { 0.0 };
            gamma[i] * (observed + heading + g.mu * cross)
        })
    }

    /// ζ̇ of eq. (1) with the true lumped uncertainty and wheel friction of `truth`.
    fn plant_rate(law: &ControlLaw, s: &State, tau: [f64; 2], truth: &Parameters) -> [f64; 5] {
        let (v, d) = (law.vehicle(), law.dynamics());
        let (lumped, wheels) = split(truth);
        let friction = wheels.generalised(v, s, law.gains().friction.sign_smoothing_radps);
        let (st, ct) = sincos(s.theta);
        [
            s.v * ct,
            s.v * st,
            s.omega,
            d.a * (tau[0] - friction[0]) + d.phi1(ct) * lumped[0],
            d.b * (tau[1] - friction[1]) + d.phi2() * lumped[1],
        ]
    }

    /// A small deterministic generator of test cases.
    struct Cases(u64);
    impl Cases {
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            lo + (hi - lo) * (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
        fn law(&mut self) -> ControlLaw {
            let vehicle = Vehicle {
                mass_kg: self.uniform(2.0, 60.0),
                inertia_kg_m2: self.uniform(0.05, 10.0),
                wheel_radius_m: self.uniform(0.04, 0.3),
                half_wheelbase_m: self.uniform(0.1, 0.5),
            };
            let friction = FrictionGains {
                gamma_coulomb: self.uniform(0.1, 5.0),
                gamma_viscous: self.uniform(0.001, 0.1),
                gamma_lumped: [self.uniform(1.0, 50.0), self.uniform(1.0, 50.0)],
                mu: self.uniform(0.01, 3.0),
                sign_smoothing_radps: self.uniform(0.05, 2.0),
            };
            let gains = Gains {
                k1: self.uniform(0.5, 5.0),
                k4: self.uniform(2.0, 30.0),
                friction,
                ..Gains::FITTED
            };
            ControlLaw::new(vehicle, gains, Law::WheelFriction).unwrap()
        }
        fn state(&mut self) -> State {
            State {
                x: self.uniform(-3.0, 3.0),
                y: self.uniform(-3.0, 3.0),
                theta: self.uniform(-4.0, 4.0),
                v: self.uniform(-1.5, 1.5),
                omega: self.uniform(-2.0, 2.0),
            }
        }
        fn parameters(&mut self) -> Parameters {
            [
                self.uniform(-5.0, 5.0),
                self.uniform(-5.0, 5.0),
                self.uniform(0.0, 2.0),
                self.uniform(0.0, 0.3),
                self.uniform(0.0, 2.0),
                self.uniform(0.0, 0.3),
            ]
        }
        fn sample(&mut self) -> Sample {
            Sample {
                pose: Pose {
                    x: self.uniform(-3.0, 3.0),
                    y: self.uniform(-3.0, 3.0),
                    theta: self.uniform(-3.0, 3.0),
                },
                inputs: Inputs {
                    v: self.uniform(-1.0, 1.0),
                    omega: self.uniform(-1.0, 1.0),
                    dv: 0.0,
                    domega: 0.0,
                },
            }
        }
    }

    fn moved(s: &State, rate: &[f64; 5], h: f64) -> State {
        let a = s.to_array();
        State::from_array(core::array::from_fn(|i| a[i] + h * rate[i]))
    }

    #[test]
    fn the_regressor_is_the_physical_friction_with_the_lumped_term() {
        let mut cases = Cases(0x5eed);
        for _ in 0..200 {
            let (law, s, truth) = (cases.law(), cases.state(), cases.parameters());
            let eps = law.gains().friction.sign_smoothing_radps;
            let m = regressor(law.vehicle(), &s, cos(s.theta), eps);
            let tau = [cases.uniform(-5.0, 5.0), cases.uniform(-5.0, 5.0)];
            let rate = plant_rate(&law, &s, tau, &truth);
            let d = law.dynamics();
            // v̇ = a (τ1 − M1 θ), ω̇ = b (τ2 − M2 θ).
            assert!(
                (rate[3] - d.a * (tau[0] - dot(&m[0], &truth))).abs()
                    < 1e-9 * (1.0 + rate[3].abs())
            );
            assert!(
                (rate[4] - d.b * (tau[1] - dot(&m[1], &truth))).abs()
                    < 1e-9 * (1.0 + rate[4].abs())
            );
        }
    }

    #[test]
    fn the_off_manifold_error_obeys_its_vector_eq_20_along_the_plant() {
        // d/dt (θ̂n + Γ B(ζ)) with B differenced along ζ̇, for any applied torque.
        let mut cases = Cases(0xf1c7);
        for _ in 0..200 {
            let (law, s, truth, est_n) =
                (cases.law(), cases.state(), cases.parameters(), cases.parameters());
            let tau = [cases.uniform(-5.0, 5.0), cases.uniform(-5.0, 5.0)];
            let errors = [cases.uniform(-1.0, 1.0), cases.uniform(-1.0, 1.0)];
            let beta = tuning_terms(&law, &s);
            let estimate: Parameters = core::array::from_fn(|i| est_n[i] + beta[i]);
            let rate = plant_rate(&law, &s, tau, &truth);
            let h = 1e-6;
            let (ahead, behind) = (
                tuning_terms(&law, &moved(&s, &rate, h)),
                tuning_terms(&law, &moved(&s, &rate, -h)),
            );
            let n_rate = estimator_rate(&law, &s, errors, &estimate, tau);
            let (v, d, g) = (law.vehicle(), law.dynamics(), &law.gains().friction);
            let m = regressor(v, &s, cos(s.theta), g.sign_smoothing_radps);
            let gamma = adaptation(g);
            let xi: Parameters = core::array::from_fn(|i| estimate[i] - truth[i]);
            let w = yaw_weight(v);
            let (mxi1, mxi2) = (dot(&m[0], &xi), dot(&m[1], &xi));
            for i in 0..UNKNOWNS {
                let numeric = n_rate[i] + (ahead[i] - behind[i]) / (2.0 * h);
                let cross = d.a * errors[0] * m[0][i] + d.b * errors[1] * m[1][i];
                let expected = gamma[i] * (-(m[0][i] * mxi1 + w * m[1][i] * mxi2) + g.mu * cross);
                let scale = 1.0 + expected.abs() + n_rate[i].abs();
                assert!((numeric - expected).abs() < 1e-5 * scale, "θ{i}: {numeric} vs {expected}");
            }
        }
    }

    /// V = Vk + ½ve² + ½ωe² + ξᵀ Γ⁻¹ ξ / (2μ) at the closed-loop state.
    fn lyapunov(
        law: &ControlLaw,
        s: &State,
        r: &Sample,
        est_n: &Parameters,
        truth: &Parameters,
    ) -> f64 {
        let beta = tuning_terms(law, s);
        let gamma = adaptation(&law.gains().friction);
        let o = law.evaluate(s, r, [0.0, 0.0]);
        let k: &Kinematic = &o.kinematic;
        let xi_part: f64 =
            (0..UNKNOWNS).map(|i| (est_n[i] + beta[i] - truth[i]).powi(2) / gamma[i]).sum();
        0.5 * (k.xe * k.xe + k.ye * k.ye)
            + (1.0 - k.cos_theta_e) / law.gains().k3
            + 0.5 * (o.ve * o.ve + o.omega_e * o.omega_e)
            + xi_part / (2.0 * law.gains().friction.mu)
    }

    #[test]
    fn v_decreases_as_its_closed_form_says_along_the_closed_loop() {
        // V̇ = −k1 xe² − (k2/k3) sin²θe − k4 ve² − k5 ωe² − |W^½ M ξ|²/μ, differenced along the
        // closed loop: plant, reference pose and θ̂n together.
        let mut cases = Cases(0x1a2b);
        for _ in 0..200 {
            let (law, s, truth, est_n, r) = (
                cases.law(),
                cases.state(),
                cases.parameters(),
                cases.parameters(),
                cases.sample(),
            );
            let beta = tuning_terms(&law, &s);
            let estimate: Parameters = core::array::from_fn(|i| est_n[i] + beta[i]);
            let (lumped, wheels) = split(&estimate);
            let (_, limits) = (0, crate::demand::DemandLimits::NONE);
            let o = law.evaluate_within(&s, &r, lumped, &wheels, &limits);
            let rate = plant_rate(&law, &s, o.tau, &truth);
            let n_rate = estimator_rate(&law, &s, [o.ve, o.omega_e], &estimate, o.tau);
            let (sr, cr) = sincos(r.pose.theta);
            let pose_rate = [r.inputs.v * cr, r.inputs.v * sr, r.inputs.omega];
            let at = |h: f64| {
                let r = Sample {
                    pose: Pose {
                        x: r.pose.x + h * pose_rate[0],
                        y: r.pose.y + h * pose_rate[1],
                        theta: r.pose.theta + h * pose_rate[2],
                    },
                    ..r
                };
                let n: Parameters = core::array::from_fn(|i| est_n[i] + h * n_rate[i]);
                lyapunov(&law, &moved(&s, &rate, h), &r, &n, &truth)
            };
            let h = 1e-6;
            let numeric = (at(h) - at(-h)) / (2.0 * h);
            let (g, k) = (law.gains(), &o.kinematic);
            let m = regressor(law.vehicle(), &s, cos(s.theta), g.friction.sign_smoothing_radps);
            let xi: Parameters = core::array::from_fn(|i| estimate[i] - truth[i]);
            let (mxi1, mxi2) = (dot(&m[0], &xi), dot(&m[1], &xi));
            let closed = -g.k1 * k.xe * k.xe
                - g.k2 / g.k3 * k.sin_theta_e * k.sin_theta_e
                - g.k4 * o.ve * o.ve
                - g.k5 * o.omega_e * o.omega_e
                - (mxi1 * mxi1 + yaw_weight(law.vehicle()) * mxi2 * mxi2) / g.friction.mu;
            let scale = 1.0 + closed.abs();
            assert!((numeric - closed).abs() < 1e-4 * scale, "V̇ {numeric} vs closed form {closed}");
        }
    }

    #[test]
    fn the_sampled_update_is_the_continuous_law_for_short_periods_and_contracts_for_long_ones() {
        let mut cases = Cases(0xbeef);
        for _ in 0..200 {
            let (law, s, truth, estimate) =
                (cases.law(), cases.state(), cases.parameters(), cases.parameters());
            let (v, d, g) = (law.vehicle(), law.dynamics(), &law.gains().friction);
            let m = regressor(v, &s, cos(s.theta), g.sign_smoothing_radps);
            // The resistive torque as the interval measures it.
            let measured = [dot(&m[0], &truth), dot(&m[1], &truth)];
            let errors = [cases.uniform(-1.0, 1.0), cases.uniform(-1.0, 1.0)];
            let gamma = adaptation(g);
            let w = yaw_weight(v);
            let xi: Parameters = core::array::from_fn(|i| estimate[i] - truth[i]);
            let norm = |x: &Parameters| (0..UNKNOWNS).map(|i| x[i] * x[i] / gamma[i]).sum::<f64>();
            // Short: (θ̂⁺ − θ̂)/T → −Γ Mᵀ W M ξ + μ Γ (a ve M1ᵀ + b ωe M2ᵀ).
            let dt = 1e-10;
            let next = learn(
                &law,
                &Interval { regressor: m, measured, errors: Some(errors), dt },
                &estimate,
            );
            let (mxi1, mxi2) = (dot(&m[0], &xi), dot(&m[1], &xi));
            for i in 0..UNKNOWNS {
                let cross = d.a * errors[0] * m[0][i] + d.b * errors[1] * m[1][i];
                let expected = gamma[i] * (-(m[0][i] * mxi1 + w * m[1][i] * mxi2) + g.mu * cross);
                let got = (next[i] - estimate[i]) / dt;
                if next[i] > 0.0 || i < 2 {
                    assert!(
                        (got - expected).abs() < 1e-4 * (1.0 + expected.abs()),
                        "θ{i}: {got} vs {expected}"
                    );
                }
            }
            // Long: without the cross term the error never grows in the Γ⁻¹ norm.
            for dt in [1e-3, 0.01, 0.1, 10.0] {
                let next =
                    learn(&law, &Interval { regressor: m, measured, errors: None, dt }, &estimate);
                let after: Parameters = core::array::from_fn(|i| next[i] - truth[i]);
                assert!(
                    norm(&after) <= norm(&xi) * (1.0 + 1e-12),
                    "{dt}: {} > {}",
                    norm(&after),
                    norm(&xi)
                );
                assert!(next[2..].iter().all(|p| *p >= 0.0), "friction stays ≥ 0: {next:?}");
            }
        }
    }

    #[test]
    fn the_smoothed_abs_is_the_integral_of_the_smoothed_sign() {
        for eps in [0.05, 0.5, 2.0] {
            for w in [-300.0, -3.0, -0.1, 0.0, 0.2, 4.0, 1e4] {
                let h = 1e-5 * (1.0 + fabs(w));
                let slope = (smoothed_abs(w + h, eps) - smoothed_abs(w - h, eps)) / (2.0 * h);
                assert!((slope - smoothed_sign(w, eps)).abs() < 1e-6, "{eps} {w}: {slope}");
            }
            assert_eq!(smoothed_abs(0.0, eps), 0.0);
        }
    }
}
