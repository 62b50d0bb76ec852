//! Model parameters: the serialisable specification [`SnakeModel`] and the
//! validated, immutable, compiled [`Model`] that the solvers read.
//!
//! Symbols follow Luo, Agheli & Onal (2014), Table 1: `N` links of length `2 l1`
//! joined by `N-1` soft segments of arc length `l2`, link mass `m`, link
//! rotational inertia `J`, friction factors `U_t`, `U_n` (here `mu_t`, `mu_n`).

use serde::{Deserialize, Serialize};

use crate::error::{check_indexed, check_nonneg, check_per_segment, check_positive, check_range, Result, SnakeError};

/// Largest number of links a model may have.
pub const MAX_LINKS: usize = 64;
/// Smallest number of links a model may have.
pub const MIN_LINKS: usize = 2;

/// Physical range of a soft segment's arc length `l2`, m: from 1 mm (no
/// shorter elastomer bellows bends as a segment) to 1 m. Its lower end keeps the
/// curvature bound `2 pi / l2` (and with it every curvature rate) finite.
pub const L2_RANGE: (f64, f64) = (1e-3, 1.0);
/// Physical range of the actuator time constants `tau1` (chamber filling) and
/// `tau2` (curvature lag), s. No chamber fills faster than a pressure wave
/// crosses its tubing (0.3 ms per 10 cm at the speed of sound) and no segment
/// bends faster than its first bending mode (a period of about 0.2 s for the
/// paper's, docs/model.md section 8.2); 0.1 ms lies far below both and keeps the
/// curvature rates `kappa / tau2` finite. Above 100 s a snake does not move
/// within any episode.
pub const TAU_RANGE: (f64, f64) = (1e-4, 100.0);
/// Range of the per-segment multipliers of `tau1` and `tau2`: a segment's time
/// constant is at most a hundred times faster or slower than the nominal one
/// (domain randomisation draws 1 +- 0.9 at most, a fit about 0.04 to 25).
pub const TAU_SCALE_RANGE: (f64, f64) = (1e-2, 100.0);
/// Physical range of the saturation pressure `p_sat`, psi: from 0.001 psi
/// (7 Pa, below any regulator's resolution, where the curvature is a step) to
/// 1000 psi (the largest supply `p_max` a model accepts; a larger scale leaves
/// every segment straight).
pub const P_SAT_RANGE: (f64, f64) = (1e-3, 1e3);
/// Range of the tanh law's velocity scale `friction_eps`, m/s: below 1 um/s the
/// regularised law is the exact Coulomb law for any purpose (`friction =
/// "coulomb"` solves that exactly, and the explicit solvers would need steps
/// of nanoseconds); above 10 m/s it is no friction law at all.
pub const FRICTION_EPS_RANGE: (f64, f64) = (1e-6, 10.0);

/// Ground friction law at each link's contact point (paper Eq. 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FrictionLaw {
    /// Regularised Coulomb friction: `sgn(v)` replaced by `tanh(v / friction_eps)`.
    #[default]
    Tanh,
    /// The exact set-valued Coulomb law (with stiction); needs the implicit solver.
    Coulomb,
}

impl FrictionLaw {
    /// Parses `"tanh"` or `"coulomb"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "tanh" => Ok(FrictionLaw::Tanh),
            "coulomb" => Ok(FrictionLaw::Coulomb),
            other => Err(SnakeError::invalid("friction", other, "\"tanh\" or \"coulomb\"")),
        }
    }
    /// The law's name as used in TOML/JSON and Python.
    pub fn name(self) -> &'static str {
        match self {
            FrictionLaw::Tanh => "tanh",
            FrictionLaw::Coulomb => "coulomb",
        }
    }
}

/// How a segment's curvature follows its chamber pressures (docs/model.md sections 4 and 8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ActuatorKind {
    /// The curvature follows the pressures with the lag `tau2` whatever the body
    /// meets (docs/model.md section 4.3).
    #[default]
    Kinematic,
    /// The curvature is a degree of freedom driven by the pressure moment, the
    /// elastomer's stiffness and damping and the loads of the body (section 8).
    Compliant,
}

