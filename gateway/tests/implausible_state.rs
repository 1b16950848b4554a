//! A state the vehicle cannot have reached faults at once, on a synthetic clock: the control
//! loop ticked by hand over a scripted back end whose state the test writes. The case:
//! armed and holding at rest, the reported position jumps 20 m; and a timestamp older than
//! the last.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod support;

use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::oneshot;
use ugv_backend::{Lock, StateSample};
use ugv_control::State;
use ugv_gateway::core::handoff::{Request, Shared};
use ugv_gateway::core::runtime::ControlLoop;
use ugv_gateway::core::supervisor::{Mode, Reason};

fn armed_at_rest() -> (ControlLoop, Arc<Shared>, Arc<Lock<Option<StateSample>>>, Instant) {
    let backend = support::Scripted::default();
    let state = backend.state.clone();
    let shared = Shared::new();
    let t0 = Instant::now();
    let mut control = ControlLoop::new(Box::new(backend), support::settings(), shared.clone(), t0);
    *state.lock() = Some(StateSample { stamp: t0, state: State::default() });
    control.tick(t0);
    let (tx, mut rx) = oneshot::channel();
    assert!(shared.inbox.push(Request::Arm(tx)).is_ok());
    control.tick(t0 + Duration::from_millis(2));
    assert_eq!(rx.try_recv().unwrap().unwrap().mode, Mode::Armed);
    // Ten samples at rest, 10 ms apart: nothing is wrong.
    for k in 1..=10 {
        let at = t0 + Duration::from_millis(10 * k);
        *state.lock() = Some(StateSample { stamp: at, state: State::default() });
        control.tick(at);
    }
    (control, shared, state, t0 + Duration::from_millis(100))
}

fn last_transition(shared: &Shared) -> Option<(Mode, Reason)> {
    let mut last = None;
    while let Some(t) = shared.transitions.pop() {
        last = Some((t.to, t.reason));
    }
    last
}

#[test]
fn a_pose_that_jumps_20_m_faults_on_the_sample_that_carries_it() {
    let (mut control, shared, state, t) = armed_at_rest();
    let _ = last_transition(&shared);
    let at = t + Duration::from_millis(10);
    let jumped = State { x: 20.0, ..State::default() };
    *state.lock() = Some(StateSample { stamp: at, state: jumped });
    control.tick(at);
    assert_eq!(last_transition(&shared), Some((Mode::Fault, Reason::ImplausibleState)));
}

#[test]
fn a_sample_older_than_the_last_faults() {
    let (mut control, shared, state, t) = armed_at_rest();
    let _ = last_transition(&shared);
    *state.lock() =
        Some(StateSample { stamp: t - Duration::from_millis(50), state: State::default() });
    control.tick(t + Duration::from_millis(10));
    assert_eq!(last_transition(&shared), Some((Mode::Fault, Reason::ImplausibleState)));
}

#[test]
fn a_rover_that_really_moves_fast_is_not_implausible() {
    let (mut control, shared, state, t) = armed_at_rest();
    let _ = last_transition(&shared);
    // 3 m/s, reported as such: 3 cm in 10 ms is what it said it does.
    for k in 1..=5 {
        let at = t + Duration::from_millis(10 * k);
        let moving = State { x: 0.03 * k as f64, v: 3.0, ..State::default() };
        *state.lock() = Some(StateSample { stamp: at, state: moving });
        control.tick(at);
    }
    assert_ne!(last_transition(&shared).map(|t| t.1), Some(Reason::ImplausibleState));
}
