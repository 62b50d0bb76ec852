//! Scenes: what an environment simulates and which optional features it pays
//! for. A scene is a TOML document; every table but the first few is optional,
//! and a feature that is absent costs nothing in the step loop.
//!
//! ```toml
//! preset = "paper_simulation"        # or a full [model] table
//! control_period = 0.05              # s, one action is held this long
//! physics_dt = 0.05                  # s, the implicit solver's step (one per control period)
//! episode_seconds = 30.0
//! action_mode = "valves"             # or "gait"
//! pressure = 3.75                    # psi, the regulated supply
//!
//! [task]
//! kind = "straight"                  # "straight", "goal" or "speed"
//!
//! [randomize]                        # the fabrication non-uniformities
//! enabled = true
//!
//! [sensor_noise]                     # optional, Gaussian, per observation group
//! kappa = 0.5
//!
//! [arena]                            # optional: the episode ends outside it
//! radius = 2.0
//!
//! [[friction_patches]]               # optional: ground with other friction
//! min = [0.3, -1.0]
//! max = [0.6, 1.0]
//! mu_scale = 0.5
//! ```

use serde::{Deserialize, Serialize};

use crate::env::observe::ObsGroup;
use crate::error::{check_positive, check_range, Result, SnakeError};
use crate::model::ground::{FrictionPatch, Ground};
use crate::model::params::{ActuatorKind, SnakeModel};

/// How the policy acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ActionMode {
    /// `MultiBinary(2 (N-1))`: every valve on or off for one control period.
    #[default]
    Valves,
    /// `Box(-1, 1, 2 (N-1) + 1)`: modulate an open-loop square-wave valve gait
    /// (frequency, per-segment bias and duty).
    Gait,
}

/// The task, its reward weights and its parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    /// Hold the heading of the start: the drift-correction task.
    #[default]
    Straight,
    /// Reach random targets.
    Goal,
    /// Move forward as fast as possible.
    Speed,
}

/// Task settings; every reward weight is a keyword argument in Python.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TaskConfig {
    /// Which task.
    pub kind: TaskKind,
    /// Weight of progress (body lengths moved towards the target per step).
    pub progress_weight: f64,
    /// Weight of the lateral deviation from the target line (body lengths, per s).
    pub lateral_weight: f64,
    /// Weight of the heading error `1 - cos(error)` (per s).
    pub heading_weight: f64,
    /// Weight of valve switching (fraction of valves toggled per step).
    pub switch_weight: f64,
    /// Reward for reaching a goal.
    pub goal_bonus: f64,
    /// Distance range of random goals, in body lengths.
    pub goal_distance: [f64; 2],
    /// Largest angle of a goal off the initial heading, rad.
    pub goal_angle: f64,
    /// A goal is reached within this distance, in body lengths.
    pub goal_radius: f64,
    /// Range of the target heading off the initial heading (straight), rad.
    pub target_heading_range: f64,
}

impl Default for TaskConfig {
    fn default() -> Self {
        TaskConfig {
            kind: TaskKind::Straight,
            progress_weight: 1.0,
            lateral_weight: 0.5,
            heading_weight: 0.5,
            switch_weight: 0.002,
            goal_bonus: 10.0,
            goal_distance: [3.0, 8.0],
            goal_angle: 1.0,
            goal_radius: 0.5,
            target_heading_range: 0.0,
        }
    }
}

/// Per-episode domain randomisation of the fabrication non-uniformities
/// (segment gain, curvature offset, time constants, left/right asymmetry,
/// tubing drag at the tail, friction spread). Ranges are half-widths of uniform
/// distributions around the nominal value unless said otherwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomizeConfig {
    /// Off: every episode uses the nominal snake.
    pub enabled: bool,
    /// Segment gain: 1 +- gain.
    pub gain: f64,
    /// Magnitude range of the curvature offset shared by all segments, 1/m
    /// (its sign is random): the cause of the circling drift.
    pub offset_common: [f64; 2],
    /// Extra per-segment curvature offset: +- offset_segment, 1/m.
    pub offset_segment: f64,
    /// Time-constant scales: 1 +- tau.
    pub tau: f64,
    /// Left/right asymmetry: +- asymmetry.
    pub asymmetry: f64,
    /// Tubing drag at the tail: uniform in [0, tail_drag] times m g, N.
    pub tail_drag: f64,
    /// Per-link friction scale: 1 +- friction_spread.
    pub friction_spread: f64,
    /// Per-segment bending stiffness scale of a compliant model: 1 +- stiffness
    /// (drawn after the others, and only for a compliant model).
    pub stiffness: f64,
}

