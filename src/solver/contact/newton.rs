//! Phase 1: the smoothed (Huber) problem solved by semismooth Newton with an
//! exact line search, over the continuation in the stiffness.

use super::linalg::{chol_solve, dot, orth_residual};
use super::*;

impl Workspace {
    /// Sets the per-term Huber stiffness `κ_j = ρ max(1, b_j/G)` of a continuation stage.
    /// The stick band is then `|d_j| ≤ b_j/κ_j = min(b_j, G)/ρ`: relative to the friction
    /// scale when friction is weak, relative to the geometric scale `G` when it dominates.
    pub(super) fn set_stiffness(&mut self, rho: f64, geo: f64) {
        for j in 0..self.active {
            // Capped so that κ q² and κ d stay finite for absurd input scales.
            self.kappa[j] = (rho * (self.bound[j] / geo).max(1.0)).min(1e200);
        }
    }

    /// Classifies every active term at `u` with the current stiffnesses, stores `d_j`, the
    /// smoothed multipliers `ν_j = clamp(κ_j d_j, −b_j, b_j)` and the classes; returns the
    /// smoothed gradient and whether any class changed.
    pub(super) fn classify(&mut self, u: &[f64; 3], us: &[f64; 3]) -> ([f64; 3], bool) {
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
    pub(super) fn newton_direction(&self, grad: &[f64; 3]) -> [f64; 3] {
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
    pub(super) fn newton_stage(&mut self, u: &mut [f64; 3], us: &[f64; 3], scale: f64, iterations: &mut u32) {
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
    pub(super) fn line_search(&mut self, p: &[f64; 3], gp: f64) -> f64 {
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

    /// Objective in scaled coordinates, `½|u − u*|² + Σ b_j |d_j(u)|` (up to a constant).
    pub(super) fn objective_scaled(&self, u: &[f64; 3], us: &[f64; 3]) -> f64 {
        let du = [u[0] - us[0], u[1] - us[1], u[2] - us[2]];
        let mut f = 0.5 * dot(&du, &du);
        for j in 0..self.active {
            f += self.bound[j] * (dot(&self.dir[j], u) + self.off[j]).abs();
        }
        f
    }
}
