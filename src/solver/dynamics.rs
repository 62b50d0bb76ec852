//! Body dynamics: actuated curvatures, unactuated body (paper Eq. 18-21 in the
//! Newton-Euler form of docs/model.md section 3).
//!
//! Given the curvatures and their first two rates, the body's CoM `p` and heading
//! `psi` follow from the ground friction alone:
//! - translation (paper Eq. 6 summed over the links, the `N m p_ddot = E^T f_R` of
//!   Eq. 8/17): `N m p_ddot = sum_i f_i`;
//! - rotation about the CoM (the internal actuator moments and joint forces of
//!   Eq. 6-7 cancel): `I psi_ddot = sum_i rho_i x f_i - m sum_i rho_i x rho0_ddot_i`
//!   with `I = N J + m sum_i |rho_i|^2` (the `J sum theta0_ddot` term of docs/model.md
//!   vanishes identically, since `sum_i theta0_ddot_i = 0` by construction).
//!
//! The paper's printed simplified model (Eq. 17, `M_theta = J I_N`) never lets the
//! friction moments reach the heading and so cannot turn; this form keeps them.
//! One code path serves the complete (`l1 > 0`) and simplified (`l1 = 0`) model.

use crate::model::friction::{tanh_fast, tanh_force_scaled};
use crate::model::geometry::{CurvatureJets, Shape, Vec2};
use crate::model::ground::FrictionField;
use crate::model::params::{FrictionLaw, Model};
use crate::solver::contact;
use crate::solver::contact::VelocityProblem;

/// Layout of the body part of the ODE state vector.
pub mod idx {
    /// CoM x, m.
    pub const PX: usize = 0;
    /// CoM y, m.
    pub const PY: usize = 1;
    /// Heading psi (mean link angle, unwrapped), rad.
    pub const PSI: usize = 2;
    /// CoM velocity x, m/s.
    pub const VX: usize = 3;
    /// CoM velocity y, m/s.
    pub const VY: usize = 4;
    /// Heading rate, rad/s.
    pub const PSI_DOT: usize = 5;
    /// Number of body states; actuator states follow.
    pub const BODY: usize = 6;
}

/// Time derivative of the body state (`dy[0..6]`) for the `tanh` law, given the
/// curvature jets. `shape` is filled as a side effect.
#[inline]
pub fn body_rhs<G: FrictionField>(
    model: &Model,
    ground: &G,
    shape: &mut Shape,
    jets: &CurvatureJets,
    y: &[f64],
    dy: &mut [f64],
) {
    let sp = model.spec();
    let n = model.n_links();
    shape.compute(sp.l1, sp.l2, y[idx::PSI], y[idx::PSI_DOT], jets, true);
    let (vx, vy) = (y[idx::VX], y[idx::VY]);
    let [fx, fy, torque, shape_term, i_rho] = friction_sums(model, ground, shape, y, |_, _| ());
    let nm = n as f64 * sp.mass;
    let inertia = n as f64 * sp.inertia + sp.mass * i_rho;
    dy[idx::PX] = vx;
    dy[idx::PY] = vy;
    dy[idx::PSI] = y[idx::PSI_DOT];
    dy[idx::VX] = fx / nm;
    dy[idx::VY] = fy / nm;
    dy[idx::PSI_DOT] = (torque - sp.mass * shape_term) / inertia;
}

/// The `tanh` friction force on every link (section 2) at the velocities of
/// `shape` (handed to `each` with the link's index) and the sums the body's
/// equations need: `[sum f_x, sum f_y, sum rho_i x f_i, sum rho_i x rho0_ddot_i,
/// sum |rho_i|^2]`.
#[inline(always)]
fn friction_sums<G: FrictionField>(
    model: &Model,
    ground: &G,
    shape: &Shape,
    y: &[f64],
    mut each: impl FnMut(usize, Vec2),
) -> [f64; 5] {
    let (vx, vy) = (y[idx::VX], y[idx::VY]);
    let inv_eps = 1.0 / model.spec().friction_eps;
    let (mut fx, mut fy, mut torque, mut shape_term, mut i_rho) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..model.n_links() {
        let r = shape.rho[i];
        let rd = shape.rho_dot[i];
        let s = ground.scale(y[idx::PX] + r[0], y[idx::PY] + r[1]);
        let f = tanh_force_scaled(
            s * model.link_ft[i],
            s * model.link_fn[i],
            inv_eps,
            shape.tangent[i],
            [vx + rd[0], vy + rd[1]],
        );
        each(i, f);
        fx += f[0];
        fy += f[1];
        torque += cross(r, f);
        shape_term += cross(r, shape.rho0_ddot[i]);
        i_rho += r[0] * r[0] + r[1] * r[1];
    }
    [fx, fy, torque, shape_term, i_rho]
}

/// Buffers of the compliant model's right-hand side ([`compliant_rhs`]) for N links.
#[derive(Debug, Clone)]
pub struct CompliantWorkspace {
    n: usize,
    /// `d rho_i / d kappa_j` at `j * N + i`, m.
    drho: Vec<Vec2>,
    /// The mass matrix of `(psi, kappa)` (N x N, row-major) and its Cholesky factor.
    mat: Vec<f64>,
    /// The generalised forces of `(psi, kappa)`, then the accelerations.
    rhs: Vec<f64>,
    /// Friction force on each link, N.
    force: Vec<Vec2>,
    /// Each segment's pressure moment `a_j(dp_j)`, N m (an input, filled by
    /// [`crate::model::actuator::compliant_pressure_rates`]).
    pub moment: Vec<f64>,
    /// External moments on the links (N m, counter-clockwise positive; zero
    /// unless set).
    pub link_moment: Vec<f64>,
}

impl CompliantWorkspace {
    /// Buffers for `n` links.
    pub fn new(n: usize) -> Self {
        CompliantWorkspace {
            n,
            drho: vec![[0.0; 2]; n * (n - 1)],
            mat: vec![0.0; n * n],
            rhs: vec![0.0; n],
            force: vec![[0.0; 2]; n],
            moment: vec![0.0; n - 1],
            link_moment: vec![0.0; n],
        }
    }
}

