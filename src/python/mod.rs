//! The thin pyo3 shell: check arguments once, release the GIL, call the core,
//! convert back. No physics here.

mod batch;
mod lock;

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use crate::error::SnakeError;
use crate::model::fields::FieldValue;
use crate::model::params::{Model, SnakeModel as Spec};
use crate::sim::{rollout as core_rollout, Drive, RolloutOptions, Trajectory as CoreTrajectory};
use crate::{Serpentine as CoreSerpentine, Solver, SquareWaveValves as CoreSquareWave, ValveSchedule as CoreSchedule};

create_exception!(
    softsnake,
    SimulationError,
    PyRuntimeError,
    "The simulation failed numerically (a non-finite state or a step-size underflow)."
);

pub(crate) fn to_py(e: SnakeError) -> PyErr {
    match e {
        SnakeError::NonFinite { .. } | SnakeError::StepUnderflow { .. } => SimulationError::new_err(e.to_string()),
        SnakeError::WrongType { .. } | SnakeError::UnknownField { .. } => PyTypeError::new_err(e.to_string()),
        _ => PyValueError::new_err(e.to_string()),
    }
}

/// The error of one item of a batch, its message prefixed with the item's name.
fn item_err(py: Python<'_>, item: &str, e: SnakeError) -> PyErr {
    match to_py(e) {
        err if err.is_instance_of::<SimulationError>(py) => {
            SimulationError::new_err(format!("{item}: {}", err.value(py)))
        }
        err => PyValueError::new_err(format!("{item}: {}", err.value(py))),
    }
}

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// A real-number argument: an int or a float (or a numpy scalar), never a bool
/// or a string (pyo3 prefixes the error with the argument's name).
#[derive(Clone, Copy, Debug)]
struct Real(f64);

impl<'a, 'py> FromPyObject<'a, 'py> for Real {
    type Error = PyErr;
    fn extract(obj: pyo3::Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let v = obj.to_owned();
        if v.is_instance_of::<pyo3::types::PyBool>() {
            return Err(PyTypeError::new_err("must be a number, got bool"));
        }
        v.extract::<f64>()
            .map(Real)
            .map_err(|_| PyTypeError::new_err(format!("must be a number, got {}", type_name(&v))))
    }
}

/// A count argument (threads, samples): a non-negative int, never a bool; a
/// negative one is a ValueError naming the argument (its range is the core's).
#[derive(Clone, Copy, Debug)]
struct Count(usize);

impl<'a, 'py> FromPyObject<'a, 'py> for Count {
    type Error = PyErr;
    fn extract(obj: pyo3::Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let v = obj.to_owned();
        if v.is_instance_of::<pyo3::types::PyBool>() || !v.is_instance_of::<pyo3::types::PyInt>() {
            return Err(PyTypeError::new_err(format!("must be an int, got {}", type_name(&v))));
        }
        match v.extract::<i128>() {
            Ok(n) if n >= 0 => Ok(Count(usize::try_from(n).unwrap_or(usize::MAX))),
            Ok(n) => Err(PyValueError::new_err(format!("must be an int >= 0, got {n}"))),
            Err(_) => Err(PyValueError::new_err("must be an int, got one beyond 128 bits")),
        }
    }
}

fn get_f64(key: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    if v.is_instance_of::<pyo3::types::PyBool>() {
        return Err(PyTypeError::new_err(format!("{key} must be a number, got bool")));
    }
    v.extract::<f64>()
        .map_err(|_| PyTypeError::new_err(format!("{key} must be a number, got {}", type_name(v))))
}

