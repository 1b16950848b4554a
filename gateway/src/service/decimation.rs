//! Telemetry decimation by tick number: a subscriber asking for `rate_hz` of a loop that
//! ticks at `control_hz` gets the ticks at which `⌊seq · rate_hz / control_hz⌋` changes. That
//! is each tick at most once, the same ticks for every subscriber at that rate, exactly
//! `rate_hz` per second of ticks (every tick when asked for more), and no dependence on when
//! the subscriber's task happens to run. A new subscriber's first tick is sent at once.
//! [`DecimatedTicks`] is the loop every telemetry subscriber runs: the hub's ticks at its
//! rate, lagged ones skipped.

use tokio::sync::broadcast::{self, error::RecvError};

use crate::core::handoff::Telemetry;

/// Chooses the ticks a subscriber at one rate receives.
#[derive(Debug, Clone, Copy)]
pub struct Decimator {
    ratio: f64,
    last_slot: Option<u64>,
}

impl Decimator {
    /// `rate_hz` of the ticks of a `control_hz` loop.
    pub fn new(rate_hz: f64, control_hz: f64) -> Self {
        Decimator { ratio: (rate_hz / control_hz).min(1.0), last_slot: None }
    }

    /// Whether tick `seq` is sent.
    pub fn keep(&mut self, seq: u64) -> bool {
        // Every tick when the ratio is 1 (the float product could repeat a slot otherwise).
        let slot = if self.ratio >= 1.0 { seq } else { (seq as f64 * self.ratio).floor() as u64 };
        let new = self.last_slot != Some(slot);
        self.last_slot = Some(slot);
        new
    }
}

/// The hub's ticks at one rate: each kept tick once, those the subscriber fell behind on
/// skipped (telemetry is for now, not a backlog).
pub struct DecimatedTicks {
    ticks: broadcast::Receiver<Telemetry>,
    decimator: Decimator,
}

impl DecimatedTicks {
    /// `rate_hz` of the ticks of a `control_hz` loop arriving on `ticks`.
    pub fn new(ticks: broadcast::Receiver<Telemetry>, rate_hz: f64, control_hz: f64) -> Self {
        DecimatedTicks { ticks, decimator: Decimator::new(rate_hz, control_hz) }
    }

    /// The next kept tick; `None` once the hub is gone. Cancel-safe (for `select!`).
    pub async fn next(&mut self) -> Option<Telemetry> {
        loop {
            match self.ticks.recv().await {
                Ok(t) if self.decimator.keep(t.seq) => return Some(t),
                Ok(_) | Err(RecvError::Lagged(_)) => {}
                Err(RecvError::Closed) => return None,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kept(rate: f64, control: f64, ticks: std::ops::Range<u64>) -> Vec<u64> {
        let mut d = Decimator::new(rate, control);
        ticks.filter(|s| d.keep(*s)).collect()
    }

    #[test]
    fn each_rate_gets_its_share_of_ticks_evenly_spaced() {
        for (rate, every) in [(50.0, 10), (100.0, 5), (250.0, 2), (500.0, 1)] {
            let k = kept(rate, 500.0, 0..5000);
            assert_eq!(k.len(), 5000 / every, "{rate} Hz of 500 Hz over 10 s");
            assert!(k.windows(2).all(|w| w[1] - w[0] == every as u64), "{rate} Hz: uneven");
        }
        // A rate that does not divide the loop's: gaps of 2 and 3 ticks, 200 per second.
        let k = kept(200.0, 500.0, 0..5000);
        assert_eq!(k.len(), 2000);
        assert!(k.windows(2).all(|w| (2..=3).contains(&(w[1] - w[0]))));
    }

    #[test]
    fn faster_than_the_loop_is_every_tick_once_and_a_repeat_is_never_sent() {
        assert_eq!(kept(2000.0, 500.0, 0..100), (0..100).collect::<Vec<_>>());
        let mut d = Decimator::new(500.0, 500.0);
        assert!(d.keep(7));
        assert!(!d.keep(7), "the same tick twice");
    }

    #[test]
    fn a_lost_tick_does_not_shift_the_others() {
        // A slow subscriber lost tick 13 (not one it keeps): it keeps the same ticks as one
        // that saw everything. Lost tick 10 (one it keeps): 11 goes instead, the rest stay.
        let all = kept(50.0, 500.0, 0..1000);
        let without = |lost: u64| {
            let mut d = Decimator::new(50.0, 500.0);
            (0..1000).filter(|s| *s != lost).filter(|s| d.keep(*s)).collect::<Vec<u64>>()
        };
        assert_eq!(without(13), all);
        let mut expected = all.clone();
        expected[1] = 11;
        assert_eq!(without(10), expected);
    }
}
