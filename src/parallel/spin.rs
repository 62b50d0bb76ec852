//! A team of helper threads that wait for work by spinning before they sleep.
//!
//! A training loop steps its batch every few hundred microseconds, with the
//! learner's work in between. A sleeping worker takes tens of microseconds to
//! wake (a futex round trip, more in a virtual machine), as long as the batch
//! step of a few dozen snakes itself: rayon's pool, whose workers sleep soon
//! after their work is done, then makes a two-thread step slower than one
//! thread. The helpers here keep spinning for [`SpinTeam::new`]'s `spin` after
//! each job (like OpenMP's active wait policy) and only then sleep on a condition
//! variable, so a step that follows within that time starts on all threads at
//! once. Spinning uses a core that is otherwise idle only when there is one
//! (the learner on one thread, a two-core machine): it is opt-in
//! (`Batch::set_spin_wait`).
//!
//! Work is a shared `Fn(k)` called once for every chunk index k in 0..n: chunk 0
//! on the calling thread, the others on the helpers; `run` returns when all are
//! done, so the closure may borrow from the caller's stack. The helpers of a
//! team inherited through `fork` do not exist in the child: a team notices the
//! new process id and starts new ones.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::time::{Duration, Instant};

use sync::{fence, relax, Arc, AtomicBool, AtomicU64, Builder, Condvar, JoinHandle, Mutex, Ordering};

/// The synchronisation the team is built of: the standard library's, or under
/// `--cfg loom` the loom model checker's, which explores the interleavings of
/// the handshake (`cargo test --lib loom` with `RUSTFLAGS="--cfg loom"`).
#[cfg(not(loom))]
mod sync {
    pub(super) use std::sync::atomic::{fence, AtomicBool, AtomicU64, Ordering};
    pub(super) use std::sync::{Arc, Condvar, Mutex};
    pub(super) use std::thread::{Builder, JoinHandle};

    /// One turn of a wait for another thread: spin a little, then give the core
    /// away (it may be the one the other thread waits for).
    #[inline]
    pub(super) fn relax(turn: u32) {
        if turn < 1 << 12 {
            std::hint::spin_loop();
        } else {
            std::thread::yield_now();
        }
    }
}

#[cfg(loom)]
mod sync {
    pub(super) use loom::sync::atomic::{fence, AtomicBool, AtomicU64, Ordering};
    pub(super) use loom::sync::{Arc, Condvar, Mutex};
    pub(super) use loom::thread::{Builder, JoinHandle};

    /// One turn of a wait: a yield, so that the model checker runs the others.
    pub(super) fn relax(turn: u32) {
        loom::thread::yield_now();
    }
}

/// The job of one round: a pointer to the caller's closure and the chunk index.
#[derive(Clone, Copy)]
struct Job {
    f: *const (dyn Fn(usize) + Sync + 'static),
    k: usize,
}

// SAFETY: the closure is Sync and outlives the round (`run` waits for it).
unsafe impl Send for Job {}

struct Shared {
    /// Round posted by the caller, round finished by the helper.
    posted: AtomicU64,
    done: AtomicU64,
    job: Mutex<Option<Job>>,
    parked: AtomicBool,
    stop: AtomicBool,
    panicked: AtomicBool,
    lock: Mutex<()>,
    wake: Condvar,
}

impl Shared {
    fn notify(&self) {
        // the helper sets `parked` and re-reads `posted`/`stop` under `lock`
        // before it waits, so either it sees the new round or we see it parked:
        // a store then a load on each side, which only a full fence on both
        // sides orders (the caller stored `posted` or `stop` just before)
        fence(Ordering::SeqCst);
        if self.parked.load(Ordering::SeqCst) {
            let _g = self.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.wake.notify_one();
        }
    }
}

struct Helper {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
    /// Rounds left without a job for this helper, and how many the next job
    /// taken back will skip: a helper that keeps being too late (no core for it)
    /// is asked ever more rarely, so that waking it costs nothing.
    skip: u32,
    backoff: u32,
    /// Whether this round's job was posted to it.
    posted_now: bool,
}

/// The most rounds a helper that was too late goes without a job.
const MAX_SKIP: u32 = 1024;

/// How a helper waits for its next job: how long it may spin before it sleeps.
///
/// The budget adapts to what spinning gains. A job that arrives while the helper
/// spins started without a wake-up, and the budget stays. A job that arrives
/// after the helper fell asleep shows the gap between jobs: when a spin of twice
/// that gap fits in the largest budget, the budget becomes that (spinning would
/// have paid); when the gap is longer, spinning cannot pay and the helper sleeps
/// at once until a gap fits again. A helper that finds itself preempted while
/// spinning (a check of the clock that comes late: the process has no spare CPU,
/// another program or the caller's own threads want the core) stops spinning for
/// the next [`Backoff::COOLDOWN`] jobs, so that it never takes a core the caller
/// needs.
#[derive(Debug)]
struct Backoff {
    max: Duration,
    budget: Duration,
    cooldown: u32,
}

impl Backoff {
    /// A clock check that comes this much later than the one before was a preemption.
    const PREEMPTED: Duration = Duration::from_micros(200);
    /// Jobs without spinning after a preemption.
    const COOLDOWN: u32 = 64;

