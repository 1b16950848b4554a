//! Reference trajectories: the reference system of eq. (3),
//! ẋr = vr cos θr, ẏr = vr sin θr, θ̇r = ωr,
//! driven by inputs vr(t), ωr(t) with their derivatives v̇r, ω̇r, and the four references of
//! the paper's Section 5 (line, sine, circle, spiral in its four readings S1–S4).

use crate::integrate::{Ode, rk4_step};
use libm::sincos as sin_cos;

/// Reference inputs at one instant: vr (m/s), ωr (rad/s), v̇r (m/s²), ω̇r (rad/s²).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Inputs {
    /// vr, m/s.
    pub v: f64,
    /// ωr, rad/s.
    pub omega: f64,
    /// v̇r, m/s².
    pub dv: f64,
    /// ω̇r, rad/s².
    pub domega: f64,
}

/// Any source of reference inputs vr(t), ωr(t) (and their derivatives) as a function of time.
/// Every `Fn(f64) -> Inputs` is one: that is the generic "unicycle inputs" reference.
pub trait ReferenceInputs {
    /// The inputs at time `t`, s.
    fn inputs(&self, t: f64) -> Inputs;
}

impl<F: Fn(f64) -> Inputs> ReferenceInputs for F {
    fn inputs(&self, t: f64) -> Inputs {
        self(t)
    }
}

/// A reference pose (xr, yr, θr): m, m, rad (θr continuous).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Pose {
    /// xr, m.
    pub x: f64,
    /// yr, m.
    pub y: f64,
    /// θr, rad.
    pub theta: f64,
}

/// Everything the controller needs of the reference at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sample {
    /// Reference pose (xr, yr, θr).
    pub pose: Pose,
    /// Reference inputs and their derivatives.
    pub inputs: Inputs,
}

/// ṗ of eq. (3) for pose `p` under inputs `u`, given (sin θr, cos θr).
pub(crate) fn pose_rate_with_trig(u: &Inputs, (sin_t, cos_t): (f64, f64)) -> [f64; 3] {
    [u.v * cos_t, u.v * sin_t, u.omega]
}

/// The spiral's four readings of the seed text (`docs/control.md`, "The reference").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum SpiralReading {
    /// vr = 1.5 − 1.5t/(t+10), ωr = 1 + 2t/(t+10).
    S1,
    /// vr = 1.5 + 1.5t/(t+10), ωr = 1 + 2t/(t+10).
    S2,
    /// vr = 1.5 − 1.5t/(t+10), ωr = (1 + 2t)/(t+10).
    S3,
    /// vr = 1.5 + 1.5t/(t+10), ωr = (1 + 2t)/(t+10).
    S4,
}

/// The four reference trajectories of the paper's Section 5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PaperReference {
    /// (a) straight line: vr = 1, ωr = 0.
    Line,
    /// (b) sine ("trigonometric function curve"): vr = 1, ωr = sin t.
    Sine,
    /// (c) circle: vr = 1, ωr = 2.
    Circle,
    /// (d) spiral, in one of its four readings.
    Spiral(SpiralReading),
}

impl ReferenceInputs for PaperReference {
    fn inputs(&self, t: f64) -> Inputs {
        match *self {
            PaperReference::Line => Inputs { v: 1.0, ..Inputs::default() },
            PaperReference::Sine => {
                let (s, c) = sin_cos(t);
                Inputs { v: 1.0, omega: s, dv: 0.0, domega: c }
            }
            PaperReference::Circle => Inputs { v: 1.0, omega: 2.0, ..Inputs::default() },
            PaperReference::Spiral(reading) => {
                let inv = 1.0 / (t + 10.0);
                let ramp = t * inv; // t/(t+10), whose derivative is 10/(t+10)²
                let dramp = 10.0 * inv * inv;
                let (v, dv) = match reading {
                    SpiralReading::S1 | SpiralReading::S3 => (1.5 - 1.5 * ramp, -1.5 * dramp),
                    SpiralReading::S2 | SpiralReading::S4 => (1.5 + 1.5 * ramp, 1.5 * dramp),
                };
                let (omega, domega) = match reading {
                    SpiralReading::S1 | SpiralReading::S2 => (1.0 + 2.0 * ramp, 2.0 * dramp),
                    SpiralReading::S3 | SpiralReading::S4 => {
                        ((1.0 + 2.0 * t) * inv, 19.0 * inv * inv)
                    }
                };
                Inputs { v, omega, dv, domega }
            }
        }
    }
}

