//! The kinematic loop, eqs. (4)–(6): tracking errors in the body frame, the virtual control
//! (vd, ωd), and its time derivative (v̇d, ω̇d) computed analytically along the true dynamics
//! through the error dynamics of eq. (10), so the dynamic loop needs no numerical
//! differentiation.

use crate::plant::State;
use crate::reference::Sample;
use libm::sincos as sin_cos;

/// Gains of the virtual control, eq. (6), all > 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicGains {
    /// k1, gain on xe, 1/s.
    pub k1: f64,
    /// k2, gain on sin θe, 1/s.
    pub k2: f64,
    /// k3, gain on ye·vr, 1/m².
    pub k3: f64,
}

/// Every term of one evaluation of the kinematic loop.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Kinematic {
    /// xe, along-track error in the body frame, m (eq. 4).
    pub xe: f64,
    /// ye, cross-track error in the body frame, m (eq. 4).
    pub ye: f64,
    /// θe = θr − θ, rad (eq. 4).
    pub theta_e: f64,
    /// sin θe.
    pub sin_theta_e: f64,
    /// cos θe.
    pub cos_theta_e: f64,
    /// Desired speed vd, m/s (eq. 6).
    pub vd: f64,
    /// Desired yaw rate ωd, rad/s (eq. 6).
    pub omega_d: f64,
    /// v̇d along the true dynamics, m/s².
    pub dvd: f64,
    /// ω̇d along the true dynamics, rad/s².
    pub domega_d: f64,
}

impl KinematicGains {
    /// Evaluates eqs. (4), (6) and (10) for the measured `state` against the reference `r`.
    pub fn evaluate(&self, state: &State, r: &Sample) -> Kinematic {
        self.evaluate_with_trig(state, sin_cos(state.theta), r, sin_cos(r.pose.theta))
    }

    /// [`KinematicGains::evaluate`] given (sin θ, cos θ) and (sin θr, cos θr).
    #[inline]
    pub(crate) fn evaluate_with_trig(
        &self,
        state: &State,
        (sin_t, cos_t): (f64, f64),
        r: &Sample,
        (sin_r, cos_r): (f64, f64),
    ) -> Kinematic {
        let (dx, dy) = (r.pose.x - state.x, r.pose.y - state.y);
        let xe = cos_t * dx + sin_t * dy;
        let ye = -sin_t * dx + cos_t * dy;
        let theta_e = r.pose.theta - state.theta;
        // sin and cos of θr − θ from those of θr and θ: no further trigonometric call.
        let sin_te = sin_r * cos_t - cos_r * sin_t;
        let cos_te = cos_r * cos_t + sin_r * sin_t;

        let u = &r.inputs;
        let vd = self.k1 * xe + u.v * cos_te;
        let omega_d = u.omega + self.k3 * ye * u.v + self.k2 * sin_te;

        // Error dynamics, eq. (10).
        let dxe = state.omega * ye - state.v + u.v * cos_te;
        let dye = -state.omega * xe + u.v * sin_te;
        let dtheta_e = u.omega - state.omega;

        let dvd = self.k1 * dxe + u.dv * cos_te - u.v * sin_te * dtheta_e;
        let domega_d = u.domega + self.k3 * (dye * u.v + ye * u.dv) + self.k2 * cos_te * dtheta_e;
        Kinematic {
            xe,
            ye,
            theta_e,
            sin_theta_e: sin_te,
            cos_theta_e: cos_te,
            vd,
            omega_d,
            dvd,
            domega_d,
        }
    }
}
