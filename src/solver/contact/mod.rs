//! Exact solver for the implicit Coulomb-friction step of a planar body.
//!
//! # Problem
//!
//! Given a diagonal positive mass `M = diag(m)`, a free velocity `w*` and `K` friction terms
//! `(g_k, c_k, β_k)` with `β_k ≥ 0`, find
//!
//! ```text
//!     w = argmin_w  ½ (w − w*)ᵀ M (w − w*) + Σ_k β_k |g_k·w + c_k| .
//! ```
//!
//! The objective is strictly convex, so `w` is unique. In the snake simulator `w = (vx, vy, ψ̇)`
//! is the body velocity, `z_k = g_k·w + c_k` is one component (tangential or normal) of one
//! link's velocity `v = A w + b`, and `β_k = h · m_link · g · μ`.
//!
//! # Optimality (KKT)
//!
//! `M (w − w*) + Σ_k λ_k g_k = 0` with `λ_k = β_k sign(z_k)` if `z_k ≠ 0` ("slip") and
//! `λ_k ∈ [−β_k, β_k]` if `z_k = 0` ("stick").
//!
//! # Scaled coordinates
//!
//! With `u = M^{1/2} w`, `a_k = M^{-1/2} g_k`, `â_k = a_k/|a_k|`, `ĉ_k = c_k/|a_k|` and
//! `b_k = β_k |a_k|` the problem becomes `min_u ½|u − u*|² + Σ_k b_k |d_k(u)|` with the
//! signed distance `d_k(u) = â_k·u + ĉ_k` of `u` to the plane of term `k`. Terms with
//! `β_k = 0` or `g_k = 0` are constant and dropped ("inactive", `λ_k = 0`).
//! Writing `|d| = max_{|ν|≤b} ν d` gives the **dual box QP**
//!
//! ```text
//!     min_ν  ½ |Âᵀν|² − νᵀ(Â u* + ĉ)   s.t.  −b_k ≤ ν_k ≤ b_k ,     u = u* − Âᵀν ,
//! ```
//!
//! whose Hessian `ÂÂᵀ` has rank ≤ 3: the multipliers `ν_k = λ_k |a_k|` are in general *not*
//! unique (e.g. more than three sticking terms), while `u` always is.
//!
//! # Algorithm
//!
//! 1. **Phase 1 – smoothed Newton with continuation.** Replace `b_k|d|` by its Huber
//!    smoothing, multiplier `ν_k(d) = clamp(κ_k d, −b_k, b_k)`, stiffness
//!    `κ_k = ρ max(1, b_k/G)` with `G = |u*| + Σ b_k|ĉ_k| / Σ b_k` a geometric scale: the stick
//!    band `|d| ≤ min(b_k, G)/ρ` is then narrow whether friction is weak or dominant. The
//!    smoothed objective is strongly convex, C¹ and piecewise quadratic in 3 unknowns.
//!    Semismooth Newton: the generalized Hessian `I + Σ_band κ_k â_k â_kᵀ` is inverted in an
//!    orthonormal basis of the band normals (so `κ ≫ 1/ε` stays accurate), and the line
//!    search is exact (the derivative along the ray is piecewise linear; its breakpoints are
//!    sorted and walked). A full step that keeps the piece is the exact smoothed minimiser.
//!    Start at `w_warm`; `ρ ∈ {1e4, 1e8, 1e12, 1e16}` until phase 2 certifies.
//! 2. **Phase 2 – exact active-set polish.** From the smoothed solution read the stick set
//!    `S = {k : |κ_k d_k| ≤ b_k}` and the slip signs `σ_k = sign(d_k)`, and solve the
//!    equality-constrained QP `min ½|u − r|²  s.t. d_k(u) = 0 (k ∈ S)` with
//!    `r = u* − Σ_slip σ_k b_k â_k`: a pivoted Gram–Schmidt picks `rank ≤ 3` independent
//!    rows (`N_B = L Q`), `u = P⊥ r + Qᵀ e` with `L e = −ĉ_B` (`P⊥ = 0` for rank 3, so exact
//!    data stay exact), refined once along `Q`. The sticking equations are *solved*, not
//!    approached; the result is finally refined in the caller's coordinates so that
//!    `z_k = g_k·w + c_k` of the basis rows vanishes to round-off there too.
//! 3. **Certificate.** Check that dependent stick rows are consistent and slip signs are kept
//!    (tolerances from a round-off analysis), then find stick multipliers with
//!    `Σ_S ν_k â_k = r − u`, `|ν_k| ≤ b_k`: if `|S| = rank` they are unique (`Lᵀν = Q(r − u)`
//!    and a box check); otherwise (degenerate: more than `rank` sticking terms) a feasibility
//!    LP with `rank ≤ 3` equality rows is solved by a bounded-variable phase-1 simplex
//!    (Bland's rule, finite), warm-started from the smoothed multipliers. A passing check *is*
//!    a KKT certificate; the final numbers are recomputed in the caller's coordinates.
//!
//!    What the final check certifies, with `own_k = Σ_i |g_ki w_i| + |c_k|` (the round-off
//!    scale of evaluating `z_k`) and `τ` = [`CERTIFICATE_TOLERANCE`]: stationarity and the
//!    multiplier boxes to `τ` relative to the force scale; every sticking term
//!    `|z_k| ≤ r_k + τ own_k`; every slipping term `−σ_k z_k ≤ r_k + τ (own_k + soft_k)`.
//!    Here `r_k` is the round-off that the basis stick equations pass on to term `k`: they
//!    fix `w` along their span only to their own round-off `s_i = own_{B_i}`, which moves
//!    `w` by at most `δw = diag(M^{-1/2}) |Qᵀ| |L⁻¹| (s/|a_B|)` (`|·|` entrywise), so
//!    `r_k = 16 ε min(|g_k|·δw, |a_k| |M^{1/2} w|, own_k + |a_k| Σ_i s_i/|a_{B_i}|)`: the
//!    propagated round-off, never more than the normwise round-off of `z_k` in the mass
//!    metric nor than the round-off of all the equations involved without amplification by
//!    the basis' conditioning. `r_k` is some units of `ε` of the velocity scale, far below
//!    `τ`, so the certificate is the exact KKT system up to relative round-off; it matters
//!    only where `own_k` is itself round-off of other velocities. That is the case for a
//!    small, stiff snake (`J`, `l2` tiny: friction dominates inertia, the step is nearly the
//!    quasi-static balance) whose middle link sits at rest at the centre of mass: its two
//!    sticking rows have no lever arm (`g_kψ = 0`) and `c_k = 0`, so `own_k = |g_k||w|` is
//!    just the round-off left in `(vx, vy)` by the rotation rows; no backward-stable solve
//!    makes `|z_k| ≤ τ own_k` there, and without `r_k` most such steps went uncertified.
//! 4. **Repair / fallback.** On failure the offending term is moved (slip → stick when its
//!    sign flipped; stick → slip when its multiplier left the box, or — when the LP proves
//!    infeasibility — the term pushing hardest along the LP's separating direction) and the
//!    polish is retried a few times before a stiffer phase 1. If nothing certifies, the best
//!    point seen (lowest true objective) is returned with `exact = false` and in-box smoothed
//!    multipliers. Never NaN, never a panic.
//!
//! All loops are bounded, nothing allocates inside [`Workspace::solve`], and the result is a
//! deterministic function of the inputs (the workspace contents never influence it).
//!
//! # Limitations
//!
//! * Exactness is relative to round-off of a backward-stable computation: where large
//!   friction forces nearly cancel (`β |M^{-1/2} g| ≫ |M^{1/2} w|`) the slip distances are
//!   only determined to `ε` times those forces, and the certificate accounts for that.
//! * Families of *nearly* (not exactly) parallel normals, with angles between ~1e-12 and
//!   ~1e-6 in the mass-scaled metric, whose planes nearly meet in one point are numerically
//!   ill-posed for the stick/slip decision; there `exact = false` can occur (the returned
//!   point is then still near-optimal). Exactly parallel or duplicated rows are fine.