/// Eq. (3) as an ODE in (xr, yr, θr), driven by any reference inputs.
pub struct ReferenceSystem<'a, R>(pub &'a R);

impl<R: ReferenceInputs> Ode<3> for ReferenceSystem<'_, R> {
    fn rate(&self, t: f64, p: &[f64; 3]) -> [f64; 3] {
        pose_rate_with_trig(&self.0.inputs(t), sin_cos(p[2]))
    }
}

/// A reference advanced tick by tick in real time: eq. (3) integrated with RK4 from an
/// initial pose, the same integrator as the closed-loop simulator.
#[derive(Debug, Clone)]
pub struct Generator<R> {
    inputs: R,
    t: f64,
    pose: Pose,
}

impl<R: ReferenceInputs> Generator<R> {
    /// A generator at time `t0`, s, at pose `start`.
    pub fn new(inputs: R, t0: f64, start: Pose) -> Self {
        Generator { inputs, t: t0, pose: start }
    }

    /// The reference at the current time.
    pub fn sample(&self) -> Sample {
        Sample { pose: self.pose, inputs: self.inputs.inputs(self.t) }
    }

    /// Current reference time, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Advances the reference by `dt`, s.
    pub fn advance(&mut self, dt: f64) {
        let p = [self.pose.x, self.pose.y, self.pose.theta];
        let [x, y, theta] = rk4_step(&ReferenceSystem(&self.inputs), self.t, &p, dt);
        self.pose = Pose { x, y, theta };
        self.t += dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn finite_difference(r: &PaperReference, t: f64) -> (f64, f64) {
        let h = 1e-6;
        let (a, b) = (r.inputs(t + h), r.inputs(t - h));
        ((a.v - b.v) / (2.0 * h), (a.omega - b.omega) / (2.0 * h))
    }

    #[test]
    fn input_derivatives_match_finite_differences() {
        let all = [
            PaperReference::Line,
            PaperReference::Sine,
            PaperReference::Circle,
            PaperReference::Spiral(SpiralReading::S1),
            PaperReference::Spiral(SpiralReading::S2),
            PaperReference::Spiral(SpiralReading::S3),
            PaperReference::Spiral(SpiralReading::S4),
        ];
        for r in all {
            for t in [0.0, 0.7, 3.0, 20.0] {
                let u = r.inputs(t);
                let (dv, dw) = finite_difference(&r, t);
                assert!((u.dv - dv).abs() < 1e-7, "{r:?} v̇r at {t}: {} vs {dv}", u.dv);
                assert!((u.domega - dw).abs() < 1e-7, "{r:?} ω̇r at {t}: {} vs {dw}", u.domega);
            }
        }
    }

    #[test]
    fn spiral_readings_differ_as_the_seed_allows() {
        let t = 10.0;
        let s = |r| PaperReference::Spiral(r).inputs(t);
        assert_eq!(s(SpiralReading::S1).v, 0.75);
        assert_eq!(s(SpiralReading::S2).v, 2.25);
        assert_eq!(s(SpiralReading::S1).omega, 2.0);
        assert_eq!(s(SpiralReading::S3).omega, 21.0 / 20.0);
        assert_eq!(s(SpiralReading::S4).v, s(SpiralReading::S2).v);
    }

    #[test]
    fn generator_follows_the_circle_exactly() {
        // vr = 1, ωr = 2: a circle of radius 1/2 centred half a metre left of the start.
        let mut g = Generator::new(PaperReference::Circle, 0.0, Pose::default());
        for _ in 0..1000 {
            g.advance(1e-3);
        }
        let p = g.sample().pose;
        assert!((p.x - 0.5 * 2f64.sin()).abs() < 1e-10);
        assert!((p.y - 0.5 * (1.0 - 2f64.cos())).abs() < 1e-10);
        assert!((p.theta - 2.0).abs() < 1e-10);
    }
}
