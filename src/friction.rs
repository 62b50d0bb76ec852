//! Anisotropic Coulomb ground friction at each link's contact (paper Eq. 5,
//! MODEL.md section 2).
//!
//! In the link frame the velocity splits into its tangential part
//! `v_t = u(theta) . v` and its normal part `v_n = u_perp(theta) . v`; the force is
//! `f = -m g (mu_t sgn(v_t) u + mu_n sgn(v_n) u_perp)`. The `tanh` law replaces
//! `sgn(v)` by `tanh(v / eps)`; the exact set-valued law is solved per time step by
//! the implicit solver ([`crate::contact`]).

use crate::geometry::Vec2;

/// Friction force (N) of the regularised law on a link with unit tangent `u`
/// moving at velocity `v` (m/s). `mg` is the normal load m g (N), `eps` m/s.
#[inline(always)]
pub fn tanh_force(mg: f64, mu_t: f64, mu_n: f64, inv_eps: f64, u: Vec2, v: Vec2) -> Vec2 {
    tanh_force_scaled(mg * mu_t, mg * mu_n, inv_eps, u, v)
}

/// [`tanh_force`] with the largest tangential and normal forces `ft_max`,
/// `fn_max` (N) given directly.
#[inline(always)]
pub fn tanh_force_scaled(ft_max: f64, fn_max: f64, inv_eps: f64, u: Vec2, v: Vec2) -> Vec2 {
    let vt = u[0] * v[0] + u[1] * v[1];
    let vn = -u[1] * v[0] + u[0] * v[1];
    let ft = -ft_max * (vt * inv_eps).tanh();
    let fn_ = -fn_max * (vn * inv_eps).tanh();
    [ft * u[0] - fn_ * u[1], ft * u[1] + fn_ * u[0]]
}

/// Power dissipated by friction (W, >= 0) for the `tanh` law: `-f . v`.
#[inline]
pub fn tanh_dissipation(mg: f64, mu_t: f64, mu_n: f64, inv_eps: f64, u: Vec2, v: Vec2) -> f64 {
    let f = tanh_force(mg, mu_t, mu_n, inv_eps, u, v);
    -(f[0] * v[0] + f[1] * v[1])
}

/// `log cosh(x)` without overflow: `|x| + log1p(exp(-2|x|)) - log 2`.
#[inline]
pub fn log_cosh(x: f64) -> f64 {
    let a = x.abs();
    a + (-2.0 * a).exp().ln_1p() - std::f64::consts::LN_2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn friction_opposes_motion_and_is_anisotropic() {
        let u = [0.6, 0.8];
        let n = [-0.8, 0.6];
        let inv_eps = 1e3;
        // pure tangential sliding: force along -u with magnitude mu_t m g
        let f = tanh_force(2.0, 0.1, 0.9, inv_eps, u, [u[0], u[1]]);
        assert!((f[0] + 0.2 * u[0]).abs() < 1e-12 && (f[1] + 0.2 * u[1]).abs() < 1e-12);
        // pure normal sliding: magnitude mu_n m g along -n
        let f = tanh_force(2.0, 0.1, 0.9, inv_eps, u, [n[0], n[1]]);
        assert!((f[0] + 1.8 * n[0]).abs() < 1e-12 && (f[1] + 1.8 * n[1]).abs() < 1e-12);
        // dissipative for any velocity
        for &(vx, vy) in &[(0.1, -0.3), (-1e-4, 2e-4), (0.0, 0.0), (5.0, 1.0)] {
            assert!(tanh_dissipation(1.0, 0.2, 0.7, inv_eps, u, [vx, vy]) >= 0.0);
        }
    }

    #[test]
    fn log_cosh_is_stable() {
        assert!((log_cosh(0.3) - 0.3f64.cosh().ln()).abs() < 1e-15);
        assert!((log_cosh(-800.0) - (800.0 - std::f64::consts::LN_2)).abs() < 1e-12);
        assert_eq!(log_cosh(0.0), 0.0);
    }
}
