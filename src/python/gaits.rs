//! The gaits: `Serpentine`, `SquareWaveValves`, `ValveSchedule`, and the drive a
//! rollout gets from them.

use super::*;

/// A bias/phase/scale argument: None, one number for every segment, or a list.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum PerSegment {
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

py_methods! {
impl Serpentine {
    #[new]
    #[pyo3(signature = (amplitude=None, omega=None, *, delta=None, bias=None, amplitude_scale=None, phase=None), text_signature = "(amplitude=21.0, omega=2.0943951023931953, *, delta=None, bias=None, amplitude_scale=None, phase=None)")]
    fn new(
        amplitude: Option<&Bound<'_, PyAny>>,
        omega: Option<&Bound<'_, PyAny>>,
        delta: Option<&Bound<'_, PyAny>>,
        bias: Option<&Bound<'_, PyAny>>,
        amplitude_scale: Option<&Bound<'_, PyAny>>,
        phase: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let paper = CoreSerpentine::paper();
        let g = Serpentine {
            amplitude: real_or("amplitude", amplitude, paper.amplitude)?,
            omega: real_or("omega", omega, paper.omega)?,
            delta: delta.filter(|d| !d.is_none()).map(|d| get_f64("delta", d)).transpose()?,
            bias: PerSegment::parse("bias", bias)?,
            amplitude_scale: PerSegment::parse("amplitude_scale", amplitude_scale)?,
            phase: PerSegment::parse("phase", phase)?,
        };
        g.to_core(1).check().map_err(to_py)?;
        Ok(g)
    }
    #[getter]
    fn amplitude(&self) -> PyResult<f64> {
        Ok(self.amplitude)
    }
    #[getter]
    fn omega(&self) -> PyResult<f64> {
        Ok(self.omega)
    }
    #[getter]
    fn delta(&self) -> PyResult<Option<f64>> {
        Ok(self.delta)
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
    fn __repr__(&self) -> PyResult<String> {
        Ok(format!(
            "Serpentine(amplitude={}, omega={}, delta={:?})",
            self.amplitude, self.omega, self.delta
        ))
    }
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

py_methods! {
impl SquareWaveValves {
    #[new]
    #[pyo3(signature = (frequency=None, pressure=None, *, delta=None, phase=None, bias=None, duty=None), text_signature = "(frequency=0.3333333333333333, pressure=3.75, *, delta=None, phase=None, bias=None, duty=None)")]
    fn new(
        frequency: Option<&Bound<'_, PyAny>>,
        pressure: Option<&Bound<'_, PyAny>>,
        delta: Option<&Bound<'_, PyAny>>,
        phase: Option<&Bound<'_, PyAny>>,
        bias: Option<&Bound<'_, PyAny>>,
        duty: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let frequency = real_or("frequency", frequency, 1.0 / 3.0)?;
        let pressure = real_or("pressure", pressure, 3.75)?;
        let delta = delta.filter(|d| !d.is_none()).map(|d| get_f64("delta", d)).transpose()?;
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
    fn valves_at<'py>(
        &self,
        py: Python<'py>,
        t: &Bound<'py, PyAny>,
        n_links: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let t = get_f64("t", t)?;
        let n_links = count_arg("n_links", Some(n_links))?.unwrap_or(0);
        let v = self
            .to_core(n_links.clamp(1, crate::model::params::MAX_LINKS) - 1)
            .valves_for(n_links, t)
            .map_err(to_py)?;
        Ok(PyArray1::from_vec(py, v))
    }
    #[getter]
    fn frequency(&self) -> PyResult<f64> {
        Ok(self.frequency)
    }
    #[getter]
    fn pressure(&self) -> PyResult<f64> {
        Ok(self.pressure)
    }
    #[getter]
    fn delta(&self) -> PyResult<Option<f64>> {
        Ok(self.delta)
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
    fn __repr__(&self) -> PyResult<String> {
        Ok(format!(
            "SquareWaveValves(frequency={}, pressure={})",
            self.frequency, self.pressure
        ))
    }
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

py_methods! {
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
    fn __len__(&self) -> PyResult<usize> {
        Ok(self.core.times.len())
    }
    fn __repr__(&self) -> PyResult<String> {
        Ok(format!(
            "ValveSchedule({} rows, {} valves, t = {} .. {} s)",
            self.core.times.len(),
            self.n_valves,
            self.core.times.first().copied().unwrap_or(0.0),
            self.core.times.last().copied().unwrap_or(0.0)
        ))
    }
}
}

pub(crate) fn to_drive(model: &SnakeModel, name: &str, gait: &Bound<'_, PyAny>) -> PyResult<Drive> {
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
