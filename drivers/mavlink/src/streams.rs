//! Which periodic messages are due, sans I/O: each stream has a default interval (or none:
//! sent only on request), `MAV_CMD_SET_MESSAGE_INTERVAL` changes it (−1 off, 0 the default,
//! otherwise µs, up to [`MAX_INTERVAL`]), and [`Schedule::due`] reports the streams due at `now`, skipping rather
//! than bursting after a stall.

use std::time::{Duration, Instant};

struct Stream {
    id: u32,
    default: Option<Duration>,
    interval: Option<Duration>,
    next: Instant,
}

/// The longest interval a stream may be given (a day): anything longer is refused, so no
/// interval from the link can overflow a `Duration` or an `Instant`.
pub const MAX_INTERVAL: Duration = Duration::from_secs(86_400);

/// The periodic messages of one link.
pub struct Schedule {
    streams: Vec<Stream>,
}

/// Why an interval was not set.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IntervalError {
    /// We do not send that message.
    Unknown,
    /// Neither −1, 0 nor a positive number of µs up to [`MAX_INTERVAL`].
    Invalid,
}

impl Schedule {
    /// Streams by message id with their default intervals (None: on request only).
    pub fn new(defaults: &[(u32, Option<Duration>)], now: Instant) -> Self {
        let streams = defaults
            .iter()
            .map(|&(id, default)| Stream { id, default, interval: default, next: now })
            .collect();
        Schedule { streams }
    }

    /// Whether message `id` is one of ours.
    pub fn knows(&self, id: u32) -> bool {
        self.streams.iter().any(|s| s.id == id)
    }

    /// `MAV_CMD_SET_MESSAGE_INTERVAL`: −1 stops the stream, 0 restores its default, a
    /// positive value is the interval in µs.
    pub fn set_interval(
        &mut self,
        id: u32,
        interval_us: f32,
        now: Instant,
    ) -> Result<(), IntervalError> {
        let s = self.streams.iter_mut().find(|s| s.id == id).ok_or(IntervalError::Unknown)?;
        s.interval = match interval_us {
            -1.0 => None,
            0.0 => s.default,
            v if v > 0.0 && f64::from(v) / 1e6 <= MAX_INTERVAL.as_secs_f64() => {
                Some(Duration::from_secs_f64(f64::from(v) / 1e6))
            }
            _ => return Err(IntervalError::Invalid),
        };
        s.next = now;
        Ok(())
    }

    /// The current interval of message `id` (None: not streamed).
    pub fn interval(&self, id: u32) -> Option<Duration> {
        self.streams.iter().find(|s| s.id == id).and_then(|s| s.interval)
    }

    /// The ids due at `now`, in the order given; each advances by its interval.
    pub fn due(&mut self, now: Instant) -> Vec<u32> {
        let mut due = Vec::new();
        for s in &mut self.streams {
            let Some(interval) = s.interval else { continue };
            if now >= s.next {
                due.push(s.id);
                s.next += interval;
                if s.next <= now {
                    s.next = now + interval; // after a stall: skip, do not burst
                }
            }
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HZ10: Option<Duration> = Some(Duration::from_millis(100));

    fn count(s: &mut Schedule, id: u32, t0: Instant, ms: u64) -> usize {
        (0..ms).filter(|k| s.due(t0 + Duration::from_millis(*k)).contains(&id)).count()
    }

    #[test]
    fn defaults_stream_at_their_rates_and_on_request_ones_never() {
        let t0 = Instant::now();
        let mut s =
            Schedule::new(&[(0, Some(Duration::from_secs(1))), (33, HZ10), (148, None)], t0);
        let (mut hb, mut pos, mut ver) = (0, 0, 0);
        for k in 0..3000 {
            let due = s.due(t0 + Duration::from_millis(k));
            hb += due.contains(&0) as usize;
            pos += due.contains(&33) as usize;
            ver += due.contains(&148) as usize;
        }
        assert_eq!((hb, pos, ver), (3, 30, 0));
        assert!(s.knows(148) && !s.knows(999));
    }

    #[test]
    fn set_message_interval_changes_stops_and_restores() {
        let t0 = Instant::now();
        let mut s = Schedule::new(&[(33, HZ10)], t0);
        s.set_interval(33, 20_000.0, t0).unwrap();
        assert_eq!(count(&mut s, 33, t0, 1000), 50);
        let t1 = t0 + Duration::from_secs(1);
        s.set_interval(33, -1.0, t1).unwrap();
        assert_eq!(count(&mut s, 33, t1, 1000), 0);
        let t2 = t1 + Duration::from_secs(1);
        s.set_interval(33, 0.0, t2).unwrap();
        assert_eq!(s.interval(33), HZ10);
        assert_eq!(s.set_interval(34, 0.0, t2), Err(IntervalError::Unknown));
        assert_eq!(s.set_interval(33, f32::NAN, t2), Err(IntervalError::Invalid));
        assert_eq!(s.set_interval(33, -7.0, t2), Err(IntervalError::Invalid));
        // Beyond a day, up to f32's largest (issue 22's datagram: 3.4e38 µs): refused, and
        // the stream keeps its interval.
        for huge in [86_400.5e6, 1.8e25, 3.4e38, f32::MAX, f32::INFINITY] {
            assert_eq!(s.set_interval(33, huge, t2), Err(IntervalError::Invalid), "{huge}");
        }
        assert_eq!(s.interval(33), HZ10);
        s.set_interval(33, 86_400e6, t2).unwrap();
        assert_eq!(s.interval(33), Some(MAX_INTERVAL));
    }

    #[test]
    fn a_stall_is_skipped_not_burst() {
        let t0 = Instant::now();
        let mut s = Schedule::new(&[(33, HZ10)], t0);
        assert_eq!(s.due(t0), vec![33]);
        // Two seconds without a call: one message, then the rate again.
        let t1 = t0 + Duration::from_secs(2);
        assert_eq!(s.due(t1), vec![33]);
        assert!(s.due(t1 + Duration::from_millis(50)).is_empty());
        assert_eq!(s.due(t1 + Duration::from_millis(100)), vec![33]);
    }
}