impl ActuatorKind {
    /// Parses `"kinematic"` or `"compliant"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "kinematic" => Ok(ActuatorKind::Kinematic),
            "compliant" => Ok(ActuatorKind::Compliant),
            other => Err(SnakeError::invalid("actuator", other, "\"kinematic\" or \"compliant\"")),
        }
    }
    /// The kind's name as used in TOML/JSON and Python.
    pub fn name(self) -> &'static str {
        match self {
            ActuatorKind::Kinematic => "kinematic",
            ActuatorKind::Compliant => "compliant",
        }
    }
    fn is_kinematic(&self) -> bool {
        *self == ActuatorKind::Kinematic
    }
}

/// Bending stiffness `EI` of a soft segment of the paper's prototype, N m^2
/// (docs/model.md section 8.2): Ecoflex 00-30 (the paper's elastomer), whose
/// 100 % modulus of 10 psi (Smooth-On's technical bulletin) is, for a neo-Hookean
/// rubber, `1.75 mu`, so `E = 3 mu = 118 kPa`, on a solid 20 mm x 15 mm section
/// bent about its 15 mm side, `I = 15 mm (20 mm)^3 / 12 = 1.0e-8 m^4`.
pub const PAPER_BENDING_STIFFNESS: f64 = 1.18e-3;

/// Constants of the pneumatic actuator model (docs/model.md section 4, paper Eq. 22).
///
/// Each chamber is an RC circuit fed through its tubing, `tau1 p_c' = P v_c - p_c`
/// (`v_c` in {0, 1} the valve), and the segment's curvature follows the pressure
/// difference with a first-order lag, `tau2 kappa' = kappa_ss(dp) - kappa`, where
/// `kappa_ss(dp) = kappa_max tanh(dp / p_sat)` saturates with pressure. The step
/// response is the sum of two exponentials with time constants `tau1`, `tau2`,
/// which is the paper's Eq. 22.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorParams {
    /// How the curvature follows the pressures: `kinematic` (the default) or
    /// `compliant` (docs/model.md section 8).
    #[serde(skip_serializing_if = "ActuatorKind::is_kinematic")]
    pub kind: ActuatorKind,
    /// Bending stiffness `EI` of a segment, N m^2 (read by the `compliant` kind;
    /// its damping is `EI tau2`, its pressure moment `EI kappa_ss`).
    pub bending_stiffness: f64,
    /// Chamber filling time constant (tubing + chamber), s.
    pub tau1: f64,
    /// Curvature response time constant of the elastomer, s.
    pub tau2: f64,
    /// Saturation curvature of a segment, 1/m.
    pub kappa_max: f64,
    /// Pressure scale of the saturation, psi.
    pub p_sat: f64,
    /// Largest supply pressure the model accepts, psi.
    pub p_max: f64,
}

impl Default for ActuatorParams {
    /// Chosen so that a 3.75 psi step gives the paper's steady amplitude of about
    /// 21 1/m (Table 2, alpha) and that, with the square-wave valve gait, the CoM
    /// speed at fixed pressure peaks at an interior frequency of the paper's
    /// 0.16-1.5 Hz range (Fig. 17). See the README for the measured sweep.
    fn default() -> Self {
        ActuatorParams {
            kind: ActuatorKind::Kinematic,
            bending_stiffness: PAPER_BENDING_STIFFNESS,
            tau1: 0.12,
            tau2: 0.30,
            kappa_max: 24.0,
            p_sat: 2.77,
            p_max: 10.0,
        }
    }
}

impl ActuatorParams {
    /// Steady curvature for a pressure difference `dp` (psi), 1/m, before the
    /// per-segment gain and offset: `kappa_max tanh(dp / p_sat)`.
    #[inline]
    pub fn kappa_sat(&self, dp: f64) -> f64 {
        self.kappa_max * crate::model::friction::tanh_fast(dp / self.p_sat)
    }
}

