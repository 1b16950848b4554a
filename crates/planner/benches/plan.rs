//! Planning a 1 000-waypoint path (a meandering walk with 2–4 m legs) and sampling the
//! resulting reference at one instant.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ugv_planner::request::Limits;
use ugv_planner::{Bounds, TrajectoryRequest, Waypoint, WaypointPath, plan};

fn meander(n: usize) -> Vec<Waypoint> {
    let mut heading: f64 = 0.0;
    let (mut x, mut y) = (0.0, 0.0);
    (0..n)
        .map(|k| {
            let p = Waypoint { x_m: x, y_m: y, heading_rad: None, speed_mps: None };
            // A deterministic wander: turns of up to ±60° between legs of 2–4 m.
            heading += 1.0 * ((k as f64 * 0.7).sin());
            let leg = 3.0 + (k as f64 * 1.3).cos();
            x += leg * heading.cos();
            y += leg * heading.sin();
            p
        })
        .collect()
}

fn planning(c: &mut Criterion) {
    let request = TrajectoryRequest::Waypoints(WaypointPath {
        points: meander(1000),
        limits: Limits::default(),
        stop_at_end: true,
        looped: false,
        start_from_current_pose: false,
    });
    let bounds = Bounds::default();
    c.bench_function("plan/1000_waypoints", |b| {
        b.iter(|| plan(black_box(&request), None, &bounds).expect("plannable"))
    });
    let p = plan(&request, None, &bounds).expect("plannable");
    let mid = p.duration() * 0.37;
    c.bench_function("plan/sample", |b| b.iter(|| p.sample(black_box(mid))));
}

criterion_group!(benches, planning);
criterion_main!(benches);
