//! Expedited SDO transfers (CiA 301 §7.2.4.3): up to four data bytes in one request (client
//! → server, 0x600 + node) and one answer (0x580 + node). Byte 0 is the command specifier,
//! bytes 1–2 the index (little endian), byte 3 the sub-index, bytes 4–7 the data or abort
//! code. Segmented and block transfers are not needed by the objects we use.

use embedded_can::Frame;

use crate::objects::Object;
use crate::{FrameError, cob, frame, standard};

/// An SDO request (what a client sends).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoRequest {
    /// Write `len` (1–4) bytes of `data` (little endian) to an object.
    Download {
        /// The object.
        object: Object,
        /// The value, little endian, `len` bytes used.
        data: [u8; 4],
        /// 1–4.
        len: u8,
    },
    /// Read an object.
    Upload {
        /// The object.
        object: Object,
    },
    /// Abort the transfer.
    Abort {
        /// The object.
        object: Object,
        /// Why.
        code: u32,
    },
}

/// An SDO answer (what a server sends).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SdoResponse {
    /// The download was done.
    Downloaded {
        /// The object.
        object: Object,
    },
    /// The upload's data.
    Uploaded {
        /// The object.
        object: Object,
        /// Little endian, `len` bytes used.
        data: [u8; 4],
        /// 1–4.
        len: u8,
    },
    /// The server refused.
    Aborted {
        /// The object.
        object: Object,
        /// Why (decoded by [`SdoAbort::from_code`]).
        code: u32,
    },
}

/// An SDO abort code (CiA 301 §7.2.4.3.17), as a named error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SdoAbort {
    /// 0x0503 0000.
    #[error("toggle bit not alternated")]
    ToggleBit,
    /// 0x0504 0000.
    #[error("SDO protocol timed out")]
    Timeout,
    /// 0x0504 0001.
    #[error("client/server command specifier not valid or unknown")]
    UnknownCommand,
    /// 0x0601 0000.
    #[error("unsupported access to an object")]
    UnsupportedAccess,
    /// 0x0601 0001.
    #[error("attempt to read a write-only object")]
    WriteOnly,
    /// 0x0601 0002.
    #[error("attempt to write a read-only object")]
    ReadOnly,
    /// 0x0602 0000.
    #[error("object does not exist in the object dictionary")]
    NoObject,
    /// 0x0604 0041.
    #[error("object cannot be mapped to the PDO")]
    NotMappable,
    /// 0x0604 0042.
    #[error("the number and length of the objects to be mapped would exceed the PDO length")]
    PdoTooLong,
    /// 0x0604 0043.
    #[error("general parameter incompatibility")]
    Incompatible,
    /// 0x0606 0000.
    #[error("access failed due to a hardware error")]
    Hardware,
    /// 0x0607 0010.
    #[error("data type does not match, length of service parameter does not match")]
    WrongLength,
    /// 0x0609 0011.
    #[error("sub-index does not exist")]
    NoSubIndex,
    /// 0x0609 0030.
    #[error("invalid value for parameter")]
    InvalidValue,
    /// 0x0609 0031.
    #[error("value of parameter written too high")]
    TooHigh,
    /// 0x0609 0032.
    #[error("value of parameter written too low")]
    TooLow,
    /// 0x0800 0000.
    #[error("general error")]
    General,
    /// 0x0800 0020.
    #[error("data cannot be transferred or stored to the application")]
    NotStored,
    /// 0x0800 0021.
    #[error("data cannot be transferred or stored because of local control")]
    LocalControl,
    /// 0x0800 0022.
    #[error("data cannot be transferred or stored because of the present device state")]
    DeviceState,
    /// Any other code.
    #[error("abort code 0x{0:08x}")]
    Other(u32),
}

impl SdoAbort {
    const CODES: [(u32, SdoAbort); 20] = [
        (0x0503_0000, SdoAbort::ToggleBit),
        (0x0504_0000, SdoAbort::Timeout),
        (0x0504_0001, SdoAbort::UnknownCommand),
        (0x0601_0000, SdoAbort::UnsupportedAccess),
        (0x0601_0001, SdoAbort::WriteOnly),
        (0x0601_0002, SdoAbort::ReadOnly),
        (0x0602_0000, SdoAbort::NoObject),
        (0x0604_0041, SdoAbort::NotMappable),
        (0x0604_0042, SdoAbort::PdoTooLong),
        (0x0604_0043, SdoAbort::Incompatible),
        (0x0606_0000, SdoAbort::Hardware),
        (0x0607_0010, SdoAbort::WrongLength),
        (0x0609_0011, SdoAbort::NoSubIndex),
        (0x0609_0030, SdoAbort::InvalidValue),
        (0x0609_0031, SdoAbort::TooHigh),
        (0x0609_0032, SdoAbort::TooLow),
        (0x0800_0000, SdoAbort::General),
        (0x0800_0020, SdoAbort::NotStored),
        (0x0800_0021, SdoAbort::LocalControl),
        (0x0800_0022, SdoAbort::DeviceState),
    ];

