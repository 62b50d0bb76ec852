//! Time integrators of the explicit ODE `y' = f(t, y)`: semi-implicit
//! (symplectic) Euler, classic RK4 and adaptive Dormand-Prince 5(4) (the method
//! of Matlab's `ode45`, which the paper used). The implicit per-step solver lives
//! in [`crate::solver::dynamics::implicit_velocity`] and is driven by [`crate::sim`].
//!
//! All buffers are preallocated in [`OdeBuffers`]; a step allocates nothing.

use crate::error::{Result, SnakeError};
use crate::solver::dynamics::idx;

/// Which solver a run uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Solver {
    /// Semi-implicit Euler: velocities first, then positions with the new
    /// velocities (first order, cheap, symplectic for the frictionless part).
    Euler,
    /// Classic 4th-order Runge-Kutta with a fixed step.
    Rk4,
    /// Adaptive Dormand-Prince 5(4); `dt` is the largest step.
    Dopri5 {
        /// Relative tolerance.
        rtol: f64,
        /// Absolute tolerance.
        atol: f64,
    },
    /// The implicit per-step solver of docs/model.md section 5: stable at any step,
    /// exact for the set-valued Coulomb law, and it takes the `tanh` law too.
    Implicit,
}

impl Solver {
    /// Parses a solver name (`euler`, `rk4`, `dopri5`, `implicit`). The
    /// tolerances are checked for every solver (only dopri5 reads them), so
    /// that a bad one is never silently ignored.
    pub fn parse(name: &str, rtol: f64, atol: f64) -> Result<Self> {
        if !(rtol.is_finite() && rtol > 0.0 && rtol < 1.0) {
            return Err(SnakeError::invalid("rtol", rtol, "a number in (0, 1)"));
        }
        if !(atol.is_finite() && atol > 0.0) {
            return Err(SnakeError::invalid("atol", atol, "a finite number > 0"));
        }
        match name {
            "euler" => Ok(Solver::Euler),
            "rk4" => Ok(Solver::Rk4),
            "dopri5" => Ok(Solver::Dopri5 { rtol, atol }),
            "implicit" => Ok(Solver::Implicit),
            other => Err(SnakeError::invalid(
                "solver",
                other,
                "one of \"euler\", \"rk4\", \"dopri5\", \"implicit\"",
            )),
        }
    }

    /// The solver's name.
    pub fn name(&self) -> &'static str {
        match self {
            Solver::Euler => "euler",
            Solver::Rk4 => "rk4",
            Solver::Dopri5 { .. } => "dopri5",
            Solver::Implicit => "implicit",
        }
    }

    /// True for the explicit solvers (which need a smooth friction law).
    pub fn is_explicit(&self) -> bool {
        !matches!(self, Solver::Implicit)
    }
}

/// Stage buffers of the explicit integrators.
#[derive(Debug, Clone)]
pub struct OdeBuffers {
    k: [Vec<f64>; 7],
    tmp: Vec<f64>,
    ynew: Vec<f64>,
    /// Step size the adaptive solver proposes next (s); 0 before the first step.
    pub h_next: f64,
    /// Steps accepted and rejected by the adaptive solver.
    pub accepted: u64,
    /// Steps rejected by the adaptive solver.
    pub rejected: u64,
    /// Right-hand-side evaluations.
    pub evals: u64,
    fsal_valid: bool,
}

impl OdeBuffers {
    /// Buffers for a state of dimension `dim`.
    pub fn new(dim: usize) -> Self {
        OdeBuffers {
            k: std::array::from_fn(|_| vec![0.0; dim]),
            tmp: vec![0.0; dim],
            ynew: vec![0.0; dim],
            h_next: 0.0,
            accepted: 0,
            rejected: 0,
            evals: 0,
            fsal_valid: false,
        }
    }

    /// Back to the state of a new buffer (keeps the allocations).
    pub fn reset(&mut self) {
        self.h_next = 0.0;
        self.accepted = 0;
        self.rejected = 0;
        self.evals = 0;
        self.fsal_valid = false;
    }

    /// Forgets the first-same-as-last stage (call when the RHS changes
    /// discontinuously, e.g. a valve switched, or the state was edited).
    pub fn invalidate(&mut self) {
        self.fsal_valid = false;
    }
}