/// Time derivative of the body state and the curvature accelerations of a
/// compliant model (docs/model.md section 8.1) for the `tanh` law.
///
/// Lagrange's equations of the links (mass `m`, inertia `J`) joined by massless
/// elastic segments, in the coordinates `q = (p, psi, kappa)`:
/// `N m p_ddot = sum_i f_i` and, for `(psi, kappa)`,
/// `M [psi_ddot; kappa_ddot] = Q - m sum_i J_i^T a0_i`, where `M` is the mass matrix
/// (`I`, `m sum rho_i x d rho_i / d kappa_j`,
/// `m sum d rho_i / d kappa_j . d rho_i / d kappa_k + J sum d theta_i / d kappa_j d theta_i / d kappa_k`),
/// `a0_i` the link accelerations at `q_ddot = 0` (the velocity products), and `Q`
/// the generalised forces: the friction moments about the CoM and
/// `Q_j = sum_i f_i . d rho_i / d kappa_j`, the segments' `l2 (a_j - EI_j (kappa_j - b_j) - c_j kappa_dot_j)`,
/// and the external link moments through `d theta_i / d q`. `kappa`,
/// `kappa_dot` are the states; writes `dy[0..6]` and `kappa_ddot`. O(N^2) for the
/// Jacobian and the forces, O(N^3) for the mass matrix and its factorisation.
/// `shape` is filled as a side effect (with the actual rates; its
/// `rho0_ddot` are the velocity products).
#[allow(clippy::too_many_arguments)]
pub fn compliant_rhs<G: FrictionField>(
    model: &Model,
    ground: &G,
    shape: &mut Shape,
    ws: &mut CompliantWorkspace,
    kappa: &[f64],
    kappa_dot: &[f64],
    y: &[f64],
    dy: &mut [f64],
    kappa_ddot: &mut [f64],
) {
    let sp = model.spec();
    let n = model.n_links();
    let n_seg = n - 1;
    debug_assert_eq!(ws.n, n);
    kappa_ddot.iter_mut().for_each(|k| *k = 0.0);
    let jets = CurvatureJets {
        kappa,
        kappa_dot,
        kappa_ddot,
    };
    shape.compute(sp.l1, sp.l2, y[idx::PSI], y[idx::PSI_DOT], &jets, true);
    shape.kappa_jacobian(sp.l1, sp.l2, kappa, &mut ws.drho);
    let (vx, vy) = (y[idx::VX], y[idx::VY]);
    let (m, l2) = (sp.mass, sp.l2);
    let force = &mut ws.force;
    let [fx, fy, torque, shape_term, i_rho] = friction_sums(model, ground, shape, y, |i, f| force[i] = f);
    let torque = torque + ws.link_moment.iter().sum::<f64>();
    let nn = n as f64;
    compliant_mass_matrix(model, shape, &ws.drho, i_rho, &mut ws.mat);
    let rhs = &mut ws.rhs;
    rhs[0] = torque - m * shape_term;
    for j in 0..n_seg {
        let col = &ws.drho[j * n..(j + 1) * n];
        let mut q = 0.0;
        for ((d, f), a0) in col.iter().zip(&ws.force).zip(&shape.rho0_ddot) {
            q += (f[0] - m * a0[0]) * d[0] + (f[1] - m * a0[1]) * d[1];
        }
        let seg = ws.moment[j]
            - model.seg_stiffness[j] * (kappa[j] - model.seg_offset[j])
            - model.seg_damping[j] * kappa_dot[j];
        rhs[1 + j] = q + link_moment_force(&ws.link_moment, l2, j) + l2 * seg;
    }
    let mat = &mut ws.mat;
    cholesky_solve(mat, rhs, n);
    let nm = nn * m;
    dy[idx::PX] = vx;
    dy[idx::PY] = vy;
    dy[idx::PSI] = y[idx::PSI_DOT];
    dy[idx::VX] = fx / nm;
    dy[idx::VY] = fy / nm;
    dy[idx::PSI_DOT] = rhs[0];
    kappa_ddot.copy_from_slice(&rhs[1..n]);
}

/// What the compliant model's implicit step ([`compliant_implicit_velocity`])
/// solves for besides the shape: the targets of the momenta, the curvatures the
/// elastic moment starts from, the weight of the impulses and the start of the
/// iteration (docs/model.md section 8.4).
#[derive(Debug, Clone, Copy)]
pub struct CompliantStepInput<'a> {
    /// The predicted CoM, where the ground's friction patches are looked up, m.
    pub p_pred: [f64; 2],
    /// The target linear velocity (without friction), m/s.
    pub v_star: [f64; 2],
    /// The target angular momentum about the CoM (without friction), kg m^2/s.
    pub l_star: f64,
    /// The target rates `(psi_dot, kappa_dot)` of the curvature rows (their
    /// momenta are `M` times these at the end of the step).
    pub rate_star: &'a [f64],
    /// The curvatures at the end of the step are `kappa_base + h_eff kappa_dot`, 1/m.
    pub kappa_base: &'a [f64],
    /// The weight of the impulses (and of the rates in the curvatures), s.
    pub h_eff: f64,
    /// The start of the iteration, `(v, psi_dot, kappa_dot)` (N + 2 values).
    pub w0: &'a [f64],
    /// This solve is the next step of the one before it on the same workspace:
    /// start from the prediction of the last solution's tanh values instead.
    pub follows_previous: bool,
}

/// Buffers of the compliant model's implicit step for N links (N + 2 unknowns).
#[derive(Debug, Clone)]
pub struct CompliantStepWorkspace {
    nu: usize,
    /// The quadratic part of the objective (nu x nu, row-major), then its
    /// Hessian's Cholesky factor.
    a: Vec<f64>,
    hess: Vec<f64>,
    /// The linear part of the objective.
    b: Vec<f64>,
    /// The friction terms: `g_k` by rows (entry r of every term at `r * 2N ..`),
    /// weights `beta_k`, arguments, tanh values, changes of the arguments along a
    /// Newton step.
    g: Vec<f64>,
    /// Per term: the Hessian weights, then the gradient weights; and the rows of
    /// `g` times the Hessian weights.
    curv: Vec<f64>,
    fterm: Vec<f64>,
    gc: Vec<f64>,
    beta: Vec<f64>,
    x: Vec<f64>,
    th: Vec<f64>,
    th_trial: Vec<f64>,
    d: Vec<f64>,
    grad: Vec<f64>,
    dirn: Vec<f64>,
    /// The round-off scales of the gradient's rows: the friction part, then the
    /// quadratic part.
    fscale: Vec<f64>,
    /// The solution, `(v, psi_dot, kappa_dot)`.
    pub w: Vec<f64>,
    /// The tanh arguments and values at the last solution (valid if `has_last`),
    /// for the next solve's prediction.
    last_x: Vec<f64>,
    last_th: Vec<f64>,
    has_last: bool,
    /// Newton iterations of the last solve.
    pub iterations: u32,
}

impl CompliantStepWorkspace {
    /// Buffers for `n` links.
    pub fn new(n: usize) -> Self {
        let nu = n + 2;
        CompliantStepWorkspace {
            nu,
            a: vec![0.0; nu * nu],
            hess: vec![0.0; nu * nu],
            b: vec![0.0; nu],
            g: vec![0.0; 2 * n * nu],
            curv: vec![0.0; 2 * n],
            fterm: vec![0.0; 2 * n],
            gc: vec![0.0; 2 * n * nu],
            beta: vec![0.0; 2 * n],
            x: vec![0.0; 2 * n],
            th: vec![0.0; 2 * n],
            th_trial: vec![0.0; 2 * n],
            d: vec![0.0; 2 * n],
            grad: vec![0.0; nu],
            dirn: vec![0.0; nu],
            fscale: vec![0.0; 2 * nu],
            w: vec![0.0; nu],
            last_x: vec![0.0; 2 * n],
            last_th: vec![0.0; 2 * n],
            has_last: false,
            iterations: 0,
        }
    }
}

