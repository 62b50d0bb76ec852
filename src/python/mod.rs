//! The thin pyo3 shell: check arguments once, release the GIL, call the core,
//! convert back. No physics here.

/// The Python functions of the binding: each returns `PyResult` and runs under
/// [`guard`], so that a panic that escapes the core is an [`InternalError`],
/// never pyo3's `PanicException` (which `except Exception` does not catch).
macro_rules! py_functions {
    ($($(#[$attr:meta])* $vis:vis fn $name:ident $(<$($lt:lifetime),+>)? ($($args:tt)*) -> $ret:ty $body:block)*) => {
        $(
            #[pyo3::pyfunction]
            $(#[$attr])*
            $vis fn $name $(<$($lt),+>)? ($($args)*) -> $ret {
                $crate::python::guard(|| $body)
            }
        )*
    };
}

/// The Python methods of a class, each under [`guard`] like [`py_functions`].
macro_rules! py_methods {
    (impl $ty:ident {$($(#[$attr:meta])* $vis:vis fn $name:ident $(<$($lt:lifetime),+>)? ($($args:tt)*) -> $ret:ty $body:block)*}) => {
        #[pyo3::pymethods]
        impl $ty {
            $(
                $(#[$attr])*
                $vis fn $name $(<$($lt),+>)? ($($args)*) -> $ret {
                    $crate::python::guard(|| $body)
                }
            )*
        }
    };
}

mod batch;
mod gaits;
mod lock;
mod model;
mod rollouts;

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use crate::error::SnakeError;
use crate::model::fields::FieldValue;
use crate::model::params::{Model, SnakeModel as Spec};
use crate::sim::{Drive, RolloutOptions, Trajectory as CoreTrajectory};
use crate::{Serpentine as CoreSerpentine, Solver, SquareWaveValves as CoreSquareWave, ValveSchedule as CoreSchedule};

create_exception!(
    softsnake,
    SimulationError,
    PyRuntimeError,
    "The simulation failed numerically (a non-finite state or a step-size underflow)."
);

create_exception!(
    softsnake,
    InternalError,
    PyRuntimeError,
    "A bug in softsnake: the core panicked. The message says where; please report it."
);

/// Runs one entry of the binding; a panic is returned as an [`InternalError`].
pub(crate) fn guard<T>(f: impl FnOnce() -> PyResult<T>) -> PyResult<T> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_or_else(|payload| Err(panic_err(payload)))
}

/// The [`InternalError`] of a panic's payload.
pub(crate) fn panic_err(payload: Box<dyn std::any::Any + Send>) -> PyErr {
    let message = payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into());
    to_py(SnakeError::Internal(message))
}

pub(crate) fn to_py(e: SnakeError) -> PyErr {
    match e {
        SnakeError::Internal(_) => InternalError::new_err(e.to_string()),
        SnakeError::NonFinite { .. } | SnakeError::StepUnderflow { .. } => SimulationError::new_err(e.to_string()),
        SnakeError::WrongType { .. } | SnakeError::UnknownField { .. } => PyTypeError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// Runs `work` on a helper thread (the GIL released) while this thread looks for
/// signals every 20 ms: a signal (Ctrl-C) sets the stop flag that `work` hands to
/// the core, waits for it to stop (within about a thousand steps) and returns the
/// signal's Python exception, `KeyboardInterrupt` for Ctrl-C. A helper thread that
/// cannot start, or a panic in the core, is a RuntimeError.
pub(crate) fn interruptible<T: Send>(
    py: Python<'_>,
    work: impl FnOnce(Option<Arc<AtomicBool>>) -> T + Send,
) -> PyResult<T> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    py.detach(move || {
        let caller = std::thread::current();
        std::thread::scope(|s| {
            let worker = std::thread::Builder::new()
                .name("softsnake-call".into())
                .spawn_scoped(s, move || {
                    let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| work(Some(flag))));
                    caller.unpark();
                    out
                })
                .map_err(|e| PyRuntimeError::new_err(format!("could not start a thread for the call: {e}")))?;
            let mut signal = None;
            while !worker.is_finished() {
                std::thread::park_timeout(Duration::from_millis(20));
                if signal.is_none() && !worker.is_finished() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        stop.store(true, Ordering::Relaxed);
                        signal = Some(e);
                    }
                }
            }
            let out = worker.join().map_err(panic_err)?.map_err(panic_err)?;
            match signal {
                Some(e) => Err(e),
                None => Ok(out),
            }
        })
    })
}

/// The error of one item of a batch, its message prefixed with the item's name.
pub(crate) fn item_err(py: Python<'_>, item: &str, e: SnakeError) -> PyErr {
    match to_py(e) {
        err if err.is_instance_of::<SimulationError>(py) => {
            SimulationError::new_err(format!("{item}: {}", err.value(py)))
        }
        err => PyValueError::new_err(format!("{item}: {}", err.value(py))),
    }
}

pub(crate) fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// A real-number argument `key` (an int, a float or a numpy scalar; never a
/// bool or a string); None takes `default`.
pub(crate) fn real_or(key: &str, v: Option<&Bound<'_, PyAny>>, default: f64) -> PyResult<f64> {
    match v {
        Some(v) if !v.is_none() => get_f64(key, v),
        _ => Ok(default),
    }
}

/// A thread count argument: checked by the core, with its warning (a
/// `UserWarning`) when it is capped at the CPUs.
pub(crate) fn threads_arg(py: Python<'_>, v: Option<&Bound<'_, PyAny>>) -> PyResult<Option<usize>> {
    let n = count_arg("num_threads", v)?;
    crate::parallel::check_threads(n).map_err(to_py)?;
    if let Some(msg) = crate::parallel::capped_warning(n) {
        let category = py.get_type::<pyo3::exceptions::PyUserWarning>();
        PyErr::warn(py, &category, &std::ffi::CString::new(msg).unwrap_or_default(), 1)?;
    }
    Ok(n)
}

/// A string argument `key`; None takes `default`.
pub(crate) fn text_or(key: &str, v: Option<&Bound<'_, PyAny>>, default: &str) -> PyResult<String> {
    match v {
        Some(v) if !v.is_none() => v
            .extract()
            .map_err(|_| to_py(SnakeError::wrong_type(key, "a str", type_name(v)))),
        _ => Ok(default.to_string()),
    }
}

/// A count argument `key` (`num_envs`, `num_threads`, `samples`): an int,
/// refused by name when it is a bool, negative or not an int (its range is
/// the core's); None stays None.
pub(crate) fn count_arg(key: &str, v: Option<&Bound<'_, PyAny>>) -> PyResult<Option<usize>> {
    let Some(v) = v else { return Ok(None) };
    if v.is_none() {
        return Ok(None);
    }
    if v.is_instance_of::<pyo3::types::PyBool>()
        || !(v.is_instance_of::<pyo3::types::PyInt>() || v.hasattr("__index__")?)
    {
        return Err(to_py(SnakeError::wrong_type(key, "an int", type_name(v))));
    }
    match v.extract::<i128>() {
        Ok(n) if n >= 0 => Ok(Some(usize::try_from(n).unwrap_or(usize::MAX))),
        Ok(n) => Err(to_py(SnakeError::invalid(key, n, "a non-negative integer"))),
        Err(_) => Err(to_py(SnakeError::invalid(
            key,
            "an int beyond 128 bits",
            "a non-negative integer",
        ))),
    }
}

pub(crate) fn get_f64(key: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    if v.is_instance_of::<pyo3::types::PyBool>() || v.is_instance_of::<pyo3::types::PyString>() {
        return Err(to_py(SnakeError::wrong_type(key, "a number", type_name(v))));
    }
    v.extract::<f64>()
        .map_err(|_| to_py(SnakeError::wrong_type(key, "a number", type_name(v))))
}

pub(crate) fn get_list(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    if v.is_none() {
        return Ok(Vec::new());
    }
    if v.is_instance_of::<pyo3::types::PyString>()
        || v.is_instance_of::<PyDict>()
        || v.is_instance_of::<pyo3::types::PySet>()
        || v.is_instance_of::<pyo3::types::PyFrozenSet>()
    {
        // a str iterates its characters, a dict its keys, a set in no order
        return Err(PyTypeError::new_err(format!(
            "{key} must be a sequence of numbers, got {}",
            type_name(v)
        )));
    }
    // numpy arrays and any sequence of numbers
    let seq: Vec<Bound<'_, PyAny>> = v
        .try_iter()
        .map_err(|_| PyTypeError::new_err(format!("{key} must be a sequence of numbers, got {}", type_name(v))))?
        .collect::<PyResult<_>>()?;
    seq.iter()
        .enumerate()
        .map(|(i, x)| get_f64(&format!("{key}[{i}]"), x))
        .collect()
}

/// A Python value as a model field value (its checks are the core's).
pub(crate) fn field_value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<FieldValue> {
    Ok(if v.is_instance_of::<pyo3::types::PyBool>() {
        FieldValue::Bool(v.extract()?)
    } else if v.is_instance_of::<pyo3::types::PyInt>() {
        v.extract::<i64>().map_or(FieldValue::BigInt, FieldValue::Int)
    } else if v.is_instance_of::<pyo3::types::PyFloat>() {
        FieldValue::Float(v.extract()?)
    } else if v.is_instance_of::<pyo3::types::PyString>() {
        FieldValue::Str(v.extract()?)
    } else if let Ok(x) = v.extract::<f64>() {
        // numpy scalars and other real numbers
        FieldValue::Float(x)
    } else if v.try_iter().is_ok() {
        // a sequence of numbers; get_list refuses dicts and sets by name
        FieldValue::List(get_list(key, v)?)
    } else {
        FieldValue::Other(type_name(v))
    })
}

use gaits::{to_drive, Serpentine, SquareWaveValves, ValveSchedule};
use model::SnakeModel;
use rollouts::{body_outline, periodic_many, rollout, rollout_many, rollout_models, segment_curvatures, Trajectory};

pub(crate) fn arr<'py>(py: Python<'py>, v: Vec<f64>, shape: &[usize]) -> PyResult<Py<PyAny>> {
    let a = PyArray1::from_vec(py, v);
    Ok(match shape.len() {
        1 => a.into_any().unbind(),
        2 => a.reshape([shape[0], shape[1]])?.into_any().unbind(),
        _ => a.reshape([shape[0], shape[1], shape[2]])?.into_any().unbind(),
    })
}

pub(crate) fn float_rows(key: &str, v: &Bound<'_, PyAny>, cols: usize) -> PyResult<Vec<f64>> {
    let flat: Vec<f64> = if cols == 1 {
        get_list(key, v)?
    } else {
        let rows: Vec<Bound<'_, PyAny>> = v
            .try_iter()
            .map_err(|_| PyTypeError::new_err(format!("{key} must be an array of shape (n, {cols})")))?
            .collect::<PyResult<_>>()?;
        let mut out = Vec::with_capacity(rows.len() * cols);
        for (i, r) in rows.iter().enumerate() {
            let row = get_list(&format!("{key}[{i}]"), r)?;
            if row.len() != cols {
                return Err(PyValueError::new_err(format!(
                    "{key} must have shape (n, {cols}), row {i} has {}",
                    row.len()
                )));
            }
            out.extend(row);
        }
        out
    };
    Ok(flat)
}

py_functions! {
/// The names of the scene presets (the registered environments' scenes).
fn scene_presets() -> PyResult<Vec<&'static str>> {
    Ok(crate::env::presets::scene_preset_names())
}
}

