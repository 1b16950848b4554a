//! The gateway's parts under supervision. Every thread and task beside the control loop runs
//! under a name; a panic anywhere is logged once with the thread's name by the panic hook
//! ([`install_panic_hook`]), and a part that panics or returns is counted, shown as degraded
//! (`/healthz`, `/v1/state`) and, where it is supervised ([`thread`], [`task`]), started
//! again after a backoff of 1 s doubling to 30 s (back to 1 s after a minute of running).
//! An input handler ([`guarded`]) loses only the input it panicked on.
//! A back end's own threads are not restarted: the state they carry stops, and the
//! supervisor's state watchdog stops the rover (a fatal `stale_state`), while the part stays
//! degraded until the gateway restarts.

use std::any::Any;
use std::collections::BTreeMap;
use std::future::Future;
use std::panic::AssertUnwindSafe;
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures::FutureExt;
use serde::Serialize;
use ugv_backend::{Lock, inject_panic};

/// The first wait before a part starts again.
pub const FIRST_BACKOFF: Duration = Duration::from_secs(1);
/// The longest wait.
pub const MAX_BACKOFF: Duration = Duration::from_secs(30);
/// A part that ran this long before failing starts again after [`FIRST_BACKOFF`].
const STABLE: Duration = Duration::from_secs(60);

/// One part's health.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, utoipa::ToSchema)]
pub struct PartHealth {
    /// Running now.
    pub running: bool,
    /// Panics and early exits so far.
    pub failures: u64,
}

/// Every named part and its health.
#[derive(Debug, Default)]
pub struct Parts {
    parts: Lock<BTreeMap<String, PartHealth>>,
}

impl Parts {
    /// An empty registry.
    pub fn new() -> Arc<Parts> {
        Arc::default()
    }

    /// `name` runs.
    pub fn started(&self, name: &str) {
        self.parts.lock().entry(name.into()).or_default().running = true;
    }

    /// `name` stopped (a panic, or it returned): counted, and degraded until it starts again.
    pub fn failed(&self, name: &str) {
        let mut parts = self.parts.lock();
        let part = parts.entry(name.into()).or_default();
        part.running = false;
        part.failures += 1;
    }

    /// The parts that are not running, by name.
    pub fn degraded(&self) -> Vec<String> {
        let parts = self.parts.lock();
        parts.iter().filter(|(_, p)| !p.running).map(|(n, _)| n.clone()).collect()
    }

    /// Every part's health, by name.
    pub fn snapshot(&self) -> BTreeMap<String, PartHealth> {
        self.parts.lock().clone()
    }
}

/// Logs every panic once, with its thread's name, and counts it against a thread that is a
/// registered part (a back end's, whose stop the state watchdog turns into a fault). The
/// standard hook's message goes to the log instead of bare stderr.
pub fn install_panic_hook(parts: Arc<Parts>) {
    std::panic::set_hook(Box::new(move |info| {
        let thread = std::thread::current();
        let name = thread.name().unwrap_or("unnamed");
        let message = panic_message(info.payload());
        let at = info.location().map(ToString::to_string).unwrap_or_default();
        tracing::error!(thread = name, at, "panic in thread '{name}': {message}");
        if parts.parts.lock().contains_key(name) {
            parts.failed(name);
        }
    }));
}

/// Registers the back end's thread `name` as a part that is not restarted (see the module).
pub fn vital(parts: &Parts, name: &str) {
    parts.started(name);
}

fn panic_message(payload: &(dyn Any + Send)) -> &str {
    payload
        .downcast_ref::<&str>()
        .copied()
        .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
        .unwrap_or("(not a string)")
}

/// The wait before the next start of a part that ran for `ran` and waited `last` before.
fn next_backoff(last: Duration, ran: Duration) -> Duration {
    if ran >= STABLE { FIRST_BACKOFF } else { (last * 2).clamp(FIRST_BACKOFF, MAX_BACKOFF) }
}

