//! The trajectory request schema, shared by the HTTP API, Zenoh and the MAVLink mission
//! link: a tagged JSON object (`"kind"`), strict (unknown fields are errors), with units in
//! the field names.
//!
//! ```json
//! {"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 2, "y_m": 1}],
//!  "limits": {"max_speed_mps": 1.0}, "stop_at_end": true}
//! ```

use serde::{Deserialize, Serialize};
use ugv_control::reference::SpiralReading;

/// A trajectory, in any of the forms users send.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum TrajectoryRequest {
    /// A waypoint path, smoothed and timed by the planner.
    Waypoints(WaypointPath),
    /// A timed pose list, as a logging tool exports it; its timing is kept.
    TimedPoses(TimedPoses),
    /// An analytic primitive of the paper (line, sine, circle, spiral).
    Primitive(Primitive),
    /// Raw unicycle inputs vr(t), ωr(t), as samples.
    Unicycle(UnicycleSamples),
}

/// Kinematic limits of a planned path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest speed |vr|, m/s.
    pub max_speed_mps: f64,
    /// Largest tangential acceleration |v̇r|, m/s².
    pub max_accel_mps2: f64,
    /// Largest yaw rate |ωr|, rad/s.
    pub max_angular_rate_radps: f64,
    /// Largest lateral acceleration |vr·ωr|, m/s².
    pub max_lateral_accel_mps2: f64,
    /// Tightest turn the path may take, m (a differential drive could turn on the spot,
    /// but a tracked reference needs vr > 0 and a hook tighter than this is a bad path).
    pub min_turn_radius_m: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_speed_mps: 1.0,
            max_accel_mps2: 0.5,
            max_angular_rate_radps: 1.5,
            max_lateral_accel_mps2: 0.5,
            min_turn_radius_m: 0.1,
        }
    }
}

/// One waypoint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// East, m.
    pub x_m: f64,
    /// North, m.
    pub y_m: f64,
    /// Heading to pass the point with, rad (counter-clockwise from east).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_rad: Option<f64>,
    /// Speed cap from this point on (until another point sets one), m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_mps: Option<f64>,
}

fn yes() -> bool {
    true
}

/// A waypoint path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct WaypointPath {
    /// The points to pass through, in order.
    pub points: Vec<Waypoint>,
    /// Kinematic limits (defaults: 1 m/s, 0.5 m/s², 1.5 rad/s, 0.5 m/s²).
    #[serde(default)]
    pub limits: Limits,
    /// Come to rest at the last point (default); otherwise continue straight at the final
    /// speed, for a following trajectory to take over.
    #[serde(default = "yes")]
    pub stop_at_end: bool,
    /// Close the path (last point back to the first) and lap it forever.
    #[serde(default, rename = "loop")]
    pub looped: bool,
    /// Start from the rover's current pose (its position and heading become the first point).
    #[serde(default)]
    pub start_from_current_pose: bool,
}

/// One timed pose of a log.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TimedPose {
    /// Time, s (strictly increasing).
    pub t_s: f64,
    /// East, m.
    pub x_m: f64,
    /// North, m.
    pub y_m: f64,
    /// Heading, rad; derived from the motion when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub theta_rad: Option<f64>,
}

/// A timed pose list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TimedPoses {
    /// The poses, times strictly increasing.
    pub poses: Vec<TimedPose>,
    /// Limits the log's motion must respect.
    #[serde(default)]
    pub limits: Limits,
}

/// A start pose for the input-driven references.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct StartPose {
    /// East, m.
    pub x_m: f64,
    /// North, m.
    pub y_m: f64,
    /// Heading, rad.
    pub theta_rad: f64,
}

/// The paper's analytic references.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Shape {
    /// vr = speed, ωr = 0.
    Line,
    /// vr = speed, ωr = amplitude · sin(frequency · t).
    Sine,
    /// vr = speed, ωr = speed / radius (counter-clockwise).
    Circle,
    /// The paper's spiral in one of its readings.
    Spiral,
}

/// An analytic primitive. Parameters not used by the shape are rejected; absent ones take
/// the paper's values (speed 1 m/s, amplitude 1 rad/s, frequency 1 rad/s, radius 0.5 m,
/// spiral reading S3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Primitive {
    /// Which curve.
    pub shape: Shape,
    /// vr of line, sine and circle, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_mps: Option<f64>,
    /// Amplitude of ωr of the sine, rad/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub amplitude_radps: Option<f64>,
    /// Angular frequency of the sine's ωr, rad/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frequency_radps: Option<f64>,
    /// Radius of the circle, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius_m: Option<f64>,
    /// Reading of the spiral (S1–S4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[cfg_attr(feature = "openapi", schema(value_type = Option<String>, example = "S3"))]
    pub reading: Option<SpiralReading>,
    /// How long it runs, s; the reference then stops where it is.
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 3600.0))]
    pub duration_s: f64,
    /// Start pose; the rover's current pose when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<StartPose>,
}

/// One sample of raw unicycle inputs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct InputSample {
    /// Time, s (strictly increasing).
    pub t_s: f64,
    /// vr, m/s.
    pub v_mps: f64,
    /// ωr, rad/s.
    pub omega_radps: f64,
}

/// Raw unicycle inputs, interpolated C¹ between samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct UnicycleSamples {
    /// The samples, times strictly increasing.
    pub samples: Vec<InputSample>,
    /// Start pose; the rover's current pose when absent.
    #[serde(default)]
    pub start: Option<StartPose>,
}

/// Bounds the planner enforces on every request, from the gateway's configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Most points (waypoints, poses or samples) in one request.
    pub max_points: usize,
    /// Longest path, m.
    pub max_length_m: f64,
    /// Longest duration, s.
    pub max_duration_s: f64,
    /// What the vehicle can do: every request's limits and reference stay inside.
    pub envelope: crate::envelope::Envelope,
}

impl Default for Bounds {
    fn default() -> Self {
        Bounds {
            max_points: 10_000,
            max_length_m: 10_000.0,
            max_duration_s: 3_600.0,
            envelope: crate::envelope::Envelope::default(),
        }
    }
}
