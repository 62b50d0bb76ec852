//! The model: what a snake is, immutable once built. Parameters and their
//! validation ([`params`]), kinematics ([`geometry`]), the friction laws
//! ([`friction`]), the ground ([`ground`]: friction patches) and the actuators
//! with their gaits ([`actuator`]: valves, chamber pressures, curvatures).

pub mod actuator;
pub mod friction;
pub mod geometry;
pub mod ground;
pub mod params;
