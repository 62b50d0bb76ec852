//! One snake in time: the mutable state, its preallocated workspace, the drive
//! (a prescribed gait or valves), and the stepping loop for every solver.

use crate::error::{check_positive, check_range, Result, SnakeError};
use crate::model::actuator::{
    actuator_curvatures, actuator_rates, compliant_moments, compliant_pressure_rates, ActuatorDecay,
    ACT_STATE_PER_SEGMENT,
};
use crate::model::gaits::{Serpentine, SquareWaveValves, ValveSchedule};
use crate::model::geometry::{CurvatureBuffers, Shape, Vec2};
use crate::model::ground::{Ground, NoGround};
use crate::model::params::{FrictionLaw, Model};
use crate::solver::dynamics::{
    angular_momentum, angular_momentum_parts, body_rhs, compliant_implicit_velocity, compliant_rhs, idx,
    implicit_velocity, kinetic_energy, CompliantStepInput, CompliantStepWorkspace, CompliantWorkspace,
    ImplicitWorkspace, VelocityStepInput,
};
use crate::solver::integrators::{dopri5_integrate, euler_step, rk4_step, Dopri5Control, OdeBuffers, Solver};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// What moves the segments.
#[derive(Debug, Clone, PartialEq)]
pub enum Drive {
    /// Prescribed curvatures (Eq. 21): no actuator state.
    Curvature(Serpentine),
    /// Open-loop square-wave valve gait through the actuator dynamics (Eq. 22).
    SquareWave(SquareWaveValves),
    /// Valves held at the states set with [`Simulator::set_valves`], supply
    /// pressure in psi (a controller changes them between calls to `advance`).
    HeldValves {
        /// Supply pressure, psi.
        pressure: f64,
    },
    /// A known valve schedule replayed through the actuator dynamics (Eq. 22).
    Schedule(ValveSchedule),
}

impl Drive {
    fn has_actuators(&self) -> bool {
        !matches!(self, Drive::Curvature(_))
    }
    fn validate(&self, model: &Model) -> Result<()> {
        match self {
            Drive::Curvature(g) => g.validate(model),
            Drive::SquareWave(g) => g.validate(model),
            Drive::HeldValves { pressure } => check_range("pressure", *pressure, 0.0, model.spec().actuator.p_max),
            Drive::Schedule(s) => s.validate(model),
        }
    }
}

/// Evaluates the right-hand side; kept apart from the ODE buffers so the
/// integrators can borrow both.
#[derive(Debug, Clone)]
struct Rhs {
    /// Friction patches, if the scene has any.
    ground: Option<Ground>,
    shape: Shape,
    /// The curvature jets the drive produced last.
    curv: CurvatureBuffers,
    valves: Vec<f64>,
    pressure: f64,
    /// The buffers of a compliant model's right-hand side (None: kinematic).
    compliant: Option<CompliantWorkspace>,
}

impl Rhs {
    #[inline]
    fn jets(&mut self, model: &Model, drive: &Drive, t: f64, y: &[f64], dy: &mut [f64]) {
        match drive {
            Drive::Curvature(g) => self.curvature_eval(g, model, t),
            _ if self.compliant.is_some() => self.compliant_curvatures(model, y),
            _ => actuator_rates(
                model,
                &y[idx::BODY..],
                &self.valves,
                self.pressure,
                &mut dy[idx::BODY..],
                &mut self.curv,
            ),
        }
    }

    /// Curvatures and their rates only (`kdd` is left as it is).
    fn curvature_jets(&mut self, model: &Model, drive: &Drive, t: f64, y: &[f64]) {
        match drive {
            Drive::Curvature(g) => self.curvature_eval(g, model, t),
            _ if self.compliant.is_some() => self.compliant_curvatures(model, y),
            _ => actuator_curvatures(model, &y[idx::BODY..], &mut self.curv.kappa, &mut self.curv.kappa_dot),
        }
    }

    /// A compliant model's curvatures and their rates: states (the curvature
    /// accelerations stay those of the last evaluation).
    fn compliant_curvatures(&mut self, model: &Model, y: &[f64]) {
        let n_seg = model.n_segments();
        let (act, kdot) = y[idx::BODY..].split_at(ACT_STATE_PER_SEGMENT * n_seg);
        for j in 0..n_seg {
            self.curv.kappa[j] = act[ACT_STATE_PER_SEGMENT * j + 2];
        }
        self.curv.kappa_dot.copy_from_slice(kdot);
    }

    /// The prescribed curvature jets at `t`.
    #[inline]
    fn curvature_eval(&mut self, gait: &Serpentine, model: &Model, t: f64) {
        let c = &mut self.curv;
        gait.eval(model.n_links(), t, &mut c.kappa, &mut c.kappa_dot, &mut c.kappa_ddot);
    }

    /// The right-hand side of a compliant model (docs/model.md section 8.1): the
    /// chamber pressures, then the body and the curvatures by [`compliant_rhs`].
    fn compliant_eval(&mut self, model: &Model, y: &[f64], dy: &mut [f64]) {
        let n_seg = model.n_segments();
        let Some(ws) = self.compliant.as_mut() else {
            return;
        };
        let (dbody, drest) = dy.split_at_mut(idx::BODY);
        let (dact, dkdot) = drest.split_at_mut(ACT_STATE_PER_SEGMENT * n_seg);
        let (act, kdot) = y[idx::BODY..].split_at(ACT_STATE_PER_SEGMENT * n_seg);
        compliant_pressure_rates(model, act, &self.valves, self.pressure, dact, &mut ws.moment);
        let c = &mut self.curv;
        for j in 0..n_seg {
            c.kappa[j] = act[ACT_STATE_PER_SEGMENT * j + 2];
            dact[ACT_STATE_PER_SEGMENT * j + 2] = kdot[j];
        }
        c.kappa_dot.copy_from_slice(kdot);
        match &self.ground {
            None => compliant_rhs(model, &NoGround, &mut self.shape, ws, &c.kappa, kdot, y, dbody, dkdot),
            Some(g) => compliant_rhs(model, g, &mut self.shape, ws, &c.kappa, kdot, y, dbody, dkdot),
        }
        c.kappa_ddot.copy_from_slice(dkdot);
    }