/// One semi-implicit Euler step of size `h` on the snake state layout
/// (body positions, body velocities, then first-order actuator states).
pub fn euler_step<F: FnMut(f64, &[f64], &mut [f64])>(f: &mut F, buf: &mut OdeBuffers, t: f64, y: &mut [f64], h: f64) {
    let k = &mut buf.k[0];
    f(t, y, k);
    buf.evals += 1;
    for i in idx::VX..=idx::PSI_DOT {
        y[i] += h * k[i];
    }
    for i in 0..3 {
        y[i] += h * y[i + 3];
    }
    for i in idx::BODY..y.len() {
        y[i] += h * k[i];
    }
}

/// One classic RK4 step of size `h`.
pub fn rk4_step<F: FnMut(f64, &[f64], &mut [f64])>(f: &mut F, buf: &mut OdeBuffers, t: f64, y: &mut [f64], h: f64) {
    let n = y.len();
    let [k1, k2, k3, k4, ..] = &mut buf.k;
    let tmp = &mut buf.tmp;
    f(t, y, k1);
    for i in 0..n {
        tmp[i] = y[i] + 0.5 * h * k1[i];
    }
    f(t + 0.5 * h, tmp, k2);
    for i in 0..n {
        tmp[i] = y[i] + 0.5 * h * k2[i];
    }
    f(t + 0.5 * h, tmp, k3);
    for i in 0..n {
        tmp[i] = y[i] + h * k3[i];
    }
    f(t + h, tmp, k4);
    buf.evals += 4;
    for i in 0..n {
        y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

// Dormand-Prince 5(4) tableau (Dormand & Prince 1980; Hairer, Norsett & Wanner,
// Solving ODEs I, Table 5.2).
const C2: f64 = 1.0 / 5.0;
const C3: f64 = 3.0 / 10.0;
const C4: f64 = 4.0 / 5.0;
const C5: f64 = 8.0 / 9.0;
const A21: f64 = 1.0 / 5.0;
const A31: f64 = 3.0 / 40.0;
const A32: f64 = 9.0 / 40.0;
const A41: f64 = 44.0 / 45.0;
const A42: f64 = -56.0 / 15.0;
const A43: f64 = 32.0 / 9.0;
const A51: f64 = 19372.0 / 6561.0;
const A52: f64 = -25360.0 / 2187.0;
const A53: f64 = 64448.0 / 6561.0;
const A54: f64 = -212.0 / 729.0;
const A61: f64 = 9017.0 / 3168.0;
const A62: f64 = -355.0 / 33.0;
const A63: f64 = 46732.0 / 5247.0;
const A64: f64 = 49.0 / 176.0;
const A65: f64 = -5103.0 / 18656.0;
const B1: f64 = 35.0 / 384.0;
const B3: f64 = 500.0 / 1113.0;
const B4: f64 = 125.0 / 192.0;
const B5: f64 = -2187.0 / 6784.0;
const B6: f64 = 11.0 / 84.0;
const E1: f64 = 71.0 / 57600.0;
const E3: f64 = -71.0 / 16695.0;
const E4: f64 = 71.0 / 1920.0;
const E5: f64 = -17253.0 / 339200.0;
const E6: f64 = 22.0 / 525.0;
const E7: f64 = -1.0 / 40.0;

/// The step-size control of [`dopri5_integrate`]: the largest step and the
/// tolerances of the local error estimate.
#[derive(Debug, Clone, Copy)]
pub struct Dopri5Control<'a> {
    /// Largest step, s.
    pub h_max: f64,
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// Most steps (accepted and rejected) the call may take; beyond it the problem
    /// is too stiff for dopri5 and the call fails with a step underflow.
    pub max_steps: u64,
    /// A flag that stops the call (with [`SnakeError::Interrupted`]) when set.
    pub stop: Option<&'a std::sync::atomic::AtomicBool>,
}

impl Dopri5Control<'_> {
    /// The step budget of an integration over `span` seconds with steps of at most
    /// `h_max`: a hundred thousand steps plus a thousand per largest step, far
    /// above what a problem that is not stiff needs at any tolerance the solver
    /// accepts (a stiff one belongs to the implicit solver).
    pub fn budget(span: f64, h_max: f64) -> u64 {
        let per = (span / h_max).ceil();
        let extra = if per.is_finite() {
            (per * 1e3).min(1e15) as u64
        } else {
            u64::MAX / 2
        };
        100_000u64.saturating_add(extra)
    }
}

