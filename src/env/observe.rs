//! The observation: its groups (each with its name, length and entry names, in
//! one place) and the sensors that fill an environment's row.

use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

use crate::env::scene::{ActionMode, Scene, SensorNoise, TaskKind};
use crate::env::task::TargetView;
use crate::error::{Result, SnakeError};
use crate::sim::StateObservation;

/// A group of observation entries, in the order the groups appear in the
/// observation vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum ObsGroup {
    /// Segment curvatures, 1/m (what a bend sensor reads).
    Kappa,
    /// Curvature rates, 1/(m s).
    KappaDot,
    /// CoM velocity in the heading frame, m/s (forward, lateral).
    Velocity,
    /// Heading rate, rad/s.
    HeadingRate,
    /// Sine and cosine of the heading error.
    HeadingError,
    /// Signed distance from the target line, m.
    LateralOffset,
    /// Distance to the goal, m (goal task; 0 otherwise).
    GoalDistance,
    /// The valve states of the last action (left, right per segment).
    Valves,
    /// Sine and cosine of the gait clock's phase.
    Clock,
}

impl ObsGroup {
    /// Every group, in observation order.
    pub const ALL: [ObsGroup; 9] = [
        ObsGroup::Kappa,
        ObsGroup::KappaDot,
        ObsGroup::Velocity,
        ObsGroup::HeadingRate,
        ObsGroup::HeadingError,
        ObsGroup::LateralOffset,
        ObsGroup::GoalDistance,
        ObsGroup::Valves,
        ObsGroup::Clock,
    ];

    /// The group's name in scenes (`observations = [...]`) and in Python.
    pub fn name(self) -> &'static str {
        match self {
            ObsGroup::Kappa => "kappa",
            ObsGroup::KappaDot => "kappa_dot",
            ObsGroup::Velocity => "velocity",
            ObsGroup::HeadingRate => "heading_rate",
            ObsGroup::HeadingError => "heading_error",
            ObsGroup::LateralOffset => "lateral_offset",
            ObsGroup::GoalDistance => "goal_distance",
            ObsGroup::Valves => "valves",
            ObsGroup::Clock => "clock",
        }
    }

    /// The names of every group, in observation order.
    pub fn names() -> Vec<&'static str> {
        Self::ALL.iter().map(|g| g.name()).collect()
    }

    /// The group called `name` (the error names the field `observations`).
    pub fn parse(name: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|g| g.name() == name)
            .ok_or_else(|| SnakeError::invalid("observations", name, format!("names among {:?}", Self::names())))
    }

    /// Number of entries for a snake of `n_seg` segments.
    pub fn len(self, n_seg: usize) -> usize {
        match self {
            ObsGroup::Kappa | ObsGroup::KappaDot => n_seg,
            ObsGroup::Velocity | ObsGroup::HeadingError | ObsGroup::Clock => 2,
            ObsGroup::HeadingRate | ObsGroup::LateralOffset | ObsGroup::GoalDistance => 1,
            ObsGroup::Valves => 2 * n_seg,
        }
    }

    /// The names of the group's entries, for a snake of `n_seg` segments.
    pub fn entry_names(self, n_seg: usize) -> Vec<String> {
        let each = |prefix: &str| (0..n_seg).map(|j| format!("{prefix}_{j}")).collect();
        let fixed = |names: &[&str]| names.iter().map(|s| s.to_string()).collect();
        match self {
            ObsGroup::Kappa => each("kappa"),
            ObsGroup::KappaDot => each("kappa_dot"),
            ObsGroup::Velocity => fixed(&["v_forward", "v_lateral"]),
            ObsGroup::HeadingRate => fixed(&["heading_rate"]),
            ObsGroup::HeadingError => fixed(&["sin_heading_error", "cos_heading_error"]),
            ObsGroup::LateralOffset => fixed(&["lateral_offset"]),
            ObsGroup::GoalDistance => fixed(&["goal_distance"]),
            ObsGroup::Valves => (0..n_seg)
                .flat_map(|j| [format!("valve_left_{j}"), format!("valve_right_{j}")])
                .collect(),
            ObsGroup::Clock => fixed(&["sin_clock", "cos_clock"]),
        }
    }
}

/// The observation layout of a scene: its groups in order and where each starts.
#[derive(Debug, Clone, PartialEq)]
pub struct ObsLayout {
    groups: Vec<ObsGroup>,
    n_seg: usize,
    dim: usize,
}

impl ObsLayout {
    /// The layout of `groups` (sorted, each once) for a snake of `n_seg` segments.
    pub fn new(groups: Vec<ObsGroup>, n_seg: usize) -> Self {
        let dim = groups.iter().map(|g| g.len(n_seg)).sum();
        ObsLayout { groups, n_seg, dim }
    }

    /// Entries per observation.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The groups, in observation order.
    pub fn groups(&self) -> &[ObsGroup] {
        &self.groups
    }

    /// Every entry's name, in observation order.
    pub fn entry_names(&self) -> Vec<String> {
        self.groups.iter().flat_map(|g| g.entry_names(self.n_seg)).collect()
    }

