//! From a [`TrajectoryRequest`] to a [`Plan`]: validation (every error names its field and
//! index), then the waypoint, timed-pose or input-driven reference.

use ugv_control::reference::{Inputs, Pose, ReferenceInputs, Sample, SpiralReading};
use ugv_control::{DemandLimits, State};

use crate::error::{ErrorKind, PlanError, finite, positive};
use crate::inputs::{InputReference, InputSource};
use crate::path::{PathLimits, PathReference, WaypointInput};
use crate::request::{
    Bounds, Limits, Primitive, Shape, StartPose, TimedPoses, TrajectoryRequest, UnicycleSamples,
    WaypointPath,
};
use crate::spline::V2;

/// Two points closer than this are the same point, m.
pub const SAME_POINT_M: f64 = 1e-6;

/// A planned reference, sampled at any time from its start.
#[derive(Debug, Clone, PartialEq)]
pub enum Plan {
    /// Along a planar path (waypoints, timed poses).
    Path(PathReference),
    /// Driven by inputs (primitives, unicycle samples).
    Inputs(InputReference),
}

impl Plan {
    /// The reference at `t`, s after the start of the plan.
    pub fn sample(&self, t: f64) -> Sample {
        match self {
            Plan::Path(p) => p.sample(t),
            Plan::Inputs(r) => r.sample(t),
        }
    }

    /// Duration, s (a loop: until the end of its first periodic lap).
    pub fn duration(&self) -> f64 {
        match self {
            Plan::Path(p) => p.duration(),
            Plan::Inputs(r) => r.duration(),
        }
    }

    /// Length, m (a loop: one lap).
    pub fn length_m(&self) -> f64 {
        match self {
            Plan::Path(p) => p.length_m(),
            Plan::Inputs(r) => r.length_m(),
        }
    }

    /// Index of the waypoint (or pose) being approached at `t`; 0 for input references.
    pub fn waypoint_index(&self, t: f64) -> usize {
        match self {
            Plan::Path(p) => p.waypoint_index(t),
            Plan::Inputs(_) => 0,
        }
    }

    /// The speed and yaw-rate limits the plan was made within, where its request set them
    /// (a waypoint path or a pose list); the tracking loop's demands keep to them.
    pub fn demand_limits(&self) -> Option<DemandLimits> {
        match self {
            Plan::Path(p) => p.demand_limits(),
            Plan::Inputs(_) => None,
        }
    }

    /// The pose at t = 0.
    pub fn start_pose(&self) -> Pose {
        self.sample(0.0).pose
    }
}

impl ReferenceInputs for Plan {
    fn inputs(&self, t: f64) -> Inputs {
        self.sample(t).inputs
    }
}

/// Plans `request` inside the vehicle's envelope; `current` is the rover's state where known (its pose is needed by
/// `start_from_current_pose` and by primitives without a start; a waypoint path that starts
/// from the rover also starts at its forward speed, so it takes over a moving rover
/// smoothly).
pub fn plan(
    request: &TrajectoryRequest,
    current: Option<State>,
    bounds: &Bounds,
) -> Result<Plan, PlanError> {
    let pose = current.map(|s| Pose { x: s.x, y: s.y, theta: s.theta });
    if let TrajectoryRequest::Waypoints(WaypointPath { limits, .. })
    | TrajectoryRequest::TimedPoses(TimedPoses { limits, .. }) = request
    {
        bounds.envelope.check_limits(limits)?;
    }
    let plan = match request {
        TrajectoryRequest::Waypoints(w) => waypoints(w, current, bounds).map(Plan::Path),
        TrajectoryRequest::TimedPoses(p) => timed_poses(p, bounds).map(Plan::Path),
        TrajectoryRequest::Primitive(p) => primitive(p, pose, bounds).map(Plan::Inputs),
        TrajectoryRequest::Unicycle(u) => unicycle(u, pose, bounds).map(Plan::Inputs),
    }?;
    bounds.envelope.check_plan(request, &plan)?;
    Ok(plan)
}

fn limits(l: &Limits) -> Result<PathLimits, PlanError> {
    Ok(PathLimits {
        speed: positive(|| "limits.max_speed_mps".into(), l.max_speed_mps)?,
        accel: positive(|| "limits.max_accel_mps2".into(), l.max_accel_mps2)?,
        angular_rate: positive(
            || "limits.max_angular_rate_radps".into(),
            l.max_angular_rate_radps,
        )?,
        lateral_accel: positive(
            || "limits.max_lateral_accel_mps2".into(),
            l.max_lateral_accel_mps2,
        )?,
        min_turn_radius: positive(|| "limits.min_turn_radius_m".into(), l.min_turn_radius_m)?,
    })
}

