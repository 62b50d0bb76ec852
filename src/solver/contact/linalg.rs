//! Small dense linear algebra in three dimensions: dot products, Gram-Schmidt
//! residuals, a Cholesky solve and a pivoted solve of up to 3 x 3 systems.

#[inline]
pub(super) fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub(super) fn norm(a: &[f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

#[inline]
pub(super) fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[inline]
pub(super) fn axpy(y: &mut [f64; 3], alpha: f64, x: &[f64; 3]) {
    y[0] += alpha * x[0];
    y[1] += alpha * x[1];
    y[2] += alpha * x[2];
}

/// Component of `v` orthogonal to the orthonormal rows `q[..rank]` (two Gram–Schmidt passes).
pub(super) fn orth_residual(v: &[f64; 3], q: &[[f64; 3]; 3], rank: usize) -> [f64; 3] {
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
pub(super) fn perp_outside(v: &[f64; 3], q: &[[f64; 3]; 3], rank: usize) -> f64 {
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
pub(super) fn chol_solve(h: &[[f64; 3]; 3], b: &[f64; 3], n: usize) -> [f64; 3] {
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
pub(super) fn solve_small(a: &[[f64; 3]; 3], m: usize, b: &[f64; 3], transpose: bool) -> Option<[f64; 3]> {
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
