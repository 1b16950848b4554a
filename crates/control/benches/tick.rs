//! One control tick per law (kinematic loop + dynamic loop + Euler adaptation), and one
//! evaluation of the closed-loop vector field (the cost unit of the simulator).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ugv_control::closed_loop::{ClosedLoop, LoopState};
use ugv_control::reference::{Generator, PaperReference, SpiralReading};
use ugv_control::{ControlLaw, Controller, Disturbance, Gains, Law, Vehicle};

const SPIRAL: PaperReference = PaperReference::Spiral(SpiralReading::S3);

fn tick(c: &mut Criterion) {
    let init = LoopState::TABLE3;
    let sample = Generator::new(SPIRAL, 3.0, init.reference).sample();
    for law in Law::ALL {
        let control = ControlLaw::new(Vehicle::PAPER, Gains::FITTED, law).expect("valid gains");
        let mut controller = Controller::new(control, init.adaptive);
        c.bench_function(&format!("tick/{}", law.name()), |b| {
            b.iter(|| controller.tick(black_box(&init.plant), black_box(&sample), 2e-3))
        });
    }
    let control = ControlLaw::new(Vehicle::PAPER, Gains::FITTED, Law::ImprovedIi).expect("valid");
    let system = ClosedLoop {
        law: control,
        reference: SPIRAL,
        disturbance: Disturbance::constant([5.0; 2]),
    };
    let y = init.to_array();
    c.bench_function("closed_loop_rate/improved-ii", |b| {
        b.iter(|| system.evaluate(black_box(3.0), black_box(&y)))
    });
}

criterion_group!(benches, tick);
criterion_main!(benches);
