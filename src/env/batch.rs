//! A batch of B snakes stepped together: the vectorised environment core.
//!
//! Each environment owns its simulator, its seeded random stream and its task
//! state; the batch steps them in parallel (rayon) and writes observations,
//! rewards and flags straight into caller-provided arrays (structure of arrays:
//! one flat array per quantity, rows by environment). A step allocates nothing
//! except at an episode reset (the randomised model).
//!
//! Determinism: environment i's computation depends only on its own state and
//! its random stream (seeded from `seed + i`), so results are bit-identical for
//! any thread count and any split of the batch.
//!
//! Threads: rayon's pool by default; with [`Batch::set_spin_wait`] a team of
//! helpers that spin between steps instead of sleeping (`crate::parallel::spin`), for
//! training loops that step every few hundred microseconds.
//!
//! Autoreset: [`Autoreset`], Gymnasium's three modes (same-step by default, as
//! SB3 and the golden hashes have it); [`Batch::set_max_episode_steps`] adds
//! Gymnasium's TimeLimit.
//!
//! Fork safety: the thread pool (and the team) belongs to the batch and remembers
//! the process that built it; a batch used in a forked child builds new threads
//! there (SB3's SubprocVecEnv forks). `SOFTSNAKE_NUM_THREADS=1` (or
//! `SOFTSNAKE_PARALLEL=0`) steps serially.

use rand_pcg::Pcg64;

pub use crate::env::actions::Actions;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::env::actions::{check_gait, check_valves, ActionBuffer, ActionSource};
use crate::env::observe::{clock_phase, write_obs, ObsLayout, Reading};
use crate::env::randomise::{rng_for, sample_model};
use crate::env::scene::{ActionMode, Scene, TaskKind};
use crate::env::task::{TaskState, REWARD_TERMS};
use crate::error::{Result, SnakeError};
use crate::model::gaits::square_wave_segment;
use crate::model::params::{Model, SnakeModel};
use crate::parallel::{Rows, Threads};
use crate::sim::{Drive, Simulator};
use crate::solver::dynamics::idx;
use crate::solver::integrators::Solver;

/// Seeds are integers in `[0, SEED_LIMIT)`.
pub const SEED_LIMIT: u64 = 1 << 63;

/// A seed as a binding hands it over, before it is checked.
#[derive(Debug, Clone, PartialEq)]
pub enum SeedArg {
    /// An integer.
    Int(i128),
    /// An integer beyond 128 bits.
    BigInt,
    /// Anything else, by its type name.
    Other(String),
}

/// Checks a seed: an integer in `[0, 2^63)`; the error names `name`.
pub fn check_seed(name: &str, seed: SeedArg) -> Result<u64> {
    let allowed = "an integer in [0, 2**63)";
    match seed {
        SeedArg::Int(s) if (0..i128::from(SEED_LIMIT)).contains(&s) => Ok(s as u64),
        SeedArg::Int(s) => Err(SnakeError::invalid(name, s, allowed)),
        SeedArg::BigInt => Err(SnakeError::invalid(name, "an int beyond 128 bits", allowed)),
        SeedArg::Other(t) => Err(SnakeError::wrong_type(name, "an int", t)),
    }
}

/// Largest batch.
pub const MAX_ENVS: usize = 65536;

/// Number of reward terms.
pub const N_TERMS: usize = REWARD_TERMS.len();

/// What a batch does with an environment whose episode ended: Gymnasium's
/// autoreset modes (`gymnasium.vector.AutoresetMode`), under their names there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Autoreset {
    /// The step that ends an episode resets the environment: `obs` holds the next
    /// episode's first observation and `final_obs` the ended one's last (SB3's way).
    #[default]
    SameStep,
    /// The step after an episode end resets the environment: it ignores that
    /// environment's action and returns the first observation of the next
    /// episode, with reward 0, no reward terms and neither flag set.
    NextStep,
    /// No step resets: stepping an environment whose episode ended is refused
    /// until [`Batch::reset_where`] resets it.
    Disabled,
}

impl Autoreset {
    /// The modes by name (Gymnasium's `AutoresetMode` values).
    pub const NAMES: [(&'static str, Autoreset); 3] = [
        ("NextStep", Autoreset::NextStep),
        ("SameStep", Autoreset::SameStep),
        ("Disabled", Autoreset::Disabled),
    ];

    /// The mode of `name` (one of [`Autoreset::NAMES`]); the error names `autoreset_mode`.
    pub fn from_name(name: &str) -> Result<Self> {
        Self::NAMES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|&(_, m)| m)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::NAMES.iter().map(|(n, _)| *n).collect();
                SnakeError::invalid(
                    "autoreset_mode",
                    format!("{name:?}"),
                    format!("one of {}", names.join(", ")),
                )
            })
    }

    /// The mode's name.
    pub fn name(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(_, m)| *m == self)
            .map_or("SameStep", |(n, _)| n)
    }
}

