//! ODOMETRY in → setpoint out through the MAVLink back end over UDP loopback, and the
//! sustained rate: a peer sends ODOMETRY at `--rate-hz` (default 1 kHz) for `--seconds`,
//! numbering each in its x; a reflector thread polls the back end's newest state every
//! 50 µs and commands a torque that carries the number back; the peer matches each
//! SET_ACTUATOR_CONTROL_TARGET to its ODOMETRY. Prints p50/p99/max latency and how many
//! states never came back (drops).
//!
//! `cargo run --release -p ugv-mavlink --example latency [-- --rate-hz 1000 --seconds 10]`

#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark fails loudly

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use mavlink::MavConnection;
use mavlink::dialects::common::{HEARTBEAT_DATA, MavMessage, MavType};
use ugv_backend::{Backend, Command};
use ugv_control::{State, WheelTorques};
use ugv_mavlink::frames::odometry_from_state;
use ugv_mavlink::{Link, LinkSettings, MavlinkBackend, MavlinkSettings, Profile, Setpoints};

const SCALE: f64 = 1e6;

fn arg(name: &str, default: f64) -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .map_or(default, |v| v.parse().expect("a number"))
}

fn main() {
    let (rate, seconds) = (arg("--rate-hz", 1000.0), arg("--seconds", 10.0));
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let peer = Link::open(
        &LinkSettings {
            address: format!("udpin:127.0.0.1:{port}"),
            system_id: 1,
            component_id: 1,
            signing: None,
        },
        Duration::from_millis(20),
    )
    .unwrap();
    let mut backend = MavlinkBackend::open(MavlinkSettings {
        link: LinkSettings {
            address: format!("udpout:127.0.0.1:{port}"),
            system_id: 245,
            component_id: 191,
            signing: None,
        },
        setpoints: Setpoints {
            profile: Profile::Actuator,
            max_wheel_torque_nm: SCALE,
            cruise_speed_mps: 1.0,
            steering_horizon_s: 0.5,
            target_system: 1,
            target_component: 1,
        },
        heartbeat_timeout_s: 3.0,
        state_timeout_s: 1.0,
        ack_timeout_s: 0.5,
        command_retries: 0,
        arm_timeout_s: 5.0,
        keepalive_hz: 2.0,
        max_setpoint_hz: None,
        set_mode: None,
    })
    .unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let reflector = {
        let done = done.clone();
        std::thread::spawn(move || {
            let (mut last, mut seen) = (None, 0u64);
            while !done.load(Ordering::Acquire) {
                if let Some(s) = backend.latest_state()
                    && last != Some(s.stamp)
                {
                    last = Some(s.stamp);
                    seen += 1;
                    let n = s.state.y; // ODOMETRY x is north, the core's y
                    backend.command(Command::torque(WheelTorques { right: n, left: 0.0 }));
                }
                std::thread::sleep(Duration::from_micros(50));
            }
            (seen, backend.status().states)
        })
    };
    // Wait for the back end's first message (udpin learns where to send).
    while peer.connection.recv().is_err() {}
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GROUND_ROVER,
        ..HEARTBEAT_DATA::DEFAULT
    });
    peer.send(&hb).unwrap();
    let count = (rate * seconds) as usize;
    let mut sent_at = vec![None::<Instant>; count + 1];
    let mut latency = Vec::with_capacity(count);
    let receiver = {
        let peer = peer.clone();
        std::thread::spawn(move || {
            let mut got = Vec::new();
            let end = Instant::now() + Duration::from_secs_f64(seconds + 1.0);
            while Instant::now() < end {
                if let Ok((_, MavMessage::SET_ACTUATOR_CONTROL_TARGET(m))) = peer.connection.recv()
                {
                    got.push((Instant::now(), (f64::from(m.controls[0]) * SCALE).round() as usize));
                }
            }
            got
        })
    };
    let period = Duration::from_secs_f64(1.0 / rate);
    let start = Instant::now();
    for (i, slot) in sent_at.iter_mut().enumerate().skip(1) {
        let due = start + period * i as u32;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        if i % (rate as usize) == 0 {
            peer.send(&hb).unwrap();
        }
        let s = State { y: i as f64, ..State::default() };
        *slot = Some(Instant::now());
        let measured_us = start.elapsed().as_micros() as u64;
        peer.send(&MavMessage::ODOMETRY(odometry_from_state(&s, measured_us))).unwrap();
    }
    let achieved = count as f64 / start.elapsed().as_secs_f64();
    let got = receiver.join().unwrap();
    done.store(true, Ordering::Release);
    let (reflected, received) = reflector.join().unwrap();
    let mut seen = vec![false; count + 1];
    for (t, n) in got {
        if let Some(Some(s)) = sent_at.get(n)
            && !seen[n]
        {
            seen[n] = true;
            latency.push((t - *s).as_secs_f64() * 1e6);
        }
    }
    latency.sort_by(f64::total_cmp);
    let q = |p: f64| latency[((latency.len() - 1) as f64 * p) as usize];
    println!(
        "ODOMETRY → SET_ACTUATOR_CONTROL_TARGET over UDP loopback: {count} states at {achieved:.0} Hz, \
         {received} received by the back end, {reflected} handed to the reflector (the rest superseded \
         by a newer state first), {} answered, {} not answered; latency p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
        latency.len(),
        count - latency.len(),
        q(0.5),
        q(0.99),
        q(1.0)
    );
}
