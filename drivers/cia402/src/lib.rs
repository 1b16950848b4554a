//! CANopen (CiA 301) and the CiA 402 drive profile, as far as a gateway driving two servo
//! drives in cyclic synchronous torque needs them, sans-IO: frames in and out as
//! `embedded-can` frames, no socket, no clock. The object dictionary these frames address is
//! shipped as `ugv-cia402.eds` next to this crate.
//!
//! - [`cob`]: the pre-defined connection set (CiA 301 §7.3.3): NMT 0x000, SYNC 0x080, EMCY
//!   0x080 + node, TPDO1/2 0x180/0x280 + node, RPDO1 0x200 + node, SDO 0x580/0x600 + node,
//!   heartbeat 0x700 + node.
//! - [`nmt`]: NMT commands and the heartbeat's NMT state (CiA 301 §7.2.8).
//! - [`sdo`]: expedited SDO download and upload, and the abort codes (CiA 301 §7.2.4).
//! - [`pdo`]: our PDO mapping — RPDO1 {controlword 0x6040, target torque 0x6071}, TPDO1
//!   {statusword 0x6041, torque actual 0x6077, velocity actual 0x606C} on every SYNC, TPDO2
//!   {position actual 0x6064} on every tenth.
//! - [`emcy`]: emergency messages (error code, error register 0x1001) and their classes.
//! - [`power`]: the CiA 402 power state machine (statusword 0x6041, controlword 0x6040).
#![no_std]

#[cfg(test)]
extern crate std;

pub mod cob;
pub mod emcy;
pub mod emulated;
pub mod nmt;
pub mod objects;
pub mod pdo;
pub mod power;
pub mod sdo;

/// A frame that is not what the decoder expected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// An extended (29-bit) identifier, or a remote frame.
    #[error("not a data frame with a standard id")]
    NotStandardData,
    /// An identifier of another function or node.
    #[error("COB-ID 0x{0:03x} is not the one expected")]
    WrongId(u16),
    /// The data length does not fit.
    #[error("COB-ID 0x{id:03x}: {got} data bytes, expected {expected}")]
    WrongLength {
        /// The COB-ID.
        id: u16,
        /// Bytes expected (at least).
        expected: usize,
        /// Bytes received.
        got: usize,
    },
    /// A byte value the protocol does not define.
    #[error("COB-ID 0x{id:03x}: byte 0x{byte:02x} is not defined here")]
    Undefined {
        /// The COB-ID.
        id: u16,
        /// The byte.
        byte: u8,
    },
}

/// The standard id and data of a data frame.
pub(crate) fn standard<F: embedded_can::Frame>(f: &F) -> Result<(u16, &[u8]), FrameError> {
    match f.id() {
        embedded_can::Id::Standard(id) if !f.is_remote_frame() => Ok((id.as_raw(), f.data())),
        _ => Err(FrameError::NotStandardData),
    }
}

/// A data frame with the standard id `id` (< 0x800) and `data` (≤ 8 bytes).
pub(crate) fn frame<F: embedded_can::Frame>(id: u16, data: &[u8]) -> F {
    let id = embedded_can::StandardId::new(id & 0x7FF).unwrap_or(embedded_can::StandardId::ZERO);
    match F::new(id, &data[..data.len().min(8)]) {
        Some(f) => f,
        None => unreachable_frame(),
    }
}

#[cold]
fn unreachable_frame() -> ! {
    // A standard id and at most 8 bytes make a valid classical frame for every frame type.
    panic!("a classical CAN frame could not be built")
}
