//! The pyo3 shell of the vectorised environment: `softsnake._core.BatchEnv`.
//! Checks shapes once, releases the GIL, steps the Rust batch, which writes
//! straight into the caller's numpy arrays.

use numpy::{
    Element, PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyReadwriteArrayDyn, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::intern;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use crate::env::batch::{Actions, Batch, StepOutputs, N_TERMS};
use crate::env::observe::ObsGroup;
use crate::env::scene::{ActionMode, Scene};
use crate::env::task::REWARD_TERMS;
use crate::error::SnakeError;

fn to_py(e: SnakeError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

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

/// Parses a scene and applies dotted-key overrides (`task.progress_weight`).
fn build_scene(scene: Option<&str>, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Scene> {
    let text = scene.unwrap_or("");
    if overrides.map_or(true, |kw| kw.is_empty()) {
        // parse the user's own text, so that errors point at its lines
        return Scene::from_toml(text).map_err(to_py);
    }
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| PyValueError::new_err(format!("could not parse the scene TOML: {e}")))?;
    if let Some(kw) = overrides {
        for (k, v) in kw.iter() {
            let key: String = k.extract()?;
            let value = to_toml_value(&key, &v)?;
            let parts: Vec<&str> = key.split('.').collect();
            let mut t = &mut table;
            for p in &parts[..parts.len() - 1] {
                let entry = t
                    .entry(p.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                t = entry
                    .as_table_mut()
                    .ok_or_else(|| PyValueError::new_err(format!("scene key `{p}` is not a table (in `{key}`)")))?;
            }
            t.insert(parts[parts.len() - 1].to_string(), value);
        }
    }
    let text = toml::to_string(&table).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Scene::from_toml(&text).map_err(to_py)
}

/// B snakes stepped together in Rust (the core of `softsnake.envs` and
/// `softsnake.sb3`). `scene` is a TOML document (None: the default scene);
/// `overrides` maps dotted scene keys to values (`{"task.kind": "goal"}`).
#[pyclass(module = "softsnake._core")]
pub struct BatchEnv {
    batch: Batch,
    scene_toml: String,
    seed: u64,
    num_threads: Option<usize>,
    /// The buffers of `load_actions` / `step_sb3` (sized at the first call).
    sb3: Sb3Buffers,
}

/// What the SB3 step path keeps between calls: the loaded actions and the
/// step's outputs before they become Python objects.
#[derive(Default)]
struct Sb3Buffers {
    valves: Vec<u8>,
    gait: Vec<f32>,
    loaded: bool,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    reward: Vec<f32>,
    terminated: Vec<u8>,
    truncated: Vec<u8>,
    failure: Vec<u8>,
    terms: Vec<f32>,
    /// Wall time spent in the Rust core's step by `step_sb3`, s.
    core_seconds: f64,
}

/// Copies a (B, A) array of `T` into `out` through `conv`, which refuses a
/// value with the reason; errors name the entry.
fn load_rows<T: Element + Copy + std::fmt::Debug>(
    a: &Bound<'_, PyArrayDyn<T>>,
    shape: [usize; 2],
    out: &mut [f32],
    conv: impl Fn(T) -> Result<f32, &'static str>,
) -> PyResult<()> {
    let ro = a.readonly();
    let view = ro.as_array();
    if view.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "actions must have shape ({}, {}), got {:?}",
            shape[0],
            shape[1],
            view.shape()
        )));
    }
    for (k, (o, &v)) in out.iter_mut().zip(view.iter()).enumerate() {
        *o = conv(v).map_err(|why| {
            PyValueError::new_err(format!("actions[{}, {}] = {v:?}: {why}", k / shape[1], k % shape[1]))
        })?;
    }
    Ok(())
}

const VALVE_RULE: &str = "a valve action must be 0 (closed) or 1 (open)";
const GAIT_RULE: &str = "gait actions must be finite numbers in [-1, 1]";

fn valve_f64(v: f64) -> Result<f32, &'static str> {
    if v == 0.0 || v == 1.0 {
        Ok(v as f32)
    } else {
        Err(VALVE_RULE)
    }
}

