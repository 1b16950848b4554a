//! The MAVLink back end over UDP loopback against the sim rover and against a hand-driven
//! peer: heartbeat tracking, ODOMETRY in, setpoints out, arming with ACKs and retries,
//! link loss, garbage on the link, signing and sequence numbers.

#![allow(clippy::unwrap_used)] // tests fail loudly

use std::net::UdpSocket;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use mavlink::MavConnection;
use mavlink::dialects::common::{
    COMMAND_ACK_DATA, HEARTBEAT_DATA, MavCmd, MavFrame, MavMessage, MavModeFlag, MavResult, MavType,
};
use ugv_backend::{Backend, Command, FaultKind};
use ugv_control::{State, WheelTorques};
use ugv_mavlink::frames::odometry_from_state;
use ugv_mavlink::rover::{self, RoverSettings};
use ugv_mavlink::{
    Link, LinkSettings, MavlinkBackend, MavlinkSettings, Profile, Setpoints, Signing,
};

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn link(address: String, system_id: u8, signing: Option<Signing>) -> LinkSettings {
    LinkSettings { address, system_id, component_id: if system_id == 1 { 1 } else { 191 }, signing }
}

fn backend_settings(
    address: String,
    profile: Profile,
    signing: Option<Signing>,
) -> MavlinkSettings {
    MavlinkSettings {
        link: link(address, 245, signing),
        setpoints: Setpoints {
            profile,
            max_wheel_torque_nm: 100.0,
            cruise_speed_mps: 2.0,
            steering_horizon_s: 0.5,
            target_system: 1,
            target_component: 1,
        },
        heartbeat_timeout_s: 3.0,
        state_timeout_s: 0.1,
        ack_timeout_s: 0.1,
        command_retries: 3,
        arm_timeout_s: 5.0,
        keepalive_hz: 20.0,
        max_setpoint_hz: None,
        set_mode: None,
    }
}

fn rover_settings(address: String) -> RoverSettings {
    RoverSettings::paper(link(address, 1, None))
}