use std::fmt;

/// Threshold on the relative certificate quantities under which [`Solution::exact`] is set.
pub const CERTIFICATE_TOLERANCE: f64 = 1e-11;

/// Huber stiffnesses of the phase-1 continuation (dimensionless in scaled coordinates).
const STIFFNESS_STAGES: [f64; 4] = [1e4, 1e8, 1e12, 1e16];
/// Newton iterations per continuation stage.
const MAX_NEWTON_PER_STAGE: u32 = 40;
/// Active-set repairs per continuation stage.
const MAX_REPAIRS: u32 = 6;
/// Rows whose Gram–Schmidt residual (rows normalised) is below this are dependent.
const RANK_TOL: f64 = 1e-12;
/// Rank tolerance of the stick basis inside the Newton direction.
const NEWTON_RANK_TOL: f64 = 1e-12;
/// Relative tolerance on plane distances (stick consistency, slip signs).
const GAP_TOL: f64 = 1e-12;
/// Relative accuracy assumed for `P⊥ r` (a sum of up to `K` friction forces).
const SOFT_TOL: f64 = 1e-13;
/// Relative tolerance on multiplier box violations before clamping.
const BOX_TOL: f64 = 1e-12;
/// Relative residual accepted by the multiplier feasibility LP.
const LP_TOL: f64 = 1e-13;
/// Reduced-cost tolerance of the simplex.
const RC_TOL: f64 = 1e-12;
/// Relative pivot tolerance of the simplex ratio test.
const PIV_TOL: f64 = 1e-11;
/// Units of round-off allowed for the error that the basis stick equations pass on to the
/// other terms (`r_k` of the certificate: a few dot products and one triangular solve per
/// refinement step).
const ROUNDOFF_GROWTH: f64 = 16.0;