/// What an environment still owes after its episode ended (next-step and disabled autoreset).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Pending {
    /// Nothing: the episode goes on.
    None,
    /// The episode ended: the next episode has not started.
    Reset,
    /// A numerical failure already reset the environment: its first observation is still owed.
    Observe,
}

/// One environment of the batch.
#[derive(Debug, Clone)]
struct Env {
    sim: Simulator,
    rng: Pcg64,
    task: TaskState,
    steps: u32,
    valves: Vec<f64>,
    gait_phase: f64,
    /// Scratch for the gait mode's valves of one physics step.
    scratch: Vec<f64>,
    /// Poisoned by a test hook: the next step fails numerically.
    poisoned: bool,
    /// The last state of the episode that ended in the latest step, if one did.
    final_state: RenderState,
    has_final: bool,
    /// What the episode end of the latest step left to do (never set in same-step autoreset).
    pending: Pending,
}

impl Env {
    /// Writes a drawing snapshot into `out` (reusing its buffers).
    fn snapshot(&mut self, out: &mut RenderState) {
        let t = self.sim.t();
        let l1 = self.sim.model().spec().l1;
        let o = self.sim.observe();
        out.t = t;
        out.l1 = l1;
        out.theta.clear();
        out.theta.extend_from_slice(&o.shape.theta);
        out.links.clear();
        out.links
            .extend(o.shape.rho.iter().map(|r| [o.com[0] + r[0], o.com[1] + r[1]]));
        out.kappa.clear();
        out.kappa.extend_from_slice(o.kappa);
        out.com = o.com;
        out.heading = o.heading;
        out.origin = self.task.origin;
        out.target_heading = self.task.target_heading;
        out.goal = self.task.goal;
        out.valves.clear();
        out.valves.extend_from_slice(&self.valves);
    }
}

/// The output arrays of one step (rows by environment).
#[derive(Debug)]
pub struct StepOutputs<'a> {
    /// Observations after the step (after the reset, for environments that ended), B x obs_dim.
    pub obs: &'a mut [f32],
    /// Rewards, B.
    pub reward: &'a mut [f32],
    /// Episode ended by the task (goal, arena, numerical failure), B.
    pub terminated: &'a mut [u8],
    /// Episode ended by the time limit, B.
    pub truncated: &'a mut [u8],
    /// Last observation of the episodes that ended (rows of the others are left as they are), B x obs_dim.
    pub final_obs: &'a mut [f32],
    /// Weighted reward terms ([`REWARD_TERMS`]), B x 5.
    pub terms: &'a mut [f32],
    /// The state turned non-finite and the environment was reset, B.
    pub failure: &'a mut [u8],
}

/// How a reset reseeds the environments' random streams.
#[derive(Debug, Clone, Copy)]
pub enum ResetSeeds<'a> {
    /// The streams go on.
    Keep,
    /// Environment i reseeds from `seed + i`.
    Base(u64),
    /// Environment i reseeds from its own seed, or goes on for None.
    Each(&'a [Option<u64>]),
}

/// Owned output arrays of a batch's steps, sized for it (reused every step).
#[derive(Debug, Clone, Default)]
pub struct StepBuffers {
    /// Observations, B x obs_dim.
    pub obs: Vec<f32>,
    /// Rewards, B.
    pub reward: Vec<f32>,
    /// Terminations, B.
    pub terminated: Vec<u8>,
    /// Truncations, B.
    pub truncated: Vec<u8>,
    /// Last observations of the episodes that ended, B x obs_dim.
    pub final_obs: Vec<f32>,
    /// Weighted reward terms, B x [`N_TERMS`].
    pub terms: Vec<f32>,
    /// Numerical failures, B.
    pub failure: Vec<u8>,
}

impl StepBuffers {
    /// Buffers for `batch`.
    pub fn new(batch: &Batch) -> Self {
        let (n, d) = (batch.num_envs(), batch.obs_dim());
        StepBuffers {
            obs: vec![0.0; n * d],
            reward: vec![0.0; n],
            terminated: vec![0; n],
            truncated: vec![0; n],
            final_obs: vec![0.0; n * d],
            terms: vec![0.0; n * N_TERMS],
            failure: vec![0; n],
        }
    }