    fn new(max: Duration) -> Self {
        Backoff {
            max,
            budget: max,
            cooldown: 0,
        }
    }

    /// The spin budget for the next wait.
    fn budget(&self) -> Duration {
        if self.cooldown > 0 {
            Duration::ZERO
        } else {
            self.budget
        }
    }

    /// What the last wait showed: how long it lasted, whether it slept, whether
    /// the helper was preempted while spinning.
    fn learn(&mut self, waited: Duration, slept: bool, preempted: bool) {
        self.cooldown = self.cooldown.saturating_sub(1);
        if preempted {
            self.cooldown = Self::COOLDOWN;
        } else if slept {
            self.budget = if waited * 2 <= self.max {
                waited * 2
            } else {
                Duration::ZERO
            };
        }
    }
}

/// Waits until `ready`, spinning up to `budget` first. Returns whether it slept
/// and whether it was preempted while spinning.
fn wait_for_job(sh: &Shared, budget: Duration, ready: &dyn Fn(&Shared) -> bool) -> (bool, bool) {
    let start = Instant::now();
    let mut last_check = start;
    let mut preempted = false;
    let mut k = 0u32;
    while !budget.is_zero() && !ready(sh) {
        relax(0);
        k = k.wrapping_add(1);
        if k % 256 == 0 {
            let now = Instant::now();
            if now - last_check > Backoff::PREEMPTED {
                preempted = true;
                break;
            }
            if now - start > budget {
                break;
            }
            last_check = now;
        }
    }
    if ready(sh) {
        return (false, preempted);
    }
    let mut g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
    sh.parked.store(true, Ordering::SeqCst);
    // pairs with the fence in `Shared::notify`
    fence(Ordering::SeqCst);
    while !ready(sh) {
        g = sh.wake.wait(g).unwrap_or_else(|e| e.into_inner());
    }
    sh.parked.store(false, Ordering::SeqCst);
    (true, preempted)
}

fn helper_loop(sh: &Shared, spin: Duration) {
    let mut last = 0u64;
    let mut backoff = Backoff::new(spin);
    loop {
        let ready = |sh: &Shared| sh.posted.load(Ordering::SeqCst) != last || sh.stop.load(Ordering::SeqCst);
        if !ready(sh) {
            let start = Instant::now();
            let (slept, preempted) = wait_for_job(sh, backoff.budget(), &ready);
            backoff.learn(start.elapsed(), slept, preempted);
        }
        if sh.stop.load(Ordering::SeqCst) {
            return;
        }
        last = sh.posted.load(Ordering::SeqCst);
        let job = sh.job.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(Job { f, k }) = job {
            // SAFETY: `run` keeps the closure alive until `done` reaches `last`
            // (or it took the job back before this helper could take it)
            let r = catch_unwind(AssertUnwindSafe(|| unsafe { (*f)(k) }));
            if r.is_err() {
                sh.panicked.store(true, Ordering::SeqCst);
            }
        }
        sh.done.store(last, Ordering::SeqCst);
    }
}

/// `n - 1` spinning helper threads and the calling thread.
pub(crate) struct SpinTeam {
    helpers: Vec<Helper>,
    pid: u32,
    spin: Duration,
    threads: usize,
}

impl std::fmt::Debug for SpinTeam {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SpinTeam")
            .field("threads", &self.threads)
            .field("spin", &self.spin)
            .finish()
    }
}

