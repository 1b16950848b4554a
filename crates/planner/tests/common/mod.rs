//! Shared shapes and checks of the planner tests.
#![allow(dead_code)] // each test file uses a subset

use ugv_control::integrate::rk4_step;
use ugv_control::reference::{Inputs, ReferenceSystem};
use ugv_planner::request::Limits;
use ugv_planner::{Bounds, Plan, TrajectoryRequest, Waypoint, WaypointPath, plan};

/// A waypoint at (x, y).
pub fn wp(x: f64, y: f64) -> Waypoint {
    Waypoint { x_m: x, y_m: y, heading_rad: None, speed_mps: None }
}

/// A waypoint path request with default limits, stopping at the end.
pub fn path(points: Vec<Waypoint>) -> WaypointPath {
    WaypointPath {
        points,
        limits: Limits::default(),
        stop_at_end: true,
        looped: false,
        start_from_current_pose: false,
    }
}

/// A 4 m square, corners rounded by the spline (points at the corners and mid-sides).
pub fn square() -> Vec<Waypoint> {
    [
        (0.0, 0.0),
        (2.0, 0.0),
        (4.0, 0.0),
        (4.0, 2.0),
        (4.0, 4.0),
        (2.0, 4.0),
        (0.0, 4.0),
        (0.0, 2.0),
        (0.0, 0.5),
    ]
    .iter()
    .map(|&(x, y)| wp(x, y))
    .collect()
}

/// A slalom through gates 2 m apart, alternately 1 m left and right.
pub fn slalom() -> Vec<Waypoint> {
    [(0.0, 0.0), (2.0, 1.0), (4.0, -1.0), (6.0, 1.0), (8.0, -1.0), (10.0, 1.0), (12.0, 0.0)]
        .iter()
        .map(|&(x, y)| wp(x, y))
        .collect()
}

/// A figure eight (x = 3 sin a, y = 1.5 sin 2a) through 17 points, back to its start.
pub fn figure_eight() -> Vec<Waypoint> {
    (0..=16)
        .map(|k| {
            let a = core::f64::consts::TAU * k as f64 / 16.0;
            wp(3.0 * a.sin(), 1.5 * (2.0 * a).sin())
        })
        .collect()
}

/// Plans a request with default bounds.
pub fn planned(req: TrajectoryRequest) -> Plan {
    plan(&req, None, &Bounds::default()).expect("plannable")
}

/// Largest distance between the plan's pose and eq. (3) integrated from its start pose.
pub fn consistency_error(plan: &Plan, dt: f64) -> f64 {
    let start = plan.start_pose();
    let mut p = [start.x, start.y, start.theta];
    let inputs = |t: f64| -> Inputs { plan.sample(t).inputs };
    let n = (plan.duration() / dt).ceil() as usize;
    let mut worst = 0.0f64;
    for k in 0..n {
        let t = k as f64 * dt;
        let s = plan.sample(t).pose;
        worst = worst.max((s.x - p[0]).hypot(s.y - p[1])).max((s.theta - p[2]).abs());
        p = rk4_step(&ReferenceSystem(&inputs), t, &p, dt);
    }
    worst
}

/// Largest excess over each limit (speed, accel, rate, lateral) sampled every `dt`.
pub fn worst_ratios(plan: &Plan, limits: &Limits, dt: f64) -> [f64; 4] {
    let mut worst = [0.0f64; 4];
    let n = (plan.duration() / dt).ceil() as usize;
    for k in 0..=n {
        let u = plan.sample(k as f64 * dt).inputs;
        let r = [
            u.v.abs() / limits.max_speed_mps,
            u.dv.abs() / limits.max_accel_mps2,
            u.omega.abs() / limits.max_angular_rate_radps,
            (u.v * u.omega).abs() / limits.max_lateral_accel_mps2,
        ];
        for i in 0..4 {
            worst[i] = worst[i].max(r[i]);
        }
    }
    worst
}
