//! Waypoint paths: limits, consistency with eq. (3), C² geometry, unwrapped headings, loops,
//! speed caps, start from the current pose, and random waypoint sets (plan or clear error).

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use common::*;
use proptest::prelude::*;
use ugv_control::State;
use ugv_planner::path::{Ending, LIMIT_MARGIN};
use ugv_planner::request::Limits;
use ugv_planner::{Bounds, Envelope, Plan, TrajectoryRequest, plan};

fn shapes() -> [(&'static str, Vec<ugv_planner::Waypoint>); 3] {
    [("square", square()), ("slalom", slalom()), ("figure eight", figure_eight())]
}

#[test]
fn plans_respect_every_limit_and_start_and_end_at_rest() {
    for (name, pts) in shapes() {
        let p = planned(TrajectoryRequest::Waypoints(path(pts)));
        let worst = worst_ratios(&p, &Limits::default(), 1e-3);
        for (what, r) in ["speed", "accel", "yaw rate", "lateral accel"].iter().zip(worst) {
            assert!(r <= 1.0, "{name}: {what} at {r:.3} of its limit");
        }
        assert!(
            worst[0] > 0.8,
            "{name}: the profile should use the speed it has ({:.2})",
            worst[0]
        );
        assert_eq!(p.sample(0.0).inputs.v, 0.0, "{name} starts at rest");
        let end = p.sample(p.duration());
        assert!(end.inputs.v.abs() < 1e-9, "{name} ends at rest: {}", end.inputs.v);
        assert_eq!(p.sample(p.duration() + 5.0).inputs.v, 0.0);
    }
}

#[test]
fn integrating_eq3_reproduces_the_planned_pose() {
    for (name, pts) in shapes() {
        let p = planned(TrajectoryRequest::Waypoints(path(pts)));
        let err = consistency_error(&p, 1e-3);
        assert!(err < 1e-6, "{name}: eq. (3) drifts {err:e} from the plan");
    }
}

#[test]
fn the_path_passes_through_every_waypoint() {
    let pts = slalom();
    let p = planned(TrajectoryRequest::Waypoints(path(pts.clone())));
    let mut next = 1;
    let dt = 1e-3;
    let mut best = f64::INFINITY;
    for k in 0..=(p.duration() / dt) as usize {
        let s = p.sample(k as f64 * dt).pose;
        let w = &pts[next];
        best = best.min((s.x - w.x_m).hypot(s.y - w.y_m));
        if p.waypoint_index(k as f64 * dt) > next {
            assert!(best < 1e-3, "waypoint {next} missed by {best}");
            next += 1;
            best = f64::INFINITY;
        }
    }
    assert_eq!(next, pts.len() - 1, "approached every waypoint in turn");
}

/// Largest jump of the curvature ωr/vr between samples `h` apart along the path (in the
/// cruise phase, where vr > 0.2).
fn curvature_jump(p: &Plan, h: f64) -> f64 {
    let kappa = |t: f64| {
        let u = p.sample(t).inputs;
        (u.v > 0.2).then(|| u.omega / u.v)
    };
    let n = (p.duration() / h) as usize;
    (0..n)
        .filter_map(|k| Some((kappa((k + 1) as f64 * h)? - kappa(k as f64 * h)?).abs()))
        .fold(0.0, f64::max)
}

#[test]
fn curvature_is_continuous() {
    for (name, pts) in shapes() {
        let p = planned(TrajectoryRequest::Waypoints(path(pts)));
        let (coarse, fine) = (curvature_jump(&p, 2e-3), curvature_jump(&p, 1e-3));
        // A jump would not shrink with the spacing; a continuous curvature halves.
        assert!(fine < 0.7 * coarse, "{name}: curvature steps {coarse:e} → {fine:e}");
        assert!(coarse / 2e-3 < 50.0, "{name}: dκ/dt up to {}", coarse / 2e-3);
    }
}

#[test]
fn headings_unwrap_over_two_turns() {
    // Two counter-clockwise laps of a 2 m circle through 8 points per lap, not closed.
    let pts: Vec<_> = (0..=16)
        .map(|k| {
            let a = core::f64::consts::TAU * k as f64 / 8.0;
            wp(2.0 * a.cos(), 2.0 * a.sin() + 0.01 * k as f64)
        })
        .collect();
    let p = planned(TrajectoryRequest::Waypoints(path(pts)));
    let (start, end) = (p.start_pose().theta, p.sample(p.duration()).pose.theta);
    // The end tangents follow the end chords: 4π less the 45° of one chord.
    let expected = 2.0 * core::f64::consts::TAU - core::f64::consts::FRAC_PI_4;
    assert!((end - start - expected).abs() < 0.05, "turned {} rad", end - start);
    let mut previous = start;
    for k in 1..=1000 {
        let theta = p.sample(p.duration() * k as f64 / 1000.0).pose.theta;
        assert!((theta - previous).abs() < 0.2, "heading jumps {previous} → {theta}");
        previous = theta;
    }
}

#[test]
fn a_loop_laps_forever_with_continuous_pose_and_heading_gain() {
    let mut req = path(square());
    req.looped = true;
    let p = planned(TrajectoryRequest::Waypoints(req));
    let Plan::Path(path_ref) = &p else { panic!("a path") };
    let Ending::Loop { start, end, heading_gain } = path_ref.ending() else { panic!("a loop") };
    assert!(
        (heading_gain - core::f64::consts::TAU).abs() < 1e-9,
        "one left turn per lap: {heading_gain}"
    );
    let period = end - start;
    for t in [start + 0.3, start + 0.5 * period] {
        let (a, b) = (p.sample(t), p.sample(t + 3.0 * period));
        assert!((a.pose.x - b.pose.x).hypot(a.pose.y - b.pose.y) < 1e-9);
        assert!((b.pose.theta - a.pose.theta - 3.0 * heading_gain).abs() < 1e-9);
        assert!((a.inputs.v - b.inputs.v).abs() < 1e-9);
    }
    // Continuous across the wrap from the end of a lap to the start of the next.
    let eps = 1e-4;
    let (before, after) = (p.sample(end - eps), p.sample(end + eps));
    assert!((before.pose.x - after.pose.x).hypot(before.pose.y - after.pose.y) < 1e-3);
    assert!(
        (before.inputs.v - after.inputs.v).abs() < 1e-2,
        "{} vs {}",
        before.inputs.v,
        after.inputs.v
    );
    assert!(p.sample(10.0 * period).inputs.v > 0.1, "still driving after ten laps");
    let worst = worst_ratios(&p, &Limits::default(), 1e-3);
    assert!(worst.iter().all(|&r| r <= 1.0), "{worst:?}");
    assert_eq!(p.waypoint_index(start + 1e-6), 1);
}

#[test]
fn speed_caps_apply_from_their_waypoint_on() {
    let mut pts: Vec<_> = (0..6).map(|k| wp(3.0 * k as f64, 0.0)).collect();
    pts[2].speed_mps = Some(0.3);
    let p = planned(TrajectoryRequest::Waypoints(path(pts)));
    let Plan::Path(_) = &p else { panic!() };
    let mut fastest_before = 0.0f64;
    let mut fastest_after = 0.0f64;
    for k in 0..=(p.duration() * 100.0) as usize {
        let s = p.sample(k as f64 / 100.0);
        if s.pose.x < 5.0 {
            fastest_before = fastest_before.max(s.inputs.v);
        } else if s.pose.x > 6.0 {
            fastest_after = fastest_after.max(s.inputs.v);
        }
    }
    assert!(fastest_before > 0.8, "{fastest_before}");
    assert!(fastest_after <= 0.3 + 1e-9, "{fastest_after}");
}

#[test]
fn start_from_current_pose_prepends_the_rover() {
    let mut req = path(vec![wp(2.0, 0.0), wp(4.0, 1.0)]);
    req.start_from_current_pose = true;
    let rover = State { x: 0.0, y: 0.5, theta: 0.3, ..State::default() };
    let p =
        plan(&TrajectoryRequest::Waypoints(req.clone()), Some(rover), &Bounds::default()).unwrap();
    let s = p.start_pose();
    assert!((s.x - rover.x).abs() < 1e-12 && (s.y - rover.y).abs() < 1e-12);
    assert!((s.theta - rover.theta).abs() < 1e-12, "leaves with the rover's heading");
    assert_eq!(p.waypoint_index(0.1), 0, "approaching the request's first point");
    let err = plan(&TrajectoryRequest::Waypoints(req), None, &Bounds::default()).unwrap_err();
    assert_eq!(err.field, "start_from_current_pose");
}

#[test]
fn a_path_from_a_moving_rover_starts_at_its_speed_within_the_limits() {
    // Straight ahead of the rover, then a bend.
    let mut req = path(vec![wp(3.0, 0.0), wp(6.0, 1.0), wp(8.0, 3.0)]);
    req.start_from_current_pose = true;
    let limits = Limits::default();
    // Forward at 0.6 m/s; faster than the 1 m/s limit; reversing.
    for (v, start) in [(0.6, 0.6), (3.0, LIMIT_MARGIN * limits.max_speed_mps), (-0.4, 0.0)] {
        let rover = State { v, ..State::default() };
        let p = plan(&TrajectoryRequest::Waypoints(req.clone()), Some(rover), &Bounds::default())
            .unwrap();
        let first = p.sample(0.0).inputs;
        assert!((first.v - start).abs() < 1e-9, "v {v}: starts at {}", first.v);
        let worst = worst_ratios(&p, &limits, 1e-3);
        assert!(worst.iter().all(|&r| r <= 1.0), "v {v}: limits {worst:?}");
        assert!(consistency_error(&p, 1e-3) < 1e-6, "v {v}: eq. (3) still holds");
    }
}

#[test]
fn continuing_paths_keep_going_straight() {
    let mut req = path(slalom());
    req.stop_at_end = false;
    let p = planned(TrajectoryRequest::Waypoints(req));
    let end = p.sample(p.duration());
    let later = p.sample(p.duration() + 2.0);
    assert!(end.inputs.v > 0.1);
    let moved = (later.pose.x - end.pose.x).hypot(later.pose.y - end.pose.y);
    assert!((moved - 2.0 * end.inputs.v).abs() < 1e-9);
}

fn random_points() -> impl Strategy<Value = Vec<(f64, f64)>> {
    prop::collection::vec((-20.0..20.0f64, -20.0..20.0f64), 2..25)
}

proptest! {
    // A fixed seed keeps CI deterministic; change it locally to explore other cases.
    #![proptest_config(ProptestConfig {
        cases: 200,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5eed_0001),
        ..ProptestConfig::default()
    })]

    /// Random waypoint sets either plan within every limit (and consistently) or return an
    /// error naming a field; never a panic.
    #[test]
    fn random_waypoints_plan_within_limits_or_fail_clearly(
        pts in random_points(),
        speed in 0.2..3.0f64,
        accel in 0.2..3.0f64,
        rate in 0.3..3.0f64,
        lateral in 0.2..3.0f64,
    ) {
        let limits = Limits {
            max_speed_mps: speed, max_accel_mps2: accel,
            max_angular_rate_radps: rate, max_lateral_accel_mps2: lateral,
            min_turn_radius_m: 0.1,
        };
        let mut req = path(pts.iter().map(|&(x, y)| wp(x, y)).collect());
        req.limits = limits;
        // An envelope wide enough for every limit drawn: this is about the planner.
        let wide = Envelope { max_speed_mps: 5.0, max_yaw_rate_radps: 5.0, max_accel_mps2: 5.0 };
        match plan(&TrajectoryRequest::Waypoints(req), None, &Bounds { envelope: wide, ..Bounds::default() }) {
            Ok(p) => {
                let worst = worst_ratios(&p, &limits, p.duration() / 4000.0);
                prop_assert!(worst.iter().all(|&r| r <= 1.0), "limits exceeded: {:?}", worst);
                prop_assert!(consistency_error(&p, 2e-3) < 1e-5);
            }
            Err(e) => prop_assert!(e.field.starts_with("points"), "unexpected field {}", e.field),
        }
    }
}