fn get_list(key: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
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
fn field_value(key: &str, v: &Bound<'_, PyAny>) -> PyResult<FieldValue> {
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

/// The parameters of one snake (immutable; `replace` returns a changed copy).
///
/// Keyword arguments (SI units, pressures in psi): n_links (2-64), l1 (half link
/// length, m; 0 = simplified model), l2 (segment arc length, m), mass (per link,
/// kg), inertia (per link, kg m^2; default m (2 l1 + l2)^2 / 12), gravity (m/s^2),
/// mu_t, mu_n (friction factors), friction ("tanh" or "coulomb"), friction_eps
/// (m/s), tau1, tau2 (actuator time constants, s), kappa_max (1/m), p_sat, p_max
/// (psi), segment_gain, segment_offset (1/m), segment_tau1_scale,
/// segment_tau2_scale, segment_asymmetry (per-segment lists of N-1 values),
/// link_friction_scale (N values), tail_drag (tubing drag at the tail, N).
/// Unset fields take the `paper_simulation()` values.
#[pyclass(module = "softsnake._core", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct SnakeModel {
    spec: Spec,
    model: Model,
}

impl SnakeModel {
    fn from_spec(spec: Spec) -> PyResult<Self> {
        let model = Model::new(spec.clone()).map_err(to_py)?;
        Ok(SnakeModel { spec, model })
    }

    fn with_kwargs(spec: Spec, kwargs: Option<&Bound<'_, PyDict>>, rod_inertia: bool) -> PyResult<Self> {
        let mut fields = Vec::new();
        if let Some(kw) = kwargs {
            for (k, v) in kw.iter() {
                let key: String = k.extract()?;
                fields.push((key.clone(), field_value(&key, &v)?));
            }
        }
        Self::from_spec(Spec::with_fields(spec, fields, rod_inertia).map_err(to_py)?)
    }
}

#[pymethods]
impl SnakeModel {
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn new(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Self::with_kwargs(Spec::paper_simulation(), kwargs, true)
    }

    /// The paper's simulation parameters (Figs. 6-7).
    #[staticmethod]
    fn paper_simulation() -> PyResult<Self> {
        Self::from_spec(Spec::paper_simulation())
    }

    /// The prototype of Table 2 (a 0.24 m body).
    #[staticmethod]
    fn paper_robot() -> PyResult<Self> {
        Self::from_spec(Spec::paper_robot())
    }

    /// A copy with the given fields changed.
    #[pyo3(signature = (**kwargs))]
    fn replace(&self, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Self::with_kwargs(self.spec.clone(), kwargs, false)
    }

    /// Parses a TOML document.
    #[staticmethod]
    fn from_toml(s: &str) -> PyResult<Self> {
        Self::from_spec(Spec::from_toml(s).map_err(to_py)?)
    }

    /// The model as TOML.
    fn to_toml(&self) -> String {
        self.spec.to_toml()
    }

    /// Parses a JSON document.
    #[staticmethod]
    fn from_json(s: &str) -> PyResult<Self> {
        Self::from_spec(Spec::from_json(s).map_err(to_py)?)
    }

    /// The model as JSON.
    fn to_json(&self) -> String {
        self.spec.to_json()
    }

    /// The fields as a dict of keyword arguments (`SnakeModel(**m.to_dict())`
    /// rebuilds the model).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (name, v) in self.spec.to_fields() {
            match v {
                FieldValue::Int(i) => d.set_item(name, i)?,
                FieldValue::Float(x) => d.set_item(name, x)?,
                FieldValue::Str(s) => d.set_item(name, s)?,
                FieldValue::List(l) => d.set_item(name, l)?,
                FieldValue::Bool(b) => d.set_item(name, b)?,
                FieldValue::BigInt | FieldValue::Other(_) => {
                    return Err(PyRuntimeError::new_err(format!("field {name} has no Python value")))
                }
            }
        }
        Ok(d)
    }

    #[getter]
    fn n_links(&self) -> usize {
        self.spec.n_links
    }
    #[getter]
    fn l1(&self) -> f64 {
        self.spec.l1
    }
    #[getter]
    fn l2(&self) -> f64 {
        self.spec.l2
    }
    #[getter]
    fn mass(&self) -> f64 {
        self.spec.mass
    }
    #[getter]
    fn inertia(&self) -> f64 {
        self.spec.inertia
    }
    #[getter]
    fn gravity(&self) -> f64 {
        self.spec.gravity
    }
    #[getter]
    fn mu_t(&self) -> f64 {
        self.spec.mu_t
    }
    #[getter]
    fn mu_n(&self) -> f64 {
        self.spec.mu_n
    }
    #[getter]
    fn friction(&self) -> &'static str {
        self.spec.friction.name()
    }
    #[getter]
    fn friction_eps(&self) -> f64 {
        self.spec.friction_eps
    }
    /// Body length 2 l1 N + l2 (N - 1), m.
    #[getter]
    fn body_length(&self) -> f64 {
        self.spec.body_length()
    }

    fn __repr__(&self) -> String {
        let s = &self.spec;
        format!(
            "SnakeModel(n_links={}, l1={}, l2={}, mass={}, inertia={:e}, mu_t={}, mu_n={}, friction='{}', friction_eps={})",
            s.n_links,
            s.l1,
            s.l2,
            s.mass,
            s.inertia,
            s.mu_t,
            s.mu_n,
            s.friction.name(),
            s.friction_eps
        )
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let ctor = py.get_type::<SnakeModel>().getattr("from_json")?;
        let args = PyTuple::new(py, [slf.get().spec.to_json()])?;
        Ok((ctor, args))
    }
}

/// A bias/phase/scale argument: None, one number for every segment, or a list.
#[derive(Clone, Debug, PartialEq)]
enum PerSegment {
    None,
    Scalar(f64),
    List(Vec<f64>),
}

impl PerSegment {
    fn parse(key: &str, v: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        match v {
            None => Ok(PerSegment::None),
            Some(v) if v.is_none() => Ok(PerSegment::None),
            Some(v) if v.is_instance_of::<pyo3::types::PyFloat>() || v.is_instance_of::<pyo3::types::PyInt>() => {
                Ok(PerSegment::Scalar(get_f64(key, v)?))
            }
            Some(v) => Ok(PerSegment::List(get_list(key, v)?)),
        }
    }
    fn expand(&self, n_seg: usize) -> Vec<f64> {
        match self {
            PerSegment::None => Vec::new(),
            PerSegment::Scalar(x) => vec![*x; n_seg],
            PerSegment::List(v) => v.clone(),
        }
    }
    fn to_object<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(match self {
            PerSegment::None => py.None().into_bound(py),
            PerSegment::Scalar(x) => x.into_pyobject(py)?.into_any(),
            PerSegment::List(v) => v.clone().into_pyobject(py)?.into_any(),
        })
    }
}