    #[inline]
    fn eval(&mut self, model: &Model, drive: &Drive, t: f64, y: &[f64], dy: &mut [f64]) {
        if self.compliant.is_some() {
            return self.compliant_eval(model, y, dy);
        }
        self.jets(model, drive, t, y, dy);
        match &self.ground {
            None => body_rhs(model, &NoGround, &mut self.shape, &self.curv.jets(), y, dy),
            Some(g) => body_rhs(model, g, &mut self.shape, &self.curv.jets(), y, dy),
        }
    }
}

/// One simulated snake.
#[derive(Debug, Clone)]
pub struct Simulator {
    model: Model,
    drive: Drive,
    solver: Solver,
    /// Time, s.
    t: f64,
    /// State: `[px, py, psi, vx, vy, psi_dot]` then `[p_left, p_right, kappa]` per
    /// segment when the drive has actuators (see [`idx`]).
    y: Vec<f64>,
    rhs: Rhs,
    ode: OdeBuffers,
    implicit: ImplicitSolverState,
    dscratch: Vec<f64>,
    /// The valves before a stretch's, to tell a switch.
    valve_scratch: Vec<f64>,
    /// `rhs.curv.kappa`, `rhs.curv.kappa_dot` hold the curvature jets of the current state (the
    /// implicit step leaves those of its end point there).
    jets_current: bool,
    steps: u64,
    /// Set by another thread to stop a long `advance` (checked every 1024 steps).
    stop: Option<Arc<AtomicBool>>,
}

/// Fixed steps between two looks at the stop flag.
const STOP_CHECK_EVERY: u64 = 1024;

impl Simulator {
    /// A snake at rest in the gait's shape at t = 0: CoM at the origin, heading 0,
    /// CoM velocity 0, heading rate 0. Valve drives start vented, each segment at
    /// its zero-pressure curvature (its offset).
    pub fn new(model: Model, drive: Drive, solver: Solver) -> Result<Self> {
        drive.validate(&model)?;
        if solver.is_explicit() && model.spec().friction == FrictionLaw::Coulomb {
            return Err(SnakeError::Unsupported(format!(
                "friction = \"coulomb\" is the set-valued law: the explicit solver \"{}\" would chatter at every \
                 stick-slip transition; use solver = \"implicit\", or friction = \"tanh\" with friction_eps",
                solver.name()
            )));
        }
        let compliant = model.is_compliant();
        if compliant {
            check_compliant(&drive, solver, model.spec().friction)?;
        }
        let n = model.n_links();
        let n_seg = n - 1;
        let dim = idx::BODY
            + if drive.has_actuators() {
                ACT_STATE_PER_SEGMENT * n_seg
            } else {
                0
            }
            + if compliant { n_seg } else { 0 };
        let mut y = vec![0.0; dim];
        if drive.has_actuators() {
            for j in 0..n_seg {
                y[idx::BODY + 3 * j + 2] = model.seg_offset[j];
            }
        }
        let pressure = match &drive {
            Drive::SquareWave(g) => g.pressure,
            Drive::HeldValves { pressure } => *pressure,
            Drive::Curvature(_) | Drive::Schedule(_) => 0.0,
        };
        Ok(Simulator {
            model,
            drive,
            solver,
            t: 0.0,
            y,
            rhs: Rhs {
                ground: None,
                shape: Shape::new(n),
                curv: CurvatureBuffers::new(n_seg),
                valves: vec![0.0; 2 * n_seg],
                pressure,
                compliant: compliant.then(|| CompliantWorkspace::new(n)),
            },
            ode: OdeBuffers::new(dim),
            implicit: ImplicitSolverState {
                ws: ImplicitWorkspace::new(n),
                decay: ActuatorDecay::default(),
                history: ImplicitHistory::default(),
                compliant: compliant.then(|| CompliantImplicit::new(n)),
            },
            dscratch: vec![0.0; dim],
            valve_scratch: vec![0.0; 2 * n_seg],
            jets_current: false,
            steps: 0,
            stop: None,
        })
    }

    /// Back to the initial state of [`Simulator::new`] (t = 0, at rest, valves
    /// closed), keeping the buffers.
    pub fn reset(&mut self) {
        self.t = 0.0;
        self.y.iter_mut().for_each(|v| *v = 0.0);
        if self.drive.has_actuators() {
            for j in 0..self.model.n_segments() {
                self.y[idx::BODY + 3 * j + 2] = self.model.seg_offset[j];
            }
        }
        self.rhs.valves.iter_mut().for_each(|v| *v = 0.0);
        self.ode.reset();
        self.implicit.history = ImplicitHistory::default();
        self.jets_current = false;
        self.steps = 0;
    }

    /// Replaces the model (same number of links) and resets.
    pub fn reset_with_model(&mut self, model: Model) -> Result<()> {
        if model.n_links() != self.model.n_links() {
            return Err(SnakeError::invalid(
                "n_links",
                model.n_links(),
                format!("the simulator's n_links = {}", self.model.n_links()),
            ));
        }
        self.drive.validate(&model)?;
        if model.is_compliant() != self.model.is_compliant() {
            return Err(SnakeError::invalid(
                "actuator",
                model.spec().actuator.kind.name(),
                format!(
                    "the simulator's actuator = \"{}\"",
                    self.model.spec().actuator.kind.name()
                ),
            ));
        }
        self.model = model;
        self.implicit.decay.invalidate();
        self.reset();
        Ok(())
    }

