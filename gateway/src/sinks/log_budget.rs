//! The log's budget: at most `log.max_lines_per_s` lines reach the log in any one second,
//! so no flood of bad input (each refusal is a warning) can grow it faster than that. Lines
//! over the budget are dropped and counted, and once a second a line says how many were
//! (that line alone is outside the budget). [`LogBudget`] is the rule on a clock given to
//! it; [`BudgetLayer`] applies it to every event before any layer formats it.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use tracing::Subscriber;
use tracing_subscriber::layer::{Context, Layer};

/// The target of the line that reports what was dropped.
pub const REPORT_TARGET: &str = "ugv_gateway::log_budget";

/// Lines admitted per whole second since `start`, and those dropped.
#[derive(Debug)]
pub struct LogBudget {
    max_lines_per_s: u64,
    start: Instant,
    /// The second the count is of, and the lines admitted in it (packed: second << 32 | n).
    window: AtomicU64,
    dropped: AtomicU64,
}

impl LogBudget {
    /// A budget of `max_lines_per_s`, its seconds counted from `start`.
    pub fn new(max_lines_per_s: u64, start: Instant) -> Self {
        LogBudget { max_lines_per_s, start, window: AtomicU64::new(0), dropped: AtomicU64::new(0) }
    }

    /// Whether one more line may go to the log at `now`.
    pub fn admit(&self, now: Instant) -> bool {
        let second = now.saturating_duration_since(self.start).as_secs() & 0xFFFF_FFFF;
        let mut window = self.window.load(Ordering::Relaxed);
        loop {
            let (at, used) = (window >> 32, window & 0xFFFF_FFFF);
            let used = if at == second { used } else { 0 };
            if used >= self.max_lines_per_s {
                self.dropped.fetch_add(1, Ordering::Relaxed);
                return false;
            }
            let next = (second << 32) | (used + 1);
            match self.window.compare_exchange_weak(
                window,
                next,
                Ordering::Relaxed,
                Ordering::Relaxed,
            ) {
                Ok(_) => return true,
                Err(seen) => window = seen,
            }
        }
    }

    /// The lines dropped since the last call.
    pub fn take_dropped(&self) -> u64 {
        self.dropped.swap(0, Ordering::Relaxed)
    }

    /// The budget, lines a second.
    pub fn max_lines_per_s(&self) -> u64 {
        self.max_lines_per_s
    }
}

/// The budget as a tracing layer: an event over it is disabled for every layer.
pub struct BudgetLayer(pub Arc<LogBudget>);

impl<S: Subscriber> Layer<S> for BudgetLayer {
    fn event_enabled(&self, event: &tracing::Event<'_>, _: Context<'_, S>) -> bool {
        event.metadata().target() == REPORT_TARGET || self.0.admit(Instant::now())
    }
}

/// Says once a second how many lines the budget dropped (nothing when none were).
pub fn spawn_reporter(budget: Arc<LogBudget>) -> std::io::Result<()> {
    std::thread::Builder::new().name("log-budget".into()).spawn(move || {
        loop {
            std::thread::sleep(Duration::from_secs(1));
            let dropped = budget.take_dropped();
            if dropped > 0 {
                let max = budget.max_lines_per_s();
                tracing::warn!(
                    target: REPORT_TARGET,
                    dropped,
                    "log: {dropped} lines dropped over the budget of {max} a second (log.max_lines_per_s)"
                );
            }
        }
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_most_the_budget_passes_in_each_second_and_the_rest_is_counted() {
        let t0 = Instant::now();
        let at = |ms| t0 + Duration::from_millis(ms);
        let b = LogBudget::new(3, t0);
        let first: Vec<bool> = (0..5).map(|k| b.admit(at(100 + k))).collect();
        assert_eq!(first, [true, true, true, false, false]);
        assert_eq!(b.take_dropped(), 2);
        assert_eq!(b.take_dropped(), 0, "counted once");
        assert!(b.admit(at(1000)), "a new second, a new budget");
        assert!(b.admit(at(1999)) && b.admit(at(1999)));
        assert!(!b.admit(at(1999)));
        assert!(b.admit(at(5000)));
    }
}