/// The prescribed-curvature serpentine gait (paper Eq. 21):
/// kappa_j(t) = bias_j + amplitude * amplitude_scale_j * sin(omega t - j delta + phase_j),
/// j = 0 .. N-2 from the head; amplitude in 1/m, omega in rad/s, delta (default
/// 2 pi / N) and phase in rad. bias, amplitude_scale and phase take one number or
/// a list of N-1.
#[pyclass(module = "softsnake._core", frozen)]
#[derive(Clone)]
pub struct Serpentine {
    amplitude: f64,
    omega: f64,
    delta: Option<f64>,
    bias: PerSegment,
    amplitude_scale: PerSegment,
    phase: PerSegment,
}

#[pymethods]
impl Serpentine {
    #[new]
    #[pyo3(signature = (amplitude=21.0, omega=2.0*std::f64::consts::PI/3.0, *, delta=None, bias=None, amplitude_scale=None, phase=None))]
    fn new(
        amplitude: f64,
        omega: f64,
        delta: Option<f64>,
        bias: Option<&Bound<'_, PyAny>>,
        amplitude_scale: Option<&Bound<'_, PyAny>>,
        phase: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        for (k, v) in [
            ("amplitude", amplitude),
            ("omega", omega),
            ("delta", delta.unwrap_or(0.0)),
        ] {
            if !v.is_finite() {
                return Err(PyValueError::new_err(format!(
                    "invalid value for `{k}`: {v} (allowed: a finite number)"
                )));
            }
        }
        Ok(Serpentine {
            amplitude,
            omega,
            delta,
            bias: PerSegment::parse("bias", bias)?,
            amplitude_scale: PerSegment::parse("amplitude_scale", amplitude_scale)?,
            phase: PerSegment::parse("phase", phase)?,
        })
    }
    #[getter]
    fn amplitude(&self) -> f64 {
        self.amplitude
    }
    #[getter]
    fn omega(&self) -> f64 {
        self.omega
    }
    #[getter]
    fn delta(&self) -> Option<f64> {
        self.delta
    }
    #[getter]
    fn bias<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.bias.to_object(py)
    }
    #[getter]
    fn amplitude_scale<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.amplitude_scale.to_object(py)
    }
    #[getter]
    fn phase<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.phase.to_object(py)
    }
    fn __repr__(&self) -> String {
        format!(
            "Serpentine(amplitude={}, omega={}, delta={:?})",
            self.amplitude, self.omega, self.delta
        )
    }
}

impl Serpentine {
    fn to_core(&self, n_seg: usize) -> CoreSerpentine {
        CoreSerpentine {
            amplitude: self.amplitude,
            omega: self.omega,
            delta: self.delta,
            bias: self.bias.expand(n_seg),
            amplitude_scale: self.amplitude_scale.expand(n_seg),
            phase: self.phase.expand(n_seg),
        }
    }
}

/// The square-wave valve gait (the gait of the paper's Fig. 17 sweep, and the one
/// the gait action mode and the baselines modulate): segment j runs at the phase
/// s_j = frequency t + (phase_j - j delta) / (2 pi) cycles; its right valve is open
/// while s_j is within duty_j (1 + bias_j) / 4 of 1/4 and its left valve while it is
/// within duty_j (1 - bias_j) / 4 of 3/4. With no bias and full duty: right open
/// while sin(2 pi s_j) > 0, left while it is < 0. Frequency in Hz, supply pressure
/// in psi, delta (default 2 pi / N) and phase in rad; phase, bias (in [-1, 1]) and
/// duty (in [0, 1]) take one number or a list of N-1.
#[pyclass(module = "softsnake._core", frozen)]
#[derive(Clone)]
pub struct SquareWaveValves {
    frequency: f64,
    pressure: f64,
    delta: Option<f64>,
    phase: PerSegment,
    bias: PerSegment,
    duty: PerSegment,
}

#[pymethods]
impl SquareWaveValves {
    #[new]
    #[pyo3(signature = (frequency=1.0/3.0, pressure=3.75, *, delta=None, phase=None, bias=None, duty=None))]
    fn new(
        frequency: f64,
        pressure: f64,
        delta: Option<f64>,
        phase: Option<&Bound<'_, PyAny>>,
        bias: Option<&Bound<'_, PyAny>>,
        duty: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let g = SquareWaveValves {
            frequency,
            pressure,
            delta,
            phase: PerSegment::parse("phase", phase)?,
            bias: PerSegment::parse("bias", bias)?,
            duty: PerSegment::parse("duty", duty)?,
        };
        g.to_core(1).check().map_err(to_py)?;
        Ok(g)
    }
    /// Valve states (2 (N-1) values, 0 closed or 1 open; chamber 2 j is segment j's
    /// left one) of a snake of `n_links` links at time `t` (s).
    fn valves_at<'py>(&self, py: Python<'py>, t: f64, n_links: usize) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let v = self
            .to_core(n_links.saturating_sub(1))
            .valves_for(n_links, t)
            .map_err(to_py)?;
        Ok(PyArray1::from_vec(py, v))
    }
    #[getter]
    fn frequency(&self) -> f64 {
        self.frequency
    }
    #[getter]
    fn pressure(&self) -> f64 {
        self.pressure
    }
    #[getter]
    fn delta(&self) -> Option<f64> {
        self.delta
    }
    #[getter]
    fn phase<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.phase.to_object(py)
    }
    #[getter]
    fn bias<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.bias.to_object(py)
    }
    #[getter]
    fn duty<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.duty.to_object(py)
    }
    fn __repr__(&self) -> String {
        format!(
            "SquareWaveValves(frequency={}, pressure={})",
            self.frequency, self.pressure
        )
    }
}