fn wait(what: &str, timeout: Duration, mut done: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !done() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Commands `c` every 2 ms for `d`, as the control thread would.
fn drive(b: &mut MavlinkBackend, c: Command, d: Duration) {
    let end = Instant::now() + d;
    while Instant::now() < end {
        b.command(c);
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The sim rover and a back end connected to it over UDP loopback (its first HEARTBEAT and
/// state in); `edit` adjusts the back end's settings.
fn connected(
    profile: Profile,
    refuse_arm: bool,
    edit: impl FnOnce(&mut MavlinkSettings),
) -> (std::sync::Arc<rover::RoverHandle>, MavlinkBackend) {
    let port = free_udp_port();
    let (rover, _thread) = rover::spawn(rover_settings(format!("udpin:127.0.0.1:{port}")));
    rover.refuse_arm.store(refuse_arm, Ordering::Release);
    let mut settings = backend_settings(format!("udpout:127.0.0.1:{port}"), profile, None);
    edit(&mut settings);
    let mut b = MavlinkBackend::open(settings).unwrap();
    wait("the rover's heartbeat and state", Duration::from_secs(3), || {
        b.command(Command::STOP);
        b.status().connected && b.latest_state().is_some()
    });
    (rover, b)
}

#[test]
fn the_back_end_drives_the_sim_rover_and_stops_when_the_rover_falls_silent() {
    let (rover, mut b) = connected(Profile::Actuator, false, |_| {});
    assert_eq!(b.status().vehicle_type, MavType::MAV_TYPE_GROUND_ROVER as u32);
    b.arm().unwrap();
    wait("the rover to report armed", Duration::from_secs(2), || b.status().vehicle_armed);
    drive(
        &mut b,
        Command::torque(WheelTorques { right: 20.0, left: 20.0 }),
        Duration::from_millis(500),
    );
    let s = b.latest_state().unwrap().state;
    assert!(s.v > 0.05 && s.x > 0.005, "moving east (ENU, heading 0) under forward torque: {s:?}");
    assert!(b.fault().is_none(), "{:?}", b.fault());

    // The rover stops sending; the back end must fault within its state timeout and send
    // only stop setpoints from then on, however the control thread keeps commanding.
    rover.silent.store(true, Ordering::Release);
    let silent_at = Instant::now();
    wait("a fatal fault", Duration::from_secs(2), || {
        b.command(Command::torque(WheelTorques { right: 20.0, left: 20.0 }));
        b.fault().is_some_and(|f| f.fatal)
    });
    let elapsed = silent_at.elapsed().as_secs_f64();
    assert_eq!(b.fault().unwrap().kind, FaultKind::StateTimeout);
    assert!(elapsed < 0.1 + 0.2, "fault {elapsed:.3} s after the last state, timeout 0.1 s");
    std::thread::sleep(Duration::from_millis(50));
    let moving = rover.moving_setpoints.load(Ordering::Relaxed);
    drive(
        &mut b,
        Command::torque(WheelTorques { right: 20.0, left: 20.0 }),
        Duration::from_millis(300),
    );
    assert_eq!(
        rover.moving_setpoints.load(Ordering::Relaxed),
        moving,
        "only stop setpoints after the fault"
    );
    assert!(b.arm().is_err(), "a latched fault refuses arming until reset");
    rover.stop.store(true, Ordering::Release);
}

#[test]
fn velocity_profiles_are_followed_by_the_rovers_inner_loop() {
    for profile in [Profile::VelocityPx4, Profile::VelocityYawRate, Profile::VelocityArdupilot] {
        let (rover, mut b) = connected(profile, false, |_| {});
        assert_eq!(b.actuation(), ugv_backend::Actuation::BodyVelocity);
        b.arm().unwrap();
        wait("armed", Duration::from_secs(2), || b.status().vehicle_armed);
        let c = Command { v_mps: 0.5, omega_radps: 0.2, ..Command::STOP };
        drive(&mut b, c, Duration::from_millis(2500));
        let s = b.latest_state().unwrap().state;
        assert!((s.v - 0.5).abs() < 0.02 && (s.omega - 0.2).abs() < 0.02, "{profile:?}: {s:?}");
        rover.stop.store(true, Ordering::Release);
    }
}

#[test]
fn a_configured_mode_is_set_before_arming() {
    let (rover, mut b) = connected(Profile::VelocityPx4, false, |s| s.set_mode = Some(6));
    assert_eq!(b.status().custom_mode, 0);
    b.arm().unwrap();
    wait("armed in mode 6", Duration::from_secs(3), || {
        b.command(Command::STOP);
        let s = b.status();
        s.vehicle_armed && s.custom_mode == 6
    });
    assert!(b.fault().is_none(), "{:?}", b.fault());
    rover.stop.store(true, Ordering::Release);
}

#[test]
fn an_autopilot_still_coming_up_is_asked_again_and_the_arm_pends_until_it_accepts() {
    let port = free_udp_port();
    let rover_link = format!("udpin:127.0.0.1:{port}");
    let (rover, _t) =
        rover::spawn(RoverSettings { ready_after_s: 1.5, ..rover_settings(rover_link) });
    let mut settings =
        backend_settings(format!("udpout:127.0.0.1:{port}"), Profile::VelocityPx4, None);
    settings.set_mode = Some(15);
    let mut b = MavlinkBackend::open(settings).unwrap();
    wait("the rover", Duration::from_secs(3), || {
        b.command(Command::STOP);
        b.status().connected && b.latest_state().is_some()
    });
    let asked = Instant::now();
    b.arm().unwrap();
    assert!(b.arm_pending(), "an arm waits for the autopilot");
    wait("the autopilot to accept", Duration::from_secs(6), || {
        b.command(Command::STOP);
        !b.arm_pending()
    });
    let waited = asked.elapsed();
    println!(
        "arm confirmed {:.2} s after it was asked (rover ready 1.5 s after start)",
        waited.as_secs_f64()
    );
    assert!(waited > Duration::from_millis(800), "confirmed only once the rover was up");
    assert!(b.fault().is_none(), "TEMPORARILY_REJECTED is not a refusal: {:?}", b.fault());
    wait("its 1 Hz HEARTBEAT to say armed in mode 15", Duration::from_secs(2), || {
        b.command(Command::STOP);
        let s = b.status();
        s.vehicle_armed && s.custom_mode == 15
    });
    rover.stop.store(true, Ordering::Release);
}

#[test]
fn an_arm_still_rejected_at_the_arm_timeout_is_refused() {
    let port = free_udp_port();
    let rover_link = format!("udpin:127.0.0.1:{port}");
    let (rover, _t) =
        rover::spawn(RoverSettings { ready_after_s: 1e6, ..rover_settings(rover_link) });
    let mut settings =
        backend_settings(format!("udpout:127.0.0.1:{port}"), Profile::Actuator, None);
    settings.arm_timeout_s = 0.6;
    let mut b = MavlinkBackend::open(settings).unwrap();
    wait("the rover", Duration::from_secs(3), || b.status().connected);
    b.arm().unwrap();
    wait("the refusal", Duration::from_secs(3), || b.fault().is_some_and(|f| f.fatal));
    assert_eq!(b.fault().unwrap().kind, FaultKind::ArmRefused);
    assert!(!b.arm_pending() && !b.status().vehicle_armed);
    rover.stop.store(true, Ordering::Release);
}

#[test]
fn an_autopilot_that_disarms_itself_or_leaves_our_mode_is_a_fatal_fault() {
    let (rover, mut b) = connected(Profile::VelocityPx4, false, |s| s.set_mode = Some(15));
    let arm = |b: &mut MavlinkBackend| {
        b.arm().unwrap();
        wait("the autopilot to accept", Duration::from_secs(3), || {
            b.command(Command::STOP);
            !b.arm_pending()
        });
        drive(b, Command::STOP, Duration::from_millis(300));
        assert!(b.fault().is_none(), "{:?}", b.fault());
    };
    for (what, kind) in
        [("disarms", FaultKind::VehicleDisarmed), ("leaves GUIDED", FaultKind::ModeLeft)]
    {
        arm(&mut b);
        if kind == FaultKind::VehicleDisarmed {
            rover.disarm_itself.store(true, Ordering::Release);
        } else {
            rover.switch_mode.store(4, Ordering::Release);
        }
        wait(what, Duration::from_secs(2), || {
            b.command(Command { v_mps: 0.3, ..Command::STOP });
            b.fault().is_some_and(|f| f.fatal)
        });
        assert_eq!(b.fault().unwrap().kind, kind, "the autopilot {what}");
        // Stopped: no setpoint streams any more, whatever the control thread hands over.
        std::thread::sleep(Duration::from_millis(100));
        let before = rover.setpoints.load(Ordering::Acquire);
        drive(&mut b, Command { v_mps: 0.3, ..Command::STOP }, Duration::from_millis(300));
        assert_eq!(rover.setpoints.load(Ordering::Acquire), before, "after the autopilot {what}");
        b.disarm();
        b.reset();
    }
    rover.stop.store(true, Ordering::Release);
}

#[test]
fn a_refused_arm_is_a_fatal_fault() {
    let (rover, mut b) = connected(Profile::Actuator, true, |_| {});
    b.arm().unwrap();
    wait("the refusal", Duration::from_secs(2), || b.fault().is_some_and(|f| f.fatal));
    assert_eq!(b.fault().unwrap().kind, FaultKind::ArmRefused);
    assert!(!b.status().vehicle_armed);
    rover.stop.store(true, Ordering::Release);
}

/// A hand-driven rover: our back end listens (udpin) and this peer sends to it.
struct Peer {
    link: Link,
    /// What its HEARTBEAT says (armed once it acknowledged an arm).
    armed: std::cell::Cell<bool>,
}

impl Peer {
    fn new(port: u16, signing: Option<Signing>) -> Peer {
        let settings = link(format!("udpout:127.0.0.1:{port}"), 1, signing);
        let link = Link::open(&settings, Duration::from_millis(20)).unwrap();
        Peer { link, armed: false.into() }
    }

    fn heartbeat(&self) {
        let base_mode = if self.armed.get() {
            MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
        } else {
            MavModeFlag::empty()
        };
        self.link
            .send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                mavtype: MavType::MAV_TYPE_GROUND_ROVER,
                base_mode,
                ..HEARTBEAT_DATA::DEFAULT
            }))
            .unwrap();
    }

    /// ODOMETRY at `x` metres east, stamped `time_usec` by the vehicle (0: unknown).
    fn odometry(&self, x: f64, time_usec: u64) {
        let s = State { x, ..State::default() };
        self.link.send(&MavMessage::ODOMETRY(odometry_from_state(&s, time_usec))).unwrap();
    }

    /// Waits for the back end's arm command, then acknowledges it (as an autopilot would:
    /// never before the command arrives).
    fn ack_arm(&self) {
        let deadline = Instant::now() + Duration::from_secs(2);
        while !self.collect(Duration::from_millis(20)).iter().any(|(_, m)| {
            matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM && c.param1 == 1.0)
        }) {
            assert!(Instant::now() < deadline, "no arm command");
        }
        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result: MavResult::MAV_RESULT_ACCEPTED,
            ..COMMAND_ACK_DATA::DEFAULT
        });
        self.link.send(&ack).unwrap();
        self.armed.set(true);
    }

    /// Every message the back end sent within `d`, with its header.
    fn collect(&self, d: Duration) -> Vec<(mavlink::MavHeader, MavMessage)> {
        let end = Instant::now() + d;
        let mut got = Vec::new();
        while Instant::now() < end {
            self.heartbeat();
            self.odometry(0.0, 0);
            while let Ok(m) = self.link.connection.try_recv() {
                got.push(m);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        got
    }
}

/// An unsigned `actuator` back end on `udpin:` at `port` and a hand-driven peer talking to it.
fn listening_with_peer(port: u16) -> (MavlinkBackend, Peer) {
    let b = MavlinkBackend::open(backend_settings(
        format!("udpin:127.0.0.1:{port}"),
        Profile::Actuator,
        None,
    ))
    .unwrap();
    (b, Peer::new(port, None))
}

#[test]
fn an_unacknowledged_arm_is_retried_then_refused_and_sequence_numbers_count_up() {
    let port = free_udp_port();
    let (mut b, peer) = listening_with_peer(port);
    peer.collect(Duration::from_millis(100));
    b.arm().unwrap();
    let got = peer.collect(Duration::from_millis(700));
    let confirmations: Vec<u8> = got
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::COMMAND_LONG(c)
                if c.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM && c.param1 == 1.0 =>
            {
                Some(c.confirmation)
            }
            _ => None,
        })
        .collect();
    assert_eq!(confirmations, [0, 1, 2, 3], "first send and three retries");
    assert_eq!(b.fault().map(|f| (f.kind, f.fatal)), Some((FaultKind::ArmRefused, true)));
    let seqs: Vec<u8> = got.iter().map(|(h, _)| h.sequence).collect();
    assert!(seqs.len() > 10);
    assert!(seqs.windows(2).all(|w| w[1] == w[0].wrapping_add(1)), "per-link sequence: {seqs:?}");
    assert!(got.iter().all(|(h, _)| h.system_id == 245 && h.component_id == 191));
    // After the refusal: a stop setpoint and a disarm went out.
    assert!(got.iter().any(|(_, m)| matches!(m, MavMessage::COMMAND_LONG(c) if c.param1 == 0.0)));
    b.reset();
    assert!(b.fault().is_none());
    // An acknowledged arm is not retried.
    b.arm().unwrap();
    peer.ack_arm();
    let got = peer.collect(Duration::from_millis(500));
    let arms = got
        .iter()
        .filter(|(_, m)| matches!(m, MavMessage::COMMAND_LONG(c) if c.param1 == 1.0))
        .count();
    assert!(arms <= 1, "{arms} arm commands after the ACK");
    assert!(b.fault().is_none(), "{:?}", b.fault());
    assert!(
        got.iter().any(|(_, m)| matches!(m, MavMessage::HEARTBEAT(h) if h.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER)),
        "our heartbeat"
    );
}

