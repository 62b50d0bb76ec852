//! The solvers: the body dynamics ([`dynamics`]: Newton-Euler right-hand side and
//! the implicit velocity step), the time integrators ([`integrators`]) and the exact
//! Coulomb velocity problem of the implicit step ([`contact`]).

pub mod contact;
pub mod dynamics;
pub mod integrators;