impl Default for RandomizeConfig {
    fn default() -> Self {
        RandomizeConfig {
            enabled: true,
            gain: 0.15,
            offset_common: [0.4, 1.6],
            offset_segment: 0.4,
            tau: 0.2,
            asymmetry: 0.1,
            tail_drag: 0.3,
            friction_spread: 0.1,
            stiffness: 0.2,
        }
    }
}

/// Standard deviations of Gaussian sensor noise, per observation group (units
/// of the group). Absent: no noise and no random numbers drawn.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorNoise {
    /// Curvatures, 1/m.
    pub kappa: f64,
    /// Curvature rates, 1/(m s).
    pub kappa_dot: f64,
    /// CoM velocity, m/s.
    pub velocity: f64,
    /// Heading rate, rad/s.
    pub heading_rate: f64,
    /// Heading, rad (applied to the heading error before sin/cos).
    pub heading: f64,
    /// Lateral offset and goal distance, m.
    pub position: f64,
}

/// A circular arena around the start: leaving it ends the episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Arena {
    /// Radius, m.
    pub radius: f64,
}

/// Ranges of the gait action mode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaitActionConfig {
    /// Frequency range, Hz (action -1 .. 1).
    pub frequency: [f64; 2],
    /// Largest bias: the right valve is open `0.5 (1 + bias_max b)` of the active
    /// time, the left one the rest.
    pub bias_max: f64,
}

impl Default for GaitActionConfig {
    fn default() -> Self {
        GaitActionConfig {
            frequency: [0.2, 1.2],
            bias_max: 0.6,
        }
    }
}

fn default_control() -> f64 {
    0.05
}
fn default_dt() -> f64 {
    0.05
}
fn default_episode() -> f64 {
    30.0
}
fn default_pressure() -> f64 {
    3.75
}
fn default_clock() -> f64 {
    0.5
}

/// A scene: the model, the control and episode timing, the task and the
/// optional features.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// A built-in model (`paper_simulation`, `paper_robot`; neither this nor
    /// `model`: `paper_simulation`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub preset: Option<String>,
    /// A full model (exclusive with `preset`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<SnakeModel>,
    /// The actuator of the model (`"kinematic"` or `"compliant"`, docs/model.md
    /// section 8; None: the model's own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub actuator: Option<ActuatorKind>,
    /// The segments' bending stiffness `EI` of the model, N m^2 (read by the
    /// compliant actuator; None: the model's own).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bending_stiffness: Option<f64>,
    /// Control period: how long one action is held, s.
    #[serde(default = "default_control")]
    pub control_period: f64,
    /// Physics step of the implicit solver, s (the control period is split into
    /// equal steps no longer than this). The default, one 50 ms step per control
    /// period, changes a learned policy's drift and speed by under 0.05 deg/m and
    /// 0.4 % against 1 ms steps, and the open-loop gait's by 1.3 % and 0.5 %
    /// (README, "Physics step of the environments").
    #[serde(default = "default_dt")]
    pub physics_dt: f64,
    /// Episode length, s (truncation).
    #[serde(default = "default_episode")]
    pub episode_seconds: f64,
    /// Action mode.
    #[serde(default)]
    pub action_mode: ActionMode,
    /// Supply pressure, psi.
    #[serde(default = "default_pressure")]
    pub pressure: f64,
    /// Frequency of the gait clock in the observations (valve mode), Hz.
    #[serde(default = "default_clock")]
    pub clock_frequency: f64,
    /// Ranges of the gait action mode.
    #[serde(default)]
    pub gait_action: GaitActionConfig,
    /// Task and reward weights.
    #[serde(default)]
    pub task: TaskConfig,
    /// Domain randomisation.
    #[serde(default)]
    pub randomize: RandomizeConfig,
    /// Observation groups to compute (absent: all, in [`ObsGroup::ALL`] order).
    #[serde(default)]
    pub observations: Option<Vec<String>>,
    /// Optional sensor noise.
    #[serde(default)]
    pub sensor_noise: Option<SensorNoise>,
    /// Optional arena boundary.
    #[serde(default)]
    pub arena: Option<Arena>,
    /// Optional friction patches on the ground (`[[friction_patches]]` tables
    /// with `min`, `max` corners in m and `mu_scale`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub friction_patches: Vec<FrictionPatch>,
}

/// Deepest dotted override key (`a.b.c` has depth 3); scene keys go 3 deep.
pub const MAX_KEY_DEPTH: usize = 8;

impl Default for Scene {
    fn default() -> Self {
        toml::from_str("").expect("the empty scene is valid")
    }
}

impl Scene {
    /// Parses and validates a TOML scene.
    pub fn from_toml(s: &str) -> Result<Self> {
        let scene: Scene = toml::from_str(s).map_err(|e| SnakeError::Parse {
            format: "scene TOML".into(),
            message: e.to_string(),
        })?;
        scene.validate()?;
        Ok(scene)
    }