#[test]
fn garbage_truncated_frames_and_bad_frames_do_not_break_the_link() {
    let port = free_udp_port();
    let (mut b, peer) = listening_with_peer(port);
    peer.collect(Duration::from_millis(100));
    assert!(b.status().connected);
    let junk = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut frame = Vec::new();
    let header = mavlink::MavHeader { system_id: 1, component_id: 1, sequence: 0 };
    let odo = MavMessage::ODOMETRY(odometry_from_state(&State { x: 3.0, ..State::default() }, 0));
    mavlink::write_v2_msg(&mut frame, header, &odo).unwrap();
    let mut bad_crc = frame.clone();
    let last = bad_crc.len() - 1;
    bad_crc[last] ^= 0xFF;
    let mut seed = 12345u32;
    for i in 0..2000 {
        let noise: Vec<u8> = (0..(i % 300))
            .map(|_| {
                seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
                (seed >> 16) as u8
            })
            .collect();
        for datagram in [&noise[..], &frame[..frame.len() / 2], &bad_crc[..], &[0xFD][..]] {
            junk.send_to(datagram, ("127.0.0.1", port)).unwrap();
        }
    }
    wait("the next good state", Duration::from_secs(5), || {
        peer.odometry(7.0, 0);
        b.latest_state().is_some_and(|s| (s.state.x - 7.0).abs() < 1e-9)
    });
    // An ODOMETRY in a frame we cannot convert: counted as malformed, reported transient.
    let mut global = odometry_from_state(&State::default(), 0);
    global.frame_id = MavFrame::MAV_FRAME_GLOBAL;
    wait("the malformed count", Duration::from_secs(2), || {
        peer.link.send(&MavMessage::ODOMETRY(global.clone())).unwrap();
        peer.heartbeat();
        b.status().malformed >= 1
    });
    wait("the malformed report", Duration::from_secs(1), || {
        b.fault() == Some(ugv_backend::Fault { kind: FaultKind::Malformed, fatal: false })
    });
    assert!(
        b.fault().is_none_or(|f| !f.fatal),
        "malformed input is reported, never fatal: {:?}",
        b.fault()
    );
    assert!(b.latest_state().is_none_or(|s| s.state.x != 3.0), "the bad-CRC frame was not taken");
}

