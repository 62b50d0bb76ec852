//! Simulation: one snake stepped in time ([`simulator`]), recorded rollouts
//! ([`rollout`], one or many in parallel) and the periodic steady state of a
//! periodic gait ([`periodic`]).

pub mod periodic;
pub mod rollout;
pub mod simulator;

pub use rollout::{
    rollout, rollout_many, rollout_many_until, rollout_models, rollout_models_until, rollout_until, validate_options,
    RolloutOptions, Trajectory,
};
pub use simulator::{Drive, Observation, Simulator, StateObservation, BDF2_MAX_RATIO, EVENT_TOL};
