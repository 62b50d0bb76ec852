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

/// `tanh(x)` to within 2 ulp of 1 absolutely and 1e-15 relatively, about twice as
/// fast as the C library's (which goes through `expm1`): an odd Taylor polynomial
/// for `|x| < 1/16` (truncation below 2e-17 relative), `(1 - e) / (1 + e)` with
/// `e = exp(-2|x|)` up to 19.1, where `tanh` is 1 to the last bit. The Newton
/// solve of the implicit step ([`crate::dynamics::smooth_velocity_solve`]) calls it
/// a few hundred times per step; its gradients only need this absolute accuracy.
#[inline(always)]
pub fn tanh_fast(x: f64) -> f64 {
    let a = x.abs();
    if a < 0.0625 {
        // tanh x = x - x^3/3 + 2x^5/15 - 17x^7/315 + 62x^9/2835 - 1382x^11/155925 + ...
        let z = x * x;
        let p = 1.0
            + z * (-1.0 / 3.0
                + z * (2.0 / 15.0 + z * (-17.0 / 315.0 + z * (62.0 / 2835.0 + z * (-1382.0 / 155925.0)))));
        x * p
    } else if a < 19.1 {
        let e = exp_nonpositive(-2.0 * a);
        ((1.0 - e) / (1.0 + e)).copysign(x)
    } else if a.is_nan() {
        x
    } else {
        1.0f64.copysign(x)
    }
}

/// `exp(y)` for `-1000 < y <= 0` to 2 ulp, inlined (the C library's is a call
/// through an errno wrapper, a third of [`tanh_fast`]'s cost): `y = k ln 2 + r`,
/// `|r| <= ln 2 / 2` (Cody-Waite with fdlibm's split of ln 2), `exp(r)` by its
/// Taylor polynomial to degree 13 (truncation below 2e-16), times `2^k`.
#[inline(always)]
fn exp_nonpositive(y: f64) -> f64 {
    const LN2_HI: f64 = 0.693_147_180_369_123_8; // 0x3fe62e42fee00000: k LN2_HI is exact
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10; // 0x3dea39ef35793c76
    const ROUND: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52: adding it rounds to an integer
    let k = (y * std::f64::consts::LOG2_E + ROUND) - ROUND;
    let r = (y - k * LN2_HI) - k * LN2_LO;
    let mut p = 1.0 / 6_227_020_800.0; // 1/13!
    for inv_fact in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + inv_fact;
    }
    p * f64::from_bits(((k as i64 + 1023) as u64) << 52)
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
    fn tanh_fast_matches_the_c_library() {
        // a dense sweep over every regime, both signs, and the branch edges
        let mut worst_abs = 0.0f64;
        let mut worst_rel = 0.0f64;
        let mut xs: Vec<f64> = (0..200_001).map(|i| -25.0 + 2.5e-4 * i as f64).collect();
        xs.extend([
            0.0, -0.0, 1e-300, 1e-12, 0.0625, -0.0625, 0.0624999, 19.1, 19.0999, 50.0, 1e6,
        ]);
        xs.extend((1..60).map(|k| 0.0625 * 0.8f64.powi(k)));
        for x in xs {
            let (a, b) = (tanh_fast(x), x.tanh());
            worst_abs = worst_abs.max((a - b).abs());
            if b != 0.0 {
                worst_rel = worst_rel.max(((a - b) / b).abs());
            }
            assert!(a.abs() <= 1.0 && (a == 0.0 || a.signum() == x.signum()), "{x}: {a}");
        }
        assert!(worst_abs <= 4.5e-16, "absolute {worst_abs:e}");
        assert!(worst_rel <= 1e-15, "relative {worst_rel:e}");
        assert!(tanh_fast(f64::NAN).is_nan());
        assert_eq!(tanh_fast(f64::INFINITY), 1.0);
        assert_eq!(tanh_fast(f64::NEG_INFINITY), -1.0);
    }

    #[test]
    fn exp_nonpositive_matches_the_c_library() {
        let mut worst = 0.0f64;
        for i in 0..=400_000 {
            let y = -40.0 * i as f64 / 400_000.0;
            let (a, b) = (exp_nonpositive(y), y.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst <= 4.5e-16, "relative {worst:e}");
        assert_eq!(exp_nonpositive(0.0), 1.0);
        assert!((exp_nonpositive(-700.0) / (-700.0f64).exp() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn log_cosh_is_stable() {
        assert!((log_cosh(0.3) - 0.3f64.cosh().ln()).abs() < 1e-15);
        assert!((log_cosh(-800.0) - (800.0 - std::f64::consts::LN_2)).abs() < 1e-12);
        assert_eq!(log_cosh(0.0), 0.0);
    }
}