/// Runs `body` on a thread named `name`, started again after each panic or return.
pub fn thread(
    parts: &Arc<Parts>,
    name: &'static str,
    body: impl Fn() + Send + 'static,
) -> std::io::Result<()> {
    let parts = parts.clone();
    parts.started(name);
    std::thread::Builder::new().name(name.into()).spawn(move || {
        let mut backoff = Duration::ZERO;
        loop {
            parts.started(name);
            let began = Instant::now();
            let ended = std::panic::catch_unwind(AssertUnwindSafe(|| {
                inject_panic(name);
                body();
            }));
            backoff = next_backoff(backoff, began.elapsed());
            stopped(&parts, name, ended.is_err(), backoff);
            std::thread::sleep(backoff);
        }
    })?;
    Ok(())
}

/// Runs the future `make` returns as a task named `name`, made and started again after
/// each panic or return; aborting the handle ends it.
pub fn task<F, Fut>(parts: &Arc<Parts>, name: &'static str, make: F) -> tokio::task::JoinHandle<()>
where
    F: Fn() -> Fut + Send + 'static,
    Fut: Future<Output = ()> + Send + 'static,
{
    let parts = parts.clone();
    parts.started(name);
    tokio::spawn(async move {
        let mut backoff = Duration::ZERO;
        loop {
            parts.started(name);
            let began = Instant::now();
            let made = make();
            let run = async move {
                inject_panic(name);
                made.await;
            };
            let ended = AssertUnwindSafe(run).catch_unwind().await;
            backoff = next_backoff(backoff, began.elapsed());
            stopped(&parts, name, ended.is_err(), backoff);
            tokio::time::sleep(backoff).await;
        }
    })
}

/// Runs `handler`, one input's handling inside part `name` (a Zenoh or ROS 2 key's
/// subscriber): a panic there is caught, counted, and costs that input alone — the part
/// takes the next one at once (nothing to back off from: the input was what failed).
pub async fn guarded(parts: &Parts, name: &'static str, handler: impl Future<Output = ()>) {
    let run = async move {
        inject_panic(name);
        handler.await;
    };
    if AssertUnwindSafe(run).catch_unwind().await.is_err() {
        parts.failed(name);
        tracing::warn!(part = name, "{name}: an input's handling panicked; taking the next");
        parts.started(name);
    }
}

fn stopped(parts: &Parts, name: &str, panicked: bool, backoff: Duration) {
    let how = if panicked { "panicked" } else { "returned" };
    // A panic on a part's own thread was counted by the hook already.
    let counted_by_hook = panicked && std::thread::current().name() == Some(name);
    if !counted_by_hook {
        parts.failed(name);
    }
    tracing::warn!(part = name, "{name} {how}: starting it again in {backoff:?}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_backoff_doubles_to_its_cap_and_resets_after_a_stable_run() {
        let short = Duration::from_millis(10);
        let mut b = Duration::ZERO;
        let waits: Vec<u64> = (0..7)
            .map(|_| {
                b = next_backoff(b, short);
                b.as_secs()
            })
            .collect();
        assert_eq!(waits, [1, 2, 4, 8, 16, 30, 30]);
        assert_eq!(next_backoff(MAX_BACKOFF, STABLE), FIRST_BACKOFF);
    }

    #[tokio::test]
    async fn an_input_whose_handling_panics_costs_that_input_alone() {
        let parts = Parts::new();
        parts.started("test-input");
        ugv_backend::panic_once_in(["test-input"]).unwrap();
        let handled = std::sync::atomic::AtomicU32::new(0);
        for _ in 0..3 {
            guarded(&parts, "test-input", async {
                handled.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            })
            .await;
        }
        assert_eq!(handled.into_inner(), 2, "the first input panicked, the next two ran");
        assert_eq!(parts.snapshot()["test-input"], PartHealth { running: true, failures: 1 });
    }

    #[test]
    fn a_failed_part_is_degraded_until_it_starts_again() {
        let parts = Parts::new();
        parts.started("gcs-rx");
        parts.started("zenoh");
        assert!(parts.degraded().is_empty());
        parts.failed("gcs-rx");
        assert_eq!(parts.degraded(), ["gcs-rx"]);
        parts.started("gcs-rx");
        assert!(parts.degraded().is_empty());
        assert_eq!(parts.snapshot()["gcs-rx"], PartHealth { running: true, failures: 1 });
    }
}