impl SpinTeam {
    /// A team of `threads` (the caller and `threads - 1` helpers started on
    /// first use) whose helpers spin for `spin` after each job before they sleep.
    pub(crate) fn new(threads: usize, spin: Duration) -> Self {
        SpinTeam {
            helpers: Vec::new(),
            pid: std::process::id(),
            spin,
            threads: threads.max(1),
        }
    }

    /// Threads of the team, the caller included.
    pub(crate) fn threads(&self) -> usize {
        self.threads
    }

    fn ensure_helpers(&mut self) {
        let pid = std::process::id();
        if pid != self.pid {
            // inherited through fork: the threads are gone, never join them
            std::mem::forget(std::mem::take(&mut self.helpers));
            self.pid = pid;
        }
        while self.helpers.len() + 1 < self.threads {
            let shared = Arc::new(Shared {
                posted: AtomicU64::new(0),
                done: AtomicU64::new(0),
                job: Mutex::new(None),
                parked: AtomicBool::new(false),
                stop: AtomicBool::new(false),
                panicked: AtomicBool::new(false),
                lock: Mutex::new(()),
                wake: Condvar::new(),
            });
            let sh = Arc::clone(&shared);
            let spin = self.spin;
            let spawned = Builder::new()
                .name(format!("softsnake-spin-{}", self.helpers.len() + 1))
                .spawn(move || helper_loop(&sh, spin));
            let Ok(handle) = spawned else {
                // no thread to be had (a memory or process limit): the team runs
                // with the helpers it has, the caller alone at worst; every item
                // is still taken, since each thread drains the others' chunks
                break;
            };
            self.helpers.push(Helper {
                shared,
                handle: Some(handle),
                skip: 0,
                backoff: 0,
                posted_now: false,
            });
        }
    }

    /// Calls `f(0)` on this thread and `f(k)` for k in 1..threads on the helpers,
    /// and returns once every call has returned. A helper that has not taken its
    /// job by the time `f(0)` returns (asleep, preempted, or never started: a
    /// memory or process limit) gets no call this round, so `f(0)` alone must be
    /// able to do all the work (as [`super::Threads::for_each`]'s chunks do: each
    /// call drains the others'). A panic in any call is raised here after all
    /// calls ended.
    pub(crate) fn run(&mut self, f: &(dyn Fn(usize) + Sync)) {
        self.run_with(f, true);
    }

    /// [`SpinTeam::run`] that calls `f(k)` for every k, waiting for each helper
    /// to take its job (for tests of static splits).
    pub(crate) fn run_all(&mut self, f: &(dyn Fn(usize) + Sync)) {
        self.run_with(f, false);
    }

