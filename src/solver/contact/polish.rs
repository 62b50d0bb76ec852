//! Phase 2: the exact active-set polish of the stick/slip classes read from the
//! smoothed solution, the refinement in the caller's coordinates and the repair
//! of a failed class.

use super::linalg::*;
use super::simplex::lp_feasible;
use super::*;

impl Workspace {
    /// Exact active-set polish for the current classes; on success returns the exact `u`
    /// and the relative box violation before clamping, and stores stick multipliers in
    /// `nu_pol`.
    pub(super) fn polish(&mut self, us: &[f64; 3], scale: f64) -> Result<([f64; 3], f64), Fail> {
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
    pub(super) fn refine(&self, g: &[[f64; 3]], c: &[f64], sm: &[f64; 3], u: &[f64; 3]) -> [f64; 3] {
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
    pub(super) fn basis_error(&self, rank: usize, basis_scale: &[f64; 3], sm: &[f64; 3]) -> [f64; 3] {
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

    /// Moves the offending term of a failed polish; `false` when there is nothing to move.
    pub(super) fn repair(&mut self, fail: Fail) -> bool {
        match fail {
            Fail::Sign(j) => self.cls[j] = STICK,
            Fail::Release(j, positive) => self.cls[j] = if positive { SLIP_POS } else { SLIP_NEG },
            Fail::Inconsistent(j) => self.cls[j] = if self.dist[j] > 0.0 { SLIP_POS } else { SLIP_NEG },
            Fail::Infeasible => return false,
        }
        true
    }
}
