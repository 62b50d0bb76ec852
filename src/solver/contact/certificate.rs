//! The KKT certificate: multipliers and term states written out, and the
//! optimality conditions checked in the caller's coordinates.

use super::linalg::*;
use super::*;

impl Workspace {
    /// Writes multipliers/states and computes the certificate in original coordinates.
    pub(super) fn finish(
        &mut self,
        problem: &VelocityProblem,
        sm: &[f64; 3],
        w: [f64; 3],
        certified_box: Option<f64>,
        iterations: u32,
    ) -> Solution {
        let VelocityProblem { m, w_star, g, c, beta } = *problem;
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
