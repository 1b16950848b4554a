//! A steady-state control tick — state in, trajectory sample, dual-loop law, supervisor,
//! command out, telemetry pushed — allocates nothing (counting global allocator).

#![allow(clippy::unwrap_used)] // tests fail loudly

mod support;

use std::alloc::System;

use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use support::*;
use ugv_gateway::handoff::Request;
use ugv_gateway::supervisor::Mode;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn a_tracking_tick_does_not_allocate() {
    let mut rig = Rig::new();
    rig.submit_line();
    assert_eq!(rig.request(Request::Arm), Mode::Tracking);
    for _ in 0..100 {
        rig.tick();
    }
    let region = Region::new(GLOBAL);
    let mut last = None;
    for _ in 0..500 {
        last = Some(rig.tick());
    }
    let stats = region.change();
    let t = last.unwrap();
    assert_eq!(t.mode, Mode::Tracking);
    assert!(t.state.v > 0.2);
    assert_eq!(stats.allocations + stats.reallocations, 0, "{stats:?}");
}