#[test]
fn a_nan_state_is_rejected_counted_and_fatal_while_armed_and_arming_works_once_it_stops() {
    let port = free_udp_port();
    let (mut b, peer) = listening_with_peer(port);
    peer.collect(Duration::from_millis(100));
    let nan = || {
        let mut o = odometry_from_state(&State { x: 1.0, ..State::default() }, 0);
        o.vx = f32::NAN;
        peer.link.send(&MavMessage::ODOMETRY(o)).unwrap();
        peer.heartbeat();
    };
    // Disarmed: counted, transient, never in the state.
    wait("the bad value", Duration::from_secs(2), || {
        nan();
        b.counters().bad_values >= 1
    });
    // The sender thread's watch reports it at its next pass (within a few ms).
    wait("the transient report", Duration::from_secs(1), || {
        b.fault() == Some(ugv_backend::Fault { kind: FaultKind::BadValue, fatal: false })
    });
    assert!(b.latest_state().is_none_or(|s| s.state.is_finite()));
    // Armed: fatal.
    std::thread::sleep(Duration::from_millis(1100));
    peer.collect(Duration::from_millis(50));
    b.arm().unwrap();
    peer.ack_arm();
    wait("the fatal bad value", Duration::from_secs(2), || {
        nan();
        b.fault() == Some(ugv_backend::Fault { kind: FaultKind::BadValue, fatal: true })
    });
    assert!(b.latest_state().is_none_or(|s| s.state.is_finite()));
    // The source stops sending them: reset, and arming works again.
    b.disarm();
    b.reset();
    peer.collect(Duration::from_millis(1100));
    assert_eq!(b.fault(), None);
    assert!(b.arm().is_ok());
}

