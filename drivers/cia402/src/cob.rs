//! COB-IDs of the pre-defined connection set (CiA 301 §7.3.3): a function code in the top
//! four of the 11 bits, the node id (1–127) in the low seven.

/// Network management, from the master (no node id).
pub const NMT: u16 = 0x000;
/// SYNC, from the SYNC producer (COB-ID in 0x1005).
pub const SYNC: u16 = 0x080;
/// Emergency, 0x080 + node (COB-ID in 0x1014).
pub const EMCY: u16 = 0x080;
/// Transmit PDO 1, drive → master, 0x180 + node.
pub const TPDO1: u16 = 0x180;
/// Transmit PDO 2, 0x280 + node.
pub const TPDO2: u16 = 0x280;
/// Receive PDO 1, master → drive, 0x200 + node.
pub const RPDO1: u16 = 0x200;
/// SDO server → client (the drive's answers), 0x580 + node.
pub const SDO_TX: u16 = 0x580;
/// SDO client → server (our requests), 0x600 + node.
pub const SDO_RX: u16 = 0x600;
/// Heartbeat (and boot-up), 0x700 + node.
pub const HEARTBEAT: u16 = 0x700;

/// The function code and node of a COB-ID (node 0 for NMT and SYNC).
pub fn split(id: u16) -> (u16, u8) {
    match id {
        NMT | SYNC => (id, 0),
        _ => (id & 0x780, (id & 0x7F) as u8),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_split_into_function_and_node() {
        assert_eq!(split(0x183), (TPDO1, 3));
        assert_eq!(split(0x603), (SDO_RX, 3));
        assert_eq!(split(0x085), (EMCY, 5));
        assert_eq!(split(0x080), (SYNC, 0));
        assert_eq!(split(0x77F), (HEARTBEAT, 127));
    }
}
