//! The MAVLink sim rover: the core's plant of eq. (1), integrated in real time by the
//! embedded simulator with configurable true friction (τd1, τd2), behind a MAVLink
//! autopilot face. It sends HEARTBEAT as MAV_TYPE_GROUND_ROVER (armed flag in base_mode)
//! at 1 Hz and ODOMETRY at a configurable rate, answers MAV_CMD_COMPONENT_ARM_DISARM with
//! COMMAND_ACK, takes MAV_CMD_DO_SET_MODE (its custom mode shows in the HEARTBEAT),
//! applies `actuator` torques, and for the velocity profiles runs a PI loop of
//! its own on (v, ω). Setpoints older than `setpoint_timeout_s` count as lost: zero torque,
//! as an autopilot's offboard failsafe would. Like a real autopilot it can still be coming
//! up (mode and arm answered TEMPORARILY_REJECTED for `ready_after_s`), and a test can make
//! it disarm itself or change mode on its own ([`RoverHandle`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use mavlink::MavConnection;
use mavlink::dialects::common::{
    COMMAND_ACK_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult,
    MavState, MavType,
};
use ugv_backend::{Backend, Command};
use ugv_control::{Disturbance, State, Vehicle, WheelTorques};
use ugv_embedded_sim::{EmbeddedSim, SimSettings};

use crate::frames;
use crate::link::{Link, LinkSettings};
use crate::profile::{Reading, Received, received};

/// Settings of the sim rover.
#[derive(Debug, Clone, PartialEq)]
pub struct RoverSettings {
    /// Our link (usually `udpin:` so the gateway's `udpout:` reaches us).
    pub link: LinkSettings,
    /// The simulated vehicle and its true friction.
    pub sim: SimSettings,
    /// ODOMETRY rate, Hz.
    pub odometry_hz: f64,
    /// Wheel torque that `controls[i] = ±1` means, N·m.
    pub max_wheel_torque_nm: f64,
    /// Speed that ArduPilot-style thrust 1 means, m/s.
    pub cruise_speed_mps: f64,
    /// Like PX4's RO_YAW_P: under a steering velocity (yaw rate masked) it turns at this ×
    /// the angle to the velocity's direction, 1/s.
    pub yaw_p_per_s: f64,
    /// Inner velocity loop: proportional gain, 1/s, and integral gain, 1/s², on v and ω.
    pub velocity_gains: [f64; 2],
    /// Setpoints older than this are lost: zero torque, s.
    pub setpoint_timeout_s: f64,
    /// For this long after start, mode and arm requests are TEMPORARILY_REJECTED, s.
    pub ready_after_s: f64,
}

impl RoverSettings {
    /// The paper's vehicle (Table 1) with τd = (5, 5) N·m on `link`: ODOMETRY at 100 Hz,
    /// ±100 N·m actuator range, a 2 m/s cruise speed, PX4's yaw gain of 2/s, the inner
    /// velocity loop of the velocity profiles, 0.5 s setpoint timeout, up at once — the rover
    /// of the tests and benchmarks.
    pub fn paper(link: LinkSettings) -> Self {
        RoverSettings {
            link,
            sim: SimSettings {
                vehicle: Vehicle::PAPER,
                disturbance: Disturbance::constant([5.0, 5.0]),
                initial: State::default(),
                rate_hz: 1000.0,
                brake_time_constant_s: 0.2,
                wheel_friction: ugv_control::WheelFriction::NONE,
            },
            odometry_hz: 100.0,
            max_wheel_torque_nm: 100.0,
            cruise_speed_mps: 2.0,
            yaw_p_per_s: 2.0,
            velocity_gains: [20.0, 100.0],
            setpoint_timeout_s: 0.5,
            ready_after_s: 0.0,
        }
    }
}

impl RoverSettings {
    /// The rover `configs/mavlink.toml` is set up for: J = 0.6 kg·m² (a 15 kg rover of real
    /// proportions) and a ±15 N·m actuator range, otherwise as [`RoverSettings::paper`].
    pub fn shipped(link: LinkSettings) -> Self {
        let paper = RoverSettings::paper(link);
        RoverSettings {
            sim: SimSettings { vehicle: Vehicle::ROVER, ..paper.sim },
            max_wheel_torque_nm: 15.0,
            ..paper
        }
    }
}