py_functions! {
/// The TOML text of scene preset `name`.
fn scene_preset(name: &str) -> PyResult<&'static str> {
    Ok(crate::env::presets::scene_preset(name).map_err(to_py)?.toml)
}
}

py_functions! {
/// The card of scene preset `name`: the Markdown page documenting its
/// environment (actions, observations, rewards, start state, episode end,
/// arguments, version history).
fn env_card(name: &str) -> PyResult<&'static str> {
    Ok(crate::env::presets::scene_preset(name).map_err(to_py)?.card)
}
}

py_functions! {
/// Test hook: panics with `message` (in the core's own thread when
/// `on_thread`), as a bug would; the call raises `InternalError`.
#[pyo3(signature = (message, on_thread=false))]
fn _panic(py: Python<'_>, message: String, on_thread: bool) -> PyResult<()> {
    if on_thread {
        return interruptible(py, move |_| panic!("{message}"));
    }
    panic!("{message}")
}
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<SnakeModel>()?;
    m.add_class::<Serpentine>()?;
    m.add_class::<SquareWaveValves>()?;
    m.add_class::<Trajectory>()?;
    m.add_class::<ValveSchedule>()?;
    m.add_class::<crate::python::batch::BatchEnv>()?;
    m.add_function(wrap_pyfunction!(rollout, m)?)?;
    m.add_function(wrap_pyfunction!(rollout_many, m)?)?;
    m.add_function(wrap_pyfunction!(periodic_many, m)?)?;
    m.add_function(wrap_pyfunction!(body_outline, m)?)?;
    m.add_function(wrap_pyfunction!(rollout_models, m)?)?;
    m.add_function(wrap_pyfunction!(segment_curvatures, m)?)?;
    m.add_function(wrap_pyfunction!(scene_presets, m)?)?;
    m.add_function(wrap_pyfunction!(scene_preset, m)?)?;
    m.add_function(wrap_pyfunction!(env_card, m)?)?;
    m.add("SimulationError", m.py().get_type::<SimulationError>())?;
    m.add("InternalError", m.py().get_type::<InternalError>())?;
    m.add_function(wrap_pyfunction!(_panic, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