const STICK: u8 = 0;
const SLIP_POS: u8 = 1;
const SLIP_NEG: u8 = 2;

/// Classification of one term in the returned solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TermState {
    /// `β_k = 0` or `g_k = 0` (or `β_k |M^{-1/2} g_k|` underflows to 0): the term is
    /// constant, `λ_k = 0`.
    Inactive,
    /// `z_k = 0` (to round-off) and `λ_k ∈ [−β_k, β_k]`.
    Stick,
    /// `z_k ≥ 0` and `λ_k = +β_k`.
    SlipPositive,
    /// `z_k ≤ 0` and `λ_k = −β_k`.
    SlipNegative,
}

/// Invalid input to [`Workspace::solve`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SolveError {
    /// `g`, `c` and `beta` must have the same length.
    LengthMismatch {
        /// Length of `g`.
        g: usize,
        /// Length of `c`.
        c: usize,
        /// Length of `beta`.
        beta: usize,
    },
    /// More terms than the workspace was created for.
    CapacityExceeded {
        /// Number of terms passed.
        terms: usize,
        /// [`Workspace::capacity`].
        capacity: usize,
    },
    /// A mass entry is not finite and positive.
    InvalidMass {
        /// Component.
        index: usize,
        /// Offending value.
        value: f64,
    },
    /// A friction weight is negative.
    NegativeBeta {
        /// Term.
        index: usize,
        /// Offending value.
        value: f64,
    },
    /// A NaN or infinite input.
    NonFinite {
        /// Argument name (`"w_star"`, `"g"`, `"c"` or `"beta"`).
        what: &'static str,
        /// Term or component.
        index: usize,
    },
    /// `β_k |M^{-1/2} g_k|` (or `c_k / |M^{-1/2} g_k|`) overflows `f64`.
    Overflow {
        /// Term.
        index: usize,
    },
}

