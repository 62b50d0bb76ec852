//! The model: what a snake is, immutable once built. Parameters and their
//! validation ([`params`]), the fields by name ([`fields`]), kinematics ([`geometry`]), the friction laws
//! ([`friction`]), the ground ([`ground`]: friction patches) and the actuators
//! ([`actuator`]: valves, chamber pressures, curvatures) and the gaits that
//! drive them ([`gaits`]).

pub mod actuator;
pub mod fields;
pub mod friction;
pub mod gaits;
pub mod geometry;
pub mod ground;
pub mod params;
