//! ODrive CAN Simple (firmware 0.5.x and 0.6.x): 11-bit id `node_id << 5 | cmd_id`,
//! little-endian payloads. Source: the ODrive documentation, "CAN Protocol" (CAN Simple
//! command table, docs.odriverobotics.com, fw 0.5.6 and 0.6.x); the ids below are the same
//! in both. Only the commands the gateway uses are encoded:
//!
//! | cmd | name | payload |
//! |---|---|---|
//! | 0x001 | Heartbeat (drive → us) | axis_error u32, axis_state u8, 3 bytes version-specific |
//! | 0x002 | Estop | none |
//! | 0x007 | Set_Axis_State | requested_state u32 (1 idle, 8 closed loop) |
//! | 0x009 | Get_Encoder_Estimates (drive → us) | pos f32 rev, vel f32 rev/s |
//! | 0x00B | Set_Controller_Mode | control_mode u32 (1 torque), input_mode u32 (1 passthrough) |
//! | 0x00E | Set_Input_Torque | torque f32 N·m |
//! | 0x018 | Clear_Errors | none |
//!
//! The DBC file `drivers/odrive-can/odrive.dbc` describes the same frames for nodes 0 and 1.

use embedded_can::{Frame, Id, StandardId};

use crate::protocol::{AxisFeedback, DecodeError, DriveProtocol};

/// Command ids.
pub mod cmd {
    /// Heartbeat, drive → host.
    pub const HEARTBEAT: u8 = 0x01;
    /// Emergency stop.
    pub const ESTOP: u8 = 0x02;
    /// Set the requested axis state.
    pub const SET_AXIS_STATE: u8 = 0x07;
    /// Encoder position and velocity, drive → host.
    pub const GET_ENCODER_ESTIMATES: u8 = 0x09;
    /// Set control and input modes.
    pub const SET_CONTROLLER_MODE: u8 = 0x0B;
    /// Set the torque setpoint.
    pub const SET_INPUT_TORQUE: u8 = 0x0E;
    /// Clear errors.
    pub const CLEAR_ERRORS: u8 = 0x18;
}

/// Axis states.
pub mod axis_state {
    /// Idle: no torque.
    pub const IDLE: u32 = 1;
    /// Closed-loop control.
    pub const CLOSED_LOOP_CONTROL: u32 = 8;
}

/// Axis error bits (firmware 0.5.x, `AXIS_ERROR_*`).
pub mod error {
    /// The watchdog was not fed within `axis.config.watchdog_timeout`.
    pub const WATCHDOG_TIMER_EXPIRED: u32 = 0x0000_0800;
    /// An Estop was received; latched until Clear_Errors.
    pub const ESTOP_REQUESTED: u32 = 0x0000_4000;
}

/// The fastest motor speed an encoder estimate may report, rev/s (60 000 rpm): anything
/// beyond is a corrupt value, not motion.
pub const MAX_PLAUSIBLE_VEL_REV_S: f32 = 1000.0;

/// Control mode "torque control".
pub const CONTROL_MODE_TORQUE: u32 = 1;
/// Input mode "passthrough".
pub const INPUT_MODE_PASSTHROUGH: u32 = 1;

/// The 11-bit identifier of `cmd` for `node` (0..=63).
pub fn id(node: u8, cmd: u8) -> StandardId {
    let raw = (u16::from(node & 0x3F) << 5) | u16::from(cmd & 0x1F);
    StandardId::new(raw).unwrap_or(StandardId::ZERO)
}

/// (node, cmd) of a standard id.
pub fn split(id: StandardId) -> (u8, u8) {
    let raw = id.as_raw();
    ((raw >> 5) as u8, (raw & 0x1F) as u8)
}

fn frame<F: Frame>(node: u8, cmd: u8, data: &[u8]) -> F {
    // A standard id and at most 8 bytes always make a frame.
    F::new(id(node, cmd), data).unwrap_or_else(|| unreachable!("valid CAN frame"))
}

fn u32_pair(a: u32, b: u32) -> [u8; 8] {
    let mut d = [0; 8];
    d[..4].copy_from_slice(&a.to_le_bytes());
    d[4..].copy_from_slice(&b.to_le_bytes());
    d
}

/// The ODrive CAN Simple profile.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ODrive;

impl ODrive {
    /// A Heartbeat frame as a drive sends it (for the plant simulator and tests).
    pub fn heartbeat<F: Frame>(node: u8, axis_error: u32, axis_state: u8) -> F {
        let mut d = [0; 8];
        d[..4].copy_from_slice(&axis_error.to_le_bytes());
        d[4] = axis_state;
        frame(node, cmd::HEARTBEAT, &d)
    }

    /// An encoder-estimates frame as a drive sends it.
    pub fn encoder_estimates<F: Frame>(node: u8, pos_rev: f32, vel_rev_s: f32) -> F {
        frame(node, cmd::GET_ENCODER_ESTIMATES, &u32_pair(pos_rev.to_bits(), vel_rev_s.to_bits()))
    }
}

