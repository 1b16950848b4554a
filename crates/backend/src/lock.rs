//! The workspace's one mutex, [`Lock`]: a `std::sync::Mutex` whose guard survives a panic of
//! another holder (every holder here finishes its update before it can panic), and which
//! counts every acquisition per thread when the `lock-count` feature is on. With
//! `clippy::disallowed_types` forbidding the standard mutex elsewhere, that count is every
//! lock a thread took: the control thread's tests assert it stays zero over steady-state
//! ticks.

#![allow(clippy::disallowed_types)] // the one place the standard mutex is wrapped

use std::sync::{Mutex, MutexGuard};

/// A mutex, counted in tests.
#[derive(Debug, Default)]
pub struct Lock<T>(Mutex<T>);

impl<T> Lock<T> {
    /// A lock around `value`.
    pub const fn new(value: T) -> Self {
        Lock(Mutex::new(value))
    }

    /// The value, once no one else holds it.
    pub fn lock(&self) -> MutexGuard<'_, T> {
        #[cfg(feature = "lock-count")]
        TAKEN.with(|n| n.set(n.get() + 1));
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

#[cfg(feature = "lock-count")]
thread_local! {
    static TAKEN: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// How many [`Lock`]s this thread has taken so far.
#[cfg(feature = "lock-count")]
pub fn locks_taken() -> u64 {
    TAKEN.with(std::cell::Cell::get)
}

#[cfg(all(test, feature = "lock-count"))]
mod tests {
    use super::*;

    #[test]
    fn each_acquisition_on_this_thread_counts() {
        let lock = Lock::new(1);
        let before = locks_taken();
        *lock.lock() += 1;
        let other = std::thread::spawn(move || *lock.lock()).join();
        assert_eq!(other.ok(), Some(2));
        assert_eq!(locks_taken(), before + 1, "the other thread's lock is its own");
    }
}
