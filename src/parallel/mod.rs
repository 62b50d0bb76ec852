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

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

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

/// The warning for a requested thread count above the CPUs this process may
/// use (the count is capped at them, [`resolve_threads`]); None otherwise.
#[cfg_attr(not(feature = "python"), allow(dead_code))]
pub fn capped_warning(num_threads: Option<usize>) -> Option<String> {
    let cpus = env_threads().cpus;
    match num_threads {
        Some(n) if n > cpus => Some(format!(
            "num_threads={n} is more than the {cpus} CPUs this process may use; running on {cpus} threads"
        )),
        _ => None,
    }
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
    /// Whether the threads pay: measured, call by call ([`Choice`]).
    choice: Choice,
    /// Bit k: thread k (mod 64) has run an item of a parallel call.
    worked: AtomicU64,
    /// Test hook ([`Threads::uncapped`]): one fixed contiguous chunk per thread,
    /// every thread called, no stealing; every thread surely works.
    fixed_split: bool,
}

/// Runs on all of a batch's threads or on the caller alone, whichever the
/// measured call times say is faster.
///
/// More threads are not always faster: on a busy machine, or beside a learner
/// whose own threads (torch, BLAS) want the cores, a helper may not get a core
/// when the step needs it, and waking or waiting for it costs more than its share
/// of the work; a small batch is not worth waking sleeping workers for. So every
/// call is timed: the mode in use keeps a moving average of its call times, and
/// now and then one call runs the other way. A probe that is clearly faster
/// switches the mode; one that is not doubles the calls until the next probe (up
/// to [`Choice::MAX_INTERVAL`]), so a mode that does not pay costs almost nothing.
/// Results never depend on the mode: each item computes from its own data.
#[derive(Debug, Clone)]
pub(crate) struct Choice {
    /// Whether the threads are used at all (off: always all threads).
    adaptive: bool,
    /// The mode in use: the caller alone.
    solo: bool,
    /// Moving average of the call times in that mode (zero: none yet).
    mean: Duration,
    /// Calls until the next probe, and the interval after it.
    until_probe: u32,
    interval: u32,
    /// Calls run on all threads and on the caller alone.
    counts: [u64; 2],
}

impl Choice {
    const FIRST_INTERVAL: u32 = 16;
    const MAX_INTERVAL: u32 = 1024;

    fn new() -> Self {
        Choice {
            adaptive: true,
            solo: false,
            mean: Duration::ZERO,
            until_probe: Self::FIRST_INTERVAL,
            interval: Self::FIRST_INTERVAL,
            counts: [0; 2],
        }
    }

    /// Whether the next call runs on the caller alone, and whether it is a probe.
    fn next(&self) -> (bool, bool) {
        if !self.adaptive {
            return (false, false);
        }
        let probe = self.until_probe == 0;
        (self.solo ^ probe, probe)
    }

    /// What a call took.
    fn learn(&mut self, solo: bool, probe: bool, took: Duration) {
        self.counts[usize::from(solo)] += 1;
        if !self.adaptive {
            return;
        }
        if !probe {
            self.mean = if self.mean.is_zero() {
                took
            } else {
                (self.mean * 7 + took) / 8
            };
            self.until_probe = self.until_probe.saturating_sub(1);
            return;
        }
        if took * 8 < self.mean * 7 {
            // the other mode is clearly faster: use it, and probe back soon
            self.solo = solo;
            self.mean = took;
            self.interval = Self::FIRST_INTERVAL;
        } else {
            self.interval = (self.interval * 2).min(Self::MAX_INTERVAL);
        }
        self.until_probe = self.interval;
    }
}

impl Threads {
    /// The threads of a batch that asked for `num_threads`.
    pub(crate) fn new(num_threads: Option<usize>) -> Result<Self> {
        Ok(Threads {
            count: resolve_threads(num_threads)?,
            pool: None,
            team: None,
            cursors: Vec::new(),
            choice: Choice::new(),
            worked: AtomicU64::new(0),
            fixed_split: false,
        })
    }

    /// Threads of `count`, not capped at the CPUs, each given one fixed
    /// contiguous chunk of every call, never adapted (for tests of the splitting:
    /// every thread surely works, whatever the machine's load).
    pub(crate) fn uncapped(count: usize) -> Result<Self> {
        check_threads(Some(count))?;
        let mut t = Threads::new(Some(1))?;
        t.count = count;
        t.fixed_split = true;
        t.choice.adaptive = false;
        Ok(t)
    }

