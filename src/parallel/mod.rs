//! Threads: the one policy that decides how many threads a call uses, for
//! rollouts and environment batches alike, and the ways of running work on them
//! (a rayon pool, or the spinning helper team of [`spin`]).
//!
//! The thread count of a call is `num_threads` when given, else the environment
//! variable `SOFTSNAKE_NUM_THREADS`, else every CPU this process may use, and
//! never more than those CPUs (more threads than cores only wait for each other).
//! `SOFTSNAKE_PARALLEL=0` means one thread. The variables are read once per
//! process, not per call. Results never depend on the count: every unit of work
//! (a rollout, an environment's step) computes from its own state only.

pub(crate) mod spin;

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

use rayon::prelude::*;

use crate::error::{Result, SnakeError};
use spin::SpinTeam;

/// Largest thread count a call may ask for.
pub const MAX_THREADS: usize = 1024;

/// The environment's say in the thread count, read once.
#[derive(Debug, Clone, Copy)]
struct EnvThreads {
    /// `SOFTSNAKE_NUM_THREADS` (an integer >= 1), or 1 under `SOFTSNAKE_PARALLEL=0`.
    count: Option<usize>,
    /// The CPUs this process may use.
    cpus: usize,
}

fn env_threads() -> EnvThreads {
    static CELL: OnceLock<EnvThreads> = OnceLock::new();
    *CELL.get_or_init(|| {
        let off = std::env::var("SOFTSNAKE_PARALLEL").is_ok_and(|v| v.trim() == "0");
        let count = if off {
            Some(1)
        } else {
            std::env::var("SOFTSNAKE_NUM_THREADS")
                .ok()
                .and_then(|v| v.trim().parse::<usize>().ok())
                .filter(|n| (1..=MAX_THREADS).contains(n))
        };
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        EnvThreads { count, cpus }
    })
}

/// Checks a requested thread count (None: decided by [`resolve_threads`]).
pub fn check_threads(num_threads: Option<usize>) -> Result<()> {
    match num_threads {
        Some(t) if !(1..=MAX_THREADS).contains(&t) => Err(SnakeError::invalid(
            "num_threads",
            t,
            format!("an integer in [1, {MAX_THREADS}] or None"),
        )),
        _ => Ok(()),
    }
}

/// The thread count of a call: `num_threads`, else `SOFTSNAKE_NUM_THREADS`, else
/// every CPU this process may use; at most those CPUs.
pub fn resolve_threads(num_threads: Option<usize>) -> Result<usize> {
    check_threads(num_threads)?;
    let env = env_threads();
    Ok(num_threads.or(env.count).unwrap_or(env.cpus).min(env.cpus))
}

/// A fresh thread pool for a batch of rollouts (a new pool per call, so it is
/// safe after `fork`).
pub(crate) fn rollout_pool(num_threads: Option<usize>) -> Result<rayon::ThreadPool> {
    let n = resolve_threads(num_threads)?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .map_err(|e| SnakeError::Unsupported(format!("could not start {n} threads: {e}")))
}

/// The threads of an environment batch: a rayon pool built on first use, or a
/// team of spinning helpers, owned by the batch and rebuilt in a forked child.
#[derive(Debug)]
pub(crate) struct Threads {
    /// The thread count (resolved when the batch was built).
    count: usize,
    pool: Option<(u32, rayon::ThreadPool)>,
    /// Spinning helpers (`set_spin_wait`), and the next unclaimed index of each
    /// thread's chunk.
    team: Option<SpinTeam>,
    cursors: Vec<AtomicUsize>,
}

impl Threads {
    /// The threads of a batch that asked for `num_threads`.
    pub(crate) fn new(num_threads: Option<usize>) -> Result<Self> {
        Ok(Threads {
            count: resolve_threads(num_threads)?,
            pool: None,
            team: None,
            cursors: Vec::new(),
        })
    }

    /// The thread count.
    pub(crate) fn count(&self) -> usize {
        self.count
    }

