//! The attachment rmw_zenoh puts on every sample, and drops samples without: the zenoh-ext
//! serialization of `(int64 sequence_number, int64 source_timestamp_ns, uint8[16] gid)`
//! (rmw_zenoh `attachment_helpers.cpp`), a fixed array serialized as a sequence with a
//! LEB128 length — 33 bytes: seq LE ‖ ns LE ‖ 0x10 ‖ gid.

/// One sample's attachment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// The publisher's sequence number, from 1.
    pub sequence_number: i64,
    /// System time at publication, ns since the Unix epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's GID.
    pub gid: [u8; 16],
}

/// Its length on the wire.
const LEN: usize = 33;

impl Attachment {
    /// The wire form.
    pub fn to_bytes(&self) -> [u8; LEN] {
        let mut b = [0; LEN];
        b[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        b[16] = 16;
        b[17..].copy_from_slice(&self.gid);
        b
    }

    /// Reads the wire form, or says what is wrong with it.
    pub fn from_bytes(b: &[u8]) -> Result<Self, String> {
        if b.len() != LEN || b[16] != 16 {
            return Err(format!(
                "an rmw_zenoh attachment is {LEN} bytes (seq, timestamp, 16-byte gid); got {}",
                b.len()
            ));
        }
        let i64_at = |i: usize| i64::from_le_bytes(b[i..i + 8].try_into().unwrap_or_default());
        let mut gid = [0; 16];
        gid.copy_from_slice(&b[17..]);
        Ok(Attachment { sequence_number: i64_at(0), source_timestamp_ns: i64_at(8), gid })
    }
}

/// The attachments of one publisher: its GID and a sequence counting from 1.
#[derive(Debug, Clone)]
pub struct Sequence {
    gid: [u8; 16],
    last: i64,
}

impl Sequence {
    /// A publisher with `gid` that has sent nothing yet.
    pub fn new(gid: [u8; 16]) -> Self {
        Sequence { gid, last: 0 }
    }

    /// The next sample's attachment, stamped `now_ns`.
    pub fn next(&mut self, now_ns: i64) -> Attachment {
        self.last += 1;
        Attachment { sequence_number: self.last, source_timestamp_ns: now_ns, gid: self.gid }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wire_form_is_33_bytes_and_reads_back() {
        let mut s = Sequence::new([7; 16]);
        let a = s.next(1_700_000_000_123_456_789);
        assert_eq!(a.sequence_number, 1);
        let b = a.to_bytes();
        assert_eq!(b[..8], 1i64.to_le_bytes());
        assert_eq!(b[8..16], 1_700_000_000_123_456_789i64.to_le_bytes());
        assert_eq!((b[16], b[17], b[32]), (0x10, 7, 7));
        assert_eq!(Attachment::from_bytes(&b), Ok(a));
        assert_eq!(s.next(0).sequence_number, 2);
    }

    #[test]
    fn a_short_or_foreign_attachment_is_refused() {
        assert!(Attachment::from_bytes(&[0; 12]).unwrap_err().contains("got 12"));
        let mut b = Sequence::new([0; 16]).next(5).to_bytes();
        b[16] = 8;
        assert!(Attachment::from_bytes(&b).is_err());
    }
}
