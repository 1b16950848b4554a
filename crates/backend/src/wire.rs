//! A tap on a back end's raw traffic (CAN frames, MAVLink packets), for recordings. The link
//! never waits for it: records go into a bounded queue with `try_send` (no allocation, a
//! fixed-size record), and what a full queue turns away is counted, not retried.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::{SystemTime, UNIX_EPOCH};

/// The longest MAVLink 2 packet: 10 header bytes, 255 of payload, the checksum, a signature.
pub const MAX_MAVLINK_PACKET: usize = 280;

/// One unit of traffic, as it was on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[allow(clippy::large_enum_variant)] // fixed-size records, so that the tap never allocates
pub enum WireFrame {
    /// A classical CAN frame seen on the bus (ours included: the kernel loops them back).
    Can {
        /// The identifier (11 or 29 bits).
        id: u32,
        /// A 29-bit identifier.
        extended: bool,
        /// A remote request (no data).
        remote: bool,
        /// Data length, 0–8.
        len: u8,
        /// The data bytes (the first `len`).
        data: [u8; 8],
    },
    /// A MAVLink 2 packet (unsigned, as its message encodes).
    Mavlink {
        /// Whether we sent it (else we received it).
        sent: bool,
        /// Bytes used of `packet`.
        len: u16,
        /// The packet from its start byte 0xFD to its checksum.
        packet: [u8; MAX_MAVLINK_PACKET],
    },
}

/// A frame and when it was on the wire (ns since the Unix epoch; the kernel's receive time
/// where there is one).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireRecord {
    /// When, ns since the Unix epoch.
    pub at_ns: u64,
    /// What.
    pub frame: WireFrame,
}

/// The sending end, cloned into each thread that sees traffic; [`WireTap::off`] records
/// nothing.
#[derive(Debug, Clone, Default)]
pub struct WireTap {
    queue: Option<SyncSender<WireRecord>>,
    missed: Arc<AtomicU64>,
}

/// The receiving end, read by the recorder.
#[derive(Debug)]
pub struct WireInbox {
    records: Receiver<WireRecord>,
    missed: Arc<AtomicU64>,
}

impl WireTap {
    /// A tap that records nothing.
    pub fn off() -> Self {
        WireTap::default()
    }

    /// A tap holding at most `capacity` records not yet taken, and its inbox.
    pub fn bounded(capacity: usize) -> (WireTap, WireInbox) {
        let (queue, records) = sync_channel(capacity);
        let missed = Arc::new(AtomicU64::new(0));
        (WireTap { queue: Some(queue), missed: missed.clone() }, WireInbox { records, missed })
    }

    /// Whether anything is recorded (callers skip building a frame when not).
    pub fn is_on(&self) -> bool {
        self.queue.is_some()
    }

    /// Records `frame`, seen at `at`; never blocks.
    pub fn record(&self, at: SystemTime, frame: WireFrame) {
        let Some(queue) = &self.queue else { return };
        let at_ns = at.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
        if let Err(TrySendError::Full(_)) = queue.try_send(WireRecord { at_ns, frame }) {
            self.missed.fetch_add(1, Ordering::Relaxed);
        }
    }
}

impl WireInbox {
    /// The oldest record not yet taken, if any.
    pub fn next(&self) -> Option<WireRecord> {
        self.records.try_recv().ok()
    }

    /// Records the full queue turned away since the last call.
    pub fn take_missed(&self) -> u64 {
        self.missed.swap(0, Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn can(id: u32) -> WireFrame {
        WireFrame::Can {
            id,
            extended: false,
            remote: false,
            len: 1,
            data: [7, 0, 0, 0, 0, 0, 0, 0],
        }
    }

    #[test]
    fn a_full_tap_counts_what_it_turns_away_and_keeps_the_oldest() {
        let (tap, inbox) = WireTap::bounded(2);
        let at = UNIX_EPOCH + std::time::Duration::from_nanos(1_500);
        for id in 1..=5 {
            tap.record(at, can(id));
        }
        assert_eq!(inbox.take_missed(), 3);
        assert_eq!(inbox.take_missed(), 0);
        assert_eq!(inbox.next(), Some(WireRecord { at_ns: 1_500, frame: can(1) }));
        assert_eq!(inbox.next().map(|r| r.frame), Some(can(2)));
        assert_eq!(inbox.next(), None);
    }

    #[test]
    fn an_off_tap_records_nothing_and_a_dropped_inbox_costs_nothing() {
        assert!(!WireTap::off().is_on());
        WireTap::off().record(SystemTime::now(), can(1));
        let (tap, inbox) = WireTap::bounded(1);
        drop(inbox);
        tap.record(SystemTime::now(), can(1));
        tap.record(SystemTime::now(), can(2));
        assert_eq!(tap.missed.load(Ordering::Relaxed), 0);
    }
}
