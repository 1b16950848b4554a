//! One control tick allocates nothing on the heap, for every law: counted by a global
//! allocator that wraps the system's.
#![allow(clippy::unwrap_used)] // tests fail loudly on a broken invariant

use std::alloc::System;

use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use ugv_control::closed_loop::LoopState;
use ugv_control::reference::{Generator, PaperReference, SpiralReading};
use ugv_control::{ControlLaw, Controller, Gains, Law, Vehicle};

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
fn a_tick_does_not_allocate() {
    let init = LoopState::TABLE3;
    for law in Law::EVERY {
        let mut c = Controller::new(
            ControlLaw::new(Vehicle::PAPER, Gains::FITTED, law).unwrap(),
            [10.0; 2],
        );
        let mut r = Generator::new(PaperReference::Spiral(SpiralReading::S3), 0.0, init.reference);
        // The counter is process-wide: the test harness's own threads may allocate during a
        // region (seen once under load). A tick that allocates does so in every region.
        let mut counts = Vec::with_capacity(3);
        for _ in 0..3 {
            let region = Region::new(GLOBAL);
            let mut sum = 0.0;
            for _ in 0..1000 {
                let out = c.tick(&init.plant, &r.sample(), 2e-3);
                r.advance(2e-3);
                sum += out.tau[0];
            }
            let stats = region.change();
            assert!(sum.is_finite());
            counts.push(stats.allocations + stats.reallocations);
            if counts.last() == Some(&0) {
                break;
            }
        }
        assert_eq!(counts.last(), Some(&0), "{law:?}: allocations per 1000 ticks {counts:?}");
    }
    // The counter does count: a Vec allocates.
    let region = Region::new(GLOBAL);
    let v = std::hint::black_box(vec![1.0f64; 16]);
    assert_eq!(region.change().allocations, 1);
    drop(v);
}
