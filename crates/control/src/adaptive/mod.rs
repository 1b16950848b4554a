//! The adaptive dynamic loop: four laws behind one interface, each turning the kinematic
//! loop's (vd, ωd, v̇d, ω̇d) into generalised torques (τ1, τ2) while it estimates the lumped
//! uncertainty (τd1, τd2) of eq. (1).
//!
//! - [`Law::Lyapunov`]: traditional Lyapunov adaptive control, eq. (13).
//! - [`Law::Ii`]: Immersion and Invariance, eqs. (15)–(19), (28).
//! - [`Law::ImprovedIi`]: improved I&I of Theorem 4, eq. (31) — the default.
//! - [`Law::Sontag`]: Sontag's universal formula with law-A estimates (our instantiation).
//! - [`Law::WheelFriction`]: beyond the paper, I&I estimates of each wheel's Coulomb and
//!   viscous friction with the lumped uncertainty kept (law E, `docs/control.md`).
//!
//! A [`ControlLaw`] is pure: it evaluates the torques and the rate of its two adaptive states
//! for given states. The closed-loop simulator integrates those rates together with the
//! plant (see [`crate::closed_loop`]); a real vehicle's controller updates them once per
//! state sample from the measured increments instead (see [`crate::sampled`]). Law E
//! learns only that way: its continuous form is derived in `docs/control.md` and checked by
//! its module's tests.

mod immersion_invariance;
mod sontag;
mod traditional;
mod wheel_friction;

pub(crate) use wheel_friction::{
    Interval, learn as learn_wheel_friction, parameters, regressor, split, yaw_weight,
};

use crate::demand::DemandLimits;
use crate::kinematic::{Kinematic, KinematicGains};
use crate::plant::State;
use crate::reference::Sample;
use crate::vehicle::{Dynamics, ParamError, Vehicle, require_positive};
use crate::wheel_friction::WheelFriction;
use libm::sincos as sin_cos;

/// Which dynamic loop to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "kebab-case"))]
pub enum Law {
    /// (A) Traditional Lyapunov adaptive, eq. (13).
    Lyapunov,
    /// (B) Immersion and Invariance, eq. (28).
    Ii,
    /// (C) Improved I&I, eq. (31).
    #[default]
    ImprovedIi,
    /// (D) Sontag's universal formula with law-A estimates.
    Sontag,
    /// (E) I&I estimates of each wheel's Coulomb and viscous friction (beyond the paper).
    WheelFriction,
}

impl Law {
    /// The paper's four laws, in the order it discusses them.
    pub const ALL: [Law; 4] = [Law::Lyapunov, Law::Sontag, Law::Ii, Law::ImprovedIi];

    /// Every law: the paper's four and law E.
    pub const EVERY: [Law; 5] =
        [Law::Lyapunov, Law::Sontag, Law::Ii, Law::ImprovedIi, Law::WheelFriction];

    /// The name used on the command line and in configs.
    pub fn name(self) -> &'static str {
        match self {
            Law::Lyapunov => "lyapunov",
            Law::Ii => "ii",
            Law::ImprovedIi => "improved-ii",
            Law::Sontag => "sontag",
            Law::WheelFriction => "wheel-friction",
        }
    }
}