fn count(field: &str, n: usize, bounds: &Bounds) -> Result<(), PlanError> {
    if n < 2 {
        return Err(PlanError::new(
            ErrorKind::TooFewPoints,
            field,
            format!("{n} given: at least 2 needed"),
        ));
    }
    if n > bounds.max_points {
        return Err(PlanError::new(
            ErrorKind::TooLong,
            field,
            format!("{n} given: at most {} accepted", bounds.max_points),
        ));
    }
    Ok(())
}

fn distance(a: V2, b: V2) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn no_repeats(points: &[V2], field: &dyn Fn(usize) -> String) -> Result<(), PlanError> {
    for k in 1..points.len() {
        if distance(points[k], points[k - 1]) < SAME_POINT_M {
            return Err(PlanError::new(
                ErrorKind::RepeatedPoint,
                field(k),
                format!("repeats the point before it ({}, {})", points[k][0], points[k][1]),
            ));
        }
    }
    Ok(())
}

fn waypoints(
    w: &WaypointPath,
    current: Option<State>,
    bounds: &Bounds,
) -> Result<PathReference, PlanError> {
    let lim = limits(&w.limits)?;
    let mut points = Vec::with_capacity(w.points.len() + 1);
    let mut headings = Vec::with_capacity(w.points.len() + 1);
    let mut caps = Vec::with_capacity(w.points.len() + 1);
    for (k, p) in w.points.iter().enumerate() {
        let x = finite(|| format!("points[{k}].x_m"), p.x_m)?;
        let y = finite(|| format!("points[{k}].y_m"), p.y_m)?;
        if let Some(h) = p.heading_rad {
            finite(|| format!("points[{k}].heading_rad"), h)?;
        }
        if let Some(s) = p.speed_mps {
            positive(|| format!("points[{k}].speed_mps"), s)?;
        }
        points.push([x, y]);
        headings.push(p.heading_rad);
        caps.push(p.speed_mps);
    }
    let (mut added, mut start_speed) = (0, 0.0);
    if w.start_from_current_pose {
        let rover = current.ok_or_else(|| {
            PlanError::new(
                ErrorKind::OutOfRange,
                "start_from_current_pose",
                "the rover's pose is not known yet",
            )
        })?;
        for (name, v) in [("x", rover.x), ("y", rover.y), ("theta", rover.theta), ("v", rover.v)] {
            finite(|| format!("current state {name}"), v)?;
        }
        // Paths drive forward: a rover reversing or at rest starts from rest.
        start_speed = rover.v.max(0.0);
        if points.first().is_some_and(|&p| distance(p, [rover.x, rover.y]) < SAME_POINT_M) {
            headings[0] = headings[0].or(Some(rover.theta));
        } else {
            points.insert(0, [rover.x, rover.y]);
            headings.insert(0, Some(rover.theta));
            caps.insert(0, None);
            added = 1;
        }
    }
    let field = move |k: usize| {
        if k < added {
            "start_from_current_pose".to_string()
        } else {
            format!("points[{}]", k - added)
        }
    };
    if w.looped && points.len() > 2 && distance(points[0], points[points.len() - 1]) < SAME_POINT_M
    {
        points.pop();
        headings.pop();
        caps.pop();
    }
    count("points", points.len(), bounds)?;
    no_repeats(&points, &field)?;
    if w.looped && points.len() < 3 {
        return Err(PlanError::new(
            ErrorKind::TooFewPoints,
            "points",
            "a loop needs at least 3 distinct points",
        ));
    }
    check_headings(&points, &headings, w.looped, &field)?;

    let open_length: f64 = points.windows(2).map(|p| distance(p[0], p[1])).sum();
    let lap_length = if w.looped {
        open_length + distance(points[points.len() - 1], points[0])
    } else {
        open_length
    };
    if lap_length > bounds.max_length_m {
        return Err(PlanError::new(
            ErrorKind::TooLong,
            "points",
            format!("{lap_length:.1} m of path: at most {} m accepted", bounds.max_length_m),
        ));
    }

    let n = points.len();
    let (points, headings, caps, laps) = if w.looped {
        // Three laps and the closing point; the middle lap becomes the periodic one.
        (laps3(&points), laps3(&headings), laps3(&caps), Some(n))
    } else {
        (points, headings, caps, None)
    };
    let field_of = |k: usize| field(k % n);
    let input = WaypointInput {
        points: &points,
        headings: &headings,
        speed_caps: &caps,
        field: &field_of,
        start_speed,
    };
    let plan = PathReference::waypoints(&input, lim, w.stop_at_end, laps, added)?;
    if plan.duration() > bounds.max_duration_s {
        return Err(PlanError::new(
            ErrorKind::TooLong,
            "points",
            format!(
                "{:.1} s to drive: at most {} s accepted",
                plan.duration(),
                bounds.max_duration_s
            ),
        ));
    }
    Ok(plan)
}

