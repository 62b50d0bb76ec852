//! The periodic steady state of a periodic gait, and its speed.
//!
//! A gait that repeats with period `T` (the square-wave valve gait, `T = 1/f`; the
//! prescribed serpentine of Eq. 21, `T = 2 pi / omega`) drives the chamber pressures
//! and curvatures towards a periodic orbit; their start-up transient decays like
//! `exp(-t / tau)` with the actuator time constants (Eq. 22). On a uniform ground the
//! pose never enters the dynamics: friction (Eq. 5) depends on the link velocities in
//! the body's own frame. So once the state in the body frame (CoM velocity rotated by
//! `-psi`, heading rate, actuator states) repeats from one period to the next, every
//! later period moves the snake by the same rigid motion: a CoM displacement `d` in
//! the body frame and a heading change `dpsi`. The gait's speed is then `|d| / T`
//! (the paper's Fig. 17 quantity), and a 30 s rollout adds nothing to it but cost.
//!
//! [`periodic_gait`] starts the actuators on their periodic orbit (they do not feel
//! the body, and their period map is affine), the body at rest, and stops at the
//! first time the state equals the one a period earlier to a relative tolerance
//! `tol`; the speed's error from stopping there is of the order of `tol` times the
//! ratio of the shape's velocities to the CoM speed. The discrete solution is
//! periodic as well (the step pattern between valve switches repeats every period),
//! so what is compared is the solver's own orbit, not an approximation of it.

use crate::error::{check_positive, check_range, Result, SnakeError};
use crate::model::params::Model;
use crate::sim::{Drive, Simulator};
use crate::solver::dynamics::idx;
use crate::solver::integrators::Solver;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Options of [`periodic_gait`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodicOptions {
    /// Step (fixed-step solvers, the implicit one) or largest step (dopri5), s.
    pub dt: f64,
    /// Solver.
    pub solver: Solver,
    /// Relative tolerance of the state's repeat over one period.
    pub tol: f64,
    /// Simulated time after which the search gives up (`converged = false`), s.
    pub max_duration: f64,
}

impl Default for PeriodicOptions {
    fn default() -> Self {
        PeriodicOptions {
            dt: 5e-3,
            solver: Solver::Implicit,
            tol: 1e-7,
            max_duration: 60.0,
        }
    }
}

/// The steady motion of a periodic gait found by [`periodic_gait`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PeriodicGait {
    /// Gait period T, s.
    pub period: f64,
    /// CoM displacement over the last period (the one that ends at `duration`), in
    /// the world frame, m.
    pub displacement: [f64; 2],
    /// The same displacement in the body frame at the period's start (x: the
    /// heading at that time), m.
    pub displacement_body: [f64; 2],
    /// Heading change over the last period, rad.
    pub rotation: f64,
    /// Mean CoM speed over the last period, `|displacement| / T`, m/s.
    pub speed: f64,
    /// Simulated time, s.
    pub duration: f64,
    /// `true` when the state repeated to `tol` before `max_duration`.
    pub converged: bool,
    /// Largest relative change of the body-frame state over the last period.
    pub residual: f64,
    /// Steps taken.
    pub steps: u64,
}

/// The period of a periodic drive, s.
pub fn drive_period(drive: &Drive) -> Result<f64> {
    match drive {
        Drive::SquareWave(g) => Ok(1.0 / g.frequency),
        Drive::Curvature(s) => Ok(std::f64::consts::TAU / s.omega),
        _ => Err(SnakeError::invalid(
            "gait",
            "a held or scheduled valve drive",
            "a periodic gait: a square-wave valve gait or a prescribed serpentine",
        )),
    }
}

/// Validates [`PeriodicOptions`]; the error names the field.
pub fn validate_periodic_options(o: &PeriodicOptions) -> Result<()> {
    check_positive("dt", o.dt)?;
    check_range("dt", o.dt, 0.0, 1.0)?;
    check_positive("tol", o.tol)?;
    check_range("tol", o.tol, 1e-15, 0.1)?;
    check_positive("max_duration", o.max_duration)?;
    check_range("max_duration", o.max_duration, 0.0, 1e6)?;
    if o.max_duration / o.dt > 1e10 {
        return Err(SnakeError::invalid(
            "dt",
            o.dt,
            "at most 1e10 steps: dt >= max_duration / 1e10",
        ));
    }
    Ok(())
}

