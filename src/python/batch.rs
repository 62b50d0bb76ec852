//! The pyo3 shell of the vectorised environment: `softsnake._core.BatchEnv`.
//! It converts Python values for the core (which checks them), holds the batch
//! behind a lock that Python threads share (one call at a time, the GIL
//! released while waiting and while the core steps) and returns each call's
//! results as new arrays.

use numpy::{PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use super::lock::{ForkLock, Guard};
use super::{count_arg, interruptible, to_py, type_name};
use crate::env::actions::{ActionBuffer, ActionSource};
use crate::env::batch::{check_seed, Autoreset, Batch, ResetSeeds, SeedArg, StepBuffers, N_TERMS};
use crate::env::observe::ObsGroup;
use crate::env::scene::{ActionMode, Scene, TaskKind};
use crate::env::task::REWARD_TERMS;
use crate::error::SnakeError;

fn to_toml_value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(toml::Value::Boolean(v.extract()?));
    }
    // numpy floats subclass float; numpy integers are ints through __index__
    if v.is_instance_of::<PyFloat>() {
        return Ok(toml::Value::Float(v.extract()?));
    }
    if v.is_instance_of::<PyString>() {
        return Ok(toml::Value::String(v.extract()?));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: Vec<Bound<'_, PyAny>> = v.try_iter()?.collect::<PyResult<_>>()?;
        let vals = items
            .iter()
            .enumerate()
            .map(|(i, x)| to_toml_value(&format!("{key}[{i}]"), x))
            .collect::<PyResult<Vec<_>>>()?;
        return Ok(toml::Value::Array(vals));
    }
    if v.is_instance_of::<PyInt>() || v.hasattr("__index__")? {
        if let Ok(i) = v.extract::<i64>() {
            return Ok(toml::Value::Integer(i));
        }
    }
    if let Ok(f) = v.extract::<f64>() {
        return Ok(toml::Value::Float(f));
    }
    Err(PyTypeError::new_err(format!(
        "{key} must be a bool, int, float, str or list, got {}",
        v.get_type().name().map(|n| n.to_string()).unwrap_or_default()
    )))
}