fn f32_at(d: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

fn u32_at(d: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([d[i], d[i + 1], d[i + 2], d[i + 3]])
}

/// (node, cmd, payload) of a standard data frame, and a length check for its command.
fn parts<F: Frame>(f: &F) -> Result<(u8, u8, &[u8]), DecodeError> {
    match f.id() {
        Id::Standard(sid) if !f.is_remote_frame() => {
            let (node, cmd) = split(sid);
            Ok((node, cmd, f.data()))
        }
        _ => Err(DecodeError::NotStandardData),
    }
}

fn need(node: u8, cmd: u8, d: &[u8], expected: usize) -> Result<(), DecodeError> {
    if d.len() == expected {
        Ok(())
    } else {
        Err(DecodeError::WrongLength { node, cmd, expected, got: d.len() })
    }
}

/// A command frame decoded (what a drive receives): for the plant simulator and captures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Emergency stop.
    Estop,
    /// Requested axis state.
    SetAxisState(u32),
    /// Control and input modes.
    SetControllerMode {
        /// Control mode.
        control: u32,
        /// Input mode.
        input: u32,
    },
    /// Torque setpoint, N·m.
    SetInputTorque(f32),
    /// Clear errors.
    ClearErrors,
}

/// Decodes a command frame sent to a drive: (node, command).
pub fn decode_command<F: Frame>(f: &F) -> Result<(u8, Command), DecodeError> {
    let (node, c, d) = parts(f)?;
    let need = |expected: usize| need(node, c, d, expected);
    let command = match c {
        cmd::ESTOP => Command::Estop,
        cmd::SET_AXIS_STATE => {
            need(4)?;
            Command::SetAxisState(u32_at(d, 0))
        }
        cmd::SET_CONTROLLER_MODE => {
            need(8)?;
            Command::SetControllerMode { control: u32_at(d, 0), input: u32_at(d, 4) }
        }
        cmd::SET_INPUT_TORQUE => {
            need(4)?;
            Command::SetInputTorque(f32_at(d, 0))
        }
        cmd::CLEAR_ERRORS => Command::ClearErrors,
        _ => return Err(DecodeError::UnknownCommand { node, cmd: c }),
    };
    Ok((node, command))
}

impl DriveProtocol for ODrive {
    fn enable<F: Frame>(&self, node: u8) -> [F; 2] {
        [
            frame(
                node,
                cmd::SET_CONTROLLER_MODE,
                &u32_pair(CONTROL_MODE_TORQUE, INPUT_MODE_PASSTHROUGH),
            ),
            frame(node, cmd::SET_AXIS_STATE, &axis_state::CLOSED_LOOP_CONTROL.to_le_bytes()),
        ]
    }

    fn disable<F: Frame>(&self, node: u8) -> F {
        frame(node, cmd::SET_AXIS_STATE, &axis_state::IDLE.to_le_bytes())
    }

    fn torque<F: Frame>(&self, node: u8, torque_nm: f32) -> F {
        frame(node, cmd::SET_INPUT_TORQUE, &torque_nm.to_le_bytes())
    }

    fn estop<F: Frame>(&self, node: u8) -> F {
        frame(node, cmd::ESTOP, &[])
    }

    fn clear_errors<F: Frame>(&self, node: u8) -> F {
        frame(node, cmd::CLEAR_ERRORS, &[])
    }

    fn decode<F: Frame>(&self, f: &F) -> Result<AxisFeedback, DecodeError> {
        let (node, c, d) = parts(f)?;
        let need = |expected: usize| need(node, c, d, expected);
        match c {
            cmd::HEARTBEAT => {
                need(8)?;
                let error = u32_at(d, 0);
                Ok(AxisFeedback::Status {
                    node,
                    error,
                    enabled: u32::from(d[4]) == axis_state::CLOSED_LOOP_CONTROL,
                    watchdog_expired: error & error::WATCHDOG_TIMER_EXPIRED != 0,
                })
            }
            cmd::GET_ENCODER_ESTIMATES => {
                need(8)?;
                let (pos_rev, vel_rev_s) = (f32_at(d, 0), f32_at(d, 4));
                if !(pos_rev.is_finite() && vel_rev_s.abs() <= MAX_PLAUSIBLE_VEL_REV_S) {
                    return Err(DecodeError::BadValue { node, cmd: c });
                }
                Ok(AxisFeedback::Motion { node, pos_rev, vel_rev_s })
            }
            cmd::ESTOP
            | cmd::SET_AXIS_STATE
            | cmd::SET_CONTROLLER_MODE
            | cmd::SET_INPUT_TORQUE
            | cmd::CLEAR_ERRORS => Err(DecodeError::NotFeedback { node, cmd: c }),
            _ => Err(DecodeError::UnknownCommand { node, cmd: c }),
        }
    }
}