fn gait_f64(v: f64) -> Result<f32, &'static str> {
    if v.is_finite() && (-1.0..=1.0).contains(&v) {
        Ok(v as f32)
    } else {
        Err(GAIT_RULE)
    }
}

fn slice_f32<'a>(name: &str, a: &'a mut PyReadwriteArrayDyn<'_, f32>, len: usize) -> PyResult<&'a mut [f32]> {
    let n = a.len();
    let s = a
        .as_slice_mut()
        .map_err(|_| PyValueError::new_err(format!("{name} must be a C-contiguous float32 array")))?;
    if n != len {
        return Err(PyValueError::new_err(format!("{name} must hold {len} values, got {n}")));
    }
    Ok(s)
}

fn slice_u8<'a>(name: &str, a: &'a mut PyReadwriteArrayDyn<'_, u8>, len: usize) -> PyResult<&'a mut [u8]> {
    let n = a.len();
    let s = a
        .as_slice_mut()
        .map_err(|_| PyValueError::new_err(format!("{name} must be a C-contiguous uint8 array")))?;
    if n != len {
        return Err(PyValueError::new_err(format!("{name} must hold {len} values, got {n}")));
    }
    Ok(s)
}

#[pymethods]
impl BatchEnv {
    #[new]
    #[pyo3(signature = (num_envs, seed=0, scene=None, num_threads=None, overrides=None))]
    fn new(
        py: Python<'_>,
        num_envs: usize,
        seed: u64,
        scene: Option<&str>,
        num_threads: Option<usize>,
        overrides: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let scene = build_scene(scene, overrides)?;
        let scene_toml = scene.to_toml();
        let batch = py
            .detach(move || Batch::new(scene, num_envs, seed, num_threads))
            .map_err(to_py)?;
        Ok(BatchEnv {
            batch,
            scene_toml,
            seed,
            num_threads,
            sb3: Sb3Buffers::default(),
        })
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.num_envs()
    }
    /// Length of one observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.batch.obs_dim()
    }
    /// Length of one action.
    #[getter]
    fn action_dim(&self) -> usize {
        self.batch.action_dim()
    }
    /// "valves" or "gait".
    #[getter]
    fn action_mode(&self) -> &'static str {
        match self.batch.scene().action_mode {
            ActionMode::Valves => "valves",
            ActionMode::Gait => "gait",
        }
    }
    /// The task: "straight", "goal" or "speed".
    #[getter]
    fn task(&self) -> &'static str {
        match self.batch.scene().task.kind {
            crate::env::scene::TaskKind::Straight => "straight",
            crate::env::scene::TaskKind::Goal => "goal",
            crate::env::scene::TaskKind::Speed => "speed",
        }
    }
    /// Number of links N.
    #[getter]
    fn n_links(&self) -> usize {
        self.batch.base_model().n_links
    }
    /// Names of the observation entries, in order.
    #[getter]
    fn obs_names(&self) -> Vec<String> {
        self.batch.obs_names()
    }
    /// The observation's groups in order, each with its entries `[start, stop)`.
    #[getter]
    fn obs_slices(&self) -> Vec<(&'static str, usize, usize)> {
        self.batch
            .obs_layout()
            .slices()
            .into_iter()
            .map(|(g, a, b)| (g.name(), a, b))
            .collect()
    }
    /// All observation groups the scene may select, in their order.
    #[staticmethod]
    fn obs_groups() -> Vec<&'static str> {
        ObsGroup::names()
    }
    /// Names of the reward terms, in the order of the `terms` array.
    #[staticmethod]
    fn reward_terms() -> Vec<&'static str> {
        REWARD_TERMS.to_vec()
    }
    /// Control steps per episode.
    #[getter]
    fn episode_steps(&self) -> u32 {
        self.batch.episode_steps()
    }
    /// Control period, s.
    #[getter]
    fn control_period(&self) -> f64 {
        self.batch.scene().control_period
    }
    /// Body length of the nominal snake, m.
    #[getter]
    fn body_length(&self) -> f64 {
        self.batch.body_length()
    }
    /// Numerical failures so far (each one reset its environment).
    #[getter]
    fn failures(&self) -> u64 {
        self.batch.failures()
    }
    /// The effective scene (with the overrides applied) as TOML.
    #[getter]
    fn scene_toml(&self) -> &str {
        &self.scene_toml
    }
    /// The seed the batch was built with.
    #[getter]
    fn seed(&self) -> u64 {
        self.seed
    }
    /// The thread count asked for (None: all cores).
    #[getter]
    fn num_threads(&self) -> Option<usize> {
        self.num_threads
    }
    /// Radius of a goal (goal task), in body lengths.
    #[getter]
    fn goal_radius(&self) -> f64 {
        self.batch.scene().task.goal_radius
    }
    /// The arena radius (m), or None.
    #[getter]
    fn arena_radius(&self) -> Option<f64> {
        self.batch.scene().arena.as_ref().map(|a| a.radius)
    }

    /// Resets every environment into `obs` (float32, B x obs_dim); with `seed`,
    /// environment i reseeds from seed + i.
    #[pyo3(signature = (obs, seed=None))]
    fn reset(&mut self, py: Python<'_>, mut obs: PyReadwriteArrayDyn<'_, f32>, seed: Option<u64>) -> PyResult<()> {
        let len = self.batch.num_envs() * self.batch.obs_dim();
        let o = slice_f32("obs", &mut obs, len)?;
        let batch = &mut self.batch;
        py.detach(|| batch.reset(seed, o)).map_err(to_py)
    }

    /// Resets environment `index` into `obs` (obs_dim values).
    #[pyo3(signature = (index, obs, seed=None))]
    fn reset_one(
        &mut self,
        py: Python<'_>,
        index: usize,
        mut obs: PyReadwriteArrayDyn<'_, f32>,
        seed: Option<u64>,
    ) -> PyResult<()> {
        let len = self.batch.obs_dim();
        let o = slice_f32("obs", &mut obs, len)?;
        let batch = &mut self.batch;
        py.detach(|| batch.reset_one(index, seed, o)).map_err(to_py)
    }

    /// Steps every environment by one control period. `actions`: uint8 (valve
    /// mode) or float32 (gait mode), B x action_dim. Writes obs, reward,
    /// terminated, truncated, final_obs, terms (B x 5) and failure.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        mut obs: PyReadwriteArrayDyn<'_, f32>,
        mut reward: PyReadwriteArrayDyn<'_, f32>,
        mut terminated: PyReadwriteArrayDyn<'_, u8>,
        mut truncated: PyReadwriteArrayDyn<'_, u8>,
        mut final_obs: PyReadwriteArrayDyn<'_, f32>,
        mut terms: PyReadwriteArrayDyn<'_, f32>,
        mut failure: PyReadwriteArrayDyn<'_, u8>,
    ) -> PyResult<()> {
        let b = self.batch.num_envs();
        let d = self.batch.obs_dim();
        let out = StepOutputs {
            obs: slice_f32("obs", &mut obs, b * d)?,
            reward: slice_f32("reward", &mut reward, b)?,
            terminated: slice_u8("terminated", &mut terminated, b)?,
            truncated: slice_u8("truncated", &mut truncated, b)?,
            final_obs: slice_f32("final_obs", &mut final_obs, b * d)?,
            terms: slice_f32("terms", &mut terms, b * N_TERMS)?,
            failure: slice_u8("failure", &mut failure, b)?,
        };
        let batch = &mut self.batch;
        match batch.scene().action_mode {
            ActionMode::Valves => {
                let a: PyReadonlyArrayDyn<'_, u8> = actions
                    .extract()
                    .map_err(|_| PyTypeError::new_err("actions must be a uint8 array in valve mode"))?;
                let a = a
                    .as_slice()
                    .map_err(|_| PyValueError::new_err("actions must be C-contiguous"))?;
                py.detach(|| batch.step(Actions::Valves(a), out)).map_err(to_py)
            }
            ActionMode::Gait => {
                let a: PyReadonlyArrayDyn<'_, f32> = actions
                    .extract()
                    .map_err(|_| PyTypeError::new_err("actions must be a float32 array in gait mode"))?;
                let a = a
                    .as_slice()
                    .map_err(|_| PyValueError::new_err("actions must be C-contiguous"))?;
                py.detach(|| batch.step(Actions::Gait(a), out)).map_err(to_py)
            }
        }
    }

    /// Checks and stores the actions of the next `step_sb3`: a (B, action_dim)
    /// numpy array of int64, int32, uint8, bool, float64 or float32 (valve mode:
    /// every value exactly 0 or 1; gait mode, floats only: finite, in [-1, 1]).
    /// ValueError naming the entry or the shape, TypeError for another dtype.
    fn load_actions(&mut self, actions: &Bound<'_, PyAny>) -> PyResult<()> {
        let shape = [self.batch.num_envs(), self.batch.action_dim()];
        let n = shape[0] * shape[1];
        let sb = &mut self.sb3;
        sb.loaded = false;
        let mut vals = std::mem::take(&mut sb.gait);
        vals.resize(n, 0.0);
        let valves = self.batch.scene().action_mode == ActionMode::Valves;
        let r = if valves {
            if let Ok(a) = actions.cast::<PyArrayDyn<i64>>() {
                load_rows(a, shape, &mut vals, |v| valve_f64(v as f64))
            } else if let Ok(a) = actions.cast::<PyArrayDyn<i32>>() {
                load_rows(a, shape, &mut vals, |v| valve_f64(v as f64))
            } else if let Ok(a) = actions.cast::<PyArrayDyn<u8>>() {
                load_rows(a, shape, &mut vals, |v| valve_f64(v as f64))
            } else if let Ok(a) = actions.cast::<PyArrayDyn<bool>>() {
                load_rows(a, shape, &mut vals, |v| Ok(if v { 1.0 } else { 0.0 }))
            } else if let Ok(a) = actions.cast::<PyArrayDyn<f64>>() {
                load_rows(a, shape, &mut vals, valve_f64)
            } else if let Ok(a) = actions.cast::<PyArrayDyn<f32>>() {
                load_rows(a, shape, &mut vals, |v| valve_f64(v as f64))
            } else {
                Err(PyTypeError::new_err(
                    "actions must be a numpy array of dtype int64, int32, uint8, bool, float64 or float32 (0/1 valve states)",
                ))
            }
        } else if let Ok(a) = actions.cast::<PyArrayDyn<f32>>() {
            load_rows(a, shape, &mut vals, |v| gait_f64(v as f64))
        } else if let Ok(a) = actions.cast::<PyArrayDyn<f64>>() {
            load_rows(a, shape, &mut vals, gait_f64)
        } else {
            Err(PyTypeError::new_err(
                "actions must be a numpy array of dtype float32 or float64 in gait mode",
            ))
        };
        if r.is_ok() && valves {
            sb.valves.clear();
            sb.valves.extend(vals.iter().map(|&v| v as u8));
        }
        sb.gait = vals;
        r?;
        sb.loaded = true;
        Ok(())
    }

    /// Steps every environment with the actions of `load_actions` (GIL
    /// released for the core) and returns SB3's `(obs, rewards, dones, infos)`:
    /// new arrays (float32 B x obs_dim, float32 B, bool B) and one dict per
    /// environment with `reward_terms` (a dict of the weighted terms),
    /// `numerical_failure`, `TimeLimit.truncated` and, where the episode ended,
    /// `terminal_observation` (its last observation; `obs` already holds the next
    /// episode's first). Also writes the terms into `terms` (float32, B x 5);
    /// with `info_terms=False` the infos leave `reward_terms` out (the array has
    /// them: a dict per environment and step is most of this call's own cost).
    #[pyo3(signature = (terms, info_terms=true))]
    fn step_sb3<'py>(
        &mut self,
        py: Python<'py>,
        mut terms: PyReadwriteArrayDyn<'py, f32>,
        info_terms: bool,
    ) -> PyResult<Bound<'py, PyTuple>> {
        if !self.sb3.loaded {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(
                "step_sb3() without load_actions(): actions are used once",
            ));
        }
        let b = self.batch.num_envs();
        let d = self.batch.obs_dim();
        let terms_out = slice_f32("terms", &mut terms, b * N_TERMS)?;
        let sb = &mut self.sb3;
        sb.loaded = false;
        sb.obs.resize(b * d, 0.0);
        sb.final_obs.resize(b * d, 0.0);
        sb.reward.resize(b, 0.0);
        for v in [&mut sb.terminated, &mut sb.truncated, &mut sb.failure] {
            v.resize(b, 0);
        }
        sb.terms.resize(b * N_TERMS, 0.0);
        let batch = &mut self.batch;
        let valves = batch.scene().action_mode == ActionMode::Valves;
        let t0 = std::time::Instant::now();
        let r = py.detach(|| {
            let out = StepOutputs {
                obs: &mut sb.obs,
                reward: &mut sb.reward,
                terminated: &mut sb.terminated,
                truncated: &mut sb.truncated,
                final_obs: &mut sb.final_obs,
                terms: &mut sb.terms,
                failure: &mut sb.failure,
            };
            if valves {
                batch.step(Actions::Valves(&sb.valves), out)
            } else {
                batch.step(Actions::Gait(&sb.gait), out)
            }
        });
        sb.core_seconds += t0.elapsed().as_secs_f64();
        r.map_err(to_py)?;
        terms_out.copy_from_slice(&sb.terms);
        let obs = PyArray1::from_slice(py, &sb.obs).reshape([b, d])?;
        let reward = PyArray1::from_slice(py, &sb.reward);
        let done: Vec<bool> = (0..b).map(|i| sb.terminated[i] != 0 || sb.truncated[i] != 0).collect();
        let dones = PyArray1::from_slice(py, &done);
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
                    rt.set_item(name, sb.terms[i * N_TERMS + k] as f64)?;
                }
                info.set_item(intern!(py, "reward_terms"), rt)?;
            }
            info.set_item(intern!(py, "numerical_failure"), sb.failure[i] != 0)?;
            info.set_item(
                intern!(py, "TimeLimit.truncated"),
                sb.truncated[i] != 0 && sb.terminated[i] == 0,
            )?;
            if ended {
                let last = PyArray1::from_slice(py, &sb.final_obs[i * d..(i + 1) * d]);
                info.set_item(intern!(py, "terminal_observation"), last)?;
            }
            infos.append(info)?;
        }
        PyTuple::new(
            py,
            [obs.into_any(), reward.into_any(), dones.into_any(), infos.into_any()],
        )
    }

    /// Wall time spent in the Rust core's step by `step_sb3` so far, s.
    #[getter]
    fn core_seconds(&self) -> f64 {
        self.sb3.core_seconds
    }

    /// Spin-waiting helper threads for `step` and `step_sb3` (see
    /// `Batch::set_spin_wait`): True keeps the helpers spinning for 2 ms after
    /// each step instead of sleeping, for loops that step every few hundred
    /// microseconds on a machine with a core to spare. False with one thread.
    #[getter]
    fn spin_wait(&self) -> bool {
        self.batch.spin_wait()
    }
    #[setter]
    fn set_spin_wait(&mut self, on: bool) {
        self.batch.set_spin_wait(on);
    }

    /// What a renderer needs of environment `index`, as a dict.
    fn render_state<'py>(&mut self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyDict>> {
        let r = self.batch.render_state(index).map_err(to_py)?;
        render_dict(py, &r)
    }

    /// The last state of the episode that environment `index` ended in the
    /// latest step (the step already reset it), as `render_state` gives it; None
    /// if it did not end then.
    fn final_render_state<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Option<Bound<'py, PyDict>>> {
        match self.batch.final_render_state(index).map_err(to_py)? {
            None => Ok(None),
            Some(r) => Ok(Some(render_dict(py, r)?)),
        }
    }

    /// The (randomised) model of environment `index` in its current episode, as TOML.
    fn env_model_toml(&self, index: usize) -> PyResult<String> {
        self.batch
            .env_model(index)
            .map(|m| m.to_toml())
            .ok_or_else(|| PyValueError::new_err(format!("index {index} out of range")))
    }

    /// Test hook: the next step of environment `index` fails numerically.
    fn _poison(&mut self, index: usize) -> PyResult<()> {
        self.batch.poison(index).map_err(to_py)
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
