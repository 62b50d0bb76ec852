//! Tasks and rewards: `straight` (hold a target heading, the drift-correction
//! task), `goal` (reach random targets) and `speed` (fastest forward motion).
//!
//! The reward is a sum of named terms, each already multiplied by its weight,
//! in the order of [`REWARD_TERMS`]; the terms are returned beside the reward
//! (Python: `info["reward_<term>"]`). Lengths are measured in body lengths `L`
//! so that one set of weights fits snakes of any size.

use rand::Rng;

use crate::env::scene::{TaskConfig, TaskKind};
use crate::model::geometry::{wrap_pi, Vec2};

/// Names of the reward terms, in order.
pub const REWARD_TERMS: [&str; 5] = ["progress", "lateral", "heading", "switching", "goal"];

/// What a task remembers of an episode.
#[derive(Debug, Clone, Default)]
pub struct TaskState {
    /// Start of the episode (and of the target line), m.
    pub origin: Vec2,
    /// Target heading (straight), or the bearing of the goal from the origin, rad.
    pub target_heading: f64,
    /// Current goal (goal task), m.
    pub goal: Vec2,
    /// CoM and heading at the previous control step.
    prev_p: Vec2,
    prev_psi: f64,
    /// Goals reached this episode.
    pub goals_reached: u32,
}

/// One control step as the reward sees it: where it ended, how long it took and
/// how much the valves switched.
#[derive(Debug, Clone, Copy)]
pub struct ControlStep {
    /// The CoM at the end of the step, m.
    pub p: Vec2,
    /// The heading at the end of the step, rad.
    pub psi: f64,
    /// The step's length, s.
    pub dt: f64,
    /// The fraction of valves toggled at its start.
    pub switched: f64,
}

/// The quantities the observation reports about the target.
#[derive(Debug, Clone, Copy)]
pub struct TargetView {
    /// Target heading minus heading, wrapped to (-pi, pi], rad.
    pub heading_error: f64,
    /// Signed distance to the left of the target line, m.
    pub lateral_offset: f64,
    /// Distance to the goal (goal task; 0 otherwise), m.
    pub goal_distance: f64,
}

