//! A lock-free cell holding a back end's current [`Fault`], shared between its I/O threads
//! and the control thread: the first fatal fault stays until cleared, a transient one never
//! overwrites a fatal one.

use std::sync::atomic::{AtomicU8, Ordering};

use crate::{Fault, FaultKind};

const KINDS: [FaultKind; 12] = [
    FaultKind::StateTimeout,
    FaultKind::LinkLost,
    FaultKind::DriveError,
    FaultKind::BusError,
    FaultKind::ArmRefused,
    FaultKind::Malformed,
    FaultKind::WatchdogExpired,
    FaultKind::AxisIdle,
    FaultKind::BadValue,
    FaultKind::FeedbackTooSlow,
    FaultKind::VehicleDisarmed,
    FaultKind::ModeLeft,
];
const FATAL: u8 = 0x80;

fn encode(f: Fault) -> u8 {
    let index = KINDS.iter().position(|&k| k == f.kind).unwrap_or(0) as u8;
    (index + 1) | if f.fatal { FATAL } else { 0 }
}

fn decode(v: u8) -> Option<Fault> {
    let kind = *KINDS.get(usize::from(v & !FATAL).checked_sub(1)?)?;
    Some(Fault { kind, fatal: v & FATAL != 0 })
}

/// The current fault of a back end.
#[derive(Debug, Default)]
pub struct FaultSlot(AtomicU8);

impl FaultSlot {
    /// The fault now, if any.
    pub fn get(&self) -> Option<Fault> {
        decode(self.0.load(Ordering::Acquire))
    }

    /// Whether a fatal fault is latched.
    pub fn is_fatal(&self) -> bool {
        self.get().is_some_and(|f| f.fatal)
    }

    /// Records `f` unless a fatal fault is already there; true when it was recorded.
    pub fn raise(&self, f: Fault) -> bool {
        self.0
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |old| {
                if decode(old).is_some_and(|o| o.fatal) { None } else { Some(encode(f)) }
            })
            .is_ok()
    }

    /// Records a fatal fault of `kind`; true only for the call that latched it.
    pub fn latch(&self, kind: FaultKind) -> bool {
        !self.is_fatal() && self.raise(Fault { kind, fatal: true })
    }

    /// Clears a transient fault (a fatal one stays).
    pub fn clear_transient(&self) {
        let _ = self.0.fetch_update(Ordering::AcqRel, Ordering::Acquire, |old| {
            decode(old).is_some_and(|o| !o.fatal).then_some(0)
        });
    }

    /// Clears everything (the gateway's reset).
    pub fn clear(&self) {
        self.0.store(0, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_round_trips() {
        for kind in KINDS {
            for fatal in [false, true] {
                assert_eq!(decode(encode(Fault { kind, fatal })), Some(Fault { kind, fatal }));
            }
        }
        assert_eq!(decode(0), None);
    }

    #[test]
    fn the_first_fatal_fault_stays() {
        let slot = FaultSlot::default();
        slot.raise(Fault { kind: FaultKind::BusError, fatal: false });
        assert!(slot.latch(FaultKind::LinkLost));
        assert!(!slot.latch(FaultKind::DriveError), "already latched");
        assert!(!slot.raise(Fault { kind: FaultKind::Malformed, fatal: false }));
        slot.clear_transient();
        assert_eq!(slot.get(), Some(Fault { kind: FaultKind::LinkLost, fatal: true }));
        slot.clear();
        assert_eq!(slot.get(), None);
    }
}
