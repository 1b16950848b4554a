//! Structured fuzzing of the CAN side (proptest, seeded; failures are kept in
//! `proptest-regressions/`): frames shaped like the drives' own — ODrive heartbeats and
//! encoder estimates, CiA 402 TPDOs, heartbeats, EMCYs and SDO answers for our nodes, every
//! field arbitrary (NaN and infinities included) — mixed with frames of any id and length,
//! at arbitrary intervals, into the decoders and both drive machines. Nothing panics, no
//! decoded speed is non-finite, and no torque goes out unless the machine is armed and
//! says it drives.

#![allow(clippy::unwrap_used)] // tests fail loudly

use std::time::{Duration, Instant};

use embedded_can::{ExtendedId, Frame as _, StandardId};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use socketcan::CanFrame;
use ugv_can_backend::{
    CanSettings, CanopenDrives, CanopenSettings, Drives, Geometry, OdriveDrives, SetpointEncoder,
};
use ugv_cia402::emulated::EmulatedDrive;
use ugv_cia402::pdo::Rpdo1;
use ugv_odrive_can::odrive::{Command, ODrive, decode_command};
use ugv_odrive_can::{AxisFeedback, DriveProtocol};

const NODES: [u8; 2] = [3, 4];

fn config() -> Config {
    Config { cases: 400, rng_seed: RngSeed::Fixed(0x5eed_ca11), ..Config::default() }
}

fn settings() -> CanSettings {
    CanSettings {
        iface: "fuzz".into(),
        nodes: NODES,
        geometry: Geometry {
            wheel_radius_m: 0.1,
            half_wheelbase_m: 0.25,
            gear_ratio: 1.0,
            direction: [1.0, 1.0],
        },
        max_motor_torque_nm: 15.0,
        feedback_timeout_s: 0.35,
    }
}

fn standard(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(StandardId::new(id & 0x7FF).unwrap(), data).unwrap()
}

/// Any frame: a standard or extended id, 0–8 bytes.
fn any_frame() -> impl Strategy<Value = CanFrame> {
    let data = || prop::collection::vec(any::<u8>(), 0..=8);
    prop_oneof![
        (0u16..0x800, data()).prop_map(|(id, d)| standard(id, &d)),
        (0u32..0x2000_0000, data()).prop_map(|(id, d)| CanFrame::new(
            ExtendedId::new(id).unwrap(),
            &d
        )
        .unwrap()),
    ]
}

/// ODrive's feedback for our nodes, every field arbitrary, and anything else.
fn odrive_frame() -> impl Strategy<Value = CanFrame> {
    let node = prop::sample::select(NODES.to_vec());
    prop_oneof![
        2 => (node.clone(), prop_oneof![4 => Just(0u32), 1 => any::<u32>()],
              prop_oneof![3 => Just(8u8), 1 => Just(1u8), 1 => any::<u8>()])
            .prop_map(|(n, error, state)| ODrive::heartbeat(n, error, state)),
        3 => (node, any::<f32>(), prop_oneof![-5.0f32..5.0, any::<f32>()])
            .prop_map(|(n, pos, vel)| ODrive::encoder_estimates(n, pos, vel)),
        1 => any_frame(),
    ]
}

/// CiA 402 traffic for our nodes (TPDO1, TPDO2, heartbeat, EMCY, SDO answer), arbitrary
/// bytes, and anything else.
fn canopen_frame() -> impl Strategy<Value = CanFrame> {
    let node = prop::sample::select(NODES.to_vec());
    let function = prop::sample::select(vec![0x180u16, 0x280, 0x700, 0x080, 0x580]);
    prop_oneof![
        4 => (function, node, prop::collection::vec(any::<u8>(), 0..=8))
            .prop_map(|(f, n, d)| standard(f + u16::from(n), &d)),
        1 => any_frame(),
    ]
}

/// Steps of (ms since the last, maybe a frame), with an arm somewhere.
type Steps = (Vec<(u64, Option<CanFrame>)>, usize);

fn steps(frame: impl Strategy<Value = CanFrame>) -> impl Strategy<Value = Steps> {
    let step = (0u64..20, prop::option::weighted(0.4, frame));
    (prop::collection::vec(step, 1..400), 0usize..200)
}

/// Two emulated CiA 402 drives on the bus with the master (none for ODrive: there the
/// fuzzed frames are the drives).
struct Bus(Option<[EmulatedDrive; 2]>);

impl Bus {
    /// Puts `frames` on the bus; what the drives answer reaches `d` (and the drives) in turn.
    fn deliver<D: Drives>(&mut self, d: &mut D, now: Instant, secs: f64, frames: Vec<CanFrame>) {
        let mut queue = std::collections::VecDeque::from(frames);
        while let Some(f) = queue.pop_front() {
            let answer = d.on_frame(now, now, &f);
            queue.extend(answer.send.iter().copied());
            for drive in self.0.iter_mut().flatten() {
                drive.receive(secs, &f, &mut |r| queue.push_back(r));
            }
        }
    }

    fn poll(&mut self, secs: f64) -> Vec<CanFrame> {
        let mut out = Vec::new();
        for drive in self.0.iter_mut().flatten() {
            drive.poll(secs, &mut |f| out.push(f));
        }
        out
    }
}

/// What the fuzzing found: torques sent while the machine did not say it drives, and how
/// many nonzero torques it sent while it did (the property is only worth something if the
/// machine drives now and then).
#[derive(Debug, Default)]
struct Found {
    unsanctioned: Vec<f32>,
    driven: usize,
}