    /// The named abort of `code`.
    pub fn from_code(code: u32) -> SdoAbort {
        Self::CODES.iter().find(|(c, _)| *c == code).map_or(SdoAbort::Other(code), |(_, a)| *a)
    }

    /// The code of this abort.
    pub fn code(self) -> u32 {
        match self {
            SdoAbort::Other(code) => code,
            named => Self::CODES.iter().find(|(_, a)| *a == named).map_or(0, |(c, _)| *c),
        }
    }
}

fn header(cs: u8, object: Object, payload: [u8; 4]) -> [u8; 8] {
    let [lo, hi] = object.0.to_le_bytes();
    let [a, b, c, d] = payload;
    [cs, lo, hi, object.1, a, b, c, d]
}

fn parse(id: u16, data: &[u8]) -> Result<(u8, Object, [u8; 4]), FrameError> {
    let &[cs, lo, hi, sub, a, b, c, d] = data else {
        return Err(FrameError::WrongLength { id, expected: 8, got: data.len() });
    };
    Ok((cs, (u16::from_le_bytes([lo, hi]), sub), [a, b, c, d]))
}

/// An expedited transfer's size bits (e = 1, s = 1, n = 4 − len).
fn size_bits(len: u8) -> u8 {
    0x03 | (4 - len.clamp(1, 4)) << 2
}

/// The data length of an expedited transfer's command byte (4 when the size is not given).
fn expedited_len(cs: u8) -> u8 {
    if cs & 0x01 != 0 { 4 - (cs >> 2 & 0x03) } else { 4 }
}

impl SdoRequest {
    /// Writes the little-endian `value`'s first `len` bytes.
    pub fn download(object: Object, value: u32, len: u8) -> SdoRequest {
        SdoRequest::Download { object, data: value.to_le_bytes(), len }
    }

    /// The request frame to `node`.
    pub fn frame<F: Frame>(&self, node: u8) -> F {
        let id = cob::SDO_RX + u16::from(node);
        let data = match *self {
            SdoRequest::Download { object, data, len } => {
                header(0x20 | size_bits(len), object, data)
            }
            SdoRequest::Upload { object } => header(0x40, object, [0; 4]),
            SdoRequest::Abort { object, code } => header(0x80, object, code.to_le_bytes()),
        };
        frame(id, &data)
    }

    /// Decodes a request frame into (node, request): what a server reads.
    pub fn decode<F: Frame>(f: &F) -> Result<(u8, SdoRequest), FrameError> {
        let (id, data) = standard(f)?;
        let (function, node) = cob::split(id);
        if function != cob::SDO_RX {
            return Err(FrameError::WrongId(id));
        }
        let (cs, object, payload) = parse(id, data)?;
        let request = match cs >> 5 {
            // An expedited download (e = 1); a segmented one is not supported here.
            1 if cs & 0x02 != 0 => {
                SdoRequest::Download { object, data: payload, len: expedited_len(cs) }
            }
            2 => SdoRequest::Upload { object },
            4 => SdoRequest::Abort { object, code: u32::from_le_bytes(payload) },
            _ => return Err(FrameError::Undefined { id, byte: cs }),
        };
        Ok((node, request))
    }
}

impl SdoResponse {
    /// The response frame from `node`.
    pub fn frame<F: Frame>(&self, node: u8) -> F {
        let id = cob::SDO_TX + u16::from(node);
        let data = match *self {
            SdoResponse::Downloaded { object } => header(0x60, object, [0; 4]),
            SdoResponse::Uploaded { object, data, len } => {
                header(0x40 | size_bits(len), object, data)
            }
            SdoResponse::Aborted { object, code } => header(0x80, object, code.to_le_bytes()),
        };
        frame(id, &data)
    }

    /// Decodes a response frame into (node, response): what a client reads.
    pub fn decode<F: Frame>(f: &F) -> Result<(u8, SdoResponse), FrameError> {
        let (id, data) = standard(f)?;
        let (function, node) = cob::split(id);
        if function != cob::SDO_TX {
            return Err(FrameError::WrongId(id));
        }
        let (cs, object, payload) = parse(id, data)?;
        let response = match cs >> 5 {
            3 => SdoResponse::Downloaded { object },
            2 if cs & 0x02 != 0 => {
                SdoResponse::Uploaded { object, data: payload, len: expedited_len(cs) }
            }
            4 => SdoResponse::Aborted { object, code: u32::from_le_bytes(payload) },
            _ => return Err(FrameError::Undefined { id, byte: cs }),
        };
        Ok((node, response))
    }

    /// The object answered.
    pub fn object(&self) -> Object {
        match *self {
            SdoResponse::Downloaded { object }
            | SdoResponse::Uploaded { object, .. }
            | SdoResponse::Aborted { object, .. } => object,
        }
    }

