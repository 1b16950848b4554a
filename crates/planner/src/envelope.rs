//! The vehicle envelope: the platform's own top speed, yaw rate and acceleration. Every
//! request is held to it twice: its stated limits may not exceed it (the error names the
//! field and the cap), and the planned reference of eq. (3) — whatever kind of request it
//! came from — may nowhere leave it.

use crate::error::{ErrorKind, PlanError};
use crate::plan::Plan;
use crate::request::{Limits, TrajectoryRequest};

/// What the platform can do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    /// Top speed |v|, m/s.
    pub max_speed_mps: f64,
    /// Top yaw rate |ω|, rad/s.
    pub max_yaw_rate_radps: f64,
    /// Largest tangential acceleration |v̇|, m/s².
    pub max_accel_mps2: f64,
}

impl Default for Envelope {
    /// The paper's 15 kg rover in `configs/sim.toml`.
    fn default() -> Self {
        Envelope { max_speed_mps: 2.0, max_yaw_rate_radps: 3.0, max_accel_mps2: 2.0 }
    }
}

/// Spacing at which a planned reference is checked, s.
const CHECK_DT: f64 = 0.01;

/// Relative slack for the planner's own rounding at a limit.
const SLACK: f64 = 1e-6;

fn above(field: &str, value: f64, cap: f64, cap_name: &str, unit: &str) -> PlanError {
    PlanError::new(
        ErrorKind::OutOfRange,
        field,
        format!("{value} {unit} is above the vehicle's {cap} {unit} (limits.envelope.{cap_name})"),
    )
}

impl Envelope {
    /// A request's stated limits, each at most its cap.
    pub fn check_limits(&self, l: &Limits) -> Result<(), PlanError> {
        for (field, value, cap, cap_name, unit) in [
            ("limits.max_speed_mps", l.max_speed_mps, self.max_speed_mps, "max_speed_mps", "m/s"),
            (
                "limits.max_angular_rate_radps",
                l.max_angular_rate_radps,
                self.max_yaw_rate_radps,
                "max_yaw_rate_radps",
                "rad/s",
            ),
            (
                "limits.max_accel_mps2",
                l.max_accel_mps2,
                self.max_accel_mps2,
                "max_accel_mps2",
                "m/s²",
            ),
        ] {
            if value > cap {
                return Err(above(field, value, cap, cap_name, unit));
            }
        }
        Ok(())
    }

    /// The planned reference of `request`, sampled every 10 ms over its duration (one lap
    /// of a loop), inside the envelope; the error names the request field that set it.
    pub fn check_plan(&self, request: &TrajectoryRequest, plan: &Plan) -> Result<(), PlanError> {
        let field = |what: &str| match request {
            TrajectoryRequest::Waypoints(_) => format!("limits.{what}"),
            TrajectoryRequest::TimedPoses(_) => "poses".into(),
            TrajectoryRequest::Primitive(_) if what == "max_speed_mps" => "speed_mps".into(),
            TrajectoryRequest::Primitive(_) => "shape".into(),
            TrajectoryRequest::Unicycle(_) => "samples".into(),
        };
        let steps = (plan.duration() / CHECK_DT).ceil() as usize;
        for k in 0..=steps {
            let t = (k as f64 * CHECK_DT).min(plan.duration());
            let u = plan.sample(t).inputs;
            for (what, value, cap, cap_name, unit) in [
                ("max_speed_mps", u.v.abs(), self.max_speed_mps, "max_speed_mps", "m/s"),
                (
                    "max_angular_rate_radps",
                    u.omega.abs(),
                    self.max_yaw_rate_radps,
                    "max_yaw_rate_radps",
                    "rad/s",
                ),
                ("max_accel_mps2", u.dv.abs(), self.max_accel_mps2, "max_accel_mps2", "m/s²"),
            ] {
                if value.is_nan() || value > cap * (1.0 + SLACK) {
                    let mut e = above(&field(what), value, cap, cap_name, unit);
                    e.detail = format!("the reference reaches {} at t = {t:.2} s", e.detail);
                    return Err(e);
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use crate::Bounds;

    const AT_REST: Option<ugv_control::State> =
        Some(ugv_control::State { x: 0.0, y: 0.0, theta: 0.0, v: 0.0, omega: 0.0 });

    fn request(json: &str) -> TrajectoryRequest {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn stated_limits_above_the_caps_are_refused_by_name() {
        let e = Envelope::default();
        let mut l = Limits { max_speed_mps: 1e308, ..Limits::default() };
        let err = e.check_limits(&l).unwrap_err();
        assert_eq!(err.field, "limits.max_speed_mps");
        assert!(err.detail.contains("limits.envelope.max_speed_mps") && err.detail.contains('2'));
        l.max_speed_mps = 2.0;
        assert!(e.check_limits(&l).is_ok(), "the cap itself is allowed");
        l.max_angular_rate_radps = 3.5;
        assert_eq!(e.check_limits(&l).unwrap_err().field, "limits.max_angular_rate_radps");
    }

    #[test]
    fn a_planned_reference_outside_the_envelope_is_refused() {
        let fast = request(
            r#"{"kind": "primitive", "shape": "line", "speed_mps": 100, "duration_s": 10}"#,
        );
        let err = crate::plan(&fast, AT_REST, &Bounds::default()).unwrap_err();
        assert_eq!(err.field, "speed_mps");
        assert!(err.detail.contains("100") && err.detail.contains("max_speed_mps"), "{err}");
        // Planned under a wider envelope, the same reference still fails a check by this one.
        let wide = Envelope { max_speed_mps: 200.0, ..Envelope::default() };
        let plan = crate::plan(&fast, AT_REST, &Bounds { envelope: wide, ..Bounds::default() });
        assert!(Envelope::default().check_plan(&fast, &plan.unwrap()).is_err());
        let spiral = request(
            r#"{"kind": "primitive", "shape": "spiral", "reading": "S3", "duration_s": 50}"#,
        );
        assert!(crate::plan(&spiral, AT_REST, &Bounds::default()).is_ok());
    }
}