/// The implicit velocity step of a compliant model for the `tanh` law
/// (docs/model.md section 8.4): the new rates `w = (v, psi_dot, kappa_dot)` (N + 2
/// unknowns, into `step_ws.w`) minimise
///
/// `1/2 w^T M w - pi*^T w + h' sum_j l2 (1/2 (c_j + h' EI_j) kappa_dot_j^2 - r_j kappa_dot_j)
///   + h' sum_i (F_t,i phi(t_i . v_i) + F_n,i phi(n_i . v_i))`
///
/// with `M` the mass matrix at the shape of `shape`, the momentum targets `pi*`
/// (`N m v*`, `L*` and `M` times the curvature rows' target rates), and
/// `r_j = a_j - EI_j (kappa_base,j - b_j) + (loads)`, where the loads are the
/// external link moments and the links' velocity-product forces
/// `-m sum_i (d rho_i / d kappa_j) . a0_i` at the shape's rates. Its optimality
/// condition is the momentum balance of the step with the elastic moment at
/// `kappa_base + h' kappa_dot`, the damping, the pressure moment and the friction
/// at the new rates: strictly convex, solved by Newton's method with a line search
/// on the directional derivative.
///
/// `shape` holds the predicted shape at the end of the step, computed with its
/// predicted rates and `accel` (its `rho0_ddot` are the velocity products);
/// `ws.moment` the pressure moments at the end of the step. Returns the
/// solution's angular momentum about the CoM at that shape, kg m^2/s.
pub fn compliant_implicit_velocity<G: FrictionField>(
    model: &Model,
    ground: &G,
    shape: &Shape,
    kappa_pred: &[f64],
    ws: &mut CompliantWorkspace,
    step_ws: &mut CompliantStepWorkspace,
    step: &CompliantStepInput,
) -> f64 {
    let sp = model.spec();
    let n = model.n_links();
    let n_seg = n - 1;
    let nu = step_ws.nu;
    debug_assert_eq!(nu, n + 2);
    let (m, l2) = (sp.mass, sp.l2);
    let h = step.h_eff;
    shape.kappa_jacobian(sp.l1, sp.l2, kappa_pred, &mut ws.drho);
    let i_rho: f64 = shape.rho.iter().map(|r| r[0] * r[0] + r[1] * r[1]).sum();
    compliant_mass_matrix(model, shape, &ws.drho, i_rho, &mut ws.mat);
    let CompliantStepWorkspace { a, b, g, beta, .. } = step_ws;
    // the quadratic part: N m for the CoM, M for (psi, kappa), the damping and the
    // elastic moment at the end of the step on the curvature rates
    a.iter_mut().for_each(|v| *v = 0.0);
    a[0] = n as f64 * m;
    a[nu + 1] = n as f64 * m;
    for r in 0..n {
        for c in 0..n {
            a[(2 + r) * nu + 2 + c] = ws.mat[r * n + c];
        }
    }
    b[0] = n as f64 * m * step.v_star[0];
    b[1] = n as f64 * m * step.v_star[1];
    b[2] = step.l_star + h * ws.link_moment.iter().sum::<f64>();
    for j in 0..n_seg {
        let k = 3 + j;
        let (ei, c) = (model.seg_stiffness[j], model.seg_damping[j]);
        a[k * nu + k] += h * l2 * (c + h * ei);
        let col = &ws.drho[j * n..(j + 1) * n];
        let inertial: f64 = col
            .iter()
            .zip(&shape.rho0_ddot)
            .map(|(d, a0)| d[0] * a0[0] + d[1] * a0[1])
            .sum();
        let momentum: f64 = (0..n).map(|c| ws.mat[(1 + j) * n + c] * step.rate_star[c]).sum();
        let r = ws.moment[j] - ei * (step.kappa_base[j] - model.seg_offset[j]);
        b[k] = momentum + h * (l2 * r + link_moment_force(&ws.link_moment, l2, j) - m * inertial);
    }
    // the friction terms: d . v_i = g . w for d = t_i, n_i
    let kk = 2 * n;
    for i in 0..n {
        let u = shape.tangent[i];
        let nv = [-u[1], u[0]];
        let r = shape.rho[i];
        let s = ground.scale(step.p_pred[0] + r[0], step.p_pred[1] + r[1]);
        for (slot, d, f_max) in [(2 * i, u, s * model.link_ft[i]), (2 * i + 1, nv, s * model.link_fn[i])] {
            g[slot] = d[0];
            g[kk + slot] = d[1];
            g[2 * kk + slot] = cross(r, d);
            for j in 0..n_seg {
                let dr = ws.drho[j * n + i];
                g[(3 + j) * kk + slot] = d[0] * dr[0] + d[1] * dr[1];
            }
            beta[slot] = h * f_max;
        }
    }
    step_ws.w.copy_from_slice(step.w0);
    smooth_convex_solve(step_ws, sp.friction_eps, step.follows_previous);
    (0..n).map(|c| ws.mat[c] * step_ws.w[2 + c]).sum()
}

/// Newton's method on `1/2 w^T A w - b^T w + sum_k beta_k eps log cosh(g_k . w / eps)`
/// (strictly convex; `A` positive definite) of any dimension, with the rules of
/// [`smooth_velocity_solve`]: the start from `ws.w`, or, with `follows_previous`
/// (this problem is the next time step of the last one solved with `ws`), from the
/// prediction that every term keeps its previous tanh argument to first order
/// (one linear solve, as [`smooth_velocity_solve`]'s); the step length from the directional
/// derivative (the root of the decreasing slope on (0, 1] by safeguarded regula
/// falsi, accepted once the slope is down to [`LINE_TOL`] of its start); and the
/// stop once quadratic convergence predicts the next step to change no weighted
/// term's argument by more than [`NEWTON_ARG_TOL`] (in units of eps), or the
/// gradient is at the round-off of its own terms. Only the lower triangle of the
/// Hessian is built (the Cholesky factorisation reads no other).
fn smooth_convex_solve(ws: &mut CompliantStepWorkspace, eps: f64, follows_previous: bool) {
    let nu = ws.nu;
    let kk = ws.beta.len();
    let inv_eps = 1.0 / eps;
    let CompliantStepWorkspace {
        a,
        hess,
        b,
        g,
        curv,
        fterm,
        gc,
        beta,
        x,
        th,
        th_trial,
        d,
        grad,
        dirn,
        fscale,
        w,
        last_x,
        last_th,
        has_last,
        iterations,
        ..
    } = ws;
    // the round-off scale of the gradient's friction part does not depend on w
    for (f, gr) in fscale.iter_mut().zip(g.chunks_exact(kk)) {
        *f = gr.iter().zip(beta.iter()).map(|(p, q)| (p * q).abs()).sum::<f64>();
    }
    if follows_previous && *has_last {
        // the linearisation of every term at its last argument: one linear solve
        for ((cv, ft), ((&bk, &xk), &tk)) in curv
            .iter_mut()
            .zip(fterm.iter_mut())
            .zip(beta.iter().zip(last_x.iter()).zip(last_th.iter()))
        {
            let s2 = 1.0 - tk * tk;
            *cv = bk * inv_eps * s2;
            *ft = bk * (tk - s2 * xk);
        }
        hessian_lower(hess, a, g, curv, gc, nu);
        for ((r, &br), gr) in dirn.iter_mut().zip(b.iter()).zip(g.chunks_exact(kk)) {
            *r = br - dot(fterm, gr);
        }
        cholesky_solve(hess, dirn, nu);
        if dirn.iter().all(|v| v.is_finite()) {
            w.copy_from_slice(dirn);
        }
    }
    // x_k = g_k . w / eps
    combine_rows(x, g, w, inv_eps);
    for (tk, &xk) in th.iter_mut().zip(x.iter()) {
        *tk = tanh_fast(xk);
    }
    let mut prev_step: Option<f64> = None;
    *iterations = 0;
    for _ in 0..60 {
        *iterations += 1;
        // gradient and Hessian (its lower triangle) at w
        let mut converged = true;
        for (r, (gr, arow)) in grad.iter_mut().zip(a.chunks_exact(nu)).enumerate() {
            let (mut s, mut size) = (-b[r], b[r].abs());
            for (&arc, &wc) in arow.iter().zip(w.iter()) {
                s += arc * wc;
                size += (arc * wc).abs();
            }
            *gr = s;
            fscale[r + nu] = size;
        }
        for ((cv, ft), (&bk, &tk)) in curv.iter_mut().zip(fterm.iter_mut()).zip(beta.iter().zip(th.iter())) {
            *ft = bk * tk;
            *cv = bk * inv_eps * (1.0 - tk * tk);
        }
        for (gr, grow) in grad.iter_mut().zip(g.chunks_exact(kk)) {
            *gr += dot(fterm, grow);
        }
        hessian_lower(hess, a, g, curv, gc, nu);
        for r in 0..nu {
            if grad[r].abs() > 1e-14 * (fscale[r] + fscale[r + nu]) + 1e-300 {
                converged = false;
                break;
            }
        }
        if converged {
            break;
        }
        // the Newton direction: w - t dirn
        dirn.copy_from_slice(grad);
        cholesky_solve(hess, dirn, nu);
        if !dirn.iter().all(|v| v.is_finite()) {
            break;
        }
        let s0: f64 = grad.iter().zip(dirn.iter()).map(|(p, q)| p * q).sum();
        if s0.is_nan() || s0 <= 0.0 {
            break;
        }
        // the slope along -dw: q0 - t q1 + sum_k beta_k eps d_k tanh(x_k - t d_k)
        // (q0 = (A w - b) . dirn, q1 = dirn^T A dirn)
        let mut q0 = s0;
        let mut q1 = 0.0;
        for (arow, &dr) in a.chunks_exact(nu).zip(dirn.iter()) {
            let adw: f64 = arow.iter().zip(dirn.iter()).map(|(p, q)| p * q).sum();
            q1 += dr * adw;
        }
        combine_rows(d, g, dirn, inv_eps);
        for ((&dk, &bk), &tk) in d.iter().zip(beta.iter()).zip(th.iter()) {
            q0 -= bk * eps * dk * tk;
        }
        // the slope at t, the tanh values there into th_trial
        let mut slope = |t: f64| -> f64 {
            let mut s = q0 - t * q1;
            for (((tt, &xk), &dk), &bk) in th_trial.iter_mut().zip(x.iter()).zip(d.iter()).zip(beta.iter()) {
                *tt = tanh_fast(xk - t * dk);
                s += bk * eps * dk * *tt;
            }
            s
        };
        let mut t = 1.0;
        let s1 = slope(1.0);
        if s1 < -LINE_TOL * s0 {
            // regula falsi (Illinois) on the slope in (0, 1); the tanh values of
            // the last evaluation are those of the accepted point
            let (mut lo, mut slo, mut hi, mut shi) = (0.0, s0, 1.0, s1);
            let mut side = 0i32;
            for _ in 0..40 {
                t = (lo * shi - hi * slo) / (shi - slo);
                let st = slope(t);
                if st.abs() <= LINE_TOL * s0 {
                    break;
                }
                illinois(t, st, (&mut lo, &mut slo), (&mut hi, &mut shi), &mut side);
            }
        }
        let mut small = true;
        for (wr, &dr) in w.iter_mut().zip(dirn.iter()) {
            let new = *wr - t * dr;
            small &= (new - *wr).abs() <= 1e-15 * new.abs() + 1e-300;
            *wr = new;
        }
        let mut step = 0.0f64;
        for ((xk, &dk), &bk) in x.iter_mut().zip(d.iter()).zip(beta.iter()) {
            *xk -= t * dk;
            if bk != 0.0 {
                step = step.max(dk.abs());
            }
        }
        std::mem::swap(th, th_trial);
        if small {
            break;
        }
        // quadratic convergence, as in smooth_velocity_solve: after full steps of
        // sizes s_prev, s the next is about s^3 / s_prev^2 once s_prev <= 1, else s^2
        if t == 1.0 {
            let next = match prev_step {
                Some(sp) if sp > 0.0 && sp <= 1.0 => step * (step / sp) * (step / sp),
                _ => step * step,
            };
            if next <= NEWTON_ARG_TOL {
                break;
            }
            prev_step = Some(step);
        } else {
            prev_step = None;
        }
    }
    // the solution's arguments and tanh values for the next step's prediction
    last_x.copy_from_slice(x);
    last_th.copy_from_slice(th);
    *has_last = w.iter().all(|v| v.is_finite());
}