impl fmt::Display for SolveError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SolveError::LengthMismatch { g, c, beta } => {
                write!(f, "length mismatch: g has {g} terms, c has {c}, beta has {beta}")
            }
            SolveError::CapacityExceeded { terms, capacity } => {
                write!(f, "{terms} terms exceed the workspace capacity of {capacity}")
            }
            SolveError::InvalidMass { index, value } => {
                write!(f, "mass[{index}] = {value} is not finite and positive")
            }
            SolveError::NegativeBeta { index, value } => {
                write!(f, "beta[{index}] = {value} is negative")
            }
            SolveError::NonFinite { what, index } => {
                write!(f, "{what}[{index}] is not finite")
            }
            SolveError::Overflow { index } => {
                write!(f, "term {index}: beta * |M^-1/2 g| overflows")
            }
        }
    }
}

impl std::error::Error for SolveError {}

/// Result of [`Workspace::solve`] together with its optimality certificate.
///
/// The certificate quantities are dimensionless and computed in the original coordinates
/// from the returned `w` and the multipliers `λ` (see [`Workspace::multipliers`]). With
/// `F = |M^{1/2} w*| + |M^{1/2} w| + Σ_active β_k |M^{-1/2} g_k|` (a bound on every force
/// in the problem, in the mass-scaled norm):
/// * `stationarity_residual = |M^{-1/2} (M (w − w*) + Σ λ_k g_k)| / F`,
/// * `box_violation = max_stick (|λ_k| − β_k)₊ |M^{-1/2} g_k| / (|M^{1/2} w*| + Σ β_k
///   |M^{-1/2} g_k|)`, measured *before* the multipliers were clamped into their boxes (the
///   returned ones satisfy `|λ_k| ≤ β_k` exactly),
/// * `stick_gap = max_stick (|z_k| − r_k)₊ / (Σ_i |g_ki w_i| + |c_k|)`: relative to the
///   round-off scale of evaluating `z_k = g_k·w + c_k` itself, so sticking really means
///   `z_k = 0` to round-off in the caller's coordinates; `r_k` (a few units of `ε` of the
///   velocity scale) is the round-off that the independent sticking equations pass on to
///   term `k` through `w` (module documentation, "Certificate"; `r_k = 0` for an
///   uncertified fallback),
/// * `slip_sign_violation = max_slip (−σ_k z_k − r_k)₊ / (Σ_i |g_ki w_i| + |c_k| + |M^{-1/2} g_k|·s_k)`
///   with `s_k = 10⁻¹³ p_k R`: `R` is the magnitude of the friction forces that balance in
///   the directions not fixed by the sticking equations (where `w` is only determined to
///   `ε R`) and `p_k` the part of term `k`'s normal along those directions (`s_k = F` for an
///   uncertified fallback).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// The minimiser.
    pub w: [f64; 3],
    /// Number of terms reported as [`TermState::Stick`].
    pub stick_count: usize,
    /// `true` when the active-set polish produced a KKT certificate and all certificate
    /// quantities are below [`CERTIFICATE_TOLERANCE`].
    pub exact: bool,
    /// Newton iterations plus polish attempts.
    pub iterations: u32,
    /// Relative stationarity residual (see the type documentation).
    pub stationarity_residual: f64,
    /// Relative multiplier box violation before clamping.
    pub box_violation: f64,
    /// Relative largest `|z_k|` over sticking terms.
    pub stick_gap: f64,
    /// Relative largest sign violation over slipping terms.
    pub slip_sign_violation: f64,
    /// Objective value at `w`.
    pub objective: f64,
}