impl SquareWaveValves {
    fn to_core(&self, n_seg: usize) -> CoreSquareWave {
        CoreSquareWave {
            frequency: self.frequency,
            pressure: self.pressure,
            delta: self.delta,
            phase: self.phase.expand(n_seg),
            bias: self.bias.expand(n_seg),
            duty: self.duty.expand(n_seg),
        }
    }
}

/// A known valve schedule, replayed open loop: row k holds the valve states
/// `valves[k]` (2 (N-1) values in [0, 1]; chamber 2 j is segment j's left, 2 j + 1
/// its right chamber) at supply pressure `pressure[k]` (psi; one number for every
/// row, or one per row) from `times[k]` (s, strictly increasing, >= 0) until the
/// next row's time (the last row until the end). Every valve is closed before
/// `times[0]`. Checked against the model when a rollout starts.
#[pyclass(module = "softsnake._core", frozen)]
#[derive(Clone)]
pub struct ValveSchedule {
    core: CoreSchedule,
    n_valves: usize,
}

#[pymethods]
impl ValveSchedule {
    #[new]
    #[pyo3(signature = (times, valves, pressure=None))]
    fn new(times: &Bound<'_, PyAny>, valves: &Bound<'_, PyAny>, pressure: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let times = get_list("times", times)?;
        let rows: Vec<Bound<'_, PyAny>> = valves
            .try_iter()
            .map_err(|_| PyTypeError::new_err("valves must be an array of shape (len(times), 2 (n_links - 1))"))?
            .collect::<PyResult<_>>()?;
        if rows.len() != times.len() {
            return Err(PyValueError::new_err(format!(
                "invalid value for `valves`: {} rows (allowed: one row per time, {} rows)",
                rows.len(),
                times.len()
            )));
        }
        let n_valves = match rows.first() {
            Some(r) => get_list("valves[0]", r)?.len(),
            None => 0,
        };
        let flat = float_rows("valves", valves, n_valves.max(1))?;
        let pressure = match PerSegment::parse("pressure", pressure)? {
            PerSegment::Scalar(p) => vec![p; times.len()],
            PerSegment::List(v) => v,
            PerSegment::None => vec![3.75; times.len()],
        };
        Ok(ValveSchedule {
            core: CoreSchedule {
                times,
                valves: flat,
                pressure,
            },
            n_valves,
        })
    }
    /// Switching times, s (K,).
    #[getter]
    fn times<'py>(&self, py: Python<'py>) -> PyResult<Py<PyAny>> {
        arr(py, self.core.times.clone(), &[self.core.times.len()])
    }
    /// Valve states (K, 2 (N-1)).
    #[getter]
    fn valves<'py>(&self, py: Python<'py>) -> PyResult<Py<PyAny>> {
        arr(py, self.core.valves.clone(), &[self.core.times.len(), self.n_valves])
    }
    /// Supply pressure of each row, psi (K,).
    #[getter]
    fn pressure<'py>(&self, py: Python<'py>) -> PyResult<Py<PyAny>> {
        arr(py, self.core.pressure.clone(), &[self.core.times.len()])
    }
    fn __len__(&self) -> usize {
        self.core.times.len()
    }
    fn __repr__(&self) -> String {
        format!(
            "ValveSchedule({} rows, {} valves, t = {} .. {} s)",
            self.core.times.len(),
            self.n_valves,
            self.core.times.first().copied().unwrap_or(0.0),
            self.core.times.last().copied().unwrap_or(0.0)
        )
    }
}

/// A recorded rollout: numpy arrays of T records.
#[pyclass(module = "softsnake._core", frozen)]
pub struct Trajectory {
    /// Record times, s, shape (T,).
    #[pyo3(get)]
    t: Py<PyAny>,
    /// CoM, m, shape (T, 2).
    #[pyo3(get)]
    com: Py<PyAny>,
    /// CoM velocity, m/s, shape (T, 2).
    #[pyo3(get)]
    com_vel: Py<PyAny>,
    /// Heading (mean link angle, unwrapped), rad, shape (T,).
    #[pyo3(get)]
    heading: Py<PyAny>,
    /// Heading rate, rad/s, shape (T,).
    #[pyo3(get)]
    heading_rate: Py<PyAny>,
    /// Link angles, rad, shape (T, N).
    #[pyo3(get)]
    theta: Py<PyAny>,
    /// Segment curvatures, 1/m, shape (T, N-1).
    #[pyo3(get)]
    kappa: Py<PyAny>,
    /// Link centres, m, shape (T, N, 2).
    #[pyo3(get)]
    links: Py<PyAny>,
    /// Kinetic energy of the body, J, shape (T,).
    #[pyo3(get)]
    kinetic_energy: Py<PyAny>,
    /// Angular momentum about the CoM, kg m^2/s, shape (T,).
    #[pyo3(get)]
    angular_momentum: Py<PyAny>,
    /// Steps taken by the solver.
    #[pyo3(get)]
    steps: u64,
    /// Right-hand-side evaluations (explicit solvers).
    #[pyo3(get)]
    rhs_evals: u64,
}

