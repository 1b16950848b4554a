//! systemd supervision (`Type=notify`, `WatchdogSec=`; `configs/ugv-gateway.service`):
//! READY=1 once the API listens, and WATCHDOG=1 at half the watchdog interval for as long
//! as the control thread's heartbeat is fresh. A stalled control thread stops the pings,
//! and systemd kills and restarts the gateway. Without `NOTIFY_SOCKET` (not under systemd)
//! every call does nothing.

use std::sync::Arc;
use std::time::{Duration, Instant};

use sd_notify::NotifyState;

use crate::core::handoff::Shared;

/// Tells systemd the gateway is up.
pub fn ready() {
    if let Err(e) = sd_notify::notify(false, &[NotifyState::Ready]) {
        tracing::warn!("systemd READY=1 failed: {e}");
    }
}

/// Tells systemd the gateway is stopping.
pub fn stopping() {
    let _ = sd_notify::notify(false, &[NotifyState::Stopping]);
}

/// Starts the watchdog pings when systemd asked for them (`WATCHDOG_USEC` for this pid), on
/// a thread of their own: a send to a notify socket that is not drained blocks only it.
pub fn spawn_watchdog(shared: Arc<Shared>) -> std::io::Result<()> {
    let mut usec = 0;
    if !sd_notify::watchdog_enabled(false, &mut usec) || usec == 0 {
        return Ok(());
    }
    let every = Duration::from_micros(usec) / 2;
    tracing::info!(
        interval_ms = every.as_millis(),
        "systemd watchdog: pinging while the control loop ticks"
    );
    std::thread::Builder::new().name("systemd-watchdog".into()).spawn(move || {
        let mut was_alive = true;
        while shared.running.load(std::sync::atomic::Ordering::Acquire) {
            match shared.control_alive(Instant::now()) {
                Ok(()) => {
                    let _ = sd_notify::notify(false, &[NotifyState::Watchdog]);
                    was_alive = true;
                }
                Err(why) if was_alive => {
                    tracing::error!("systemd watchdog pings stopped: {why}");
                    was_alive = false;
                }
                Err(_) => {}
            }
            std::thread::sleep(every);
        }
    })?;
    Ok(())
}