/// Controller gains (Table 2 and the baselines' adaptation gains).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Gains {
    /// k1, eq. (6), 1/s.
    pub k1: f64,
    /// k2, eq. (6), 1/s.
    pub k2: f64,
    /// k3, eq. (6), 1/m².
    pub k3: f64,
    /// k4, velocity-error gain of τ1, 1/s.
    pub k4: f64,
    /// k5, yaw-rate-error gain of τ2, 1/s.
    pub k5: f64,
    /// ρ1, I&I tuning-function gain of α1, eq. (15).
    pub rho1: f64,
    /// ρ2, I&I tuning-function gain of α2, eq. (15).
    pub rho2: f64,
    /// σ1, I&I adaptation gain, eq. (15).
    pub sigma1: f64,
    /// σ2, I&I adaptation gain, eq. (15).
    pub sigma2: f64,
    /// γ1, adaptation gain of laws A and D (not given by the paper).
    pub gamma1: f64,
    /// γ2, adaptation gain of laws A and D (not given by the paper).
    pub gamma2: f64,
    /// μ1, weight of the improved law's −ve φ1 term, eq. (31) (1 in the paper): with
    /// VD = … + ξ1²/(2μ1), eq. (33) holds for any μ1 > 0. The paper's μ = 1 couples ve and
    /// ξ1 at 1/m rad/s, too fast to sample for a light vehicle; [`crate::Tuning`] lowers it.
    #[cfg_attr(feature = "serde", serde(default = "one"))]
    pub mu1: f64,
    /// μ2, weight of the improved law's −ωe φ2 term, eq. (31) (1 in the paper; couples ωe
    /// and ξ2 at 1/J rad/s).
    #[cfg_attr(feature = "serde", serde(default = "one"))]
    pub mu2: f64,
    /// Reproduce the paper's printed "+ xe" inside τ2 (eqs. 13, 28, 31), which breaks the
    /// Lyapunov identities (14), (29), (33). Off by default; not used by law D.
    #[cfg_attr(feature = "serde", serde(default))]
    pub paper_literal: bool,
    /// The gains of law E's estimator.
    #[cfg_attr(feature = "serde", serde(default))]
    pub friction: FrictionGains,
}

/// The gains of law E: Γ = diag(γd1, γd2, γc, γb, γc, γb) over [τd1, τd2, cR, bR, cL, bL],
/// the cross-term weight μ and the Coulomb sign's smoothing ε.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields, default))]
pub struct FrictionGains {
    /// γc of the Coulomb estimates, 1/s.
    pub gamma_coulomb: f64,
    /// γb of the viscous estimates, 1/s per (rad/s)².
    pub gamma_viscous: f64,
    /// (γd1, γd2) of the lumped estimates, 1/(s·m²).
    pub gamma_lumped: [f64; 2],
    /// μ, weight of the cross term that couples estimate and velocity errors, kg²·m².
    pub mu: f64,
    /// ε of s(ω) = tanh(ω/ε), rad/s of wheel speed.
    pub sign_smoothing_radps: f64,
}

impl FrictionGains {
    /// For Table 1's vehicle at 1 m/s with a 0.5 s estimator (what [`crate::Tuning`] gives).
    pub const DEFAULT: FrictionGains = FrictionGains {
        gamma_coulomb: 1.0,
        gamma_viscous: 0.016,
        gamma_lumped: [12.4, 3.1],
        mu: 0.82,
        sign_smoothing_radps: 0.5,
    };

    /// Checks every gain is finite and positive.
    pub fn validate(&self) -> Result<(), ParamError> {
        require_positive("friction.gamma_coulomb", self.gamma_coulomb)?;
        require_positive("friction.gamma_viscous", self.gamma_viscous)?;
        require_positive("friction.gamma_lumped[0]", self.gamma_lumped[0])?;
        require_positive("friction.gamma_lumped[1]", self.gamma_lumped[1])?;
        require_positive("friction.mu", self.mu)?;
        require_positive("friction.sign_smoothing_radps", self.sign_smoothing_radps)
    }
}

impl Default for FrictionGains {
    fn default() -> Self {
        FrictionGains::DEFAULT
    }
}

impl Gains {
    /// Table 2 as printed (k1 = k2 = k3 = 1), with our baseline choice γ1 = γ2 = 10.
    pub const PAPER_TABLE2: Gains = Gains {
        k1: 1.0,
        k2: 1.0,
        k3: 1.0,
        k4: 30.0,
        k5: 30.0,
        rho1: 15.0,
        rho2: 15.0,
        sigma1: 10.0,
        sigma2: 10.0,
        gamma1: 10.0,
        gamma2: 10.0,
        mu1: 1.0,
        mu2: 1.0,
        paper_literal: false,
        friction: FrictionGains::DEFAULT,
    };

    /// Table 2 with k1 = k2 = k3 = 10, the gains that reproduce Table 4 (`docs/reproduction.md`).
    pub const FITTED: Gains = Gains { k1: 10.0, k2: 10.0, k3: 10.0, ..Gains::PAPER_TABLE2 };