#[pymethods]
impl Trajectory {
    fn __len__(&self, py: Python<'_>) -> PyResult<usize> {
        self.t.bind(py).len()
    }
    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        Ok(format!(
            "Trajectory(T={}, steps={})",
            self.t.bind(py).len()?,
            self.steps
        ))
    }
}

fn arr<'py>(py: Python<'py>, v: Vec<f64>, shape: &[usize]) -> PyResult<Py<PyAny>> {
    let a = PyArray1::from_vec(py, v);
    Ok(match shape.len() {
        1 => a.into_any().unbind(),
        2 => a.reshape([shape[0], shape[1]])?.into_any().unbind(),
        _ => a.reshape([shape[0], shape[1], shape[2]])?.into_any().unbind(),
    })
}

fn traj_to_py(py: Python<'_>, tr: CoreTrajectory) -> PyResult<Trajectory> {
    let n = tr.n_links;
    let t_len = tr.t.len();
    let flat2 = |v: Vec<[f64; 2]>| v.into_iter().flatten().collect::<Vec<f64>>();
    Ok(Trajectory {
        t: arr(py, tr.t, &[t_len])?,
        com: arr(py, flat2(tr.com), &[t_len, 2])?,
        com_vel: arr(py, flat2(tr.com_vel), &[t_len, 2])?,
        heading: arr(py, tr.heading, &[t_len])?,
        heading_rate: arr(py, tr.heading_rate, &[t_len])?,
        theta: arr(py, tr.theta, &[t_len, n])?,
        kappa: arr(py, tr.kappa, &[t_len, n - 1])?,
        links: arr(py, flat2(tr.links), &[t_len, n, 2])?,
        kinetic_energy: arr(py, tr.kinetic_energy, &[t_len])?,
        angular_momentum: arr(py, tr.angular_momentum, &[t_len])?,
        steps: tr.steps,
        rhs_evals: tr.rhs_evals,
    })
}

fn to_drive(model: &SnakeModel, name: &str, gait: &Bound<'_, PyAny>) -> PyResult<Drive> {
    let n_seg = model.spec.n_links - 1;
    if let Ok(g) = gait.extract::<PyRef<'_, Serpentine>>() {
        Ok(Drive::Curvature(g.to_core(n_seg)))
    } else if let Ok(g) = gait.extract::<PyRef<'_, SquareWaveValves>>() {
        Ok(Drive::SquareWave(g.to_core(n_seg)))
    } else if let Ok(g) = gait.extract::<PyRef<'_, ValveSchedule>>() {
        Ok(Drive::Schedule(g.core.clone()))
    } else {
        Err(PyTypeError::new_err(format!(
            "{name} must be a Serpentine, a SquareWaveValves or a ValveSchedule, got {}",
            type_name(gait)
        )))
    }
}

/// Many rollouts of one model, one per gait, in parallel (a thread pool of
/// `num_threads`, None: all cores; GIL released). Same arguments as `rollout`;
/// returns a list of `Trajectory`, bit-identical to one-at-a-time rollouts.
/// A rollout that fails numerically raises `SimulationError` naming its index.
#[pyfunction]
#[pyo3(signature = (model, gaits, duration, dt=Real(1e-3), solver="implicit", record_dt=None, rtol=Real(1e-6), atol=Real(1e-9), num_threads=None), text_signature = "(model, gaits, duration, dt=1e-3, solver='implicit', record_dt=None, rtol=1e-6, atol=1e-9, num_threads=None)")]
#[allow(clippy::too_many_arguments)]
fn rollout_many(
    py: Python<'_>,
    model: &Bound<'_, PyAny>,
    gaits: &Bound<'_, PyAny>,
    duration: Real,
    dt: Real,
    solver: &str,
    record_dt: Option<Real>,
    rtol: Real,
    atol: Real,
    num_threads: Option<Count>,
) -> PyResult<Vec<Trajectory>> {
    let (core_model, drives) = model_and_drives(model, gaits)?;
    let opts = options(duration, dt, solver, record_dt, rtol, atol)?;
    let results = py
        .detach(move || crate::sim::rollout_many(&core_model, drives, &opts, num_threads.map(|c| c.0)))
        .map_err(to_py)?;
    results
        .into_iter()
        .enumerate()
        .map(|(i, r)| match r {
            Ok(tr) => traj_to_py(py, tr),
            Err(e) => Err(item_err(py, &format!("gaits[{i}]"), e)),
        })
        .collect()
}

