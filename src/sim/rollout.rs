//! Rollouts: one snake from rest, recorded at fixed intervals, and many of them
//! in parallel ([`rollout_many`], [`rollout_models`]).

use crate::error::{check_positive, check_range, Result, SnakeError};
use crate::model::geometry::Vec2;
use crate::model::params::Model;
use crate::parallel::rollout_pool;
use crate::sim::simulator::{Drive, Simulator};
use crate::solver::integrators::Solver;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// Options of [`rollout`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutOptions {
    /// Simulated time, s.
    pub duration: f64,
    /// Step (fixed-step solvers) or largest step (dopri5), s.
    pub dt: f64,
    /// Solver.
    pub solver: Solver,
    /// Interval between records, s.
    pub record_dt: f64,
}

/// A recorded trajectory, row-major arrays of `T` records.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    /// Number of links N.
    pub n_links: usize,
    /// Record times, s (T).
    pub t: Vec<f64>,
    /// CoM, m (T x 2).
    pub com: Vec<Vec2>,
    /// CoM velocity, m/s (T x 2).
    pub com_vel: Vec<Vec2>,
    /// Heading (mean link angle, unwrapped), rad (T).
    pub heading: Vec<f64>,
    /// Heading rate, rad/s (T).
    pub heading_rate: Vec<f64>,
    /// Link angles, rad (T x N).
    pub theta: Vec<f64>,
    /// Segment curvatures, 1/m (T x (N-1)).
    pub kappa: Vec<f64>,
    /// Link centres, m (T x N x 2).
    pub links: Vec<Vec2>,
    /// Kinetic energy, J (T).
    pub kinetic_energy: Vec<f64>,
    /// Angular momentum about the CoM, kg m^2/s (T).
    pub angular_momentum: Vec<f64>,
    /// Steps taken.
    pub steps: u64,
    /// Right-hand-side evaluations (explicit solvers).
    pub rhs_evals: u64,
    /// Implicit steps whose exact Coulomb solve could not be certified (0 in practice).
    pub contact_uncertified: u64,
}

impl Trajectory {
    /// An empty trajectory with room for `n_rec` records of `n_links` links, all of
    /// it reserved before the run: records that do not fit in memory are refused
    /// by name at the start, never an abort at the record that does not fit.
    fn reserved(n_links: usize, n_rec: usize, record_dt: f64) -> Result<Self> {
        let mut tr = Trajectory {
            n_links,
            ..Default::default()
        };
        let refuse = |_| {
            SnakeError::invalid(
                "record_dt",
                record_dt,
                format!("records that fit in memory: {n_rec} records of {n_links} links could not be allocated"),
            )
        };
        let n_seg = n_links.saturating_sub(1);
        for (v, k) in [(&mut tr.t, 1), (&mut tr.heading, 1), (&mut tr.heading_rate, 1)] {
            v.try_reserve_exact(n_rec * k).map_err(refuse)?;
        }
        for (v, k) in [(&mut tr.theta, n_links), (&mut tr.kappa, n_seg)] {
            v.try_reserve_exact(n_rec * k).map_err(refuse)?;
        }
        for v in [&mut tr.kinetic_energy, &mut tr.angular_momentum] {
            v.try_reserve_exact(n_rec).map_err(refuse)?;
        }
        for (v, k) in [(&mut tr.com, 1), (&mut tr.com_vel, 1), (&mut tr.links, n_links)] {
            v.try_reserve_exact(n_rec * k).map_err(refuse)?;
        }
        Ok(tr)
    }

    /// Appends the simulator's current record; a record that is not finite
    /// everywhere (a state that is, with rates or an energy that overflow) is
    /// a [`SnakeError::NonFinite`] failure, never a silent infinity.
    fn record(&mut self, sim: &mut Simulator) -> Result<()> {
        let (n_theta, n_kappa, n_links) = (self.theta.len(), self.kappa.len(), self.links.len());
        self.push(sim);
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        let last = self.t.len() - 1;
        let ok = finite(&[
            self.com[last][0],
            self.com[last][1],
            self.com_vel[last][0],
            self.com_vel[last][1],
            self.heading[last],
            self.heading_rate[last],
            self.kinetic_energy[last],
            self.angular_momentum[last],
        ]) && finite(&self.theta[n_theta..])
            && finite(&self.kappa[n_kappa..])
            && self.links[n_links..].iter().all(|p| finite(p));
        if ok {
            Ok(())
        } else {
            Err(SnakeError::NonFinite {
                t: sim.t(),
                step: sim.steps(),
            })
        }
    }

