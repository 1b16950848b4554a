//! `ugv-plant`: a differential-drive rover behind two emulated motor drives on a CAN
//! interface (vcan0 by default): ODrive axes (`--protocol odrive`, the default) or CiA 402
//! drives over CANopen (`--protocol cia402`, [`ugv_cia402::emulated`]: object dictionary,
//! SDO server, PDOs on SYNC, the power state machine, EMCY on faults, a heartbeat consumer
//! that stops the drive when the gateway's heartbeat stops; a frame 0x7F3 with a node id
//! makes that drive fault). Each ODrive axis ([`axis`]) answers Set_Axis_State and
//! Set_Controller_Mode, applies Set_Input_Torque only in closed-loop control, obeys Estop
//! (idle with an error until Clear_Errors) and runs the firmware's watchdog (on by default,
//! fed by every frame addressed to it). The plant sends Heartbeats (default 10 Hz) and
//! Get_Encoder_Estimates (default 1 kHz), and integrates eq. (1) in real time with the
//! core's plant model (the shipped configs' rover, J = 0.6 kg·m², unless `--mass` and
//! `--inertia` say otherwise) and a configurable true τd (with an optional step). With both
//! axes enabled the paper's τd acts; otherwise the rover brakes to rest. A wheel can be blocked
//! from a given time (`--stall-wheel`). Its ground truth goes out on the debug ids 0x7F0
//! (x, y as f32 m), 0x7F1 (θ f32 rad, v f32 m/s) and 0x7F2 (applied motor torque right,
//! left, f32 N·m), all in `drivers/odrive-can/odrive.dbc`. Bad frames are counted and
//! reported, never fatal.

mod axis;
mod drives;

use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use embedded_can::{Frame as _, StandardId};
use socketcan::{CanFrame, CanSocket, Socket};
use ugv_can_backend::Geometry;
use ugv_cia402::emulated::EmulatedDrive;
use ugv_control::integrate::rk4_step;
use ugv_control::plant::HeldInputs;
use ugv_control::{Disturbance, State, Vehicle};

use crate::axis::Axis;
use crate::drives::Drives;

/// Debug id of (x, y), f32 little-endian.
pub const TRUTH_XY_ID: u16 = 0x7F0;
/// Debug id of (θ, v), f32 little-endian.
pub const TRUTH_THETA_V_ID: u16 = 0x7F1;
/// Debug id of the applied motor torques (right, left), f32 little-endian.
pub const TRUTH_TORQUE_ID: u16 = 0x7F2;

#[derive(Parser)]
#[command(about = "Two emulated motor drives on a CAN interface driving a simulated rover")]
struct Args {
    /// CAN interface.
    #[arg(long, default_value = "vcan0")]
    iface: String,
    /// The drives' protocol.
    #[arg(long, value_enum, default_value_t = Protocol::Odrive)]
    protocol: Protocol,
    /// Node ids as RIGHT,LEFT (default 1,0 for ODrive, 3,4 for CiA 402: CANopen nodes are
    /// 1–127).
    #[arg(long, value_parser = pair::<u8>)]
    nodes: Option<(u8, u8)>,
    /// True (τd1, τd2), N·m, as A,B.
    #[arg(long, default_value = "5,5", value_parser = pair::<f64>)]
    tau_d: (f64, f64),
    /// Optional step T:A,B of the true τd at T seconds.
    #[arg(long)]
    step: Option<String>,
    /// Mass m, kg (the paper's wheels and track, r = 0.127 m, R = 0.25 m).
    #[arg(long, default_value_t = Vehicle::ROVER.mass_kg)]
    mass: f64,
    /// Yaw inertia J, kg·m² (`configs/paper` and the paper's Table 1 have 15).
    #[arg(long, default_value_t = Vehicle::ROVER.inertia_kg_m2)]
    inertia: f64,
    /// Motor revolutions per wheel revolution.
    #[arg(long, default_value_t = 1.0)]
    gear_ratio: f64,
    /// Heartbeat rate, Hz.
    #[arg(long, default_value_t = 10.0)]
    heartbeat_hz: f64,
    /// Encoder-estimate rate, Hz (also the integration rate).
    #[arg(long, default_value_t = 1000.0)]
    encoder_hz: f64,
    /// Ground-truth rate on the debug ids, Hz (0: off).
    #[arg(long, default_value_t = 100.0)]
    truth_hz: f64,
    /// The axis watchdog's timeout (`axis.config.watchdog_timeout`), s.
    #[arg(long, default_value_t = 0.1)]
    watchdog_timeout_s: f64,
    /// Runs the axes with `axis.config.enable_watchdog = false`.
    #[arg(long)]
    no_watchdog: bool,
    /// Blocks a wheel from a time on, as WHEEL:T (WHEEL `right` or `left`, T in s).
    #[arg(long)]
    stall_wheel: Option<String>,
}