/// The core model and one drive per gait of a batch call (`model`, `gaits`).
fn model_and_drives(model: &Bound<'_, PyAny>, gaits: &Bound<'_, PyAny>) -> PyResult<(Model, Vec<Drive>)> {
    let model: PyRef<'_, SnakeModel> = model
        .extract()
        .map_err(|_| PyTypeError::new_err(format!("model must be a SnakeModel, got {}", type_name(model))))?;
    let items: Vec<Bound<'_, PyAny>> = gaits
        .try_iter()
        .map_err(|_| PyTypeError::new_err("gaits must be a sequence of Serpentine or SquareWaveValves"))?
        .collect::<PyResult<_>>()?;
    let drives = items
        .iter()
        .enumerate()
        .map(|(i, g)| to_drive(&model, &format!("gaits[{i}]"), g))
        .collect::<PyResult<Vec<_>>>()?;
    Ok((model.model.clone(), drives))
}

/// The periodic steady state of many periodic gaits of one model, in parallel
/// (a thread pool of `num_threads`, None: all cores; GIL released): each gait is
/// simulated from rest period by period until its state in the body frame (CoM
/// velocity, heading rate, chamber pressures, curvatures) repeats to the relative
/// tolerance `tol`, at most `max_duration` seconds. Returns a dict of numpy arrays
/// (one row per gait): `speed` (m/s, CoM displacement over the last period / T),
/// `period` (s), `displacement` and `displacement_body` (m, B x 2, world frame and
/// the body frame at the period's start), `rotation` (rad per period),
/// `duration` (s simulated), `converged` (bool), `residual` (the last period's
/// relative state change), `steps`. Bit-identical to one gait at a time.
#[pyfunction]
#[pyo3(signature = (model, gaits, dt=Real(5e-3), solver="implicit", tol=Real(1e-7), max_duration=Real(60.0), rtol=Real(1e-6), atol=Real(1e-9), num_threads=None), text_signature = "(model, gaits, dt=5e-3, solver='implicit', tol=1e-7, max_duration=60.0, rtol=1e-6, atol=1e-9, num_threads=None)")]
#[allow(clippy::too_many_arguments)]
fn periodic_many<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    gaits: &Bound<'py, PyAny>,
    dt: Real,
    solver: &str,
    tol: Real,
    max_duration: Real,
    rtol: Real,
    atol: Real,
    num_threads: Option<Count>,
) -> PyResult<Bound<'py, PyDict>> {
    let (core_model, drives) = model_and_drives(model, gaits)?;
    let opts = crate::sim::periodic::PeriodicOptions {
        dt: dt.0,
        solver: Solver::parse(solver, rtol.0, atol.0).map_err(to_py)?,
        tol: tol.0,
        max_duration: max_duration.0,
    };
    let num_threads = num_threads.map(|c| c.0);
    let results = py
        .detach(move || crate::sim::periodic::periodic_many(&core_model, drives, &opts, num_threads))
        .map_err(to_py)?;
    let b = results.len();
    let mut rows = Vec::with_capacity(b);
    for (i, r) in results.into_iter().enumerate() {
        rows.push(r.map_err(|e| item_err(py, &format!("gaits[{i}]"), e))?);
    }
    let col = |f: &dyn Fn(&crate::sim::periodic::PeriodicGait) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    let d = PyDict::new(py);
    d.set_item("speed", arr(py, col(&|g| g.speed), &[b])?)?;
    d.set_item("period", arr(py, col(&|g| g.period), &[b])?)?;
    let flat =
        |f: &dyn Fn(&crate::sim::periodic::PeriodicGait) -> [f64; 2]| rows.iter().flat_map(f).collect::<Vec<f64>>();
    d.set_item("displacement", arr(py, flat(&|g| g.displacement), &[b, 2])?)?;
    d.set_item("displacement_body", arr(py, flat(&|g| g.displacement_body), &[b, 2])?)?;
    d.set_item("rotation", arr(py, col(&|g| g.rotation), &[b])?)?;
    d.set_item("duration", arr(py, col(&|g| g.duration), &[b])?)?;
    d.set_item(
        "converged",
        PyArray1::from_vec(py, rows.iter().map(|g| g.converged).collect::<Vec<bool>>()),
    )?;
    d.set_item("residual", arr(py, col(&|g| g.residual), &[b])?)?;
    d.set_item(
        "steps",
        PyArray1::from_vec(py, rows.iter().map(|g| g.steps).collect::<Vec<u64>>()),
    )?;
    Ok(d)
}

