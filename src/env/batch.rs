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
//! Fork safety: the thread pool (and the team) belongs to the batch and remembers
//! the process that built it; a batch used in a forked child builds new threads
//! there (SB3's SubprocVecEnv forks). `SOFTSNAKE_NUM_THREADS=1` (or
//! `SOFTSNAKE_PARALLEL=0`) steps serially.

use rand::{Rng, SeedableRng};
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

use crate::env::scene::{obs_group, ActionMode, Scene, TaskKind, OBS_GROUPS};
use crate::env::task::{TaskState, REWARD_TERMS};
use crate::error::{Result, SnakeError};
use crate::model::params::{Model, SnakeModel};
use crate::parallel::{Rows, Threads};
use crate::sim::{Drive, Simulator};
use crate::solver::dynamics::idx;
use crate::solver::integrators::Solver;

/// Largest batch.
pub const MAX_ENVS: usize = 65536;

/// Number of reward terms.
pub const N_TERMS: usize = REWARD_TERMS.len();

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

/// The actions of one step.
#[derive(Debug, Clone, Copy)]
pub enum Actions<'a> {
    /// Valve mode: B x 2(N-1) values in {0, 1}.
    Valves(&'a [u8]),
    /// Gait mode: B x (2(N-1) + 1) values in [-1, 1].
    Gait(&'a [f32]),
}

/// The vectorised environment core.
#[derive(Debug)]
pub struct Batch {
    cfg: Ctx,
    envs: Vec<Env>,
    threads: Threads,
    failures: u64,
}

/// Splits a 64-bit seed into a well-mixed PCG state (SplitMix64).
fn rng_for(seed: u64) -> Pcg64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut next = || {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^ (x >> 31)
    };
    let mut bytes = [0u8; 32];
    for chunk in bytes.chunks_mut(8) {
        chunk.copy_from_slice(&next().to_le_bytes());
    }
    Pcg64::from_seed(bytes)
}

