//! Anisotropic Coulomb ground friction at each link's contact (paper Eq. 5,
//! docs/model.md section 2).
//!
//! In the link frame the velocity splits into its tangential part
//! `v_t = u(theta) . v` and its normal part `v_n = u_perp(theta) . v`; the force is
//! `f = -m g (mu_t sgn(v_t) u + mu_n sgn(v_n) u_perp)`. The `tanh` law replaces
//! `sgn(v)` by `tanh(v / eps)`; the exact set-valued law is solved per time step by
//! the implicit solver ([`crate::solver::contact`]).

use crate::model::geometry::Vec2;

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
/// for `|x| < 1/8` (truncation below 1e-17 relative), `(1 - e) / (1 + e)` with
/// `e = exp(-2|x|)` up to 19.1, where `tanh` is 1 to the last bit. The Newton
/// solve of the implicit step ([`crate::solver::dynamics::smooth_velocity_solve`]) calls it
/// a few hundred times per step; its gradients only need this absolute accuracy.
#[inline(always)]
pub fn tanh_fast(x: f64) -> f64 {
    let a = x.abs();
    if a < 0.125 {
        // tanh x = x - x^3/3 + 2x^5/15 - 17x^7/315 + 62x^9/2835 - 1382x^11/155925
        //          + 21844x^13/6081075 - 929569x^15/638512875 + ...
        let z = x * x;
        let p = 1.0
            + z * (-1.0 / 3.0
                + z * (2.0 / 15.0
                    + z * (-17.0 / 315.0
                        + z * (62.0 / 2835.0
                            + z * (-1382.0 / 155925.0 + z * (21844.0 / 6081075.0 + z * (-929569.0 / 638512875.0)))))));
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

/// `exp(y)` for `-708 < y <= 0` to 2 ulp, inlined (the C library's is a call
/// through an errno wrapper): `y = (64 m + j) ln 2 / 64 + r` with `|r| <= ln 2 / 128`
/// (Cody-Waite with a split of `ln 2 / 64` whose high part times any `64 m + j` in
/// range is exact), `exp(y) = 2^m 2^(j/64) exp(r)`, `2^(j/64)` from a table (the
/// correctly rounded values), `exp(r)` by its Taylor polynomial to degree 5
/// (truncation below 4e-17).
#[inline(always)]
fn exp_nonpositive(y: f64) -> f64 {
    const INV_STEP: f64 = 92.33248261689366; // 64 / ln 2
    const STEP_HI: f64 = 0.010830424695086549; // ln 2 / 64, 32 significant bits
    const STEP_LO: f64 = 1.162596423439437e-12; // ln 2 / 64 - STEP_HI
    const ROUND: f64 = 6_755_399_441_055_744.0; // 1.5 * 2^52: adding it rounds to an integer
    let z = y * INV_STEP + ROUND;
    let kf = z - ROUND;
    let r = (y - kf * STEP_HI) - kf * STEP_LO;
    // the integer kf, read off the low bits of z (z = 1.5 2^52 + kf has an ulp of 1)
    let k = (z.to_bits() as i64).wrapping_sub(ROUND.to_bits() as i64);
    let (m, j) = (k >> 6, (k & 63) as usize);
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0)))));
    EXP2_SIXTY_FOURTHS[j] * p * f64::from_bits(((m + 1023) as u64) << 52)
}

/// `2^(j/64)`, j = 0..63, correctly rounded.
#[allow(clippy::excessive_precision)]
const EXP2_SIXTY_FOURTHS: [f64; 64] = [
    1.0,
    1.0108892860517005,
    1.0218971486541166,
    1.0330248790212284,
    1.0442737824274138,
    1.0556451783605572,
    1.0671404006768237,
    1.0787607977571199,
    1.0905077326652577,
    1.102382583307841,
    1.1143867425958924,
    1.1265216186082418,
    1.1387886347566916,
    1.1511892299529827,
    1.1637248587775775,
    1.1763969916502812,
    1.189207115002721,
    1.202156731452703,
    1.215247359980469,
    1.22848053610687,
    1.241857812073484,
    1.255380757024691,
    1.2690509571917332,
    1.2828700160787783,
    1.2968395546510096,
    1.3109612115247644,
    1.3252366431597413,
    1.339667524053303,
    1.3542555469368927,
    1.3690024229745905,
    1.383909881963832,
    1.3989796725383112,
    std::f64::consts::SQRT_2,
    1.42961333839197,
    1.4451808069770467,
    1.460917794180647,
    1.4768261459394993,
    1.4929077282912648,
    1.5091644275934228,
    1.5255981507445384,
    1.5422108254079407,
    1.559004400237837,
    1.5759808451078865,
    1.593142151342267,
    1.6104903319492543,
    1.6280274218573478,
    1.645755478153965,
    1.6636765803267364,
    1.681792830507429,
    1.7001063537185235,
    1.718619298122478,
    1.7373338352737062,
    1.7562521603732995,
    1.7753764925265212,
    1.7947090750031072,
    1.8142521755003989,
    1.8340080864093424,
    1.8539791250833855,
    1.8741676341103,
    1.8945759815869656,
    1.9152065613971474,
    1.9360617934922943,
    1.9571441241754002,
    1.978456026387951,
];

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
            0.0, -0.0, 1e-300, 1e-12, 0.125, -0.125, 0.1249999, 19.1, 19.0999, 50.0, 1e6,
        ]);
        xs.extend((1..60).map(|k| 0.125 * 0.8f64.powi(k)));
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