    /// External moments on the links (N m, counter-clockwise positive, one per
    /// link from the head), held until changed: a load the compliant segments
    /// feel (docs/model.md section 8.1). A kinematic model's curvatures do not
    /// feel loads, and it refuses them.
    pub fn set_link_moments(&mut self, moments: &[f64]) -> Result<()> {
        let n = self.model.n_links();
        let Some(ws) = self.rhs.compliant.as_mut() else {
            return Err(SnakeError::Unsupported(
                "link moments load the segments of a model with actuator = \"compliant\" only".into(),
            ));
        };
        if moments.len() != n {
            return Err(SnakeError::invalid(
                "link_moments",
                format!("{} values", moments.len()),
                format!("n_links = {n} values"),
            ));
        }
        for (i, &v) in moments.iter().enumerate() {
            crate::error::check_finite(&format!("link_moments[{i}]"), v)?;
        }
        ws.link_moment.copy_from_slice(moments);
        self.ode.invalidate();
        Ok(())
    }

    /// Puts friction patches under the snake (None: uniform ground).
    pub fn set_ground(&mut self, ground: Option<Ground>) {
        self.rhs.ground = ground;
        self.ode.invalidate();
    }

    /// Sets the body velocity: CoM velocity `v` (m/s) and heading rate (rad/s).
    pub fn set_velocity(&mut self, v: Vec2, psi_dot: f64) -> Result<()> {
        for (name, x) in [("v[0]", v[0]), ("v[1]", v[1]), ("psi_dot", psi_dot)] {
            crate::error::check_finite(name, x)?;
        }
        self.y[idx::VX] = v[0];
        self.y[idx::VY] = v[1];
        self.y[idx::PSI_DOT] = psi_dot;
        self.ode.invalidate();
        self.implicit.history = ImplicitHistory::default();
        Ok(())
    }

    /// Places the body: CoM `p` (m) and heading `psi` (rad); velocities unchanged.
    pub fn set_pose(&mut self, p: Vec2, psi: f64) {
        self.y[idx::PX] = p[0];
        self.y[idx::PY] = p[1];
        self.y[idx::PSI] = psi;
        self.ode.invalidate();
        self.implicit.history = ImplicitHistory::default();
    }

    /// Overwrites one state entry (a test hook to force a numerical failure).
    #[doc(hidden)]
    pub fn poke_state(&mut self, i: usize, value: f64) {
        self.y[i] = value;
        self.implicit.history = ImplicitHistory::default();
        self.jets_current = false;
    }

    /// Sets the valves without checking (the caller guarantees 2(N-1) values in [0, 1]).
    #[inline]
    pub(crate) fn set_valves_unchecked(&mut self, valves: &[f64]) {
        if self.rhs.valves != valves {
            self.rhs.valves.copy_from_slice(valves);
            self.ode.invalidate();
            self.implicit.history.switched = true;
        }
    }

