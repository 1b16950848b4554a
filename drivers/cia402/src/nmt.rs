//! Network management (CiA 301 §7.2.8): the master's NMT commands (COB-ID 0x000: command,
//! node; node 0 addresses all) and the NMT state each node reports in its heartbeat
//! (0x700 + node, one byte; 0x00 is the boot-up message).

use embedded_can::Frame;

use crate::{FrameError, cob, frame, standard};

/// An NMT command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtCommand {
    /// Start remote node: → operational (PDOs run).
    Start = 0x01,
    /// Stop remote node: → stopped.
    Stop = 0x02,
    /// Enter pre-operational (SDO only, no PDOs).
    EnterPreOperational = 0x80,
    /// Reset node: the application restarts (object dictionary to defaults).
    ResetNode = 0x81,
    /// Reset communication: the communication objects to defaults.
    ResetCommunication = 0x82,
}

impl NmtCommand {
    /// The command frame for `node` (0: all nodes).
    pub fn frame<F: Frame>(self, node: u8) -> F {
        frame(cob::NMT, &[self as u8, node])
    }

    /// Decodes an NMT frame into (command, node).
    pub fn decode<F: Frame>(f: &F) -> Result<(NmtCommand, u8), FrameError> {
        let (id, data) = standard(f)?;
        if id != cob::NMT {
            return Err(FrameError::WrongId(id));
        }
        let [cs, node] = data else {
            return Err(FrameError::WrongLength { id, expected: 2, got: data.len() });
        };
        let command = match cs {
            0x01 => NmtCommand::Start,
            0x02 => NmtCommand::Stop,
            0x80 => NmtCommand::EnterPreOperational,
            0x81 => NmtCommand::ResetNode,
            0x82 => NmtCommand::ResetCommunication,
            &byte => return Err(FrameError::Undefined { id, byte }),
        };
        Ok((command, *node))
    }
}

/// The NMT state a heartbeat reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NmtState {
    /// The boot-up message: the node just (re)started and is now pre-operational.
    BootUp = 0x00,
    /// Stopped.
    Stopped = 0x04,
    /// Operational.
    Operational = 0x05,
    /// Pre-operational.
    PreOperational = 0x7F,
}

impl NmtState {
    /// The heartbeat of `node` in this state.
    pub fn heartbeat<F: Frame>(self, node: u8) -> F {
        frame(cob::HEARTBEAT + u16::from(node), &[self as u8])
    }

    /// Decodes a heartbeat into (node, state).
    pub fn decode<F: Frame>(f: &F) -> Result<(u8, NmtState), FrameError> {
        let (id, data) = standard(f)?;
        let (function, node) = cob::split(id);
        if function != cob::HEARTBEAT || node == 0 {
            return Err(FrameError::WrongId(id));
        }
        let [state] = data else {
            return Err(FrameError::WrongLength { id, expected: 1, got: data.len() });
        };
        // Bit 7 is the toggle bit of node guarding; heartbeats send it 0.
        let state = match state & 0x7F {
            0x00 => NmtState::BootUp,
            0x04 => NmtState::Stopped,
            0x05 => NmtState::Operational,
            0x7F => NmtState::PreOperational,
            _ => return Err(FrameError::Undefined { id, byte: *state }),
        };
        Ok((node, state))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::{CanFrame, EmbeddedFrame, Frame as _};

    #[test]
    fn commands_and_heartbeats_are_byte_exact() {
        let f: CanFrame = NmtCommand::Start.frame(3);
        assert_eq!((f.raw_id(), f.data()), (0x000, &[0x01, 0x03][..]));
        let f: CanFrame = NmtCommand::ResetNode.frame(0);
        assert_eq!(f.data(), [0x81, 0x00]);
        assert_eq!(NmtCommand::decode(&f), Ok((NmtCommand::ResetNode, 0)));
        let f: CanFrame = NmtState::Operational.heartbeat(3);
        assert_eq!((f.raw_id(), f.data()), (0x703, &[0x05][..]));
        assert_eq!(NmtState::decode(&f), Ok((3, NmtState::Operational)));
        let boot: CanFrame = NmtState::BootUp.heartbeat(4);
        assert_eq!(NmtState::decode(&boot), Ok((4, NmtState::BootUp)));
    }

    #[test]
    fn bad_nmt_frames_are_named() {
        let junk: CanFrame = crate::frame(0x000, &[0x55, 1]);
        assert_eq!(NmtCommand::decode(&junk), Err(FrameError::Undefined { id: 0, byte: 0x55 }));
        let short: CanFrame = crate::frame(0x703, &[]);
        assert_eq!(
            NmtState::decode(&short),
            Err(FrameError::WrongLength { id: 0x703, expected: 1, got: 0 })
        );
        let other: CanFrame = crate::frame(0x183, &[5]);
        assert_eq!(NmtState::decode(&other), Err(FrameError::WrongId(0x183)));
    }
}