    fn push(&mut self, sim: &mut Simulator) {
        let t = sim.t();
        let o = sim.observe();
        self.t.push(t);
        self.com.push(o.com);
        self.com_vel.push(o.com_vel);
        self.heading.push(o.heading);
        self.heading_rate.push(o.heading_rate);
        self.theta.extend_from_slice(&o.shape.theta);
        self.kappa.extend_from_slice(o.kappa);
        self.links
            .extend(o.shape.rho.iter().map(|r| [o.com[0] + r[0], o.com[1] + r[1]]));
        self.kinetic_energy.push(o.kinetic_energy());
        self.angular_momentum.push(o.angular_momentum());
    }
}

/// Validates rollout options; the error names the argument.
pub fn validate_options(o: &RolloutOptions) -> Result<usize> {
    check_positive("duration", o.duration)?;
    check_range("duration", o.duration, 0.0, 1e6)?;
    check_positive("dt", o.dt)?;
    check_range("dt", o.dt, 0.0, 1.0)?;
    check_positive("record_dt", o.record_dt)?;
    let (whole, tail) = record_intervals(o);
    let n_rec = whole as f64 + 1.0 + f64::from(u8::from(tail));
    if n_rec > 1e7 {
        return Err(SnakeError::invalid(
            "record_dt",
            o.record_dt,
            format!(
                "at most 1e7 records: record_dt >= duration / 1e7 = {}",
                o.duration / 1e7
            ),
        ));
    }
    if o.duration / o.dt > 1e10 {
        return Err(SnakeError::invalid("dt", o.dt, "at most 1e10 steps per rollout"));
    }
    Ok(n_rec as usize)
}

/// The whole record intervals of a rollout (records at `k record_dt`, from
/// k = 0), and whether a last, shorter interval ends at `duration` (when the
/// duration is no whole number of intervals, to 1e-9 of one): a rollout always
/// ends exactly at its duration.
fn record_intervals(o: &RolloutOptions) -> (usize, bool) {
    let whole = (o.duration / o.record_dt + 1e-9).floor();
    let tail = o.duration - whole * o.record_dt > 1e-9 * o.record_dt;
    (whole as usize, tail)
}

/// Most memory a trajectory's records may take, bytes.
pub const MAX_RECORD_BYTES: f64 = 4.0 * (1u64 << 30) as f64;

/// Refuses, by naming `record_dt`, a rollout whose records would not fit in
/// [`MAX_RECORD_BYTES`]: `(9 + 4 N)` values of 8 bytes per record.
fn check_record_memory(n_rec: usize, n_links: usize, o: &RolloutOptions) -> Result<()> {
    let per_record = (9 + 4 * n_links) as f64 * 8.0;
    let bytes = n_rec as f64 * per_record;
    if bytes > MAX_RECORD_BYTES {
        let min_dt = o.duration * per_record / MAX_RECORD_BYTES;
        return Err(SnakeError::invalid(
            "record_dt",
            o.record_dt,
            format!(
                "records of at most 4 GiB: {n_rec} records of {n_links} links take {:.1} GiB; record_dt >= {min_dt:.3e} s",
                bytes / (1u64 << 30) as f64
            ),
        ));
    }
    Ok(())
}

/// Simulates one snake from rest and records every `record_dt` (from t = 0),
/// and at `duration` when that is no whole number of record intervals.
pub fn rollout(model: &Model, drive: Drive, opts: &RolloutOptions) -> Result<Trajectory> {
    rollout_until(model, drive, opts, None)
}

