//! The reinforcement-learning environment: actions ([`actions`]: checked once,
//! there), scenes ([`scene`]: what an
//! environment simulates, parsed from TOML), the registered environments' scenes
//! ([`presets`]), tasks and rewards ([`task`]), the observation ([`observe`]),
//! domain randomisation ([`randomise`]) and the batch of environments stepped
//! together ([`batch`]).

pub mod actions;
pub mod batch;
pub mod observe;
pub mod presets;
pub mod randomise;
pub mod scene;
pub mod task;
