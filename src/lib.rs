//! # softsnake
//!
//! A fast, accurate simulator of the pressure-operated soft robotic snake of
//! Luo, Agheli & Onal, "Theoretical Modeling and Experimental Analysis of a
//! Pressure-Operated Soft Robotic Snake", Soft Robotics 1(2), 2014.
//!
//! The physics core is pure Rust (no Python needed to build or test it); the
//! optional `python` feature adds the pyo3 bindings of the `softsnake` package.
//!
//! Stages, one module each: [`params`] (the immutable model), [`geometry`]
//! (kinematics, Algorithms 1-2), [`friction`], [`actuator`] (valves, pressures,
//! gaits), [`dynamics`] (Newton-Euler body dynamics, the implicit velocity step),
//! [`contact`] (the exact Coulomb velocity problem), [`integrators`], and
//! [`sim`] (stepping one snake, rollouts).
//!
//! ```
//! use softsnake::{rollout, Drive, Model, RolloutOptions, Serpentine, SnakeModel, Solver};
//!
//! let model = Model::new(SnakeModel::paper_simulation()).unwrap();
//! let opts = RolloutOptions { duration: 6.0, dt: 1e-3, solver: Solver::Implicit, record_dt: 0.1 };
//! let traj = rollout(&model, Drive::Curvature(Serpentine::paper()), &opts).unwrap();
//! assert_eq!(traj.t.len(), 61);
//! assert!(traj.com[60][0] > 0.1); // head first, along +x
//! ```

pub mod env;
pub mod error;
pub mod model;
mod parallel;
pub mod sim;
pub mod solver;

#[cfg(feature = "python")]
mod python;

pub use error::{Result, SnakeError};
pub use model::gaits::{Serpentine, SquareWaveValves, ValveSchedule};
pub use model::params::{ActuatorKind, ActuatorParams, FrictionLaw, Model, SegmentVariation, SnakeModel};
pub use sim::periodic::{periodic_gait, periodic_many, PeriodicGait, PeriodicOptions};
pub use sim::{
    rollout, rollout_many, rollout_models, Drive, Observation, RolloutOptions, Simulator, StateObservation, Trajectory,
};
pub use solver::integrators::Solver;