/// Why a polish candidate failed its certificate.
#[derive(Debug, Clone, Copy)]
enum Fail {
    /// A slipping term crossed its plane.
    Sign(usize),
    /// A dependent sticking row is inconsistent with the others.
    Inconsistent(usize),
    /// A stick term must slip (`true`: positive side): its unique multiplier left the box,
    /// or the multiplier LP proved the stick set infeasible and this term pushes hardest.
    Release(usize, bool),
    /// The stick multipliers cannot be chosen inside their boxes (degenerate case).
    Infeasible,
}

/// Independent stick rows found by the polish: `N_B = L Q` with orthonormal rows `Q`.
#[derive(Debug, Clone, Copy, Default)]
struct StickBasis {
    q: [[f64; 3]; 3],
    l: [[f64; 3]; 3],
    rows: [usize; 3],
    rank: usize,
}

/// Preallocated buffers for [`Workspace::solve`]; create once, reuse every time step.
#[derive(Debug, Clone)]
pub struct Workspace {
    capacity: usize,
    terms: usize,
    active: usize,
    /// Original index of each active term.
    idx: Vec<usize>,
    /// `â_j`.
    dir: Vec<[f64; 3]>,
    /// `ĉ_j`.
    off: Vec<f64>,
    /// `b_j`.
    bound: Vec<f64>,
    /// `|a_j|`.
    anorm: Vec<f64>,
    /// `d_j` at the current point.
    dist: Vec<f64>,
    /// Huber stiffness `κ_j` of the current stage.
    kappa: Vec<f64>,
    /// Line-search breakpoints `(t, slope change)`.
    breaks: Vec<(f64, f64)>,
    /// Gram–Schmidt residuals of the stick rows.
    resid: Vec<[f64; 3]>,
    /// Smoothed (phase-1) multipliers.
    nu: Vec<f64>,
    /// Certified (phase-2) multipliers of sticking terms.
    nu_pol: Vec<f64>,
    /// Classification `STICK`, `SLIP_POS`, `SLIP_NEG`.
    cls: Vec<u8>,
    lp_cols: Vec<[f64; 3]>,
    lp_bound: Vec<f64>,
    lp_x: Vec<f64>,
    lp_basic: Vec<bool>,
    lp_map: Vec<usize>,
    lambda: Vec<f64>,
    state: Vec<TermState>,
    /// Last finite point produced by the polish (certified or not).
    candidate: Option<[f64; 3]>,
    /// Magnitude of the forces summed into `r` (last polish).
    rabs: f64,
    /// Stick basis of the last successful polish.
    basis: StickBasis,
}

mod certificate;
mod linalg;
mod newton;
mod polish;
mod simplex;
#[cfg(test)]
mod tests;

use linalg::*;

/// The convex velocity problem of one implicit step,
/// `min_w ½ (w − w*)ᵀ diag(m) (w − w*) + Σ_k β_k φ(g_k·w + c_k)`: with `φ = |·|` (exact
/// Coulomb friction) solved by [`Workspace::solve`], with the `tanh` law's smoothing by
/// [`crate::solver::dynamics::smooth_velocity_solve`].
#[derive(Debug, Clone, Copy)]
pub struct VelocityProblem<'a> {
    /// The diagonal of the mass matrix `M`.
    pub m: [f64; 3],
    /// The free velocity `w*` (the velocity without friction).
    pub w_star: [f64; 3],
    /// The terms' directions `g_k`.
    pub g: &'a [[f64; 3]],
    /// The terms' offsets `c_k`.
    pub c: &'a [f64],
    /// The terms' weights `β_k ≥ 0`.
    pub beta: &'a [f64],
}