/// Per-segment fabrication non-uniformities (paper, discussion of Fig. 10).
/// Each list is empty (all segments nominal) or has exactly `N-1` entries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SegmentVariation {
    /// Curvature gain of each segment (dimensionless, nominal 1).
    pub gain: Vec<f64>,
    /// Curvature offset of each segment at zero pressure, 1/m (nominal 0).
    pub offset: Vec<f64>,
    /// Multiplier of `tau1` for each segment (nominal 1).
    pub tau1_scale: Vec<f64>,
    /// Multiplier of `tau2` for each segment (nominal 1).
    pub tau2_scale: Vec<f64>,
    /// Left/right asymmetry `a` of each segment in (-1, 1): the right chamber acts
    /// with gain `1 + a`, the left with `1 - a` (nominal 0).
    pub asymmetry: Vec<f64>,
    /// Multiplier of `bending_stiffness` for each segment (nominal 1; read by the
    /// `compliant` actuator).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub stiffness_scale: Vec<f64>,
}

impl SegmentVariation {
    fn is_empty(&self) -> bool {
        self.gain.is_empty()
            && self.offset.is_empty()
            && self.tau1_scale.is_empty()
            && self.tau2_scale.is_empty()
            && self.asymmetry.is_empty()
            && self.stiffness_scale.is_empty()
    }
}

fn default_gravity() -> f64 {
    9.81
}
fn default_eps() -> f64 {
    1e-3
}

