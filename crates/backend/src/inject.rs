//! A test hook for supervision: each part named to [`panic_once_in`] (the gateway's hidden
//! `--inject-panic NAME[:SECONDS],…`) panics once, the first time it calls [`inject_panic`]
//! with its name at least that many seconds after the naming (at its start, without
//! them); a restarted part runs normally. Nothing is named unless a test asks.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::Lock;

static PENDING: Lock<BTreeMap<String, Instant>> = Lock::new(BTreeMap::new());
/// Anything named at all: without it, [`inject_panic`] (called in receive loops) takes no lock.
static ANY: AtomicBool = AtomicBool::new(false);

/// Makes each of `parts` (`name` or `name:seconds`) panic once, at its first call of
/// [`inject_panic`] once the seconds have passed.
pub fn panic_once_in<'a>(parts: impl IntoIterator<Item = &'a str>) -> Result<(), String> {
    let now = Instant::now();
    let mut pending = PENDING.lock();
    for part in parts {
        let (name, after) = match part.split_once(':') {
            Some((name, s)) => {
                let s: f64 = s.parse().map_err(|_| format!("{part:?}: expected NAME:SECONDS"))?;
                let after = Duration::try_from_secs_f64(s).map_err(|e| format!("{part:?}: {e}"))?;
                (name, after)
            }
            None => (part, Duration::ZERO),
        };
        pending.insert(name.into(), now + after);
        ANY.store(true, Ordering::Release);
    }
    Ok(())
}

/// Panics if `part` was named to [`panic_once_in`], its time has come, and it has not
/// panicked since.
pub fn inject_panic(part: &str) {
    if !ANY.load(Ordering::Acquire) {
        return;
    }
    let mut pending = PENDING.lock();
    if pending.get(part).is_some_and(|at| Instant::now() >= *at) {
        pending.remove(part);
        drop(pending);
        panic!("injected panic in {part} (--inject-panic)");
    }
}