#[test]
fn signed_links_accept_only_the_right_key() {
    let key = Signing { key: [7; 32], link_id: 1, allow_unsigned: false };
    let wrong = Signing { key: [8; 32], ..key.clone() };
    for (peer_key, accepted) in [(Some(key.clone()), true), (Some(wrong), false), (None, false)] {
        let port = free_udp_port();
        let b = MavlinkBackend::open(backend_settings(
            format!("udpin:127.0.0.1:{port}"),
            Profile::Actuator,
            Some(key.clone()),
        ))
        .unwrap();
        let peer = Peer::new(port, peer_key.clone());
        let got = peer.collect(Duration::from_millis(300));
        assert_eq!(b.status().connected, accepted, "peer key {peer_key:?}");
        if peer_key.as_ref() == Some(&key) {
            assert!(!got.is_empty(), "our signed messages verify at the peer");
        }
    }
}

#[test]
fn local_position_with_attitude_is_a_state_too() {
    let port = free_udp_port();
    let (mut b, peer) = listening_with_peer(port);
    let s = State { x: 1.5, y: -2.0, theta: 2.0, v: 0.3, omega: -0.4 };
    let (p, a) = ugv_mavlink::frames::position_attitude_from_state(&s, 0);
    wait("a state from LOCAL_POSITION_NED + ATTITUDE", Duration::from_secs(2), || {
        peer.heartbeat();
        peer.link.send(&MavMessage::ATTITUDE(a.clone())).unwrap();
        peer.link.send(&MavMessage::LOCAL_POSITION_NED(p.clone())).unwrap();
        b.latest_state().is_some()
    });
    let got = b.latest_state().unwrap().state;
    for (g, w) in
        [(got.x, s.x), (got.y, s.y), (got.theta, s.theta), (got.v, s.v), (got.omega, s.omega)]
    {
        assert!((g - w).abs() < 1e-5, "{got:?} vs {s:?}");
    }
}