/// The specification of a snake: what a user writes in TOML/JSON or Python.
/// Validate and compile it with [`Model::new`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SnakeModel {
    /// Number of rigid links `N` (2 to 64); link 1 is the head.
    pub n_links: usize,
    /// Half-length of each rigid link `l1`, m. `0` selects the simplified model
    /// (paper Eq. 13-17).
    pub l1: f64,
    /// Arc length of each soft segment `l2`, m.
    pub l2: f64,
    /// Mass of each link `m`, kg.
    pub mass: f64,
    /// Rotational inertia of each link about its centre `J`, kg m^2.
    pub inertia: f64,
    /// Gravitational acceleration `g`, m/s^2.
    #[serde(default = "default_gravity")]
    pub gravity: f64,
    /// Tangential (rolling) friction factor `U_t`.
    pub mu_t: f64,
    /// Normal (sliding) friction factor `U_n`.
    pub mu_n: f64,
    /// Friction law.
    #[serde(default)]
    pub friction: FrictionLaw,
    /// Velocity scale of the `tanh` law, m/s (ignored by `coulomb`).
    #[serde(default = "default_eps")]
    pub friction_eps: f64,
    /// Actuator constants.
    #[serde(default)]
    pub actuator: ActuatorParams,
    /// Per-segment non-uniformities.
    #[serde(default, skip_serializing_if = "SegmentVariation::is_empty")]
    pub segments: SegmentVariation,
    /// Per-link multiplier of both friction factors (empty: all 1): the spread
    /// of the wheels' friction.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub link_friction_scale: Vec<f64>,
    /// Drag of the pneumatic tubing at the tail, N: an extra Coulomb friction
    /// force of this size on the last link, in both directions.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub tail_drag: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl SnakeModel {
    /// The parameters of the paper's simulations (Figs. 6-7): N = 5, l2 = 0.025 m,
    /// m = 0.1 kg, U_t = 0.1, U_n = 0.9, simplified model (l1 = 0).
    /// The inertia is not printed; we take that of a slender rod of length l2,
    /// `J = m l2^2 / 12`.
    pub fn paper_simulation() -> Self {
        let (m, l2) = (0.1, 0.025);
        SnakeModel {
            n_links: 5,
            l1: 0.0,
            l2,
            mass: m,
            inertia: m * l2 * l2 / 12.0,
            gravity: 9.81,
            mu_t: 0.1,
            mu_n: 0.9,
            ..Self::optional_defaults()
        }
    }

    /// The prototype of Table 2: N = 5, a 0.24 m body, U_t = 0.0966, U_n = 0.68.
    ///
    /// The 0.24 m are split into five rigid links of 16 mm (valve and wheel
    /// holders, l1 = 0.008 m) and four soft segments of 40 mm (l2 = 0.04 m):
    /// 5 x 0.016 + 4 x 0.04 = 0.24 m. Table 2's "weight of each soft segment
    /// 0.25 kg" is read as a weight of 0.25 N (m = 0.25 / 9.81 kg = 25.5 g), the
    /// only reading that fits a silicone segment of this size; with friction
    /// proportional to m g the motion depends on m only through J / m. J is that
    /// of a rod of one pitch (2 l1 + l2) and mass m.
    pub fn paper_robot() -> Self {
        let g = 9.81;
        let m = 0.25 / g;
        let (l1, l2) = (0.008, 0.04);
        let pitch: f64 = 2.0 * l1 + l2;
        SnakeModel {
            n_links: 5,
            l1,
            l2,
            mass: m,
            inertia: m * pitch * pitch / 12.0,
            gravity: g,
            mu_t: 0.0966,
            mu_n: 0.68,
            ..Self::optional_defaults()
        }
    }

    /// [`SnakeModel::paper_robot`] with compliant segments (docs/model.md section
    /// 8): the same body and actuators, the curvatures bent by the pressure
    /// moments against the stiffness of the prototype's segments.
    pub fn paper_robot_compliant() -> Self {
        let mut m = Self::paper_robot();
        m.actuator.kind = ActuatorKind::Compliant;
        m
    }

    /// The base of the presets: every field a spec may leave out at the default
    /// it then takes (`tanh` friction with `friction_eps = 1e-3`, the nominal
    /// actuators and segments, no per-link friction scale, no tail drag). The
    /// body fields (`n_links` to `mu_n`) are placeholders that each preset sets.
    fn optional_defaults() -> Self {
        SnakeModel {
            n_links: 0,
            l1: 0.0,
            l2: 0.0,
            mass: 0.0,
            inertia: 0.0,
            gravity: default_gravity(),
            mu_t: 0.0,
            mu_n: 0.0,
            friction: FrictionLaw::default(),
            friction_eps: default_eps(),
            actuator: ActuatorParams::default(),
            segments: SegmentVariation::default(),
            link_friction_scale: Vec::new(),
            tail_drag: 0.0,
        }
    }

    /// Body length `2 l1 N + l2 (N-1)`, m.
    pub fn body_length(&self) -> f64 {
        2.0 * self.l1 * self.n_links as f64 + self.l2 * (self.n_links.saturating_sub(1)) as f64
    }

    /// Largest curvature magnitude a segment can physically take, 1/m: a segment
    /// bent into a full circle, `2 pi / l2`.
    pub fn kappa_limit(&self) -> f64 {
        2.0 * std::f64::consts::PI / self.l2
    }

    /// Checks every field; the error names the field and its allowed range.
    pub fn validate(&self) -> Result<()> {
        if !(MIN_LINKS..=MAX_LINKS).contains(&self.n_links) {
            return Err(SnakeError::invalid(
                "n_links",
                self.n_links,
                format!("an integer in [{MIN_LINKS}, {MAX_LINKS}]"),
            ));
        }
        check_range("l1", self.l1, 0.0, 1.0)?;
        check_range("l2", self.l2, L2_RANGE.0, L2_RANGE.1)?;
        check_positive("mass", self.mass)?;
        check_range("mass", self.mass, 0.0, 1e3)?;
        check_nonneg("inertia", self.inertia)?;
        check_range("inertia", self.inertia, 0.0, 1e2)?;
        check_range("gravity", self.gravity, 0.0, 100.0)?;
        check_range("mu_t", self.mu_t, 0.0, 10.0)?;
        check_range("mu_n", self.mu_n, 0.0, 10.0)?;
        check_range(
            "friction_eps",
            self.friction_eps,
            FRICTION_EPS_RANGE.0,
            FRICTION_EPS_RANGE.1,
        )?;
        let a = &self.actuator;
        check_range("actuator.tau1", a.tau1, TAU_RANGE.0, TAU_RANGE.1)?;
        check_range("actuator.tau2", a.tau2, TAU_RANGE.0, TAU_RANGE.1)?;
        check_positive("actuator.kappa_max", a.kappa_max)?;
        check_range("actuator.kappa_max", a.kappa_max, 0.0, self.kappa_limit())?;
        check_range("actuator.p_sat", a.p_sat, P_SAT_RANGE.0, P_SAT_RANGE.1)?;
        check_positive("actuator.p_max", a.p_max)?;
        check_range("actuator.p_max", a.p_max, 0.0, 1e3)?;
        check_positive("actuator.bending_stiffness", a.bending_stiffness)?;
        check_range("actuator.bending_stiffness", a.bending_stiffness, 0.0, 1e3)?;
        if a.kind == ActuatorKind::Compliant && self.inertia <= 0.0 {
            // the links' rotational inertia is what keeps the shape's mass matrix
            // positive definite (docs/model.md section 8.1)
            return Err(SnakeError::invalid(
                "inertia",
                self.inertia,
                "a finite number > 0 with actuator = \"compliant\"",
            ));
        }
        let n_seg = self.n_links - 1;
        let s = &self.segments;
        let lists: [(&str, &Vec<f64>); 6] = [
            ("segments.gain", &s.gain),
            ("segments.offset", &s.offset),
            ("segments.tau1_scale", &s.tau1_scale),
            ("segments.tau2_scale", &s.tau2_scale),
            ("segments.asymmetry", &s.asymmetry),
            ("segments.stiffness_scale", &s.stiffness_scale),
        ];
        for (name, list) in lists {
            check_per_segment(name, list, n_seg)?;
        }
        if !self.link_friction_scale.is_empty() && self.link_friction_scale.len() != self.n_links {
            return Err(SnakeError::invalid(
                "link_friction_scale",
                format!("a list of {} values", self.link_friction_scale.len()),
                format!("an empty list or exactly n_links = {} values", self.n_links),
            ));
        }
        for (i, &k) in self.link_friction_scale.iter().enumerate() {
            check_indexed("link_friction_scale", i, |f| check_range(f, k, 0.0, 10.0))?;
        }
        check_range("tail_drag", self.tail_drag, 0.0, 1e3)?;
        let lim = self.kappa_limit();
        for (i, &g) in s.gain.iter().enumerate() {
            check_indexed("segments.gain", i, |f| check_range(f, g, 0.0, 10.0))?;
        }
        for (i, &b) in s.offset.iter().enumerate() {
            check_indexed("segments.offset", i, |f| check_range(f, b, -lim, lim))?;
        }
        let (lo, hi) = TAU_SCALE_RANGE;
        for (i, &k) in s.tau1_scale.iter().enumerate() {
            check_indexed("segments.tau1_scale", i, |f| check_range(f, k, lo, hi))?;
        }
        for (i, &k) in s.tau2_scale.iter().enumerate() {
            check_indexed("segments.tau2_scale", i, |f| check_range(f, k, lo, hi))?;
        }
        for (i, &k) in s.asymmetry.iter().enumerate() {
            check_indexed("segments.asymmetry", i, |f| check_range(f, k, -0.99, 0.99))?;
        }
        for (i, &k) in s.stiffness_scale.iter().enumerate() {
            check_indexed("segments.stiffness_scale", i, |f| check_positive(f, k))?;
            check_indexed("segments.stiffness_scale", i, |f| check_range(f, k, 0.0, 1e6))?;
        }
        Ok(())
    }

    /// Parses a TOML document and validates it.
    pub fn from_toml(s: &str) -> Result<Self> {
        let m: SnakeModel = toml::from_str(s).map_err(|e| SnakeError::Parse {
            format: "TOML".into(),
            message: e.to_string(),
        })?;
        m.validate()?;
        Ok(m)
    }

    /// Serialises to TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a SnakeModel always serialises to TOML")
    }

    /// Parses a JSON document and validates it.
    pub fn from_json(s: &str) -> Result<Self> {
        let m: SnakeModel = serde_json::from_str(s).map_err(|e| crate::error::json_error(s, &e))?;
        m.validate()?;
        Ok(m)
    }

    /// Serialises to pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a SnakeModel always serialises to JSON")
    }
}