    /// Checks every gain is finite and positive.
    pub fn validate(&self) -> Result<(), ParamError> {
        let all = [
            ("k1", self.k1),
            ("k2", self.k2),
            ("k3", self.k3),
            ("k4", self.k4),
            ("k5", self.k5),
            ("rho1", self.rho1),
            ("rho2", self.rho2),
            ("sigma1", self.sigma1),
            ("sigma2", self.sigma2),
            ("gamma1", self.gamma1),
            ("gamma2", self.gamma2),
            ("mu1", self.mu1),
            ("mu2", self.mu2),
        ];
        all.into_iter().try_for_each(|(name, value)| require_positive(name, value))?;
        self.friction.validate()
    }

    /// The gains of the kinematic loop.
    pub fn kinematic(&self) -> KinematicGains {
        KinematicGains { k1: self.k1, k2: self.k2, k3: self.k3 }
    }
}

#[cfg(feature = "serde")]
fn one() -> f64 {
    1.0
}

/// Every term of one evaluation of the dual loop, for logging, telemetry and tests.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Output {
    /// Generalised inputs (τ1, τ2), N·m: τ1 = τR + τL, τ2 = τR − τL.
    pub tau: [f64; 2],
    /// The kinematic loop's terms (errors, vd, ωd and their derivatives).
    pub kinematic: Kinematic,
    /// ve = vd − v, m/s (eq. 11).
    pub ve: f64,
    /// ωe = ωd − ω, rad/s (eq. 11).
    pub omega_e: f64,
    /// The law's current estimate of (τd1, τd2), N·m: τ̂d for A and D, τ̂est for B, C, E.
    pub estimate: [f64; 2],
    /// Law E's estimate of each wheel's friction (None for the paper's laws).
    pub wheel_friction: Option<WheelFriction>,
    /// Time derivative of the law's two adaptive states (τ̂d or τ̂n), N·m/s.
    pub adaptive_rate: [f64; 2],
}

impl Output {
    /// Estimation errors estimate − τd: the off-manifold coordinates ξ of eq. (20) for the
    /// I&I laws, −τ̃ for the baselines.
    pub fn estimation_error(&self, tau_d: [f64; 2]) -> [f64; 2] {
        [self.estimate[0] - tau_d[0], self.estimate[1] - tau_d[1]]
    }

    /// True when the torques and adaptive rates are finite.
    pub fn is_finite(&self) -> bool {
        self.tau.iter().chain(&self.adaptive_rate).all(|c| c.is_finite())
            && self.wheel_friction.is_none_or(|w| w.is_finite())
    }
}

/// What one law computes: torques, the current estimate and the adaptive-state rate.
pub(crate) struct LawOutput {
    tau: [f64; 2],
    estimate: [f64; 2],
    adaptive_rate: [f64; 2],
}

/// The quantities every law uses at one instant.
pub(crate) struct Terms<'a> {
    dynamics: &'a Dynamics,
    gains: &'a Gains,
    state: &'a State,
    sin_theta: f64,
    cos_theta: f64,
    kin: &'a Kinematic,
    ve: f64,
    omega_e: f64,
}

impl Terms<'_> {
    /// τ1, τ2 of eqs. (13), (28), (31) for the estimate `est` of (τd1, τd2).
    #[inline]
    fn certainty_equivalent_torques(&self, est: [f64; 2]) -> [f64; 2] {
        let (g, k, d) = (self.gains, self.kin, self.dynamics);
        let literal = if g.paper_literal { k.xe } else { 0.0 };
        [
            (k.dvd - d.phi1(self.cos_theta) * est[0] + k.xe + g.k4 * self.ve) * d.inv_a,
            (k.domega_d - d.phi2() * est[1] + k.sin_theta_e / g.k3 + g.k5 * self.omega_e + literal)
                * d.inv_b,
        ]
    }
}

/// A dual-loop control law: vehicle model, gains and law. Pure: no state of its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlLaw {
    vehicle: Vehicle,
    dynamics: Dynamics,
    gains: Gains,
    law: Law,
}

impl ControlLaw {
    /// A validated control law.
    pub fn new(vehicle: Vehicle, gains: Gains, law: Law) -> Result<Self, ParamError> {
        vehicle.validate()?;
        gains.validate()?;
        Ok(ControlLaw { vehicle, dynamics: vehicle.dynamics(), gains, law })
    }