    fn run_with(&mut self, f: &(dyn Fn(usize) + Sync), take_back: bool) {
        self.ensure_helpers();
        // SAFETY: only the lifetime is erased; the helpers call `f` before their
        // `done` reaches this round, and this function waits for that below
        // (also when `f(0)` panics)
        let fp: *const (dyn Fn(usize) + Sync + 'static) = unsafe {
            std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const (dyn Fn(usize) + Sync + 'static)>(f)
        };
        for (i, h) in self.helpers.iter_mut().enumerate() {
            h.posted_now = !take_back || h.skip == 0;
            if !h.posted_now {
                h.skip -= 1;
                continue;
            }
            let sh = &h.shared;
            *sh.job.lock().unwrap_or_else(|e| e.into_inner()) = Some(Job { f: fp, k: i + 1 });
            sh.posted.fetch_add(1, Ordering::SeqCst);
            sh.notify();
        }
        let own = catch_unwind(AssertUnwindSafe(|| f(0)));
        let mut helper_panicked = false;
        for h in &mut self.helpers {
            if !h.posted_now {
                continue;
            }
            let sh = &h.shared;
            // a helper that has not taken its job yet (asleep, or without a core)
            // never will: the job is taken back, and `f(0)` has done its items
            // already (each call drains the others' chunks), so nothing waits for
            // it; it goes without jobs for a while, longer each time
            if take_back && sh.job.lock().unwrap_or_else(|e| e.into_inner()).take().is_some() {
                h.backoff = (h.backoff * 2).clamp(1, MAX_SKIP);
                h.skip = h.backoff;
                continue;
            }
            h.backoff = 0;
            let round = sh.posted.load(Ordering::SeqCst);
            let mut turn = 0u32;
            while sh.done.load(Ordering::SeqCst) != round {
                // the helper is inside an item
                relax(turn);
                turn = turn.saturating_add(1);
            }
            helper_panicked |= sh.panicked.swap(false, Ordering::SeqCst);
        }
        if let Err(p) = own {
            std::panic::resume_unwind(p);
        }
        assert!(!helper_panicked, "a batch helper thread panicked");
    }
}

impl Drop for SpinTeam {
    fn drop(&mut self) {
        if std::process::id() != self.pid {
            std::mem::forget(std::mem::take(&mut self.helpers));
            return;
        }
        for h in &mut self.helpers {
            h.shared.stop.store(true, Ordering::SeqCst);
            let _g = h.shared.lock.lock().unwrap_or_else(|e| e.into_inner());
            h.shared.wake.notify_one();
        }
        for h in &mut self.helpers {
            if let Some(j) = h.handle.take() {
                let _ = j.join();
            }
        }
    }
}

#[cfg(all(test, not(loom)))]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn every_round_calls_the_caller_and_each_helper_at_most_once() {
        let mut team = SpinTeam::new(3, Duration::from_micros(200));
        let counts: Vec<AtomicUsize> = (0..3).map(|_| AtomicUsize::new(0)).collect();
        let mut helper_calls = 0;
        for round in 0..2000 {
            if round % 500 == 0 {
                // long enough for the helpers to fall asleep: they must wake
                std::thread::sleep(Duration::from_millis(2));
            }
            let before: Vec<usize> = counts.iter().map(|c| c.load(Ordering::SeqCst)).collect();
            team.run(&|k| {
                counts[k].fetch_add(1, Ordering::SeqCst);
                // long enough for a spinning or woken helper to take its job
                std::thread::sleep(Duration::from_micros(50));
            });
            assert_eq!(counts[0].load(Ordering::SeqCst), round + 1);
            for (c, b) in counts.iter().zip(&before).skip(1) {
                let d = c.load(Ordering::SeqCst) - b;
                assert!(d <= 1, "a helper called {d} times in one round");
                helper_calls += d;
            }
        }
        // the helpers do take part (they are not all taken back)
        assert!(helper_calls > 2000, "helpers took only {helper_calls} of 4000 jobs");
    }

    #[test]
    fn a_job_the_caller_finishes_alone_does_not_wait_for_a_sleeping_helper() {
        // a helper that never spins sleeps between jobs; draining work from the
        // caller covers every item whether or not the helper wakes in time
        let mut team = SpinTeam::new(2, Duration::ZERO);
        for _ in 0..500 {
            let items: Vec<AtomicUsize> = (0..64).map(|_| AtomicUsize::new(0)).collect();
            let next = AtomicUsize::new(0);
            team.run(&|_| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= items.len() {
                    break;
                }
                items[i].fetch_add(1, Ordering::SeqCst);
            });
            assert!(items.iter().all(|c| c.load(Ordering::SeqCst) == 1));
        }
    }

    #[test]
    fn the_spin_budget_follows_the_gap_and_stops_after_a_preemption() {
        let max = Duration::from_millis(2);
        let mut b = Backoff::new(max);
        assert_eq!(b.budget(), max);
        // a job that came while spinning keeps the budget
        b.learn(Duration::from_micros(300), false, false);
        assert_eq!(b.budget(), max);
        // slept through a short gap: spin twice that gap next time
        b.learn(Duration::from_micros(400), true, false);
        assert_eq!(b.budget(), Duration::from_micros(800));
        // a gap too long to spin through: sleep at once
        b.learn(Duration::from_millis(5), true, false);
        assert_eq!(b.budget(), Duration::ZERO);
        b.learn(Duration::from_micros(100), true, false);
        assert_eq!(b.budget(), Duration::from_micros(200));
        // preempted while spinning: no spinning for COOLDOWN jobs
        b.learn(Duration::from_micros(100), false, true);
        for _ in 0..Backoff::COOLDOWN {
            assert_eq!(b.budget(), Duration::ZERO);
            b.learn(Duration::from_micros(100), true, false);
        }
        assert_eq!(b.budget(), Duration::from_micros(200));
    }

    #[test]
    fn a_panic_in_a_helper_reaches_the_caller_and_the_team_goes_on() {
        let mut team = SpinTeam::new(2, Duration::from_micros(50));
        // the caller's call waits until the helper has started its own (else the
        // helper's job would be taken back unrun)
        let started = AtomicUsize::new(0);
        let wait_for_helper = || {
            let t0 = Instant::now();
            while started.load(Ordering::SeqCst) == 0 && t0.elapsed() < Duration::from_secs(10) {
                std::thread::yield_now();
            }
        };
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.run(&|k| {
                if k == 1 {
                    started.fetch_add(1, Ordering::SeqCst);
                    panic!("chunk 1");
                }
                wait_for_helper();
            })
        }));
        assert!(r.is_err());
        started.store(0, Ordering::SeqCst);
        let hits = AtomicUsize::new(0);
        team.run(&|k| {
            if k == 1 {
                started.fetch_add(1, Ordering::SeqCst);
            } else {
                wait_for_helper();
            }
            hits.fetch_add(1, Ordering::SeqCst);
        });
        assert_eq!(hits.load(Ordering::SeqCst), 2);
    }
}

