//! `ugv-plant`: a differential-drive rover behind two emulated ODrive axes on a CAN
//! interface (vcan0 by default). It answers Set_Axis_State and Set_Controller_Mode,
//! applies Set_Input_Torque only while an axis is in closed-loop control, obeys Estop
//! (the axis goes idle with an error until Clear_Errors), sends Heartbeats (default 10 Hz)
//! and Get_Encoder_Estimates (default 1 kHz), and integrates eq. (1) in real time with the
//! core's plant model and a configurable true τd (with an optional step). With both axes
//! enabled the paper's τd acts; otherwise the rover brakes to rest. Its ground-truth pose
//! goes out on the debug ids 0x7F0 (x, y as f32 m) and 0x7F1 (θ f32 rad, v f32 m/s), both in
//! `drivers/odrive-can/odrive.dbc`. Bad frames are counted and reported, never fatal.

use std::time::{Duration, Instant};

use anyhow::Context;
use clap::Parser;
use embedded_can::{Frame as _, StandardId};
use socketcan::{CanFrame, CanSocket, Socket};
use ugv_can_backend::Geometry;
use ugv_control::integrate::rk4_step;
use ugv_control::plant::HeldInputs;
use ugv_control::{Disturbance, State, Vehicle};
use ugv_odrive_can::odrive::{Command, ODrive, axis_state, decode_command};

/// Debug id of (x, y), f32 little-endian.
pub const TRUTH_XY_ID: u16 = 0x7F0;
/// Debug id of (θ, v), f32 little-endian.
pub const TRUTH_THETA_V_ID: u16 = 0x7F1;
/// The axis error an Estop leaves (ODrive's ESTOP_REQUESTED bit).
pub const ESTOP_ERROR: u32 = 0x0000_4000;

#[derive(Parser)]
#[command(about = "Two emulated ODrive axes on a CAN interface driving a simulated rover")]
struct Args {
    /// CAN interface.
    #[arg(long, default_value = "vcan0")]
    iface: String,
    /// Node ids as RIGHT,LEFT.
    #[arg(long, default_value = "1,0", value_parser = pair::<u8>)]
    nodes: (u8, u8),
    /// True (τd1, τd2), N·m, as A,B.
    #[arg(long, default_value = "5,5", value_parser = pair::<f64>)]
    tau_d: (f64, f64),
    /// Optional step T:A,B of the true τd at T seconds.
    #[arg(long)]
    step: Option<String>,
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
}

fn pair<T: std::str::FromStr>(s: &str) -> Result<(T, T), String> {
    let (a, b) = s.split_once(',').ok_or_else(|| format!("{s:?}: expected A,B"))?;
    let p = |v: &str| v.trim().parse::<T>().map_err(|_| format!("{v:?} is not a number"));
    Ok((p(a)?, p(b)?))
}

#[derive(Debug, Clone, Copy, Default)]
struct Axis {
    closed_loop: bool,
    torque_mode: bool,
    torque: f64,
    error: u32,
    pos_rev: f64,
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
    let vehicle = Vehicle::PAPER;
    let geometry = Geometry {
        wheel_radius_m: vehicle.wheel_radius_m,
        half_wheelbase_m: vehicle.half_wheelbase_m,
        gear_ratio: a.gear_ratio,
        direction: [1.0, 1.0],
    };
    let socket = CanSocket::open(&a.iface).with_context(|| format!("opening {}", a.iface))?;
    socket.set_nonblocking(true)?;
    let nodes = [a.nodes.0, a.nodes.1];
    let mut axes = [Axis::default(); 2];
    let mut y = State::default().to_array();
    let dt = 1.0 / a.encoder_hz;
    let start = Instant::now();
    let (mut next, mut next_heartbeat, mut next_truth, mut last_step) =
        (start, start, start, start);
    let (mut bad, mut t) = (0u64, 0.0);
    eprintln!("ugv-plant on {}: right node {}, left node {}", a.iface, nodes[0], nodes[1]);
    loop {
        while let Ok(f) = socket.read_frame() {
            match decode_command(&f) {
                Ok((node, cmd)) => {
                    let Some(i) = nodes.iter().position(|&n| n == node) else { continue };
                    let axis = &mut axes[i];
                    match cmd {
                        Command::SetAxisState(s) => {
                            axis.closed_loop =
                                s == axis_state::CLOSED_LOOP_CONTROL && axis.error == 0
                        }
                        Command::SetControllerMode { control, .. } => {
                            axis.torque_mode = control == 1
                        }
                        Command::SetInputTorque(tq) => axis.torque = f64::from(tq),
                        Command::Estop => {
                            axis.closed_loop = false;
                            axis.error |= ESTOP_ERROR;
                        }
                        Command::ClearErrors => axis.error = 0,
                    }
                }
                Err(_) => bad += 1,
            }
        }
        let driving = axes.iter().all(|x| x.closed_loop && x.torque_mode);
        let wheel = |i: usize| {
            if axes[i].closed_loop && axes[i].torque_mode {
                axes[i].torque * a.gear_ratio
            } else {
                0.0
            }
        };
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
                y = rk4_step(&HeldInputs { vehicle, tau, tau_d: disturbance.at(t) }, t, &y, h);
            } else {
                // Brakes: v and ω decay with 0.2 s, the pose follows.
                let s = State::from_array(y);
                let moved = ugv_can_backend::odometry::advance(&s, h);
                let decay = (-h / 0.2).exp();
                y = State { v: s.v * decay, omega: s.omega * decay, ..moved }.to_array();
            }
            t += h;
        }
        let s = State::from_array(y);
        // Wheel rates → motor velocity and position, per axis (right, left).
        let wheel_rate = [
            (s.v + s.omega * geometry.half_wheelbase_m) / geometry.wheel_radius_m,
            (s.v - s.omega * geometry.half_wheelbase_m) / geometry.wheel_radius_m,
        ];
        for (i, &node) in nodes.iter().enumerate() {
            let motor_rev_s = wheel_rate[i] / std::f64::consts::TAU * a.gear_ratio;
            axes[i].pos_rev += motor_rev_s * elapsed;
            let _ = socket.write_frame(&ODrive::encoder_estimates::<CanFrame>(
                node,
                axes[i].pos_rev as f32,
                motor_rev_s as f32,
            ));
        }
        let now = Instant::now();
        if now >= next_heartbeat {
            for (i, &node) in nodes.iter().enumerate() {
                let state = if axes[i].closed_loop {
                    axis_state::CLOSED_LOOP_CONTROL
                } else {
                    axis_state::IDLE
                };
                let _ = socket.write_frame(&ODrive::heartbeat::<CanFrame>(
                    node,
                    axes[i].error,
                    state as u8,
                ));
            }
            next_heartbeat += Duration::from_secs_f64(1.0 / a.heartbeat_hz);
        }
        if a.truth_hz > 0.0 && now >= next_truth {
            let _ = socket.write_frame(&f32_pair(TRUTH_XY_ID, s.x, s.y));
            let _ = socket.write_frame(&f32_pair(TRUTH_THETA_V_ID, s.theta, s.v));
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