    /// The same law with other gains, validated.
    pub fn with_gains(&self, gains: Gains) -> Result<Self, ParamError> {
        gains.validate()?;
        Ok(ControlLaw { gains, ..*self })
    }

    /// Nominal vehicle parameters the law is designed with.
    pub fn vehicle(&self) -> &Vehicle {
        &self.vehicle
    }

    /// The coefficients of eq. (1) of that vehicle.
    pub fn dynamics(&self) -> &Dynamics {
        &self.dynamics
    }

    /// The gains.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// Which dynamic loop.
    pub fn law(&self) -> Law {
        self.law
    }

    /// σ α(ζ) of eq. (15), the part of the I&I estimate τ̂est = τ̂n + σ α that follows the
    /// state; zero for laws A and D, whose adaptive state is the estimate itself.
    pub fn tuning_terms(&self, state: &State) -> [f64; 2] {
        match self.law {
            Law::Ii | Law::ImprovedIi => immersion_invariance::tuning_terms(
                &self.gains,
                &self.dynamics,
                state,
                libm::cos(state.theta),
            ),
            Law::Lyapunov | Law::Sontag | Law::WheelFriction => [0.0, 0.0],
        }
    }

    /// Evaluates the dual loop for the measured `state`, the reference `r` and the law's two
    /// adaptive states `adaptive` (τ̂d for A, D and E, τ̂n for B and C); law E with no
    /// friction estimated.
    pub fn evaluate(&self, state: &State, r: &Sample, adaptive: [f64; 2]) -> Output {
        self.evaluate_within(state, r, adaptive, &WheelFriction::NONE, &DemandLimits::NONE)
    }

    /// [`ControlLaw::evaluate`] with law E's estimate `wheels` of the wheels' friction and the
    /// kinematic loop's demands shaped to `limits` ([`crate::demand`]).
    pub fn evaluate_within(
        &self,
        state: &State,
        r: &Sample,
        adaptive: [f64; 2],
        wheels: &WheelFriction,
        limits: &DemandLimits,
    ) -> Output {
        let trig = (sin_cos(state.theta), sin_cos(r.pose.theta));
        self.evaluate_with_trig(state, trig.0, r, trig.1, adaptive, wheels, limits)
    }

    /// [`ControlLaw::evaluate_within`] given (sin θ, cos θ) and (sin θr, cos θr).
    #[inline]
    #[allow(clippy::too_many_arguments)] // the hot path's inputs, each named
    pub(crate) fn evaluate_with_trig(
        &self,
        state: &State,
        trig: (f64, f64),
        r: &Sample,
        trig_r: (f64, f64),
        adaptive: [f64; 2],
        wheels: &WheelFriction,
        limits: &DemandLimits,
    ) -> Output {
        let kin = limits.shape(self.gains.kinematic().evaluate_with_trig(state, trig, r, trig_r));
        let terms = Terms {
            dynamics: &self.dynamics,
            gains: &self.gains,
            state,
            sin_theta: trig.0,
            cos_theta: trig.1,
            kin: &kin,
            ve: kin.vd - state.v,
            omega_e: kin.omega_d - state.omega,
        };
        let out = match self.law {
            Law::Lyapunov => traditional::evaluate(&terms, adaptive),
            Law::Ii => immersion_invariance::evaluate(&terms, adaptive, false),
            Law::ImprovedIi => immersion_invariance::evaluate(&terms, adaptive, true),
            Law::Sontag => sontag::evaluate(&terms, adaptive),
            Law::WheelFriction => LawOutput {
                tau: wheel_friction::evaluate(&terms, &self.vehicle, &parameters(adaptive, wheels)),
                estimate: adaptive,
                adaptive_rate: [0.0, 0.0],
            },
        };
        let wheel_friction = (self.law == Law::WheelFriction).then_some(*wheels);
        Output {
            tau: out.tau,
            kinematic: kin,
            ve: terms.ve,
            omega_e: terms.omega_e,
            estimate: out.estimate,
            wheel_friction,
            adaptive_rate: out.adaptive_rate,
        }
    }
}