/// The compiled, immutable model: a validated [`SnakeModel`] plus the derived
/// per-segment constants the inner loops read (no option lookups in the loop).
#[derive(Debug, Clone)]
pub struct Model {
    spec: SnakeModel,
    /// Per-segment gain, offset (1/m), tau1 (s), tau2 (s), asymmetry.
    pub(crate) seg_gain: Vec<f64>,
    pub(crate) seg_offset: Vec<f64>,
    pub(crate) seg_tau1: Vec<f64>,
    pub(crate) seg_tau2: Vec<f64>,
    pub(crate) seg_asym: Vec<f64>,
    /// Compliant segments only (empty for the kinematic actuator): bending
    /// stiffness `EI_j` (N m^2) and damping `c_j = EI_j tau2_j` (N m^2 s).
    pub(crate) seg_stiffness: Vec<f64>,
    pub(crate) seg_damping: Vec<f64>,
    /// Per-link friction force scales, N: `m g mu_t` and `m g mu_n` with the
    /// per-link spread and the tail drag folded in.
    pub(crate) link_ft: Vec<f64>,
    pub(crate) link_fn: Vec<f64>,
}

impl Model {
    /// Validates `spec` and derives the constants.
    pub fn new(spec: SnakeModel) -> Result<Self> {
        spec.validate()?;
        let n_seg = spec.n_links - 1;
        let fill = |v: &Vec<f64>, d: f64| if v.is_empty() { vec![d; n_seg] } else { v.clone() };
        let s = &spec.segments;
        let seg_tau1 = fill(&s.tau1_scale, 1.0)
            .iter()
            .map(|k| k * spec.actuator.tau1)
            .collect();
        let seg_tau2: Vec<f64> = fill(&s.tau2_scale, 1.0)
            .iter()
            .map(|k| k * spec.actuator.tau2)
            .collect();
        let (seg_stiffness, seg_damping): (Vec<f64>, Vec<f64>) = if spec.actuator.kind == ActuatorKind::Compliant {
            let ei: Vec<f64> = fill(&s.stiffness_scale, 1.0)
                .iter()
                .map(|k| k * spec.actuator.bending_stiffness)
                .collect();
            let c = ei.iter().zip(&seg_tau2).map(|(e, t)| e * t).collect();
            (ei, c)
        } else {
            (Vec::new(), Vec::new())
        };
        let mg = spec.mass * spec.gravity;
        let scale = |i: usize| spec.link_friction_scale.get(i).copied().unwrap_or(1.0);
        let tail = |i: usize| if i + 1 == spec.n_links { spec.tail_drag } else { 0.0 };
        let link_ft = (0..spec.n_links).map(|i| mg * spec.mu_t * scale(i) + tail(i)).collect();
        let link_fn = (0..spec.n_links).map(|i| mg * spec.mu_n * scale(i) + tail(i)).collect();
        Ok(Model {
            link_ft,
            link_fn,
            seg_gain: fill(&s.gain, 1.0),
            seg_offset: fill(&s.offset, 0.0),
            seg_tau1,
            seg_tau2,
            seg_asym: fill(&s.asymmetry, 0.0),
            seg_stiffness,
            seg_damping,
            spec,
        })
    }

