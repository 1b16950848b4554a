//! A steady-state control tick — state in, trajectory sample, dual-loop law, supervisor,
//! command out, telemetry pushed — allocates nothing (counting global allocator) and takes
//! no lock (`ugv_backend::Lock` counts them; clippy forbids any other mutex), nor does one
//! that applies or refuses a parameter change.

#![allow(clippy::unwrap_used)] // tests fail loudly

mod support;

use std::alloc::System;

use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use support::*;
use tokio::sync::oneshot;
use ugv_gateway::core::handoff::Request;
use ugv_gateway::core::supervisor::Mode;
use ugv_gateway::core::tunables::{RetuneError, Tunables};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// The counter is global: one test counts at a time.
static COUNTING: ugv_backend::Lock<()> = ugv_backend::Lock::new(());

#[test]
fn a_tracking_tick_does_not_allocate_or_lock() {
    let _alone = COUNTING.lock();
    let mut rig = Rig::new();
    rig.submit_line();
    assert_eq!(rig.request(Request::Arm), Mode::Tracking);
    for _ in 0..100 {
        rig.tick();
    }
    let region = Region::new(GLOBAL);
    let locks = ugv_backend::locks_taken();
    let mut last = None;
    for _ in 0..500 {
        last = Some(rig.tick());
    }
    let stats = region.change();
    let t = last.unwrap();
    assert_eq!(t.mode, Mode::Tracking);
    assert!(t.state.v > 0.2);
    assert_eq!(stats.allocations + stats.reallocations, 0, "{stats:?}");
    assert_eq!(ugv_backend::locks_taken(), locks, "locks taken by the ticks");
}

#[test]
fn a_parameter_change_is_applied_and_a_refusal_answered_within_ticks_that_do_not_allocate() {
    let _alone = COUNTING.lock();
    let mut rig = Rig::new();
    rig.submit_line();
    assert_eq!(rig.request(Request::Arm), Mode::Tracking);
    for _ in 0..100 {
        rig.tick();
    }
    let s = settings();
    let now = Tunables {
        gains: *s.law.gains(),
        max_wheel_torque_nm: s.max_wheel_torque_nm,
        max_torque_slew_nm_per_s: s.max_torque_slew_nm_per_s,
        teleop: s.teleop,
        path_speed_mps: s.path_speed_mps,
    };
    let mut step = now;
    step.gains.k1 *= 1.5;
    let mut leap = now;
    leap.gains.k1 *= 10.0;
    // The replies' channels are made before counting, as the async side makes them.
    let (taken, mut taken_answer) = oneshot::channel();
    let (refused, mut refused_answer) = oneshot::channel();
    let region = Region::new(GLOBAL);
    let locks = ugv_backend::locks_taken();
    assert!(rig.shared.inbox.push(Request::Retune { tunables: step, reply: taken }).is_ok());
    assert!(rig.shared.inbox.push(Request::Retune { tunables: leap, reply: refused }).is_ok());
    let mut last = None;
    for _ in 0..50 {
        last = Some(rig.tick());
    }
    let stats = region.change();
    assert!(taken_answer.try_recv().unwrap().is_ok(), "a ×1.5 step is taken while tracking");
    let refusal = refused_answer.try_recv().unwrap();
    assert!(matches!(refusal, Err(RetuneError::Unsafe { name: "K1", .. })), "{refusal:?}");
    let t = last.unwrap();
    assert_eq!((t.mode, t.param_changes), (Mode::Tracking, 1));
    assert_eq!(stats.allocations + stats.reallocations, 0, "{stats:?}");
    assert_eq!(ugv_backend::locks_taken(), locks, "locks taken by the ticks");
}
