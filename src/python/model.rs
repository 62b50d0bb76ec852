//! `SnakeModel`: the parameters of one snake, set by keyword (the core checks them).

use super::*;

/// The parameters of one snake (immutable; `replace` returns a changed copy).
///
/// Keyword arguments (SI units, pressures in psi): n_links (2-64), l1 (half link
/// length, m; 0 = simplified model), l2 (segment arc length, m), mass (per link,
/// kg), inertia (per link, kg m^2; default m (2 l1 + l2)^2 / 12), gravity (m/s^2),
/// mu_t, mu_n (friction factors), friction ("tanh" or "coulomb"), friction_eps
/// (m/s), actuator ("kinematic" or "compliant": segments that feel their load),
/// bending_stiffness (EI of a compliant segment, N m^2), tau1, tau2 (actuator
/// time constants, s), kappa_max (1/m), p_sat, p_max (psi), segment_gain,
/// segment_offset (1/m), segment_tau1_scale, segment_tau2_scale,
/// segment_asymmetry, segment_stiffness_scale (per-segment lists of N-1 values),
/// link_friction_scale (N values), tail_drag (tubing drag at the tail, N).
/// Unset fields take the `paper_simulation()` values.
#[pyclass(module = "softsnake._core", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct SnakeModel {
    pub(crate) spec: Spec,
    pub(crate) model: Model,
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

py_methods! {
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

    /// The prototype of Table 2 with compliant segments.
    #[staticmethod]
    fn paper_robot_compliant() -> PyResult<Self> {
        Self::from_spec(Spec::paper_robot_compliant())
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
    fn to_toml(&self) -> PyResult<String> {
        Ok(self.spec.to_toml())
    }

    /// Parses a JSON document.
    #[staticmethod]
    fn from_json(s: &str) -> PyResult<Self> {
        Self::from_spec(Spec::from_json(s).map_err(to_py)?)
    }

    /// The model as JSON.
    fn to_json(&self) -> PyResult<String> {
        Ok(self.spec.to_json())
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
    fn n_links(&self) -> PyResult<usize> {
        Ok(self.spec.n_links)
    }
    #[getter]
    fn l1(&self) -> PyResult<f64> {
        Ok(self.spec.l1)
    }
    #[getter]
    fn l2(&self) -> PyResult<f64> {
        Ok(self.spec.l2)
    }
    #[getter]
    fn mass(&self) -> PyResult<f64> {
        Ok(self.spec.mass)
    }
    #[getter]
    fn inertia(&self) -> PyResult<f64> {
        Ok(self.spec.inertia)
    }
    #[getter]
    fn gravity(&self) -> PyResult<f64> {
        Ok(self.spec.gravity)
    }
    #[getter]
    fn mu_t(&self) -> PyResult<f64> {
        Ok(self.spec.mu_t)
    }
    #[getter]
    fn mu_n(&self) -> PyResult<f64> {
        Ok(self.spec.mu_n)
    }
    #[getter]
    fn friction(&self) -> PyResult<&'static str> {
        Ok(self.spec.friction.name())
    }
    #[getter]
    fn friction_eps(&self) -> PyResult<f64> {
        Ok(self.spec.friction_eps)
    }
    #[getter]
    fn actuator(&self) -> PyResult<&'static str> {
        Ok(self.spec.actuator.kind.name())
    }
    #[getter]
    fn bending_stiffness(&self) -> PyResult<f64> {
        Ok(self.spec.actuator.bending_stiffness)
    }
    /// Body length 2 l1 N + l2 (N - 1), m.
    #[getter]
    fn body_length(&self) -> PyResult<f64> {
        Ok(self.spec.body_length())
    }

    fn __repr__(&self) -> PyResult<String> {
        let s = &self.spec;
        Ok(format!(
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
        ))
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyTuple>)> {
        let py = slf.py();
        let ctor = py.get_type::<SnakeModel>().getattr("from_json")?;
        let args = PyTuple::new(py, [slf.get().spec.to_json()])?;
        Ok((ctor, args))
    }
}
}
