//! The supervisor's watchdog on a running loop: when the simulator stops publishing state,
//! the loop faults and commands zero torque within the state timeout, and stays latched.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod support;

use std::time::Instant;

use support::*;
use ugv_gateway::core::handoff::Request;
use ugv_gateway::core::supervisor::Mode;

#[test]
fn stale_state_faults_with_zero_torque_within_the_timeout() {
    let mut rig = Rig::new();
    rig.submit_line();
    assert_eq!(rig.request(Request::Arm), Mode::Tracking);
    let mut t = rig.tick();
    for _ in 0..300 {
        t = rig.tick();
    }
    assert_eq!(t.mode, Mode::Tracking);
    assert!(t.state.v > 0.3, "moving: {}", t.state.v);
    assert!(t.torque.right.abs() + t.torque.left.abs() > 0.0);

    rig.sim.set_publishing(false);
    let silenced = rig.now();
    let faulted_after = loop {
        let t = rig.tick();
        let after = rig.now().duration_since(silenced).as_secs_f64();
        if t.mode == Mode::Fault {
            assert_eq!(
                (t.torque.right, t.torque.left),
                (0.0, 0.0),
                "zero torque in the faulting tick"
            );
            break after;
        }
        assert!(after < 1.0, "no fault after 1 s of silence");
    };
    // Synthetic time: the first tick past the timeout (one 2 ms period, the last sample up
    // to one 1 ms plant step older than the silencing tick).
    assert!(
        (TIMEOUT_S - 0.001..=TIMEOUT_S + 0.002).contains(&faulted_after),
        "faulted after {faulted_after} s"
    );
    assert!(!rig.sim.armed(), "the back end was disarmed");

    rig.sim.set_publishing(true);
    for _ in 0..50 {
        let t = rig.tick();
        assert_eq!(t.mode, Mode::Fault, "latched until reset");
        assert_eq!((t.torque.right, t.torque.left), (0.0, 0.0));
    }
    assert_eq!(rig.request(Request::Reset), Mode::Disarmed);
    assert_eq!(rig.request(Request::Arm), Mode::Armed);
}

/// A back end whose state turns to NaN after a while, to exercise the NaN guard.
struct Poisoned {
    calls: u32,
    armed: std::sync::Arc<std::sync::atomic::AtomicBool>,
    last: std::sync::Arc<ugv_backend::Lock<ugv_control::WheelTorques>>,
}

impl ugv_backend::Backend for Poisoned {
    fn name(&self) -> &'static str {
        "poisoned"
    }
    fn latest_state(&mut self) -> Option<ugv_backend::StateSample> {
        self.calls += 1;
        let v = if self.calls > 100 { f64::NAN } else { 0.1 };
        Some(ugv_backend::StateSample {
            stamp: Instant::now(),
            state: ugv_control::State { v, ..Default::default() },
        })
    }
    fn command(&mut self, command: ugv_backend::Command) {
        *self.last.lock() = command.torques;
    }
    fn arm(&mut self) -> Result<(), ugv_backend::Fault> {
        self.armed.store(true, std::sync::atomic::Ordering::Release);
        Ok(())
    }
    fn disarm(&mut self) {
        self.armed.store(false, std::sync::atomic::Ordering::Release);
    }
    fn fault(&self) -> Option<ugv_backend::Fault> {
        None
    }
    fn reset(&mut self) {}
}

#[test]
fn a_nan_in_the_state_faults_with_zero_torque() {
    let armed = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let last = std::sync::Arc::new(ugv_backend::Lock::new(ugv_control::WheelTorques {
        right: 1.0,
        left: 1.0,
    }));
    let backend = Poisoned { calls: 0, armed: armed.clone(), last: last.clone() };
    let shared = ugv_gateway::core::handoff::Shared::new();
    let mut control = ugv_gateway::core::runtime::ControlLoop::new(
        Box::new(backend),
        settings(),
        shared.clone(),
        Instant::now(),
    );
    let (tx, _rx) = tokio::sync::oneshot::channel();
    assert!(shared.inbox.push(Request::Arm(tx)).is_ok());
    let mut mode = Mode::Disarmed;
    let mut nonzero_while_armed = false;
    for _ in 0..200 {
        control.tick(Instant::now());
        while let Some(t) = shared.telemetry.pop() {
            mode = t.mode;
            nonzero_while_armed |= t.mode == Mode::Armed && t.torque.right != 0.0;
            // What GET /v1/state and the SSE stream would say: numbers, never null.
            let mut report =
                serde_json::to_value(ugv_gateway::service::telemetry::StateReport::from(&t))
                    .unwrap();
            // Null only where the schema says so: no latch yet, no autopilot mode, no
            // wheel-friction law.
            let fields = report.as_object_mut().unwrap();
            for optional in ["latched", "vehicle_mode", "wheel_friction"] {
                fields.remove(optional);
            }
            let text = report.to_string();
            assert!(!text.contains("null"), "a non-number in the state report: {text}");
        }
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    assert!(nonzero_while_armed, "the loop drove before the NaN");
    assert_eq!(mode, Mode::Fault);
    assert_eq!(*last.lock(), ugv_control::WheelTorques { right: 0.0, left: 0.0 });
    assert!(!armed.load(std::sync::atomic::Ordering::Acquire), "disarmed on the NaN");
}

/// The adaptive estimates restart from `initial_estimate` on every arm (and every fault):
/// nothing learnt, or wound up, in one run carries into the next.
#[test]
fn the_estimates_restart_from_their_initial_value_at_every_arm() {
    let mut rig = Rig::new();
    rig.submit_line();
    assert_eq!(rig.request(Request::Arm), Mode::Tracking);
    let mut t = rig.tick();
    for _ in 0..1500 {
        t = rig.tick();
    }
    let learnt = t.output.estimate;
    assert!(learnt.iter().all(|e| (e - 10.0).abs() > 1.0), "the estimates moved: {learnt:?}");
    assert_eq!(rig.request(Request::Disarm), Mode::Disarmed);
    // At rest (the disarmed simulator brakes), where the estimate's state-dependent part
    // (eq. 13) is zero and it shows its integrator alone.
    while rig.tick().state.v.abs() > 1e-4 {}
    // Armed, holding its pose (the line's start is behind it now: it is not taken up again).
    assert_eq!(rig.request(Request::Arm), Mode::Armed);
    let fresh = rig.tick().output.estimate;
    assert!(fresh.iter().all(|e| (e - 10.0).abs() < 0.1), "from the initial 10 N·m: {fresh:?}");
}
