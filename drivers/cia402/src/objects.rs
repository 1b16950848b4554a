//! The objects the gateway reads and writes (`ugv-cia402.eds`), as (index, sub-index).

/// An object dictionary entry: index and sub-index.
pub type Object = (u16, u8);

/// 0x1001 error register (u8), CiA 301.
pub const ERROR_REGISTER: Object = (0x1001, 0);
/// 0x1016:1 consumer heartbeat time (u32: node id in bits 23–16, ms in 15–0), CiA 301.
pub const CONSUMER_HEARTBEAT: Object = (0x1016, 1);
/// 0x1017 producer heartbeat time (u16, ms), CiA 301.
pub const PRODUCER_HEARTBEAT: Object = (0x1017, 0);
/// 0x1400:1 RPDO1 COB-ID (u32; bit 31 set: PDO disabled), CiA 301.
pub const RPDO1_COB_ID: Object = (0x1400, 1);
/// 0x1400:2 RPDO1 transmission type (u8; 1: applied at the next SYNC).
pub const RPDO1_TRANSMISSION: Object = (0x1400, 2);
/// 0x1600 RPDO1 mapping (sub 0: count, u8; subs 1–n: index << 16 | sub << 8 | bits).
pub const RPDO1_MAPPING: u16 = 0x1600;
/// 0x1800:1 TPDO1 COB-ID.
pub const TPDO1_COB_ID: Object = (0x1800, 1);
/// 0x1800:2 TPDO1 transmission type (u8; n in 1–240: every n-th SYNC).
pub const TPDO1_TRANSMISSION: Object = (0x1800, 2);
/// 0x1801:1 TPDO2 COB-ID.
pub const TPDO2_COB_ID: Object = (0x1801, 1);
/// 0x1801:2 TPDO2 transmission type.
pub const TPDO2_TRANSMISSION: Object = (0x1801, 2);
/// 0x1A00 TPDO1 mapping.
pub const TPDO1_MAPPING: u16 = 0x1A00;
/// 0x1A01 TPDO2 mapping.
pub const TPDO2_MAPPING: u16 = 0x1A01;
/// 0x603F error code (u16), CiA 402.
pub const ERROR_CODE: Object = (0x603F, 0);
/// 0x6040 controlword (u16), CiA 402.
pub const CONTROLWORD: Object = (0x6040, 0);
/// 0x6041 statusword (u16), CiA 402.
pub const STATUSWORD: Object = (0x6041, 0);
/// 0x6060 modes of operation (i8), CiA 402.
pub const MODES_OF_OPERATION: Object = (0x6060, 0);
/// 0x6061 modes of operation display (i8), CiA 402.
pub const MODES_OF_OPERATION_DISPLAY: Object = (0x6061, 0);
/// 0x6064 position actual value (i32, increments), CiA 402.
pub const POSITION_ACTUAL: Object = (0x6064, 0);
/// 0x606C velocity actual value (i32, increments/s), CiA 402.
pub const VELOCITY_ACTUAL: Object = (0x606C, 0);
/// 0x6071 target torque (i16, per mille of the rated torque), CiA 402.
pub const TARGET_TORQUE: Object = (0x6071, 0);
/// 0x6076 motor rated torque (u32, mN·m), CiA 402.
pub const RATED_TORQUE: Object = (0x6076, 0);
/// 0x6077 torque actual value (i16, per mille), CiA 402.
pub const TORQUE_ACTUAL: Object = (0x6077, 0);
/// 0x608F:1 position encoder resolution: encoder increments (u32) per 0x608F:2 motor
/// revolutions, CiA 402.
pub const ENCODER_INCREMENTS: Object = (0x608F, 1);

/// Modes of operation (0x6060): cyclic synchronous torque.
pub const CYCLIC_SYNCHRONOUS_TORQUE: i8 = 10;

/// A PDO mapping entry: object, sub-index and length in bits.
pub const fn mapping(object: Object, bits: u8) -> u32 {
    (object.0 as u32) << 16 | (object.1 as u32) << 8 | bits as u32
}
