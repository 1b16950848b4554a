//! What the autopilot link costs a radio: the back end drives the sim rover (ODOMETRY at
//! 100 Hz, a command that changes with every state, as the gateway's loops do) through a UDP
//! relay that counts the bytes we send it. Prints bytes/s per profile, uncapped and with
//! `max_setpoint_hz = 50`, against a 57 600-baud radio (8N1: 5 760 bytes/s).
//!
//! `cargo run -p ugv-mavlink --example link_budget [-- --seconds 5]`

#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark fails loudly

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use ugv_backend::{Backend, Command};
use ugv_control::WheelTorques;
use ugv_mavlink::rover::{self, RoverSettings};
use ugv_mavlink::{LinkSettings, MavlinkBackend, MavlinkSettings, Profile, Setpoints};

/// A 57 600-baud serial radio moves 10 bits per byte.
const RADIO_BYTES_PER_S: f64 = 57_600.0 / 10.0;

fn seconds() -> f64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == "--seconds")
        .and_then(|i| args.get(i + 1))
        .map_or(5.0, |v| v.parse().expect("a number"))
}

/// Forwards datagrams between the back end and the rover on `rover_port`, counting the
/// back end's bytes; returns its port.
fn relay(rover_port: u16, counted: Arc<AtomicU64>, stop: Arc<AtomicBool>) -> u16 {
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    socket.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    let port = socket.local_addr().unwrap().port();
    let rover = std::net::SocketAddr::from(([127, 0, 0, 1], rover_port));
    std::thread::spawn(move || {
        let (mut buf, mut gateway) = ([0u8; 2048], None);
        while !stop.load(Ordering::Acquire) {
            let Ok((n, from)) = socket.recv_from(&mut buf) else { continue };
            if from == rover {
                if let Some(g) = gateway {
                    let _ = socket.send_to(&buf[..n], g);
                }
            } else {
                gateway = Some(from);
                counted.fetch_add(n as u64, Ordering::Relaxed);
                let _ = socket.send_to(&buf[..n], rover);
            }
        }
    });
    port
}

/// Bytes per second the back end sent in `seconds` of driving with `profile`.
fn run(profile: Profile, cap: Option<f64>, seconds: f64) -> f64 {
    let rover_port = UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let link = |address: String, system_id, component_id| LinkSettings {
        address,
        system_id,
        component_id,
        signing: None,
    };
    let rover_link = link(format!("udpin:127.0.0.1:{rover_port}"), 1, 1);
    let (rover, _thread) = rover::spawn(RoverSettings::paper(rover_link));
    let (counted, stop) = (Arc::new(AtomicU64::new(0)), Arc::new(AtomicBool::new(false)));
    let port = relay(rover_port, counted.clone(), stop.clone());
    let mut b = MavlinkBackend::open(MavlinkSettings {
        link: link(format!("udpout:127.0.0.1:{port}"), 245, 191),
        setpoints: Setpoints {
            profile,
            max_wheel_torque_nm: 100.0,
            cruise_speed_mps: 2.0,
            steering_horizon_s: 0.5,
            target_system: 1,
            target_component: 1,
        },
        heartbeat_timeout_s: 3.0,
        state_timeout_s: 0.5,
        ack_timeout_s: 0.2,
        command_retries: 3,
        arm_timeout_s: 5.0,
        keepalive_hz: 20.0,
        max_setpoint_hz: cap,
        set_mode: None,
    })
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    while !(b.status().connected && b.latest_state().is_some()) {
        assert!(Instant::now() < deadline, "no rover");
        std::thread::sleep(Duration::from_millis(5));
    }
    b.arm().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let (start, before) = (Instant::now(), counted.load(Ordering::Relaxed));
    let mut last = None;
    while start.elapsed().as_secs_f64() < seconds {
        // A new command for every new state, as the gateway's loops compute one per sample.
        if let Some(s) = b.latest_state()
            && last != Some(s.stamp)
        {
            last = Some(s.stamp);
            let t = start.elapsed().as_secs_f64();
            let c = match profile.actuation() {
                ugv_backend::Actuation::WheelTorque => {
                    Command::torque(WheelTorques { right: 5.0 + t.sin(), left: 5.0 - t.sin() })
                }
                ugv_backend::Actuation::BodyVelocity => Command {
                    v_mps: 0.5 + 0.1 * t.sin(),
                    omega_radps: 0.2 * t.cos(),
                    ..Command::STOP
                },
            };
            b.command(c);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let bytes = counted.load(Ordering::Relaxed) - before;
    b.disarm();
    stop.store(true, Ordering::Release);
    rover.stop.store(true, Ordering::Release);
    bytes as f64 / start.elapsed().as_secs_f64()
}

fn main() {
    let seconds = seconds();
    println!("ODOMETRY at 100 Hz, one new command per state, keepalive 20 Hz, {seconds} s each");
    println!("| profile | max_setpoint_hz | bytes/s sent | of a 57 600-baud radio |");
    println!("| --- | --- | --- | --- |");
    let profiles = [
        ("actuator", Profile::Actuator),
        ("velocity-px4", Profile::VelocityPx4),
        ("velocity-yaw-rate", Profile::VelocityYawRate),
        ("velocity-ardupilot", Profile::VelocityArdupilot),
    ];
    for (name, profile) in profiles {
        for cap in [None, Some(50.0)] {
            let rate = run(profile, cap, seconds);
            let share = 100.0 * rate / RADIO_BYTES_PER_S;
            let fits = if share < 100.0 { "fits" } else { "does not fit" };
            let cap = cap.map_or("none".to_string(), |c| format!("{c}"));
            println!("| {name} | {cap} | {rate:.0} | {share:.0} % ({fits}) |");
        }
    }
}