/// Simulates one snake from rest (the gait's shape at t = 0, CoM at the origin,
/// heading 0, zero CoM velocity and heading rate) and records it every
/// `record_dt` seconds.
///
/// gait: a `Serpentine` (prescribed curvatures) or `SquareWaveValves` (valves
/// through the actuator dynamics). solver: "euler", "rk4", "dopri5" (adaptive;
/// `dt` is its largest step, with `rtol`, `atol`) or "implicit" (stable at any
/// step, the default; required by friction="coulomb"). The GIL is released
/// while it runs.
#[pyfunction]
#[pyo3(signature = (model, gait, duration, dt=Real(1e-3), solver="implicit", record_dt=None, rtol=Real(1e-6), atol=Real(1e-9)), text_signature = "(model, gait, duration, dt=1e-3, solver='implicit', record_dt=None, rtol=1e-6, atol=1e-9)")]
#[allow(clippy::too_many_arguments)]
fn rollout(
    py: Python<'_>,
    model: &Bound<'_, PyAny>,
    gait: &Bound<'_, PyAny>,
    duration: Real,
    dt: Real,
    solver: &str,
    record_dt: Option<Real>,
    rtol: Real,
    atol: Real,
) -> PyResult<Trajectory> {
    let model: PyRef<'_, SnakeModel> = model
        .extract()
        .map_err(|_| PyTypeError::new_err(format!("model must be a SnakeModel, got {}", type_name(model))))?;
    let drive = to_drive(&model, "gait", gait)?;
    let opts = options(duration, dt, solver, record_dt, rtol, atol)?;
    crate::sim::validate_options(&opts).map_err(to_py)?;
    let core_model = model.model.clone();
    let tr = py
        .detach(move || core_rollout(&core_model, drive, &opts))
        .map_err(to_py)?;
    traj_to_py(py, tr)
}

fn float_rows(key: &str, v: &Bound<'_, PyAny>, cols: usize) -> PyResult<Vec<f64>> {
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

/// The body of one record as a polyline from head to tail, for drawing: rigid
/// links as straight pieces and each soft segment as its constant-curvature arc
/// (the paper's Algorithm 2, in a form without the 1/kappa singularity).
/// `theta` (N,), `links` (N, 2), `kappa` (N-1,) as in a `Trajectory` record;
/// returns an array of shape (M, 2).
#[pyfunction]
#[pyo3(signature = (model, theta, links, kappa, samples=Count(12)), text_signature = "(model, theta, links, kappa, samples=12)")]
fn body_outline<'py>(
    py: Python<'py>,
    model: PyRef<'_, SnakeModel>,
    theta: &Bound<'_, PyAny>,
    links: &Bound<'_, PyAny>,
    kappa: &Bound<'_, PyAny>,
    samples: Count,
) -> PyResult<Py<PyAny>> {
    let samples = samples.0;
    let n = model.spec.n_links;
    let theta = float_rows("theta", theta, 1)?;
    let links = float_rows("links", links, 2)?;
    let kappa = float_rows("kappa", kappa, 1)?;
    if theta.len() != n || links.len() != 2 * n || kappa.len() != n - 1 {
        return Err(PyValueError::new_err(format!(
            "expected theta (N,), links (N, 2), kappa (N-1,) with N = {n}; got {} angles, {} centres, {} curvatures",
            theta.len(),
            links.len() / 2,
            kappa.len()
        )));
    }
    if samples < 2 {
        return Err(PyValueError::new_err(format!(
            "invalid value for `samples`: {samples} (allowed: >= 2)"
        )));
    }
    let centres: Vec<[f64; 2]> = links.chunks(2).map(|c| [c[0], c[1]]).collect();
    let mut out = Vec::new();
    crate::model::geometry::body_outline(model.spec.l1, &theta, &centres, &kappa, samples, &mut out);
    let m = out.len();
    arr(py, out.into_iter().flatten().collect(), &[m, 2])
}

fn options(
    duration: Real,
    dt: Real,
    solver: &str,
    record_dt: Option<Real>,
    rtol: Real,
    atol: Real,
) -> PyResult<RolloutOptions> {
    let (duration, dt, record_dt) = (duration.0, dt.0, record_dt.map(|r| r.0));
    let solver = Solver::parse(solver, rtol.0, atol.0).map_err(to_py)?;
    Ok(RolloutOptions {
        duration,
        dt,
        solver,
        record_dt: record_dt.unwrap_or(dt.max(1e-2)),
    })
}

