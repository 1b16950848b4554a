//! The supervisor's watchdog on a running loop: when the simulator stops publishing state,
//! the loop faults and commands zero torque within the state timeout, and stays latched.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod support;

use std::time::Instant;

use support::*;
use ugv_gateway::handoff::Request;
use ugv_gateway::supervisor::Mode;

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
    let silenced = Instant::now();
    let faulted_after = loop {
        let t = rig.tick();
        if t.mode == Mode::Fault {
            assert_eq!(
                (t.torque.right, t.torque.left),
                (0.0, 0.0),
                "zero torque in the faulting tick"
            );
            break silenced.elapsed().as_secs_f64();
        }
        assert!(silenced.elapsed().as_secs_f64() < 1.0, "no fault after 1 s of silence");
    };
    assert!(
        (TIMEOUT_S * 0.9..TIMEOUT_S + 0.05).contains(&faulted_after),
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