    /// Time, s.
    pub fn t(&self) -> f64 {
        self.t
    }
    /// The state vector (see [`Simulator::new`] for its layout).
    pub fn state(&self) -> &[f64] {
        &self.y
    }
    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }
    /// Steps taken so far (accepted steps for dopri5).
    pub fn steps(&self) -> u64 {
        self.steps + self.ode.accepted
    }
    /// Right-hand-side evaluations so far (explicit solvers).
    pub fn rhs_evals(&self) -> u64 {
        self.ode.evals
    }
    /// Steps whose exact Coulomb solve could not be certified (should be 0).
    pub fn uncertified_contact_steps(&self) -> u64 {
        self.implicit.ws.uncertified
    }

    /// Sets the 2(N-1) valve states for a [`Drive::HeldValves`] snake (0 closed,
    /// 1 open; chamber `2 j` is segment j's left chamber, `2 j + 1` its right).
    pub fn set_valves(&mut self, valves: &[f64]) -> Result<()> {
        if valves.len() != self.rhs.valves.len() {
            return Err(SnakeError::invalid(
                "valves",
                format!("{} values", valves.len()),
                format!("2 (n_links - 1) = {} values", self.rhs.valves.len()),
            ));
        }
        for (i, &v) in valves.iter().enumerate() {
            check_range(&format!("valves[{i}]"), v, 0.0, 1.0)?;
        }
        if self.rhs.valves != valves {
            self.rhs.valves.copy_from_slice(valves);
            self.ode.invalidate();
            self.implicit.history.switched = true;
        }
        Ok(())
    }

    /// Integrates to `t_end` with steps of at most `h_max` (s), never stepping
    /// across a valve switch of the square-wave gait or of a valve schedule.
    /// Fixed-step solvers split each smooth stretch into equal steps. Events closer
    /// together than [`EVENT_TOL`] (a switch that equals `t_end` up to round-off)
    /// are one event: a step of round-off length would restart the implicit
    /// solver's two-step formula (its step ratio is out of range after it).
    /// A flag that another thread may set to stop [`Simulator::advance`], which then
    /// returns [`SnakeError::Interrupted`] within 1024 steps (None: never stops).
    pub fn set_stop(&mut self, stop: Option<Arc<AtomicBool>>) {
        self.stop = stop;
    }

    pub fn advance(&mut self, t_end: f64, h_max: f64) -> Result<()> {
        check_positive("dt", h_max)?;
        let tiny = event_tol(t_end, h_max);
        while self.t < t_end - tiny {
            let stretch_end = self.next_event(t_end, tiny);
            self.set_stretch_valves(0.5 * (self.t + stretch_end));
            self.advance_smooth(stretch_end, h_max)?;
        }
        self.t = t_end;
        Ok(())
    }

    /// Advances only the actuator states (chamber pressures and curvatures, which
    /// the body does not act back on) to `t_end`, with exactly the steps the implicit
    /// solver's [`Simulator::advance`] takes; the body state stays as it is. Finds
    /// the actuators' periodic orbit cheaply ([`crate::sim::periodic`]).
    pub fn advance_actuators(&mut self, t_end: f64, h_max: f64) -> Result<()> {
        check_positive("dt", h_max)?;
        if self.model.is_compliant() {
            return Err(SnakeError::Unsupported(
                "actuator = \"compliant\": the segments feel the body, so the actuators cannot be advanced without it"
                    .into(),
            ));
        }
        let tiny = event_tol(t_end, h_max);
        while self.t < t_end - tiny {
            let stretch_end = self.next_event(t_end, tiny);
            self.set_stretch_valves(0.5 * (self.t + stretch_end));
            let (n_steps, h) = stretch_split(stretch_end - self.t, h_max);
            if self.drive.has_actuators() {
                for _ in 0..n_steps {
                    let act = &mut self.y[idx::BODY..];
                    self.implicit
                        .decay
                        .step(&self.model, act, &self.rhs.valves, self.rhs.pressure, h);
                }
            }
            self.t = stretch_end;
        }
        self.t = t_end;
        self.ode.invalidate();
        self.implicit.history = ImplicitHistory::default();
        self.jets_current = false;
        self.check_finite()
    }

    /// The actuator states, `[p_left (psi), p_right (psi), kappa (1/m)]` per segment
    /// (empty for a prescribed-curvature drive), followed for a compliant model
    /// by the curvature rates `kappa_dot` (1/(m s)) of every segment.
    pub fn actuator_state(&self) -> &[f64] {
        &self.y[idx::BODY..]
    }

    /// Overwrites the actuator states (layout of [`Simulator::actuator_state`]).
    pub fn set_actuator_state(&mut self, act: &[f64]) -> Result<()> {
        let n = self.y.len() - idx::BODY;
        if act.len() != n {
            return Err(SnakeError::invalid(
                "actuator state",
                format!("{} values", act.len()),
                if self.model.is_compliant() {
                    format!("{n} values: [p_left, p_right, kappa] per segment, then kappa_dot per segment")
                } else {
                    format!("{n} values: [p_left, p_right, kappa] per segment")
                },
            ));
        }
        for (i, &v) in act.iter().enumerate() {
            crate::error::check_finite(&format!("actuator state[{i}]"), v)?;
        }
        self.y[idx::BODY..].copy_from_slice(act);
        self.ode.invalidate();
        self.implicit.history = ImplicitHistory::default();
        self.jets_current = false;
        Ok(())
    }

    /// The valves of the smooth stretch that contains time `mid`.
    fn set_stretch_valves(&mut self, mid: f64) {
        let pressure = self.rhs.pressure;
        self.valve_scratch.copy_from_slice(&self.rhs.valves);
        match &self.drive {
            Drive::SquareWave(g) => g.valves_at(self.model.n_links(), mid, &mut self.rhs.valves),
            Drive::Schedule(s) => self.rhs.pressure = s.valves_at(mid, &mut self.rhs.valves),
            _ => return,
        }
        self.ode.invalidate();
        if self.rhs.valves != self.valve_scratch || self.rhs.pressure != pressure {
            self.implicit.history.switched = true;
        }
    }

    /// End of the smooth stretch that starts at the current time: the next valve
    /// switch more than `tiny` ahead, or `t_end` when that is within `tiny` of it.
    fn next_event(&self, t_end: f64, tiny: f64) -> f64 {
        let next = |t: f64| match &self.drive {
            Drive::SquareWave(g) => g.next_switch(self.model.n_links(), t),
            Drive::Schedule(s) => s.next_switch(t),
            _ => f64::INFINITY,
        };
        let mut s = next(self.t);
        while s - self.t <= tiny {
            s = next(s);
        }
        if s >= t_end - tiny {
            t_end
        } else {
            s
        }
    }

    fn advance_smooth(&mut self, t_end: f64, h_max: f64) -> Result<()> {
        let span = t_end - self.t;
        if span <= 0.0 {
            self.t = t_end;
            return Ok(());
        }
        let model = &self.model;
        let drive = &self.drive;
        let rhs = &mut self.rhs;
        if let Solver::Dopri5 { rtol, atol } = self.solver {
            let mut f = |t: f64, y: &[f64], dy: &mut [f64]| rhs.eval(model, drive, t, y, dy);
            self.jets_current = false;
            let control = Dopri5Control {
                h_max,
                rtol,
                atol,
                max_steps: Dopri5Control::budget(span, h_max),
                stop: self.stop.as_deref(),
            };
            dopri5_integrate(&mut f, &mut self.ode, self.t, t_end, &mut self.y, &control)?;
            self.t = t_end;
            return self.check_finite();
        }
        let (n_steps, h) = stretch_split(span, h_max);
        let t0 = self.t;
        for s in 0..n_steps {
            let t = t0 + s as f64 * h;
            let mut f = |t: f64, y: &[f64], dy: &mut [f64]| rhs.eval(model, drive, t, y, dy);
            match self.solver {
                Solver::Euler => euler_step(&mut f, &mut self.ode, t, &mut self.y, h),
                Solver::Rk4 => rk4_step(&mut f, &mut self.ode, t, &mut self.y, h),
                _ if rhs.compliant.is_some() => compliant_implicit_step(model, rhs, &mut self.implicit, &mut self.y, h),
                _ => implicit_step(model, drive, rhs, &mut self.implicit, t, &mut self.y, h),
            }
            self.steps += 1;
            if self.steps % STOP_CHECK_EVERY == 0 && self.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed)) {
                return Err(SnakeError::Interrupted { t: self.t });
            }
            self.jets_current = !self.solver.is_explicit();
            self.t = if s + 1 == n_steps {
                t_end
            } else {
                t0 + (s + 1) as f64 * h
            };
            if !self.y.iter().all(|v| v.is_finite()) {
                return Err(SnakeError::NonFinite {
                    t: self.t,
                    step: self.steps,
                });
            }
        }
        Ok(())
    }

    fn check_finite(&self) -> Result<()> {
        if self.y.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(SnakeError::NonFinite {
                t: self.t,
                step: self.steps(),
            })
        }
    }

    /// [`Simulator::observe`] without the link geometry (no shape evaluation):
    /// CoM, heading, their rates, curvatures and curvature rates, all an
    /// environment's observation vector reads.
    pub fn observe_state(&mut self) -> StateObservation<'_> {
        if !self.jets_current {
            self.rhs.curvature_jets(&self.model, &self.drive, self.t, &self.y);
            self.jets_current = true;
        }
        self.state_view()
    }

    fn state_view(&self) -> StateObservation<'_> {
        StateObservation {
            com: [self.y[idx::PX], self.y[idx::PY]],
            com_vel: [self.y[idx::VX], self.y[idx::VY]],
            heading: self.y[idx::PSI],
            heading_rate: self.y[idx::PSI_DOT],
            kappa: &self.rhs.curv.kappa,
            kappa_dot: &self.rhs.curv.kappa_dot,
        }
    }

    /// Current curvatures (1/m), their rates, and the shape (link angles, centres
    /// relative to the CoM, their velocities) into the internal buffers; returns
    /// them for reading.
    pub fn observe(&mut self) -> Observation<'_> {
        let model = &self.model;
        let sp = model.spec();
        self.rhs.jets(model, &self.drive, self.t, &self.y, &mut self.dscratch);
        self.rhs.shape.compute(
            sp.l1,
            sp.l2,
            self.y[idx::PSI],
            self.y[idx::PSI_DOT],
            &self.rhs.curv.jets(),
            false,
        );
        Observation {
            state: self.state_view(),
            shape: &self.rhs.shape,
            model: &self.model,
        }
    }
}

