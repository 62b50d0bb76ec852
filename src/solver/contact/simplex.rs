//! The bounded-variable phase-1 simplex that finds stick multipliers in their
//! boxes (the degenerate case of the certificate: more sticking terms than the
//! rank of their normals).

use super::linalg::solve_small;
use super::{PIV_TOL, RC_TOL};

/// Phase-1 bounded-variable simplex: finds `x ∈ [−bounds, bounds]` with
/// `Σ_j x_j cols_j = rhs` in the first `m ≤ 3` coordinates, starting from the (clamped)
/// values in `x[..n]`. `x` and `basic` must have room for `n + m` entries (the artificial
/// variables). Bland's rule makes it finite; the iteration count is bounded anyway.
/// `Err(Some(y))`: proven infeasible, `y` is the phase-1 dual (`y·cols_j > 0`: `x_j` would
/// have to exceed its upper bound); `Err(None)`: numerical breakdown.
pub(super) fn lp_feasible(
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