/// Feeds `steps` to `d` on `bus` (armed at step `arm_at`), a tick of 5 N·m per wheel after
/// each; every torque sent is finite and at most `max`.
fn run<D: Drives>(
    mut d: D,
    mut bus: Bus,
    (steps, arm_at): &Steps,
    (torque_of, max): (impl Fn(&CanFrame) -> Option<f32>, f32),
) -> Found {
    let t0 = Instant::now();
    let mut now = t0;
    let mut found = Found::default();
    let mut encoder = d.encoder(now);
    let opened = d.open(now).iter().copied().collect();
    bus.deliver(&mut d, now, 0.0, opened);
    for (k, (ms, frame)) in steps.iter().enumerate() {
        now += Duration::from_millis(*ms);
        let secs = (now - t0).as_secs_f64();
        if k == *arm_at {
            let _ = d.arm(now);
        }
        let mut frames = bus.poll(secs);
        frames.extend(frame.iter().copied());
        frames.extend(d.poll(now).send.iter().copied());
        bus.deliver(&mut d, now, secs, frames);
        let driving = d.driving();
        let out: Vec<CanFrame> =
            encoder.frames(now, d.plan(), [5.0, -5.0]).iter().copied().collect();
        for f in &out {
            match torque_of(f) {
                Some(t) if t != 0.0 && !driving => found.unsanctioned.push(t),
                Some(t) => {
                    assert!(t.is_finite() && t.abs() <= max, "torque {t}");
                    found.driven += usize::from(t != 0.0);
                }
                None => {}
            }
        }
        bus.deliver(&mut d, now, secs, out);
    }
    found
}

/// The ODrive machine fed `steps` (the fuzzed frames are the drives).
fn odrive(steps: &Steps) -> Found {
    let d = OdriveDrives::new(&settings(), Instant::now());
    let torque = |f: &CanFrame| match decode_command(f) {
        Ok((_, Command::SetInputTorque(t))) => Some(t),
        _ => None,
    };
    run(d, Bus(None), steps, (torque, 15.0))
}

/// The CiA 402 machine fed `steps` beside two emulated drives; target torques are per mille
/// of whatever rated torque the (fuzzed) SDO answers claimed.
fn canopen(steps: &Steps) -> Found {
    let canopen = CanopenSettings {
        master_node: 0x7F,
        heartbeat_ms: 50,
        drive_consumer_ms: 200,
        drive_heartbeat_ms: 50,
    };
    let d = CanopenDrives::new(&settings(), canopen, Instant::now());
    let torque = |f: &CanFrame| Rpdo1::decode(f).ok().map(|(_, r)| f32::from(r.target_torque));
    run(d, Bus(Some(NODES.map(EmulatedDrive::new))), steps, (torque, f32::from(i16::MAX)))
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn odrive_feedback_decodes_to_finite_values_or_an_error(frame in odrive_frame()) {
        if let Ok(AxisFeedback::Motion { vel_rev_s, .. }) = ODrive.decode(&frame) {
            prop_assert!(vel_rev_s.is_finite());
        }
        let _ = decode_command(&frame);
    }

    #[test]
    fn canopen_frames_decode_or_are_refused(frame in canopen_frame()) {
        let _ = ugv_cia402::pdo::Tpdo1::decode(&frame);
        let _ = ugv_cia402::pdo::Tpdo2::decode(&frame);
        let _ = ugv_cia402::pdo::Rpdo1::decode(&frame);
        let _ = ugv_cia402::emcy::Emcy::decode(&frame);
        let _ = ugv_cia402::nmt::NmtState::decode(&frame);
        let _ = ugv_cia402::nmt::NmtCommand::decode(&frame);
        let _ = ugv_cia402::sdo::SdoResponse::decode(&frame);
        let _ = ugv_cia402::sdo::SdoRequest::decode(&frame);
        prop_assert!(frame.dlc() <= 8);
    }

    #[test]
    fn odrive_drives_send_torque_only_while_they_drive(steps in steps(odrive_frame())) {
        let found = odrive(&steps);
        prop_assert!(found.unsanctioned.is_empty(), "torque while not driving: {found:?}");
    }

    #[test]
    fn canopen_drives_send_torque_only_while_they_drive(steps in steps(canopen_frame())) {
        let found = canopen(&steps);
        prop_assert!(found.unsanctioned.is_empty(), "target torque while not driving: {found:?}");
    }
}

/// A fuzzer whose machines never drive would prove nothing about torque: the same cases,
/// counted.
#[test]
fn the_fuzzed_machines_drive_in_some_cases() {
    let driven = [0, 1].map(|_| std::cell::Cell::new(0));
    for (n, machine, frames) in [
        (0, odrive as fn(&Steps) -> Found, odrive_frame().boxed()),
        (1, canopen, canopen_frame().boxed()),
    ] {
        proptest::test_runner::TestRunner::new(config())
            .run(&steps(frames), |s| {
                driven[n].set(driven[n].get() + usize::from(machine(&s).driven > 0));
                Ok(())
            })
            .unwrap();
    }
    let driven = driven.map(std::cell::Cell::into_inner);
    let cases = config().cases;
    println!("fuzz: cases that drove: ODrive {}, CiA 402 {} (of {cases})", driven[0], driven[1]);
    assert!(driven.iter().all(|n| *n > 0), "{driven:?}");
}