/// A read-only view of the snake's state at the current time
/// ([`Simulator::observe_state`]).
#[derive(Debug)]
pub struct StateObservation<'a> {
    /// CoM, m.
    pub com: Vec2,
    /// CoM velocity, m/s.
    pub com_vel: Vec2,
    /// Heading (mean link angle, unwrapped), rad.
    pub heading: f64,
    /// Heading rate, rad/s.
    pub heading_rate: f64,
    /// Segment curvatures, 1/m.
    pub kappa: &'a [f64],
    /// Segment curvature rates, 1/(m s).
    pub kappa_dot: &'a [f64],
}

/// A read-only view of the snake at the current time, with its shape
/// ([`Simulator::observe`]); the state's fields through `Deref`.
#[derive(Debug)]
pub struct Observation<'a> {
    /// CoM, heading, their rates, curvatures and their rates.
    pub state: StateObservation<'a>,
    /// Link angles and centres relative to the CoM.
    pub shape: &'a Shape,
    model: &'a Model,
}

impl<'a> std::ops::Deref for Observation<'a> {
    type Target = StateObservation<'a>;
    fn deref(&self) -> &Self::Target {
        &self.state
    }
}

impl Observation<'_> {
    /// Kinetic energy of the body, J (computed on demand: the step loop of an
    /// environment never asks for it).
    pub fn kinetic_energy(&self) -> f64 {
        kinetic_energy(self.model, self.shape, self.com_vel)
    }
    /// Angular momentum about the CoM, `sum_i J theta_dot_i + m rho_i x rho_dot_i`, kg m^2/s.
    pub fn angular_momentum(&self) -> f64 {
        angular_momentum(self.model, self.shape)
    }
}

/// What a compliant model needs of its drive and solver: valves (a prescribed
/// serpentine sets the curvatures, which a compliant segment leaves to its
/// moments) and the `tanh` law with the implicit solver (the explicit solvers
/// already refuse `coulomb`).
fn check_compliant(drive: &Drive, solver: Solver, friction: FrictionLaw) -> Result<()> {
    if !drive.has_actuators() {
        return Err(SnakeError::Unsupported(
            "actuator = \"compliant\" bends its segments by the chamber pressures: drive it by valves \
             (a square-wave valve gait, held valves or a valve schedule), not by prescribed curvatures"
                .into(),
        ));
    }
    if !solver.is_explicit() && friction == FrictionLaw::Coulomb {
        return Err(SnakeError::Unsupported(
            "actuator = \"compliant\" with solver = \"implicit\" takes friction = \"tanh\" (with friction_eps); \
             friction = \"coulomb\" takes actuator = \"kinematic\""
                .into(),
        ));
    }
    Ok(())
}

/// Largest ratio of consecutive step sizes for which the implicit solver keeps its
/// variable-step BDF2 history (zero-stable below 1 + sqrt 2); smaller ratios are
/// always fine, a larger one restarts with backward Euler.
pub const BDF2_MAX_RATIO: f64 = 2.0;

/// Events (valve switches, the end of an `advance`) closer than this are one event, s:
/// `1e-9 (1 + |t|)`, at most `1e-3` of the step.
pub const EVENT_TOL: f64 = 1e-9;

/// Number and size of the equal steps of at most `h_max` that cover `span`.
fn stretch_split(span: f64, h_max: f64) -> (u64, f64) {
    let n = ((span / h_max) * (1.0 - 1e-12)).ceil().max(1.0) as u64;
    (n, span / n as f64)
}

