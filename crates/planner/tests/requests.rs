//! The request schema as JSON, and bad input: every error names its field and index.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use common::*;
use ugv_control::State;
use ugv_planner::request::{Limits, TimedPose, TimedPoses};
use ugv_planner::{Bounds, ErrorKind, PlanError, TrajectoryRequest, plan};

fn parse(json: &str) -> TrajectoryRequest {
    serde_json::from_str(json).unwrap()
}

fn fails(req: TrajectoryRequest, kind: ErrorKind, field: &str) -> PlanError {
    let err = plan(&req, Some(State::default()), &Bounds::default()).unwrap_err();
    assert_eq!(err.kind, kind, "{err}");
    assert_eq!(err.field, field, "{err}");
    assert!(err.to_string().starts_with(field));
    err
}

#[test]
fn every_kind_parses_from_json_and_plans() {
    let requests = [
        r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 3, "y_m": 1, "heading_rad": 0.2}],
            "limits": {"max_speed_mps": 0.8}, "stop_at_end": true}"#,
        r#"{"kind": "timed_poses", "poses": [{"t_s": 0, "x_m": 0, "y_m": 0}, {"t_s": 2, "x_m": 1, "y_m": 0.2},
            {"t_s": 4, "x_m": 2, "y_m": 0.3, "theta_rad": 0.0}]}"#,
        r#"{"kind": "primitive", "shape": "spiral", "reading": "S3", "duration_s": 10}"#,
        r#"{"kind": "primitive", "shape": "circle", "radius_m": 2, "duration_s": 5,
            "start": {"x_m": 1, "y_m": 1, "theta_rad": 0}}"#,
        r#"{"kind": "unicycle", "samples": [{"t_s": 0, "v_mps": 0, "omega_radps": 0},
            {"t_s": 1, "v_mps": 0.5, "omega_radps": 0.1}, {"t_s": 3, "v_mps": 0.5, "omega_radps": -0.1}]}"#,
    ];
    for json in requests {
        let req = parse(json);
        let p = plan(&req, Some(State::default()), &Bounds::default()).unwrap();
        assert!(p.duration() > 0.0 && p.length_m() > 0.0, "{json}");
        assert!(consistency_error(&p, 1e-3) < 1e-6, "{json}: eq. (3) drifts");
        // Round trip.
        let back: TrajectoryRequest =
            serde_json::from_str(&serde_json::to_string(&req).unwrap()).unwrap();
        assert_eq!(back, req);
    }
}

#[test]
fn unknown_fields_and_wrong_types_are_rejected_by_the_schema() {
    for json in [
        r#"{"kind": "waypoints", "points": [], "speed": 3}"#,
        r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0, "z_m": 1}]}"#,
        r#"{"kind": "waypoints", "points": [{"x_m": "zero", "y_m": 0}]}"#,
        r#"{"kind": "teleport", "points": []}"#,
        r#"{"kind": "primitive", "shape": "square", "duration_s": 1}"#,
        r#"{"points": []}"#,
    ] {
        let err = serde_json::from_str::<TrajectoryRequest>(json).unwrap_err().to_string();
        assert!(!err.is_empty(), "{json}");
    }
    let err = serde_json::from_str::<TrajectoryRequest>(
        r#"{"kind": "waypoints", "points": [], "speed": 3}"#,
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("speed"), "{err}");
}

