//! The improved I&I law of the control core tracking planned waypoint paths in the core's
//! closed-loop simulator: a rounded square, a slalom and a figure eight.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod common;

use common::*;
use ugv_control::closed_loop::{ClosedLoop, LoopState};
use ugv_control::reference::Pose;
use ugv_control::{ControlLaw, Disturbance, Gains, Law, State, Vehicle, simulate};
use ugv_planner::TrajectoryRequest;

#[test]
fn improved_ii_tracks_planned_paths() {
    for (name, pts) in
        [("square", square()), ("slalom", slalom()), ("figure eight", figure_eight())]
    {
        let last = *pts.last().unwrap();
        let plan = planned(TrajectoryRequest::Waypoints(path(pts)));
        let start = plan.start_pose();
        let sys = ClosedLoop {
            law: ControlLaw::new(Vehicle::PAPER, Gains::FITTED, Law::ImprovedIi).unwrap(),
            reference: |t: f64| plan.sample(t).inputs,
            disturbance: Disturbance::constant([5.0, 5.0]),
        };
        // The rover starts 3 cm off the start, turned by 0.05 rad, its estimates at 10 N·m
        // against a true 5 (the path is planned from where the rover is, within a few cm).
        let initial = LoopState {
            plant: State {
                x: start.x - 0.03,
                y: start.y + 0.02,
                theta: start.theta + 0.05,
                v: 0.0,
                omega: 0.0,
            },
            reference: Pose { ..start },
            adaptive: [10.0, 10.0],
        };
        let mut worst_after_5 = 0.0f64;
        let end = simulate::run(&sys, initial, 1e-3, plan.duration() + 3.0, |s| {
            if s.t >= 5.0 {
                let k = &s.output.kinematic;
                worst_after_5 = worst_after_5.max(k.xe.abs().max(k.ye.abs()));
            }
        })
        .unwrap();
        let miss = (end.plant.x - last.x_m).hypot(end.plant.y - last.y_m);
        assert!(miss < 0.01, "{name}: stopped {miss} m from the last waypoint");
        assert!(worst_after_5 < 5e-3, "{name}: |xe|, |ye| up to {worst_after_5} m after 5 s");
        eprintln!(
            "{name}: final miss {miss:.2e} m, max |xe|, |ye| after 5 s {worst_after_5:.2e} m"
        );
    }
}
