//! Vehicle parameters of the plant, eq. (1), and the split of the generalised inputs
//! (τ1, τ2) into wheel torques: τ1 = τR + τL, τ2 = τR − τL.

/// A parameter outside its allowed range, named with its value and the range.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{name} = {value} is out of range: must be {allowed}")]
pub struct ParamError {
    /// Name of the offending parameter, as the configuration spells it.
    pub name: &'static str,
    /// The rejected value.
    pub value: f64,
    /// The allowed range, in words.
    pub allowed: &'static str,
}

/// Checks that `value` is finite and strictly positive.
pub fn require_positive(name: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ParamError { name, value, allowed: "finite and > 0" })
    }
}

/// Checks that `value` is finite.
pub fn require_finite(name: &'static str, value: f64) -> Result<(), ParamError> {
    if value.is_finite() { Ok(()) } else { Err(ParamError { name, value, allowed: "finite" }) }
}

/// Physical parameters of a differential-drive vehicle (Table 1).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Vehicle {
    /// Mass m, kg.
    pub mass_kg: f64,
    /// Moment of inertia J about the vertical axis, kg·m².
    pub inertia_kg_m2: f64,
    /// Driving-wheel radius r, m.
    pub wheel_radius_m: f64,
    /// Half the wheelbase R (the distance from the centre to each wheel), m.
    pub half_wheelbase_m: f64,
}

/// Torques on the right and left wheels, N·m.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelTorques {
    /// Right wheel τR, N·m.
    pub right: f64,
    /// Left wheel τL, N·m.
    pub left: f64,
}

impl Vehicle {
    /// Table 1 of the paper: m = 15 kg, J = 15 kg·m², r = 0.127 m, 2R = 0.5 m.
    pub const PAPER: Vehicle = Vehicle {
        mass_kg: 15.0,
        inertia_kg_m2: 15.0,
        wheel_radius_m: 0.127,
        half_wheelbase_m: 0.25,
    };

    /// A rover of real proportions, the one the shipped configs are set up for: the paper's
    /// mass, wheels and track with J = 0.6 kg·m² (0.64·m·R²; the paper's J is 16·m·R²).
    pub const ROVER: Vehicle = Vehicle { inertia_kg_m2: 0.6, ..Vehicle::PAPER };

    /// Checks every parameter is finite and positive.
    pub fn validate(&self) -> Result<(), ParamError> {
        require_positive("mass_kg", self.mass_kg)?;
        require_positive("inertia_kg_m2", self.inertia_kg_m2)?;
        require_positive("wheel_radius_m", self.wheel_radius_m)?;
        require_positive("half_wheelbase_m", self.half_wheelbase_m)
    }

    /// The coefficients of eq. (1), computed once (they sit on the control tick's hot path).
    pub fn dynamics(&self) -> Dynamics {
        let a = 1.0 / (self.wheel_radius_m * self.mass_kg);
        let b = self.half_wheelbase_m / (self.wheel_radius_m * self.inertia_kg_m2);
        Dynamics {
            a,
            b,
            inv_a: 1.0 / a,
            inv_b: 1.0 / b,
            inv_mass: 1.0 / self.mass_kg,
            inv_inertia: 1.0 / self.inertia_kg_m2,
        }
    }

    /// Splits generalised inputs (τ1, τ2) into wheel torques: τR = (τ1 + τ2)/2, τL = (τ1 − τ2)/2.
    pub fn wheel_torques(tau: [f64; 2]) -> WheelTorques {
        WheelTorques { right: 0.5 * (tau[0] + tau[1]), left: 0.5 * (tau[0] - tau[1]) }
    }

    /// Inverse of [`Vehicle::wheel_torques`]: τ1 = τR + τL, τ2 = τR − τL.
    pub fn generalised_inputs(wheels: WheelTorques) -> [f64; 2] {
        [wheels.right + wheels.left, wheels.right - wheels.left]
    }
}

/// The coefficients of eq. (1) derived from a [`Vehicle`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dynamics {
    /// a = 1/(r m), input gain of the linear velocity, 1/(kg·m).
    pub a: f64,
    /// b = R/(r J), input gain of the angular velocity, 1/(kg·m²).
    pub b: f64,
    /// 1/a = r m, kg·m.
    pub inv_a: f64,
    /// 1/b = r J / R, kg·m².
    pub inv_b: f64,
    /// 1/m, 1/kg.
    pub inv_mass: f64,
    /// 1/J = φ2, 1/(kg·m²).
    pub inv_inertia: f64,
}

impl Dynamics {
    /// φ1 = cos θ / m, regressor of τd1, 1/kg.
    pub fn phi1(&self, cos_theta: f64) -> f64 {
        cos_theta * self.inv_mass
    }

    /// φ2 = 1/J, regressor of τd2, 1/(kg·m²).
    pub fn phi2(&self) -> f64 {
        self.inv_inertia
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::string::ToString;

    #[test]
    fn wheel_torques_split_and_recombine() {
        let w = Vehicle::wheel_torques([3.0, 1.0]);
        assert_eq!(w, WheelTorques { right: 2.0, left: 1.0 });
        assert_eq!(Vehicle::generalised_inputs(w), [3.0, 1.0]);
    }

    #[test]
    fn dynamics_follow_from_the_wheel_forces() {
        // m v̇ = (τR + τL)/r and J ω̇ = R (τR − τL)/r, so v̇ = a τ1 and ω̇ = b τ2.
        let v = Vehicle::PAPER;
        let d = v.dynamics();
        let (right, left) = (2.0, 0.5);
        let tau = Vehicle::generalised_inputs(WheelTorques { right, left });
        let dv = (right + left) / v.wheel_radius_m / v.mass_kg;
        let dw = v.half_wheelbase_m * (right - left) / v.wheel_radius_m / v.inertia_kg_m2;
        assert!((d.a * tau[0] - dv).abs() < 1e-12);
        assert!((d.b * tau[1] - dw).abs() < 1e-12);
        assert!((d.inv_a * d.a - 1.0).abs() < 1e-15 && (d.inv_b * d.b - 1.0).abs() < 1e-15);
    }

    #[test]
    fn validation_names_the_bad_field() {
        let bad = Vehicle { wheel_radius_m: f64::NAN, ..Vehicle::PAPER };
        let err = bad.validate().unwrap_err();
        assert_eq!(err.name, "wheel_radius_m");
        assert!(err.to_string().contains("finite and > 0"), "{err}");
        assert!(Vehicle { mass_kg: 0.0, ..Vehicle::PAPER }.validate().is_err());
        assert!(Vehicle::PAPER.validate().is_ok());
    }
}
