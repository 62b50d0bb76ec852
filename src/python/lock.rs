//! The lock around a batch that Python threads share: one call at a time, the
//! GIL released while a call waits for it (and while the core steps), Ctrl-C
//! answered while waiting, and a forked child never blocked by a lock that a
//! thread of its parent held at the fork.

use std::cell::UnsafeCell;
use std::ops::{Deref, DerefMut};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use pyo3::prelude::*;

/// A mutual-exclusion lock whose state names the process of its holder.
pub(crate) struct ForkLock<T> {
    /// 0: free; otherwise `pid << 1 | 1` of the holder's process.
    state: AtomicU64,
    data: UnsafeCell<T>,
}

// SAFETY: the data is only reached through a guard, and one guard exists at a
// time (the state's compare-exchange); `T: Send` lets it move between threads
unsafe impl<T: Send> Sync for ForkLock<T> {}
unsafe impl<T: Send> Send for ForkLock<T> {}

/// Access to the locked data; unlocks when dropped.
pub(crate) struct Guard<'a, T> {
    lock: &'a ForkLock<T>,
    /// The lock was taken over from a thread of the parent process (a fork
    /// happened while it was held): the data may be halfway through a call.
    pub inherited: bool,
}

// SAFETY: a guard only hands out the data it owns exclusively
unsafe impl<T: Send> Send for Guard<'_, T> {}

impl<T> ForkLock<T> {
    pub(crate) fn new(data: T) -> Self {
        ForkLock {
            state: AtomicU64::new(0),
            data: UnsafeCell::new(data),
        }
    }

    /// Takes the lock, waiting with the GIL released; a pending signal
    /// (Ctrl-C) ends the wait with its Python exception.
    pub(crate) fn lock(&self, py: Python<'_>) -> PyResult<Guard<'_, T>> {
        let pid = u64::from(std::process::id());
        let mine = pid << 1 | 1;
        let mut wait = Duration::from_micros(2);
        loop {
            let cur = self.state.load(Ordering::Acquire);
            if cur == 0 {
                if self
                    .state
                    .compare_exchange(0, mine, Ordering::Acquire, Ordering::Relaxed)
                    .is_ok()
                {
                    return Ok(Guard {
                        lock: self,
                        inherited: false,
                    });
                }
                continue;
            }
            if cur >> 1 != pid {
                // held by a thread of the process this one was forked from: that
                // thread does not exist here and never unlocks
                if self
                    .state
                    .compare_exchange(cur, mine, Ordering::Acquire, Ordering::Relaxed)
                    .is_ok()
                {
                    return Ok(Guard {
                        lock: self,
                        inherited: true,
                    });
                }
                continue;
            }
            py.check_signals()?;
            py.detach(|| std::thread::sleep(wait));
            wait = (wait * 2).min(Duration::from_micros(500));
        }
    }
}

impl<T> Deref for Guard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        // SAFETY: this guard holds the lock
        unsafe { &*self.lock.data.get() }
    }
}

impl<T> DerefMut for Guard<'_, T> {
    fn deref_mut(&mut self) -> &mut T {
        // SAFETY: this guard holds the lock, and `&mut self` makes the borrow unique
        unsafe { &mut *self.lock.data.get() }
    }
}

impl<T> Drop for Guard<'_, T> {
    fn drop(&mut self) {
        self.lock.state.store(0, Ordering::Release);
    }
}