/// Many rollouts of one gait with different models (the candidates of a
/// parameter fit), in parallel (a thread pool of `num_threads`, None: all cores;
/// GIL released). All models must have the same number of links. Same
/// arguments as `rollout`; returns a list of `Trajectory`, bit-identical to
/// one-at-a-time rollouts. With `errors="raise"` a rollout that fails raises
/// `SimulationError` naming its index; with `errors="none"` its place in the list
/// holds None (a fit scores such a candidate as the worst).
#[pyfunction]
#[pyo3(signature = (models, gait, duration, dt=Real(1e-3), solver="implicit", record_dt=None, rtol=Real(1e-6), atol=Real(1e-9), num_threads=None, errors="raise"), text_signature = "(models, gait, duration, dt=1e-3, solver='implicit', record_dt=None, rtol=1e-6, atol=1e-9, num_threads=None, errors='raise')")]
#[allow(clippy::too_many_arguments)]
fn rollout_models(
    py: Python<'_>,
    models: &Bound<'_, PyAny>,
    gait: &Bound<'_, PyAny>,
    duration: Real,
    dt: Real,
    solver: &str,
    record_dt: Option<Real>,
    rtol: Real,
    atol: Real,
    num_threads: Option<Count>,
    errors: &str,
) -> PyResult<Vec<Option<Trajectory>>> {
    let keep_going = match errors {
        "raise" => false,
        "none" => true,
        other => {
            return Err(PyValueError::new_err(format!(
                "invalid value for `errors`: {other:?} (allowed: \"raise\" or \"none\")"
            )))
        }
    };
    let items: Vec<Bound<'_, PyAny>> = models
        .try_iter()
        .map_err(|_| PyTypeError::new_err("models must be a sequence of SnakeModel"))?
        .collect::<PyResult<_>>()?;
    let mut core_models = Vec::with_capacity(items.len());
    for (i, m) in items.iter().enumerate() {
        let m: PyRef<'_, SnakeModel> = m
            .extract()
            .map_err(|_| PyTypeError::new_err(format!("models[{i}] must be a SnakeModel, got {}", type_name(m))))?;
        core_models.push(m.model.clone());
    }
    let Some(first) = items.first() else {
        return Ok(Vec::new());
    };
    let first: PyRef<'_, SnakeModel> = first.extract()?;
    for (i, m) in core_models.iter().enumerate() {
        if m.n_links() != first.spec.n_links {
            return Err(PyValueError::new_err(format!(
                "invalid value for `models[{i}].n_links`: {} (allowed: the n_links of models[0], {})",
                m.n_links(),
                first.spec.n_links
            )));
        }
    }
    let drive = to_drive(&first, "gait", gait)?;
    drop(first);
    let opts = options(duration, dt, solver, record_dt, rtol, atol)?;
    let results = py
        .detach(move || crate::sim::rollout_models(&core_models, &drive, &opts, num_threads.map(|c| c.0)))
        .map_err(to_py)?;
    results
        .into_iter()
        .enumerate()
        .map(|(i, r)| match r {
            Ok(tr) => traj_to_py(py, tr).map(Some),
            Err(SnakeError::NonFinite { .. } | SnakeError::StepUnderflow { .. }) if keep_going => Ok(None),
            Err(e) => Err(item_err(py, &format!("models[{i}]"), e)),
        })
        .collect()
}

/// The paper's Algorithm 1 on every frame of a recording: the curvature (1/m)
/// of each soft segment from the two markers on the rigid link at either end.
/// `markers` has shape (T, 2 N, 2) (or (2 N, 2) for one frame): per frame the
/// markers of link 1 (the head) to link N, each link's head-side marker first,
/// in metres. `l` is the segment length (m). Returns (T, N - 1) (or (N - 1,)):
/// segment j's curvature `wrap(theta_j - theta_{j+1}) / l`, positive when the
/// head-side link is turned counter-clockwise. Non-finite markers raise
/// ValueError naming the frame.
#[pyfunction]
fn segment_curvatures<'py>(py: Python<'py>, markers: PyReadonlyArrayDyn<'py, f64>, l: f64) -> PyResult<Py<PyAny>> {
    if !(l.is_finite() && l > 0.0) {
        return Err(PyValueError::new_err(format!(
            "invalid value for `l`: {l} (allowed: a finite segment length > 0, m)"
        )));
    }
    let shape = markers.shape().to_vec();
    let (frames, m, single) = match shape.as_slice() {
        [m, 2] => (1, *m, true),
        [t, m, 2] => (*t, *m, false),
        _ => {
            return Err(PyValueError::new_err(format!(
                "markers must have shape (T, 2 N, 2) or (2 N, 2), got {shape:?}"
            )))
        }
    };
    if m < 4 || m % 2 != 0 {
        return Err(PyValueError::new_err(format!(
            "markers must hold 2 N markers per frame, N >= 2 links (an even number >= 4), got {m}"
        )));
    }
    let arr_view = markers.as_array();
    let flat: Vec<f64> = arr_view.iter().copied().collect();
    let n_seg = m / 2 - 1;
    let mut out = Vec::with_capacity(frames * n_seg);
    for f in 0..frames {
        let fr = &flat[f * 2 * m..(f + 1) * 2 * m];
        if let Some(k) = fr.iter().position(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "invalid value for `markers[{f}]`: marker {} is not finite (allowed: finite positions; fill or drop gaps first)",
                k / 2
            )));
        }
        let p = |i: usize| [fr[2 * i], fr[2 * i + 1]];
        for j in 0..n_seg {
            // link j (head side, end A) and link j + 1 (end B); each marker pair points tail -> head
            let (a_head, a_tail) = (p(2 * j), p(2 * j + 1));
            let (b_head, b_tail) = (p(2 * j + 2), p(2 * j + 3));
            out.push(crate::model::geometry::segment_curvature(
                a_tail, a_head, b_tail, b_head, l,
            ));
        }
    }
    if single {
        arr(py, out, &[n_seg])
    } else {
        arr(py, out, &[frames, n_seg])
    }
}

/// The names of the scene presets (the registered environments' scenes).
#[pyfunction]
fn scene_presets() -> Vec<&'static str> {
    crate::env::presets::scene_preset_names()
}

/// The TOML text of scene preset `name`.
#[pyfunction]
fn scene_preset(name: &str) -> PyResult<&'static str> {
    Ok(crate::env::presets::scene_preset(name).map_err(to_py)?.toml)
}

/// The card of scene preset `name`: the Markdown page documenting its
/// environment (actions, observations, rewards, start state, episode end,
/// arguments, version history).
#[pyfunction]
fn env_card(name: &str) -> PyResult<&'static str> {
    Ok(crate::env::presets::scene_preset(name).map_err(to_py)?.card)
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
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