    /// An upload's value as an unsigned little-endian integer.
    pub fn value(&self) -> Option<u32> {
        match *self {
            SdoResponse::Uploaded { data, len, .. } => {
                let mut v = [0; 4];
                v[..usize::from(len.min(4))].copy_from_slice(&data[..usize::from(len.min(4))]);
                Some(u32::from_le_bytes(v))
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::objects;
    use socketcan::{CanFrame, EmbeddedFrame, Frame as _};
    use std::string::ToString;

    #[test]
    fn expedited_transfers_are_byte_exact() {
        // Modes of operation (0x6060, i8) = 10 to node 3: 2F 60 60 00 0A 00 00 00.
        let r = SdoRequest::download(objects::MODES_OF_OPERATION, 10, 1);
        let f: CanFrame = r.frame(3);
        assert_eq!(f.raw_id(), 0x603);
        assert_eq!(f.data(), [0x2F, 0x60, 0x60, 0x00, 0x0A, 0, 0, 0]);
        assert_eq!(SdoRequest::decode(&f), Ok((3, r)));
        // Producer heartbeat (0x1017, u16) = 100 ms: 2B 17 10 00 64 00 00 00.
        let f: CanFrame = SdoRequest::download(objects::PRODUCER_HEARTBEAT, 100, 2).frame(3);
        assert_eq!(f.data(), [0x2B, 0x17, 0x10, 0x00, 0x64, 0, 0, 0]);
        // Consumer heartbeat (0x1016:1, u32) = node 0x7F, 300 ms: 23 16 10 01 2C 01 7F 00.
        let f: CanFrame =
            SdoRequest::download(objects::CONSUMER_HEARTBEAT, 0x7F << 16 | 300, 4).frame(3);
        assert_eq!(f.data(), [0x23, 0x16, 0x10, 0x01, 0x2C, 0x01, 0x7F, 0x00]);
        // Read the rated torque (0x6076): 40 76 60 00 …; its answer, 20 000 mN·m in 4 bytes:
        // 43 76 60 00 20 4E 00 00.
        let f: CanFrame = SdoRequest::Upload { object: objects::RATED_TORQUE }.frame(3);
        assert_eq!(f.data(), [0x40, 0x76, 0x60, 0x00, 0, 0, 0, 0]);
        let answer = SdoResponse::Uploaded {
            object: objects::RATED_TORQUE,
            data: 20_000u32.to_le_bytes(),
            len: 4,
        };
        let f: CanFrame = answer.frame(3);
        assert_eq!((f.raw_id(), f.data()), (0x583, &[0x43, 0x76, 0x60, 0, 0x20, 0x4E, 0, 0][..]));
        assert_eq!(SdoResponse::decode(&f), Ok((3, answer)));
        assert_eq!(answer.value(), Some(20_000));
        let f: CanFrame = SdoResponse::Downloaded { object: (0x6060, 0) }.frame(3);
        assert_eq!(f.data(), [0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0]);
    }

    #[test]
    fn an_abort_is_a_named_error() {
        // 80 40 60 00 | 0x06010002 (write of a read-only object) from node 3.
        let f: CanFrame = crate::frame(0x583, &[0x80, 0x41, 0x60, 0x00, 0x02, 0x00, 0x01, 0x06]);
        let (node, r) = SdoResponse::decode(&f).unwrap();
        assert_eq!((node, r), (3, SdoResponse::Aborted { object: (0x6041, 0), code: 0x0601_0002 }));
        let SdoResponse::Aborted { code, .. } = r else { unreachable!() };
        let abort = SdoAbort::from_code(code);
        assert_eq!(abort, SdoAbort::ReadOnly);
        assert_eq!(abort.to_string(), "attempt to write a read-only object");
        assert_eq!(abort.code(), 0x0601_0002);
        assert_eq!(SdoAbort::from_code(0x0602_0000), SdoAbort::NoObject);
        assert_eq!(SdoAbort::from_code(0x1234_5678), SdoAbort::Other(0x1234_5678));
        assert_eq!(SdoAbort::Other(0x1234_5678).to_string(), "abort code 0x12345678");
    }

    #[test]
    fn malformed_sdo_frames_are_named() {
        let short: CanFrame = crate::frame(0x583, &[0x60, 0x40, 0x60]);
        assert_eq!(
            SdoResponse::decode(&short),
            Err(FrameError::WrongLength { id: 0x583, expected: 8, got: 3 })
        );
        let segmented: CanFrame = crate::frame(0x603, &[0x21, 0x40, 0x60, 0, 9, 0, 0, 0]);
        assert_eq!(
            SdoRequest::decode(&segmented),
            Err(FrameError::Undefined { id: 0x603, byte: 0x21 })
        );
        let not_sdo: CanFrame = crate::frame(0x183, &[0; 8]);
        assert_eq!(SdoResponse::decode(&not_sdo), Err(FrameError::WrongId(0x183)));
    }
}
