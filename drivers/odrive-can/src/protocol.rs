//! The drive-protocol interface the CAN back end uses: enable, torque, stop, decode.

use embedded_can::Frame;

/// What a drive reports about one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AxisFeedback {
    /// Periodic status: error bits (0 = none) and whether the axis is in closed-loop control.
    Status {
        /// Drive node id.
        node: u8,
        /// Error bits, 0 when healthy.
        error: u32,
        /// The axis is enabled (closed-loop control).
        enabled: bool,
        /// Among the errors, the drive's own command watchdog expired.
        watchdog_expired: bool,
    },
    /// Position and velocity of the motor.
    Motion {
        /// Drive node id.
        node: u8,
        /// Position, revolutions.
        pos_rev: f32,
        /// Velocity, revolutions per second.
        vel_rev_s: f32,
    },
}

/// A frame that is not a feedback frame of this protocol, or is malformed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// An extended (29-bit) identifier, or a remote frame.
    #[error("not a data frame with a standard id")]
    NotStandardData,
    /// A command id this protocol does not use.
    #[error("unknown command 0x{cmd:02x} from node {node}")]
    UnknownCommand {
        /// Node id.
        node: u8,
        /// Command id.
        cmd: u8,
    },
    /// The payload length does not fit the command.
    #[error("command 0x{cmd:02x} from node {node}: {got} data bytes, expected {expected}")]
    WrongLength {
        /// Node id.
        node: u8,
        /// Command id.
        cmd: u8,
        /// Bytes expected.
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// A value that no drive can report: NaN, infinite or physically absurd.
    #[error("command 0x{cmd:02x} from node {node}: a non-finite or implausible value")]
    BadValue {
        /// Node id.
        node: u8,
        /// Command id.
        cmd: u8,
    },
    /// A command we send, not feedback (our own frames echoed on the bus).
    #[error("command 0x{cmd:02x} to node {node} is not feedback")]
    NotFeedback {
        /// Node id.
        node: u8,
        /// Command id.
        cmd: u8,
    },
}

/// A motor-drive protocol, written over any `embedded-can` frame type.
pub trait DriveProtocol {
    /// Frames that put the axis of `node` into torque control, closed loop, in send order.
    fn enable<F: Frame>(&self, node: u8) -> [F; 2];
    /// The frame that disables the axis of `node` (idle, no torque).
    fn disable<F: Frame>(&self, node: u8) -> F;
    /// The frame commanding `torque_nm` (motor side) to the axis of `node`.
    fn torque<F: Frame>(&self, node: u8, torque_nm: f32) -> F;
    /// The emergency-stop frame for `node`.
    fn estop<F: Frame>(&self, node: u8) -> F;
    /// The frame clearing the errors of `node`.
    fn clear_errors<F: Frame>(&self, node: u8) -> F;
    /// Decodes a feedback frame.
    fn decode<F: Frame>(&self, frame: &F) -> Result<AxisFeedback, DecodeError>;
}
