//! The paper's 50 s spiral (S3, fitted gains, improved I&I): fixed-step RK4 at the
//! paper-style dt = 1e-4 (500 000 steps) and at dt = 5e-4, the coarsest step whose every
//! state stays within 1e-8 of a dt = 1e-5 run, and Dormand–Prince at rtol = atol = 1e-10
//! (within 1e-9 of it; see `ugv-sim accuracy`).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ugv_control::simulate;
use ugv_sim::accuracy::dopri5_samples;
use ugv_sim::scenario::Scenario;

fn spiral(c: &mut Criterion) {
    let s = Scenario::preset("fitted").expect("shipped preset");
    let system = s.closed_loop().expect("valid");
    let init = s.initial_state();
    let mut group = c.benchmark_group("spiral_50s");
    group.sample_size(10);
    for dt in [1e-4, 5e-4] {
        group.bench_function(format!("rk4_dt_{dt:e}"), |b| {
            b.iter(|| simulate::run(&system, init, black_box(dt), 50.0, |_| {}).expect("valid"))
        });
    }
    group.bench_function("dopri5_tol_1e-10", |b| {
        b.iter(|| dopri5_samples(&system, init, black_box(1e-10), 50.0).expect("valid"))
    });
    group.finish();
}

criterion_group!(benches, spiral);
criterion_main!(benches);