fn event_tol(t: f64, h_max: f64) -> f64 {
    (EVENT_TOL * (1.0 + t.abs())).min(1e-3 * h_max)
}

/// What the implicit solver carries from one step to the next: the buffers of
/// its velocity solve (which also hold the last solution), the actuators' decay
/// factors for the step size, and the previous step for the BDF2 formula.
#[derive(Debug, Clone)]
struct ImplicitSolverState {
    ws: ImplicitWorkspace,
    decay: ActuatorDecay,
    history: ImplicitHistory,
    /// A compliant model's step buffers and its curvature history (None: kinematic).
    compliant: Option<CompliantImplicit>,
}

/// What a compliant model's implicit step adds to [`ImplicitSolverState`]: its
/// solve's buffers, the curvatures and rates at the start of the previous step
/// (valid while the [`ImplicitHistory`] counts steps), and the step's vectors.
#[derive(Debug, Clone)]
struct CompliantImplicit {
    step: CompliantStepWorkspace,
    /// `kappa` at the start of the previous step.
    kappa_prev: Vec<f64>,
    /// `(psi_dot, kappa_dot)` at the start of the previous step.
    rate_prev: Vec<f64>,
    kappa_n: Vec<f64>,
    rate_n: Vec<f64>,
    rate_star: Vec<f64>,
    kappa_base: Vec<f64>,
    kappa_pred: Vec<f64>,
    /// `(v, psi_dot, kappa_dot)`: the prediction, then the solution.
    w: Vec<f64>,
}

impl CompliantImplicit {
    fn new(n: usize) -> Self {
        CompliantImplicit {
            step: CompliantStepWorkspace::new(n),
            kappa_prev: vec![0.0; n - 1],
            rate_prev: vec![0.0; n],
            kappa_n: vec![0.0; n - 1],
            rate_n: vec![0.0; n],
            rate_star: vec![0.0; n],
            kappa_base: vec![0.0; n - 1],
            kappa_pred: vec![0.0; n - 1],
            w: vec![0.0; n + 2],
        }
    }
}

/// The previous step of the implicit solver, for its two-step (BDF2) formula.
#[derive(Debug, Clone, Copy, Default)]
struct ImplicitHistory {
    /// Consecutive steps taken since the last restart (0: no history).
    count: u32,
    /// Size of the previous step, s.
    h: f64,
    /// CoM velocity, heading rate and angular momentum at the start of the previous step.
    v: [f64; 2],
    psi_dot: f64,
    /// The shape part of the angular momentum and the rotational inertia at the
    /// end of the previous step, i.e. of the current state (valid while nothing
    /// else touched the state): saves the shape evaluation at t_n.
    parts: Option<(f64, f64)>,
    l: f64,
    /// The valves changed since the previous step: its velocity trend does not
    /// carry over, and the solve starts from the frictionless prediction instead.
    switched: bool,
}

/// The step ratio `w = h_n / h_{n-1}`, whether the history carries on (within
/// [`BDF2_MAX_RATIO`]), and, once two steps lie behind, the variable-step BDF2
/// coefficients `[a, b, 1 / (1 + 2w)]` of
/// `y_{n+1} - a y_n + b y_{n-1} = h c f_{n+1}` with `a = (1 + w)^2 / (1 + 2w)`,
/// `b = w^2 / (1 + 2w)`, `c = (1 + w) / (1 + 2w)` (w = 1: 4/3, 1/3, 2/3).
#[inline(always)]
fn bdf2_plan(hist: &ImplicitHistory, h: f64) -> (f64, bool, Option<[f64; 3]>) {
    let ratio = if hist.count > 0 { h / hist.h } else { f64::NAN };
    let same_h = ratio <= BDF2_MAX_RATIO;
    let coefficients = (same_h && hist.count >= 2).then(|| {
        let den = 1.0 / (1.0 + 2.0 * ratio);
        [(1.0 + ratio) * (1.0 + ratio) * den, ratio * ratio * den, den]
    });
    (ratio, same_h, coefficients)
}