    /// Bit k set: thread k (mod 64; 0 is the caller or the pool's first) has run
    /// an item of a parallel call since the batch was built.
    pub(crate) fn worked(&self) -> u64 {
        self.worked.load(Ordering::Relaxed)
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

    /// Whether [`Threads::for_each_timed`] may run on the caller alone when that
    /// is measured to be faster (on by default; off: always on every thread).
    pub(crate) fn set_adaptive(&mut self, on: bool) {
        self.choice.adaptive = on;
    }

    /// Calls of [`Threads::for_each_timed`] run on all threads and on the caller alone.
    pub(crate) fn mode_counts(&self) -> [u64; 2] {
        self.choice.counts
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
        if n <= 4 || self.count == 1 || (self.choice.adaptive && self.choice.solo) {
            (0..n).for_each(f);
            return;
        }
        self.for_each_parallel(n, f);
    }

    /// [`Threads::for_each`] for a call that repeats (an environment step): timed,
    /// on all threads or on the caller alone as [`Choice`] decides.
    pub(crate) fn for_each_timed(&mut self, n: usize, f: &(dyn Fn(usize) + Sync)) {
        if n <= 4 || self.count == 1 {
            (0..n).for_each(f);
            return;
        }
        let (solo, probe) = self.choice.next();
        let start = Instant::now();
        if solo {
            (0..n).for_each(f);
        } else {
            self.for_each_parallel(n, f);
        }
        self.choice.learn(solo, probe, start.elapsed());
    }

    fn for_each_parallel(&mut self, n: usize, f: &(dyn Fn(usize) + Sync)) {
        if self.fixed_split {
            let t = self.count;
            let has_pool = self.team.is_none() && self.pool().is_some();
            let worked = &self.worked;
            let chunk = |k: usize| {
                for i in k * n / t..(k + 1) * n / t {
                    f(i);
                }
                worked.fetch_or(1 << (k % 64), Ordering::Relaxed);
            };
            if let Some(team) = self.team.as_mut() {
                team.run_all(&chunk);
            } else if let (true, Some((_, pool))) = (has_pool, self.pool.as_ref()) {
                pool.broadcast(|ctx| chunk(ctx.index()));
            } else {
                (0..t).for_each(chunk);
            }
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
            let worked = &self.worked;
            let chunk = |k: usize| {
                let mut ran = false;
                for j in 0..t {
                    let c = (k + j) % t;
                    let end = (c + 1) * n / t;
                    loop {
                        let i = cursors[c].fetch_add(1, Ordering::Relaxed);
                        if i >= end {
                            break;
                        }
                        f(i);
                        ran = true;
                    }
                }
                if ran {
                    worked.fetch_or(1 << (k % 64), Ordering::Relaxed);
                }
            };
            team.run(&chunk);
        } else if self.pool().is_some() {
            let worked = &self.worked;
            let mark = || {
                let k = rayon::current_thread_index().unwrap_or(0);
                worked.fetch_or(1 << (k % 64), Ordering::Relaxed);
            };
            let pool = self.pool.as_ref().map(|(_, p)| p).expect("built above");
            pool.install(|| (0..n).into_par_iter().for_each_init(mark, |_, i| f(i)));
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

#[cfg(test)]
mod tests {
    use super::*;

    fn us(n: u64) -> Duration {
        Duration::from_micros(n)
    }

    #[test]
    fn the_choice_keeps_the_faster_mode_and_probes_the_other_ever_more_rarely() {
        let mut c = Choice::new();
        // threads take 100 us a call, the caller alone 300 us
        let took = |solo: bool| if solo { us(300) } else { us(100) };
        let mut probes = Vec::new();
        for call in 0..5000 {
            let (solo, probe) = c.next();
            if probe {
                probes.push(call);
            }
            c.learn(solo, probe, took(solo));
        }
        assert!(!c.solo);
        // probes at 16, then after 32, 64, ... calls, at most one in 1024
        assert_eq!(&probes[..3], &[16, 49, 114]);
        assert!(probes
            .windows(2)
            .all(|w| w[1] - w[0] <= Choice::MAX_INTERVAL as usize + 1));
        assert_eq!(c.counts[1], probes.len() as u64);
    }

    #[test]
    fn the_choice_leaves_threads_that_do_not_pay_and_comes_back_when_they_do() {
        let mut c = Choice::new();
        let mut threads_cost = us(900);
        let mut back_at = None;
        for call in 0..4000 {
            if call == 2000 {
                // the machine frees up: the threads pay again
                threads_cost = us(50);
                // on the threads: the first 16 calls and a probe after 16, 32, ... 1024 calls
                assert!(c.solo);
                assert!(c.counts[0] <= 16 + 7, "{:?}", c.counts);
            }
            let (solo, probe) = c.next();
            c.learn(solo, probe, if solo { us(200) } else { threads_cost });
            if call >= 2000 && back_at.is_none() && !c.solo {
                back_at = Some(call);
            }
        }
        let back_at = back_at.expect("never went back to the threads once they paid");
        assert!(
            back_at <= 2000 + Choice::MAX_INTERVAL as usize,
            "back at call {back_at}"
        );
    }

    #[test]
    fn without_adaptation_every_call_runs_on_the_threads() {
        let mut c = Choice::new();
        c.adaptive = false;
        for _ in 0..100 {
            let (solo, probe) = c.next();
            assert!(!solo && !probe);
            c.learn(solo, probe, us(1));
        }
        assert_eq!(c.counts, [100, 0]);
    }
}