    /// Parses `text` and applies `overrides`: dotted keys (`task.progress_weight`)
    /// with their values, in order, each replacing or adding one key. Errors name
    /// the key. Without overrides the user's own text is parsed, so that errors
    /// point at its lines.
    pub fn from_toml_with_overrides(text: &str, overrides: &[(String, toml::Value)]) -> Result<Self> {
        if overrides.is_empty() {
            return Scene::from_toml(text);
        }
        let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| SnakeError::Parse {
            format: "scene TOML".into(),
            message: e.to_string(),
        })?;
        for (key, value) in overrides {
            let parts: Vec<&str> = key.split('.').collect();
            if parts.len() > MAX_KEY_DEPTH || parts.iter().any(|p| p.is_empty()) {
                let shown: String = key.chars().take(60).collect();
                return Err(SnakeError::invalid(
                    "overrides",
                    format!("the key {shown:?}{}", if key.len() > 60 { "..." } else { "" }),
                    format!("a dotted scene key of at most {MAX_KEY_DEPTH} non-empty parts"),
                ));
            }
            let mut t = &mut table;
            for p in &parts[..parts.len() - 1] {
                let entry = t
                    .entry(p.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                t = entry.as_table_mut().ok_or_else(|| {
                    SnakeError::invalid(format!("overrides[{key:?}]"), p, "a key whose parts are tables")
                })?;
            }
            t.insert(parts[parts.len() - 1].to_string(), value.clone());
        }
        let scene: Scene = table.try_into().map_err(|e: toml::de::Error| SnakeError::Parse {
            format: "scene overrides".into(),
            message: e.to_string(),
        })?;
        scene.validate()?;
        Ok(scene)
    }

