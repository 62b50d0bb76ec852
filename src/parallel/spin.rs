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
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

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
        // before it waits, so either it sees the new round or we see it parked
        if self.parked.load(Ordering::SeqCst) {
            let _g = self.lock.lock().unwrap_or_else(|e| e.into_inner());
            self.wake.notify_one();
        }
    }
}

struct Helper {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

fn helper_loop(sh: &Shared, spin: Duration) {
    let mut last = 0u64;
    loop {
        let ready = |sh: &Shared| sh.posted.load(Ordering::SeqCst) != last || sh.stop.load(Ordering::SeqCst);
        if !ready(sh) {
            let start = Instant::now();
            let mut k = 0u32;
            while !ready(sh) {
                std::hint::spin_loop();
                k = k.wrapping_add(1);
                if k % 1024 == 0 && start.elapsed() > spin {
                    break;
                }
            }
            if !ready(sh) {
                let mut g = sh.lock.lock().unwrap_or_else(|e| e.into_inner());
                sh.parked.store(true, Ordering::SeqCst);
                while !ready(sh) {
                    g = sh.wake.wait(g).unwrap_or_else(|e| e.into_inner());
                }
                sh.parked.store(false, Ordering::SeqCst);
            }
        }
        if sh.stop.load(Ordering::SeqCst) {
            return;
        }
        last = sh.posted.load(Ordering::SeqCst);
        let job = sh.job.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(Job { f, k }) = job {
            // SAFETY: `run` keeps the closure alive until `done` reaches `last`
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
            let spawned = std::thread::Builder::new()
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
            });
        }
    }

    /// Calls `f(k)` for k in 0..threads (fewer when a helper thread could not be
    /// started), k = 0 on this thread, and returns once every call has returned. A panic in any call is raised here after all
    /// calls ended.
    pub(crate) fn run(&mut self, f: &(dyn Fn(usize) + Sync)) {
        self.ensure_helpers();
        // SAFETY: only the lifetime is erased; the helpers call `f` before their
        // `done` reaches this round, and this function waits for that below
        // (also when `f(0)` panics)
        let fp: *const (dyn Fn(usize) + Sync + 'static) = unsafe {
            std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const (dyn Fn(usize) + Sync + 'static)>(f)
        };
        for (i, h) in self.helpers.iter().enumerate() {
            let sh = &h.shared;
            *sh.job.lock().unwrap_or_else(|e| e.into_inner()) = Some(Job { f: fp, k: i + 1 });
            sh.posted.fetch_add(1, Ordering::SeqCst);
            sh.notify();
        }
        let own = catch_unwind(AssertUnwindSafe(|| f(0)));
        let mut helper_panicked = false;
        for h in &self.helpers {
            let sh = &h.shared;
            let round = sh.posted.load(Ordering::SeqCst);
            while sh.done.load(Ordering::SeqCst) != round {
                std::hint::spin_loop();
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    #[test]
    fn every_chunk_runs_once_per_round_on_its_own_thread() {
        let mut team = SpinTeam::new(3, Duration::from_micros(200));
        let counts: Vec<AtomicUsize> = (0..3).map(|_| AtomicUsize::new(0)).collect();
        for round in 0..2000 {
            if round % 500 == 0 {
                // long enough for the helpers to fall asleep: they must wake
                std::thread::sleep(Duration::from_millis(2));
            }
            team.run(&|k| {
                counts[k].fetch_add(1, Ordering::SeqCst);
            });
            for c in &counts {
                assert_eq!(c.load(Ordering::SeqCst), round + 1);
            }
        }
    }

    #[test]
    fn a_panic_in_a_helper_reaches_the_caller_and_the_team_goes_on() {
        let mut team = SpinTeam::new(2, Duration::from_micros(50));
        let r = catch_unwind(AssertUnwindSafe(|| {
            team.run(&|k| {
                if k == 1 {
                    panic!("chunk 1");
                }
            })
        }));
        assert!(r.is_err());
        let hits = AtomicUsize::new(0);
        team.run(&|_| {
            hits.fetch_add(1, Ordering::SeqCst);
        });
        assert_eq!(hits.load(Ordering::SeqCst), 2);
    }
}