fn group_len(g: usize, n_seg: usize) -> usize {
    match OBS_GROUPS[g] {
        "kappa" | "kappa_dot" => n_seg,
        "velocity" | "heading_error" | "clock" => 2,
        "heading_rate" | "lateral_offset" | "goal_distance" => 1,
        "valves" => 2 * n_seg,
        _ => unreachable!("OBS_GROUPS is closed"),
    }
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
        let groups = scene.obs_groups()?;
        let obs_dim = groups.iter().map(|&g| group_len(g, n_seg)).sum();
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
        };
        let mut batch = Batch {
            cfg: Ctx {
                body_length: base.body_length(),
                episode_steps: scene.episode_steps(),
                scene,
                base,
                n_links,
                groups,
                obs_dim,
                substeps,
                h,
            },
            envs: vec![env; n_envs],
            threads,
            failures: 0,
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

    /// Names of the observation entries, in order (an `observation_structure`).
    pub fn obs_names(&self) -> Vec<String> {
        let n_seg = self.cfg.n_links - 1;
        let mut out = Vec::with_capacity(self.cfg.obs_dim);
        for &g in &self.cfg.groups {
            match OBS_GROUPS[g] {
                "kappa" => out.extend((0..n_seg).map(|j| format!("kappa_{j}"))),
                "kappa_dot" => out.extend((0..n_seg).map(|j| format!("kappa_dot_{j}"))),
                "velocity" => out.extend(["v_forward".into(), "v_lateral".into()]),
                "heading_rate" => out.push("heading_rate".into()),
                "heading_error" => out.extend(["sin_heading_error".into(), "cos_heading_error".into()]),
                "lateral_offset" => out.push("lateral_offset".into()),
                "goal_distance" => out.push("goal_distance".into()),
                "valves" => {
                    out.extend((0..n_seg).flat_map(|j| [format!("valve_left_{j}"), format!("valve_right_{j}")]))
                }
                "clock" => out.extend(["sin_clock".into(), "cos_clock".into()]),
                _ => unreachable!(),
            }
        }
        out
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
        self.check_obs("obs", obs, self.envs.len())?;
        let ctx = &self.cfg;
        let (b, d) = (self.envs.len(), self.cfg.obs_dim);
        let (envs, obs) = (Rows::new(&mut self.envs, 1), Rows::new(obs, d));
        let body = |i: usize| {
            // SAFETY: `for_each` calls this once for each i < B (the length of obs
            // was checked above), so no row is taken twice
            let (env, row) = unsafe { (&mut envs.row(i)[0], obs.row(i)) };
            if let Some(s) = seed {
                env.rng = rng_for(s.wrapping_add(i as u64));
            }
            ctx.reset_env(env);
            ctx.write_obs(env, row);
        };
        self.threads.for_each(b, &body);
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
        let ctx = &self.cfg;
        let env = &mut self.envs[i];
        if let Some(s) = seed {
            env.rng = rng_for(s);
        }
        ctx.reset_env(env);
        ctx.write_obs(env, obs_row);
        Ok(())
    }

    /// Steps every environment by one control period and resets the ones whose
    /// episode ended (same-step autoreset: `final_obs` holds their last
    /// observation).
    pub fn step(&mut self, actions: Actions<'_>, out: StepOutputs<'_>) -> Result<()> {
        let b = self.envs.len();
        let a_dim = self.action_dim();
        match (actions, self.cfg.scene.action_mode) {
            (Actions::Valves(a), ActionMode::Valves) => {
                if a.len() != b * a_dim {
                    return Err(SnakeError::invalid(
                        "actions",
                        format!("{} values", a.len()),
                        format!("{b} x {a_dim}"),
                    ));
                }
                if let Some(k) = a.iter().position(|&v| v > 1) {
                    return Err(SnakeError::invalid(
                        format!("actions[{}, {}]", k / a_dim, k % a_dim),
                        a[k],
                        "0 (valve closed) or 1 (open)",
                    ));
                }
            }
            (Actions::Gait(a), ActionMode::Gait) => {
                if a.len() != b * a_dim {
                    return Err(SnakeError::invalid(
                        "actions",
                        format!("{} values", a.len()),
                        format!("{b} x {a_dim}"),
                    ));
                }
                if let Some(k) = a.iter().position(|v| !(v.is_finite() && (-1.0..=1.0).contains(v))) {
                    return Err(SnakeError::invalid(
                        format!("actions[{}, {}]", k / a_dim, k % a_dim),
                        a[k],
                        "a finite number in [-1, 1]",
                    ));
                }
            }
            _ => {
                return Err(SnakeError::invalid(
                    "actions",
                    "the other action mode",
                    format!("actions of the scene's action_mode {:?}", self.cfg.scene.action_mode),
                ))
            }
        }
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
        let ctx = &self.cfg;
        let d = self.cfg.obs_dim;
        let envs = &mut self.envs;
        let StepOutputs {
            obs,
            reward,
            terminated,
            truncated,
            final_obs,
            terms,
            failure,
        } = out;
        let envs = Rows::new(envs, 1);
        let (obs, final_obs, terms) = (Rows::new(obs, d), Rows::new(final_obs, d), Rows::new(terms, N_TERMS));
        let (reward, terminated, truncated) = (Rows::new(reward, 1), Rows::new(terminated, 1), Rows::new(truncated, 1));
        let failures_rows = Rows::new(failure, 1);
        let body = |i: usize| {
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
        self.threads.for_each(b, &body);
        let new_failures = failure.iter().filter(|&&f| f != 0).count() as u64;
        self.failures += new_failures;
        Ok(())
    }

    /// Spin-waiting helper threads for [`Batch::step`] (off: rayon's pool, whose
    /// workers sleep between steps). With it on and more than one thread, the
    /// batch is split into one contiguous chunk per thread, the calling thread
    /// takes the first, and the helpers keep spinning for 2 ms after each step
    /// before they sleep: a step that follows within that time (a training loop
    /// steps every few hundred microseconds) starts without waking anyone, which
    /// on a small batch is the difference between two threads being slower or
    /// faster than one. It uses a core while it spins, so it is for machines with
    /// a core to spare. Results do not depend on it.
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
    groups: Vec<usize>,
    obs_dim: usize,
    substeps: usize,
    h: f64,
    episode_steps: u32,
}

impl Ctx {
    /// Draws the episode's snake: the nominal one, or its randomised variant.
    fn sample_model(&self, rng: &mut Pcg64) -> SnakeModel {
        let mut spec = self.base.clone();
        let r = &self.scene.randomize;
        if !r.enabled {
            return spec;
        }
        let n = self.n_links;
        let n_seg = n - 1;
        let mut u = |w: f64| if w > 0.0 { rng.random_range(-w..=w) } else { 0.0 };
        let gain: Vec<f64> = (0..n_seg).map(|_| 1.0 + u(r.gain)).collect();
        let tau1: Vec<f64> = (0..n_seg).map(|_| 1.0 + u(r.tau)).collect();
        let tau2: Vec<f64> = (0..n_seg).map(|_| 1.0 + u(r.tau)).collect();
        let asym: Vec<f64> = (0..n_seg).map(|_| u(r.asymmetry)).collect();
        let per_seg: Vec<f64> = (0..n_seg).map(|_| u(r.offset_segment)).collect();
        let fric: Vec<f64> = (0..n).map(|_| 1.0 + u(r.friction_spread)).collect();
        let magnitude = if r.offset_common[1] > r.offset_common[0] {
            rng.random_range(r.offset_common[0]..=r.offset_common[1])
        } else {
            r.offset_common[0]
        };
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let drag = if r.tail_drag > 0.0 {
            rng.random_range(0.0..=r.tail_drag)
        } else {
            0.0
        };
        let base_offset = |j: usize| spec.segments.offset.get(j).copied().unwrap_or(0.0);
        spec.segments.offset = (0..n_seg)
            .map(|j| base_offset(j) + sign * magnitude + per_seg[j])
            .collect();
        spec.segments.gain = gain;
        spec.segments.tau1_scale = tau1;
        spec.segments.tau2_scale = tau2;
        spec.segments.asymmetry = asym;
        spec.link_friction_scale = fric;
        spec.tail_drag += drag * spec.mass * spec.gravity;
        spec
    }

    fn reset_env(&self, env: &mut Env) {
        let spec = self.sample_model(&mut env.rng);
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
        let n_valves = env.valves.len();
        let mut switched = 0.0;
        let mut ok = true;
        env.has_final = false;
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
                        let right = circ_dist(s, 0.25) < 0.25 * duty * (1.0 + bias);
                        let left = circ_dist(s, 0.75) < 0.25 * duty * (1.0 - bias);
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
        let y = env.sim.state();
        let ok = ok && y.iter().all(|v| v.is_finite());
        let done;
        if ok {
            let (p, psi) = ([y[idx::PX], y[idx::PY]], y[idx::PSI]);
            let t = env.task.reward(
                &self.scene.task,
                &mut env.rng,
                p,
                psi,
                self.scene.control_period,
                switched / n_valves as f64,
                self.body_length,
            );
            let mut sum = 0.0;
            for (dst, v) in terms.iter_mut().zip(t) {
                *dst = v as f32;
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
            *truncated = u8::from(!outside && env.steps >= self.episode_steps);
            done = outside || env.steps >= self.episode_steps;
        } else {
            // a numerical blow-up: end the episode, report it, and reset; the
            // other environments never see this one's state
            terms.iter_mut().for_each(|t| *t = 0.0);
            *reward = 0.0;
            *failure = 1;
            *terminated = 1;
            *truncated = 0;
            self.reset_env(env);
            self.write_obs(env, final_obs);
            self.write_obs(env, obs);
            return;
        }
        self.write_obs(env, obs);
        if done {
            final_obs.copy_from_slice(obs);
            let mut snap = std::mem::take(&mut env.final_state);
            env.snapshot(&mut snap);
            env.final_state = snap;
            env.has_final = true;
            self.reset_env(env);
            self.write_obs(env, obs);
        }
    }

    fn write_obs(&self, env: &mut Env, out: &mut [f32]) {
        let n_seg = self.n_links - 1;
        let noise = self.scene.sensor_noise.as_ref();
        let kind = self.scene.task.kind;
        let clock_phase = match self.scene.action_mode {
            ActionMode::Valves => self.scene.clock_frequency * env.sim.t(),
            ActionMode::Gait => env.gait_phase,
        };
        let task = env.task.clone_view(kind, &env.sim);
        let rng = &mut env.rng;
        let mut gauss = |sd: f64| -> f64 {
            if sd > 0.0 {
                sd * rng.sample::<f64, _>(StandardNormal)
            } else {
                0.0
            }
        };
        let o = env.sim.observe_state();
        let mut k = 0;
        let mut put = |out: &mut [f32], v: f64| {
            out[k] = v as f32;
            k += 1;
        };
        for &g in &self.groups {
            match g {
                obs_group::KAPPA => {
                    let sd = noise.map_or(0.0, |n| n.kappa);
                    for j in 0..n_seg {
                        put(out, o.kappa[j] + gauss(sd));
                    }
                }
                obs_group::KAPPA_DOT => {
                    let sd = noise.map_or(0.0, |n| n.kappa_dot);
                    for j in 0..n_seg {
                        put(out, o.kappa_dot[j] + gauss(sd));
                    }
                }
                obs_group::VELOCITY => {
                    let sd = noise.map_or(0.0, |n| n.velocity);
                    let (s, c) = o.heading.sin_cos();
                    let v = o.com_vel;
                    put(out, c * v[0] + s * v[1] + gauss(sd));
                    put(out, -s * v[0] + c * v[1] + gauss(sd));
                }
                obs_group::HEADING_RATE => {
                    let sd = noise.map_or(0.0, |n| n.heading_rate);
                    put(out, o.heading_rate + gauss(sd));
                }
                obs_group::HEADING_ERROR => {
                    let sd = noise.map_or(0.0, |n| n.heading);
                    // sin and cos are periodic: no wrapping to (-pi, pi]
                    let (se, ce) = (task.heading_error + gauss(sd)).sin_cos();
                    put(out, se);
                    put(out, ce);
                }
                obs_group::LATERAL_OFFSET => {
                    let sd = noise.map_or(0.0, |n| n.position);
                    put(out, task.lateral_offset + gauss(sd));
                }
                obs_group::GOAL_DISTANCE => {
                    let sd = noise.map_or(0.0, |n| n.position);
                    let d = if kind == TaskKind::Goal {
                        task.goal_distance + gauss(sd)
                    } else {
                        0.0
                    };
                    put(out, d);
                }
                obs_group::VALVES => {
                    for &v in &env.valves {
                        put(out, v);
                    }
                }
                obs_group::CLOCK => {
                    let (sa, ca) = (std::f64::consts::TAU * clock_phase.fract()).sin_cos();
                    put(out, sa);
                    put(out, ca);
                }
                _ => unreachable!(),
            }
        }
    }
}

/// Distance between two phases on the unit circle of cycles.
#[inline]
fn circ_dist(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(1.0);
    d.min(1.0 - d)
}

impl TaskState {
    fn clone_view(&self, kind: TaskKind, sim: &Simulator) -> crate::env::task::TargetView {
        let y = sim.state();
        self.view(kind, [y[idx::PX], y[idx::PY]], y[idx::PSI])
    }
}