/// [`rollout`] that another thread can stop by setting `stop`: it then returns
/// [`SnakeError::Interrupted`] within about a thousand steps.
pub fn rollout_until(
    model: &Model,
    drive: Drive,
    opts: &RolloutOptions,
    stop: Option<Arc<AtomicBool>>,
) -> Result<Trajectory> {
    let n_rec = validate_options(opts)?;
    check_record_memory(n_rec, model.n_links(), opts)?;
    let mut sim = Simulator::new(model.clone(), drive, opts.solver)?;
    sim.set_stop(stop);
    let mut traj = Trajectory::reserved(model.n_links(), n_rec, opts.record_dt)?;
    traj.record(&mut sim)?;
    let (whole, tail) = record_intervals(opts);
    for r in 1..=whole {
        let t_r = r as f64 * opts.record_dt;
        sim.advance(t_r, opts.dt)?;
        traj.record(&mut sim)?;
    }
    if tail {
        sim.advance(opts.duration, opts.dt)?;
        traj.record(&mut sim)?;
    }
    traj.steps = sim.steps();
    traj.rhs_evals = sim.rhs_evals();
    traj.contact_uncertified = sim.uncertified_contact_steps();
    Ok(traj)
}

/// Many rollouts of one model with different drives, in parallel on a thread
/// pool of its own (`num_threads`; None: all cores; a fresh pool per call, so it
/// is safe after `fork`). Each rollout is independent, so the results equal
/// those of [`rollout`] one at a time, bit for bit, for any thread count. The
/// Fig. 17 sweep is one call.
pub fn rollout_many(
    model: &Model,
    drives: Vec<Drive>,
    opts: &RolloutOptions,
    num_threads: Option<usize>,
) -> Result<Vec<Result<Trajectory>>> {
    rollout_many_until(model, drives, opts, num_threads, None)
}

/// [`rollout_many`] that another thread can stop by setting `stop` (every
/// rollout still running returns [`SnakeError::Interrupted`]).
pub fn rollout_many_until(
    model: &Model,
    drives: Vec<Drive>,
    opts: &RolloutOptions,
    num_threads: Option<usize>,
    stop: Option<Arc<AtomicBool>>,
) -> Result<Vec<Result<Trajectory>>> {
    use rayon::prelude::*;
    validate_options(opts)?;
    let pool = rollout_pool(num_threads)?;
    Ok(pool.install(|| {
        drives
            .into_par_iter()
            .map(|d| rollout_until(model, d, opts, stop.clone()))
            .collect()
    }))
}

/// Many rollouts of one drive with different models (the candidates of a
/// parameter fit), in parallel on a pool of their own like [`rollout_many`]; the
/// results equal those of [`rollout`] one at a time, bit for bit, for any
/// thread count.
pub fn rollout_models(
    models: &[Model],
    drive: &Drive,
    opts: &RolloutOptions,
    num_threads: Option<usize>,
) -> Result<Vec<Result<Trajectory>>> {
    rollout_models_until(models, drive, opts, num_threads, None)
}

/// [`rollout_models`] that another thread can stop by setting `stop`.
pub fn rollout_models_until(
    models: &[Model],
    drive: &Drive,
    opts: &RolloutOptions,
    num_threads: Option<usize>,
    stop: Option<Arc<AtomicBool>>,
) -> Result<Vec<Result<Trajectory>>> {
    use rayon::prelude::*;
    validate_options(opts)?;
    let pool = rollout_pool(num_threads)?;
    Ok(pool.install(|| {
        models
            .par_iter()
            .map(|m| rollout_until(m, drive.clone(), opts, stop.clone()))
            .collect()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::params::SnakeModel;
    use crate::Serpentine;

    #[test]
    fn a_record_that_overflows_is_a_failure_never_a_silent_infinity() {
        // a finite state whose kinetic energy m v^2 / 2 overflows
        let model = Model::new(SnakeModel::paper_simulation()).unwrap();
        let mut sim = Simulator::new(model, Drive::Curvature(Serpentine::paper()), Solver::Implicit).unwrap();
        let mut traj = Trajectory::default();
        traj.record(&mut sim).unwrap();
        sim.set_velocity([1e160, 0.0], 0.0).unwrap();
        let e = traj.record(&mut sim).unwrap_err();
        assert!(matches!(e, SnakeError::NonFinite { .. }), "{e:?}");
    }
}
