//! The reinforcement-learning environment: scenes ([`scene`]: what an environment
//! simulates, parsed from TOML), tasks and rewards ([`task`]) and the batch of
//! environments stepped together ([`batch`]).

pub mod batch;
pub mod observe;
pub mod randomise;
pub mod scene;
pub mod task;