    /// Each group with its range of entries `[start, end)`.
    pub fn slices(&self) -> Vec<(ObsGroup, usize, usize)> {
        let mut start = 0;
        self.groups
            .iter()
            .map(|&g| {
                let end = start + g.len(self.n_seg);
                let s = (g, start, end);
                start = end;
                s
            })
            .collect()
    }
}

/// What the sensors read of one environment at one instant.
pub(crate) struct Reading<'a> {
    /// The simulator's state.
    pub state: StateObservation<'a>,
    /// The task's view of it.
    pub task: TargetView,
    /// The valve states.
    pub valves: &'a [f64],
    /// Phase of the gait clock, cycles.
    pub clock_phase: f64,
}

/// Writes one observation row (with the scene's sensor noise drawn from `rng`);
/// false when an entry is not finite (checked as each is written).
pub(crate) fn write_obs(layout: &ObsLayout, scene: &Scene, r: &Reading<'_>, rng: &mut Pcg64, out: &mut [f32]) -> bool {
    let noise: Option<&SensorNoise> = scene.sensor_noise.as_ref();
    let kind = scene.task.kind;
    let o = &r.state;
    let task = &r.task;
    let mut gauss = |sd: f64| -> f64 {
        if sd > 0.0 {
            sd * rng.sample::<f64, _>(StandardNormal)
        } else {
            0.0
        }
    };
    let mut k = 0;
    // 0 * x is 0 for a finite x and NaN for an infinite or NaN one: the sum stays
    // 0 exactly when every entry is finite (two instructions an entry)
    let mut poison = 0.0f32;
    let mut put = |out: &mut [f32], v: f64| {
        let x = v as f32;
        poison += 0.0 * x;
        out[k] = x;
        k += 1;
    };
    for &g in layout.groups() {
        match g {
            ObsGroup::Kappa => {
                let sd = noise.map_or(0.0, |n| n.kappa);
                for &kappa in o.kappa {
                    put(out, kappa + gauss(sd));
                }
            }
            ObsGroup::KappaDot => {
                let sd = noise.map_or(0.0, |n| n.kappa_dot);
                for &rate in o.kappa_dot {
                    put(out, rate + gauss(sd));
                }
            }
            ObsGroup::Velocity => {
                let sd = noise.map_or(0.0, |n| n.velocity);
                let (s, c) = o.heading.sin_cos();
                let v = o.com_vel;
                put(out, c * v[0] + s * v[1] + gauss(sd));
                put(out, -s * v[0] + c * v[1] + gauss(sd));
            }
            ObsGroup::HeadingRate => {
                let sd = noise.map_or(0.0, |n| n.heading_rate);
                put(out, o.heading_rate + gauss(sd));
            }
            ObsGroup::HeadingError => {
                let sd = noise.map_or(0.0, |n| n.heading);
                // sin and cos are periodic: no wrapping to (-pi, pi]
                let (se, ce) = (task.heading_error + gauss(sd)).sin_cos();
                put(out, se);
                put(out, ce);
            }
            ObsGroup::LateralOffset => {
                let sd = noise.map_or(0.0, |n| n.position);
                put(out, task.lateral_offset + gauss(sd));
            }
            ObsGroup::GoalDistance => {
                let sd = noise.map_or(0.0, |n| n.position);
                let d = if kind == TaskKind::Goal {
                    task.goal_distance + gauss(sd)
                } else {
                    0.0
                };
                put(out, d);
            }
            ObsGroup::Valves => {
                for &v in r.valves {
                    put(out, v);
                }
            }
            ObsGroup::Clock => {
                let (sa, ca) = (std::f64::consts::TAU * r.clock_phase.fract()).sin_cos();
                put(out, sa);
                put(out, ca);
            }
        }
    }
    poison == 0.0
}

/// The phase of the observation's gait clock, cycles: the scene's clock in valve
/// mode, the gait's own phase in gait mode.
pub(crate) fn clock_phase(scene: &Scene, t: f64, gait_phase: f64) -> f64 {
    match scene.action_mode {
        ActionMode::Valves => scene.clock_frequency * t,
        ActionMode::Gait => gait_phase,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_know_their_names_lengths_and_entries() {
        for g in ObsGroup::ALL {
            assert_eq!(ObsGroup::parse(g.name()).unwrap(), g);
            for n_seg in [1, 4, 9] {
                assert_eq!(g.entry_names(n_seg).len(), g.len(n_seg), "{g:?}");
            }
        }
        assert!(ObsGroup::parse("colour")
            .unwrap_err()
            .to_string()
            .contains("observations"));
        let layout = ObsLayout::new(ObsGroup::ALL.to_vec(), 4);
        assert_eq!(layout.dim(), 4 + 4 + 2 + 1 + 2 + 1 + 1 + 8 + 2);
        let slices = layout.slices();
        assert_eq!(slices[0], (ObsGroup::Kappa, 0, 4));
        assert_eq!(slices[8], (ObsGroup::Clock, 23, 25));
        assert_eq!(layout.entry_names()[11], "sin_heading_error");
    }
}