    /// The scene as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Scene always serialises")
    }

    /// The nominal model of the scene: the preset or the `[model]` table, with
    /// the scene's `actuator` and `bending_stiffness` when given.
    pub fn base_model(&self) -> Result<SnakeModel> {
        let mut model = self.model_table()?;
        if let Some(kind) = self.actuator {
            model.actuator.kind = kind;
        }
        if let Some(ei) = self.bending_stiffness {
            model.actuator.bending_stiffness = ei;
        }
        Ok(model)
    }

    fn model_table(&self) -> Result<SnakeModel> {
        if let Some(m) = &self.model {
            if let Some(p) = &self.preset {
                return Err(SnakeError::invalid(
                    "preset",
                    p,
                    "no preset beside a [model] table (the table is the whole model)",
                ));
            }
            return Ok(m.clone());
        }
        match self.preset.as_deref() {
            Some("paper_simulation") | None => Ok(SnakeModel::paper_simulation()),
            Some("paper_robot") => Ok(SnakeModel::paper_robot()),
            Some("paper_robot_compliant") => Ok(SnakeModel::paper_robot_compliant()),
            Some(other) => Err(SnakeError::invalid(
                "preset",
                other,
                "\"paper_simulation\", \"paper_robot\" or \"paper_robot_compliant\"",
            )),
        }
    }

    /// Number of physics steps per control period.
    pub fn substeps(&self) -> usize {
        ((self.control_period / self.physics_dt) * (1.0 - 1e-12))
            .ceil()
            .max(1.0) as usize
    }

    /// Control steps per episode.
    pub fn episode_steps(&self) -> u32 {
        (self.episode_seconds / self.control_period).round().max(1.0) as u32
    }

    /// The groups in the observation, in observation order.
    pub fn obs_groups(&self) -> Result<Vec<ObsGroup>> {
        match &self.observations {
            None => Ok(ObsGroup::ALL.to_vec()),
            Some(list) => {
                let mut out = Vec::new();
                for name in list {
                    let g = ObsGroup::parse(name)?;
                    if out.contains(&g) {
                        return Err(SnakeError::invalid("observations", name, "each group at most once"));
                    }
                    out.push(g);
                }
                if out.is_empty() {
                    return Err(SnakeError::invalid("observations", "[]", "at least one group"));
                }
                out.sort_unstable();
                Ok(out)
            }
        }
    }

    /// Checks every field; errors name the field and its allowed range.
    pub fn validate(&self) -> Result<()> {
        if let Some(ei) = self.bending_stiffness {
            check_positive("bending_stiffness", ei)?;
            check_range("bending_stiffness", ei, 0.0, 1e3)?;
        }
        let model = self.base_model()?;
        model.validate()?;
        check_positive("control_period", self.control_period)?;
        check_range("control_period", self.control_period, 1e-4, 10.0)?;
        check_positive("physics_dt", self.physics_dt)?;
        check_range("physics_dt", self.physics_dt, 1e-6, self.control_period)?;
        check_positive("episode_seconds", self.episode_seconds)?;
        check_range("episode_seconds", self.episode_seconds, self.control_period, 1e5)?;
        check_range("pressure", self.pressure, 0.0, model.actuator.p_max)?;
        check_range("clock_frequency", self.clock_frequency, 0.0, 100.0)?;
        let g = &self.gait_action;
        check_positive("gait_action.frequency[0]", g.frequency[0])?;
        check_range("gait_action.frequency[1]", g.frequency[1], g.frequency[0], 100.0)?;
        check_range("gait_action.bias_max", g.bias_max, 0.0, 1.0)?;
        let t = &self.task;
        for (name, w) in [
            ("task.progress_weight", t.progress_weight),
            ("task.lateral_weight", t.lateral_weight),
            ("task.heading_weight", t.heading_weight),
            ("task.switch_weight", t.switch_weight),
            ("task.goal_bonus", t.goal_bonus),
        ] {
            check_range(name, w, -1e6, 1e6)?;
        }
        check_positive("task.goal_distance[0]", t.goal_distance[0])?;
        check_range("task.goal_distance[1]", t.goal_distance[1], t.goal_distance[0], 1e4)?;
        check_range("task.goal_angle", t.goal_angle, 0.0, std::f64::consts::PI)?;
        check_positive("task.goal_radius", t.goal_radius)?;
        check_range(
            "task.target_heading_range",
            t.target_heading_range,
            0.0,
            std::f64::consts::PI,
        )?;
        let r = &self.randomize;
        check_range("randomize.gain", r.gain, 0.0, 0.9)?;
        check_range(
            "randomize.offset_common[0]",
            r.offset_common[0],
            0.0,
            model.kappa_limit(),
        )?;
        check_range(
            "randomize.offset_common[1]",
            r.offset_common[1],
            r.offset_common[0],
            model.kappa_limit(),
        )?;
        check_range("randomize.offset_segment", r.offset_segment, 0.0, model.kappa_limit())?;
        check_range("randomize.tau", r.tau, 0.0, 0.9)?;
        check_range("randomize.asymmetry", r.asymmetry, 0.0, 0.9)?;
        check_range("randomize.tail_drag", r.tail_drag, 0.0, 10.0)?;
        check_range("randomize.friction_spread", r.friction_spread, 0.0, 0.9)?;
        check_range("randomize.stiffness", r.stiffness, 0.0, 0.9)?;
        if let Some(n) = &self.sensor_noise {
            for (name, v) in [
                ("sensor_noise.kappa", n.kappa),
                ("sensor_noise.kappa_dot", n.kappa_dot),
                ("sensor_noise.velocity", n.velocity),
                ("sensor_noise.heading_rate", n.heading_rate),
                ("sensor_noise.heading", n.heading),
                ("sensor_noise.position", n.position),
            ] {
                check_range(name, v, 0.0, 1e6)?;
            }
        }
        if let Some(a) = &self.arena {
            check_positive("arena.radius", a.radius)?;
        }
        self.obs_groups()?;
        self.ground()?;
        Ok(())
    }

    /// The ground of the scene: None without friction patches.
    pub fn ground(&self) -> Result<Option<Ground>> {
        if self.friction_patches.is_empty() {
            Ok(None)
        } else {
            Ground::new(self.friction_patches.clone()).map(Some)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_scene_is_the_default_and_round_trips() {
        let s = Scene::default();
        s.validate().unwrap();
        assert_eq!(s.task.kind, TaskKind::Straight);
        assert_eq!(s.substeps(), 1);
        assert_eq!(s.episode_steps(), 600);
        assert_eq!(Scene::from_toml(&s.to_toml()).unwrap(), s);
    }

    #[test]
    fn broken_scenes_name_what_is_wrong() {
        for (toml, field) in [
            ("control_period = -1.0", "control_period"),
            ("preset = \"paper_plane\"", "preset"),
            ("observations = [\"kappa\", \"colour\"]", "observations"),
            ("[arena]\nradius = 0.0", "arena.radius"),
            ("[task]\nkind = \"straight\"\ngoal_radius = -1.0", "task.goal_radius"),
            ("physics_dt = 1.0", "physics_dt"),
        ] {
            let e = Scene::from_toml(toml).unwrap_err().to_string();
            assert!(e.contains(field), "{toml}: {e}");
        }
        let e = Scene::from_toml("colour = 3").unwrap_err().to_string();
        assert!(e.contains("colour"), "{e}");
        let e = Scene::from_toml("[task]\nkind = \"dance\"").unwrap_err().to_string();
        assert!(e.contains("dance"), "{e}");
    }
}