/// One implicit step (docs/model.md section 5) of size `h` from `t`: BDF2 (second
/// order, L-stable; the variable-step form for a step ratio `w = h_n / h_{n-1}`
/// up to [`BDF2_MAX_RATIO`], so that steps cut short at a valve switch or a
/// record time keep second order) once two steps lie behind, backward Euler
/// otherwise (at the start, after a reset or a larger jump of step size). The
/// start from rest has a stiff initial layer (the velocity jumps within
/// eps / (mu g)); two backward Euler steps put the history on the smooth solution
/// before BDF2 uses it. Both
/// solve the same convex velocity problem ([`implicit_velocity`]) and keep
/// linear and angular momentum exact without friction.
fn implicit_step(
    model: &Model,
    drive: &Drive,
    rhs: &mut Rhs,
    state: &mut ImplicitSolverState,
    t: f64,
    y: &mut [f64],
    h: f64,
) {
    let ImplicitSolverState {
        ws,
        decay,
        history: hist,
        ..
    } = state;
    let sp = model.spec();
    // angular momentum at t_n (rotation invariant: psi_n is fine), from the
    // previous step's end shape when it is the current state
    let (ls, inertia) = match hist.parts {
        Some(parts) => parts,
        None => {
            rhs.curvature_jets(model, drive, t, y);
            rhs.shape
                .compute(sp.l1, sp.l2, y[idx::PSI], 0.0, &rhs.curv.jets(), false);
            angular_momentum_parts(model, &rhs.shape)
        }
    };
    let l_n = inertia * y[idx::PSI_DOT] + ls;
    let p_n = [y[idx::PX], y[idx::PY]];
    let v_n = [y[idx::VX], y[idx::VY]];
    let psi_n = y[idx::PSI];
    // actuators to t_{n+1} (stable exponential step), then the shape there
    if drive.has_actuators() {
        decay.step(model, &mut y[idx::BODY..], &rhs.valves, rhs.pressure, h);
    }
    rhs.curvature_jets(model, drive, t + h, y);
    let (ratio, same_h, coefficients) = bdf2_plan(hist, h);
    let bdf2 = coefficients.is_some();
    let (v_star, l_star, h_eff) = if let Some([a, b, den]) = coefficients {
        let v_star = [a * v_n[0] - b * hist.v[0], a * v_n[1] - b * hist.v[1]];
        (v_star, a * l_n - b * hist.l, h * (1.0 + ratio) * den)
    } else {
        (v_n, l_n, h)
    };
    // the friction directions at t_{n+1} use the heading extrapolated from t_n
    // (an O(h^2) error in a direction: enough for second order)
    let psi_pred = psi_n + h * y[idx::PSI_DOT];
    rhs.shape.compute(sp.l1, sp.l2, psi_pred, 0.0, &rhs.curv.jets(), false);
    // start the solve from the velocity extrapolated linearly from the last two
    let w_warm = if hist.switched {
        [f64::NAN; 3]
    } else if same_h {
        [
            v_n[0] + ratio * (v_n[0] - hist.v[0]),
            v_n[1] + ratio * (v_n[1] - hist.v[1]),
            y[idx::PSI_DOT] + ratio * (y[idx::PSI_DOT] - hist.psi_dot),
        ]
    } else {
        [y[idx::VX], y[idx::VY], y[idx::PSI_DOT]]
    };
    let psi_dot_n = y[idx::PSI_DOT];
    // the workspace holds the solution of the previous step (of this state's history)
    let follows = hist.count > 0;
    let input = VelocityStepInput {
        p_pred: [p_n[0] + h * v_n[0], p_n[1] + h * v_n[1]],
        v_star,
        l_star,
        h_eff,
        w_warm,
        follows_previous: follows,
    };
    let (w, parts) = match &rhs.ground {
        None => implicit_velocity(model, &NoGround, &rhs.shape, ws, &input),
        Some(g) => implicit_velocity(model, g, &rhs.shape, ws, &input),
    };
    *hist = ImplicitHistory {
        count: if same_h { hist.count + 1 } else { 1 },
        h,
        v: v_n,
        psi_dot: psi_dot_n,
        parts: Some(parts),
        l: l_n,
        switched: false,
    };
    // Positions: the trapezoidal rule once BDF2 runs (second order, and a body
    // that sticks stops dead: no creep from the two-step history), the right
    // endpoint with backward Euler.
    set_body(y, bdf2, h, w);
}

/// The body's state at the end of an implicit step from its velocities `w =
/// (v, psi_dot)` there (`y` holding those at the start): the trapezoidal rule
/// for the CoM and the heading with BDF2, the right endpoint with backward Euler.
#[inline(always)]
fn set_body(y: &mut [f64], bdf2: bool, h: f64, w: [f64; 3]) {
    let (p_n, v_n, psi_n) = ([y[idx::PX], y[idx::PY]], [y[idx::VX], y[idx::VY]], y[idx::PSI]);
    if bdf2 {
        y[idx::PX] = p_n[0] + 0.5 * h * (v_n[0] + w[0]);
        y[idx::PY] = p_n[1] + 0.5 * h * (v_n[1] + w[1]);
        y[idx::PSI] = psi_n + 0.5 * h * (y[idx::PSI_DOT] + w[2]);
    } else {
        y[idx::PX] = p_n[0] + h * w[0];
        y[idx::PY] = p_n[1] + h * w[1];
        y[idx::PSI] = psi_n + h * w[2];
    }
    y[idx::VX] = w[0];
    y[idx::VY] = w[1];
    y[idx::PSI_DOT] = w[2];
}

