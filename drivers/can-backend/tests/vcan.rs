//! The CAN back end on real kernel SocketCAN (vcan0): its tick path — `latest_state`,
//! `command` (two torque frames written to the socket), `fault` and `counters` — takes no
//! lock and allocates nothing, and its receive task allocates nothing either while our own
//! frames stream past it (a counting global allocator over every thread), with its wire tap
//! on and full. Run by `tests/vcan/run.sh`, which sets `UGV_VCAN`; plain `cargo test` skips
//! it as ignored.

#![allow(clippy::unwrap_used)] // tests fail loudly

use std::alloc::System;
use std::time::Duration;

use stats_alloc::{INSTRUMENTED_SYSTEM, Region, StatsAlloc};
use ugv_backend::{Backend, Command, WireFrame, WireTap};
use ugv_can_backend::{CanBackend, CanSettings, Geometry, OdriveDrives};
use ugv_control::WheelTorques;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

#[test]
#[ignore = "needs vcan: run tests/vcan/run.sh"]
fn the_tick_path_and_the_receive_task_do_not_allocate() {
    let iface = std::env::var("UGV_VCAN").expect("UGV_VCAN");
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build().unwrap();
    let (tap, inbox) = WireTap::bounded(256);
    let settings = CanSettings {
        iface,
        nodes: [1, 0],
        geometry: Geometry {
            wheel_radius_m: 0.127,
            half_wheelbase_m: 0.25,
            gear_ratio: 1.0,
            direction: [1.0, 1.0],
        },
        max_motor_torque_nm: 100.0,
        feedback_timeout_s: 10.0,
    };
    let drives = OdriveDrives::new(&settings, std::time::Instant::now());
    let mut backend = CanBackend::open(drives, settings, runtime.handle(), tap).unwrap();
    let tick = |b: &mut CanBackend<OdriveDrives>, i: u32| {
        let _ = b.latest_state();
        b.command(Command::torque(WheelTorques { right: f64::from(i % 7), left: -1.0 }));
        let _ = b.fault();
        let _ = b.counters();
    };
    // Warm up: the runtime's workers, timers and the socket reach their steady state.
    for i in 0..500 {
        tick(&mut backend, i);
        std::thread::sleep(Duration::from_millis(1));
    }
    let region = Region::new(GLOBAL);
    let locks = ugv_backend::locks_taken();
    for i in 0..2000 {
        tick(&mut backend, i);
        std::thread::sleep(Duration::from_millis(1));
    }
    let stats = region.change();
    assert_eq!(ugv_backend::locks_taken() - locks, 0, "locks taken by 2000 ticks");
    assert_eq!(stats.allocations + stats.reallocations, 0, "{stats:?}");
    assert!(backend.fault().is_none_or(|f| !f.fatal), "{:?}", backend.fault());
    // The tap saw our torque frames (node 1's Set_Input_Torque, 0x2E) and turned the rest
    // away without allocating. (Its receive task stopped first: draining a queue it still
    // fills would read more than the queue holds.)
    drop(backend);
    std::thread::sleep(Duration::from_millis(200)); // the abort reaches the task on its runtime
    let torque = |f: &WireFrame| matches!(f, WireFrame::Can { id: 0x2E, len: 4, .. });
    let recorded: Vec<_> = std::iter::from_fn(|| inbox.next()).collect();
    assert_eq!(recorded.len(), 256);
    assert!(recorded.iter().any(|r| torque(&r.frame)), "{:?}", &recorded[..4]);
    assert!(inbox.take_missed() > 1000);
}
