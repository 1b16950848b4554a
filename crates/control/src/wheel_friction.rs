//! Friction at the wheels, beyond the paper's lumped (τd1, τd2) of eq. (1): each wheel loses
//! τf = c s(ωw) + b ωw of its motor's torque, Coulomb c with a sign smoothed over ε,
//! s(ω) = tanh(ω/ε), and viscous b, at the wheel speeds ωR = (v + Rω)/r, ωL = (v − Rω)/r.
//! On eq. (1)'s generalised inputs this is τf1 = τfR + τfL, τf2 = τfR − τfL:
//! v̇ = a (τ1 − τf1) + φ1 τd1, ω̇ = b (τ2 − τf2) + φ2 τd2 (`docs/control.md`, law E).

use libm::tanh;

use crate::plant::State;
use crate::vehicle::Vehicle;

/// The wheel speed over which the simulated plants' Coulomb friction changes sign, rad/s
/// (sharp, as real friction is; an estimator smooths its own sign more).
pub const PLANT_SIGN_SMOOTHING_RADPS: f64 = 0.01;

/// Coulomb and viscous friction of the right and left wheels, at the wheel.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct WheelFriction {
    /// Coulomb friction c of [right, left], N·m.
    pub coulomb_nm: [f64; 2],
    /// Viscous friction b of [right, left], N·m per rad/s of wheel speed.
    pub viscous_nm_s_per_rad: [f64; 2],
}

/// s(ω) = tanh(ω/ε), the sign of a wheel speed smoothed over ε rad/s.
pub fn smoothed_sign(omega: f64, smoothing_radps: f64) -> f64 {
    tanh(omega / smoothing_radps)
}

/// The speeds [ωR, ωL] of the wheels, rad/s.
pub fn wheel_speeds(vehicle: &Vehicle, state: &State) -> [f64; 2] {
    let turn = vehicle.half_wheelbase_m * state.omega;
    [(state.v + turn) / vehicle.wheel_radius_m, (state.v - turn) / vehicle.wheel_radius_m]
}

impl WheelFriction {
    /// No friction.
    pub const NONE: WheelFriction =
        WheelFriction { coulomb_nm: [0.0; 2], viscous_nm_s_per_rad: [0.0; 2] };

    /// The torque [τfR, τfL] each wheel loses at `state`, N·m.
    pub fn wheel_torques(
        &self,
        vehicle: &Vehicle,
        state: &State,
        smoothing_radps: f64,
    ) -> [f64; 2] {
        let speeds = wheel_speeds(vehicle, state);
        core::array::from_fn(|i| {
            self.coulomb_nm[i] * smoothed_sign(speeds[i], smoothing_radps)
                + self.viscous_nm_s_per_rad[i] * speeds[i]
        })
    }

    /// The generalised friction torques (τf1, τf2) = (τfR + τfL, τfR − τfL), N·m.
    pub fn generalised(&self, vehicle: &Vehicle, state: &State, smoothing_radps: f64) -> [f64; 2] {
        let [right, left] = self.wheel_torques(vehicle, state, smoothing_radps);
        [right + left, right - left]
    }

    /// As the parameter vector [cR, bR, cL, bL] the estimator of law E works on.
    pub fn to_parameters(&self) -> [f64; 4] {
        let (c, b) = (self.coulomb_nm, self.viscous_nm_s_per_rad);
        [c[0], b[0], c[1], b[1]]
    }

    /// From the parameter vector [cR, bR, cL, bL].
    pub fn from_parameters(p: [f64; 4]) -> Self {
        WheelFriction { coulomb_nm: [p[0], p[2]], viscous_nm_s_per_rad: [p[1], p[3]] }
    }

    /// True when every value is finite.
    pub fn is_finite(&self) -> bool {
        self.to_parameters().iter().all(|p| p.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wheel_loses_coulomb_and_viscous_torque_against_its_rotation() {
        let vehicle = Vehicle::ROVER;
        let friction = WheelFriction { coulomb_nm: [0.4, 0.6], viscous_nm_s_per_rad: [0.05, 0.1] };
        // Turning on the spot to the left: the right wheel forward, the left backward.
        let state = State { omega: 1.0, ..State::default() };
        let speeds = wheel_speeds(&vehicle, &state);
        assert!((speeds[0] - 0.25 / 0.127).abs() < 1e-12 && (speeds[1] + speeds[0]).abs() < 1e-12);
        let [right, left] = friction.wheel_torques(&vehicle, &state, 1e-3);
        assert!((right - (0.4 + 0.05 * speeds[0])).abs() < 1e-9, "{right}");
        assert!((left - (-0.6 + 0.1 * speeds[1])).abs() < 1e-9, "{left}");
        assert_eq!(friction.generalised(&vehicle, &state, 1e-3), [right + left, right - left]);
        assert_eq!(WheelFriction::from_parameters(friction.to_parameters()), friction);
    }
}