/// The body-frame state: CoM velocity rotated by `-psi` and heading rate (scaled by
/// the body length to a velocity), then the actuator states.
fn body_frame(y: &[f64], length: f64, out: &mut Vec<f64>) {
    let (s, c) = y[idx::PSI].sin_cos();
    out.clear();
    out.push(c * y[idx::VX] + s * y[idx::VY]);
    out.push(-s * y[idx::VX] + c * y[idx::VY]);
    out.push(length * y[idx::PSI_DOT]);
    out.extend_from_slice(&y[idx::BODY..]);
}

/// Largest change between two body-frame states relative to the scale of its
/// group: velocities (CoM velocity and `length * psi_dot`), chamber pressures,
/// curvatures (actuator layout: `[p_left, p_right, kappa]` per segment).
fn relative_change(a: &[f64], b: &[f64]) -> f64 {
    let group = |i: usize| -> usize {
        if i < 3 {
            0
        } else if (i - 3) % 3 == 2 {
            2
        } else {
            1
        }
    };
    let mut scale = [0.0f64; 3];
    let mut diff = [0.0f64; 3];
    for (i, (&x, &z)) in a.iter().zip(b).enumerate() {
        let g = group(i);
        scale[g] = scale[g].max(x.abs()).max(z.abs());
        diff[g] = diff[g].max((x - z).abs());
    }
    let mut r = 0.0f64;
    for g in 0..3 {
        if diff[g] > 0.0 {
            r = r.max(diff[g] / scale[g]);
        }
    }
    r
}

/// The phases in `(0, T]` at which [`periodic_gait`] compares the state with the
/// one a period earlier: the valve switches of a square-wave gait (the steps are
/// cut there anyway), eight equal phases for a prescribed serpentine.
fn check_phases(drive: &Drive, n_links: usize, period: f64) -> Vec<f64> {
    let mut phases = Vec::new();
    if let Drive::SquareWave(g) = drive {
        let mut t = 0.0;
        loop {
            t = g.next_switch(n_links, t);
            if t >= period * (1.0 - 1e-12) || phases.len() >= 4 * n_links {
                break;
            }
            phases.push(t);
        }
    } else {
        phases.extend((1..8).map(|i| i as f64 * period / 8.0));
    }
    phases.push(period);
    phases
}

/// Puts the actuators (chamber pressures, curvatures) of a simulator at rest at
/// t = 0 on their periodic orbit. They do not feel the body, and the implicit
/// solver's exponential actuator step is affine in them with the slopes
/// `exp(-T / tau1)` (pressures) and `exp(-T / tau2)` (curvatures) over a period
/// (Eq. 22's two time constants), so two periods of actuator-only steps give the
/// fixed point: the pressures' from one period from zero, then the curvatures'
/// from one period that starts at those pressures.
pub fn start_on_actuator_orbit(sim: &mut Simulator, period: f64, dt: f64) -> Result<()> {
    let model = sim.model().clone();
    let x0 = sim.actuator_state().to_vec();
    if x0.is_empty() {
        return Ok(());
    }
    sim.advance_actuators(period, dt)?;
    let mut x = sim.actuator_state().to_vec();
    for j in 0..model.n_segments() {
        let e1 = (-period / model.seg_tau1[j]).exp();
        for c in 0..2 {
            x[3 * j + c] = (x[3 * j + c] - e1 * x0[3 * j + c]) / (1.0 - e1);
        }
        x[3 * j + 2] = x0[3 * j + 2];
    }
    sim.reset();
    sim.set_actuator_state(&x)?;
    sim.advance_actuators(period, dt)?;
    let x1 = sim.actuator_state();
    for j in 0..model.n_segments() {
        let e2 = (-period / model.seg_tau2[j]).exp();
        x[3 * j + 2] = (x1[3 * j + 2] - e2 * x[3 * j + 2]) / (1.0 - e2);
    }
    sim.reset();
    sim.set_actuator_state(&x)
}

