//! Locks that survive a panic elsewhere.
//!
//! A panic while one of the library's mutexes is held (a user's request handler, say, which
//! runs on a connection task) would poison it, and every later `lock().unwrap()` on it would
//! panic too: one bad callback would take the whole port down. The data behind these locks
//! (queues, connection lists, buffer pools) stays well-formed at every point a panic can
//! happen, so the library takes the lock back instead.

use std::sync::{Condvar, Mutex, MutexGuard, PoisonError, WaitTimeoutResult};
use std::time::Duration;

/// [`Mutex::lock`] that takes a poisoned lock back.
pub(crate) trait Relock<T> {
    /// Locks, ignoring poisoning.
    fn locked(&self) -> MutexGuard<'_, T>;
}

impl<T> Relock<T> for Mutex<T> {
    fn locked(&self) -> MutexGuard<'_, T> {
        self.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// [`Condvar`] waits that take a poisoned lock back.
pub(crate) trait Rewait {
    /// [`Condvar::wait`], ignoring poisoning.
    fn wait_relock<'a, T>(&self, guard: MutexGuard<'a, T>) -> MutexGuard<'a, T>;
    /// [`Condvar::wait_timeout`], ignoring poisoning.
    fn wait_timeout_relock<'a, T>(
        &self,
        guard: MutexGuard<'a, T>,
        d: Duration,
    ) -> (MutexGuard<'a, T>, WaitTimeoutResult);
}

impl Rewait for Condvar {
    fn wait_relock<'a, T>(&self, guard: MutexGuard<'a, T>) -> MutexGuard<'a, T> {
        self.wait(guard).unwrap_or_else(PoisonError::into_inner)
    }
    fn wait_timeout_relock<'a, T>(
        &self,
        guard: MutexGuard<'a, T>,
        d: Duration,
    ) -> (MutexGuard<'a, T>, WaitTimeoutResult) {
        self.wait_timeout(guard, d).unwrap_or_else(PoisonError::into_inner)
    }
}