    /// The specification this model was compiled from.
    pub fn spec(&self) -> &SnakeModel {
        &self.spec
    }
    /// Number of links N.
    #[inline]
    pub fn n_links(&self) -> usize {
        self.spec.n_links
    }
    /// Number of soft segments N - 1.
    #[inline]
    pub fn n_segments(&self) -> usize {
        self.spec.n_links - 1
    }
    /// True for the complete model (l1 > 0).
    #[inline]
    pub fn is_complete(&self) -> bool {
        self.spec.l1 > 0.0
    }
    /// True for compliant segments (docs/model.md section 8).
    #[inline]
    pub fn is_compliant(&self) -> bool {
        self.spec.actuator.kind == ActuatorKind::Compliant
    }
    /// Per-segment bending stiffness `EI_j`, N m^2 (empty for the kinematic actuator).
    pub fn segment_stiffness(&self) -> &[f64] {
        &self.seg_stiffness
    }
    /// Per-segment damping `c_j = EI_j tau2_j`, N m^2 s (empty for the kinematic actuator).
    pub fn segment_damping(&self) -> &[f64] {
        &self.seg_damping
    }
    /// Per-segment curvature offsets, 1/m.
    pub fn segment_offset(&self) -> &[f64] {
        &self.seg_offset
    }
    /// Per-segment gains.
    pub fn segment_gain(&self) -> &[f64] {
        &self.seg_gain
    }
    /// Largest tangential and normal friction force of each link, N
    /// (`m g mu` with the per-link spread and the tail drag).
    pub fn link_friction(&self) -> (&[f64], &[f64]) {
        (&self.link_ft, &self.link_fn)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip() {
        for m in [SnakeModel::paper_simulation(), SnakeModel::paper_robot()] {
            m.validate().unwrap();
            assert_eq!(SnakeModel::from_toml(&m.to_toml()).unwrap(), m);
            assert_eq!(SnakeModel::from_json(&m.to_json()).unwrap(), m);
        }
        assert!((SnakeModel::paper_robot().body_length() - 0.24).abs() < 1e-12);
    }

    #[test]
    fn compliant_models_round_trip_and_kinematic_ones_serialise_as_before() {
        let mut m = SnakeModel::paper_robot();
        let kinematic = m.to_toml();
        assert!(!kinematic.contains("kind"), "{kinematic}");
        m.actuator.kind = ActuatorKind::Compliant;
        m.actuator.bending_stiffness = 5e-4;
        m.segments.stiffness_scale = vec![1.0, 0.8, 1.2, 1.1];
        let toml = m.to_toml();
        assert!(toml.contains("kind = \"compliant\""), "{toml}");
        assert_eq!(SnakeModel::from_toml(&toml).unwrap(), m);
        assert_eq!(SnakeModel::from_json(&m.to_json()).unwrap(), m);
        let compiled = Model::new(m).unwrap();
        assert!(compiled.is_compliant());
        assert_eq!(compiled.segment_stiffness()[1], 0.8 * 5e-4);
        assert_eq!(compiled.segment_damping()[2], 1.2 * 5e-4 * 0.3);
        let plain = Model::new(SnakeModel::paper_robot()).unwrap();
        assert!(!plain.is_compliant() && plain.segment_stiffness().is_empty());
        let bad = SnakeModel::from_toml(&kinematic.replace("[actuator]", "[actuator]\nkind = \"rigid\""));
        assert!(matches!(bad, Err(SnakeError::Parse { .. })), "{bad:?}");
    }

    #[test]
    fn variation_round_trips() {
        let mut m = SnakeModel::paper_robot();
        m.segments.offset = vec![0.5, -0.2, 0.0, 1.0];
        m.segments.gain = vec![1.0, 0.9, 1.1, 1.05];
        assert_eq!(SnakeModel::from_toml(&m.to_toml()).unwrap(), m);
        assert_eq!(SnakeModel::from_json(&m.to_json()).unwrap(), m);
    }

    fn field_of(e: SnakeError) -> String {
        match e {
            SnakeError::InvalidParameter { field, .. } => field,
            other => panic!("expected InvalidParameter, got {other:?}"),
        }
    }

    #[test]
    fn invalid_values_name_their_field() {
        let base = SnakeModel::paper_simulation();
        type Mutation = Box<dyn Fn(&mut SnakeModel)>;
        let cases: Vec<(&str, Mutation)> = vec![
            ("n_links", Box::new(|m| m.n_links = 1)),
            ("n_links", Box::new(|m| m.n_links = 65)),
            ("l1", Box::new(|m| m.l1 = -0.01)),
            ("l2", Box::new(|m| m.l2 = 0.0)),
            ("l2", Box::new(|m| m.l2 = f64::NAN)),
            ("mass", Box::new(|m| m.mass = -1.0)),
            ("inertia", Box::new(|m| m.inertia = -1e-6)),
            ("mu_t", Box::new(|m| m.mu_t = -0.1)),
            ("mu_n", Box::new(|m| m.mu_n = f64::INFINITY)),
            ("friction_eps", Box::new(|m| m.friction_eps = 0.0)),
            ("gravity", Box::new(|m| m.gravity = f64::NAN)),
            ("actuator.tau1", Box::new(|m| m.actuator.tau1 = 0.0)),
            ("segments.gain", Box::new(|m| m.segments.gain = vec![1.0; 3])),
            (
                "segments.offset[2]",
                Box::new(|m| m.segments.offset = vec![0.0, 0.0, f64::NAN, 0.0]),
            ),
            (
                "segments.asymmetry[0]",
                Box::new(|m| m.segments.asymmetry = vec![1.0, 0.0, 0.0, 0.0]),
            ),
            // the compliant segment's stiffness and damping (c = EI tau2)
            (
                "actuator.bending_stiffness",
                Box::new(|m| m.actuator.bending_stiffness = 0.0),
            ),
            (
                "actuator.bending_stiffness",
                Box::new(|m| m.actuator.bending_stiffness = -1e-3),
            ),
            (
                "actuator.bending_stiffness",
                Box::new(|m| m.actuator.bending_stiffness = f64::NAN),
            ),
            (
                "actuator.bending_stiffness",
                Box::new(|m| m.actuator.bending_stiffness = f64::INFINITY),
            ),
            (
                "segments.stiffness_scale[1]",
                Box::new(|m| m.segments.stiffness_scale = vec![1.0, 0.0, 1.0, 1.0]),
            ),
            (
                "segments.stiffness_scale[3]",
                Box::new(|m| m.segments.stiffness_scale = vec![1.0, 1.0, 1.0, f64::NAN]),
            ),
            (
                "segments.stiffness_scale",
                Box::new(|m| m.segments.stiffness_scale = vec![1.0; 2]),
            ),
            (
                "actuator.tau2",
                Box::new(|m| {
                    m.actuator.kind = ActuatorKind::Compliant;
                    m.actuator.tau2 = -0.3
                }),
            ),
            (
                "segments.tau2_scale[0]",
                Box::new(|m| {
                    m.actuator.kind = ActuatorKind::Compliant;
                    m.segments.tau2_scale = vec![0.0, 1.0, 1.0, 1.0]
                }),
            ),
            (
                "inertia",
                Box::new(|m| {
                    m.actuator.kind = ActuatorKind::Compliant;
                    m.inertia = 0.0
                }),
            ),
        ];
        for (field, mutate) in cases {
            let mut m = base.clone();
            mutate(&mut m);
            let err = m.validate().expect_err(field);
            let msg = err.to_string();
            assert_eq!(field_of(err), field, "{msg}");
            assert!(msg.contains("allowed"), "{msg}");
        }
    }

    #[test]
    fn unknown_toml_field_is_rejected() {
        let s = SnakeModel::paper_simulation().to_toml().replace("mu_t", "mu_tt");
        assert!(matches!(SnakeModel::from_toml(&s), Err(SnakeError::Parse { .. })));
    }
}