/// Switches and counters of a running rover.
#[derive(Debug, Default)]
pub struct RoverHandle {
    /// Ends the rover.
    pub stop: AtomicBool,
    /// Stops all sending (the link looks dead) while the vehicle keeps moving.
    pub silent: AtomicBool,
    /// An autopilot that stopped obeying: setpoints still arrive and keep it from timing
    /// out, but it keeps acting on the last one it took.
    pub disobedient: AtomicBool,
    /// Setpoints received.
    pub setpoints: AtomicU64,
    /// Setpoints received that asked for motion (any non-zero torque or velocity).
    pub moving_setpoints: AtomicU64,
    /// Messages that did not decode.
    pub malformed: AtomicU64,
    /// Set: every arm request is refused (MAV_RESULT_DENIED), as by failing pre-arm checks.
    pub refuse_arm: AtomicBool,
    /// Set: the autopilot disarms itself (a failsafe) at its next step.
    pub disarm_itself: AtomicBool,
    /// Non-zero: the autopilot switches to this custom mode on its own.
    pub switch_mode: AtomicU32,
}

/// The PI velocity loop of the velocity profiles: (v, ω) errors → (τ1, τ2) through the
/// nominal input gains of eq. (1).
struct VelocityLoop {
    vehicle: Vehicle,
    gains: [f64; 2],
    integral: [f64; 2],
}

impl VelocityLoop {
    fn torques(&mut self, want: [f64; 2], have: [f64; 2], dt: f64) -> WheelTorques {
        let d = self.vehicle.dynamics();
        let [kp, ki] = self.gains;
        let mut tau = [0.0; 2];
        for i in 0..2 {
            let e = want[i] - have[i];
            self.integral[i] += e * dt;
            tau[i] = kp * e + ki * self.integral[i];
        }
        Vehicle::wheel_torques([d.inv_a * tau[0], d.inv_b * tau[1]])
    }
}

