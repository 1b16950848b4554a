//! Emergency messages (CiA 301 §7.2.7): 0x080 + node, eight bytes — the error code (u16,
//! CiA 301 Table 21 and CiA 402 §8.2), the error register 0x1001 (u8) and five
//! manufacturer-specific bytes. Error code 0x0000 announces that the errors are reset.

use embedded_can::Frame;

use crate::{FrameError, cob, frame, standard};

/// An emergency message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Emcy {
    /// The error code.
    pub code: u16,
    /// The error register (0x1001).
    pub register: u8,
    /// Manufacturer-specific bytes.
    pub specific: [u8; 5],
}

/// What an emergency means for the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EmcyClass {
    /// 0x0000: the drive's errors were reset.
    Reset,
    /// 0x8130: the drive lost a heartbeat it consumes (ours): it stopped on its own.
    HeartbeatLost,
    /// 0x8110 CAN overrun, 0x8120 error passive, 0x8140 recovered from bus off: the bus is
    /// degraded, the drive still runs.
    BusWarning,
    /// Anything else (over-current 0x23xx, voltage 0x3xxx, temperature 0x4xxx, hardware
    /// 0x5xxx, sensor 0x73xx, following error 0x8611, …): the drive faulted.
    DriveFault,
}

impl Emcy {
    /// The frame from `node`.
    pub fn frame<F: Frame>(&self, node: u8) -> F {
        let [a, b] = self.code.to_le_bytes();
        let s = self.specific;
        frame(cob::EMCY + u16::from(node), &[a, b, self.register, s[0], s[1], s[2], s[3], s[4]])
    }

    /// Decodes a frame into (node, message). SYNC (0x080 without a node) is not an EMCY.
    pub fn decode<F: Frame>(f: &F) -> Result<(u8, Emcy), FrameError> {
        let (id, data) = standard(f)?;
        let (function, node) = cob::split(id);
        if function != cob::EMCY || node == 0 {
            return Err(FrameError::WrongId(id));
        }
        let &[a, b, register, s0, s1, s2, s3, s4] = data else {
            return Err(FrameError::WrongLength { id, expected: 8, got: data.len() });
        };
        Ok((
            node,
            Emcy { code: u16::from_le_bytes([a, b]), register, specific: [s0, s1, s2, s3, s4] },
        ))
    }

    /// What it means.
    pub fn class(&self) -> EmcyClass {
        match self.code {
            0x0000 => EmcyClass::Reset,
            0x8130 => EmcyClass::HeartbeatLost,
            0x8110 | 0x8120 | 0x8140 => EmcyClass::BusWarning,
            _ => EmcyClass::DriveFault,
        }
    }
}

/// Error codes the emulated drives send (CiA 402 §8.2).
pub mod code {
    /// Continuous over-current (device internal).
    pub const OVER_CURRENT: u16 = 0x2310;
    /// Life guard or heartbeat error.
    pub const HEARTBEAT: u16 = 0x8130;
    /// Following error.
    pub const FOLLOWING_ERROR: u16 = 0x8611;
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::{CanFrame, EmbeddedFrame, Frame as _};

    #[test]
    fn emergencies_are_byte_exact_and_classified() {
        // Heartbeat lost: 30 81 | register 0x11 (generic + communication) | 0…
        let e = Emcy { code: code::HEARTBEAT, register: 0x11, specific: [0; 5] };
        let f: CanFrame = e.frame(3);
        assert_eq!((f.raw_id(), f.data()), (0x083, &[0x30, 0x81, 0x11, 0, 0, 0, 0, 0][..]));
        assert_eq!(Emcy::decode(&f), Ok((3, e)));
        assert_eq!(e.class(), EmcyClass::HeartbeatLost);
        let over = Emcy { code: code::OVER_CURRENT, register: 0x03, specific: [1, 2, 3, 4, 5] };
        assert_eq!(over.class(), EmcyClass::DriveFault);
        assert_eq!(Emcy { code: 0x8120, ..over }.class(), EmcyClass::BusWarning);
        assert_eq!(Emcy { code: 0, ..over }.class(), EmcyClass::Reset);
        let sync: CanFrame = crate::frame(0x080, &[]);
        assert_eq!(Emcy::decode(&sync), Err(FrameError::WrongId(0x080)));
    }
}