/// The drive protocols the plant speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Protocol {
    /// ODrive CAN Simple.
    Odrive,
    /// CANopen with the CiA 402 drive profile.
    Cia402,
}

/// `right:T` or `left:T` as (wheel index, time).
fn stall(s: &str) -> anyhow::Result<(usize, f64)> {
    let (wheel, t) = s.split_once(':').context("--stall-wheel: expected WHEEL:T")?;
    let index = match wheel {
        "right" => 0,
        "left" => 1,
        other => anyhow::bail!("--stall-wheel: wheel {other:?} is not right or left"),
    };
    Ok((index, t.parse().context("--stall-wheel time")?))
}

fn pair<T: std::str::FromStr>(s: &str) -> Result<(T, T), String> {
    let (a, b) = s.split_once(',').ok_or_else(|| format!("{s:?}: expected A,B"))?;
    let p = |v: &str| v.trim().parse::<T>().map_err(|_| format!("{v:?} is not a number"));
    Ok((p(a)?, p(b)?))
}

fn f32_pair(id: u16, a: f64, b: f64) -> CanFrame {
    let mut d = [0u8; 8];
    d[..4].copy_from_slice(&(a as f32).to_le_bytes());
    d[4..].copy_from_slice(&(b as f32).to_le_bytes());
    CanFrame::new(StandardId::new(id).expect("11-bit id"), &d).expect("8 bytes")
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let step = match &a.step {
        Some(s) => {
            let (t, taus) = s.split_once(':').context("--step: expected T:A,B")?;
            Some((
                t.parse::<f64>().context("--step time")?,
                pair::<f64>(taus).map_err(anyhow::Error::msg)?,
            ))
        }
        None => None,
    };
    let disturbance =
        Disturbance { before: [a.tau_d.0, a.tau_d.1], step: step.map(|(t, (x, y))| (t, [x, y])) };
    for (name, v) in [("--mass", a.mass), ("--inertia", a.inertia)] {
        anyhow::ensure!(v.is_finite() && v > 0.0, "{name} = {v}: must be a positive number");
    }
    let vehicle = Vehicle { mass_kg: a.mass, inertia_kg_m2: a.inertia, ..Vehicle::ROVER };
    let geometry = Geometry {
        wheel_radius_m: vehicle.wheel_radius_m,
        half_wheelbase_m: vehicle.half_wheelbase_m,
        gear_ratio: a.gear_ratio,
        direction: [1.0, 1.0],
    };
    let stalled = a.stall_wheel.as_deref().map(stall).transpose()?;
    let socket = CanSocket::open(&a.iface).with_context(|| format!("opening {}", a.iface))?;
    socket.set_nonblocking(true)?;
    let nodes = match (a.nodes, a.protocol) {
        (Some((r, l)), _) => [r, l],
        (None, Protocol::Odrive) => [1, 0],
        (None, Protocol::Cia402) => [3, 4],
    };
    if a.protocol == Protocol::Cia402 && nodes.iter().any(|n| !(1..=127).contains(n)) {
        anyhow::bail!("--nodes {},{}: CANopen node ids are 1–127", nodes[0], nodes[1]);
    }
    let watchdog = (!a.no_watchdog).then_some(a.watchdog_timeout_s);
    let mut drives = match a.protocol {
        Protocol::Odrive => Drives::Odrive {
            axes: [Axis::new(watchdog); 2],
            nodes,
            heartbeat_s: 1.0 / a.heartbeat_hz,
            next_heartbeat: 0.0,
        },
        Protocol::Cia402 => Drives::Cia402(nodes.map(EmulatedDrive::new)),
    };
    let mut pos_rev = [0.0; 2];
    let mut out = Vec::new();
    let mut y = State::default().to_array();
    let dt = 1.0 / a.encoder_hz;
    let start = Instant::now();
    let (mut next, mut next_truth, mut last_step) = (start, start, start);
    let (mut bad, mut t) = (0u64, 0.0);
    eprintln!(
        "ugv-plant on {} ({:?}): right node {}, left node {}",
        a.iface, a.protocol, nodes[0], nodes[1]
    );
    loop {
        let clock = start.elapsed().as_secs_f64();
        while let Ok(f) = socket.read_frame() {
            bad += u64::from(drives.receive(clock, &f, &mut out));
            send(&socket, &mut out);
        }
        drives.poll(clock, &mut out);
        send(&socket, &mut out);
        let driving = drives.driving();
        let wheel = |i: usize| drives.applied_torque_nm(i) * a.gear_ratio;
        // Advance by the wall time since the last step (in substeps of at most one period),
        // so that physics keeps real time even when this loop cannot keep its rate.
        let now = Instant::now();
        let elapsed = now.duration_since(last_step).as_secs_f64().min(0.1);
        last_step = now;
        let substeps = (elapsed / dt).ceil().max(1.0) as usize;
        let h = elapsed / substeps as f64;
        for _ in 0..substeps {
            if driving {
                let tau = Vehicle::generalised_inputs(ugv_control::WheelTorques {
                    right: wheel(0),
                    left: wheel(1),
                });
                y = rk4_step(
                    &HeldInputs {
                        vehicle,
                        tau,
                        tau_d: disturbance.at(t),
                        wheel_friction: ugv_control::WheelFriction::NONE,
                    },
                    t,
                    &y,
                    h,
                );
            } else {
                // Brakes: v and ω decay with 0.2 s, the pose follows.
                let s = State::from_array(y);
                let moved = ugv_can_backend::odometry::advance(&s, h);
                let decay = (-h / 0.2).exp();
                y = State { v: s.v * decay, omega: s.omega * decay, ..moved }.to_array();
            }
            t += h;
            if let Some((i, from)) = stalled
                && t >= from
            {
                y = blocked(State::from_array(y), i, geometry.half_wheelbase_m).to_array();
            }
        }
        let s = State::from_array(y);
        // Wheel rates → motor velocity and position, per axis (right, left).
        let wheel_rate = [
            (s.v + s.omega * geometry.half_wheelbase_m) / geometry.wheel_radius_m,
            (s.v - s.omega * geometry.half_wheelbase_m) / geometry.wheel_radius_m,
        ];
        for (i, pos) in pos_rev.iter_mut().enumerate() {
            let motor_rev_s = wheel_rate[i] / std::f64::consts::TAU * a.gear_ratio;
            *pos += motor_rev_s * elapsed;
            drives.motion(i, motor_rev_s, *pos, &mut out);
        }
        send(&socket, &mut out);
        let now = Instant::now();
        if a.truth_hz > 0.0 && now >= next_truth {
            let _ = socket.write_frame(&f32_pair(TRUTH_XY_ID, s.x, s.y));
            let _ = socket.write_frame(&f32_pair(TRUTH_THETA_V_ID, s.theta, s.v));
            let (r, l) = (drives.applied_torque_nm(0), drives.applied_torque_nm(1));
            let _ = socket.write_frame(&f32_pair(TRUTH_TORQUE_ID, r, l));
            next_truth += Duration::from_secs_f64(1.0 / a.truth_hz);
        }
        if bad > 0 && bad % 1000 == 0 {
            eprintln!("ugv-plant: {bad} bad frames so far");
            bad += 1;
        }
        next += Duration::from_secs_f64(dt);
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > Duration::from_millis(50) {
            next = now;
        }
    }
}

/// Writes and empties `out` (a full queue drops the frame, as a drive's CAN controller would
/// lose arbitration and retry; the next cycle supersedes it).
fn send(socket: &CanSocket, out: &mut Vec<CanFrame>) {
    for f in out.drain(..) {
        let _ = socket.write_frame(&f);
    }
}

/// The state with wheel `i` (0 right, 1 left) held still: the rover pivots about it at the
/// other wheel's speed (wheel rates v ± ωR).
fn blocked(s: State, i: usize, half_wheelbase_m: f64) -> State {
    let other =
        if i == 0 { s.v - s.omega * half_wheelbase_m } else { s.v + s.omega * half_wheelbase_m };
    let omega = (if i == 0 { -other } else { other }) / (2.0 * half_wheelbase_m);
    State { v: 0.5 * other, omega, ..s }
}