/// Integrates from `t0` to `t1` with adaptive Dormand-Prince 5(4), steps at most
/// `control.h_max`, landing exactly on `t1`. The RHS must be smooth on (t0, t1).
pub fn dopri5_integrate<F: FnMut(f64, &[f64], &mut [f64])>(
    f: &mut F,
    buf: &mut OdeBuffers,
    t0: f64,
    t1: f64,
    y: &mut [f64],
    control: &Dopri5Control<'_>,
) -> Result<()> {
    let Dopri5Control {
        h_max,
        rtol,
        atol,
        max_steps,
        stop,
    } = *control;
    let steps0 = buf.accepted + buf.rejected;
    let n = y.len();
    let mut t = t0;
    let mut h = if buf.h_next > 0.0 {
        buf.h_next.min(h_max)
    } else {
        h_max.min(1e-4)
    };
    let h_min = 1e-14 * (1.0 + t1.abs());
    if !buf.fsal_valid {
        f(t, y, &mut buf.k[0]);
        buf.evals += 1;
        buf.fsal_valid = true;
    }
    while t < t1 {
        let taken = buf.accepted + buf.rejected - steps0;
        if taken >= max_steps {
            return Err(SnakeError::StepUnderflow { t, h });
        }
        if taken % 1024 == 1023 && stop.is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed)) {
            return Err(SnakeError::Interrupted { t });
        }
        let last = t + h >= t1 - 1e-12 * (1.0 + t1.abs());
        if last {
            h = t1 - t;
        }
        let [k1, k2, k3, k4, k5, k6, k7] = &mut buf.k;
        let tmp = &mut buf.tmp;
        let ynew = &mut buf.ynew;
        for i in 0..n {
            tmp[i] = y[i] + h * A21 * k1[i];
        }
        f(t + C2 * h, tmp, k2);
        for i in 0..n {
            tmp[i] = y[i] + h * (A31 * k1[i] + A32 * k2[i]);
        }
        f(t + C3 * h, tmp, k3);
        for i in 0..n {
            tmp[i] = y[i] + h * (A41 * k1[i] + A42 * k2[i] + A43 * k3[i]);
        }
        f(t + C4 * h, tmp, k4);
        for i in 0..n {
            tmp[i] = y[i] + h * (A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
        }
        f(t + C5 * h, tmp, k5);
        for i in 0..n {
            tmp[i] = y[i] + h * (A61 * k1[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i] + A65 * k5[i]);
        }
        f(t + h, tmp, k6);
        for i in 0..n {
            ynew[i] = y[i] + h * (B1 * k1[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i] + B6 * k6[i]);
        }
        f(t + h, ynew, k7);
        buf.evals += 6;
        let mut err = 0.0;
        for i in 0..n {
            let e = h * (E1 * k1[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i] + E6 * k6[i] + E7 * k7[i]);
            let sc = atol + rtol * y[i].abs().max(ynew[i].abs());
            err += (e / sc) * (e / sc);
        }
        let err = (err / n as f64).sqrt();
        if !err.is_finite() {
            // a stage blew up: shrink hard and retry
            buf.rejected += 1;
            h *= 0.1;
            if h < h_min {
                return Err(SnakeError::NonFinite { t, step: buf.accepted });
            }
            continue;
        }
        let fac = (0.9 * err.powf(-0.2)).clamp(0.2, 5.0);
        if err <= 1.0 {
            buf.accepted += 1;
            t = if last { t1 } else { t + h };
            y.copy_from_slice(ynew);
            std::mem::swap(k1, k7);
            let h_prop = (h * fac).min(h_max);
            if !last {
                h = h_prop;
            }
            buf.h_next = if last {
                buf.h_next.max(h_prop).min(h_max)
            } else {
                h_prop
            };
        } else {
            buf.rejected += 1;
            h *= fac.min(1.0);
            if h < h_min {
                return Err(SnakeError::StepUnderflow { t, h });
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A damped oscillator in the snake layout (positions 0..3, velocities 3..6, one
    /// first-order state), with a closed-form solution.
    fn f(_t: f64, y: &[f64], dy: &mut [f64]) {
        for i in 0..3 {
            dy[i] = y[i + 3];
            dy[i + 3] = -y[i] - 0.1 * y[i + 3];
        }
        dy[6] = -2.0 * y[6];
    }

    fn exact(t: f64) -> [f64; 7] {
        // x'' + 0.1 x' + x = 0, x(0) = 1, x'(0) = 0
        let z = 0.05;
        let wd = (1.0f64 - z * z).sqrt();
        let x = (-z * t).exp() * ((wd * t).cos() + z / wd * (wd * t).sin());
        let v = -(-z * t).exp() * (1.0 / wd) * (wd * t).sin();
        [x, x, x, v, v, v, (-2.0 * t).exp()]
    }

    fn run(solver: &str, h: f64) -> f64 {
        let mut y = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let mut buf = OdeBuffers::new(7);
        let mut ff = f;
        let steps = (2.0 / h).round() as usize;
        match solver {
            "euler" => (0..steps).for_each(|i| euler_step(&mut ff, &mut buf, i as f64 * h, &mut y, h)),
            "rk4" => (0..steps).for_each(|i| rk4_step(&mut ff, &mut buf, i as f64 * h, &mut y, h)),
            _ => {
                let control = Dopri5Control {
                    h_max: 0.1,
                    rtol: h,
                    atol: h * 1e-3,
                    max_steps: Dopri5Control::budget(2.0, 0.1),
                    stop: None,
                };
                dopri5_integrate(&mut ff, &mut buf, 0.0, 2.0, &mut y, &control).unwrap()
            }
        }
        let e = exact(2.0);
        y.iter().zip(e.iter()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
    }

    #[test]
    fn observed_orders_of_accuracy() {
        let e1 = run("euler", 1e-3);
        let e2 = run("euler", 5e-4);
        let order_euler = (e1 / e2).log2();
        assert!((order_euler - 1.0).abs() < 0.1, "euler order {order_euler}");
        let r1 = run("rk4", 0.04);
        let r2 = run("rk4", 0.02);
        let order_rk4 = (r1 / r2).log2();
        assert!((order_rk4 - 4.0).abs() < 0.3, "rk4 order {order_rk4}");
        let d1 = run("dopri5", 1e-6);
        let d2 = run("dopri5", 1e-9);
        assert!(d1 < 1e-5 && d2 < 1e-8 && d2 < d1, "dopri5 {d1} {d2}");
    }

    #[test]
    fn solver_names_parse_and_bad_ones_name_the_argument() {
        assert_eq!(Solver::parse("rk4", 1e-6, 1e-9).unwrap(), Solver::Rk4);
        let e = Solver::parse("rk45", 1e-6, 1e-9).unwrap_err().to_string();
        assert!(e.contains("solver") && e.contains("dopri5"), "{e}");
        let e = Solver::parse("dopri5", -1.0, 1e-9).unwrap_err().to_string();
        assert!(e.contains("rtol"), "{e}");
    }

    #[test]
    fn dopri5_stops_at_its_step_budget_on_a_stiff_problem() {
        // y' = -1e9 (y - cos t): explicit steps must stay below ~3e-9 s
        let mut f = |t: f64, y: &[f64], dy: &mut [f64]| dy[0] = -1e9 * (y[0] - t.cos());
        let mut buf = OdeBuffers::new(1);
        let mut y = [1.0];
        let control = Dopri5Control {
            h_max: 1e-3,
            rtol: 1e-8,
            atol: 1e-10,
            max_steps: 10_000,
            stop: None,
        };
        let r = dopri5_integrate(&mut f, &mut buf, 0.0, 1.0, &mut y, &control);
        assert!(matches!(r, Err(SnakeError::StepUnderflow { .. })), "{r:?}");
        assert_eq!(buf.accepted + buf.rejected, 10_000);
        // the default budget grows with the span
        assert_eq!(Dopri5Control::budget(1.0, 0.5), 100_000 + 2 * 1_000);
    }
}