#[test]
fn waypoint_errors_name_the_field_and_index() {
    fails(
        TrajectoryRequest::Waypoints(path(vec![wp(0.0, 0.0)])),
        ErrorKind::TooFewPoints,
        "points",
    );
    fails(TrajectoryRequest::Waypoints(path(vec![])), ErrorKind::TooFewPoints, "points");
    let e = fails(
        TrajectoryRequest::Waypoints(path(vec![wp(0.0, 0.0), wp(1.0, 0.0), wp(1.0, 0.0)])),
        ErrorKind::RepeatedPoint,
        "points[2]",
    );
    assert!(e.detail.contains("repeats"), "{e}");
    fails(
        TrajectoryRequest::Waypoints(path(vec![wp(0.0, 0.0), wp(f64::NAN, 0.0)])),
        ErrorKind::NotFinite,
        "points[1].x_m",
    );
    fails(
        TrajectoryRequest::Waypoints(path(vec![wp(0.0, 0.0), wp(1.0, f64::INFINITY)])),
        ErrorKind::NotFinite,
        "points[1].y_m",
    );
    let mut req = path(vec![wp(0.0, 0.0), wp(1.0, 0.0)]);
    req.limits = Limits { max_accel_mps2: 0.0, ..Limits::default() };
    let e =
        fails(TrajectoryRequest::Waypoints(req), ErrorKind::OutOfRange, "limits.max_accel_mps2");
    assert!(e.detail.contains("> 0"), "{e}");
    let mut req = path(vec![wp(0.0, 0.0), wp(1.0, 0.0)]);
    req.limits = Limits { max_speed_mps: -1.0, ..Limits::default() };
    fails(TrajectoryRequest::Waypoints(req), ErrorKind::OutOfRange, "limits.max_speed_mps");
    let mut pts = vec![wp(0.0, 0.0), wp(1.0, 0.0), wp(2.0, 0.0)];
    pts[1].heading_rad = Some(3.0);
    let e = fails(
        TrajectoryRequest::Waypoints(path(pts)),
        ErrorKind::UnreachableHeading,
        "points[1].heading_rad",
    );
    assert!(e.detail.contains("120°"), "{e}");
    let mut pts = vec![wp(0.0, 0.0), wp(1.0, 0.0)];
    pts[0].speed_mps = Some(0.0);
    fails(TrajectoryRequest::Waypoints(path(pts)), ErrorKind::OutOfRange, "points[0].speed_mps");
    fails(
        TrajectoryRequest::Waypoints(path(vec![wp(0.0, 0.0), wp(2.0, 0.0), wp(0.0, 0.0)])),
        ErrorKind::Infeasible,
        "points[1]",
    );
}

#[test]
fn bounds_cap_points_and_length() {
    let small =
        Bounds { max_points: 3, max_length_m: 10.0, max_duration_s: 100.0, ..Bounds::default() };
    let many = path((0..4).map(|k| wp(k as f64, 0.0)).collect());
    let err = plan(&TrajectoryRequest::Waypoints(many), None, &small).unwrap_err();
    assert_eq!((err.kind, err.field.as_str()), (ErrorKind::TooLong, "points"));
    assert!(err.detail.contains("at most 3"), "{err}");
    let far = path(vec![wp(0.0, 0.0), wp(20.0, 0.0)]);
    let err = plan(&TrajectoryRequest::Waypoints(far), None, &small).unwrap_err();
    assert!(err.detail.contains("20.0 m") && err.detail.contains("at most 10 m"), "{err}");
}

fn poses(list: &[(f64, f64, f64)]) -> TrajectoryRequest {
    TrajectoryRequest::TimedPoses(TimedPoses {
        poses: list
            .iter()
            .map(|&(t_s, x_m, y_m)| TimedPose { t_s, x_m, y_m, theta_rad: None })
            .collect(),
        limits: Limits::default(),
    })
}

#[test]
fn timed_pose_errors() {
    let e = fails(
        poses(&[(0.0, 0.0, 0.0), (1.0, 0.5, 0.0), (1.0, 1.0, 0.0)]),
        ErrorKind::NotIncreasing,
        "poses[2].t_s",
    );
    assert!(e.detail.contains("not after"), "{e}");
    fails(
        poses(&[(0.0, 0.0, 0.0), (1.0, 0.5, 0.0), (0.5, 1.0, 0.0)]),
        ErrorKind::NotIncreasing,
        "poses[2].t_s",
    );
    fails(poses(&[(0.0, 0.0, 0.0), (f64::NAN, 0.5, 0.0)]), ErrorKind::NotFinite, "poses[1].t_s");
    // 5 m in one second breaks the 1 m/s default.
    // The spline through the jump already accelerates too hard towards pose 1.
    let e = fails(
        poses(&[(0.0, 0.0, 0.0), (1.0, 0.5, 0.0), (2.0, 5.5, 0.0)]),
        ErrorKind::LimitExceeded,
        "poses[1]",
    );
    assert!(e.detail.contains("speed") || e.detail.contains("acceleration"), "{e}");
}