    /// The buffers as a step's outputs.
    pub fn outputs(&mut self) -> StepOutputs<'_> {
        StepOutputs {
            obs: &mut self.obs,
            reward: &mut self.reward,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            final_obs: &mut self.final_obs,
            terms: &mut self.terms,
            failure: &mut self.failure,
        }
    }
}

/// The vectorised environment core.
#[derive(Debug)]
pub struct Batch {
    cfg: Ctx,
    envs: Vec<Env>,
    threads: Threads,
    failures: u64,
    /// Set by another thread to stop a long step ([`Batch::set_stop`]).
    stop: Option<Arc<AtomicBool>>,
    /// The last step was stopped halfway: only a full reset may follow.
    interrupted: bool,
}

impl Batch {
    /// A batch of `n_envs` environments of `scene`, seeded with `seed`
    /// (environment i draws from `seed + i`), stepped on `num_threads` threads
    /// (None: all cores, or `SOFTSNAKE_NUM_THREADS`). Every environment is reset.
    pub fn new(scene: Scene, n_envs: usize, seed: u64, num_threads: Option<usize>) -> Result<Self> {
        scene.validate()?;
        if !(1..=MAX_ENVS).contains(&n_envs) {
            return Err(SnakeError::invalid(
                "num_envs",
                n_envs,
                format!("an integer in [1, {MAX_ENVS}]"),
            ));
        }
        let threads = Threads::new(num_threads)?;
        let base = scene.base_model()?;
        let n_links = base.n_links;
        let n_seg = n_links - 1;
        let layout = ObsLayout::new(scene.obs_groups()?, n_seg);
        let obs_dim = layout.dim();
        let substeps = scene.substeps();
        let h = scene.control_period / substeps as f64;
        let nominal = Model::new(base.clone())?;
        let mut proto = Simulator::new(
            nominal,
            Drive::HeldValves {
                pressure: scene.pressure,
            },
            Solver::Implicit,
        )?;
        proto.set_ground(scene.ground()?);
        let env = Env {
            sim: proto,
            rng: rng_for(seed),
            task: TaskState::default(),
            steps: 0,
            valves: vec![0.0; 2 * n_seg],
            gait_phase: 0.0,
            scratch: vec![0.0; 2 * n_seg],
            poisoned: false,
            final_state: RenderState::default(),
            has_final: false,
            pending: Pending::None,
        };
        let mut batch = Batch {
            cfg: Ctx {
                body_length: base.body_length(),
                episode_steps: scene.episode_steps(),
                scene,
                base,
                n_links,
                layout,
                obs_dim,
                substeps,
                h,
                autoreset: Autoreset::SameStep,
                max_episode_steps: None,
            },
            envs: vec![env; n_envs],
            threads,
            failures: 0,
            stop: None,
            interrupted: false,
        };
        let mut obs = vec![0.0f32; n_envs * obs_dim];
        batch.reset(Some(seed), &mut obs)?;
        Ok(batch)
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }
    /// Length of one observation.
    pub fn obs_dim(&self) -> usize {
        self.cfg.obs_dim
    }
    /// Length of one action.
    pub fn action_dim(&self) -> usize {
        let n_seg = self.cfg.n_links - 1;
        match self.cfg.scene.action_mode {
            ActionMode::Valves => 2 * n_seg,
            ActionMode::Gait => 2 * n_seg + 1,
        }
    }
    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.cfg.scene
    }
    /// The nominal model.
    pub fn base_model(&self) -> &SnakeModel {
        &self.cfg.base
    }
    /// Body length, m.
    pub fn body_length(&self) -> f64 {
        self.cfg.body_length
    }
    /// Control steps per episode.
    pub fn episode_steps(&self) -> u32 {
        self.cfg.episode_steps
    }
    /// Numerical failures so far (each one reset its environment).
    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// The autoreset mode (same-step unless set).
    pub fn autoreset(&self) -> Autoreset {
        self.cfg.autoreset
    }

    /// Sets the autoreset mode. Environments whose episode ended keep what they
    /// owe: a later step (next-step) or reset gives their next episode.
    pub fn set_autoreset(&mut self, mode: Autoreset) {
        self.cfg.autoreset = mode;
    }

    /// Gymnasium's TimeLimit on top of the scene's episode length (None: off).
    pub fn max_episode_steps(&self) -> Option<u32> {
        self.cfg.max_episode_steps
    }

    /// Truncates every episode at `limit` steps as Gymnasium's `TimeLimit` does
    /// (truncated is set at that step even when the episode also terminated
    /// there), besides the scene's own end (which it does not lengthen). None
    /// removes it. `limit` must be at least 1.
    pub fn set_max_episode_steps(&mut self, limit: Option<u64>) -> Result<()> {
        let limit = match limit {
            None => None,
            Some(n) if (1..=u64::from(u32::MAX)).contains(&n) => Some(n as u32),
            Some(n) => {
                return Err(SnakeError::invalid(
                    "max_episode_steps",
                    n,
                    format!("an integer in [1, {}] (or None)", u32::MAX),
                ))
            }
        };
        self.cfg.max_episode_steps = limit;
        Ok(())
    }

    /// Names of the observation entries, in order (an `observation_structure`).
    pub fn obs_names(&self) -> Vec<String> {
        self.cfg.layout.entry_names()
    }

    /// The observation's layout: its groups and where each starts.
    pub fn obs_layout(&self) -> &ObsLayout {
        &self.cfg.layout
    }

    fn check_obs(&self, name: &str, buf: &[f32], rows: usize) -> Result<()> {
        if buf.len() != rows * self.cfg.obs_dim {
            return Err(SnakeError::invalid(
                name,
                format!("a buffer of {} values", buf.len()),
                format!("{rows} x obs_dim = {} values", rows * self.cfg.obs_dim),
            ));
        }
        Ok(())
    }

    /// Resets every environment (with `seed`: environment i reseeds from
    /// `seed + i`, as Gymnasium's vector environments do) and writes the
    /// observations (B x obs_dim).
    pub fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<()> {
        let seeds = seed.map_or(ResetSeeds::Keep, ResetSeeds::Base);
        self.reset_where(seeds, None, obs)
    }

    /// Resets the environments of `mask` (None: all), reseeding them as `seeds`
    /// says, and writes their rows of `obs` (B x obs_dim; the other rows are left
    /// as they are). Errors name `seeds` or `mask` when their length is not B.
    pub fn reset_where(&mut self, seeds: ResetSeeds<'_>, mask: Option<&[bool]>, obs: &mut [f32]) -> Result<()> {
        let b = self.envs.len();
        self.check_obs("obs", obs, b)?;
        if let ResetSeeds::Each(list) = seeds {
            if list.len() != b {
                return Err(SnakeError::invalid(
                    "seed",
                    format!("a list of {} seeds", list.len()),
                    format!("one seed (or None) per environment: {b}"),
                ));
            }
        }
        if let Some(m) = mask {
            if m.len() != b {
                return Err(SnakeError::invalid(
                    "mask",
                    format!("{} values", m.len()),
                    format!("one per environment: {b}"),
                ));
            }
        }
        let ctx = &self.cfg;
        let d = self.cfg.obs_dim;
        let (envs, obs) = (Rows::new(&mut self.envs, 1), Rows::new(obs, d));
        let body = |i: usize| {
            if mask.is_some_and(|m| !m[i]) {
                return;
            }
            // SAFETY: `for_each` calls this once for each i < B (the length of obs
            // was checked above), so no row is taken twice
            let (env, row) = unsafe { (&mut envs.row(i)[0], obs.row(i)) };
            let seed = match seeds {
                ResetSeeds::Keep => None,
                ResetSeeds::Base(s) => Some(s.wrapping_add(i as u64)),
                ResetSeeds::Each(list) => list[i],
            };
            ctx.restart(env, seed, row);
        };
        self.threads.for_each(b, &body);
        if mask.is_none() {
            self.interrupted = false;
        }
        Ok(())
    }

    /// Resets environment `i` only (reseeding it from `seed` if given).
    pub fn reset_one(&mut self, i: usize, seed: Option<u64>, obs_row: &mut [f32]) -> Result<()> {
        if i >= self.envs.len() {
            return Err(SnakeError::invalid(
                "index",
                i,
                format!("an index < num_envs = {}", self.envs.len()),
            ));
        }
        self.check_obs("obs", obs_row, 1)?;
        self.cfg.restart(&mut self.envs[i], seed, obs_row);
        Ok(())
    }

    /// Checks `src` (actions of `shape`: `(B, A)`; with `single`, a batch of one
    /// stepped as one environment, `(A,)`) into `buf` and steps with them; errors
    /// name the entry (`actions[i, j]`, or `action[j]` with `single`), and a refused
    /// action leaves every environment as it was.
    pub fn step_from(
        &mut self,
        buf: &mut ActionBuffer,
        src: ActionSource<'_>,
        shape: &[usize],
        single: bool,
        out: StepOutputs<'_>,
    ) -> Result<()> {
        let (b, a) = (self.num_envs(), self.action_dim());
        let mode = self.cfg.scene.action_mode;
        if single {
            if b != 1 {
                return Err(SnakeError::invalid(
                    "single",
                    "True",
                    format!("a batch of one environment, not {b}"),
                ));
            }
            buf.load("action", mode, src, shape, &[a])?;
        } else {
            buf.load("actions", mode, src, shape, &[b, a])?;
        }
        match buf.actions() {
            // loaded and checked (shape, mode and values) just above
            Some(actions) => self.step_checked(actions, out),
            None => Err(SnakeError::invalid(
                "actions",
                "none loaded",
                "actions loaded before the step",
            )),
        }
    }

    /// Steps every environment by one control period. An episode that ends
    /// writes its last observation to `final_obs` (and, in same-step autoreset,
    /// the next episode's first to `obs`; in next-step autoreset the next step
    /// of that environment starts the next episode; see [`Autoreset`]). With
    /// autoreset disabled a step is refused, and nothing steps, while an
    /// environment's episode has ended and it was not reset.
    pub fn step(&mut self, actions: Actions<'_>, out: StepOutputs<'_>) -> Result<()> {
        let b = self.envs.len();
        let a_dim = self.action_dim();
        let shape = [b, a_dim];
        let mode = self.cfg.scene.action_mode;
        let len = match (actions, mode) {
            (Actions::Valves(a), ActionMode::Valves) => a.len(),
            (Actions::Gait(a), ActionMode::Gait) => a.len(),
            _ => {
                return Err(SnakeError::invalid(
                    "actions",
                    "the other action mode",
                    format!("actions of the scene's action_mode {mode:?}"),
                ))
            }
        };
        if len != b * a_dim {
            return Err(SnakeError::invalid(
                "actions",
                format!("{len} values"),
                format!("{b} x {a_dim}"),
            ));
        }
        match actions {
            Actions::Valves(a) => check_valves("actions", a, &shape)?,
            Actions::Gait(a) => check_gait("actions", a, &shape)?,
        }
        self.step_checked(actions, out)
    }

    /// A flag that another thread may set to stop a step: the environments not
    /// yet stepped are left as they were, the step returns
    /// [`SnakeError::Interrupted`], and every later step is refused until a reset
    /// of the whole batch (None: never stops).
    pub fn set_stop(&mut self, stop: Option<Arc<AtomicBool>>) {
        self.stop = stop;
    }

    /// [`Batch::step`] with actions that passed its checks.
    fn step_checked(&mut self, actions: Actions<'_>, out: StepOutputs<'_>) -> Result<()> {
        if self.interrupted {
            return Err(SnakeError::invalid(
                "step",
                "a step after an interrupted one",
                "a reset of every environment first (the interrupted step stepped some environments and not others)",
            ));
        }
        let b = self.envs.len();
        let a_dim = self.action_dim();
        self.check_obs("obs", out.obs, b)?;
        self.check_obs("final_obs", out.final_obs, b)?;
        for (name, len, want) in [
            ("reward", out.reward.len(), b),
            ("terminated", out.terminated.len(), b),
            ("truncated", out.truncated.len(), b),
            ("failure", out.failure.len(), b),
            ("terms", out.terms.len(), b * N_TERMS),
        ] {
            if len != want {
                return Err(SnakeError::invalid(
                    name,
                    format!("{len} values"),
                    format!("{want} values"),
                ));
            }
        }
        if self.cfg.autoreset == Autoreset::Disabled {
            if let Some(i) = self.envs.iter().position(|e| e.pending != Pending::None) {
                return Err(SnakeError::invalid(
                    "actions",
                    format!("a step of environment {i}, whose episode ended"),
                    "steps of running episodes only: with autoreset_mode Disabled, reset the environments \
                     whose episode ended (a reset with a mask that selects them) before the next step",
                ));
            }
        }
        let ctx = &self.cfg;
        let d = self.cfg.obs_dim;
        let envs = Rows::new(&mut self.envs, 1);
        let (obs, final_obs, terms) = (
            Rows::new(out.obs, d),
            Rows::new(out.final_obs, d),
            Rows::new(out.terms, N_TERMS),
        );
        let (reward, terminated) = (Rows::new(out.reward, 1), Rows::new(out.terminated, 1));
        let (truncated, failures_rows) = (Rows::new(out.truncated, 1), Rows::new(&mut *out.failure, 1));
        let stop = self.stop.as_deref();
        let body = |i: usize| {
            if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
                return;
            }
            // SAFETY: `for_each` calls this once for each i < b (the rows' lengths
            // were checked above), so no row is taken twice
            let (env, row) = unsafe {
                (
                    &mut envs.row(i)[0],
                    OutRow {
                        obs: obs.row(i),
                        reward: &mut reward.row(i)[0],
                        terminated: &mut terminated.row(i)[0],
                        truncated: &mut truncated.row(i)[0],
                        final_obs: final_obs.row(i),
                        terms: terms.row(i),
                        failure: &mut failures_rows.row(i)[0],
                    },
                )
            };
            let act = match actions {
                Actions::Valves(a) => ActRow::Valves(&a[i * a_dim..(i + 1) * a_dim]),
                Actions::Gait(a) => ActRow::Gait(&a[i * a_dim..(i + 1) * a_dim]),
            };
            ctx.step_env(env, act, row);
        };
        self.threads.for_each_timed(b, &body);
        if stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            self.interrupted = true;
            let t = self.envs[0].sim.t();
            return Err(SnakeError::Interrupted { t });
        }
        let new_failures = out.failure.iter().filter(|&&f| f != 0).count() as u64;
        self.failures += new_failures;
        Ok(())
    }

    /// Spin-waiting helper threads for [`Batch::step`] (off: rayon's pool, whose
    /// workers sleep between steps). With it on and more than one thread, the
    /// batch is split into one contiguous chunk per thread, the calling thread
    /// takes the first, and the helpers keep spinning after each step before they
    /// sleep, for as long as the gap between steps suggests (at most 2 ms; not at
    /// all for a while after a helper found itself preempted): a step that follows
    /// within that time (a training loop steps every few hundred microseconds)
    /// starts without waking anyone, which on a small batch is the difference
    /// between two threads being slower or faster than one. It uses a core while
    /// it spins, so it is for machines with a core to spare. Results do not
    /// depend on it.
    pub fn set_spin_wait(&mut self, on: bool) {
        self.threads.set_spin_wait(on);
    }

    /// The thread count of the step (resolved from `num_threads` by the thread
    /// policy of [`crate::parallel`]).
    pub fn num_threads(&self) -> usize {
        self.threads.count()
    }

    /// Whether [`Batch::set_spin_wait`] is on (and there is more than one thread).
    pub fn spin_wait(&self) -> bool {
        self.threads.spin_wait()
    }

    /// Whether a step may run on the calling thread alone when that is measured
    /// to be faster than on all threads (on by default). Each step is timed; the
    /// faster mode is kept and the other one tried now and then (see
    /// `parallel::Choice`): on a busy machine, or beside a learner whose own
    /// threads want the cores, the threads then never make a step slower. Off:
    /// every step runs on all threads (what a test of the threads needs).
    /// Results do not depend on it.
    pub fn set_adaptive_threads(&mut self, on: bool) {
        self.threads.set_adaptive(on);
    }

    /// Test hook: step on `count` threads even if the machine has fewer CPUs
    /// (results must not depend on the count; a test of the splitting needs more
    /// threads than this machine's cores). Spinning helpers and adaptation off.
    #[doc(hidden)]
    pub fn force_threads(&mut self, count: usize) -> Result<()> {
        self.threads = Threads::uncapped(count)?;
        Ok(())
    }

    /// Which threads have run environments of a step or reset since the batch
    /// was built: bit k for thread k (mod 64).
    pub fn threads_that_worked(&self) -> u64 {
        self.threads.worked()
    }

    /// Steps run on all threads and on the calling thread alone so far (steps of
    /// at most 4 environments, or with one thread, count as neither).
    pub fn thread_mode_counts(&self) -> [u64; 2] {
        self.threads.mode_counts()
    }

    /// Test hook: the next step of environment `i` fails numerically.
    #[doc(hidden)]
    pub fn poison(&mut self, i: usize) -> Result<()> {
        let n = self.envs.len();
        self.envs
            .get_mut(i)
            .ok_or_else(|| SnakeError::invalid("index", i, format!("an index < num_envs = {n}")))?
            .poisoned = true;
        Ok(())
    }

    /// What a renderer needs of environment `i`: link angles, link centres
    /// (N x 2), curvatures, the task's origin, target heading and goal, valves.
    pub fn render_state(&mut self, i: usize) -> Result<RenderState> {
        let n = self.envs.len();
        let env = self
            .envs
            .get_mut(i)
            .ok_or_else(|| SnakeError::invalid("index", i, format!("an index < num_envs = {n}")))?;
        let mut out = RenderState::default();
        env.snapshot(&mut out);
        Ok(out)
    }

    /// The last state of the episode that environment `i` ended in the latest
    /// step (the step already reset it); None if it did not end then.
    pub fn final_render_state(&self, i: usize) -> Result<Option<&RenderState>> {
        let n = self.envs.len();
        let env = self
            .envs
            .get(i)
            .ok_or_else(|| SnakeError::invalid("index", i, format!("an index < num_envs = {n}")))?;
        Ok(env.has_final.then_some(&env.final_state))
    }

    /// The randomised model of environment `i` in its current episode.
    pub fn env_model(&self, i: usize) -> Option<&SnakeModel> {
        self.envs.get(i).map(|e| e.sim.model().spec())
    }
}