/// Runs the rover until `handle.stop`; returns when stopped or when the link cannot open.
pub fn run(settings: &RoverSettings, handle: &RoverHandle) -> std::io::Result<()> {
    let link = Link::open(&settings.link, Duration::from_millis(20))?;
    let start = Instant::now();
    let (mut sim, _sim_handle) = EmbeddedSim::start(settings.sim);
    let mut inner = VelocityLoop {
        vehicle: settings.sim.vehicle,
        gains: settings.velocity_gains,
        integral: [0.0; 2],
    };
    let odometry_period = Duration::from_secs_f64(1.0 / settings.odometry_hz);
    let step = Duration::from_micros(500).min(odometry_period);
    let (mut next_odometry, mut next_heartbeat) = (start, start);
    let (mut armed, mut last_setpoint, mut wanted) = (false, None::<Instant>, None::<Received>);
    let mut last_step = start;
    let mut custom_mode = 0;
    let reading =
        Reading { cruise_speed_mps: settings.cruise_speed_mps, yaw_p_per_s: settings.yaw_p_per_s };
    let coming_up = |now: Instant| (now - start).as_secs_f64() < settings.ready_after_s;
    while !handle.stop.load(Ordering::Acquire) {
        // A change of its own is announced at once, as autopilots do.
        if handle.disarm_itself.swap(false, Ordering::AcqRel) {
            armed = false;
            sim.disarm();
            next_heartbeat = Instant::now();
        }
        match handle.switch_mode.swap(0, Ordering::AcqRel) {
            0 => {}
            mode => (custom_mode, next_heartbeat) = (mode, Instant::now()),
        }
        loop {
            match link.connection.try_recv() {
                Ok((_, msg)) => {
                    if let Some(r) = received(&msg, reading) {
                        handle.setpoints.fetch_add(1, Ordering::Relaxed);
                        let moving = match r {
                            Received::Torques(t) => t != [0.0; 2],
                            Received::Velocity { v_mps, omega_radps } => {
                                v_mps != 0.0 || omega_radps != 0.0
                            }
                        };
                        if moving {
                            handle.moving_setpoints.fetch_add(1, Ordering::Relaxed);
                        }
                        if !handle.disobedient.load(Ordering::Acquire) {
                            wanted = Some(r);
                        }
                        last_setpoint = Some(Instant::now());
                    } else if let MavMessage::COMMAND_LONG(c) = &msg
                        && c.command == MavCmd::MAV_CMD_DO_SET_MODE
                    {
                        let result = if coming_up(Instant::now()) {
                            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                        } else {
                            custom_mode = c.param2 as u32;
                            MavResult::MAV_RESULT_ACCEPTED
                        };
                        if !handle.silent.load(Ordering::Acquire) {
                            let _ = link.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                                command: c.command,
                                result,
                                ..COMMAND_ACK_DATA::DEFAULT
                            }));
                        }
                    } else if let MavMessage::COMMAND_LONG(c) = &msg
                        && c.command == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM
                    {
                        let arm = c.param1 == 1.0;
                        let result = if arm && handle.refuse_arm.load(Ordering::Acquire) {
                            MavResult::MAV_RESULT_DENIED
                        } else if arm && coming_up(Instant::now()) {
                            MavResult::MAV_RESULT_TEMPORARILY_REJECTED
                        } else {
                            if arm {
                                let _ = sim.arm();
                            } else {
                                sim.disarm();
                            }
                            armed = arm;
                            inner.integral = [0.0; 2];
                            MavResult::MAV_RESULT_ACCEPTED
                        };
                        if !handle.silent.load(Ordering::Acquire) {
                            let _ = link.send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                                command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                                result,
                                ..COMMAND_ACK_DATA::DEFAULT
                            }));
                        }
                    }
                }
                Err(mavlink::error::MessageReadError::Parse(_)) => {
                    handle.malformed.fetch_add(1, Ordering::Relaxed);
                }
                Err(_) => break,
            }
        }
        let now = Instant::now();
        let dt = (now - last_step).as_secs_f64();
        last_step = now;
        let sample = sim.latest_state();
        let state = sample.map_or(settings.sim.initial, |s| s.state);
        let fresh =
            last_setpoint.is_some_and(|t| (now - t).as_secs_f64() <= settings.setpoint_timeout_s);
        let torques = match wanted.filter(|_| armed && fresh) {
            Some(Received::Torques([r, l])) => WheelTorques {
                right: r * settings.max_wheel_torque_nm,
                left: l * settings.max_wheel_torque_nm,
            },
            Some(Received::Velocity { v_mps, omega_radps }) => {
                inner.torques([v_mps, omega_radps], [state.v, state.omega], dt)
            }
            None => WheelTorques::default(),
        };
        sim.command(Command::torque(torques));
        let silent = handle.silent.load(Ordering::Acquire);
        // The first heartbeat goes as soon as there is a peer to send it to (udpin).
        if now >= next_heartbeat
            && (silent || link.send(&heartbeat(armed, custom_mode)).unwrap_or(false))
        {
            next_heartbeat = now + Duration::from_secs(1);
        }
        if now >= next_odometry {
            next_odometry += odometry_period;
            if now > next_odometry + 10 * odometry_period {
                next_odometry = now; // far behind: do not burst
            }
            if !silent {
                // Stamped with the instant the state describes, not the send time.
                let t = sample.map_or(now, |s| s.stamp).saturating_duration_since(start);
                let t = t.as_micros() as u64;
                let _ = link.send(&MavMessage::ODOMETRY(frames::odometry_from_state(&state, t)));
            }
        }
        let wake = next_odometry.min(now + step);
        if let Some(d) = wake.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    Ok(())
}

fn heartbeat(armed: bool, custom_mode: u32) -> MavMessage {
    let mut base_mode =
        MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype: MavType::MAV_TYPE_GROUND_ROVER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_GENERIC,
        base_mode,
        system_status: if armed { MavState::MAV_STATE_ACTIVE } else { MavState::MAV_STATE_STANDBY },
        mavlink_version: 3,
    })
}

/// A rover on its own thread, for tests and benchmarks in one process.
pub fn spawn(settings: RoverSettings) -> (Arc<RoverHandle>, std::thread::JoinHandle<()>) {
    let handle = Arc::new(RoverHandle::default());
    let h = handle.clone();
    let thread = std::thread::Builder::new()
        .name("mavlink-rover".into())
        .spawn(move || {
            if let Err(e) = run(&settings, &h) {
                eprintln!("mavlink rover: {e}");
            }
        })
        .expect("spawning the rover thread");
    (handle, thread)
}
