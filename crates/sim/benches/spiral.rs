//! The paper's 50 s spiral (S3, fitted gains, improved I&I) with fixed-step RK4: at the
//! paper-style dt = 1e-4 (500 000 steps) and at dt = 2e-3, the coarsest step whose every
//! state stays within 1e-8 of a dt = 1e-5 run (see `ugv-sim accuracy`).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ugv_control::closed_loop::{ClosedLoop, LoopState};
use ugv_control::reference::{PaperReference, SpiralReading};
use ugv_control::simulate;
use ugv_control::{ControlLaw, Disturbance, Gains, Law, Vehicle};

fn spiral(c: &mut Criterion) {
    let law = ControlLaw::new(Vehicle::PAPER, Gains::FITTED, Law::ImprovedIi).expect("valid");
    let system = ClosedLoop {
        law,
        reference: PaperReference::Spiral(SpiralReading::S3),
        disturbance: Disturbance::constant([5.0; 2]),
    };
    let mut group = c.benchmark_group("spiral_50s");
    group.sample_size(10);
    for dt in [1e-4, 2e-3] {
        group.bench_function(format!("rk4_dt_{dt:e}"), |b| {
            b.iter(|| {
                simulate::run(&system, LoopState::TABLE3, black_box(dt), 50.0, |_| {})
                    .expect("valid run")
            })
        });
    }
    group.finish();
}

criterion_group!(benches, spiral);
criterion_main!(benches);