#[inline]
fn dot(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

impl TaskState {
    /// A new episode starting at CoM `p`, heading `psi`.
    pub fn reset<R: Rng>(cfg: &TaskConfig, rng: &mut R, p: Vec2, psi: f64, body_length: f64) -> Self {
        let mut ts = TaskState {
            origin: p,
            target_heading: psi,
            prev_p: p,
            prev_psi: psi,
            ..Default::default()
        };
        match cfg.kind {
            TaskKind::Straight if cfg.target_heading_range > 0.0 => {
                ts.target_heading = psi + rng.random_range(-cfg.target_heading_range..=cfg.target_heading_range);
            }
            TaskKind::Goal => ts.new_goal(cfg, rng, p, psi, body_length),
            _ => {}
        }
        ts
    }

    fn new_goal<R: Rng>(&mut self, cfg: &TaskConfig, rng: &mut R, p: Vec2, psi: f64, body_length: f64) {
        let d = body_length * rng.random_range(cfg.goal_distance[0]..=cfg.goal_distance[1]);
        let a = psi + rng.random_range(-cfg.goal_angle..=cfg.goal_angle);
        self.origin = p;
        self.goal = [p[0] + d * a.cos(), p[1] + d * a.sin()];
        self.target_heading = a;
    }

    /// Heading error, lateral offset and goal distance at CoM `p`, heading `psi`.
    pub fn view(&self, kind: TaskKind, p: Vec2, psi: f64) -> TargetView {
        let rel = [p[0] - self.origin[0], p[1] - self.origin[1]];
        let (sin_t, cos_t) = self.target_heading.sin_cos();
        let line = [cos_t, sin_t];
        let lateral_offset = -line[1] * rel[0] + line[0] * rel[1];
        match kind {
            TaskKind::Goal => {
                let to_goal = [self.goal[0] - p[0], self.goal[1] - p[1]];
                let bearing = to_goal[1].atan2(to_goal[0]);
                TargetView {
                    heading_error: wrap_pi(bearing - psi),
                    lateral_offset,
                    goal_distance: dot(to_goal, to_goal).sqrt(),
                }
            }
            TaskKind::Straight => TargetView {
                heading_error: wrap_pi(self.target_heading - psi),
                lateral_offset,
                goal_distance: 0.0,
            },
            TaskKind::Speed => TargetView {
                heading_error: 0.0,
                lateral_offset: 0.0,
                goal_distance: 0.0,
            },
        }
    }

    /// The reward terms of one control step (see [`ControlStep`]).
    /// Returns the weighted terms and whether the episode ends (goal reached is
    /// not an end: a new goal is drawn; it ends only in `goal` with
    /// `goal_bonus` collected when the caller wants).
    pub fn reward<R: Rng>(&mut self, cfg: &TaskConfig, rng: &mut R, step: &ControlStep, body_length: f64) -> [f64; 5] {
        let ControlStep { p, psi, dt, switched } = *step;
        let inv_l = 1.0 / body_length;
        let step = [p[0] - self.prev_p[0], p[1] - self.prev_p[1]];
        let mut terms = [0.0; 5];
        match cfg.kind {
            TaskKind::Straight => {
                let u = [self.target_heading.cos(), self.target_heading.sin()];
                let v = self.view(cfg.kind, p, psi);
                terms[0] = cfg.progress_weight * dot(step, u) * inv_l;
                terms[1] = -cfg.lateral_weight * v.lateral_offset.abs() * inv_l * dt;
                terms[2] = -cfg.heading_weight * (1.0 - v.heading_error.cos()) * dt;
            }
            TaskKind::Goal => {
                let before = ((self.goal[0] - self.prev_p[0]).powi(2) + (self.goal[1] - self.prev_p[1]).powi(2)).sqrt();
                let v = self.view(cfg.kind, p, psi);
                terms[0] = cfg.progress_weight * (before - v.goal_distance) * inv_l;
                terms[1] = -cfg.lateral_weight * v.lateral_offset.abs() * inv_l * dt;
                terms[2] = -cfg.heading_weight * (1.0 - v.heading_error.cos()) * dt;
                if v.goal_distance < cfg.goal_radius * body_length {
                    terms[4] = cfg.goal_bonus;
                    self.goals_reached += 1;
                    self.new_goal(cfg, rng, p, psi, body_length);
                }
            }
            TaskKind::Speed => {
                let u = [self.prev_psi.cos(), self.prev_psi.sin()];
                terms[0] = cfg.progress_weight * dot(step, u) * inv_l;
            }
        }
        terms[3] = -cfg.switch_weight * switched;
        self.prev_p = p;
        self.prev_psi = psi;
        terms
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A control step of 0.05 s.
    fn step(p: Vec2, psi: f64, switched: f64) -> ControlStep {
        ControlStep {
            p,
            psi,
            dt: 0.05,
            switched,
        }
    }

    #[test]
    fn straight_rewards_progress_along_the_target_and_punishes_deviation() {
        let cfg = TaskConfig::default();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(1);
        let mut ts = TaskState::reset(&cfg, &mut rng, [0.0, 0.0], 0.0, 0.1);
        let t = ts.reward(&cfg, &mut rng, &step([0.01, 0.0], 0.0, 0.0), 0.1);
        assert!((t[0] - 0.1).abs() < 1e-12 && t[1] == 0.0 && t[2] == 0.0);
        let t = ts.reward(&cfg, &mut rng, &step([0.01, 0.02], 0.5, 0.25), 0.1);
        assert_eq!(t[0], 0.0);
        assert!((t[1] + 0.5 * 0.2 * 0.05).abs() < 1e-12);
        assert!((t[2] + 0.5 * (1.0 - 0.5f64.cos()) * 0.05).abs() < 1e-12);
        assert!((t[3] + 0.002 * 0.25).abs() < 1e-15);
        let v = ts.view(TaskKind::Straight, [0.01, 0.02], 0.5);
        assert!((v.lateral_offset - 0.02).abs() < 1e-15 && (v.heading_error + 0.5).abs() < 1e-15);
    }

    #[test]
    fn goal_is_reached_and_replaced() {
        let cfg = TaskConfig {
            kind: TaskKind::Goal,
            ..Default::default()
        };
        let mut rng = rand_pcg::Pcg64::seed_from_u64(2);
        let mut ts = TaskState::reset(&cfg, &mut rng, [0.0, 0.0], 0.0, 0.1);
        let g = ts.goal;
        let d0 = (g[0] * g[0] + g[1] * g[1]).sqrt();
        assert!((0.3..=0.8).contains(&d0), "{d0}");
        let t = ts.reward(&cfg, &mut rng, &step(g, 0.0, 0.0), 0.1);
        assert_eq!(t[4], 10.0);
        assert!((t[0] - d0 / 0.1).abs() < 1e-9);
        assert_eq!(ts.goals_reached, 1);
        assert_ne!(ts.goal, g);
    }
}