/// A snapshot for drawing one environment.
#[derive(Debug, Clone, Default)]
pub struct RenderState {
    /// Time in the episode, s.
    pub t: f64,
    /// Half link length, m.
    pub l1: f64,
    /// Link angles, rad.
    pub theta: Vec<f64>,
    /// Link centres, m.
    pub links: Vec<[f64; 2]>,
    /// Curvatures, 1/m.
    pub kappa: Vec<f64>,
    /// CoM, m.
    pub com: [f64; 2],
    /// Heading, rad.
    pub heading: f64,
    /// Start of the target line, m.
    pub origin: [f64; 2],
    /// Target heading, rad.
    pub target_heading: f64,
    /// Goal (goal task), m.
    pub goal: [f64; 2],
    /// Valve states.
    pub valves: Vec<f64>,
}

/// One environment's rows of the step's outputs.
struct OutRow<'a> {
    obs: &'a mut [f32],
    reward: &'a mut f32,
    terminated: &'a mut u8,
    truncated: &'a mut u8,
    final_obs: &'a mut [f32],
    terms: &'a mut [f32],
    failure: &'a mut u8,
}

#[derive(Clone, Copy)]
enum ActRow<'a> {
    Valves(&'a [u8]),
    Gait(&'a [f32]),
}

/// The read-only part of the batch that every environment's step needs.
#[derive(Debug)]
struct Ctx {
    scene: Scene,
    base: SnakeModel,
    body_length: f64,
    n_links: usize,
    layout: ObsLayout,
    obs_dim: usize,
    substeps: usize,
    h: f64,
    episode_steps: u32,
    autoreset: Autoreset,
    max_episode_steps: Option<u32>,
}

impl Ctx {
    /// Starts environment `env`'s next episode (reseeding it from `seed` if
    /// given) and writes its first observation. An environment that a numerical
    /// failure already reset (next-step or disabled autoreset) only observes,
    /// unless reseeded: its episode has begun.
    fn restart(&self, env: &mut Env, seed: Option<u64>, row: &mut [f32]) {
        if let Some(s) = seed {
            env.rng = rng_for(s);
        }
        if seed.is_some() || env.pending != Pending::Observe {
            self.reset_env(env);
        }
        env.pending = Pending::None;
        self.write_obs(env, row);
    }

    fn reset_env(&self, env: &mut Env) {
        let spec = sample_model(&self.base, &self.scene.randomize, &mut env.rng);
        // the ranges are validated with the scene; a model that still fails
        // (cannot happen by construction) falls back to the nominal one
        let model = Model::new(spec).unwrap_or_else(|_| Model::new(self.base.clone()).expect("validated"));
        env.sim.reset_with_model(model).expect("same number of links");
        env.task = TaskState::reset(&self.scene.task, &mut env.rng, [0.0, 0.0], 0.0, self.body_length);
        env.steps = 0;
        env.valves.iter_mut().for_each(|v| *v = 0.0);
        env.gait_phase = 0.0;
        env.poisoned = false;
    }

    fn step_env(&self, env: &mut Env, act: ActRow<'_>, out: OutRow<'_>) {
        let OutRow {
            obs,
            reward,
            terminated,
            truncated,
            final_obs,
            terms,
            failure,
        } = out;
        env.has_final = false;
        if env.pending != Pending::None {
            // next-step autoreset: this step starts the next episode, the action is not used
            self.restart(env, None, obs);
            *reward = 0.0;
            *terminated = 0;
            *truncated = 0;
            *failure = 0;
            terms.iter_mut().for_each(|t| *t = 0.0);
            return;
        }
        let n_valves = env.valves.len();
        let mut switched = 0.0;
        let mut ok = true;
        if env.poisoned {
            env.sim.poke_state(idx::VX, f64::NAN);
            env.poisoned = false;
        }
        match act {
            ActRow::Valves(a) => {
                for (v, &x) in env.valves.iter_mut().zip(a) {
                    let x = f64::from(x);
                    switched += (x - *v).abs();
                    *v = x;
                }
                env.sim.set_valves_unchecked(&env.valves);
                let t_end = env.sim.t() + self.scene.control_period;
                ok = env.sim.advance(t_end, self.h).is_ok();
            }
            ActRow::Gait(a) => {
                let g = &self.scene.gait_action;
                let f = g.frequency[0] + 0.5 * (f64::from(a[0]) + 1.0) * (g.frequency[1] - g.frequency[0]);
                let n_seg = self.n_links - 1;
                let delta_cycles = 1.0 / self.n_links as f64;
                for k in 0..self.substeps {
                    let phase = env.gait_phase + f * self.h * (k as f64 + 0.5);
                    for j in 0..n_seg {
                        let bias = g.bias_max * f64::from(a[1 + j]);
                        let duty = 0.5 * (f64::from(a[1 + n_seg + j]) + 1.0);
                        let s = (phase - j as f64 * delta_cycles).rem_euclid(1.0);
                        let (left, right) = square_wave_segment(s, bias, duty);
                        env.scratch[2 * j] = if left { 1.0 } else { 0.0 };
                        env.scratch[2 * j + 1] = if right { 1.0 } else { 0.0 };
                    }
                    for (v, &x) in env.valves.iter_mut().zip(&env.scratch) {
                        switched += (x - *v).abs();
                        *v = x;
                    }
                    env.sim.set_valves_unchecked(&env.valves);
                    let t_end = env.sim.t() + self.h;
                    if env.sim.advance(t_end, self.h).is_err() {
                        ok = false;
                        break;
                    }
                }
                env.gait_phase = (env.gait_phase + f * self.scene.control_period).rem_euclid(1.0);
            }
        }
        env.steps += 1;
        // Gymnasium's TimeLimit: truncated at the limit whatever else ended the episode
        let limited = self.max_episode_steps.is_some_and(|m| env.steps >= m);
        let y = env.sim.state();
        let mut ok = ok && y.iter().all(|v| v.is_finite());
        let mut done = false;
        if ok {
            let (p, psi) = ([y[idx::PX], y[idx::PY]], y[idx::PSI]);
            let t = env.task.reward(
                &self.scene.task,
                &mut env.rng,
                &crate::env::task::ControlStep {
                    p,
                    psi,
                    dt: self.scene.control_period,
                    switched: switched / n_valves as f64,
                },
                self.body_length,
            );
            let mut sum = 0.0;
            let mut poison = 0.0f32; // stays 0 while every term is finite (see write_obs)
            for (dst, v) in terms.iter_mut().zip(t) {
                *dst = v as f32;
                poison += 0.0 * *dst;
                sum += v;
            }
            *reward = sum as f32;
            *failure = 0;
            let outside = self
                .scene
                .arena
                .as_ref()
                .is_some_and(|a| (p[0] * p[0] + p[1] * p[1]).sqrt() > a.radius);
            *terminated = u8::from(outside);
            *truncated = u8::from((!outside && env.steps >= self.episode_steps) || limited);
            done = outside || env.steps >= self.episode_steps || limited;
            // a finite state can still give outputs that overflow (a curvature
            // rate of a near-zero time constant): that is a failure too
            let obs_finite = self.write_obs(env, obs);
            ok = obs_finite && poison == 0.0 && (*reward).is_finite();
        }
        if !ok {
            // a numerical blow-up: end the episode, report it, and reset; the
            // other environments never see this one's state
            terms.iter_mut().for_each(|t| *t = 0.0);
            *reward = 0.0;
            *failure = 1;
            *terminated = 1;
            *truncated = u8::from(limited);
            self.reset_env(env);
            self.write_obs(env, final_obs);
            if self.autoreset == Autoreset::SameStep {
                self.write_obs(env, obs);
            } else {
                // the failed state has no finite observation: the new episode's
                // first stands for it, and the next step (or reset) observes again
                obs.copy_from_slice(final_obs);
                env.pending = Pending::Observe;
            }
            return;
        }
        if done {
            final_obs.copy_from_slice(obs);
            if self.autoreset == Autoreset::SameStep {
                let mut snap = std::mem::take(&mut env.final_state);
                env.snapshot(&mut snap);
                env.final_state = snap;
                env.has_final = true;
                self.reset_env(env);
                self.write_obs(env, obs);
            } else {
                env.pending = Pending::Reset;
            }
        }
    }

    /// Writes environment `env`'s observation; false when an entry is not finite.
    fn write_obs(&self, env: &mut Env, out: &mut [f32]) -> bool {
        let clock_phase = clock_phase(&self.scene, env.sim.t(), env.gait_phase);
        let task = env.task.clone_view(self.scene.task.kind, &env.sim);
        let reading = Reading {
            task,
            state: env.sim.observe_state(),
            valves: &env.valves,
            clock_phase,
        };
        write_obs(&self.layout, &self.scene, &reading, &mut env.rng, out)
    }
}

impl TaskState {
    fn clone_view(&self, kind: TaskKind, sim: &Simulator) -> crate::env::task::TargetView {
        let y = sim.state();
        self.view(kind, [y[idx::PX], y[idx::PY]], y[idx::PSI])
    }
}