    /// Spinning helpers on or off (on only with more than one thread).
    pub(crate) fn set_spin_wait(&mut self, on: bool) {
        self.team = (on && self.count > 1).then(|| SpinTeam::new(self.count, std::time::Duration::from_millis(2)));
    }

    /// Whether spinning helpers are on.
    pub(crate) fn spin_wait(&self) -> bool {
        self.team.is_some()
    }

    /// The pool, built on first use (None when its threads cannot be started: a
    /// memory or process limit; the caller then steps alone).
    fn pool(&mut self) -> Option<&rayon::ThreadPool> {
        let pid = std::process::id();
        if self.pool.as_ref().is_some_and(|(owner, _)| *owner != pid) {
            // a pool inherited through fork has no threads in this process:
            // never touch it (joining would hang), build a new one
            if let Some((_, stale)) = self.pool.take() {
                std::mem::forget(stale);
            }
        }
        if self.pool.is_none() {
            let pool = rayon::ThreadPoolBuilder::new()
                .thread_name(|i| format!("softsnake-{i}"))
                .num_threads(self.count)
                .build()
                .ok()?;
            self.pool = Some((pid, pool));
        }
        self.pool.as_ref().map(|(_, p)| p)
    }

    /// Calls `f(i)` once for every `i` in `0..n`, on this batch's threads (a
    /// handful of items on the calling thread alone). Which thread takes which
    /// `i` varies; `f` must compute from `i`'s own data only.
    pub(crate) fn for_each(&mut self, n: usize, f: &(dyn Fn(usize) + Sync)) {
        // a handful of environments is not worth waking the pool
        if n <= 4 || self.count == 1 {
            (0..n).for_each(f);
            return;
        }
        if let Some(team) = self.team.as_mut() {
            // one contiguous chunk per thread of the team, each thread starting on
            // its own; a thread done with its chunk takes items from the front of
            // the others' (the caller's share may be slower: the learner's work
            // ran on its core in between). Every item is taken exactly once.
            let t = team.threads();
            self.cursors.resize_with(t, Default::default);
            for (k, c) in self.cursors.iter().enumerate() {
                c.store(k * n / t, Ordering::Relaxed);
            }
            let cursors = &self.cursors[..];
            let chunk = |k: usize| {
                for j in 0..t {
                    let c = (k + j) % t;
                    let end = (c + 1) * n / t;
                    loop {
                        let i = cursors[c].fetch_add(1, Ordering::Relaxed);
                        if i >= end {
                            break;
                        }
                        f(i);
                    }
                }
            };
            team.run(&chunk);
        } else if let Some(pool) = self.pool() {
            pool.install(|| (0..n).into_par_iter().with_min_len(4).for_each(f));
        } else {
            (0..n).for_each(f);
        }
    }
}

/// A mutable slice of equal rows that the calls of [`Threads::for_each`] take
/// one row each of, from several threads.
pub(crate) struct Rows<'a, T> {
    ptr: *mut T,
    len: usize,
    width: usize,
    _borrow: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: `row` hands out `&mut` rows to several threads; that is sound for
// `Send` data as long as no row is taken twice at once (`row`'s contract)
unsafe impl<T: Send> Sync for Rows<'_, T> {}

impl<'a, T> Rows<'a, T> {
    /// `data` as rows of `width` items.
    pub(crate) fn new(data: &'a mut [T], width: usize) -> Self {
        Rows {
            ptr: data.as_mut_ptr(),
            len: data.len(),
            width,
            _borrow: std::marker::PhantomData,
        }
    }

    /// Row `i`.
    ///
    /// # Safety
    /// Row `i` must lie inside the slice (`(i + 1) * width <= len`), and no other
    /// reference to row `i` taken from this value may be alive.
    #[allow(clippy::mut_from_ref)]
    #[inline]
    pub(crate) unsafe fn row(&self, i: usize) -> &'a mut [T] {
        debug_assert!((i + 1) * self.width <= self.len, "row {i} outside the slice");
        // SAFETY: inside the slice and not aliased (the caller's promises)
        std::slice::from_raw_parts_mut(self.ptr.add(i * self.width), self.width)
    }
}