#[test]
fn states_are_stamped_on_the_vehicles_clock_not_on_arrival() {
    let port = free_udp_port();
    let (mut b, peer) = listening_with_peer(port);
    let arrived = |b: &mut MavlinkBackend, x: f64| {
        wait("an ODOMETRY", Duration::from_secs(2), || {
            b.latest_state().is_some_and(|s| s.state.x == x)
        });
        b.latest_state().unwrap().stamp
    };
    peer.heartbeat();
    peer.odometry(1.0, 5_000_000);
    let first = arrived(&mut b, 1.0);
    // Measured 10 ms later by the vehicle, but delivered 40 ms later.
    std::thread::sleep(Duration::from_millis(40));
    peer.odometry(2.0, 5_010_000);
    let second = arrived(&mut b, 2.0);
    let dt = (second - first).as_secs_f64();
    assert!((dt - 0.010).abs() < 5e-6, "dt between stamps {dt} s, the vehicle's is 10 ms");
    assert!(second <= Instant::now());
}

#[test]
fn tcp_connection_strings_work_too() {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    // The back end listens (tcpin; open returns once a connection is accepted) and the
    // rover connects out (tcpout).
    let opened = std::thread::spawn(move || {
        MavlinkBackend::open(backend_settings(
            format!("tcpin:127.0.0.1:{port}"),
            Profile::Actuator,
            None,
        ))
    });
    std::thread::sleep(Duration::from_millis(200));
    let (rover, _t) = rover::spawn(RoverSettings {
        link: link(format!("tcpout:127.0.0.1:{port}"), 1, None),
        ..rover_settings(String::new())
    });
    let mut b = opened.join().unwrap().unwrap();
    wait("the rover over TCP", Duration::from_secs(5), || {
        b.command(Command::STOP);
        b.status().connected && b.latest_state().is_some()
    });
    rover.stop.store(true, Ordering::Release);
}