#[test]
fn timed_poses_replay_their_log() {
    // A log of a 2 m-radius circle driven at 0.5 m/s, every 0.5 s.
    let list: Vec<(f64, f64, f64)> = (0..40)
        .map(|k| {
            let t = 0.5 * k as f64;
            let a = 0.25 * t;
            (t, 2.0 * a.sin(), 2.0 * (1.0 - a.cos()))
        })
        .collect();
    let p = plan(&poses(&list), None, &Bounds::default()).unwrap();
    for &(t, x, y) in &list {
        let s = p.sample(t).pose;
        assert!((s.x - x).abs() < 1e-12 && (s.y - y).abs() < 1e-12, "at {t}");
    }
    let mid = p.sample(10.25);
    assert!((mid.inputs.v - 0.5).abs() < 5e-3, "speed {}", mid.inputs.v);
    assert!((mid.inputs.omega - 0.25).abs() < 5e-3, "yaw rate {}", mid.inputs.omega);
    assert!((mid.pose.theta - 0.25 * 10.25).abs() < 1e-3, "heading {}", mid.pose.theta);
}

#[test]
fn primitive_and_unicycle_errors() {
    let prim = |json: &str| parse(json);
    fails(
        prim(r#"{"kind": "primitive", "shape": "line", "duration_s": 0}"#),
        ErrorKind::OutOfRange,
        "duration_s",
    );
    fails(
        prim(r#"{"kind": "primitive", "shape": "line", "duration_s": 1e9}"#),
        ErrorKind::TooLong,
        "duration_s",
    );
    fails(
        prim(r#"{"kind": "primitive", "shape": "line", "radius_m": 2, "duration_s": 1}"#),
        ErrorKind::OutOfRange,
        "radius_m",
    );
    fails(
        prim(r#"{"kind": "primitive", "shape": "circle", "radius_m": -2, "duration_s": 1}"#),
        ErrorKind::OutOfRange,
        "radius_m",
    );
    let uni = prim(
        r#"{"kind": "unicycle", "samples": [{"t_s": 0, "v_mps": 0, "omega_radps": 0}, {"t_s": 0, "v_mps": 1, "omega_radps": 0}]}"#,
    );
    fails(uni, ErrorKind::NotIncreasing, "samples[1].t_s");
    let no_start = prim(r#"{"kind": "primitive", "shape": "line", "duration_s": 1}"#);
    let err = plan(&no_start, None, &Bounds::default()).unwrap_err();
    assert_eq!(err.field, "start");
}

#[test]
fn primitives_follow_their_formulas() {
    let circle = parse(
        r#"{"kind": "primitive", "shape": "circle", "speed_mps": 1.0, "radius_m": 0.5, "duration_s": 10,
            "start": {"x_m": 0, "y_m": 0, "theta_rad": 0}}"#,
    );
    let p = plan(&circle, None, &Bounds::default()).unwrap();
    let s = p.sample(1.234);
    // vr = 1, ωr = 2: the paper's circle, centred half a metre to the left.
    assert!((s.inputs.omega - 2.0).abs() < 1e-12);
    assert!((s.pose.x - 0.5 * (2.0 * 1.234f64).sin()).abs() < 1e-9);
    assert!((s.pose.y - 0.5 * (1.0 - (2.0 * 1.234f64).cos())).abs() < 1e-9);
    assert_eq!(p.sample(11.0).inputs.v, 0.0, "at rest after its duration");
}