/// `lap` three times and its first element again (a closed path's three laps).
fn laps3<T: Copy>(lap: &[T]) -> Vec<T> {
    lap.iter().cycle().take(3 * lap.len() + 1).copied().collect()
}

/// A requested heading more than 120° away from the chord to a neighbour cannot be met
/// without a loop back: rejected.
fn check_headings(
    points: &[V2],
    headings: &[Option<f64>],
    looped: bool,
    field: &dyn Fn(usize) -> String,
) -> Result<(), PlanError> {
    let n = points.len();
    for (k, h) in headings.iter().enumerate() {
        let Some(psi) = *h else { continue };
        let dir = [psi.cos(), psi.sin()];
        let neighbours = [
            (k + 1 < n || looped).then(|| (points[k], points[(k + 1) % n])),
            (k > 0 || looped).then(|| (points[(k + n - 1) % n], points[k])),
        ];
        for (a, b) in neighbours.into_iter().flatten() {
            let chord = [b[0] - a[0], b[1] - a[1]];
            let cos = (dir[0] * chord[0] + dir[1] * chord[1]) / chord[0].hypot(chord[1]);
            if cos < -0.5 {
                return Err(PlanError::new(
                    ErrorKind::UnreachableHeading,
                    format!("{}.heading_rad", field(k)),
                    format!(
                        "{psi} rad points {:.0}° away from the direction to a neighbouring point ({:.3} rad): \
                         it cannot be met without looping back (at most 120° allowed)",
                        cos.acos().to_degrees(),
                        chord[1].atan2(chord[0])
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn timed_poses(p: &TimedPoses, bounds: &Bounds) -> Result<PathReference, PlanError> {
    let lim = limits(&p.limits)?;
    count("poses", p.poses.len(), bounds)?;
    let mut points = Vec::with_capacity(p.poses.len());
    let mut times = Vec::with_capacity(p.poses.len());
    let mut headings = Vec::with_capacity(p.poses.len());
    for (k, q) in p.poses.iter().enumerate() {
        let t = finite(|| format!("poses[{k}].t_s"), q.t_s)?;
        if k > 0 && t <= times[k - 1] {
            return Err(PlanError::new(
                ErrorKind::NotIncreasing,
                format!("poses[{k}].t_s"),
                format!("{t} s is not after the previous pose's {} s", times[k - 1]),
            ));
        }
        points.push([
            finite(|| format!("poses[{k}].x_m"), q.x_m)?,
            finite(|| format!("poses[{k}].y_m"), q.y_m)?,
        ]);
        if let Some(h) = q.theta_rad {
            finite(|| format!("poses[{k}].theta_rad"), h)?;
        }
        times.push(t);
        headings.push(q.theta_rad);
    }
    let field = |k: usize| format!("poses[{k}]");
    no_repeats(&points, &field)?;
    if times[times.len() - 1] - times[0] > bounds.max_duration_s {
        return Err(PlanError::new(
            ErrorKind::TooLong,
            "poses",
            format!(
                "{} s long: at most {} s accepted",
                times[times.len() - 1] - times[0],
                bounds.max_duration_s
            ),
        ));
    }
    let plan = PathReference::timed(&points, &times, &headings).map_err(|k| {
        PlanError::new(
            ErrorKind::Infeasible,
            field(k),
            "the motion reverses here: the pose list folds back on itself",
        )
    })?;
    if plan.length_m() > bounds.max_length_m {
        return Err(PlanError::new(
            ErrorKind::TooLong,
            "poses",
            format!("{:.1} m of path: at most {} m accepted", plan.length_m(), bounds.max_length_m),
        ));
    }
    check_timed_limits(&plan, &times, &lim)?;
    Ok(plan.within(lim))
}

/// Samples the log's motion densely and names the first pose whose approach breaks a limit.
fn check_timed_limits(
    plan: &PathReference,
    times: &[f64],
    lim: &PathLimits,
) -> Result<(), PlanError> {
    let t0 = times[0];
    for k in 1..times.len() {
        for m in 0..=16 {
            let t = times[k - 1] - t0 + (times[k] - times[k - 1]) * m as f64 / 16.0;
            let u = plan.sample(t).inputs;
            let checks = [
                ("speed", u.v.abs(), lim.speed, "limits.max_speed_mps"),
                ("tangential acceleration", u.dv.abs(), lim.accel, "limits.max_accel_mps2"),
                ("yaw rate", u.omega.abs(), lim.angular_rate, "limits.max_angular_rate_radps"),
                (
                    "lateral acceleration",
                    (u.v * u.omega).abs(),
                    lim.lateral_accel,
                    "limits.max_lateral_accel_mps2",
                ),
            ];
            for (what, value, limit, name) in checks {
                if value > limit * (1.0 + 1e-9) {
                    return Err(PlanError::new(
                        ErrorKind::LimitExceeded,
                        format!("poses[{k}]"),
                        format!(
                            "the approach to this pose needs a {what} of {value:.3}, above {name} = {limit}"
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

fn start_pose(start: Option<StartPose>, current: Option<Pose>) -> Result<Pose, PlanError> {
    match start {
        Some(s) => Ok(Pose {
            x: finite(|| "start.x_m".into(), s.x_m)?,
            y: finite(|| "start.y_m".into(), s.y_m)?,
            theta: finite(|| "start.theta_rad".into(), s.theta_rad)?,
        }),
        None => current.ok_or_else(|| {
            PlanError::new(
                ErrorKind::OutOfRange,
                "start",
                "no start pose given and the rover's pose is not known yet",
            )
        }),
    }
}

fn duration(field: &str, d: f64, bounds: &Bounds) -> Result<f64, PlanError> {
    positive(|| field.into(), d)?;
    if d > bounds.max_duration_s {
        return Err(PlanError::new(
            ErrorKind::TooLong,
            field,
            format!("{d} s: at most {} s accepted", bounds.max_duration_s),
        ));
    }
    Ok(d)
}

fn primitive(
    p: &Primitive,
    current: Option<Pose>,
    bounds: &Bounds,
) -> Result<InputReference, PlanError> {
    let d = duration("duration_s", p.duration_s, bounds)?;
    let unused = |name: &str, given: bool| {
        if given {
            Err(PlanError::new(
                ErrorKind::OutOfRange,
                name,
                format!("is not a parameter of {:?}", p.shape),
            ))
        } else {
            Ok(())
        }
    };
    let opt = |name: &'static str, v: Option<f64>, default: f64| {
        positive(|| name.into(), v.unwrap_or(default))
    };
    let source = match p.shape {
        Shape::Line => {
            unused("amplitude_radps", p.amplitude_radps.is_some())?;
            unused("frequency_radps", p.frequency_radps.is_some())?;
            unused("radius_m", p.radius_m.is_some())?;
            unused("reading", p.reading.is_some())?;
            InputSource::Line { speed: opt("speed_mps", p.speed_mps, 1.0)? }
        }
        Shape::Sine => {
            unused("radius_m", p.radius_m.is_some())?;
            unused("reading", p.reading.is_some())?;
            InputSource::Sine {
                speed: opt("speed_mps", p.speed_mps, 1.0)?,
                amplitude: opt("amplitude_radps", p.amplitude_radps, 1.0)?,
                frequency: opt("frequency_radps", p.frequency_radps, 1.0)?,
            }
        }
        Shape::Circle => {
            unused("amplitude_radps", p.amplitude_radps.is_some())?;
            unused("frequency_radps", p.frequency_radps.is_some())?;
            unused("reading", p.reading.is_some())?;
            InputSource::Circle {
                speed: opt("speed_mps", p.speed_mps, 1.0)?,
                radius: opt("radius_m", p.radius_m, 0.5)?,
            }
        }
        Shape::Spiral => {
            for (name, given) in [
                ("speed_mps", p.speed_mps.is_some()),
                ("amplitude_radps", p.amplitude_radps.is_some()),
                ("frequency_radps", p.frequency_radps.is_some()),
                ("radius_m", p.radius_m.is_some()),
            ] {
                unused(name, given)?;
            }
            InputSource::Spiral(p.reading.unwrap_or(SpiralReading::S3))
        }
    };
    Ok(InputReference::new(source, start_pose(p.start, current)?, d))
}

fn unicycle(
    u: &UnicycleSamples,
    current: Option<Pose>,
    bounds: &Bounds,
) -> Result<InputReference, PlanError> {
    count("samples", u.samples.len(), bounds)?;
    let t0 = u.samples[0].t_s;
    let mut rows: Vec<[f64; 3]> = Vec::with_capacity(u.samples.len());
    for (k, s) in u.samples.iter().enumerate() {
        let t = finite(|| format!("samples[{k}].t_s"), s.t_s)?;
        if k > 0 && t - t0 <= rows[k - 1][0] {
            return Err(PlanError::new(
                ErrorKind::NotIncreasing,
                format!("samples[{k}].t_s"),
                format!("{t} s is not after the previous sample's {} s", rows[k - 1][0] + t0),
            ));
        }
        rows.push([
            t - t0,
            finite(|| format!("samples[{k}].v_mps"), s.v_mps)?,
            finite(|| format!("samples[{k}].omega_radps"), s.omega_radps)?,
        ]);
    }
    let d = duration("samples", rows[rows.len() - 1][0], bounds)?;
    Ok(InputReference::new(InputSource::Samples(rows), start_pose(u.start, current)?, d))
}