#[test]
fn a_lost_heartbeat_is_a_lost_link_and_the_setpoint_stream_keeps_alive() {
    let port = free_udp_port();
    let mut settings = backend_settings(format!("udpin:127.0.0.1:{port}"), Profile::Actuator, None);
    settings.heartbeat_timeout_s = 0.3;
    let mut b = MavlinkBackend::open(settings).unwrap();
    let peer = Peer::new(port, None);
    peer.collect(Duration::from_millis(100));
    b.arm().unwrap();
    peer.ack_arm();
    // No commands from a control thread for a second: the keepalive alone streams setpoints.
    let got = peer.collect(Duration::from_secs(1));
    let setpoints =
        got.iter().filter(|(_, m)| matches!(m, MavMessage::SET_ACTUATOR_CONTROL_TARGET(_))).count();
    assert!((15..=30).contains(&setpoints), "{setpoints} setpoints in 1 s at a 20 Hz keepalive");
    assert!(b.fault().is_none(), "{:?}", b.fault());
    // ODOMETRY keeps coming but the HEARTBEAT stops: a lost link, fatal while armed.
    let silent_at = Instant::now();
    wait("the lost link", Duration::from_secs(2), || {
        peer.odometry(0.0, 0);
        b.command(Command::torque(WheelTorques { right: 1.0, left: 1.0 }));
        b.fault().is_some_and(|f| f.fatal)
    });
    assert_eq!(b.fault().unwrap().kind, FaultKind::LinkLost);
    let elapsed = silent_at.elapsed().as_secs_f64();
    assert!(elapsed < 0.3 + 0.2, "lost after {elapsed:.3} s, timeout 0.3 s");
}

#[test]
fn a_serial_connection_string_works_over_a_pseudo_terminal() {
    use std::io::{Read, Write};
    let pty = nix::pty::openpty(None, None).unwrap();
    let path = nix::unistd::ttyname(&pty.slave).unwrap();
    let mut master = std::fs::File::from(pty.master);
    let mut b = MavlinkBackend::open(backend_settings(
        format!("serial:{}:115200", path.display()),
        Profile::Actuator,
        None,
    ))
    .unwrap();
    // Our end of the wire: frames written raw, bytes read raw and decoded.
    let header = mavlink::MavHeader { system_id: 1, component_id: 1, sequence: 0 };
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GROUND_ROVER,
        ..HEARTBEAT_DATA::DEFAULT
    });
    let odo = MavMessage::ODOMETRY(odometry_from_state(&State { x: 2.5, ..State::default() }, 0));
    let reader = {
        let mut master = master.try_clone().unwrap();
        std::thread::spawn(move || {
            let mut bytes = vec![0u8; 4096];
            let n = master.read(&mut bytes).unwrap();
            bytes.truncate(n);
            bytes
        })
    };
    wait("a state over the serial line", Duration::from_secs(3), || {
        let mut frame = Vec::new();
        mavlink::write_v2_msg(&mut frame, header, &hb).unwrap();
        mavlink::write_v2_msg(&mut frame, header, &odo).unwrap();
        master.write_all(&frame).unwrap();
        b.command(Command::STOP);
        b.latest_state().is_some_and(|s| (s.state.x - 2.5).abs() < 1e-6)
    });
    assert!(b.status().connected);
    let bytes = reader.join().unwrap();
    let mut r = mavlink::MavlinkReader::new(&bytes[..]);
    let (h, _) = r.read_message::<MavMessage>(mavlink::MavlinkVersion::V2).unwrap();
    assert_eq!((h.system_id, h.component_id), (245, 191), "our frames come out of the line");
}

fn setpoints_in(got: &[(mavlink::MavHeader, MavMessage)]) -> usize {
    got.iter().filter(|(_, m)| matches!(m, MavMessage::SET_ACTUATOR_CONTROL_TARGET(_))).count()
}