/// The lower triangle of `A + sum_k curv_k g_k g_k^T` (`nu x nu`, row-major)
/// into `h`, with `g` by rows (entry r of the K terms at `r * K ..`) and `gc` a
/// buffer of its size.
#[inline(always)]
fn hessian_lower(h: &mut [f64], a: &[f64], g: &[f64], curv: &[f64], gc: &mut [f64], nu: usize) {
    let kk = curv.len();
    for (gcr, gr) in gc.chunks_exact_mut(kk).zip(g.chunks_exact(kk)) {
        for ((o, &p), &c) in gcr.iter_mut().zip(gr).zip(curv) {
            *o = p * c;
        }
    }
    for r in 0..nu {
        let gcr = &gc[r * kk..(r + 1) * kk];
        for c in 0..=r {
            h[r * nu + c] = a[r * nu + c] + dot(gcr, &g[c * kk..(c + 1) * kk]);
        }
    }
}

/// `out = scale sum_r w_r g_r` over the rows `g_r` of `g` (each `out.len()` long).
#[inline(always)]
fn combine_rows(out: &mut [f64], g: &[f64], w: &[f64], scale: f64) {
    out.iter_mut().for_each(|v| *v = 0.0);
    for (gr, &wr) in g.chunks_exact(out.len()).zip(w) {
        for (o, &p) in out.iter_mut().zip(gr) {
            *o += wr * p;
        }
    }
    out.iter_mut().for_each(|v| *v *= scale);
}

#[inline(always)]
fn dot(p: &[f64], q: &[f64]) -> f64 {
    p.iter().zip(q).map(|(x, y)| x * y).sum()
}

/// The mass matrix of `(psi, kappa)` of a compliant model (docs/model.md section
/// 8.1; N x N, row-major, into `mat`) at the shape of `shape` with the Jacobian
/// columns `drho` and `i_rho = sum_i |rho_i|^2`.
fn compliant_mass_matrix(model: &Model, shape: &Shape, drho: &[Vec2], i_rho: f64, mat: &mut [f64]) {
    let sp = model.spec();
    let n = model.n_links();
    let (m, jl, l2) = (sp.mass, sp.inertia, sp.l2);
    let nn = n as f64;
    mat[0] = nn * jl + m * i_rho;
    for j in 0..n - 1 {
        let col = &drho[j * n..(j + 1) * n];
        let coupling: f64 = col.iter().zip(&shape.rho).map(|(d, r)| cross(*r, *d)).sum();
        mat[1 + j] = m * coupling;
        mat[(1 + j) * n] = m * coupling;
        for k in 0..=j {
            let colk = &drho[k * n..(k + 1) * n];
            let mm: f64 = col.iter().zip(colk).map(|(a, b)| a[0] * b[0] + a[1] * b[1]).sum();
            // J sum_i dtheta_i/dkappa_j dtheta_i/dkappa_k = J l2^2 (min(j, k) + 1 - (j + 1)(k + 1) / N)
            let rot = jl * l2 * l2 * ((k + 1) as f64 - (j + 1) as f64 * (k + 1) as f64 / nn);
            let v = m * mm + rot;
            mat[(1 + j) * n + 1 + k] = v;
            mat[(1 + k) * n + 1 + j] = v;
        }
    }
}

/// The generalised force on `kappa_j` of the external link moments, through
/// `d theta_i / d kappa_j = l2 ([j >= i] - (j + 1) / N)`.
fn link_moment_force(link_moment: &[f64], l2: f64, j: usize) -> f64 {
    let a_j = (j + 1) as f64 / link_moment.len() as f64;
    let mut q_ext = 0.0;
    for (i, &mi) in link_moment.iter().enumerate() {
        q_ext += mi * l2 * (if j >= i { 1.0 } else { 0.0 } - a_j);
    }
    q_ext
}

/// Solves `A x = b` in place for a symmetric positive definite `n x n` `A`
/// (row-major; overwritten by its Cholesky factor), `b` becoming `x`. A pivot that
/// is not positive makes `x` NaN (the caller's finiteness check reports it).
fn cholesky_solve(a: &mut [f64], b: &mut [f64], n: usize) {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            b.iter_mut().for_each(|x| *x = f64::NAN);
            return;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
}

/// The elastic energy of a compliant model's segments,
/// `sum_j l2 EI_j (kappa_j - b_j)^2 / 2`, J.
pub fn elastic_energy(model: &Model, kappa: &[f64]) -> f64 {
    let l2 = model.spec().l2;
    (0..model.n_segments())
        .map(|j| 0.5 * l2 * model.seg_stiffness[j] * (kappa[j] - model.seg_offset[j]).powi(2))
        .sum()
}