/// Simulates a periodic gait until its state in the body frame repeats (module
/// doc) and returns the steady motion of the last period.
///
/// With the implicit solver the actuators start on their periodic orbit
/// ([`start_on_actuator_orbit`]) and the body at rest; its transient lasts a few
/// inertial times `eps / (mu g)`, so the state usually repeats at the first
/// comparison, a fraction of a period after the first period. The state is
/// compared with the one a period earlier at several phases per period (the
/// valve switches); the other solvers start from rest.
pub fn periodic_gait(model: &Model, drive: Drive, opts: &PeriodicOptions) -> Result<PeriodicGait> {
    periodic_gait_until(model, drive, opts, None)
}

/// [`periodic_gait`] that another thread can stop by setting `stop`: it then
/// returns [`SnakeError::Interrupted`] within about a thousand steps.
pub fn periodic_gait_until(
    model: &Model,
    drive: Drive,
    opts: &PeriodicOptions,
    stop: Option<Arc<AtomicBool>>,
) -> Result<PeriodicGait> {
    validate_periodic_options(opts)?;
    let period = drive_period(&drive)?;
    let length = model.spec().body_length();
    let phases = check_phases(&drive, model.n_links(), period);
    if opts.max_duration < period + phases[0] {
        return Err(SnakeError::invalid(
            "max_duration",
            opts.max_duration,
            format!(
                ">= {} s: a period ({period} s) and the first check phase ({} s)",
                period + phases[0],
                phases[0]
            ),
        ));
    }
    let mut sim = Simulator::new(model.clone(), drive, opts.solver)?;
    sim.set_stop(stop);
    if opts.solver == Solver::Implicit {
        start_on_actuator_orbit(&mut sim, period, opts.dt)?;
    }
    // the state, CoM and heading at each check phase of the previous period
    let mut ring: Vec<(Vec<f64>, [f64; 3])> = Vec::with_capacity(phases.len());
    let mut cur = Vec::new();
    let mut out = PeriodicGait {
        period,
        ..Default::default()
    };
    for k in 0u64.. {
        for (i, &phase) in phases.iter().enumerate() {
            let t_c = k as f64 * period + phase;
            if t_c > opts.max_duration * (1.0 + 1e-12) {
                return Ok(out);
            }
            sim.advance(t_c, opts.dt)?;
            let y = sim.state();
            let pose = [y[idx::PX], y[idx::PY], y[idx::PSI]];
            body_frame(y, length, &mut cur);
            if k > 0 {
                let (prev, p0) = &ring[i];
                let d = [pose[0] - p0[0], pose[1] - p0[1]];
                let (s, c) = p0[2].sin_cos();
                out.displacement = d;
                out.displacement_body = [c * d[0] + s * d[1], -s * d[0] + c * d[1]];
                out.rotation = pose[2] - p0[2];
                out.speed = d[0].hypot(d[1]) / period;
                out.duration = t_c;
                out.residual = relative_change(prev, &cur);
                out.steps = sim.steps();
                if out.residual <= opts.tol {
                    out.converged = true;
                    return Ok(out);
                }
                ring[i].0.clone_from(&cur);
                ring[i].1 = pose;
            } else {
                ring.push((cur.clone(), pose));
            }
        }
    }
    Ok(out)
}

/// [`periodic_gait`] for many drives of one model in parallel, on a pool of its own
/// like [`crate::sim::rollout_many`]; each result equals the one-at-a-time result bit
/// for bit, for any thread count.
pub fn periodic_many(
    model: &Model,
    drives: Vec<Drive>,
    opts: &PeriodicOptions,
    num_threads: Option<usize>,
) -> Result<Vec<Result<PeriodicGait>>> {
    periodic_many_until(model, drives, opts, num_threads, None)
}

/// [`periodic_many`] that another thread can stop by setting `stop` (every gait
/// still running returns [`SnakeError::Interrupted`]).
pub fn periodic_many_until(
    model: &Model,
    drives: Vec<Drive>,
    opts: &PeriodicOptions,
    num_threads: Option<usize>,
    stop: Option<Arc<AtomicBool>>,
) -> Result<Vec<Result<PeriodicGait>>> {
    use rayon::prelude::*;
    validate_periodic_options(opts)?;
    let pool = crate::parallel::rollout_pool(num_threads)?;
    Ok(pool.install(|| {
        drives
            .into_par_iter()
            .map(|d| periodic_gait_until(model, d, opts, stop.clone()))
            .collect()
    }))
}