/// Converts the overrides dict into dotted keys and TOML values (their checks
/// are the core's `Scene::from_toml_with_overrides`).
fn override_list(overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<(String, toml::Value)>> {
    let mut out = Vec::new();
    if let Some(kw) = overrides {
        for (k, v) in kw.iter() {
            let key: String = k
                .extract()
                .map_err(|_| PyTypeError::new_err(format!("override keys must be str, got {}", type_name(&k))))?;
            let value = to_toml_value(&key, &v)?;
            out.push((key, value));
        }
    }
    Ok(out)
}

/// A seed argument as the core's seed check sees it.
fn seed_arg(name: &str, v: Option<&Bound<'_, PyAny>>) -> PyResult<Option<u64>> {
    let Some(v) = v else { return Ok(None) };
    if v.is_none() {
        return Ok(None);
    }
    let arg = if v.is_instance_of::<PyBool>() || !(v.is_instance_of::<PyInt>() || v.hasattr("__index__")?) {
        SeedArg::Other(type_name(v))
    } else {
        v.extract::<i128>().map_or(SeedArg::BigInt, SeedArg::Int)
    };
    check_seed(name, arg).map(Some).map_err(to_py)
}

/// A sequence of seeds (one int or None per environment), or None when `seed`
/// is not a sequence.
fn seed_list(seed: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<Option<u64>>>> {
    let Some(v) = seed else { return Ok(None) };
    // a dict iterates its keys and a set in no order: neither is a list of seeds
    let unordered = v.is_instance_of::<PyDict>()
        || v.is_instance_of::<pyo3::types::PySet>()
        || v.is_instance_of::<pyo3::types::PyFrozenSet>();
    if v.is_none()
        || v.is_instance_of::<PyInt>()
        || v.hasattr("__index__")?
        || v.is_instance_of::<PyString>()
        || unordered
    {
        return Ok(None);
    }
    let Ok(items) = v.try_iter() else { return Ok(None) };
    let mut out = Vec::new();
    for (i, item) in items.enumerate() {
        out.push(seed_arg(&format!("seed[{i}]"), Some(&item?))?);
    }
    Ok(Some(out))
}

/// A reset mask: None, or a sequence of bools (a numpy bool array).
fn mask_arg(mask: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<bool>>> {
    let Some(v) = mask else { return Ok(None) };
    if v.is_none() {
        return Ok(None);
    }
    if let Ok(a) = v.extract::<PyReadonlyArrayDyn<'_, bool>>() {
        return Ok(Some(a.as_array().iter().copied().collect()));
    }
    let items = v
        .try_iter()
        .map_err(|_| to_py(SnakeError::wrong_type("mask", "a sequence of bools", type_name(v))))?;
    let mut out = Vec::new();
    for (i, item) in items.enumerate() {
        let item = item?;
        if !item.is_instance_of::<PyBool>() {
            return Err(to_py(SnakeError::wrong_type(
                format!("mask[{i}]"),
                "a bool",
                type_name(&item),
            )));
        }
        out.push(item.extract()?);
    }
    Ok(Some(out))
}

/// Actions as the core's loader sees them: the array (kept alive) and its shape.
enum Held<'py> {
    Bool(PyReadonlyArrayDyn<'py, bool>),
    U8(PyReadonlyArrayDyn<'py, u8>),
    I64(PyReadonlyArrayDyn<'py, i64>),
    U64(PyReadonlyArrayDyn<'py, u64>),
    F32(PyReadonlyArrayDyn<'py, f32>),
    F64(PyReadonlyArrayDyn<'py, f64>),
}

impl Held<'_> {
    fn source(&self) -> PyResult<(ActionSource<'_>, Vec<usize>)> {
        let contiguous = |_| PyValueError::new_err("actions must be a C-contiguous array");
        Ok(match self {
            Held::Bool(a) => (
                ActionSource::Bool(a.as_slice().map_err(contiguous)?),
                a.shape().to_vec(),
            ),
            Held::U8(a) => (ActionSource::U8(a.as_slice().map_err(contiguous)?), a.shape().to_vec()),
            Held::I64(a) => (ActionSource::I64(a.as_slice().map_err(contiguous)?), a.shape().to_vec()),
            Held::U64(a) => (ActionSource::U64(a.as_slice().map_err(contiguous)?), a.shape().to_vec()),
            Held::F32(a) => (ActionSource::F32(a.as_slice().map_err(contiguous)?), a.shape().to_vec()),
            Held::F64(a) => (ActionSource::F64(a.as_slice().map_err(contiguous)?), a.shape().to_vec()),
        })
    }
}

/// Any array-like of numbers as a C-contiguous array of an element type the
/// core loads (other integer and real types are widened without loss).
fn hold_actions<'py>(py: Python<'py>, actions: &Bound<'py, PyAny>) -> PyResult<Held<'py>> {
    // the dtypes that learners hand over, as they are (no Python call)
    if let Some(h) = held_as_is(actions) {
        return Ok(h);
    }
    let np = py.import(intern!(py, "numpy"))?;
    let a = np.call_method1(intern!(py, "ascontiguousarray"), (actions,))?;
    if let Some(h) = held_as_is(&a) {
        return Ok(h);
    }
    let kind: String = a
        .getattr(intern!(py, "dtype"))?
        .getattr(intern!(py, "kind"))?
        .extract()?;
    let widen = |to: &str| a.call_method1(intern!(py, "astype"), (to,));
    let held = match kind.as_str() {
        "u" => Held::U64(widen("uint64")?.extract()?),
        "i" => Held::I64(widen("int64")?.extract()?),
        "f" => Held::F64(widen("float64")?.extract()?),
        _ => {
            let dtype: String = a.getattr(intern!(py, "dtype"))?.str()?.extract()?;
            return Err(to_py(SnakeError::wrong_type(
                "actions",
                "a numeric array (bool, integer or float)",
                format!("an array of dtype {dtype}"),
            )));
        }
    };
    Ok(held)
}

/// A C-contiguous numpy array of an element type the core loads, held as it is.
fn held_as_is<'py>(a: &Bound<'py, PyAny>) -> Option<Held<'py>> {
    fn contiguous<T: numpy::Element>(a: &Bound<'_, PyArrayDyn<T>>) -> bool {
        a.is_c_contiguous()
    }
    macro_rules! try_as {
        ($t:ty, $v:ident) => {
            if let Ok(x) = a.cast::<PyArrayDyn<$t>>() {
                return contiguous(x).then(|| Held::$v(x.readonly()));
            }
        };
    }
    try_as!(u8, U8);
    try_as!(i64, I64);
    try_as!(f32, F32);
    try_as!(f64, F64);
    try_as!(bool, Bool);
    try_as!(u64, U64);
    None
}

/// What a `BatchEnv` call may change: the batch, its action and output buffers.
struct Inner {
    batch: Batch,
    actions: ActionBuffer,
    buf: StepBuffers,
    /// Wall time spent in the core's step, s, in all and in the last step.
    core_seconds: f64,
    last_step_seconds: f64,
    closed: bool,
}

/// A step that took longer than this, or a batch of more environment substeps
/// than [`LONG_WORK`], runs so that Ctrl-C stops it (on a thread of its own while
/// the caller watches for signals; that costs tens of microseconds, nothing
/// beside such a step).
const LONG_STEP: f64 = 0.02;
const LONG_WORK: usize = 100_000;

/// What never changes after construction (read without the lock).
struct Meta {
    num_envs: usize,
    obs_dim: usize,
    action_dim: usize,
    action_mode: &'static str,
    task: &'static str,
    n_links: usize,
    obs_names: Vec<String>,
    obs_slices: Vec<(&'static str, usize, usize)>,
    episode_steps: u32,
    control_period: f64,
    body_length: f64,
    goal_radius: f64,
    arena_radius: Option<f64>,
    scene_toml: String,
    seed: u64,
    num_threads: Option<usize>,
    threads: usize,
    autoreset_mode: &'static str,
    max_episode_steps: Option<u32>,
}

/// B snakes stepped together in Rust (the core of `softsnake.envs` and
/// `softsnake.sb3`). `scene` is a TOML document (None: the default scene);
/// `overrides` maps dotted scene keys to values (`{"task.kind": "goal"}`);
/// `autoreset_mode` is one of Gymnasium's `AutoresetMode` values ("SameStep",
/// the default, "NextStep", "Disabled"); `max_episode_steps` adds Gymnasium's
/// TimeLimit (None: the scene's episode length only).
/// Threads may share it: calls take turns, and each returns its own arrays.
#[pyclass(module = "softsnake._core", frozen)]
pub struct BatchEnv {
    inner: ForkLock<Inner>,
    meta: Meta,
}

impl BatchEnv {
    /// The lock, for a call that needs the batch; a batch inherited mid-call
    /// through `fork` is reset first (its state was halfway through a step).
    fn lock<'a>(&'a self, py: Python<'_>) -> PyResult<Guard<'a, Inner>> {
        let mut g = self.inner.lock(py)?;
        if g.closed {
            return Err(PyRuntimeError::new_err("the BatchEnv is closed"));
        }
        if g.inherited {
            g.inherited = false;
            let inner = &mut *g;
            inner.buf = StepBuffers::new(&inner.batch);
            let Inner { batch, buf, .. } = inner;
            batch.reset(None, &mut buf.obs).map_err(to_py)?;
        }
        Ok(g)
    }

    /// Steps with `held` (GIL released), timing the core (for `core_seconds`).
    fn step_locked(py: Python<'_>, inner: &mut Inner, held: &Held<'_>, single: bool) -> PyResult<()> {
        let (src, shape) = held.source()?;
        let Inner {
            batch,
            actions,
            buf,
            core_seconds,
            last_step_seconds,
            ..
        } = inner;
        let long = *last_step_seconds > LONG_STEP || batch.num_envs() * batch.scene().substeps() > LONG_WORK;
        let t0 = std::time::Instant::now();
        let r = if long {
            interruptible(py, |stop| {
                batch.set_stop(stop);
                let r = batch.step_from(actions, src, &shape, single, buf.outputs());
                batch.set_stop(None);
                r
            })
        } else {
            Ok(py.detach(|| batch.step_from(actions, src, &shape, single, buf.outputs())))
        };
        *last_step_seconds = t0.elapsed().as_secs_f64();
        *core_seconds += *last_step_seconds;
        r?.map_err(to_py)
    }
}

fn bools<'py>(py: Python<'py>, v: &[u8]) -> Bound<'py, PyArray1<bool>> {
    // SAFETY: the array is filled completely before anyone can read it
    let a = unsafe { PyArray1::<bool>::new(py, v.len(), false) };
    // SAFETY: the array was just made here, C-contiguous, and nothing else refers to it
    let out = unsafe { a.as_slice_mut() }.expect("a new array is contiguous");
    for (o, &x) in out.iter_mut().zip(v) {
        *o = x != 0;
    }
    a
}

/// A new (rows, cols) float32 array holding `v` (one array object, no view).
fn rows_f32<'py>(py: Python<'py>, v: &[f32], rows: usize, cols: usize) -> Bound<'py, PyArray2<f32>> {
    // SAFETY: the array is filled completely before anyone can read it
    let a = unsafe { PyArray2::<f32>::new(py, [rows, cols], false) };
    // SAFETY: the array was just made here, C-contiguous, and nothing else refers to it
    unsafe { a.as_slice_mut() }
        .expect("a new array is contiguous")
        .copy_from_slice(v);
    a
}

py_methods! {
impl BatchEnv {
    #[new]
    #[allow(clippy::too_many_arguments)]
    #[pyo3(signature = (num_envs, seed=None, scene=None, num_threads=None, overrides=None, autoreset_mode=None, max_episode_steps=None))]
    fn new(
        py: Python<'_>,
        num_envs: &Bound<'_, PyAny>,
        seed: Option<&Bound<'_, PyAny>>,
        scene: Option<&str>,
        num_threads: Option<&Bound<'_, PyAny>>,
        overrides: Option<&Bound<'_, PyDict>>,
        autoreset_mode: Option<&str>,
        max_episode_steps: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let num_envs = count_arg("num_envs", Some(num_envs))?.unwrap_or(0);
        let num_threads = super::threads_arg(py, num_threads)?;
        let max_episode_steps = count_arg("max_episode_steps", max_episode_steps)?;
        let autoreset = autoreset_mode
            .map_or(Ok(Autoreset::default()), Autoreset::from_name)
            .map_err(to_py)?;
        let seed = seed_arg("seed", seed)?.unwrap_or(0);
        let scene = Scene::from_toml_with_overrides(scene.unwrap_or(""), &override_list(overrides)?).map_err(to_py)?;
        let scene_toml = scene.to_toml();
        let mut batch = py
            .detach(move || Batch::new(scene, num_envs, seed, num_threads))
            .map_err(to_py)?;
        batch.set_autoreset(autoreset);
        batch
            .set_max_episode_steps(max_episode_steps.map(|n| n as u64))
            .map_err(to_py)?;
        let sc = batch.scene();
        let meta = Meta {
            num_envs: batch.num_envs(),
            obs_dim: batch.obs_dim(),
            action_dim: batch.action_dim(),
            action_mode: match sc.action_mode {
                ActionMode::Valves => "valves",
                ActionMode::Gait => "gait",
            },
            task: match sc.task.kind {
                TaskKind::Straight => "straight",
                TaskKind::Goal => "goal",
                TaskKind::Speed => "speed",
            },
            n_links: batch.base_model().n_links,
            obs_names: batch.obs_names(),
            obs_slices: batch
                .obs_layout()
                .slices()
                .into_iter()
                .map(|(g, a, b)| (g.name(), a, b))
                .collect(),
            episode_steps: batch.episode_steps(),
            control_period: sc.control_period,
            body_length: batch.body_length(),
            goal_radius: sc.task.goal_radius,
            arena_radius: sc.arena.as_ref().map(|a| a.radius),
            scene_toml,
            seed,
            num_threads,
            threads: batch.num_threads(),
            autoreset_mode: batch.autoreset().name(),
            max_episode_steps: batch.max_episode_steps(),
        };
        let buf = StepBuffers::new(&batch);
        Ok(BatchEnv {
            inner: ForkLock::new(Inner {
                batch,
                actions: ActionBuffer::default(),
                buf,
                core_seconds: 0.0,
                last_step_seconds: 0.0,
                closed: false,
            }),
            meta,
        })
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> PyResult<usize> {
        Ok(self.meta.num_envs)
    }
    /// Length of one observation.
    #[getter]
    fn obs_dim(&self) -> PyResult<usize> {
        Ok(self.meta.obs_dim)
    }
    /// Length of one action.
    #[getter]
    fn action_dim(&self) -> PyResult<usize> {
        Ok(self.meta.action_dim)
    }
    /// "valves" or "gait".
    #[getter]
    fn action_mode(&self) -> PyResult<&'static str> {
        Ok(self.meta.action_mode)
    }
    /// The task: "straight", "goal" or "speed".
    #[getter]
    fn task(&self) -> PyResult<&'static str> {
        Ok(self.meta.task)
    }
    /// Number of links N.
    #[getter]
    fn n_links(&self) -> PyResult<usize> {
        Ok(self.meta.n_links)
    }
    /// Names of the observation entries, in order.
    #[getter]
    fn obs_names(&self) -> PyResult<Vec<String>> {
        Ok(self.meta.obs_names.clone())
    }
    /// The observation's groups in order, each with its entries `[start, stop)`.
    #[getter]
    fn obs_slices(&self) -> PyResult<Vec<(&'static str, usize, usize)>> {
        Ok(self.meta.obs_slices.clone())
    }
    /// All observation groups the scene may select, in their order.
    #[staticmethod]
    fn obs_groups() -> PyResult<Vec<&'static str>> {
        Ok(ObsGroup::names())
    }
    /// Names of the reward terms, in the order of the `terms` array.
    #[staticmethod]
    fn reward_terms() -> PyResult<Vec<&'static str>> {
        Ok(REWARD_TERMS.to_vec())
    }
    /// Control steps per episode.
    #[getter]
    fn episode_steps(&self) -> PyResult<u32> {
        Ok(self.meta.episode_steps)
    }
    /// Control period, s.
    #[getter]
    fn control_period(&self) -> PyResult<f64> {
        Ok(self.meta.control_period)
    }
    /// Body length of the nominal snake, m.
    #[getter]
    fn body_length(&self) -> PyResult<f64> {
        Ok(self.meta.body_length)
    }
    /// Radius of a goal (goal task), in body lengths.
    #[getter]
    fn goal_radius(&self) -> PyResult<f64> {
        Ok(self.meta.goal_radius)
    }
    /// The arena radius (m), or None.
    #[getter]
    fn arena_radius(&self) -> PyResult<Option<f64>> {
        Ok(self.meta.arena_radius)
    }
    /// The effective scene (with the overrides applied) as TOML.
    #[getter]
    fn scene_toml(&self) -> PyResult<&str> {
        Ok(self.meta.scene_toml.as_str())
    }
    /// The seed the batch was built with.
    #[getter]
    fn seed(&self) -> PyResult<u64> {
        Ok(self.meta.seed)
    }
    /// The thread count asked for (None: decided by the thread policy).
    #[getter]
    fn num_threads(&self) -> PyResult<Option<usize>> {
        Ok(self.meta.num_threads)
    }
    /// The thread count the step uses: the one asked for (or
    /// `SOFTSNAKE_NUM_THREADS`, or every CPU), at most the CPUs this process may use.
    #[getter]
    fn threads(&self) -> PyResult<usize> {
        Ok(self.meta.threads)
    }
    /// The autoreset mode: "SameStep", "NextStep" or "Disabled" (Gymnasium's
    /// `AutoresetMode` values).
    #[getter]
    fn autoreset_mode(&self) -> PyResult<&'static str> {
        Ok(self.meta.autoreset_mode)
    }
    /// The TimeLimit on top of the scene's episode length, in steps (None: none).
    #[getter]
    fn max_episode_steps(&self) -> PyResult<Option<u32>> {
        Ok(self.meta.max_episode_steps)
    }
    /// Numerical failures so far (each one reset its environment).
    #[getter]
    fn failures(&self, py: Python<'_>) -> PyResult<u64> {
        Ok(self.lock(py)?.batch.failures())
    }
    /// Wall time spent in the core's step so far, s.
    #[getter]
    fn core_seconds(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(self.lock(py)?.core_seconds)
    }

    /// Resets the environments of `mask` (None: all; else one bool per
    /// environment) and returns the observations (float32, B x obs_dim; the rows
    /// of the others are their latest observations). `seed`: None (the random
    /// streams go on), an int in [0, 2**63) (environment i reseeds from seed + i)
    /// or one int or None per environment.
    #[pyo3(signature = (seed=None, mask=None))]
    fn reset<'py>(
        &self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
        mask: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let each = seed_list(seed)?;
        let base = if each.is_none() { seed_arg("seed", seed)? } else { None };
        let mask = mask_arg(mask)?;
        let mut g = self.lock(py)?;
        let Inner { batch, buf, .. } = &mut *g;
        let seeds = match (&each, base) {
            (Some(list), _) => ResetSeeds::Each(list),
            (None, Some(s)) => ResetSeeds::Base(s),
            (None, None) => ResetSeeds::Keep,
        };
        py.detach(|| batch.reset_where(seeds, mask.as_deref(), &mut buf.obs))
            .map_err(to_py)?;
        Ok(PyArray1::from_slice(py, &buf.obs)
            .reshape([self.meta.num_envs, self.meta.obs_dim])?
            .into_any())
    }

    /// Resets environment `index` (reseeding it from `seed` if given) and
    /// returns its observation (float32, obs_dim).
    #[pyo3(signature = (index, seed=None))]
    fn reset_one<'py>(
        &self,
        py: Python<'py>,
        index: usize,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let seed = seed_arg("seed", seed)?;
        let mut g = self.lock(py)?;
        let d = self.meta.obs_dim;
        let mut row = vec![0.0f32; d];
        g.batch.reset_one(index, seed, &mut row).map_err(to_py)?;
        g.buf.obs[index * d..(index + 1) * d].copy_from_slice(&row);
        Ok(PyArray1::from_vec(py, row))
    }

    /// Steps every environment by one control period with `actions` (B x
    /// action_dim, or action_dim for a batch of one; any numeric array: valve
    /// mode 0/1, gait mode floats in [-1, 1]; errors name the entry). Returns
    /// new arrays `(obs, reward, terminated, truncated, final_obs, terms,
    /// failure)`: float32 B x obs_dim, float32 B, bool B, bool B, float32 B x
    /// obs_dim (the last observation of the episodes that ended; the rows of
    /// the others are not meaningful), float32 B x 5 (the weighted reward
    /// terms), bool B (a numerical failure reset the environment). With
    /// `single=True` a batch of one takes one environment's action, of shape
    /// (action_dim,).
    #[pyo3(signature = (actions, single=false))]
    fn step<'py>(&self, py: Python<'py>, actions: &Bound<'py, PyAny>, single: bool) -> PyResult<Bound<'py, PyTuple>> {
        let held = hold_actions(py, actions)?;
        let mut g = self.lock(py)?;
        Self::step_locked(py, &mut g, &held, single)?;
        let (b, d) = (self.meta.num_envs, self.meta.obs_dim);
        let buf = &g.buf;
        PyTuple::new(
            py,
            [
                rows_f32(py, &buf.obs, b, d).into_any(),
                PyArray1::from_slice(py, &buf.reward).into_any(),
                bools(py, &buf.terminated).into_any(),
                bools(py, &buf.truncated).into_any(),
                rows_f32(py, &buf.final_obs, b, d).into_any(),
                rows_f32(py, &buf.terms, b, N_TERMS).into_any(),
                bools(py, &buf.failure).into_any(),
            ],
        )
    }

    /// One SB3 `VecEnv` step: steps with `actions` (as `step`) and returns
    /// `(obs, rewards, dones, infos, terms)`: float32 B x obs_dim, float32 B,
    /// bool B, one dict per environment with `reward_terms` (a dict of the
    /// weighted terms; left out with `info_terms=False`), `numerical_failure`,
    /// `TimeLimit.truncated` and, where the episode ended, `terminal_observation`
    /// (its last observation; `obs` already holds the next episode's first), and
    /// the terms as a float32 B x 5 array.
    #[pyo3(signature = (actions, info_terms=true))]
    fn step_sb3<'py>(
        &self,
        py: Python<'py>,
        actions: &Bound<'py, PyAny>,
        info_terms: bool,
    ) -> PyResult<Bound<'py, PyTuple>> {
        let held = hold_actions(py, actions)?;
        let mut g = self.lock(py)?;
        Self::step_locked(py, &mut g, &held, false)?;
        let (b, d) = (self.meta.num_envs, self.meta.obs_dim);
        let buf = &g.buf;
        let obs = rows_f32(py, &buf.obs, b, d);
        let reward = PyArray1::from_slice(py, &buf.reward);
        let done: Vec<bool> = (0..b)
            .map(|i| buf.terminated[i] != 0 || buf.truncated[i] != 0)
            .collect();
        let names = [
            intern!(py, "progress"),
            intern!(py, "lateral"),
            intern!(py, "heading"),
            intern!(py, "switching"),
            intern!(py, "goal"),
        ];
        debug_assert_eq!(REWARD_TERMS, ["progress", "lateral", "heading", "switching", "goal"]);
        let infos = PyList::empty(py);
        for (i, &ended) in done.iter().enumerate() {
            let info = PyDict::new(py);
            if info_terms {
                let rt = PyDict::new(py);
                for (k, name) in names.iter().enumerate() {
                    rt.set_item(name, buf.terms[i * N_TERMS + k] as f64)?;
                }
                info.set_item(intern!(py, "reward_terms"), rt)?;
            }
            info.set_item(intern!(py, "numerical_failure"), buf.failure[i] != 0)?;
            info.set_item(
                intern!(py, "TimeLimit.truncated"),
                buf.truncated[i] != 0 && buf.terminated[i] == 0,
            )?;
            if ended {
                let last = PyArray1::from_slice(py, &buf.final_obs[i * d..(i + 1) * d]);
                info.set_item(intern!(py, "terminal_observation"), last)?;
            }
            infos.append(info)?;
        }
        let terms = rows_f32(py, &buf.terms, b, N_TERMS);
        PyTuple::new(
            py,
            [
                obs.into_any(),
                reward.into_any(),
                PyArray1::from_vec(py, done).into_any(),
                infos.into_any(),
                terms.into_any(),
            ],
        )
    }

    /// Spin-waiting helper threads for the step (see `Batch::set_spin_wait`):
    /// True keeps the helpers spinning after each step instead of sleeping (for
    /// as long as the gap between steps suggests, at most 2 ms), for loops that
    /// step every few hundred microseconds on a machine with a core to spare.
    /// False with one thread.
    #[getter]
    fn spin_wait(&self, py: Python<'_>) -> PyResult<bool> {
        Ok(self.lock(py)?.batch.spin_wait())
    }
    #[setter]
    fn set_spin_wait(&self, py: Python<'_>, on: bool) -> PyResult<()> {
        self.lock(py)?.batch.set_spin_wait(on);
        Ok(())
    }

    /// Stops the helper threads and refuses every later call that needs the
    /// batch (waits for a call in progress; a second close does nothing).
    fn close(&self, py: Python<'_>) -> PyResult<()> {
        let mut g = self.inner.lock(py)?;
        g.batch.set_spin_wait(false);
        g.closed = true;
        Ok(())
    }

    /// Whether `close` was called.
    #[getter]
    fn closed(&self, py: Python<'_>) -> PyResult<bool> {
        Ok(self.inner.lock(py)?.closed)
    }

    /// What a renderer needs of environment `index`, as a dict.
    fn render_state<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let r = self.lock(py)?.batch.render_state(index).map_err(to_py)?;
        render_dict(py, &r)
    }

    /// The last state of the episode that environment `index` ended in the
    /// latest step (the step already reset it), as `render_state` gives it; None
    /// if it did not end then.
    fn final_render_state<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        let g = self.lock(py)?;
        match g.batch.final_render_state(index).map_err(to_py)? {
            None => Ok(None),
            Some(r) => Ok(Some(render_dict(py, r)?)),
        }
    }

    /// The (randomised) model of environment `index` in its current episode, as TOML.
    fn env_model_toml(&self, py: Python<'_>, index: usize) -> PyResult<String> {
        self.lock(py)?
            .batch
            .env_model(index)
            .map(|m| m.to_toml())
            .ok_or_else(|| PyValueError::new_err(format!("index {index} out of range")))
    }

    /// Test hook: the next step of environment `index` fails numerically.
    fn _poison(&self, py: Python<'_>, index: usize) -> PyResult<()> {
        self.lock(py)?.batch.poison(index).map_err(to_py)
    }
}
}

fn render_dict<'py>(py: Python<'py>, r: &crate::env::batch::RenderState) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("t", r.t)?;
    d.set_item("l1", r.l1)?;
    d.set_item("theta", r.theta.clone())?;
    d.set_item("links", r.links.iter().map(|p| p.to_vec()).collect::<Vec<_>>())?;
    d.set_item("kappa", r.kappa.clone())?;
    d.set_item("com", r.com.to_vec())?;
    d.set_item("heading", r.heading)?;
    d.set_item("origin", r.origin.to_vec())?;
    d.set_item("target_heading", r.target_heading)?;
    d.set_item("goal", r.goal.to_vec())?;
    d.set_item("valves", r.valves.clone())?;
    Ok(d)
}