/// A radio's budget: no setpoint while disarmed (heartbeats only); armed, one per changed
/// command (the control thread hands one over every 2 ms tick, but a new state sample
/// changes it only every 10 ms), the keepalive when nothing changes.
#[test]
fn setpoints_follow_changed_commands_plus_the_keepalive_and_stop_while_disarmed() {
    let port = free_udp_port();
    let (mut b, peer) = listening_with_peer(port);
    let got = peer.collect(Duration::from_secs(1));
    assert_eq!(setpoints_in(&got), 0, "setpoints while disarmed");
    assert!(got.iter().any(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_))));
    b.arm().unwrap();
    peer.ack_arm();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let ticking = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            // 500 Hz ticks; the command changes with every fifth (a 100 Hz state).
            let mut k = 0u64;
            while !stop.load(Ordering::Acquire) {
                let t = (k / 5) as f64 * 1e-3;
                b.command(Command::torque(WheelTorques { right: t, left: t }));
                k += 1;
                std::thread::sleep(Duration::from_millis(2));
            }
            b
        })
    };
    let changing = setpoints_in(&peer.collect(Duration::from_secs(1)));
    stop.store(true, Ordering::Release);
    let mut b = ticking.join().unwrap();
    let held = setpoints_in(&peer.collect(Duration::from_secs(1)));
    println!("mavlink: {changing} setpoints/s for a 100 Hz changing command, {held} held");
    // The sleeps stretch the 2 ms tick: 100 changes a second at most, never 500.
    assert!((40..=110).contains(&changing), "{changing} setpoints in 1 s of 100 Hz changes");
    assert!((15..=30).contains(&held), "{held} setpoints in 1 s of a held command (20 Hz)");
    b.disarm();
    peer.collect(Duration::from_millis(100));
    assert_eq!(setpoints_in(&peer.collect(Duration::from_secs(1))), 0, "after the disarm");
}

#[test]
fn a_setpoint_cap_spaces_changed_commands_and_sends_the_newest() {
    let port = free_udp_port();
    let mut settings = backend_settings(format!("udpin:127.0.0.1:{port}"), Profile::Actuator, None);
    settings.max_setpoint_hz = Some(25.0);
    let mut b = MavlinkBackend::open(settings).unwrap();
    let peer = Peer::new(port, None);
    peer.collect(Duration::from_millis(100));
    b.arm().unwrap();
    peer.ack_arm();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let ticking = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            // A new command every 2 ms, far above the cap.
            let mut k = 0.0;
            while !stop.load(Ordering::Acquire) {
                k += 1e-3;
                b.command(Command::torque(WheelTorques { right: k, left: k }));
                std::thread::sleep(Duration::from_millis(2));
            }
            b
        })
    };
    peer.collect(Duration::from_millis(200));
    let got = peer.collect(Duration::from_secs(1));
    stop.store(true, Ordering::Release);
    let _backend = ticking.join().unwrap();
    let sent: Vec<f32> = got
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::SET_ACTUATOR_CONTROL_TARGET(c) => Some(c.controls[0]),
            _ => None,
        })
        .collect();
    println!("mavlink: {} setpoints/s under a 25 Hz cap for 500 Hz changes", sent.len());
    assert!((18..=27).contains(&sent.len()), "{} setpoints in 1 s under a 25 Hz cap", sent.len());
    assert!(sent.windows(2).all(|w| w[1] > w[0]), "each one newer than the last: {sent:?}");
}

/// PX4 accepts OFFBOARD only after a setpoint stream: the mode switch waits for PRESTREAM.
#[test]
fn a_mode_switch_is_asked_for_after_the_setpoint_stream_ran() {
    let port = free_udp_port();
    let mut settings = backend_settings(format!("udpin:127.0.0.1:{port}"), Profile::Actuator, None);
    settings.set_mode = Some(6);
    let mut b = MavlinkBackend::open(settings).unwrap();
    let peer = Peer::new(port, None);
    peer.collect(Duration::from_millis(100));
    b.arm().unwrap();
    let got = peer.collect(Duration::from_secs(2));
    let switch = got
        .iter()
        .position(|(_, m)| {
            matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE)
        })
        .expect("a mode switch");
    let before = setpoints_in(&got[..switch]);
    println!("mavlink: {before} setpoints before the mode switch");
    // PX4 wants more than a second of a > 2 Hz stream: 20 Hz keepalive × 1.2 s.
    assert!(before >= 20, "{before} setpoints before DO_SET_MODE");
}