/// One implicit step of a compliant model (docs/model.md section 8.4) of size `h`:
/// the chamber pressures advanced exactly, then the rates `(v, psi_dot,
/// kappa_dot)` of the end of the step from one convex problem
/// ([`compliant_implicit_velocity`]). BDF2 (variable step, as [`implicit_step`])
/// on the linear and angular momenta and on the curvature rows, whose elastic
/// moment acts at `kappa_{n+1} = a kappa_n - b kappa_{n-1} + h' kappa_dot_{n+1}`,
/// with the CoM and heading by the trapezoidal rule; backward Euler for the
/// first two steps after a restart. The shape (link directions, Jacobian, mass
/// matrix, velocity products) is that of the end of the step predicted from the
/// rates extrapolated from the last two steps (an O(h^2) error in the shape,
/// as the kinematic step's predicted heading: second order; a second pass at
/// the solution's shape changes the error at 50 ms by under 0.2 %).
fn compliant_implicit_step(model: &Model, rhs: &mut Rhs, state: &mut ImplicitSolverState, y: &mut [f64], h: f64) {
    let ImplicitSolverState {
        decay,
        history: hist,
        compliant: Some(ci),
        ..
    } = state
    else {
        return;
    };
    let Some(ws) = rhs.compliant.as_mut() else {
        return;
    };
    let sp = model.spec();
    let n = model.n_links();
    let n_seg = n - 1;
    let off_rate = idx::BODY + ACT_STATE_PER_SEGMENT * n_seg;
    // the state at t_n and its angular momentum about the CoM
    let p_n = [y[idx::PX], y[idx::PY]];
    let v_n = [y[idx::VX], y[idx::VY]];
    let (psi_n, psi_dot_n) = (y[idx::PSI], y[idx::PSI_DOT]);
    for j in 0..n_seg {
        ci.kappa_n[j] = y[idx::BODY + ACT_STATE_PER_SEGMENT * j + 2];
    }
    ci.rate_n[0] = psi_dot_n;
    ci.rate_n[1..].copy_from_slice(&y[off_rate..]);
    let (ls, inertia) = match hist.parts {
        Some(parts) => parts,
        None => {
            let curv = &mut rhs.curv;
            curv.kappa.copy_from_slice(&ci.kappa_n);
            curv.kappa_dot.copy_from_slice(&ci.rate_n[1..]);
            rhs.shape.compute(sp.l1, sp.l2, psi_n, 0.0, &curv.jets(), false);
            angular_momentum_parts(model, &rhs.shape)
        }
    };
    let l_n = inertia * psi_dot_n + ls;
    // the pressures to t_{n+1} and their moments there
    decay.step_pressures(model, &mut y[idx::BODY..off_rate], &rhs.valves, rhs.pressure, h);
    compliant_moments(model, &y[idx::BODY..off_rate], &mut ws.moment);
    let (ratio, same_h, coefficients) = bdf2_plan(hist, h);
    let bdf2 = coefficients.is_some();
    let (v_star, l_star, h_eff) = if let Some([a, b, den]) = coefficients {
        for c in 0..n {
            ci.rate_star[c] = a * ci.rate_n[c] - b * ci.rate_prev[c];
        }
        for j in 0..n_seg {
            ci.kappa_base[j] = a * ci.kappa_n[j] - b * ci.kappa_prev[j];
        }
        let v_star = [a * v_n[0] - b * hist.v[0], a * v_n[1] - b * hist.v[1]];
        (v_star, a * l_n - b * hist.l, h * (1.0 + ratio) * den)
    } else {
        ci.rate_star.copy_from_slice(&ci.rate_n);
        ci.kappa_base.copy_from_slice(&ci.kappa_n);
        (v_n, l_n, h)
    };
    // the rates extrapolated linearly from the last two (the start of the
    // iteration and the predicted shape's rates)
    if same_h {
        ci.w[0] = v_n[0] + ratio * (v_n[0] - hist.v[0]);
        ci.w[1] = v_n[1] + ratio * (v_n[1] - hist.v[1]);
        for c in 0..n {
            ci.w[2 + c] = ci.rate_n[c] + ratio * (ci.rate_n[c] - ci.rate_prev[c]);
        }
    } else {
        ci.w[..2].copy_from_slice(&v_n);
        ci.w[2..].copy_from_slice(&ci.rate_n);
    }
    let p_pred = [p_n[0] + h * v_n[0], p_n[1] + h * v_n[1]];
    let l_end = {
        // the shape at the end of the step for the rates in ci.w
        let psi_pred = if bdf2 {
            psi_n + 0.5 * h * (psi_dot_n + ci.w[2])
        } else {
            psi_n + h * ci.w[2]
        };
        for j in 0..n_seg {
            ci.kappa_pred[j] = ci.kappa_base[j] + h_eff * ci.w[3 + j];
        }
        let curv = &mut rhs.curv;
        curv.kappa.copy_from_slice(&ci.kappa_pred);
        curv.kappa_dot.copy_from_slice(&ci.w[3..]);
        curv.kappa_ddot.iter_mut().for_each(|k| *k = 0.0);
        rhs.shape.compute(sp.l1, sp.l2, psi_pred, ci.w[2], &curv.jets(), true);
        let input = CompliantStepInput {
            p_pred,
            v_star,
            l_star,
            rate_star: &ci.rate_star,
            kappa_base: &ci.kappa_base,
            h_eff,
            w0: &ci.w,
            follows_previous: hist.count > 0,
        };
        let l_end = match &rhs.ground {
            None => compliant_implicit_velocity(model, &NoGround, &rhs.shape, &ci.kappa_pred, ws, &mut ci.step, &input),
            Some(g) => compliant_implicit_velocity(model, g, &rhs.shape, &ci.kappa_pred, ws, &mut ci.step, &input),
        };
        ci.w.copy_from_slice(&ci.step.w);
        l_end
    };
    // The solve balanced the angular momentum at the predicted shape; the heading
    // rate takes the solution's angular momentum to the shape the step ends in
    // (an O(h^2) change), so that without friction it is conserved to round-off.
    let curv = &mut rhs.curv;
    for j in 0..n_seg {
        curv.kappa[j] = ci.kappa_base[j] + h_eff * ci.w[3 + j];
    }
    curv.kappa_dot.copy_from_slice(&ci.w[3..]);
    rhs.shape.compute(sp.l1, sp.l2, psi_n, 0.0, &curv.jets(), false);
    let (ls_end, inertia_end) = angular_momentum_parts(model, &rhs.shape);
    ci.w[2] = (l_end - ls_end) / inertia_end;
    *hist = ImplicitHistory {
        count: if same_h { hist.count + 1 } else { 1 },
        h,
        v: v_n,
        psi_dot: psi_dot_n,
        parts: Some((ls_end, inertia_end)),
        l: l_n,
        switched: false,
    };
    ci.kappa_prev.copy_from_slice(&ci.kappa_n);
    ci.rate_prev.copy_from_slice(&ci.rate_n);
    let w = &ci.w;
    set_body(y, bdf2, h, [w[0], w[1], w[2]]);
    let curv = &mut rhs.curv;
    for j in 0..n_seg {
        y[idx::BODY + ACT_STATE_PER_SEGMENT * j + 2] = curv.kappa[j];
        curv.kappa_ddot[j] = (w[3 + j] - ci.rate_n[1 + j]) / h;
    }
    y[off_rate..].copy_from_slice(&w[3..]);
}
