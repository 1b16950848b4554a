//! Our PDOs (mapping in `ugv-cia402.eds`, 0x1600/0x1A00/0x1A01): RPDO1 to each drive carries
//! controlword 0x6040 (u16) and target torque 0x6071 (i16, per mille of rated torque 0x6076);
//! TPDO1 from each drive carries statusword 0x6041 (u16), torque actual 0x6077 (i16, per
//! mille) and velocity actual 0x606C (i32, increments/s) on every SYNC; TPDO2 carries
//! position actual 0x6064 (i32, increments) on every tenth. All little endian.

use embedded_can::Frame;

use crate::objects::{self, mapping};
use crate::{FrameError, cob, frame, standard};

/// RPDO1's mapping entries.
pub const RPDO1_MAP: [u32; 2] =
    [mapping(objects::CONTROLWORD, 16), mapping(objects::TARGET_TORQUE, 16)];
/// TPDO1's mapping entries.
pub const TPDO1_MAP: [u32; 3] = [
    mapping(objects::STATUSWORD, 16),
    mapping(objects::TORQUE_ACTUAL, 16),
    mapping(objects::VELOCITY_ACTUAL, 32),
];
/// TPDO2's mapping entries.
pub const TPDO2_MAP: [u32; 1] = [mapping(objects::POSITION_ACTUAL, 32)];
/// TPDO2 goes out on every this many SYNCs (its transmission type).
pub const TPDO2_EVERY: u8 = 10;

/// The SYNC frame (no counter).
pub fn sync<F: Frame>() -> F {
    frame(cob::SYNC, &[])
}

/// Whether `f` is a SYNC.
pub fn is_sync<F: Frame>(f: &F) -> bool {
    standard(f).is_ok_and(|(id, _)| id == cob::SYNC)
}

/// RPDO1: what the master commands each cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rpdo1 {
    /// Controlword 0x6040.
    pub controlword: u16,
    /// Target torque 0x6071, per mille of the rated torque.
    pub target_torque: i16,
}

/// TPDO1: what each drive reports each cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tpdo1 {
    /// Statusword 0x6041.
    pub statusword: u16,
    /// Torque actual 0x6077, per mille.
    pub torque_actual: i16,
    /// Velocity actual 0x606C, increments/s.
    pub velocity_actual: i32,
}

/// TPDO2: position actual 0x6064, increments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tpdo2 {
    /// Position actual value.
    pub position_actual: i32,
}

fn expect<F: Frame>(f: &F, function: u16, len: usize) -> Result<(u8, &[u8]), FrameError> {
    let (id, data) = standard(f)?;
    let (func, node) = cob::split(id);
    if func != function || node == 0 {
        return Err(FrameError::WrongId(id));
    }
    if data.len() != len {
        return Err(FrameError::WrongLength { id, expected: len, got: data.len() });
    }
    Ok((node, data))
}

impl Rpdo1 {
    /// The frame to `node`.
    pub fn frame<F: Frame>(&self, node: u8) -> F {
        let [a, b] = self.controlword.to_le_bytes();
        let [c, d] = self.target_torque.to_le_bytes();
        frame(cob::RPDO1 + u16::from(node), &[a, b, c, d])
    }

    /// Decodes a frame into (node, RPDO1).
    pub fn decode<F: Frame>(f: &F) -> Result<(u8, Rpdo1), FrameError> {
        let (node, d) = expect(f, cob::RPDO1, 4)?;
        let (controlword, target_torque) =
            (u16::from_le_bytes([d[0], d[1]]), i16::from_le_bytes([d[2], d[3]]));
        Ok((node, Rpdo1 { controlword, target_torque }))
    }
}

impl Tpdo1 {
    /// The frame from `node`.
    pub fn frame<F: Frame>(&self, node: u8) -> F {
        let [a, b] = self.statusword.to_le_bytes();
        let [c, d] = self.torque_actual.to_le_bytes();
        let [e, f, g, h] = self.velocity_actual.to_le_bytes();
        frame(cob::TPDO1 + u16::from(node), &[a, b, c, d, e, f, g, h])
    }

    /// Decodes a frame into (node, TPDO1).
    pub fn decode<F: Frame>(f: &F) -> Result<(u8, Tpdo1), FrameError> {
        let (node, d) = expect(f, cob::TPDO1, 8)?;
        Ok((
            node,
            Tpdo1 {
                statusword: u16::from_le_bytes([d[0], d[1]]),
                torque_actual: i16::from_le_bytes([d[2], d[3]]),
                velocity_actual: i32::from_le_bytes([d[4], d[5], d[6], d[7]]),
            },
        ))
    }
}

impl Tpdo2 {
    /// The frame from `node`.
    pub fn frame<F: Frame>(&self, node: u8) -> F {
        frame(cob::TPDO2 + u16::from(node), &self.position_actual.to_le_bytes())
    }

    /// Decodes a frame into (node, TPDO2).
    pub fn decode<F: Frame>(f: &F) -> Result<(u8, Tpdo2), FrameError> {
        let (node, d) = expect(f, cob::TPDO2, 4)?;
        Ok((node, Tpdo2 { position_actual: i32::from_le_bytes([d[0], d[1], d[2], d[3]]) }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socketcan::{CanFrame, EmbeddedFrame, Frame as _};

    #[test]
    fn the_mapping_entries_name_their_objects_and_bit_lengths() {
        assert_eq!(RPDO1_MAP, [0x6040_0010, 0x6071_0010]);
        assert_eq!(TPDO1_MAP, [0x6041_0010, 0x6077_0010, 0x606C_0020]);
        assert_eq!(TPDO2_MAP, [0x6064_0020]);
    }

    #[test]
    fn pdos_are_byte_exact() {
        // Enable operation (0x000F) with −12.5 % of rated torque (−125 ‰ = 0xFF83) to node 3.
        let r = Rpdo1 { controlword: 0x000F, target_torque: -125 };
        let f: CanFrame = r.frame(3);
        assert_eq!((f.raw_id(), f.data()), (0x203, &[0x0F, 0x00, 0x83, 0xFF][..]));
        assert_eq!(Rpdo1::decode(&f), Ok((3, r)));
        // Operation enabled (0x0627), 250 ‰, 65 536 increments/s.
        let t = Tpdo1 { statusword: 0x0627, torque_actual: 250, velocity_actual: 65_536 };
        let f: CanFrame = t.frame(4);
        assert_eq!(f.raw_id(), 0x184);
        assert_eq!(f.data(), [0x27, 0x06, 0xFA, 0x00, 0x00, 0x00, 0x01, 0x00]);
        assert_eq!(Tpdo1::decode(&f), Ok((4, t)));
        let p = Tpdo2 { position_actual: -2 };
        let f: CanFrame = p.frame(4);
        assert_eq!((f.raw_id(), f.data()), (0x284, &[0xFE, 0xFF, 0xFF, 0xFF][..]));
        assert_eq!(Tpdo2::decode(&f), Ok((4, p)));
        let s: CanFrame = sync();
        assert_eq!((s.raw_id(), s.data().len()), (0x080, 0));
        assert!(is_sync(&s) && !is_sync(&f));
    }

    #[test]
    fn pdos_of_the_wrong_length_or_kind_are_refused() {
        let f: CanFrame = crate::frame(0x184, &[0; 6]);
        assert_eq!(
            Tpdo1::decode(&f),
            Err(FrameError::WrongLength { id: 0x184, expected: 8, got: 6 })
        );
        let f: CanFrame = crate::frame(0x284, &[0; 4]);
        assert_eq!(Tpdo1::decode(&f), Err(FrameError::WrongId(0x284)));
    }
}