impl Workspace {
    /// Creates a workspace able to solve problems with up to `max_terms` terms.
    pub fn new(max_terms: usize) -> Self {
        Workspace {
            capacity: max_terms,
            terms: 0,
            active: 0,
            idx: vec![0; max_terms],
            dir: vec![[0.0; 3]; max_terms],
            off: vec![0.0; max_terms],
            bound: vec![0.0; max_terms],
            anorm: vec![0.0; max_terms],
            dist: vec![0.0; max_terms],
            kappa: vec![0.0; max_terms],
            breaks: vec![(0.0, 0.0); 2 * max_terms],
            resid: vec![[0.0; 3]; max_terms],
            nu: vec![0.0; max_terms],
            nu_pol: vec![0.0; max_terms],
            cls: vec![STICK; max_terms],
            lp_cols: vec![[0.0; 3]; max_terms],
            lp_bound: vec![0.0; max_terms],
            lp_x: vec![0.0; max_terms + 3],
            lp_basic: vec![false; max_terms + 3],
            lp_map: vec![0; max_terms],
            lambda: vec![0.0; max_terms],
            state: vec![TermState::Inactive; max_terms],
            candidate: None,
            rabs: 0.0,
            basis: StickBasis::default(),
        }
    }

    /// Maximum number of terms accepted by [`Workspace::solve`].
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Multipliers `λ_k` of the last successful solve (one per term, `|λ_k| ≤ β_k`).
    pub fn multipliers(&self) -> &[f64] {
        &self.lambda[..self.terms]
    }

    /// Per-term stick/slip classification of the last successful solve.
    pub fn states(&self) -> &[TermState] {
        &self.state[..self.terms]
    }

    /// Solves `min_w ½ (w − w*)ᵀ diag(m) (w − w*) + Σ_k beta_k |g_k·w + c_k|`.
    ///
    /// `w_warm` (e.g. the previous time step's solution) only affects the speed, never the
    /// answer beyond round-off; a non-finite `w_warm` is replaced by `w_star`. Does not
    /// allocate. Errors on inconsistent lengths, too many terms, non-positive masses,
    /// negative `beta` or non-finite inputs.
    pub fn solve(
        &mut self,
        m: [f64; 3],
        w_star: [f64; 3],
        g: &[[f64; 3]],
        c: &[f64],
        beta: &[f64],
        w_warm: [f64; 3],
    ) -> Result<Solution, SolveError> {
        let problem = VelocityProblem { m, w_star, g, c, beta };
        self.validate(&problem)?;
        let terms = g.len();
        let sm = [m[0].sqrt(), m[1].sqrt(), m[2].sqrt()];
        let us = [w_star[0] * sm[0], w_star[1] * sm[1], w_star[2] * sm[2]];
        let mut n = 0;
        let mut bsum = 0.0;
        let mut boff = 0.0;
        let inv_sm = [1.0 / sm[0], 1.0 / sm[1], 1.0 / sm[2]];
        for k in 0..terms {
            if beta[k] == 0.0 {
                continue;
            }
            let a = [g[k][0] * inv_sm[0], g[k][1] * inv_sm[1], g[k][2] * inv_sm[2]];
            let na = norm(&a);
            if na == 0.0 {
                continue;
            }
            let b = beta[k] * na;
            if b == 0.0 {
                // Friction below the smallest representable force: negligible.
                continue;
            }
            let inv_na = 1.0 / na;
            let off = c[k] * inv_na;
            if !na.is_finite() || !b.is_finite() || !off.is_finite() || inv_na == 0.0 {
                return Err(SolveError::Overflow { index: k });
            }
            self.idx[n] = k;
            self.dir[n] = [a[0] * inv_na, a[1] * inv_na, a[2] * inv_na];
            self.off[n] = off;
            self.bound[n] = b;
            self.anorm[n] = na;
            n += 1;
            bsum += b;
            boff += b * self.off[n - 1].abs();
        }
        self.terms = terms;
        self.active = n;
        self.lambda[..terms].fill(0.0);
        self.state[..terms].fill(TermState::Inactive);
        if n == 0 {
            // Frictionless: every term is constant, the answer is w* itself.
            let objective = (0..terms).map(|k| beta[k] * c[k].abs()).sum();
            return Ok(Solution {
                w: w_star,
                stick_count: 0,
                exact: true,
                iterations: 0,
                stationarity_residual: 0.0,
                box_violation: 0.0,
                stick_gap: 0.0,
                slip_sign_violation: 0.0,
                objective,
            });
        }
        // Force scale (bounds every |u − u*|, |ν|) and geometric scale (size of the region
        // where the planes and u* are).
        let scale = norm(&us) + bsum;
        let geo = {
            let g0 = norm(&us) + boff / bsum;
            if g0 > 0.0 {
                g0
            } else {
                scale
            }
        };
        let mut u = if w_warm.iter().all(|v| v.is_finite()) {
            [w_warm[0] * sm[0], w_warm[1] * sm[1], w_warm[2] * sm[2]]
        } else {
            us
        };
        let mut iterations = 0u32;
        // Best point seen (by the true objective), used only if nothing certifies.
        let mut best = (f64::INFINITY, u);
        for &rho in &STIFFNESS_STAGES {
            self.set_stiffness(rho, geo);
            self.newton_stage(&mut u, &us, scale, &mut iterations);
            let mut first = true;
            for _ in 0..=MAX_REPAIRS {
                iterations += 1;
                let fail = match self.polish(&us, scale) {
                    Ok((up, box_violation)) if (0..3).all(|i| (up[i] / sm[i]).is_finite()) => {
                        let w = self.refine(g, c, &sm, &up);
                        return Ok(self.finish(&problem, &sm, w, Some(box_violation), iterations));
                    }
                    Ok(_) => Fail::Infeasible,
                    Err(fail) => fail,
                };
                // Slow path only: remember the best candidate for the fallback.
                if first {
                    first = false;
                    let phi = self.objective_scaled(&u, &us);
                    if phi < best.0 {
                        best = (phi, u);
                    }
                }
                if let Some(cand) = self.candidate {
                    let phi = self.objective_scaled(&cand, &us);
                    if phi < best.0 {
                        best = (phi, cand);
                    }
                }
                if !self.repair(fail) {
                    break;
                }
            }
        }
        // Fallback (no certificate): the best point seen, with smoothed multipliers (which
        // lie in their boxes by construction).
        u = best.1;
        if !(0..3).all(|i| (u[i] / sm[i]).is_finite()) {
            u = us;
        }
        self.classify(&u, &us);
        self.nu_pol[..n].copy_from_slice(&self.nu[..n]);
        let w = [u[0] / sm[0], u[1] / sm[1], u[2] / sm[2]];
        Ok(self.finish(&problem, &sm, w, None, iterations))
    }

