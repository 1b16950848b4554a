//! Encode and decode throughput of the MAVLink 2 messages the gateway uses: ODOMETRY in,
//! SET_ACTUATOR_CONTROL_TARGET / SET_POSITION_TARGET_LOCAL_NED out, HEARTBEAT, unsigned and
//! signed, plus the frame conversion of ODOMETRY to the core's state.
//!
//! `cargo bench -p ugv-mavlink --bench codec`

#![allow(clippy::unwrap_used)] // a benchmark fails loudly

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage};
use mavlink::{MavHeader, MavlinkVersion, SigningConfig, SigningData};
use ugv_backend::Command;
use ugv_control::{State, WheelTorques};
use ugv_mavlink::frames::{odometry_from_state, state_from_odometry};
use ugv_mavlink::{Profile, Setpoints};

fn messages() -> Vec<(&'static str, MavMessage)> {
    let setpoints = |profile| Setpoints {
        profile,
        max_wheel_torque_nm: 100.0,
        cruise_speed_mps: 2.0,
        steering_horizon_s: 0.5,
        target_system: 1,
        target_component: 1,
    };
    let c =
        Command { torques: WheelTorques { right: 12.0, left: -3.0 }, v_mps: 0.5, omega_radps: 0.1 };
    let s = State { x: 1.0, y: 2.0, theta: 0.3, v: 0.5, omega: 0.1 };
    vec![
        ("ODOMETRY", MavMessage::ODOMETRY(odometry_from_state(&s, 123_456))),
        ("SET_ACTUATOR_CONTROL_TARGET", setpoints(Profile::Actuator).message(&c, 1)),
        ("SET_POSITION_TARGET_LOCAL_NED", setpoints(Profile::VelocityPx4).message(&c, 1)),
        ("HEARTBEAT", MavMessage::HEARTBEAT(HEARTBEAT_DATA::DEFAULT)),
    ]
}

fn codec(c: &mut Criterion) {
    let header = MavHeader { system_id: 245, component_id: 191, sequence: 0 };
    let signing = SigningData::from_config(SigningConfig::new([7; 32], 0, true, false));
    let mut group = c.benchmark_group("mavlink");
    group.throughput(Throughput::Elements(1));
    for (name, msg) in messages() {
        let mut buf = Vec::with_capacity(300);
        group.bench_function(format!("encode {name}"), |b| {
            b.iter(|| {
                buf.clear();
                mavlink::write_v2_msg(&mut buf, header, black_box(&msg)).unwrap();
            })
        });
        group.bench_function(format!("encode signed {name}"), |b| {
            b.iter(|| {
                buf.clear();
                mavlink::write_v2_msg_signed(&mut buf, header, black_box(&msg), Some(&signing))
                    .unwrap();
            })
        });
        buf.clear();
        mavlink::write_v2_msg(&mut buf, header, &msg).unwrap();
        group.bench_function(format!("decode {name}"), |b| {
            b.iter(|| {
                let mut r = mavlink::MavlinkReader::new(black_box(&buf[..]));
                r.read_message::<MavMessage>(MavlinkVersion::V2).unwrap()
            })
        });
    }
    let odo = odometry_from_state(&State { x: 1.0, y: 2.0, theta: 0.3, v: 0.5, omega: 0.1 }, 0);
    group.bench_function("ODOMETRY to the core's state", |b| {
        b.iter(|| state_from_odometry(black_box(&odo)).unwrap())
    });
    group.finish();
}

criterion_group!(benches, codec);
criterion_main!(benches);
