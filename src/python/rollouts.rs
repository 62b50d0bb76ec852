//! Rollouts (one, many gaits, many models), periodic steady states, the body
//! outline and the marker curvatures, and the `Trajectory` they return.

use super::*;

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

py_methods! {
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
}

pub(crate) fn traj_to_py(py: Python<'_>, tr: CoreTrajectory) -> PyResult<Trajectory> {
    let n = tr.n_links;
    let t_len = tr.t.len();
    // in place: a trajectory as large as memory allows is not copied
    let flat2 = |v: Vec<[f64; 2]>| v.into_flattened();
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

py_functions! {
/// Many rollouts of one model, one per gait, in parallel (a thread pool of
/// `num_threads`, None: all cores; GIL released). Same arguments as `rollout`;
/// returns a list of `Trajectory`, bit-identical to one-at-a-time rollouts.
/// A rollout that fails numerically raises `SimulationError` naming its index.
#[pyo3(signature = (model, gaits, duration, dt=None, solver=None, record_dt=None, rtol=None, atol=None, num_threads=None), text_signature = "(model, gaits, duration, dt=1e-3, solver='implicit', record_dt=None, rtol=1e-6, atol=1e-9, num_threads=None)")]
#[allow(clippy::too_many_arguments)]
pub(crate) fn rollout_many(
    py: Python<'_>,
    model: &Bound<'_, PyAny>,
    gaits: &Bound<'_, PyAny>,
    duration: &Bound<'_, PyAny>,
    dt: Option<&Bound<'_, PyAny>>,
    solver: Option<&Bound<'_, PyAny>>,
    record_dt: Option<&Bound<'_, PyAny>>,
    rtol: Option<&Bound<'_, PyAny>>,
    atol: Option<&Bound<'_, PyAny>>,
    num_threads: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<Trajectory>> {
    let (core_model, drives) = model_and_drives(model, gaits)?;
    let opts = options(duration, dt, solver, record_dt, rtol, atol)?;
    let threads = threads_arg(py, num_threads)?;
    let results = interruptible(py, move |stop| {
        crate::sim::rollout_many_until(&core_model, drives, &opts, threads, stop)
    })?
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
}

/// The core model and one drive per gait of a batch call (`model`, `gaits`).
pub(crate) fn model_and_drives(model: &Bound<'_, PyAny>, gaits: &Bound<'_, PyAny>) -> PyResult<(Model, Vec<Drive>)> {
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

py_functions! {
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
#[pyo3(signature = (model, gaits, dt=None, solver=None, tol=None, max_duration=None, rtol=None, atol=None, num_threads=None), text_signature = "(model, gaits, dt=5e-3, solver='implicit', tol=1e-7, max_duration=60.0, rtol=1e-6, atol=1e-9, num_threads=None)")]
#[allow(clippy::too_many_arguments)]
pub(crate) fn periodic_many<'py>(
    py: Python<'py>,
    model: &Bound<'py, PyAny>,
    gaits: &Bound<'py, PyAny>,
    dt: Option<&Bound<'_, PyAny>>,
    solver: Option<&Bound<'_, PyAny>>,
    tol: Option<&Bound<'_, PyAny>>,
    max_duration: Option<&Bound<'_, PyAny>>,
    rtol: Option<&Bound<'_, PyAny>>,
    atol: Option<&Bound<'_, PyAny>>,
    num_threads: Option<&Bound<'_, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let (core_model, drives) = model_and_drives(model, gaits)?;
    let opts = crate::sim::periodic::PeriodicOptions {
        dt: real_or("dt", dt, 5e-3)?,
        solver: solver_arg(solver, rtol, atol)?,
        tol: real_or("tol", tol, 1e-7)?,
        max_duration: real_or("max_duration", max_duration, 60.0)?,
    };
    let num_threads = threads_arg(py, num_threads)?;
    let results = interruptible(py, move |stop| {
        crate::sim::periodic::periodic_many_until(&core_model, drives, &opts, num_threads, stop)
    })?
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
}

py_functions! {
/// Simulates one snake from rest (the gait's shape at t = 0, CoM at the origin,
/// heading 0, zero CoM velocity and heading rate) and records it every
/// `record_dt` seconds.
///
/// gait: a `Serpentine` (prescribed curvatures) or `SquareWaveValves` (valves
/// through the actuator dynamics). solver: "euler", "rk4", "dopri5" (adaptive;
/// `dt` is its largest step, with `rtol`, `atol`) or "implicit" (stable at any
/// step, the default; required by friction="coulomb"). The GIL is released
/// while it runs.
#[pyo3(signature = (model, gait, duration, dt=None, solver=None, record_dt=None, rtol=None, atol=None), text_signature = "(model, gait, duration, dt=1e-3, solver='implicit', record_dt=None, rtol=1e-6, atol=1e-9)")]
#[allow(clippy::too_many_arguments)]
pub(crate) fn rollout(
    py: Python<'_>,
    model: &Bound<'_, PyAny>,
    gait: &Bound<'_, PyAny>,
    duration: &Bound<'_, PyAny>,
    dt: Option<&Bound<'_, PyAny>>,
    solver: Option<&Bound<'_, PyAny>>,
    record_dt: Option<&Bound<'_, PyAny>>,
    rtol: Option<&Bound<'_, PyAny>>,
    atol: Option<&Bound<'_, PyAny>>,
) -> PyResult<Trajectory> {
    let model: PyRef<'_, SnakeModel> = model
        .extract()
        .map_err(|_| PyTypeError::new_err(format!("model must be a SnakeModel, got {}", type_name(model))))?;
    let drive = to_drive(&model, "gait", gait)?;
    let opts = options(duration, dt, solver, record_dt, rtol, atol)?;
    crate::sim::validate_options(&opts).map_err(to_py)?;
    let core_model = model.model.clone();
    let tr = interruptible(py, move |stop| {
        crate::sim::rollout_until(&core_model, drive, &opts, stop)
    })?
    .map_err(to_py)?;
    traj_to_py(py, tr)
}
}

py_functions! {
/// The body of one record as a polyline from head to tail, for drawing: rigid
/// links as straight pieces and each soft segment as its constant-curvature arc
/// (the paper's Algorithm 2, in a form without the 1/kappa singularity).
/// `theta` (N,), `links` (N, 2), `kappa` (N-1,) as in a `Trajectory` record;
/// returns an array of shape (M, 2).
#[pyo3(signature = (model, theta, links, kappa, samples=None), text_signature = "(model, theta, links, kappa, samples=12)")]
pub(crate) fn body_outline<'py>(
    py: Python<'py>,
    model: PyRef<'_, SnakeModel>,
    theta: &Bound<'_, PyAny>,
    links: &Bound<'_, PyAny>,
    kappa: &Bound<'_, PyAny>,
    samples: Option<&Bound<'_, PyAny>>,
) -> PyResult<Py<PyAny>> {
    let samples = count_arg("samples", samples)?.unwrap_or(12);
    crate::model::geometry::check_outline_samples(samples).map_err(to_py)?;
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
}

pub(crate) fn options(
    duration: &Bound<'_, PyAny>,
    dt: Option<&Bound<'_, PyAny>>,
    solver: Option<&Bound<'_, PyAny>>,
    record_dt: Option<&Bound<'_, PyAny>>,
    rtol: Option<&Bound<'_, PyAny>>,
    atol: Option<&Bound<'_, PyAny>>,
) -> PyResult<RolloutOptions> {
    let duration = get_f64("duration", duration)?;
    let dt = real_or("dt", dt, 1e-3)?;
    let record_dt = real_or("record_dt", record_dt, dt.max(1e-2))?;
    Ok(RolloutOptions {
        duration,
        dt,
        solver: solver_arg(solver, rtol, atol)?,
        record_dt,
    })
}

/// The solver of a call from its `solver`, `rtol` and `atol` arguments.
fn solver_arg(
    solver: Option<&Bound<'_, PyAny>>,
    rtol: Option<&Bound<'_, PyAny>>,
    atol: Option<&Bound<'_, PyAny>>,
) -> PyResult<Solver> {
    let name = text_or("solver", solver, "implicit")?;
    Solver::parse(&name, real_or("rtol", rtol, 1e-6)?, real_or("atol", atol, 1e-9)?).map_err(to_py)
}

py_functions! {
/// Many rollouts of one gait with different models (the candidates of a
/// parameter fit), in parallel (a thread pool of `num_threads`, None: all cores;
/// GIL released). All models must have the same number of links. Same
/// arguments as `rollout`; returns a list of `Trajectory`, bit-identical to
/// one-at-a-time rollouts. With `errors=None` a rollout that fails raises
/// `SimulationError` naming its index; with `errors="none"` its place in the list
/// holds None (a fit scores such a candidate as the worst).
#[pyo3(signature = (models, gait, duration, dt=None, solver=None, record_dt=None, rtol=None, atol=None, num_threads=None, errors=None), text_signature = "(models, gait, duration, dt=1e-3, solver='implicit', record_dt=None, rtol=1e-6, atol=1e-9, num_threads=None, errors='raise')")]
#[allow(clippy::too_many_arguments)]
pub(crate) fn rollout_models(
    py: Python<'_>,
    models: &Bound<'_, PyAny>,
    gait: &Bound<'_, PyAny>,
    duration: &Bound<'_, PyAny>,
    dt: Option<&Bound<'_, PyAny>>,
    solver: Option<&Bound<'_, PyAny>>,
    record_dt: Option<&Bound<'_, PyAny>>,
    rtol: Option<&Bound<'_, PyAny>>,
    atol: Option<&Bound<'_, PyAny>>,
    num_threads: Option<&Bound<'_, PyAny>>,
    errors: Option<&Bound<'_, PyAny>>,
) -> PyResult<Vec<Option<Trajectory>>> {
    let keep_going = match text_or("errors", errors, "raise")?.as_str() {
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
    let threads = threads_arg(py, num_threads)?;
    let results = interruptible(py, move |stop| {
        crate::sim::rollout_models_until(&core_models, &drive, &opts, threads, stop)
    })?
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
}

py_functions! {
/// The paper's Algorithm 1 on every frame of a recording: the curvature (1/m)
/// of each soft segment from the two markers on the rigid link at either end.
/// `markers` has shape (T, 2 N, 2) (or (2 N, 2) for one frame): per frame the
/// markers of link 1 (the head) to link N, each link's head-side marker first,
/// in metres. `l` is the segment length (m). Returns (T, N - 1) (or (N - 1,)):
/// segment j's curvature `wrap(theta_j - theta_{j+1}) / l`, positive when the
/// head-side link is turned counter-clockwise. Non-finite markers raise
/// ValueError naming the frame.
pub(crate) fn segment_curvatures<'py>(
    py: Python<'py>,
    markers: PyReadonlyArrayDyn<'py, f64>,
    l: f64,
) -> PyResult<Py<PyAny>> {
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
}