    fn validate(&self, problem: &VelocityProblem) -> Result<(), SolveError> {
        let VelocityProblem { m, w_star, g, c, beta } = *problem;
        if g.len() != c.len() || g.len() != beta.len() {
            return Err(SolveError::LengthMismatch {
                g: g.len(),
                c: c.len(),
                beta: beta.len(),
            });
        }
        if g.len() > self.capacity {
            return Err(SolveError::CapacityExceeded {
                terms: g.len(),
                capacity: self.capacity,
            });
        }
        for (index, &value) in m.iter().enumerate() {
            if !(value > 0.0 && value.is_finite()) {
                return Err(SolveError::InvalidMass { index, value });
            }
        }
        if let Some(index) = w_star.iter().position(|v| !v.is_finite()) {
            return Err(SolveError::NonFinite { what: "w_star", index });
        }
        for k in 0..g.len() {
            if !g[k].iter().all(|v| v.is_finite()) {
                return Err(SolveError::NonFinite { what: "g", index: k });
            }
            if !c[k].is_finite() {
                return Err(SolveError::NonFinite { what: "c", index: k });
            }
            if !beta[k].is_finite() {
                return Err(SolveError::NonFinite { what: "beta", index: k });
            }
            if beta[k] < 0.0 {
                return Err(SolveError::NegativeBeta {
                    index: k,
                    value: beta[k],
                });
            }
        }
        Ok(())
    }
}