/// 2-D cross product `a x b` (the z component), m^2/s^2 etc.
#[inline(always)]
pub fn cross(a: Vec2, b: Vec2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Angular momentum about the CoM, `L = I psi_dot + m sum rho_i x rho0_dot_i`
/// (kg m^2/s), and the rotational inertia `I = N J + m sum |rho_i|^2`, from a
/// shape computed with `psi_dot = 0`.
pub fn angular_momentum_parts(model: &Model, shape: &Shape) -> (f64, f64) {
    let sp = model.spec();
    let (mut ls, mut i_rho) = (0.0, 0.0);
    for i in 0..model.n_links() {
        let r = shape.rho[i];
        ls += cross(r, shape.rho_dot[i]);
        i_rho += r[0] * r[0] + r[1] * r[1];
    }
    (sp.mass * ls, model.n_links() as f64 * sp.inertia + sp.mass * i_rho)
}

/// Angular momentum about the CoM of a shape computed with the full heading
/// rate: `sum_i J theta_dot_i + m rho_i x rho_dot_i`, kg m^2/s.
pub fn angular_momentum(model: &Model, shape: &Shape) -> f64 {
    let sp = model.spec();
    let mut l = 0.0;
    for i in 0..model.n_links() {
        l += sp.inertia * shape.theta_dot[i] + sp.mass * cross(shape.rho[i], shape.rho_dot[i]);
    }
    l
}

/// Kinetic energy of the whole body (translation and rotation of every link), J.
pub fn kinetic_energy(model: &Model, shape: &Shape, v: Vec2) -> f64 {
    let sp = model.spec();
    let mut e = 0.0;
    for i in 0..model.n_links() {
        let rd = shape.rho_dot[i];
        let (ux, uy) = (v[0] + rd[0], v[1] + rd[1]);
        e += 0.5 * sp.mass * (ux * ux + uy * uy) + 0.5 * sp.inertia * shape.theta_dot[i].powi(2);
    }
    e
}

/// Buffers of the implicit velocity step.
#[derive(Debug, Clone)]
pub struct ImplicitWorkspace {
    g: Vec<[f64; 3]>,
    c: Vec<f64>,
    beta: Vec<f64>,
    qp: contact::Workspace,
    newton: NewtonScratch,
    /// Result of the last exact Coulomb solve: true when certified.
    pub last_exact: bool,
    /// Number of steps whose Coulomb solve could not be certified exact.
    pub uncertified: u64,
}

impl ImplicitWorkspace {
    /// Buffers for `n` links.
    pub fn new(n: usize) -> Self {
        ImplicitWorkspace {
            g: vec![[0.0; 3]; 2 * n],
            c: vec![0.0; 2 * n],
            beta: vec![0.0; 2 * n],
            qp: contact::Workspace::new(2 * n),
            newton: NewtonScratch::default(),
            last_exact: true,
            uncertified: 0,
        }
    }
}

/// What one implicit velocity step ([`implicit_velocity`]) solves for, besides the
/// shape: where the body is predicted, its momentum without friction, the weight
/// of the friction impulse and the start of the iteration.
#[derive(Debug, Clone, Copy)]
pub struct VelocityStepInput {
    /// The predicted CoM, where the ground's friction patches are looked up, m.
    pub p_pred: [f64; 2],
    /// The target linear velocity (without friction), m/s.
    pub v_star: [f64; 2],
    /// The target angular momentum (without friction), kg m^2/s.
    pub l_star: f64,
    /// The weight of the friction impulse, s.
    pub h_eff: f64,
    /// The start of the iteration (not finite: none).
    pub w_warm: [f64; 3],
    /// This solve is the next step of the one before it on the same workspace.
    pub follows_previous: bool,
}

/// The per-step implicit (Moreau-type) body velocity update of docs/model.md section 5.
///
/// `shape` must hold the shape at `t_{n+1}` computed with the predicted heading
/// and `psi_dot = 0`, and `step.p_pred` the predicted CoM (where the ground's friction
/// patches are looked up) (so `rho_dot` is the shape-only velocity). Given the target
/// linear velocity `v_star` and angular momentum `l_star` (what they would be
/// without friction) and the friction impulse weight `h_eff` (all in `step`), solves for the new
/// body velocity `w = (v, psi_dot)`:
/// `min 1/2 (w - w*)^T M (w - w*) + h_eff sum_i m g (mu_t phi(t_i . v_i) + mu_n phi(n_i . v_i))`
/// with `phi = |.|` (exact Coulomb, solved exactly by [`contact`]) or
/// `phi = eps log cosh(. / eps)` (the `tanh` law, by Newton). `w_warm` starts the
/// iteration; with `follows_previous` (this solve is the next step of the one
/// before it on the same workspace) the `tanh` law starts from the prediction of
/// [`smooth_velocity_solve`] instead. Backward Euler is `v_star = v_n, l_star = L_n, h_eff = h`; BDF2 is
/// `v_star = (4 v_n - v_{n-1}) / 3` (likewise L) and `h_eff = 2 h / 3`. Returns the
/// velocity and the shape's `(L_shape, I)` ([`angular_momentum_parts`]), which the
/// next step reuses.
pub fn implicit_velocity<G: FrictionField>(
    model: &Model,
    ground: &G,
    shape: &Shape,
    ws: &mut ImplicitWorkspace,
    step: &VelocityStepInput,
) -> ([f64; 3], (f64, f64)) {
    let VelocityStepInput {
        p_pred,
        v_star,
        l_star,
        h_eff,
        w_warm,
        follows_previous,
    } = *step;
    let sp = model.spec();
    let n = model.n_links();
    let (ls, inertia) = angular_momentum_parts(model, shape);
    let nm = n as f64 * sp.mass;
    let m = [nm, nm, inertia];
    let w_star = [v_star[0], v_star[1], (l_star - ls) / inertia];
    for i in 0..n {
        let u = shape.tangent[i];
        let nv = [-u[1], u[0]];
        let r = shape.rho[i];
        let b = shape.rho_dot[i];
        let s = ground.scale(p_pred[0] + r[0], p_pred[1] + r[1]);
        for (slot, d, f_max) in [(2 * i, u, s * model.link_ft[i]), (2 * i + 1, nv, s * model.link_fn[i])] {
            ws.g[slot] = [d[0], d[1], cross(r, d)];
            ws.c[slot] = d[0] * b[0] + d[1] * b[1];
            ws.beta[slot] = h_eff * f_max;
        }
    }
    let w = match sp.friction {
        FrictionLaw::Coulomb => match ws.qp.solve(m, w_star, &ws.g, &ws.c, &ws.beta, w_warm) {
            Ok(sol) => {
                ws.last_exact = sol.exact;
                if !sol.exact {
                    ws.uncertified += 1;
                }
                sol.w
            }
            Err(_) => {
                // non-finite input (a state already blown up): leave it to the
                // caller's finiteness check
                ws.last_exact = false;
                ws.uncertified += 1;
                [f64::NAN; 3]
            }
        },
        FrictionLaw::Tanh => {
            let problem = VelocityProblem {
                m,
                w_star,
                g: &ws.g,
                c: &ws.c,
                beta: &ws.beta,
            };
            smooth_velocity_solve(&problem, sp.friction_eps, w_warm, follows_previous, &mut ws.newton)
        }
    };
    (w, (ls, inertia))
}

/// Buffers of [`smooth_velocity_solve`], one entry per friction term: the tanh
/// values at the current and at a trial point, the arguments, their changes along
/// a Newton step.
#[derive(Debug, Clone, Default)]
pub struct NewtonScratch {
    th: [Vec<f64>; 2],
    x: Vec<f64>,
    d: Vec<f64>,
    /// Sign changes along a Newton step: (step length, drop of the limit slope).
    breaks: Vec<(f64, f64)>,
    /// The tanh arguments and values at the solution of the last solve, and the
    /// number of terms they hold (0: none), for the next solve's prediction.
    last_x: Vec<f64>,
    last_th: Vec<f64>,
    last_len: usize,
}

impl NewtonScratch {
    fn resize(&mut self, k: usize) {
        if self.x.len() < k {
            let [t0, t1] = &mut self.th;
            for v in [t0, t1, &mut self.x, &mut self.d, &mut self.last_x, &mut self.last_th] {
                v.resize(k, 0.0);
            }
            self.breaks.reserve(k);
        }
    }
}

/// Predicted size of the next Newton step (the largest change of a tanh argument,
/// in units of `eps`) under which [`smooth_velocity_solve`] stops.
pub const NEWTON_ARG_TOL: f64 = 1e-6;

/// Fraction of the starting slope at which the line search of
/// [`smooth_velocity_solve`] accepts a step length.
pub const LINE_TOL: f64 = 0.4;

/// Newton's method on the smooth, strictly convex velocity problem of the
/// `tanh` law,
/// `min 1/2 (w - w*)^T M (w - w*) + sum_k beta_k eps log cosh((g_k . w + c_k) / eps)`,
/// whose optimality condition is the momentum balance with `tanh` friction at the
/// new velocity.
///
/// The step length comes from the directional derivative `grad(w - t dw) . dw`
/// on (0, 1], never from function values (near rest the decrease of the
/// objective is below its round-off while the gradient is still accurate): a
/// root search that starts at the root of the eps -> 0 limit of that slope when
/// the step is long (a full Newton step from a start where most terms are
/// saturated overshoots many times over), else at 1, then takes safeguarded
/// Newton steps on the slope (Illinois steps when those leave the bracket), and
/// stops once the slope is down to [`LINE_TOL`] of its start: the curvature
/// condition of a strong Wolfe line search. Stops when the gradient is at the
/// round-off of its own terms, or once quadratic convergence predicts the next
/// step below [`NEWTON_ARG_TOL`].
///
/// Start: `w0` (or `w_star` where `w0` is not finite); with `follows_previous`
/// (this problem is the next time step of the last one solved with `scratch`)
/// the prediction that every term keeps its previous tanh argument to first
/// order instead: one linear solve with the previous solution's tanh values,
/// slopes `s_k' = sech^2(x_k')` and arguments `x_k'`, in this problem's `g_k`,
/// `c_k`, `w*`: `(M + sum_k beta_k s_k' / eps g_k g_k^T) w =
/// M w* + sum_k beta_k (s_k' x_k' - tanh(x_k') - s_k' c_k / eps) g_k`,
/// i.e. a Newton step taken in each term's own argument. Wheels that stuck
/// (|x_k'| of order 1) keep sticking, sliding ones keep their friction force;
/// this holds across a valve switch, where the velocities jump, and saves
/// about a quarter of the Newton iterations of an environment step.
pub fn smooth_velocity_solve(
    problem: &VelocityProblem,
    eps: f64,
    w0: [f64; 3],
    follows_previous: bool,
    scratch: &mut NewtonScratch,
) -> [f64; 3] {
    let VelocityProblem { m, w_star, g, c, beta } = *problem;
    let kk = g.len();
    let (g, c, beta) = (&g[..kk], &c[..kk], &beta[..kk]);
    let inv_eps = 1.0 / eps;
    // the round-off scale of the gradient's friction part does not depend on w
    let mut fscale = [0.0; 3];
    for (gk, &bk) in g.iter().zip(beta) {
        for a in 0..3 {
            fscale[a] += bk * gk[a].abs();
        }
    }
    let mut w = if w0.iter().all(|x| x.is_finite()) { w0 } else { w_star };
    if follows_previous && scratch.last_len == kk {
        let problem = VelocityProblem { m, w_star, g, c, beta };
        if let Some(p) = predict_from_last(&problem, inv_eps, &scratch.last_x[..kk], &scratch.last_th[..kk]) {
            w = p;
        }
    }
    // per term: the tanh argument x_k = (g_k . w + c_k) / eps at w and its tanh;
    // along a Newton direction dw the argument is x_k - t d_k with d_k = g_k . dw / eps
    // two tanh buffers: the current point's and a trial point's, swapped by index
    scratch.resize(kk);
    let NewtonScratch {
        th: th_bufs,
        x,
        d,
        breaks,
        last_x,
        last_th,
        last_len,
    } = scratch;
    let (x, d) = (&mut x[..kk], &mut d[..kk]);
    let mut cur = 0;
    let args_at = |w: &[f64; 3], x: &mut [f64], th: &mut [f64]| {
        for (((xk, tk), gk), &ck) in x.iter_mut().zip(th.iter_mut()).zip(g).zip(c) {
            *xk = (gk[0] * w[0] + gk[1] * w[1] + gk[2] * w[2] + ck) * inv_eps;
            *tk = tanh_fast(*xk);
        }
    };
    args_at(&w, x, &mut th_bufs[0]);
    let mut prev_step: Option<f64> = None;
    for _ in 0..60 {
        let (th, th_trial) = {
            let [b0, b1] = th_bufs;
            if cur == 0 {
                (&b0[..kk], &mut b1[..kk])
            } else {
                (&b1[..kk], &mut b0[..kk])
            }
        };
        let mut grad = [0.0; 3];
        for a in 0..3 {
            grad[a] = m[a] * (w[a] - w_star[a]);
        }
        // Hessian M + sum_k beta_k / eps (1 - tanh_k^2) g_k g_k^T, its lower triangle
        let mut h = [m[0], 0.0, m[1], 0.0, 0.0, m[2]];
        for ((gk, &bk), &tk) in g.iter().zip(beta).zip(th) {
            let f = bk * tk;
            grad[0] += f * gk[0];
            grad[1] += f * gk[1];
            grad[2] += f * gk[2];
            let curv = bk * inv_eps * (1.0 - tk * tk);
            add_outer(&mut h, curv, gk);
        }
        if (0..3).all(|a| grad[a].abs() <= 1e-14 * (fscale[a] + m[a] * (w[a].abs() + w_star[a].abs())) + 1e-300) {
            break;
        }
        let Some(dw) = solve_spd3(&symmetric3(&h), &grad) else {
            break;
        };
        let s0 = grad[0] * dw[0] + grad[1] * dw[1] + grad[2] * dw[2];
        if s0.is_nan() || s0 <= 0.0 {
            break;
        }
        // the slope grad(w - t dw) . dw = q0 - t q1 + sum_k beta_k tanh(x_k - t d_k) eps d_k
        let mut q0 = 0.0;
        let mut q1 = 0.0;
        for a in 0..3 {
            q0 += m[a] * (w[a] - w_star[a]) * dw[a];
            q1 += m[a] * dw[a] * dw[a];
        }
        for (dk, gk) in d.iter_mut().zip(g) {
            *dk = (gk[0] * dw[0] + gk[1] * dw[1] + gk[2] * dw[2]) * inv_eps;
        }
        // the slope and its derivative in t, -dw^T H(w - t dw) dw (negative)
        let slope_at = |t: f64, th_t: &mut [f64]| -> (f64, f64) {
            let mut s = q0 - t * q1;
            let mut ds = -q1;
            for (((tt, &xk), &dk), &bk) in th_t.iter_mut().zip(x.iter()).zip(d.iter()).zip(beta) {
                let th = tanh_fast(xk - t * dk);
                *tt = th;
                let f = bk * eps * dk;
                s += f * th;
                ds -= f * dk * (1.0 - th * th);
            }
            (s, ds)
        };
        // Step length: near the root of the (decreasing) slope on (0, 1], or 1. The
        // first trial is the root of the slope of the eps -> 0 limit (tanh -> sign):
        // piecewise linear with a drop at each term's sign change, and far from the
        // solution, where most terms are saturated, close to the smooth root (a full
        // step overshoots it many times over); 1 when that limit has no root in (0, 1).
        // Then Newton on the slope inside the bracket, else an Illinois step. The
        // tanh values of the last evaluation are those of the accepted point.
        // (Only for a step that moves some term's argument by more than 1, i.e. a
        // wheel velocity by more than eps: closer in, the full step is the one.)
        let far = d.iter().any(|dk| dk.abs() > 3.0);
        let mut t = if far {
            sign_limit_root(q0, q1, x, d, beta, eps, breaks).unwrap_or(1.0)
        } else {
            1.0
        };
        let (mut lo, mut slo) = (0.0, s0);
        let (mut hi, mut shi) = (1.0, f64::NAN);
        let mut side = 0i32;
        for _ in 0..30 {
            let (st, dst) = slope_at(t, th_trial);
            if st.abs() <= LINE_TOL * s0 || (t == 1.0 && st > 0.0) {
                break;
            }
            illinois(t, st, (&mut lo, &mut slo), (&mut hi, &mut shi), &mut side);
            let tn = t - st / dst;
            t = if tn > lo && tn < hi {
                tn
            } else if shi.is_nan() {
                // no point with a negative slope yet: the full step
                1.0
            } else {
                (lo * shi - hi * slo) / (shi - slo)
            };
        }
        let new_w = [w[0] - t * dw[0], w[1] - t * dw[1], w[2] - t * dw[2]];
        let small = (0..3).all(|a| (new_w[a] - w[a]).abs() <= 1e-15 * new_w[a].abs() + 1e-300);
        w = new_w;
        let mut step = 0.0f64;
        for (xk, &dk) in x.iter_mut().zip(d.iter()) {
            *xk -= t * dk;
            step = step.max(dk.abs());
        }
        cur = 1 - cur;
        if small {
            break;
        }
        // Quadratic convergence: after full steps of sizes s_prev, s (the largest
        // change of a tanh argument, i.e. of a wheel velocity in units of eps) the
        // next would be about s^3 / s_prev^2 once s_prev is inside the region of
        // quadratic convergence (s_prev <= 1: within eps), else s^2 (the constant of
        // a tanh term is at most 1; a lucky drop from far out, 25 -> 0.07, says
        // nothing about the next). Once that is below NEWTON_ARG_TOL the iterate is
        // final: its velocities are exact to NEWTON_ARG_TOL * eps and its friction
        // forces to that fraction of their bound, and the tanh values of the
        // accepted point are already in `th`.
        if t == 1.0 {
            let next = match prev_step {
                Some(sp) if sp > 0.0 && sp <= 1.0 => step * (step / sp) * (step / sp),
                _ => step * step,
            };
            if next <= NEWTON_ARG_TOL {
                break;
            }
            prev_step = Some(step);
        } else {
            prev_step = None;
        }
    }
    // the solution's arguments and tanh values (those of the accepted point are in
    // th_bufs[cur]) for the next step's prediction
    last_x[..kk].copy_from_slice(x);
    last_th[..kk].copy_from_slice(&th_bufs[cur][..kk]);
    *last_len = if w.iter().all(|v| v.is_finite()) { kk } else { 0 };
    w
}

/// One update of the bracket `(lo, s(lo))`, `(hi, s(hi))` of the root of a
/// decreasing slope `s` with its value `st` at `t`, Illinois' way: the end kept
/// twice in a row has its slope halved (`side`: the end moved last, 1 low, -1 high).
#[inline(always)]
fn illinois(t: f64, st: f64, low: (&mut f64, &mut f64), high: (&mut f64, &mut f64), side: &mut i32) {
    let ((lo, slo), (hi, shi)) = (low, high);
    if st > 0.0 {
        *lo = t;
        *slo = st;
        if *side == 1 {
            *shi *= 0.5;
        }
        *side = 1;
    } else {
        *hi = t;
        *shi = st;
        if *side == -1 {
            *slo *= 0.5;
        }
        *side = -1;
    }
}

/// The start of [`smooth_velocity_solve`] predicted from the last solution's
/// tanh arguments `x_last` and values `th_last` (see there); None when the
/// linear solve fails or is not finite.
fn predict_from_last(problem: &VelocityProblem, inv_eps: f64, x_last: &[f64], th_last: &[f64]) -> Option<[f64; 3]> {
    let VelocityProblem { m, w_star, g, c, beta } = *problem;
    let mut h = [m[0], 0.0, m[1], 0.0, 0.0, m[2]];
    let mut r = [m[0] * w_star[0], m[1] * w_star[1], m[2] * w_star[2]];
    for ((gk, (&bk, &ck)), (&xk, &tk)) in g.iter().zip(beta.iter().zip(c)).zip(x_last.iter().zip(th_last)) {
        let s2 = 1.0 - tk * tk;
        let curv = bk * inv_eps * s2;
        add_outer(&mut h, curv, gk);
        let f = bk * (tk - s2 * xk) + curv * ck;
        r[0] -= f * gk[0];
        r[1] -= f * gk[1];
        r[2] -= f * gk[2];
    }
    solve_spd3(&symmetric3(&h), &r).filter(|w| w.iter().all(|v| v.is_finite()))
}

/// The root in (0, 1) of the line-search slope of [`smooth_velocity_solve`] in
/// the limit eps -> 0, `S(t) = q0 - t q1 + sum_k beta_k eps d_k sgn(x_k - t d_k)`:
/// decreasing, linear between the terms' sign changes `t_k = x_k / d_k`, where it
/// drops by `2 beta_k eps |d_k|`. None when it has no root in (0, 1).
fn sign_limit_root(
    q0: f64,
    q1: f64,
    x: &[f64],
    d: &[f64],
    beta: &[f64],
    eps: f64,
    breaks: &mut Vec<(f64, f64)>,
) -> Option<f64> {
    breaks.clear();
    let mut s = q0;
    for ((&xk, &dk), &bk) in x.iter().zip(d).zip(beta) {
        let w = bk * eps * dk;
        let sign0 = if xk != 0.0 { xk.signum() } else { -dk.signum() };
        s += w * sign0;
        let tk = xk / dk;
        if tk > 0.0 && tk < 1.0 {
            breaks.push((tk, 2.0 * w.abs()));
        }
    }
    if !(s > 0.0 && q1 > 0.0) {
        return None;
    }
    breaks.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
    let mut t0 = 0.0;
    for &(tk, drop) in breaks.iter() {
        let before = s - q1 * (tk - t0);
        if before <= 0.0 {
            return Some(t0 + s / q1);
        }
        s = before - drop;
        if s <= 0.0 {
            return Some(tk);
        }
        t0 = tk;
    }
    let t = t0 + s / q1;
    (t < 1.0).then_some(t)
}

/// `h += curv g g^T` on the lower triangle `h = [h00, h10, h11, h20, h21, h22]`
/// of a symmetric 3x3 matrix.
#[inline(always)]
fn add_outer(h: &mut [f64; 6], curv: f64, g: &[f64; 3]) {
    h[0] += curv * g[0] * g[0];
    h[1] += curv * g[1] * g[0];
    h[2] += curv * g[1] * g[1];
    h[3] += curv * g[2] * g[0];
    h[4] += curv * g[2] * g[1];
    h[5] += curv * g[2] * g[2];
}

/// The symmetric 3x3 matrix of the lower triangle `h` of [`add_outer`].
#[inline(always)]
fn symmetric3(h: &[f64; 6]) -> [[f64; 3]; 3] {
    [[h[0], h[1], h[3]], [h[1], h[2], h[4]], [h[3], h[4], h[5]]]
}

/// Solves `A x = b` for a symmetric positive definite 3x3 `A` by Cholesky.
pub(crate) fn solve_spd3(a: &[[f64; 3]; 3], b: &[f64; 3]) -> Option<[f64; 3]> {
    // `partial_cmp` so that a NaN pivot also fails
    let positive = |x: f64| x.partial_cmp(&0.0) == Some(std::cmp::Ordering::Greater);
    let l00 = a[0][0].sqrt();
    if !positive(l00) {
        return None;
    }
    let l10 = a[1][0] / l00;
    let l20 = a[2][0] / l00;
    let d1 = a[1][1] - l10 * l10;
    if !positive(d1) {
        return None;
    }
    let l11 = d1.sqrt();
    let l21 = (a[2][1] - l20 * l10) / l11;
    let d2 = a[2][2] - l20 * l20 - l21 * l21;
    if !positive(d2) {
        return None;
    }
    let l22 = d2.sqrt();
    let y0 = b[0] / l00;
    let y1 = (b[1] - l10 * y0) / l11;
    let y2 = (b[2] - l20 * y0 - l21 * y1) / l22;
    let x2 = y2 / l22;
    let x1 = (y1 - l21 * x2) / l11;
    let x0 = (y0 - l10 * x1 - l20 * x2) / l00;
    Some([x0, x1, x2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// A velocity problem of 2N friction terms like those of a snake step: unit
    /// directions with lever arms, shape velocities `c`, weights `beta`.
    struct Problem {
        m: [f64; 3],
        w_star: [f64; 3],
        g: Vec<[f64; 3]>,
        c: Vec<f64>,
        beta: Vec<f64>,
    }

    impl Problem {
        fn view(&self) -> VelocityProblem<'_> {
            VelocityProblem {
                m: self.m,
                w_star: self.w_star,
                g: &self.g,
                c: &self.c,
                beta: &self.beta,
            }
        }
    }

    fn problem(n: usize, phase: f64, jump: f64) -> Problem {
        let mut g = Vec::new();
        let mut c = Vec::new();
        let mut beta = Vec::new();
        for i in 0..n {
            let s = i as f64 / (n - 1) as f64 - 0.5;
            let a = 0.6 * (2.0 * std::f64::consts::PI * s + phase).sin();
            let r = [0.2 * s, 0.02 * (phase + 3.0 * s).cos()];
            let u = [a.cos(), a.sin()];
            let nv = [-u[1], u[0]];
            let b = [0.03 * (phase + 5.0 * s).cos() + jump, 0.05 * (phase - 4.0 * s).sin()];
            for (d, mu) in [(u, 0.1), (nv, 1.0)] {
                g.push([d[0], d[1], r[0] * d[1] - r[1] * d[0]]);
                c.push(d[0] * b[0] + d[1] * b[1]);
                beta.push(0.05 * 0.05 * mu);
            }
        }
        Problem {
            m: [0.05, 0.05, 1e-4],
            w_star: [0.01 * phase.cos(), 0.004 * phase.sin(), 0.05 * phase.cos()],
            g,
            c,
            beta,
        }
    }

    /// The gradient of the objective at `w`, relative to the friction bound.
    fn relative_gradient(p: &Problem, eps: f64, w: [f64; 3]) -> f64 {
        let mut grad = [0.0; 3];
        let mut scale = [0.0; 3];
        for a in 0..3 {
            grad[a] = p.m[a] * (w[a] - p.w_star[a]);
        }
        for ((gk, &ck), &bk) in p.g.iter().zip(&p.c).zip(&p.beta) {
            let th = ((gk[0] * w[0] + gk[1] * w[1] + gk[2] * w[2] + ck) / eps).tanh();
            for a in 0..3 {
                grad[a] += bk * th * gk[a];
                scale[a] += bk * gk[a].abs();
            }
        }
        (0..3).map(|a| grad[a].abs() / scale[a]).fold(0.0, f64::max)
    }

    /// The solution polished by plain Newton steps with libm's tanh (from a
    /// start already within the region of quadratic convergence).
    fn polished(p: &Problem, eps: f64, mut w: [f64; 3]) -> [f64; 3] {
        for _ in 0..8 {
            let mut grad = [0.0; 3];
            let mut h = [[0.0; 3]; 3];
            for a in 0..3 {
                grad[a] = p.m[a] * (w[a] - p.w_star[a]);
                h[a][a] = p.m[a];
            }
            for ((gk, &ck), &bk) in p.g.iter().zip(&p.c).zip(&p.beta) {
                let th = ((gk[0] * w[0] + gk[1] * w[1] + gk[2] * w[2] + ck) / eps).tanh();
                for a in 0..3 {
                    grad[a] += bk * th * gk[a];
                    for b in 0..3 {
                        h[a][b] += bk / eps * (1.0 - th * th) * gk[a] * gk[b];
                    }
                }
            }
            let dw = solve_spd3(&h, &grad).expect("positive definite");
            for a in 0..3 {
                w[a] -= dw[a];
            }
        }
        w
    }

    /// The largest difference of a term's argument between `u` and `v`, in eps.
    fn arg_distance(p: &Problem, eps: f64, u: [f64; 3], v: [f64; 3]) -> f64 {
        p.g.iter()
            .map(|gk| ((gk[0] * (u[0] - v[0]) + gk[1] * (u[1] - v[1]) + gk[2] * (u[2] - v[2])) / eps).abs())
            .fold(0.0, f64::max)
    }

    #[test]
    fn the_predicted_start_changes_the_path_not_the_solution() {
        // a sequence of time steps (the problem drifts; valve switches make the
        // shape velocities jump): solved warm, from the previous solution's
        // prediction, and cold, from w*: both optimal (gradient below 1e-5 of the
        // friction bound) and within 1e-4 eps of the exact solution in every
        // term's argument
        let eps = 1e-3;
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        for n in [5, 8, 12] {
            let (mut warm, mut cold) = (NewtonScratch::default(), NewtonScratch::default());
            let mut jump = 0.0;
            for step in 0..300 {
                if rng.random::<f64>() < 0.2 {
                    jump = rng.random_range(-0.02..0.02);
                }
                let p = problem(n, 0.05 * step as f64, jump);
                let nan = [f64::NAN; 3];
                let ww = smooth_velocity_solve(&p.view(), eps, nan, step > 0, &mut warm);
                let wc = smooth_velocity_solve(&p.view(), eps, nan, false, &mut cold);
                let (rw, rc) = (relative_gradient(&p, eps, ww), relative_gradient(&p, eps, wc));
                assert!(rw < 1e-5, "N = {n}, step {step}: warm solution not optimal: {rw:e}");
                assert!(rc < 1e-5, "N = {n}, step {step}: cold solution not optimal: {rc:e}");
                let exact = polished(&p, eps, wc);
                let (ew, ec) = (arg_distance(&p, eps, ww, exact), arg_distance(&p, eps, wc, exact));
                // the stopping rule predicts 1e-6; measured up to 3e-5 (cold) here
                assert!(
                    ew < 1e-4,
                    "N = {n}, step {step}: warm solution {ew:e} eps from the exact one"
                );
                assert!(
                    ec < 1e-4,
                    "N = {n}, step {step}: cold solution {ec:e} eps from the exact one"
                );
            }
        }
    }

    #[test]
    fn a_prediction_from_another_problem_size_is_not_used() {
        // the terms of the last solve must match this problem's (else: w0)
        let eps = 1e-3;
        let mut s = NewtonScratch::default();
        let p5 = problem(5, 0.3, 0.0);
        let p7 = problem(7, 0.3, 0.0);
        let nan = [f64::NAN; 3];
        smooth_velocity_solve(&p5.view(), eps, nan, false, &mut s);
        let w = smooth_velocity_solve(&p7.view(), eps, nan, true, &mut s);
        assert!(relative_gradient(&p7, eps, w) < 1e-4);
    }
}
