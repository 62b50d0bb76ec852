//! Helpers shared by the integration tests.

use softsnake::{rollout, Drive, Model, RolloutOptions, Solver, Trajectory};

/// A rollout that must succeed.
pub fn run(m: &Model, drive: Drive, duration: f64, dt: f64, solver: Solver, record_dt: f64) -> Trajectory {
    rollout(
        m,
        drive,
        &RolloutOptions {
            duration,
            dt,
            solver,
            record_dt,
        },
    )
    .unwrap()
}

/// dopri5 at tolerances where its error is far below every test's.
pub const TIGHT: Solver = Solver::Dopri5 {
    rtol: 1e-10,
    atol: 1e-13,
};