/// The handshake under the loom model checker: every interleaving of the caller
/// and a helper (within loom's preemption bound), over two rounds, the helper
/// asleep or not, its job taken back or not.
#[cfg(all(test, loom))]
mod loom_tests {
    use super::*;
    use loom::sync::atomic::AtomicUsize;

    #[test]
    fn every_item_runs_once_and_a_round_ends_after_every_call_it_made() {
        let mut model = loom::model::Builder::new();
        // the waits yield in loops: allow their branches; two preemptions cover
        // the handshake's races (a post against a park, a take-back against a take)
        model.max_branches = 1_000_000;
        model.preemption_bound = Some(2);
        model.check(|| {
            let mut team = SpinTeam::new(2, Duration::ZERO);
            for _round in 0..2 {
                let next = AtomicUsize::new(0);
                let hits = [AtomicUsize::new(0), AtomicUsize::new(0)];
                let (started, finished) = (AtomicUsize::new(0), AtomicUsize::new(0));
                team.run(&|k| {
                    if k == 1 {
                        started.store(1, Ordering::SeqCst);
                    }
                    loop {
                        let i = next.fetch_add(1, Ordering::SeqCst);
                        if i >= hits.len() {
                            break;
                        }
                        hits[i].fetch_add(1, Ordering::SeqCst);
                    }
                    if k == 1 {
                        finished.store(1, Ordering::SeqCst);
                    }
                });
                for h in &hits {
                    assert_eq!(h.load(Ordering::SeqCst), 1);
                }
                // a helper that took its job has returned from it
                assert_eq!(started.load(Ordering::SeqCst), finished.load(Ordering::SeqCst));
            }
            drop(team);
        });
    }
}
