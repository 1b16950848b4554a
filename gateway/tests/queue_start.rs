//! The last guard of the queue, on a synthetic clock: the service refuses a queued path that
//! does not start where the one before it ends, but the rover may still be elsewhere when
//! its turn comes (pushed, or driven off by hand). Then the control loop drops it and holds
//! (`Finished`, reason `StartTooFar`) instead of sprinting to its start. The loop is ticked
//! by hand over a scripted back end whose rover stays where it started.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod support;

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::oneshot;
use ugv_backend::StateSample;
use ugv_control::State;
use ugv_gateway::core::handoff::{Request, Shared};
use ugv_gateway::core::runtime::ControlLoop;
use ugv_gateway::core::supervisor::{Mode, Reason};
use ugv_planner::{Bounds, TrajectoryRequest};

fn planned(json: &str) -> Arc<ugv_planner::Plan> {
    let request: TrajectoryRequest = serde_json::from_str(json).unwrap();
    Arc::new(ugv_planner::plan(&request, Some(State::default()), &Bounds::default()).unwrap())
}

fn send(shared: &Shared, request: Request) {
    assert!(shared.inbox.push(request).is_ok());
}

#[test]
fn a_queued_path_whose_start_the_rover_is_far_from_is_dropped_and_the_rover_holds() {
    let backend = support::Scripted::default();
    let state = backend.state.clone();
    let shared = Shared::new();
    let t0 = Instant::now();
    let mut control = ControlLoop::new(Box::new(backend), support::settings(), shared.clone(), t0);
    let at = |ms: u64| t0 + Duration::from_millis(ms);
    *state.lock() = Some(StateSample { stamp: t0, state: State::default() });
    control.tick(t0);
    // 0.2 m east, then a path that starts 0.4 m on from there: where the first one ends, as
    // the service checks; but this rover never moves, so it is 0.6 m from that start.
    let first = planned(
        r#"{"kind": "waypoints", "points": [{"x_m": 0, "y_m": 0}, {"x_m": 0.2, "y_m": 0}]}"#,
    );
    let second = planned(
        r#"{"kind": "waypoints", "points": [{"x_m": 0.6, "y_m": 0}, {"x_m": 1.5, "y_m": 0}]}"#,
    );
    let (reply, _first) = oneshot::channel();
    send(&shared, Request::Submit { id: 1, plan: first.clone(), queue: false, reply });
    let (reply, _second) = oneshot::channel();
    send(&shared, Request::Submit { id: 2, plan: second, queue: true, reply });
    let (reply, mut armed) = oneshot::channel();
    send(&shared, Request::Arm(reply));
    let mut last = None;
    let end_ms = (first.duration() * 1e3) as u64 + 200;
    for ms in (2..end_ms).step_by(2) {
        *state.lock() = Some(StateSample { stamp: at(ms), state: State::default() });
        control.tick(at(ms));
        while let Some(t) = shared.telemetry.pop() {
            last = Some(t);
        }
    }
    assert_eq!(armed.try_recv().unwrap().unwrap().mode, Mode::Tracking);
    let t = last.unwrap();
    assert_eq!((t.mode, t.trajectory_id, t.queued), (Mode::Finished, 0, 0), "{t:?}");
    assert!(t.latched.is_none(), "a drop, not a fault: {t:?}");
    let transition = std::iter::from_fn(|| shared.transitions.pop()).last().unwrap();
    assert_eq!((transition.to, transition.reason), (Mode::Finished, Reason::StartTooFar));
    let held = t.reference;
    assert!((held.pose.x - 0.2).abs() < 1e-6 && held.inputs.v == 0.0, "holds: {held:?}");
}
