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

#[inline]
fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn norm(a: &[f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[inline]
fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
fn axpy(y: &mut [f64; 3], alpha: f64, x: &[f64; 3]) {
    y[0] += alpha * x[0];
    y[1] += alpha * x[1];
    y[2] += alpha * x[2];
}

/// Component of `v` orthogonal to the orthonormal rows `q[..rank]` (two Gram–Schmidt passes).
fn orth_residual(v: &[f64; 3], q: &[[f64; 3]; 3], rank: usize) -> [f64; 3] {
    let mut r = *v;
    for _ in 0..2 {
        for qi in &q[..rank] {
            let h = dot(qi, &r);
            axpy(&mut r, -h, qi);
        }
    }
    r
}

/// Length of the component of the unit vector `v` outside the span of `q[..rank]`.
fn perp_outside(v: &[f64; 3], q: &[[f64; 3]; 3], rank: usize) -> f64 {
    if rank >= 3 {
        return 0.0;
    }
    let mut r = *v;
    for qi in &q[..rank] {
        let h = dot(qi, &r);
        axpy(&mut r, -h, qi);
    }
    norm(&r)
}

/// Solves `H x = b` for the leading `n×n` (`n ≤ 3`) block of an SPD `H ≥ I` (lower
/// triangle used) by Cholesky.
fn chol_solve(h: &[[f64; 3]; 3], b: &[f64; 3], n: usize) -> [f64; 3] {
    let mut l = [[0.0; 3]; 3];
    for i in 0..n {
        for j in 0..=i {
            let s = h[i][j] - l[i][..j].iter().zip(&l[j][..j]).map(|(a, b)| a * b).sum::<f64>();
            l[i][j] = if i == j {
                // Schur complements of a matrix ≥ I are ≥ 1; the floor guards round-off.
                s.max(1.0).sqrt()
            } else {
                s / l[j][j]
            };
        }
    }
    let mut y = [0.0; 3];
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    let mut x = [0.0; 3];
    for i in (0..n).rev() {
        let mut s = y[i];
        for k in i + 1..n {
            s -= l[k][i] * x[k];
        }
        x[i] = s / l[i][i];
    }
    x
}

/// Solves the `m×m` (`m ≤ 3`) system `A x = b` (or `Aᵀ x = b`) by Gaussian elimination with
/// partial pivoting; `None` when numerically singular.
fn solve_small(a: &[[f64; 3]; 3], m: usize, b: &[f64; 3], transpose: bool) -> Option<[f64; 3]> {
    let mut mat = [[0.0; 4]; 3];
    let mut amax = 0.0f64;
    for i in 0..m {
        for j in 0..m {
            let v = if transpose { a[j][i] } else { a[i][j] };
            mat[i][j] = v;
            amax = amax.max(v.abs());
        }
        mat[i][3] = b[i];
    }
    if amax == 0.0 || !amax.is_finite() {
        return None;
    }
    for col in 0..m {
        let mut piv = col;
        for row in col + 1..m {
            if mat[row][col].abs() > mat[piv][col].abs() {
                piv = row;
            }
        }
        if mat[piv][col].abs() <= 1e-14 * amax {
            return None;
        }
        mat.swap(col, piv);
        for row in col + 1..m {
            let f = mat[row][col] / mat[col][col];
            let pivot_row = mat[col];
            for (dst, src) in mat[row][col..].iter_mut().zip(&pivot_row[col..]) {
                *dst -= f * src;
            }
        }
    }
    let mut x = [0.0; 3];
    for i in (0..m).rev() {
        let mut s = mat[i][3];
        for j in i + 1..m {
            s -= mat[i][j] * x[j];
        }
        x[i] = s / mat[i][i];
    }
    if x[..m].iter().all(|v| v.is_finite()) {
        Some(x)
    } else {
        None
    }
}

/// Phase-1 bounded-variable simplex: finds `x ∈ [−bounds, bounds]` with
/// `Σ_j x_j cols_j = rhs` in the first `m ≤ 3` coordinates, starting from the (clamped)
/// values in `x[..n]`. `x` and `basic` must have room for `n + m` entries (the artificial
/// variables). Bland's rule makes it finite; the iteration count is bounded anyway.
/// `Err(Some(y))`: proven infeasible, `y` is the phase-1 dual (`y·cols_j > 0`: `x_j` would
/// have to exceed its upper bound); `Err(None)`: numerical breakdown.
fn lp_feasible(
    cols: &[[f64; 3]],
    bounds: &[f64],
    x: &mut [f64],
    basic: &mut [bool],
    m: usize,
    rhs: &[f64; 3],
    tol: f64,
) -> Result<(), Option<[f64; 3]>> {
    let n = cols.len();
    let mut res = *rhs;
    for j in 0..n {
        x[j] = x[j].clamp(-bounds[j], bounds[j]);
        basic[j] = false;
        for i in 0..m {
            res[i] -= cols[j][i] * x[j];
        }
    }
    let mut sgn = [1.0; 3];
    let mut bas = [0usize; 3];
    for i in 0..m {
        if res[i] < 0.0 {
            sgn[i] = -1.0;
        }
        x[n + i] = res[i].abs();
        basic[n + i] = true;
        bas[i] = n + i;
    }
    let column = |j: usize| -> [f64; 3] {
        if j < n {
            cols[j]
        } else {
            let mut e = [0.0; 3];
            e[j - n] = sgn[j - n];
            e
        }
    };
    let lower = |j: usize| if j < n { -bounds[j] } else { 0.0 };
    let upper = |j: usize| if j < n { bounds[j] } else { f64::INFINITY };
    let max_iter = 20 + 4 * (n + m);
    for _ in 0..max_iter {
        let mut bm = [[0.0; 3]; 3];
        for (col, &v) in bas[..m].iter().enumerate() {
            let cv = column(v);
            for (row, bm_row) in bm.iter_mut().enumerate().take(m) {
                bm_row[col] = cv[row];
            }
        }
        let mut rr = *rhs;
        for j in 0..n {
            if !basic[j] {
                for i in 0..m {
                    rr[i] -= cols[j][i] * x[j];
                }
            }
        }
        let Some(xb) = solve_small(&bm, m, &rr, false) else {
            return Err(None);
        };
        for i in 0..m {
            x[bas[i]] = xb[i];
        }
        let infeasibility: f64 = x[n..n + m].iter().map(|v| v.abs()).sum();
        if infeasibility <= tol {
            return Ok(());
        }
        let mut cb = [0.0; 3];
        for i in 0..m {
            if bas[i] >= n {
                cb[i] = 1.0;
            }
        }
        let Some(y) = solve_small(&bm, m, &cb, true) else {
            return Err(None);
        };
        let mut enter = None;
        for j in 0..n + m {
            if basic[j] {
                continue;
            }
            let cv = column(j);
            let cost = if j >= n { 1.0 } else { 0.0 };
            let dj = cost - (y[0] * cv[0] + y[1] * cv[1] + y[2] * cv[2]);
            if dj < -RC_TOL && x[j] < upper(j) {
                enter = Some((j, 1.0));
                break;
            }
            if dj > RC_TOL && x[j] > lower(j) {
                enter = Some((j, -1.0));
                break;
            }
        }
        let Some((j, dir)) = enter else {
            // Phase-1 optimum with positive infeasibility: `y` separates.
            return Err(Some(y));
        };
        let Some(alpha) = solve_small(&bm, m, &column(j), false) else {
            return Err(None);
        };
        let amax = alpha[..m].iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let mut step = if dir > 0.0 { upper(j) - x[j] } else { x[j] - lower(j) };
        let mut leave: Option<usize> = None;
        for i in 0..m {
            let delta = -dir * alpha[i];
            if delta.abs() <= PIV_TOL * amax {
                continue;
            }
            let v = bas[i];
            let lim = if delta < 0.0 {
                (x[v] - lower(v)) / -delta
            } else {
                let ub = upper(v);
                if ub.is_infinite() {
                    continue;
                }
                (ub - x[v]) / delta
            };
            let lim = lim.max(0.0);
            if lim < step || (lim == step && leave.is_some_and(|l| v < bas[l])) {
                step = lim;
                leave = Some(i);
            }
        }
        if !step.is_finite() {
            return Err(None);
        }
        match leave {
            None => x[j] = if dir > 0.0 { upper(j) } else { lower(j) },
            Some(i) => {
                x[j] += dir * step;
                let v = bas[i];
                x[v] = if -dir * alpha[i] < 0.0 { lower(v) } else { upper(v) };
                basic[v] = false;
                basic[j] = true;
                bas[i] = j;
            }
        }
    }
    Err(None)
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
        self.validate(m, w_star, g, c, beta)?;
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
                        return Ok(self.finish(m, w_star, g, c, beta, &sm, w, Some(box_violation), iterations));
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
        Ok(self.finish(m, w_star, g, c, beta, &sm, w, None, iterations))
    }

    fn validate(
        &self,
        m: [f64; 3],
        w_star: [f64; 3],
        g: &[[f64; 3]],
        c: &[f64],
        beta: &[f64],
    ) -> Result<(), SolveError> {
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

    /// Sets the per-term Huber stiffness `κ_j = ρ max(1, b_j/G)` of a continuation stage.
    /// The stick band is then `|d_j| ≤ b_j/κ_j = min(b_j, G)/ρ`: relative to the friction
    /// scale when friction is weak, relative to the geometric scale `G` when it dominates.
    fn set_stiffness(&mut self, rho: f64, geo: f64) {
        for j in 0..self.active {
            // Capped so that κ q² and κ d stay finite for absurd input scales.
            self.kappa[j] = (rho * (self.bound[j] / geo).max(1.0)).min(1e200);
        }
    }

    /// Classifies every active term at `u` with the current stiffnesses, stores `d_j`, the
    /// smoothed multipliers `ν_j = clamp(κ_j d_j, −b_j, b_j)` and the classes; returns the
    /// smoothed gradient and whether any class changed.
    fn classify(&mut self, u: &[f64; 3], us: &[f64; 3]) -> ([f64; 3], bool) {
        let mut grad = [u[0] - us[0], u[1] - us[1], u[2] - us[2]];
        let mut changed = false;
        for j in 0..self.active {
            let a = self.dir[j];
            let d = dot(&a, u) + self.off[j];
            self.dist[j] = d;
            let b = self.bound[j];
            let s = self.kappa[j] * d;
            let (cl, nu) = if s > b {
                (SLIP_POS, b)
            } else if s < -b {
                (SLIP_NEG, -b)
            } else {
                (STICK, s)
            };
            changed |= cl != self.cls[j];
            self.cls[j] = cl;
            self.nu[j] = nu;
            axpy(&mut grad, nu, &a);
        }
        (grad, changed)
    }

    /// Newton direction `−H⁻¹ grad` for the generalized Hessian
    /// `H = I + Σ_stick κ_j â_j â_jᵀ`. It is computed in an orthonormal basis `Q` of the
    /// stick directions, `H⁻¹ = P⊥ + Qᵀ (I + Q Σ κ â âᵀ Qᵀ)⁻¹ Q`, so that stiffnesses far
    /// beyond `1/ε_machine` do not destroy the soft directions.
    fn newton_direction(&self, grad: &[f64; 3]) -> [f64; 3] {
        let mut q = [[0.0; 3]; 3];
        let mut rank = 0;
        for j in 0..self.active {
            if rank == 3 {
                break;
            }
            if self.cls[j] != STICK {
                continue;
            }
            let v = orth_residual(&self.dir[j], &q, rank);
            let nv = norm(&v);
            if nv > NEWTON_RANK_TOL {
                q[rank] = [v[0] / nv, v[1] / nv, v[2] / nv];
                rank += 1;
            }
        }
        let mut cm = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        if rank > 0 {
            for j in 0..self.active {
                if self.cls[j] != STICK {
                    continue;
                }
                let y = [
                    dot(&q[0], &self.dir[j]),
                    dot(&q[1], &self.dir[j]),
                    dot(&q[2], &self.dir[j]),
                ];
                let kj = self.kappa[j];
                for r in 0..rank {
                    for c in 0..=r {
                        cm[r][c] += kj * y[r] * y[c];
                    }
                }
            }
        }
        let qg = [dot(&q[0], grad), dot(&q[1], grad), dot(&q[2], grad)];
        let alpha = chol_solve(&cm, &qg, rank);
        let mut p = if rank == 3 {
            [0.0; 3]
        } else {
            let mut v = [-grad[0], -grad[1], -grad[2]];
            for i in 0..rank {
                axpy(&mut v, qg[i], &q[i]);
            }
            v
        };
        for i in 0..rank {
            axpy(&mut p, -alpha[i], &q[i]);
        }
        p
    }

    /// Semismooth Newton on the Huber-smoothed objective with the current stiffnesses. On
    /// return the classes/multipliers in the workspace describe the final `u`.
    fn newton_stage(&mut self, u: &mut [f64; 3], us: &[f64; 3], scale: f64, iterations: &mut u32) {
        let (mut grad, _) = self.classify(u, us);
        for _ in 0..MAX_NEWTON_PER_STAGE {
            if norm(&grad) <= 16.0 * f64::EPSILON * scale {
                return;
            }
            *iterations += 1;
            let p = self.newton_direction(&grad);
            let gp = dot(&grad, &p);
            if gp.is_nan() || gp >= 0.0 {
                return;
            }
            let t = self.line_search(&p, gp);
            let mut next = *u;
            axpy(&mut next, t, &p);
            if !next.iter().all(|v| v.is_finite()) {
                // Overflow for absurd scales: keep the last finite iterate.
                self.classify(u, us);
                return;
            }
            *u = next;
            let (g2, changed) = self.classify(u, us);
            grad = g2;
            if t == 1.0 && !changed {
                // Full Newton step inside one quadratic piece: exact smoothed minimiser.
                return;
            }
        }
    }

    /// Exact line search on the convex piecewise-quadratic smoothed objective along `p`,
    /// restricted to `t ∈ (0, 1]`. Its derivative is continuous, monotone and piecewise
    /// linear; the breakpoints are where a term enters or leaves its stick band. They are
    /// sorted and walked in order, and the root is found by linear interpolation on its
    /// piece: exact and `O(K log K)`.
    fn line_search(&mut self, p: &[f64; 3], gp: f64) -> f64 {
        let pp = dot(p, p);
        let mut slope = pp;
        let mut mag = gp.abs() + pp;
        let mut nb = 0;
        for j in 0..self.active {
            let q = dot(&self.dir[j], p);
            if q == 0.0 {
                continue;
            }
            let b = self.bound[j];
            let kq = self.kappa[j] * q;
            mag += b * q.abs();
            // Band |κ (d + t q)| ≤ b  ⟺  t ∈ [t_in, t_out].
            let s0 = self.kappa[j] * self.dist[j];
            let (t_in, t_out) = if q > 0.0 {
                ((-b - s0) / kq, (b - s0) / kq)
            } else {
                ((b - s0) / kq, (-b - s0) / kq)
            };
            let ds = kq * q;
            if t_in <= 0.0 && t_out > 0.0 {
                slope += ds;
            }
            if t_in > 0.0 && t_in < 1.0 {
                self.breaks[nb] = (t_in, ds);
                nb += 1;
            }
            if t_out > 0.0 && t_out < 1.0 {
                self.breaks[nb] = (t_out, -ds);
                nb += 1;
            }
        }
        let breaks = &mut self.breaks[..nb];
        breaks.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let (mut t0, mut f0) = (0.0, gp);
        for &(tb, ds) in breaks.iter() {
            let fb = f0 + slope * (tb - t0);
            if fb >= 0.0 {
                return (t0 - f0 / slope).clamp(t0, tb);
            }
            t0 = tb;
            f0 = fb;
            slope += ds;
        }
        let f1 = f0 + slope * (1.0 - t0);
        if f1 <= 64.0 * f64::EPSILON * mag {
            1.0
        } else {
            (t0 - f0 / slope).clamp(t0, 1.0)
        }
    }

    /// Exact active-set polish for the current classes; on success returns the exact `u`
    /// and the relative box violation before clamping, and stores stick multipliers in
    /// `nu_pol`.
    fn polish(&mut self, us: &[f64; 3], scale: f64) -> Result<([f64; 3], f64), Fail> {
        let n = self.active;
        let mut r = *us;
        let mut nstick = 0usize;
        // Magnitude of the terms summed into r: the absolute accuracy of P⊥ r.
        let mut rabs = norm(us);
        for j in 0..n {
            match self.cls[j] {
                SLIP_POS => axpy(&mut r, -self.bound[j], &self.dir[j]),
                SLIP_NEG => axpy(&mut r, self.bound[j], &self.dir[j]),
                _ => nstick += 1,
            }
            if self.cls[j] != STICK {
                rabs += self.bound[j];
            }
        }
        // Pivoted Gram–Schmidt on the stick rows: N_B = L Q. `resid` holds each stick row's
        // component orthogonal to the current basis (updated incrementally).
        let mut q = [[0.0; 3]; 3];
        let mut lm = [[0.0; 3]; 3];
        let mut basis = [0usize; 3];
        let mut rank = 0;
        for j in 0..n {
            if self.cls[j] == STICK {
                self.resid[j] = self.dir[j];
            }
        }
        while rank < 3 && rank < nstick {
            let mut best = usize::MAX;
            let mut best_norm2 = RANK_TOL * RANK_TOL;
            for j in 0..n {
                if self.cls[j] == STICK {
                    let r2 = dot(&self.resid[j], &self.resid[j]);
                    if r2 > best_norm2 {
                        best = j;
                        best_norm2 = r2;
                    }
                }
            }
            if best == usize::MAX {
                break;
            }
            let mut v = self.dir[best];
            let mut coef = [0.0; 3];
            for _ in 0..2 {
                for i in 0..rank {
                    let h = dot(&q[i], &v);
                    coef[i] += h;
                    axpy(&mut v, -h, &q[i]);
                }
            }
            let nv = norm(&v);
            let qn = [v[0] / nv, v[1] / nv, v[2] / nv];
            q[rank] = qn;
            coef[rank] = nv;
            lm[rank] = coef;
            basis[rank] = best;
            rank += 1;
            for j in 0..n {
                if self.cls[j] == STICK {
                    let h = dot(&qn, &self.resid[j]);
                    axpy(&mut self.resid[j], -h, &qn);
                }
            }
            self.resid[best] = [0.0; 3];
        }
        // L e = −ĉ_B gives the Q-coordinates of the stick planes' intersection.
        let mut e = [0.0; 3];
        for i in 0..rank {
            let mut s = -self.off[basis[i]];
            for l in 0..i {
                s -= lm[i][l] * e[l];
            }
            e[i] = s / lm[i][i];
        }
        // t = Q r − e = Q (r − u): Q-coordinates of the force the stick terms must supply.
        let mut t = [0.0; 3];
        for i in 0..rank {
            t[i] = dot(&q[i], &r) - e[i];
        }
        // u = P⊥ r + Qᵀ e, with the projection P⊥ onto span(Q)⊥ formed so that exact data
        // stays exact (rank 3: P⊥ = 0; rank 2: P⊥ = n nᵀ with n = q₀ × q₁).
        let mut u = match rank {
            0 => r,
            1 => {
                let mut v = r;
                axpy(&mut v, -dot(&q[0], &r), &q[0]);
                v
            }
            2 => {
                let nrm = cross(&q[0], &q[1]);
                let nn = dot(&nrm, &nrm);
                let f = dot(&nrm, &r) / nn;
                [nrm[0] * f, nrm[1] * f, nrm[2] * f]
            }
            _ => [0.0; 3],
        };
        for i in 0..rank {
            axpy(&mut u, e[i], &q[i]);
        }
        if rank == 1 || rank == 2 {
            // P⊥ r carries an absolute error ε|r| (r may be a large sum of nearly cancelling
            // friction forces); one refinement restores Q u = e to round-off of |u|.
            let mut delta = [0.0; 3];
            for i in 0..rank {
                delta[i] = dot(&q[i], &u) - e[i];
            }
            for i in 0..rank {
                axpy(&mut u, -delta[i], &q[i]);
            }
        }
        if !u.iter().all(|v| v.is_finite()) {
            self.candidate = None;
            return Err(Fail::Infeasible);
        }
        self.candidate = Some(u);
        // Primal checks: dependent stick rows consistent, slip signs kept. Distances are
        // accurate to ε(|ĉ| + |u|); in the directions not fixed by the stick rows u also
        // carries the ε·rabs error of P⊥ r, which reaches a distance d_j only through the
        // component `perp_j` of â_j outside span(Q).
        let unorm = norm(&u);
        let mut worst_sign = (1.0, usize::MAX);
        let mut worst_incons = (1.0, usize::MAX);
        for j in 0..n {
            let d = dot(&self.dir[j], &u) + self.off[j];
            self.dist[j] = d;
            // (ε·rabs: what is left along Q of the ε|r| error of P⊥ r after refinement.)
            let tol = (GAP_TOL * (unorm + self.off[j].abs() + f64::EPSILON * rabs)).max(f64::MIN_POSITIVE);
            match self.cls[j] {
                SLIP_POS | SLIP_NEG => {
                    let signed = if self.cls[j] == SLIP_POS { -d } else { d };
                    if signed > tol {
                        let perp = perp_outside(&self.dir[j], &q, rank);
                        let viol = signed / (tol + SOFT_TOL * perp * rabs);
                        if viol > worst_sign.0 {
                            worst_sign = (viol, j);
                        }
                    }
                }
                _ => {
                    let perp = norm(&self.resid[j]);
                    let viol = d.abs() / (tol + 4.0 * perp * unorm);
                    if viol > worst_incons.0 {
                        worst_incons = (viol, j);
                    }
                }
            }
        }
        self.rabs = rabs;
        if worst_sign.1 != usize::MAX {
            return Err(Fail::Sign(worst_sign.1));
        }
        if worst_incons.1 != usize::MAX {
            return Err(Fail::Inconsistent(worst_incons.1));
        }
        // Multipliers: Σ_S ν_k â_k = r − u = Qᵀ t with |ν_k| ≤ b_k.
        let mut excess = 0.0f64;
        if nstick == rank {
            let mut nuv = [0.0; 3];
            for i in (0..rank).rev() {
                let mut s = t[i];
                for l in i + 1..rank {
                    s -= lm[l][i] * nuv[l];
                }
                nuv[i] = s / lm[i][i];
            }
            let mut worst = (1.0, usize::MAX, false);
            for i in 0..rank {
                let j = basis[i];
                let over = nuv[i].abs() - self.bound[j];
                let viol = over / (BOX_TOL * scale);
                if viol > worst.0 {
                    worst = (viol, j, nuv[i] > 0.0);
                }
                excess = excess.max(over);
            }
            if worst.1 != usize::MAX {
                return Err(Fail::Release(worst.1, worst.2));
            }
            for i in 0..rank {
                let j = basis[i];
                self.nu_pol[j] = nuv[i].clamp(-self.bound[j], self.bound[j]);
            }
        } else {
            let mut cnt = 0;
            for j in 0..n {
                if self.cls[j] != STICK {
                    continue;
                }
                let mut col = [0.0; 3];
                for i in 0..rank {
                    col[i] = dot(&q[i], &self.dir[j]);
                }
                self.lp_cols[cnt] = col;
                self.lp_bound[cnt] = self.bound[j];
                self.lp_x[cnt] = self.nu[j];
                self.lp_map[cnt] = j;
                cnt += 1;
            }
            let lp = lp_feasible(
                &self.lp_cols[..cnt],
                &self.lp_bound[..cnt],
                &mut self.lp_x[..cnt + rank],
                &mut self.lp_basic[..cnt + rank],
                rank,
                &t,
                LP_TOL * scale,
            );
            match lp {
                Ok(()) => {}
                Err(Some(y)) => {
                    // Release the stick term pushing hardest against the separating
                    // direction (it slips with the sign its multiplier wants).
                    let mut best = (0.0, usize::MAX, false);
                    for i in 0..cnt {
                        let yc = dot(&y, &self.lp_cols[i]) * self.lp_bound[i];
                        if yc.abs() > best.0 {
                            best = (yc.abs(), self.lp_map[i], yc > 0.0);
                        }
                    }
                    if best.1 == usize::MAX {
                        return Err(Fail::Infeasible);
                    }
                    return Err(Fail::Release(best.1, best.2));
                }
                Err(None) => return Err(Fail::Infeasible),
            }
            for i in 0..cnt {
                let j = self.lp_map[i];
                let b = self.bound[j];
                excess = excess.max(self.lp_x[i].abs() - b);
                self.nu_pol[j] = self.lp_x[i].clamp(-b, b);
            }
        }
        self.basis = StickBasis {
            q,
            l: lm,
            rows: basis,
            rank,
        };
        Ok((u, excess.max(0.0) / scale))
    }

    /// Maps the certified `u` back to `w = M^{-1/2} u` and refines it so that the basis stick
    /// equations hold to round-off *in the original coordinates* (`z_k` evaluated from the
    /// caller's `g_k`, `c_k`): with strongly anisotropic masses the scaled-coordinate
    /// solution alone leaves `|z_k|` at `ε |M^{-1/2} g_k| |M^{1/2} w|`, which can be far
    /// above `ε (Σ_i |g_ki w_i| + |c_k|)`. Two steps `δu = Qᵀ δe`, `L δe = −z_B/|a_B|`.
    fn refine(&self, g: &[[f64; 3]], c: &[f64], sm: &[f64; 3], u: &[f64; 3]) -> [f64; 3] {
        let mut w = [u[0] / sm[0], u[1] / sm[1], u[2] / sm[2]];
        let StickBasis {
            q,
            l: lm,
            rows: basis,
            rank,
        } = &self.basis;
        for _ in 0..2 {
            let mut de = [0.0; 3];
            let mut any = false;
            for i in 0..*rank {
                let j = basis[i];
                let k = self.idx[j];
                let z = dot(&g[k], &w) + c[k];
                any |= z != 0.0;
                let mut s = -z / self.anorm[j];
                for l in 0..i {
                    s -= lm[i][l] * de[l];
                }
                de[i] = s / lm[i][i];
            }
            if !any {
                break;
            }
            let mut du = [0.0; 3];
            for i in 0..*rank {
                axpy(&mut du, de[i], &q[i]);
            }
            let next = [w[0] + du[0] / sm[0], w[1] + du[1] / sm[1], w[2] + du[2] / sm[2]];
            if !next.iter().all(|v| v.is_finite()) {
                break;
            }
            w = next;
        }
        w
    }

    /// Componentwise bound on how far the round-off of the basis stick equations of the last
    /// polish can move `w`, in the caller's coordinates.
    ///
    /// The basis rows fix `w` along their span through `N_B = L Q` (scaled coordinates):
    /// `δu = Qᵀ L⁻¹ δd_B`, `δw_l = δu_l / √m_l`. Each basis equation `z_{B_i} = 0` holds only
    /// to its round-off scale `s_i = Σ_l |g_{B_i l} w_l| + |c_{B_i}|` (`basis_scale`), i.e.
    /// `|δd_{B_i}| ≤ s_i / |a_{B_i}|`, so `|δw| ≤ diag(1/√m) |Qᵀ| |L⁻¹| (s / |a_B|)`. Taken
    /// entrywise, with the computed factors, this also covers what the finite orthogonality
    /// of the computed `Q` lets one row's round-off leak into the others (the sticking rows
    /// of a link at rest at the centre of mass, whose own scale `|g_k||w|` is itself only
    /// round-off; see "Certificate" in the module documentation).
    fn basis_error(&self, rank: usize, basis_scale: &[f64; 3], sm: &[f64; 3]) -> [f64; 3] {
        let StickBasis { q, l: lm, rows, .. } = &self.basis;
        // t = |L⁻¹| v with v_i = s_i / |a_{B_i}|; L⁻¹ by forward substitution, column by column.
        let mut t = [0.0; 3];
        for col in 0..rank {
            let mut x = [0.0; 3];
            for i in col..rank {
                let mut acc = if i == col { 1.0 } else { 0.0 };
                for l in col..i {
                    acc -= lm[i][l] * x[l];
                }
                x[i] = acc / lm[i][i];
            }
            let v = basis_scale[col] / self.anorm[rows[col]];
            for i in col..rank {
                t[i] += x[i].abs() * v;
            }
        }
        let mut e = [0.0; 3];
        for (l, el) in e.iter_mut().enumerate() {
            let s: f64 = (0..rank).map(|r| q[r][l].abs() * t[r]).sum();
            *el = s / sm[l];
        }
        e
    }

    /// Objective in scaled coordinates, `½|u − u*|² + Σ b_j |d_j(u)|` (up to a constant).
    fn objective_scaled(&self, u: &[f64; 3], us: &[f64; 3]) -> f64 {
        let du = [u[0] - us[0], u[1] - us[1], u[2] - us[2]];
        let mut f = 0.5 * dot(&du, &du);
        for j in 0..self.active {
            f += self.bound[j] * (dot(&self.dir[j], u) + self.off[j]).abs();
        }
        f
    }

    /// Moves the offending term of a failed polish; `false` when there is nothing to move.
    fn repair(&mut self, fail: Fail) -> bool {
        match fail {
            Fail::Sign(j) => self.cls[j] = STICK,
            Fail::Release(j, positive) => self.cls[j] = if positive { SLIP_POS } else { SLIP_NEG },
            Fail::Inconsistent(j) => self.cls[j] = if self.dist[j] > 0.0 { SLIP_POS } else { SLIP_NEG },
            Fail::Infeasible => return false,
        }
        true
    }

    /// Writes multipliers/states and computes the certificate in original coordinates.
    #[allow(clippy::too_many_arguments)]
    fn finish(
        &mut self,
        m: [f64; 3],
        w_star: [f64; 3],
        g: &[[f64; 3]],
        c: &[f64],
        beta: &[f64],
        sm: &[f64; 3],
        w: [f64; 3],
        certified_box: Option<f64>,
        iterations: u32,
    ) -> Solution {
        let mut stick_count = 0;
        let mut bsum = 0.0;
        for j in 0..self.active {
            let k = self.idx[j];
            bsum += self.bound[j];
            match self.cls[j] {
                STICK => {
                    stick_count += 1;
                    self.state[k] = TermState::Stick;
                    self.lambda[k] = (self.nu_pol[j] / self.anorm[j]).clamp(-beta[k], beta[k]);
                }
                SLIP_POS => {
                    self.state[k] = TermState::SlipPositive;
                    self.lambda[k] = beta[k];
                }
                _ => {
                    self.state[k] = TermState::SlipNegative;
                    self.lambda[k] = -beta[k];
                }
            }
        }
        let mut res = [
            m[0] * (w[0] - w_star[0]),
            m[1] * (w[1] - w_star[1]),
            m[2] * (w[2] - w_star[2]),
        ];
        let mut objective = 0.5
            * (0..3)
                .map(|i| m[i] * (w[i] - w_star[i]) * (w[i] - w_star[i]))
                .sum::<f64>();
        for k in 0..g.len() {
            axpy(&mut res, self.lambda[k], &g[k]);
            objective += beta[k] * (dot(&g[k], &w) + c[k]).abs();
        }
        let fscale = norm(&[w_star[0] * sm[0], w_star[1] * sm[1], w_star[2] * sm[2]])
            + norm(&[w[0] * sm[0], w[1] * sm[1], w[2] * sm[2]])
            + bsum;
        let stationarity_residual = norm(&[res[0] / sm[0], res[1] / sm[1], res[2] / sm[2]]) / fscale;
        // Round-off that the basis stick equations (which fix `w` along their span) pass on
        // to every term, an absolute amount subtracted from `|z_k|` before the comparison
        // with the term's own round-off scale `Σ_l |g_kl w_l| + |c_k|`:
        // `r_k = ROUNDOFF_GROWTH ε min(Σ_l |g_kl| δw_l, |a_k| |M^{1/2} w|, own_k + |a_k| Σ_i s_i/|a_{B_i}|)`
        // with `δw` from `basis_error` per unit round-off `s_i` of the basis rows. The first
        // bound is the propagation itself, the second the normwise round-off scale of `z_k`
        // in the mass metric, the third the round-off of all the equations involved *without*
        // amplification by the conditioning of the stick basis (so that families of nearly
        // parallel stick rows gain nothing). It matters only where a term's own scale is
        // itself at round-off level (the sticking rows of a link at rest at the centre of
        // mass, or a slipping term whose velocity is the round-off of the others).
        let mut basis_scale = [0.0; 3];
        let mut basis_sum = 0.0;
        let rank = if certified_box.is_some() { self.basis.rank } else { 0 };
        for (i, sb) in basis_scale.iter_mut().enumerate().take(rank) {
            let j = self.basis.rows[i];
            let k = self.idx[j];
            *sb = (g[k][0] * w[0]).abs() + (g[k][1] * w[1]).abs() + (g[k][2] * w[2]).abs() + c[k].abs();
            basis_sum += *sb / self.anorm[j];
        }
        let unorm = norm(&[w[0] * sm[0], w[1] * sm[1], w[2] * sm[2]]);
        // Formed only when a term can raise a reported maximum (r_k only lowers it).
        let mut werr: Option<[f64; 3]> = None;
        let mut inherited = |j: usize, gk: &[f64; 3], own: f64| -> f64 {
            if rank == 0 {
                return 0.0;
            }
            let werr = *werr.get_or_insert_with(|| self.basis_error(rank, &basis_scale, sm));
            let prop = gk[0].abs() * werr[0] + gk[1].abs() * werr[1] + gk[2].abs() * werr[2];
            let an = self.anorm[j];
            ROUNDOFF_GROWTH * f64::EPSILON * prop.min(an * unorm).min(own + an * basis_sum)
        };
        let mut stick_gap = 0.0f64;
        let mut slip_sign_violation = 0.0f64;
        for j in 0..self.active {
            let k = self.idx[j];
            let z = dot(&g[k], &w) + c[k];
            let signed = match self.cls[j] {
                STICK => z.abs(),
                SLIP_POS => -z,
                _ => z,
            };
            if signed <= 0.0 {
                continue;
            }
            let own = (g[k][0] * w[0]).abs() + (g[k][1] * w[1]).abs() + (g[k][2] * w[2]).abs() + c[k].abs();
            if self.cls[j] == STICK {
                let scale = own.max(f64::MIN_POSITIVE);
                if signed / scale > stick_gap {
                    let excess = signed - inherited(j, &g[k], own);
                    stick_gap = stick_gap.max(excess / scale);
                }
            } else {
                // Plus the soft-direction error of w (see polish); without a certificate it
                // is bounded by the force scale.
                let soft = if certified_box.is_some() {
                    SOFT_TOL * perp_outside(&self.dir[j], &self.basis.q, self.basis.rank) * self.rabs
                } else {
                    fscale
                };
                let scale = (own + self.anorm[j] * soft).max(f64::MIN_POSITIVE);
                if signed / scale > slip_sign_violation {
                    let excess = signed - inherited(j, &g[k], own);
                    slip_sign_violation = slip_sign_violation.max(excess / scale);
                }
            }
        }
        let box_violation = certified_box.unwrap_or(0.0);
        let exact = certified_box.is_some()
            && stationarity_residual <= CERTIFICATE_TOLERANCE
            && box_violation <= CERTIFICATE_TOLERANCE
            && stick_gap <= CERTIFICATE_TOLERANCE
            && slip_sign_violation <= CERTIFICATE_TOLERANCE;
        Solution {
            w,
            stick_count,
            exact,
            iterations,
            stationarity_residual,
            box_violation,
            stick_gap,
            slip_sign_violation,
            objective,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Counts heap allocations made by the current thread while `TRACK` is set. This installs
    /// a (pass-through) `#[global_allocator]` in the test binary of the crate that contains
    /// this module; remove the module and `solve_does_not_allocate` if that crate already
    /// defines one.
    mod alloc_counter {
        use std::alloc::{GlobalAlloc, Layout, System};
        use std::cell::Cell;

        thread_local! {
            pub static TRACK: Cell<bool> = const { Cell::new(false) };
            pub static COUNT: Cell<usize> = const { Cell::new(0) };
        }

        pub struct Counting;

        fn bump() {
            let tracking = TRACK.try_with(|t| t.get()).unwrap_or(false);
            if tracking {
                let _ = COUNT.try_with(|c| c.set(c.get() + 1));
            }
        }

        // SAFETY: forwards to the system allocator unchanged.
        unsafe impl GlobalAlloc for Counting {
            unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
                bump();
                unsafe { System.alloc(layout) }
            }
            unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
                unsafe { System.dealloc(ptr, layout) }
            }
            unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
                bump();
                unsafe { System.realloc(ptr, layout, new_size) }
            }
        }

        #[global_allocator]
        static GLOBAL: Counting = Counting;
    }

    /// xorshift64* generator (deterministic, dependency free).
    struct Rng(u64);

    impl Rng {
        fn new(seed: u64) -> Self {
            Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
        }
        fn next_u64(&mut self) -> u64 {
            let mut x = self.0;
            x ^= x >> 12;
            x ^= x << 25;
            x ^= x >> 27;
            self.0 = x;
            x.wrapping_mul(0x2545_F491_4F6C_DD1D)
        }
        fn unit(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.unit()
        }
        fn log(&mut self, lo_exp: f64, hi_exp: f64) -> f64 {
            10f64.powf(self.range(lo_exp, hi_exp))
        }
        fn chance(&mut self, p: f64) -> bool {
            self.unit() < p
        }
        fn below(&mut self, n: usize) -> usize {
            (self.next_u64() % n as u64) as usize
        }
    }

    #[derive(Debug, Clone)]
    struct Problem {
        m: [f64; 3],
        ws: [f64; 3],
        g: Vec<[f64; 3]>,
        c: Vec<f64>,
        beta: Vec<f64>,
    }

    impl Problem {
        fn solve(&self, ws: &mut Workspace, warm: [f64; 3]) -> Solution {
            ws.solve(self.m, self.ws, &self.g, &self.c, &self.beta, warm)
                .expect("valid problem")
        }
        fn objective(&self, w: &[f64; 3]) -> f64 {
            let mut f: f64 = (0..3).map(|i| 0.5 * self.m[i] * (w[i] - self.ws[i]).powi(2)).sum();
            for k in 0..self.g.len() {
                f += self.beta[k] * (dot(&self.g[k], w) + self.c[k]).abs();
            }
            f
        }
        /// `|M^{1/2} w*| + Σ β_k |M^{-1/2} g_k|`: the natural scale of `|M^{1/2} w|`.
        fn scale(&self) -> f64 {
            let sm = self.m.map(f64::sqrt);
            let mut s = norm(&[self.ws[0] * sm[0], self.ws[1] * sm[1], self.ws[2] * sm[2]]);
            for k in 0..self.g.len() {
                s += self.beta[k] * norm(&[self.g[k][0] / sm[0], self.g[k][1] / sm[1], self.g[k][2] / sm[2]]);
            }
            s
        }
        /// Mass-weighted distance between two velocities relative to the problem scale.
        fn rel_dist(&self, a: &[f64; 3], b: &[f64; 3]) -> f64 {
            let sm = self.m.map(f64::sqrt);
            let d = [(a[0] - b[0]) * sm[0], (a[1] - b[1]) * sm[1], (a[2] - b[2]) * sm[2]];
            norm(&d) / self.scale().max(f64::MIN_POSITIVE)
        }
    }

    /// Independent check of the returned certificate from the public outputs only.
    fn verify(p: &Problem, ws: &Workspace, sol: &Solution) {
        verify_with(p, ws, sol, 1e-11);
    }

    /// Like [`verify`] with tolerance `tol` on the stick gaps and the stationarity.
    fn verify_with(p: &Problem, ws: &Workspace, sol: &Solution, tol: f64) {
        assert!(sol.exact, "not exact: {sol:?}\n{p:?}");
        assert!(sol.w.iter().all(|v| v.is_finite()));
        let lam = ws.multipliers();
        let st = ws.states();
        assert_eq!(lam.len(), p.g.len());
        let sm = p.m.map(f64::sqrt);
        let mut res: [f64; 3] = std::array::from_fn(|i| p.m[i] * (sol.w[i] - p.ws[i]));
        let mut fscale = norm(&[p.ws[0] * sm[0], p.ws[1] * sm[1], p.ws[2] * sm[2]])
            + norm(&[sol.w[0] * sm[0], sol.w[1] * sm[1], sol.w[2] * sm[2]]);
        let mut sticks = 0;
        for (k, gk) in p.g.iter().enumerate() {
            let an = norm(&[gk[0] / sm[0], gk[1] / sm[1], gk[2] / sm[2]]);
            if p.beta[k] > 0.0 && an > 0.0 {
                fscale += p.beta[k] * an;
            }
            axpy(&mut res, lam[k], gk);
        }
        for k in 0..p.g.len() {
            let an = norm(&[p.g[k][0] / sm[0], p.g[k][1] / sm[1], p.g[k][2] / sm[2]]);
            let z = dot(&p.g[k], &sol.w) + p.c[k];
            let zs = p.c[k].abs() + an * fscale;
            match st[k] {
                TermState::Inactive => {
                    assert!(p.beta[k] == 0.0 || p.g[k] == [0.0; 3]);
                    assert_eq!(lam[k], 0.0);
                }
                TermState::Stick => {
                    sticks += 1;
                    assert!(lam[k].abs() <= p.beta[k], "box: {} > {}", lam[k], p.beta[k]);
                    let tight: f64 = (0..3).map(|i| (p.g[k][i] * sol.w[i]).abs()).sum::<f64>() + p.c[k].abs();
                    assert!(z.abs() <= tol * tight, "stick gap {z} (scale {tight})");
                }
                TermState::SlipPositive => {
                    assert_eq!(lam[k], p.beta[k]);
                    assert!(z >= -1e-11 * zs, "slip sign {z}");
                }
                TermState::SlipNegative => {
                    assert_eq!(lam[k], -p.beta[k]);
                    assert!(z <= 1e-11 * zs, "slip sign {z}");
                }
            }
        }
        assert_eq!(sticks, sol.stick_count);
        let stat = norm(&[res[0] / sm[0], res[1] / sm[1], res[2] / sm[2]]) / fscale.max(f64::MIN_POSITIVE);
        assert!(stat <= tol, "stationarity {stat}: {sol:?}");
        assert!(sol.stationarity_residual <= tol);
        // Local optimality probe along the axes.
        let f0 = p.objective(&sol.w);
        for i in 0..3 {
            for s in [-1.0, 1.0] {
                let mut w = sol.w;
                w[i] += s * 1e-4 * p.scale() / sm[i];
                assert!(p.objective(&w) >= f0 - 1e-12 * f0.abs(), "not a minimum");
            }
        }
    }

    /// Brute-force reference: every stick set of size ≤ 3 with every sign pattern of the
    /// others, each equality QP solved as a full KKT system by Gaussian elimination
    /// (equilibrated coordinates); returns the KKT-valid candidate with the lowest objective.
    fn brute_force(p: &Problem) -> Option<[f64; 3]> {
        let sm = p.m.map(f64::sqrt);
        let ys = [p.ws[0] * sm[0], p.ws[1] * sm[1], p.ws[2] * sm[2]];
        let mut act = Vec::new();
        for k in 0..p.g.len() {
            let a = [p.g[k][0] / sm[0], p.g[k][1] / sm[1], p.g[k][2] / sm[2]];
            let an = norm(&a);
            if p.beta[k] > 0.0 && an > 0.0 {
                act.push(([a[0] / an, a[1] / an, a[2] / an], p.c[k] / an, p.beta[k] * an));
            }
        }
        let n = act.len();
        let scale = norm(&ys) + act.iter().map(|t| t.2).sum::<f64>();
        let mut best: Option<(f64, [f64; 3])> = None;
        for smask in 0u32..(1 << n) {
            let sset: Vec<usize> = (0..n).filter(|&j| smask >> j & 1 == 1).collect();
            if sset.len() > 3 {
                continue;
            }
            let others: Vec<usize> = (0..n).filter(|&j| smask >> j & 1 == 0).collect();
            for sign in 0u32..(1 << others.len()) {
                let dim = 3 + sset.len();
                let mut a = vec![vec![0.0; dim + 1]; dim];
                let mut rhs = ys;
                for (o, &j) in others.iter().enumerate() {
                    let sg = if sign >> o & 1 == 1 { 1.0 } else { -1.0 };
                    axpy(&mut rhs, -sg * act[j].2, &act[j].0);
                }
                for i in 0..3 {
                    a[i][i] = 1.0;
                    a[i][dim] = rhs[i];
                    for (s, &j) in sset.iter().enumerate() {
                        a[i][3 + s] = act[j].0[i];
                        a[3 + s][i] = act[j].0[i];
                    }
                }
                for (s, &j) in sset.iter().enumerate() {
                    a[3 + s][dim] = -act[j].1;
                }
                // Gauss-Jordan with partial pivoting, then iterative refinement with
                // residuals computed in double-double (accurate even when ill-conditioned).
                let Some(mut x) = gauss_jordan(&a, dim) else {
                    continue;
                };
                for _ in 0..3 {
                    let mut r = vec![vec![0.0; dim + 1]; dim];
                    for i in 0..dim {
                        let mut acc = (a[i][dim], 0.0);
                        for kk in 0..dim {
                            acc = dd_add_prod(acc, -a[i][kk], x[kk]);
                        }
                        r[i][..dim].copy_from_slice(&a[i][..dim]);
                        r[i][dim] = acc.0 + acc.1;
                    }
                    let Some(dx) = gauss_jordan(&r, dim) else {
                        break;
                    };
                    for i in 0..dim {
                        x[i] += dx[i];
                    }
                }
                let y = [x[0], x[1], x[2]];
                let mut kkt = true;
                for (s, &j) in sset.iter().enumerate() {
                    kkt &= x[3 + s].abs() <= act[j].2 * (1.0 + 1e-9) + 1e-12 * scale;
                }
                for (o, &j) in others.iter().enumerate() {
                    let sg = if sign >> o & 1 == 1 { 1.0 } else { -1.0 };
                    let d = dot(&act[j].0, &y) + act[j].1;
                    kkt &= sg * d >= -1e-9 * (scale + act[j].1.abs());
                }
                if !kkt {
                    continue;
                }
                let w = [y[0] / sm[0], y[1] / sm[1], y[2] / sm[2]];
                let f = p.objective(&w);
                if best.map_or(true, |b| f < b.0) {
                    best = Some((f, w));
                }
            }
        }
        best.map(|b| b.1)
    }

    /// Solves the `dim×dim` system stored with its right-hand side in column `dim`.
    fn gauss_jordan(a0: &[Vec<f64>], dim: usize) -> Option<Vec<f64>> {
        let mut a = a0.to_vec();
        for col in 0..dim {
            let piv = (col..dim)
                .max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs()))
                .unwrap();
            if a[piv][col].abs() < 1e-14 {
                return None;
            }
            a.swap(col, piv);
            for row in 0..dim {
                if row != col {
                    let f = a[row][col] / a[col][col];
                    let pivot_row = a[col].clone();
                    for (dst, src) in a[row][col..=dim].iter_mut().zip(&pivot_row[col..=dim]) {
                        *dst -= f * src;
                    }
                }
            }
        }
        Some((0..dim).map(|i| a[i][dim] / a[i][i]).collect())
    }

    /// `acc + a·b` in double-double arithmetic (error-free transformations).
    fn dd_add_prod(acc: (f64, f64), a: f64, b: f64) -> (f64, f64) {
        let p = a * b;
        let pe = a.mul_add(b, -p);
        let s = acc.0 + p;
        let bb = s - acc.0;
        let se = (acc.0 - (s - bb)) + (p - bb);
        let lo = acc.1 + pe + se;
        let hi = s + lo;
        (hi, lo - (hi - s))
    }

    /// One row `g` of a link velocity component: tangential or normal at heading `th`,
    /// position `(x, y)` relative to the centre of mass.
    fn link_row(th: f64, x: f64, y: f64, normal: bool) -> [f64; 3] {
        let (s, c) = th.sin_cos();
        if normal {
            [-s, c, x * c + y * s]
        } else {
            [c, s, x * s - y * c]
        }
    }

    /// Random problem over the scales of the brief; `generic = false` adds degeneracies
    /// (zero rows, duplicates, parallel rows, many planes through one point, zero w*).
    fn random_problem(rng: &mut Rng, k: usize, generic: bool) -> Problem {
        let m = [rng.log(-8.0, 2.0), rng.log(-8.0, 2.0), rng.log(-8.0, 2.0)];
        let mut ws = [0.0; 3];
        if generic || !rng.chance(0.15) {
            let mag = rng.log(-3.0, 1.0);
            for v in &mut ws {
                *v = rng.range(-1.0, 1.0) * mag;
            }
        }
        let point = [rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), rng.range(-5.0, 5.0)];
        let through_point = !generic && rng.chance(0.5);
        let mut g: Vec<[f64; 3]> = Vec::new();
        let mut c = Vec::new();
        let mut beta = Vec::new();
        for i in 0..k {
            let mut row = if rng.chance(0.5) {
                link_row(
                    rng.range(-3.2, 3.2),
                    rng.range(-1.0, 1.0),
                    rng.range(-1.0, 1.0),
                    rng.chance(0.5),
                )
            } else {
                let s = rng.log(-1.0, 1.0);
                [
                    rng.range(-1.0, 1.0) * s,
                    rng.range(-1.0, 1.0) * s,
                    rng.range(-1.0, 1.0) * s,
                ]
            };
            if !generic && i > 0 && rng.chance(0.15) {
                let src = g[rng.below(i)];
                let f = if rng.chance(0.5) { 1.0 } else { rng.range(-2.0, 2.0) };
                row = [src[0] * f, src[1] * f, src[2] * f];
            }
            if !generic && rng.chance(0.05) {
                row = [0.0; 3];
            }
            let ci = if through_point && rng.chance(0.8) {
                -dot(&row, &point)
            } else if !generic && rng.chance(0.2) {
                0.0
            } else {
                rng.range(-1.0, 1.0) * rng.log(-2.0, 1.0)
            };
            let bi = if rng.chance(0.1) { 0.0 } else { rng.log(-3.0, 2.0) };
            g.push(row);
            c.push(ci);
            beta.push(bi);
        }
        Problem { m, ws, g, c, beta }
    }

    #[derive(Clone, Copy)]
    struct Gait {
        h: f64,
        mu_t: f64,
        mu_n: f64,
        freq: f64,
    }

    fn snake(n: usize, t: f64, ws: [f64; 3]) -> Problem {
        snake_with(n, t, ws, SLIDING)
    }

    /// Small time step, low friction, fast gait: links mostly slide.
    const SLIDING: Gait = Gait {
        h: 1e-3,
        mu_t: 0.1,
        mu_n: 0.5,
        freq: 2.0,
    };
    /// Large time step, strong anisotropic friction, slow gait: links grip.
    const GRIPPING: Gait = Gait {
        h: 1e-2,
        mu_t: 0.3,
        mu_n: 3.0,
        freq: 0.3,
    };

    /// Adversarial problem: nearly parallel rows (relative perturbations down to 1e-16)
    /// whose planes nearly pass through one point, `w*` close to that point.
    fn adversarial_problem(rng: &mut Rng, k: usize) -> Problem {
        adversarial_with(rng, k, None, None)
    }

    fn adversarial_with(rng: &mut Rng, k: usize, eps_fix: Option<f64>, noise_fix: Option<f64>) -> Problem {
        let m = [rng.log(-8.0, 2.0), rng.log(-8.0, 2.0), rng.log(-8.0, 2.0)];
        let point = [rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), rng.range(-5.0, 5.0)];
        let nbase = 1 + rng.below(3);
        let bases: Vec<[f64; 3]> = (0..nbase)
            .map(|_| [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)])
            .collect();
        let mut g = Vec::new();
        let mut c = Vec::new();
        let mut beta = Vec::new();
        for _ in 0..k {
            let base = bases[rng.below(nbase)];
            let f = rng.range(-2.0, 2.0);
            let eps = eps_fix.unwrap_or_else(|| if rng.chance(0.3) { 0.0 } else { rng.log(-16.0, -4.0) });
            let row = [
                base[0] * f + eps * rng.range(-1.0, 1.0),
                base[1] * f + eps * rng.range(-1.0, 1.0),
                base[2] * f + eps * rng.range(-1.0, 1.0),
            ];
            let noise = noise_fix.map(|v| v * rng.range(-1.0, 1.0)).unwrap_or_else(|| {
                if rng.chance(0.5) {
                    0.0
                } else {
                    rng.log(-16.0, -6.0) * rng.range(-1.0, 1.0)
                }
            });
            c.push(-dot(&row, &point) + noise);
            g.push(row);
            beta.push(rng.log(-3.0, 2.0));
        }
        let off = rng.log(-8.0, 1.0);
        let ws = [
            point[0] + off * rng.range(-1.0, 1.0),
            point[1] + off * rng.range(-1.0, 1.0),
            point[2] + off * rng.range(-1.0, 1.0),
        ];
        Problem { m, ws, g, c, beta }
    }

    /// A planar snake of `n` links (2n terms) at time `t`, serpenoid gait.
    fn snake_with(n: usize, t: f64, ws: [f64; 3], gait: Gait) -> Problem {
        let (len, ml, grav) = (0.1, 0.05, 9.81);
        let Gait { h, mu_t, mu_n, freq } = gait;
        let shape = |t: f64| -> Vec<(f64, f64, f64)> {
            let mut th = Vec::with_capacity(n);
            let mut pos = Vec::with_capacity(n);
            let (mut x, mut y, mut heading) = (0.0, 0.0, 0.0);
            for i in 0..n {
                heading += 0.4 * (freq * t - 0.8 * i as f64).sin() / n.max(1) as f64 * 5.0;
                let (s, c) = f64::sin_cos(heading);
                pos.push((x + 0.5 * len * c, y + 0.5 * len * s));
                th.push(heading);
                x += len * c;
                y += len * s;
            }
            let cx = pos.iter().map(|p| p.0).sum::<f64>() / n as f64;
            let cy = pos.iter().map(|p| p.1).sum::<f64>() / n as f64;
            (0..n).map(|i| (th[i], pos[i].0 - cx, pos[i].1 - cy)).collect()
        };
        let now = shape(t);
        let dt = 1e-6;
        let next = shape(t + dt);
        let mut g = Vec::new();
        let mut c = Vec::new();
        let mut beta = Vec::new();
        let mut inertia = 0.0;
        for i in 0..n {
            let (th, x, y) = now[i];
            let vx = (next[i].1 - x) / dt;
            let vy = (next[i].2 - y) / dt;
            inertia += ml * (x * x + y * y + len * len / 12.0);
            for normal in [false, true] {
                let row = link_row(th, x, y, normal);
                g.push(row);
                c.push(row[0] * vx + row[1] * vy);
                beta.push(h * ml * grav * if normal { mu_n } else { mu_t });
            }
        }
        let mass = ml * n as f64;
        Problem {
            m: [mass, mass, inertia],
            ws,
            g,
            c,
            beta,
        }
    }

    fn check_against_brute_force(p: &Problem) {
        let mut ws = Workspace::new(16);
        let sol = p.solve(&mut ws, [0.0; 3]);
        verify(p, &ws, &sol);
        if let Some(wb) = brute_force(p) {
            let d = p.rel_dist(&sol.w, &wb);
            assert!(d <= 1e-9, "solver {:?} vs brute force {wb:?}: {d}\n{p:?}", sol.w);
        } else {
            panic!("brute force found no KKT point for a generic problem: {p:?}");
        }
    }

    #[test]
    fn one_term_analytic() {
        let mut ws = Workspace::new(4);
        for &(wx, b) in &[
            (3.0, 1.0),
            (-3.0, 1.0),
            (0.5, 1.0),
            (-0.999, 1.0),
            (1.0, 1.0),
            (2.0, 0.0),
            (0.0, 0.3),
        ] {
            let p = Problem {
                m: [1.0; 3],
                ws: [wx, 0.25, -7.0],
                g: vec![[1.0, 0.0, 0.0]],
                c: vec![0.0],
                beta: vec![b],
            };
            let sol = p.solve(&mut ws, [0.0; 3]);
            let expect = if wx > b {
                wx - b
            } else if wx < -b {
                wx + b
            } else {
                0.0
            };
            assert_eq!(sol.w[0], expect, "w*_x = {wx}, beta = {b}");
            assert_eq!(sol.w[1], 0.25);
            assert_eq!(sol.w[2], -7.0);
            if b > 0.0 {
                verify(&p, &ws, &sol);
                let stick = wx.abs() < b;
                if wx.abs() != b {
                    assert_eq!(sol.stick_count, usize::from(stick));
                }
                if stick {
                    assert_eq!(ws.multipliers()[0], wx);
                }
            }
        }
    }

    #[test]
    fn frictionless_returns_w_star_exactly() {
        let mut ws = Workspace::new(8);
        let p = Problem {
            m: [1e-8, 3.0, 100.0],
            ws: [0.1, -3.7, 1.0 / 3.0],
            g: vec![[1.0, 2.0, 3.0], [0.0; 3], [0.5, -1.0, 0.0]],
            c: vec![1.0, 2.0, -1.0],
            beta: vec![0.0, 5.0, 0.0],
        };
        let sol = p.solve(&mut ws, [9.0, 9.0, 9.0]);
        assert_eq!(sol.w, p.ws);
        assert!(sol.exact);
        assert_eq!(sol.stick_count, 0);
        assert_eq!(ws.states(), &[TermState::Inactive; 3]);
        assert_eq!(sol.objective, 10.0);
        // No terms at all.
        let sol = ws.solve(p.m, p.ws, &[], &[], &[], [0.0; 3]).unwrap();
        assert_eq!(sol.w, p.ws);
    }

    #[test]
    fn all_stick_degenerate_returns_zero() {
        for n in [1usize, 2, 5, 64] {
            let mut p = snake(n, 0.3, [0.0; 3]);
            p.c.iter_mut().for_each(|c| *c = 0.0);
            let mut ws = Workspace::new(128);
            for warm in [[0.0; 3], [1.0, -2.0, 3.0]] {
                let sol = p.solve(&mut ws, warm);
                assert_eq!(sol.w, [0.0; 3], "n = {n}");
                assert_eq!(sol.stick_count, 2 * n);
                verify(&p, &ws, &sol);
            }
            // Small w* inside the friction cone: still exactly at rest (for n = 1 the
            // single link sits at the centre of mass and cannot resist rotation).
            p.ws = [1e-4, -2e-4, 1e-3];
            let sol = p.solve(&mut ws, [0.0; 3]);
            let expect = if n == 1 { [0.0, 0.0, 1e-3] } else { [0.0; 3] };
            assert_eq!(sol.w, expect, "n = {n}");
            verify(&p, &ws, &sol);
        }
        // Generic rows, all planes through 0, many more than 3 terms.
        let mut rng = Rng::new(7);
        let g: Vec<[f64; 3]> = (0..40)
            .map(|_| [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)])
            .collect();
        let p = Problem {
            m: [1e-8, 1.0, 1e2],
            ws: [0.0; 3],
            g,
            c: vec![0.0; 40],
            beta: vec![1e-3; 40],
        };
        let mut ws = Workspace::new(40);
        let sol = p.solve(&mut ws, [0.1, 0.2, 0.3]);
        assert_eq!(sol.w, [0.0; 3]);
        verify(&p, &ws, &sol);
    }

    #[test]
    fn many_planes_through_a_point() {
        // All planes through p, w* near p: the minimiser is p itself (degenerate, > 3 sticks).
        let mut rng = Rng::new(11);
        let point = [0.3, -1.2, 2.5];
        for _ in 0..50 {
            let k = 4 + rng.below(20);
            let g: Vec<[f64; 3]> = (0..k)
                .map(|_| [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)])
                .collect();
            let c: Vec<f64> = g.iter().map(|r| -dot(r, &point)).collect();
            let p = Problem {
                m: [rng.log(-2.0, 1.0), rng.log(-2.0, 1.0), rng.log(-2.0, 1.0)],
                ws: [point[0] + 1e-3, point[1] - 2e-3, point[2] + 1e-3],
                g,
                c,
                beta: vec![1.0; k],
            };
            let mut ws = Workspace::new(32);
            let sol = p.solve(&mut ws, [0.0; 3]);
            verify(&p, &ws, &sol);
            assert!(p.rel_dist(&sol.w, &point) <= 1e-14, "{:?}", sol.w);
            assert_eq!(sol.stick_count, k);
        }
    }

    #[test]
    fn stick_is_exact() {
        // Two sticking terms and one slipping; the sticking equations hold to round-off.
        let p = Problem {
            m: [2.0, 3.0, 0.5],
            ws: [0.4, -0.3, 0.8],
            g: vec![[1.0, 0.3, -0.2], [0.1, 1.0, 0.5], [0.0, 0.2, 1.0]],
            c: vec![-0.3, 0.1, 5.0],
            beta: vec![5.0, 5.0, 0.1],
        };
        let mut ws = Workspace::new(3);
        let sol = p.solve(&mut ws, [0.0; 3]);
        verify(&p, &ws, &sol);
        assert_eq!(ws.states()[..2], [TermState::Stick, TermState::Stick]);
        assert_eq!(ws.states()[2], TermState::SlipPositive);
        for k in 0..2 {
            let z = dot(&p.g[k], &sol.w) + p.c[k];
            assert!(z.abs() <= 4.0 * f64::EPSILON, "z_{k} = {z}");
        }
        assert!(sol.stick_gap <= 1e-15);
        // Single sticking term with exactly representable data: z = 0 exactly.
        let p = Problem {
            m: [1.0; 3],
            ws: [0.5, 0.0, 0.0],
            g: vec![[1.0, 0.0, 0.0]],
            c: vec![-0.25],
            beta: vec![1.0],
        };
        let sol = p.solve(&mut ws, [3.0, 3.0, 3.0]);
        assert_eq!(sol.w[0], 0.25);
        assert_eq!(ws.states()[0], TermState::Stick);
    }

    #[test]
    fn duplicates_parallel_zero_and_inactive_terms() {
        let base = [0.6, -0.8, 0.3];
        let p = Problem {
            m: [1.0, 2.0, 0.1],
            ws: [0.05, 0.02, -0.01],
            g: vec![
                base,
                base,
                [-1.2, 1.6, -0.6],
                [0.0; 3],
                [0.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
                [1.0, 0.0, 0.0],
            ],
            c: vec![0.0, 0.0, 0.0, 3.0, 0.01, -0.01, 0.0],
            beta: vec![1.0, 0.5, 0.25, 1.0, 0.001, 0.001, 0.0],
        };
        let mut ws = Workspace::new(8);
        let sol = p.solve(&mut ws, [0.0; 3]);
        verify(&p, &ws, &sol);
        assert_eq!(ws.states()[3], TermState::Inactive);
        assert_eq!(ws.states()[6], TermState::Inactive);
        let z = dot(&base, &sol.w);
        assert!(z.abs() <= 1e-16, "{z}");
        if let Some(wb) = brute_force(&p) {
            assert!(p.rel_dist(&sol.w, &wb) <= 1e-9);
        }
    }

    #[test]
    fn invalid_input_is_an_error() {
        let mut ws = Workspace::new(2);
        let g = [[1.0, 0.0, 0.0]; 3];
        assert!(matches!(
            ws.solve([1.0; 3], [0.0; 3], &g[..2], &[0.0], &[1.0, 1.0], [0.0; 3]),
            Err(SolveError::LengthMismatch { .. })
        ));
        assert!(matches!(
            ws.solve([1.0; 3], [0.0; 3], &g, &[0.0; 3], &[1.0; 3], [0.0; 3]),
            Err(SolveError::CapacityExceeded { .. })
        ));
        assert!(matches!(
            ws.solve([1.0, 0.0, 1.0], [0.0; 3], &g[..1], &[0.0], &[1.0], [0.0; 3]),
            Err(SolveError::InvalidMass { index: 1, .. })
        ));
        assert!(matches!(
            ws.solve([1.0; 3], [0.0; 3], &g[..1], &[0.0], &[-1.0], [0.0; 3]),
            Err(SolveError::NegativeBeta { .. })
        ));
        assert!(matches!(
            ws.solve([1.0; 3], [f64::NAN, 0.0, 0.0], &g[..1], &[0.0], &[1.0], [0.0; 3]),
            Err(SolveError::NonFinite { .. })
        ));
        assert!(matches!(
            ws.solve([1.0; 3], [0.0; 3], &g[..1], &[f64::INFINITY], &[1.0], [0.0; 3]),
            Err(SolveError::NonFinite { .. })
        ));
        assert!(matches!(
            ws.solve([1.0; 3], [0.0; 3], &g[..1], &[0.0], &[1e308], [0.0; 3])
                .map(|s| s.exact),
            Ok(true)
        ));
        let err = ws
            .solve([1e-300; 3], [0.0; 3], &g[..1], &[0.0], &[1e300], [0.0; 3])
            .unwrap_err();
        assert!(matches!(err, SolveError::Overflow { .. }), "{err}");
        // A NaN warm start is ignored.
        let sol = ws
            .solve([1.0; 3], [2.0, 0.0, 0.0], &g[..1], &[0.0], &[1.0], [f64::NAN; 3])
            .unwrap();
        assert_eq!(sol.w, [1.0, 0.0, 0.0]);
    }

    #[test]
    fn deterministic_and_warm_start_independent() {
        let mut rng = Rng::new(3);
        let mut ws = Workspace::new(64);
        let mut other = Workspace::new(64);
        for _ in 0..100 {
            let k = 1 + rng.below(30);
            let p = random_problem(&mut rng, k, false);
            let a = p.solve(&mut ws, [0.0; 3]);
            let q = random_problem(&mut rng, 20, false);
            q.solve(&mut ws, [0.0; 3]);
            let b = p.solve(&mut ws, [0.0; 3]);
            let c = p.solve(&mut other, [0.0; 3]);
            assert_eq!(a.w.map(f64::to_bits), b.w.map(f64::to_bits));
            assert_eq!(a.w.map(f64::to_bits), c.w.map(f64::to_bits));
            for warm in [p.ws, [10.0, -10.0, 10.0], a.w] {
                let s = p.solve(&mut ws, warm);
                verify(&p, &ws, &s);
                assert!(p.rel_dist(&s.w, &a.w) <= 1e-12);
            }
        }
    }

    #[test]
    fn solve_does_not_allocate() {
        let mut rng = Rng::new(5);
        let problems: Vec<Problem> = (0..200)
            .map(|i| random_problem(&mut rng, 1 + i % 128, i % 2 == 0))
            .collect();
        let mut ws = Workspace::new(128);
        alloc_counter::COUNT.with(|c| c.set(0));
        alloc_counter::TRACK.with(|t| t.set(true));
        for p in &problems {
            let _ = ws.solve(p.m, p.ws, &p.g, &p.c, &p.beta, [0.0; 3]);
        }
        alloc_counter::TRACK.with(|t| t.set(false));
        assert_eq!(alloc_counter::COUNT.with(|c| c.get()), 0);
    }

    /// Long randomized stress run (`STRESS_COUNT` problems, default 100 000):
    /// `cargo test --release stress -- --ignored --nocapture`. Regular problems must verify
    /// (and match the brute force when small and generic); the adversarial near-parallel
    /// ones are only counted.
    #[test]
    #[ignore]
    fn stress() {
        let count: u64 = std::env::var("STRESS_COUNT")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(100_000);
        let mut ws = Workspace::new(128);
        let mut max_iter = 0;
        let mut total_iter = 0u64;
        let (mut adv_count, mut adv_fail, mut adv_worst) = (0u64, 0u64, 0.0f64);
        for seed in 0..count {
            let mut rng = Rng::new(seed ^ 0xABCD_EF01);
            let generic = seed % 2 == 0 && seed % 8 != 6;
            let k = if seed % 4 < 2 {
                1 + rng.below(6)
            } else {
                1 + rng.below(128)
            };
            let adversarial = seed % 8 >= 6;
            if adversarial && std::env::var_os("NO_ADV").is_some() {
                continue;
            }
            let p = if adversarial {
                adversarial_problem(&mut rng, k)
            } else {
                random_problem(&mut rng, k, generic)
            };
            let warm = if seed % 3 == 0 {
                [0.0; 3]
            } else {
                [rng.range(-10.0, 10.0), rng.range(-10.0, 10.0), rng.range(-10.0, 10.0)]
            };
            let sol = p.solve(&mut ws, warm);
            max_iter = max_iter.max(sol.iterations);
            total_iter += u64::from(sol.iterations);
            if adversarial {
                adv_count += 1;
                if sol.exact {
                    verify_with(&p, &ws, &sol, CERTIFICATE_TOLERANCE);
                } else {
                    adv_fail += 1;
                    adv_worst = adv_worst.max(sol.stationarity_residual);
                }
                continue;
            }
            let res = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                verify(&p, &ws, &sol);
                if k <= 6 && generic {
                    let wb = brute_force(&p).expect("brute force");
                    let d = p.rel_dist(&sol.w, &wb);
                    assert!(d <= 1e-9, "brute force distance {d}");
                }
            }));
            if res.is_err() {
                eprintln!("seed {seed} k {k} generic {generic}\n{p:?}");
                panic!("stress failure");
            }
        }
        eprintln!("adversarial: {adv_fail}/{adv_count} not certified, worst stationarity {adv_worst:e}");
        eprintln!(
            "stress ok: {count} problems, max iterations {max_iter}, mean {:.2}",
            total_iter as f64 / count as f64
        );
    }

    /// Nearly parallel rows whose planes nearly meet in one point: the hardest inputs for
    /// the stick-set identification. Exact answers must verify; the rare uncertified ones
    /// must still be finite, keep the multipliers in their boxes and be near-optimal.
    #[test]
    fn near_parallel_concurrent_planes() {
        let mut ws = Workspace::new(8);
        let mut not_exact = 0;
        let (mut worst, mut worst_exact, mut worst_dist) = (0.0f64, 0.0f64, 0.0f64);
        for seed in 0..600u64 {
            let mut rng = Rng::new(seed * 7 + 1);
            let k = 2 + rng.below(4);
            let p = adversarial_problem(&mut rng, k);
            let sol = p.solve(&mut ws, [0.0; 3]);
            assert!(sol.w.iter().all(|v| v.is_finite()));
            assert!(ws.multipliers().iter().zip(&p.beta).all(|(l, b)| l.abs() <= *b));
            if sol.exact {
                verify_with(&p, &ws, &sol, CERTIFICATE_TOLERANCE);
            } else {
                not_exact += 1;
            }
            if let Some(wb) = brute_force(&p) {
                let mut scale = p.objective(&wb).abs();
                for k in 0..k {
                    scale += p.beta[k] * (p.c[k].abs() + norm(&p.g[k]) * norm(&sol.w));
                }
                let excess = (p.objective(&sol.w) - p.objective(&wb)) / scale;
                if sol.exact {
                    worst_exact = worst_exact.max(excess);
                } else {
                    worst = worst.max(excess);
                    worst_dist = worst_dist.max(p.rel_dist(&sol.w, &wb));
                }
            }
        }
        println!(
            "near-parallel: {not_exact}/600 not certified; objective excess over brute force: \
             certified {worst_exact:e}, fallback {worst:e} (distance {worst_dist:e})"
        );
        assert!(not_exact <= 90, "{not_exact} of 600 not certified");
        assert!(
            worst_exact <= 10.0 * CERTIFICATE_TOLERANCE,
            "objective excess {worst_exact:e}"
        );
        assert!(worst <= 1e-7, "fallback objective excess {worst:e}");
        assert!(worst_dist <= 1e-6, "fallback distance {worst_dist:e}");
    }

    #[test]
    fn large_random_problems_are_exact() {
        let mut rng = Rng::new(17);
        let mut ws = Workspace::new(128);
        for i in 0..300 {
            let k = 64 + rng.below(65);
            let p = random_problem(&mut rng, k, i % 3 == 0);
            let sol = p.solve(&mut ws, [0.0; 3]);
            verify(&p, &ws, &sol);
        }
    }

    #[test]
    fn snake_sequences_are_exact() {
        for gait in [SLIDING, GRIPPING] {
            for at_rest in [false, true] {
                for n in [1usize, 2, 5, 20, 64] {
                    let problems = sequence(n, 150, gait, at_rest);
                    let mut ws = Workspace::new(128);
                    let mut w = [0.0; 3];
                    for p in &problems {
                        let sol = p.solve(&mut ws, w);
                        verify(p, &ws, &sol);
                        w = sol.w;
                    }
                }
            }
        }
    }

    /// Simulated time-step sequence: `w*` is the previous velocity plus a periodic drive.
    fn sequence(n: usize, steps: usize, gait: Gait, at_rest: bool) -> Vec<Problem> {
        let mut w = [0.0; 3];
        let mut ws = Workspace::new(128);
        (0..steps)
            .map(|step| {
                let t = step as f64 * gait.h;
                let amp = if at_rest { 1e-4 } else { 1.0 };
                let drive = [0.02 * (3.0 * t).sin(), 0.01 * (2.0 * t).cos(), 0.2 * t.sin()];
                let mut p = snake_with(
                    n,
                    t,
                    [w[0] + amp * drive[0], w[1] + amp * drive[1], w[2] + amp * drive[2]],
                    gait,
                );
                if at_rest {
                    p.c.iter_mut().for_each(|c| *c = 0.0);
                }
                w = p.solve(&mut ws, w).w;
                p
            })
            .collect()
    }

    /// Timing print (not an assertion); meaningful with `cargo test --release`.
    #[test]
    fn timing_report() {
        let steps = if cfg!(debug_assertions) { 100 } else { 10_000 };
        for (name, gait, at_rest) in [
            ("sliding", SLIDING, false),
            ("gripping", GRIPPING, false),
            ("at rest", GRIPPING, true),
        ] {
            for n in [5usize, 64] {
                let problems = sequence(n, steps, gait, at_rest);
                let mut ws = Workspace::new(128);
                let mut w = [0.0; 3];
                let (mut exact, mut iters, mut sticks) = (0usize, 0u64, 0usize);
                let start = std::time::Instant::now();
                for p in &problems {
                    let sol = p.solve(&mut ws, w);
                    w = sol.w;
                    exact += usize::from(sol.exact);
                    iters += u64::from(sol.iterations);
                    sticks += sol.stick_count;
                }
                let warm = start.elapsed().as_secs_f64() / steps as f64;
                let start = std::time::Instant::now();
                for p in &problems {
                    std::hint::black_box(p.solve(&mut ws, [0.0; 3]));
                }
                let cold = start.elapsed().as_secs_f64() / steps as f64;
                println!(
                    "{name:>8} K = {:3}: warm {:7.3} us/solve, cold {:7.3} us/solve, exact {exact}/{steps}, \
                     mean iterations {:.2}, mean sticks {:.2}",
                    2 * n,
                    warm * 1e6,
                    cold * 1e6,
                    iters as f64 / steps as f64,
                    sticks as f64 / steps as f64
                );
            }
        }
    }

    #[test]
    fn absurd_scales_never_panic_or_nan() {
        let mut rng = Rng::new(99);
        let mut ws = Workspace::new(32);
        for _ in 0..3000 {
            let k = 1 + rng.below(32);
            let e = |rng: &mut Rng| {
                if rng.chance(0.1) {
                    0.0
                } else {
                    rng.range(-1.0, 1.0) * rng.log(-150.0, 150.0)
                }
            };
            let m = [rng.log(-150.0, 150.0), rng.log(-150.0, 150.0), rng.log(-150.0, 150.0)];
            let w_star = [e(&mut rng), e(&mut rng), e(&mut rng)];
            let g: Vec<[f64; 3]> = (0..k).map(|_| [e(&mut rng), e(&mut rng), e(&mut rng)]).collect();
            let c: Vec<f64> = (0..k).map(|_| e(&mut rng)).collect();
            let beta: Vec<f64> = (0..k).map(|_| e(&mut rng).abs()).collect();
            let warm = [e(&mut rng), e(&mut rng), e(&mut rng)];
            if let Ok(sol) = ws.solve(m, w_star, &g, &c, &beta, warm) {
                assert!(sol.w.iter().all(|v| v.is_finite()), "{sol:?}");
                assert!(ws.multipliers().iter().zip(&beta).all(|(l, b)| l.abs() <= *b));
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 300, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn prop_matches_brute_force(seed in any::<u64>(), k in 1usize..=6) {
            let p = random_problem(&mut Rng::new(seed), k, true);
            check_against_brute_force(&p);
        }

        #[test]
        fn prop_certificate_with_degeneracies(seed in any::<u64>(), k in 1usize..=40) {
            let p = random_problem(&mut Rng::new(seed), k, false);
            let mut ws = Workspace::new(40);
            let sol = p.solve(&mut ws, [0.0; 3]);
            verify(&p, &ws, &sol);
            if let Some(wb) = if k <= 6 { brute_force(&p) } else { None } {
                // Degenerate problems may have no KKT point with ≤ 3 sticks and box-valid
                // multipliers in the enumeration; the objective must still not be worse.
                // Tolerance: round-off of the objective itself, Σ β_k ε (|c_k| + |g_k||w|).
                let mut tol = p.objective(&wb).abs();
                for k in 0..k {
                    tol += p.beta[k] * (p.c[k].abs() + norm(&p.g[k]) * norm(&sol.w));
                }
                prop_assert!(p.objective(&sol.w) <= p.objective(&wb) + 1e-12 * tol);
            }
        }
    }
}
