//! Kinematics of the constant-curvature chain (paper Eq. 1-4 and 13-14,
//! docs/model.md section 1) and the paper's marker Algorithms 1 and 2.
//!
//! The chord of segment i is written with `sinc`, never with `1/kappa`:
//! `c_i = l2 sinc(l2 kappa_i / 2) u((theta_i + theta_{i+1}) / 2)`. The paper's Eq. 3
//! and its B-matrices (Eq. 10-12) divide by kappa, kappa^2 and kappa^3 and are
//! singular whenever a segment is straight, which happens twice per gait cycle.

/// A 2-vector (m, m/s or m/s^2).
pub type Vec2 = [f64; 2];

/// `x` below which `sinc` and its derivatives are evaluated by their series.
const SINC_SERIES_BELOW: f64 = 0.25;

/// `sinc(x) = sin(x)/x` and its first two derivatives, exact to round-off for
/// every x (a Taylor series near 0, where the closed forms cancel).
#[inline]
pub fn sinc_jet(x: f64) -> (f64, f64, f64) {
    if x.abs() < SINC_SERIES_BELOW {
        // S = sum (-1)^n x^{2n} / (2n+1)!, differentiated term by term.
        let x2 = x * x;
        let s = 1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (1.0 - x2 / 110.0))));
        // S' = -x/3 + x^3/30 - x^5/840 + x^7/45360 - x^9/3991680
        let d1 = x * (-1.0 / 3.0 + x2 * (1.0 / 30.0 + x2 * (-1.0 / 840.0 + x2 * (1.0 / 45360.0 - x2 / 3991680.0))));
        // S'' = -1/3 + x^2/10 - x^4/168 + x^6/6480 - x^8/443520 + x^10/47174400
        let d2 = -1.0 / 3.0
            + x2 * (1.0 / 10.0 + x2 * (-1.0 / 168.0 + x2 * (1.0 / 6480.0 + x2 * (-1.0 / 443520.0 + x2 / 47174400.0))));
        (s, d1, d2)
    } else {
        let (sn, cs) = x.sin_cos();
        sinc_jet_closed(x, sn, cs)
    }
}

/// [`sinc_jet`] given `sin x`, `cos x`.
#[inline]
fn sinc_jet_sc(x: f64, sn: f64, cs: f64) -> (f64, f64, f64) {
    if x.abs() < SINC_SERIES_BELOW {
        sinc_jet(x)
    } else {
        sinc_jet_closed(x, sn, cs)
    }
}

#[inline]
fn sinc_jet_closed(x: f64, sn: f64, cs: f64) -> (f64, f64, f64) {
    let s = sn / x;
    let d1 = (x * cs - sn) / (x * x);
    let d2 = ((2.0 - x * x) * sn - 2.0 * x * cs) / (x * x * x);
    (s, d1, d2)
}

/// Buffers of one snake's shape at one instant, preallocated for N links.
///
/// Filled by [`Shape::compute`] from the heading `psi` (rad), its rate and the
/// segment curvatures with their first two time derivatives.
#[derive(Debug, Clone)]
pub struct Shape {
    n: usize,
    /// `s_i = l2 sum_{j>=i} kappa_j` and its rates (rad, rad/s, rad/s^2).
    s: Vec<f64>,
    s_dot: Vec<f64>,
    s_ddot: Vec<f64>,
    /// Link angles `theta_i`, rad (docs/model.md: `theta_i = psi + s_i - mean(s)`).
    pub theta: Vec<f64>,
    /// Link angular rates, rad/s.
    pub theta_dot: Vec<f64>,
    /// Link angular accelerations with `psi_ddot = 0`, rad/s^2 (filled only by a
    /// [`Shape::compute`] with `accel = true`).
    pub theta0_ddot: Vec<f64>,
    /// Unit tangents `u(theta_i)` (tail to head).
    pub tangent: Vec<Vec2>,
    /// `(cos x_i, sin x_i)` of each segment's half angle `x_i = l2 kappa_i / 2`.
    half: Vec<Vec2>,
    /// Link centres relative to the CoM, `rho_i = r_i - p`, m.
    pub rho: Vec<Vec2>,
    /// `d rho_i / dt`, m/s.
    pub rho_dot: Vec<Vec2>,
    /// `d^2 rho_i / dt^2` with `psi_ddot = 0`, m/s^2 (filled only by a
    /// [`Shape::compute`] with `accel = true`).
    pub rho0_ddot: Vec<Vec2>,
}

/// The segment curvatures and their first two time derivatives at one instant,
/// N-1 entries each, held as `S`: borrowed ([`CurvatureJets`], the input of
/// [`Shape::compute`]) or owned ([`CurvatureBuffers`], which the drives fill).
#[derive(Debug, Clone, Copy)]
pub struct Curvatures<S> {
    /// Curvatures `kappa_i`, 1/m.
    pub kappa: S,
    /// Their rates, 1/(m s).
    pub kappa_dot: S,
    /// Their second rates, 1/(m s^2).
    pub kappa_ddot: S,
}

/// The curvature jets borrowed.
pub type CurvatureJets<'a> = Curvatures<&'a [f64]>;

/// Buffers of the curvature jets.
pub type CurvatureBuffers = Curvatures<Vec<f64>>;

impl CurvatureBuffers {
    /// Zeroed buffers for `n_segments` segments.
    pub fn new(n_segments: usize) -> Self {
        CurvatureBuffers {
            kappa: vec![0.0; n_segments],
            kappa_dot: vec![0.0; n_segments],
            kappa_ddot: vec![0.0; n_segments],
        }
    }

    /// The jets the buffers hold.
    #[inline]
    pub fn jets(&self) -> CurvatureJets<'_> {
        CurvatureJets {
            kappa: &self.kappa,
            kappa_dot: &self.kappa_dot,
            kappa_ddot: &self.kappa_ddot,
        }
    }
}

#[inline]
fn perp(u: Vec2) -> Vec2 {
    [-u[1], u[0]]
}

impl Shape {
    /// Buffers for `n` links.
    pub fn new(n: usize) -> Self {
        Shape {
            n,
            s: vec![0.0; n],
            s_dot: vec![0.0; n],
            s_ddot: vec![0.0; n],
            theta: vec![0.0; n],
            theta_dot: vec![0.0; n],
            theta0_ddot: vec![0.0; n],
            tangent: vec![[0.0; 2]; n],
            half: vec![[0.0; 2]; n.saturating_sub(1)],
            rho: vec![[0.0; 2]; n],
            rho_dot: vec![[0.0; 2]; n],
            rho0_ddot: vec![[0.0; 2]; n],
        }
    }

    /// Number of links.
    pub fn n_links(&self) -> usize {
        self.n
    }

    /// Computes angles, relative positions, velocities and (if `accel`) the
    /// accelerations with `psi_ddot = 0` from the curvature jets (`kappa_ddot` is
    /// read only with `accel`).
    /// `l1 = 0` takes the simplified model's path (no link-length terms).
    pub fn compute(&mut self, l1: f64, l2: f64, psi: f64, psi_dot: f64, jets: &CurvatureJets, accel: bool) {
        match (l1 > 0.0, accel) {
            (true, true) => self.compute_impl::<true, true>(l1, l2, psi, psi_dot, jets),
            (true, false) => self.compute_impl::<true, false>(l1, l2, psi, psi_dot, jets),
            (false, true) => self.compute_impl::<false, true>(0.0, l2, psi, psi_dot, jets),
            (false, false) => self.compute_impl::<false, false>(0.0, l2, psi, psi_dot, jets),
        }
    }

    #[inline(always)]
    fn compute_impl<const COMPLETE: bool, const ACCEL: bool>(
        &mut self,
        l1: f64,
        l2: f64,
        psi: f64,
        psi_dot: f64,
        jets: &CurvatureJets,
    ) {
        let CurvatureJets {
            kappa,
            kappa_dot,
            kappa_ddot,
        } = *jets;
        let accel = ACCEL;
        let n = self.n;
        debug_assert_eq!(kappa.len(), n - 1);
        let inv_n = 1.0 / n as f64;
        // s_i = l2 sum_{j >= i} kappa_j (Eq. 1 summed from the tail), s_N = 0.
        let (mut sum_s, mut sum_sd, mut sum_sdd) = (0.0, 0.0, 0.0);
        self.s[n - 1] = 0.0;
        self.s_dot[n - 1] = 0.0;
        self.s_ddot[n - 1] = 0.0;
        for i in (0..n - 1).rev() {
            self.s[i] = self.s[i + 1] + l2 * kappa[i];
            self.s_dot[i] = self.s_dot[i + 1] + l2 * kappa_dot[i];
            sum_s += self.s[i];
            sum_sd += self.s_dot[i];
            if accel {
                self.s_ddot[i] = self.s_ddot[i + 1] + l2 * kappa_ddot[i];
                sum_sdd += self.s_ddot[i];
            }
        }
        let (ms, msd, msdd) = (sum_s * inv_n, sum_sd * inv_n, sum_sdd * inv_n);
        for i in 0..n {
            self.theta[i] = psi + self.s[i] - ms;
            self.theta_dot[i] = psi_dot + self.s_dot[i] - msd;
            if accel {
                self.theta0_ddot[i] = self.s_ddot[i] - msdd;
            }
        }
        // Link directions from the head's: theta_{i+1} = theta_i - 2 x_i with the
        // half angle x_i = l2 kappa_i / 2 of segment i, so u_{i+1} is u_i turned by
        // -2 x_i, and the chord direction u((theta_i + theta_{i+1}) / 2) is u_i turned
        // by -x_i (Eq. 3): one sin_cos per segment, shared with the sinc of the chord.
        let (sn, cs) = self.theta[0].sin_cos();
        self.tangent[0] = [cs, sn];
        for (i, (half, &k)) in self.half.iter_mut().zip(kappa).enumerate() {
            let (sx, cx) = (0.5 * l2 * k).sin_cos();
            *half = [cx, sx];
            let (c2, s2) = (1.0 - 2.0 * sx * sx, 2.0 * sx * cx);
            let u = self.tangent[i];
            self.tangent[i + 1] = [u[0] * c2 + u[1] * s2, u[1] * c2 - u[0] * s2];
        }
        // Chain recursion from the head: r_{i+1} = r_i - l1 u_i - c_i - l1 u_{i+1}
        // (Eq. 3 with the sinc chord), differentiated twice.
        let mut q = [0.0; 2];
        let mut qd = [0.0; 2];
        let mut qdd = [0.0; 2];
        let mut sq = [0.0; 2];
        let mut sqd = [0.0; 2];
        let mut sqdd = [0.0; 2];
        self.rho[0] = q;
        self.rho_dot[0] = qd;
        self.rho0_ddot[0] = qdd;
        for i in 0..n - 1 {
            let x = 0.5 * l2 * kappa[i];
            let xd = 0.5 * l2 * kappa_dot[i];
            let phid = 0.5 * (self.theta_dot[i] + self.theta_dot[i + 1]);
            let [cx, sx] = self.half[i];
            let u = self.tangent[i];
            let uc = [u[0] * cx + u[1] * sx, u[1] * cx - u[0] * sx];
            let uc_p = perp(uc);
            let (sc, sc1, sc2) = sinc_jet_sc(x, sx, cx);
            // chord c and its rate
            let mut dq = [-l2 * sc * uc[0], -l2 * sc * uc[1]];
            let a = l2 * sc1 * xd;
            let b = l2 * sc * phid;
            let mut dqd = [-(a * uc[0] + b * uc_p[0]), -(a * uc[1] + b * uc_p[1])];
            let mut dqdd = [0.0; 2];
            if accel {
                let xdd = 0.5 * l2 * kappa_ddot[i];
                let phidd = 0.5 * (self.theta0_ddot[i] + self.theta0_ddot[i + 1]);
                let cu = l2 * (sc2 * xd * xd + sc1 * xdd - sc * phid * phid);
                let cp = l2 * (2.0 * sc1 * xd * phid + sc * phidd);
                dqdd = [-(cu * uc[0] + cp * uc_p[0]), -(cu * uc[1] + cp * uc_p[1])];
            }
            if COMPLETE {
                let (u0, u1) = (self.tangent[i], self.tangent[i + 1]);
                let (w0, w1) = (self.theta_dot[i], self.theta_dot[i + 1]);
                for k in 0..2 {
                    dq[k] -= l1 * (u0[k] + u1[k]);
                    dqd[k] -= l1 * (w0 * perp(u0)[k] + w1 * perp(u1)[k]);
                }
                if accel {
                    let (a0, a1) = (self.theta0_ddot[i], self.theta0_ddot[i + 1]);
                    for k in 0..2 {
                        dqdd[k] -= l1 * (a0 * perp(u0)[k] - w0 * w0 * u0[k] + a1 * perp(u1)[k] - w1 * w1 * u1[k]);
                    }
                }
            }
            for k in 0..2 {
                q[k] += dq[k];
                qd[k] += dqd[k];
                qdd[k] += dqdd[k];
                sq[k] += q[k];
                sqd[k] += qd[k];
                sqdd[k] += qdd[k];
            }
            self.rho[i + 1] = q;
            self.rho_dot[i + 1] = qd;
            if accel {
                self.rho0_ddot[i + 1] = qdd;
            }
        }
        // Relative to the CoM (Eq. 2: equal masses, p = mean r_i).
        let mq = [sq[0] * inv_n, sq[1] * inv_n];
        let mqd = [sqd[0] * inv_n, sqd[1] * inv_n];
        let mqdd = [sqdd[0] * inv_n, sqdd[1] * inv_n];
        for i in 0..n {
            for k in 0..2 {
                self.rho[i][k] -= mq[k];
                self.rho_dot[i][k] -= mqd[k];
                if accel {
                    self.rho0_ddot[i][k] -= mqdd[k];
                }
            }
        }
    }
}

impl Shape {
    /// The columns of the chain's Jacobian in the curvatures at the shape of the
    /// last [`Shape::compute`] with these `l1`, `l2`, `kappa`: `drho[j * n + i] =
    /// d rho_i / d kappa_j` (m^2), link i's centre relative to the CoM, at fixed CoM
    /// and heading (docs/model.md section 8.1). The link angles' columns are
    /// constant, `d theta_i / d kappa_j = l2 ([j >= i] - (j + 1) / N)`. Each column
    /// is the velocity recursion of [`Shape::compute`] for a unit rate of one
    /// curvature: O(N) per column without trigonometry, O(N^2) in all.
    pub fn kappa_jacobian(&self, l1: f64, l2: f64, kappa: &[f64], drho: &mut [Vec2]) {
        let n = self.n;
        let n_seg = n - 1;
        debug_assert_eq!(kappa.len(), n_seg);
        debug_assert!(drho.len() >= n * n_seg);
        let inv_n = 1.0 / n as f64;
        // the link angles' rate of link k for a unit rate of kappa_j (psi_dot = 0)
        let wd = |k: usize, j: usize| {
            let a_j = (j + 1) as f64 * inv_n;
            if k <= j {
                l2 * (1.0 - a_j)
            } else {
                -l2 * a_j
            }
        };
        for j in 0..n_seg {
            drho[j * n] = [0.0; 2];
        }
        // segment by segment from the head, every column at once: what does not
        // depend on the column (chord direction, sinc) is computed once
        for i in 0..n_seg {
            let [cx, sx] = self.half[i];
            let u = self.tangent[i];
            let uc = [u[0] * cx + u[1] * sx, u[1] * cx - u[0] * sx];
            let uc_p = perp(uc);
            let (sc, sc1, _) = sinc_jet_sc(0.5 * l2 * kappa[i], sx, cx);
            let (p0, p1) = (perp(self.tangent[i]), perp(self.tangent[i + 1]));
            for j in 0..n_seg {
                let (w0, w1) = (wd(i, j), wd(i + 1, j));
                let a = if i == j { 0.5 * l2 * l2 * sc1 } else { 0.0 };
                let b = l2 * sc * 0.5 * (w0 + w1);
                let mut dqd = [-(a * uc[0] + b * uc_p[0]), -(a * uc[1] + b * uc_p[1])];
                if l1 > 0.0 {
                    for k in 0..2 {
                        dqd[k] -= l1 * (w0 * p0[k] + w1 * p1[k]);
                    }
                }
                let prev = drho[j * n + i];
                drho[j * n + i + 1] = [prev[0] + dqd[0], prev[1] + dqd[1]];
            }
        }
        // relative to the CoM
        for col in drho[..n * n_seg].chunks_exact_mut(n) {
            let mut m = [0.0; 2];
            for c in col.iter() {
                m[0] += c[0];
                m[1] += c[1];
            }
            let m = [m[0] * inv_n, m[1] * inv_n];
            for c in col.iter_mut() {
                c[0] -= m[0];
                c[1] -= m[1];
            }
        }
    }
}

/// Link angles and link centres of a snake whose CoM is at `p` with heading `psi`
/// (the mean link angle) and segment curvatures `kappa` (N-1 values, 1/m).
/// Returns `(theta, centres)`. A convenience for drawing and for tests; the
/// solvers use [`Shape`] directly.
pub fn link_frames(l1: f64, l2: f64, p: Vec2, psi: f64, kappa: &[f64]) -> (Vec<f64>, Vec<Vec2>) {
    let n = kappa.len() + 1;
    let mut shape = Shape::new(n);
    let zeros = vec![0.0; n - 1];
    let jets = CurvatureJets {
        kappa,
        kappa_dot: &zeros,
        kappa_ddot: &zeros,
    };
    shape.compute(l1, l2, psi, 0.0, &jets, false);
    let centres = shape.rho.iter().map(|r| [p[0] + r[0], p[1] + r[1]]).collect();
    (shape.theta, centres)
}

/// The two ends of a link of half-length `l1` at centre `r` and angle `theta`:
/// `(head end, tail end)`.
pub fn link_ends(l1: f64, r: Vec2, theta: f64) -> (Vec2, Vec2) {
    let (s, c) = theta.sin_cos();
    ([r[0] + l1 * c, r[1] + l1 * s], [r[0] - l1 * c, r[1] - l1 * s])
}

/// Paper Algorithm 1: curvature of a segment of length `l` from two markers at
/// each end. `a1 -> a2` and `b1 -> b2` point along the body (tail to head) at the
/// head end A and the tail end B of the segment. Returns `(theta_A - theta_B) / l`,
/// with the angle difference wrapped into (-pi, pi] (the paper's arctan of a slope
/// loses the quadrant; `atan2` does not).
pub fn segment_curvature(a1: Vec2, a2: Vec2, b1: Vec2, b2: Vec2, l: f64) -> f64 {
    let theta_a = (a2[1] - a1[1]).atan2(a2[0] - a1[0]);
    let theta_b = (b2[1] - b1[1]).atan2(b2[0] - b1[0]);
    wrap_pi(theta_a - theta_b) / l
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    use std::f64::consts::PI;
    let mut x = (a + PI).rem_euclid(2.0 * PI) - PI;
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

/// Paper Algorithm 2: the points of a constant-curvature arc of curvature `kappa`
/// (1/m) from end `a` to end `b`, `samples >= 2` points including both ends,
/// written into `out` (cleared first).
///
/// The paper's construction goes through the radius `1/kappa` and the centre of
/// curvature, and needs a separate branch for a straight segment; here the arc is
/// parametrised by the turning angle with the sinc chord, so it is one formula for
/// every kappa, straight segments included, and it returns the same points as the
/// paper's (steps 1-18) where those are defined. Positive kappa turns the tangent
/// counter-clockwise going from the tail end b to the head end a.
pub fn arc_points(a: Vec2, b: Vec2, kappa: f64, samples: usize, out: &mut Vec<Vec2>) {
    out.clear();
    let samples = samples.max(2);
    let d = [a[0] - b[0], a[1] - b[1]];
    let chord = (d[0] * d[0] + d[1] * d[1]).sqrt();
    // Arc length L from the chord: chord = L sinc(kappa L / 2). Solve by Newton
    // from L = chord (exact for kappa = 0); for a segment from the simulator, the
    // caller knows L, but markers give only the chord.
    let mut len = chord;
    for _ in 0..50 {
        let (s, s1, _) = sinc_jet(0.5 * kappa * len);
        let f = len * s - chord;
        let df = s + 0.5 * kappa * len * s1;
        if df.abs() < 1e-12 {
            break;
        }
        let step = f / df;
        len -= step;
        if step.abs() <= 1e-15 * chord.max(1e-300) {
            break;
        }
    }
    let turn = kappa * len; // total turning angle from b to a
    let alpha = d[1].atan2(d[0]); // chord direction b -> a
    let start = alpha - 0.5 * turn; // tangent direction at b
    for j in 0..samples {
        let f = j as f64 / (samples - 1) as f64;
        let sl = f * len;
        // point at arc length sl from b: sl sinc(kappa sl / 2) u(start + kappa sl / 2)
        let (s, _, _) = sinc_jet(0.5 * kappa * sl);
        let ang = start + 0.5 * kappa * sl;
        out.push([b[0] + sl * s * ang.cos(), b[1] + sl * s * ang.sin()]);
    }
}

/// The body's centre line as a polyline from head to tail, for drawing: each
/// rigid link as a straight piece and each soft segment as its arc (Algorithm 2),
/// `samples >= 2` points per arc: always `1 + N (l1 > 0) + (N - 1)(samples - 1)`
/// points, so two outlines compare point for point. `theta` and `centres` are
/// the N link angles and centres, `kappa` the N-1 curvatures. Writes into `out`
/// (cleared first). `samples` is at most [`MAX_OUTLINE_SAMPLES`]
/// ([`check_outline_samples`] says so by name).
pub fn body_outline(l1: f64, theta: &[f64], centres: &[Vec2], kappa: &[f64], samples: usize, out: &mut Vec<Vec2>) {
    let samples = samples.min(MAX_OUTLINE_SAMPLES);
    out.clear();
    let n = theta.len();
    let mut arc = Vec::with_capacity(samples.max(2));
    for i in 0..n {
        let (head, tail) = link_ends(l1, centres[i], theta[i]);
        // after the first link, the previous arc ended at this head: always
        // 1 + N (l1 > 0) + (N - 1)(samples - 1) points, so outlines compare point for point
        if i == 0 {
            out.push(head);
        }
        if l1 > 0.0 {
            out.push(tail);
        }
        if i + 1 < n {
            let (next_head, _) = link_ends(l1, centres[i + 1], theta[i + 1]);
            // arc_points runs from its end `b` to `a`; here from the tail of link i
            // to the head of link i+1, so b = tail of link i.
            arc_points(next_head, tail, kappa[i], samples, &mut arc);
            out.extend(arc.iter().skip(1));
        }
    }
}

/// Most points per soft segment of a body outline (a drawing needs a few dozen).
pub const MAX_OUTLINE_SAMPLES: usize = 10_000;

/// Checks the `samples` of [`body_outline`]; the error names it.
pub fn check_outline_samples(samples: usize) -> crate::error::Result<()> {
    if (2..=MAX_OUTLINE_SAMPLES).contains(&samples) {
        Ok(())
    } else {
        Err(crate::error::SnakeError::invalid(
            "samples",
            samples,
            format!("an integer in [2, {MAX_OUTLINE_SAMPLES}]"),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_outline_passes_through_every_link_and_has_the_body_length() {
        for &l1 in &[0.0, 0.008] {
            let l2 = 0.04;
            let kappa = [10.0, -5.0, 0.0, 20.0];
            let (th, c) = link_frames(l1, l2, [0.3, 0.1], 0.7, &kappa);
            let mut pts = Vec::new();
            body_outline(l1, &th, &c, &kappa, 200, &mut pts);
            assert_eq!(pts.len(), 1 + if l1 > 0.0 { 5 } else { 0 } + 4 * 199);
            let len: f64 = pts
                .windows(2)
                .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
                .sum();
            let body = 2.0 * l1 * 5.0 + l2 * 4.0;
            assert!((len - body).abs() < 1e-5 * body, "{len} vs {body}");
            for (i, ci) in c.iter().enumerate() {
                let d = pts
                    .iter()
                    .map(|p| (p[0] - ci[0]).hypot(p[1] - ci[1]))
                    .fold(f64::INFINITY, f64::min);
                assert!(d <= l1 + 1e-12, "link {i} centre off the outline by {d}");
            }
        }
    }

    #[test]
    fn sinc_jet_matches_closed_form_and_is_continuous() {
        for &x in &[1e-9, 1e-4, 0.1, 0.2499, 0.2501, 0.5, 1.0, 3.0, -0.7] {
            let (s, d1, d2) = sinc_jet(x);
            let (sn, cs) = f64::sin_cos(x);
            let s_ref = sn / x;
            let d1_ref = (x * cs - sn) / (x * x);
            let d2_ref = ((2.0 - x * x) * sn - 2.0 * x * cs) / (x * x * x);
            assert!((s - s_ref).abs() < 1e-15, "{x}");
            if x.abs() > 1e-2 {
                assert!((d1 - d1_ref).abs() < 1e-13, "{x}: {d1} {d1_ref}");
                assert!((d2 - d2_ref).abs() < 1e-12, "{x}: {d2} {d2_ref}");
            }
        }
        let (s0, d10, d20) = sinc_jet(0.0);
        assert_eq!((s0, d10), (1.0, 0.0));
        assert!((d20 + 1.0 / 3.0).abs() < 1e-16);
        // across the series switch
        let (a, b, c) = sinc_jet(SINC_SERIES_BELOW - 1e-12);
        let (a2, b2, c2) = sinc_jet(SINC_SERIES_BELOW + 1e-12);
        assert!((a - a2).abs() < 1e-12 && (b - b2).abs() < 1e-12 && (c - c2).abs() < 1e-11);
    }

    /// Derivatives of the shape against central finite differences of the
    /// positions along a smooth path in (psi, kappa).
    #[test]
    fn shape_derivatives_match_finite_differences() {
        for &l1 in &[0.0, 0.007] {
            let n = 5;
            let l2 = 0.03;
            let path = |t: f64| -> (f64, Vec<f64>) {
                let psi = 0.3 + 0.7 * t + 0.2 * t * t;
                let k = (0..n - 1)
                    .map(|i| 15.0 * (2.0 * t - i as f64).sin() + if i == 1 { 0.0 } else { 1.0 })
                    .collect();
                (psi, k)
            };
            let t0 = 0.4;
            let h = 1e-4;
            let mut sh = Shape::new(n);
            let eval = |sh: &mut Shape, t: f64| {
                let (psi, k) = path(t);
                let z = vec![0.0; n - 1];
                let jets = CurvatureJets {
                    kappa: &k,
                    kappa_dot: &z,
                    kappa_ddot: &z,
                };
                sh.compute(l1, l2, psi, 0.0, &jets, false);
                (sh.rho.clone(), sh.theta.clone())
            };
            let (rp, _) = eval(&mut sh, t0 + h);
            let (rm, _) = eval(&mut sh, t0 - h);
            let (r0, _) = eval(&mut sh, t0);
            // analytic
            let (psi, k) = path(t0);
            let psid = 0.7 + 0.4 * t0;
            let kd: Vec<f64> = (0..n - 1).map(|i| 30.0 * (2.0 * t0 - i as f64).cos()).collect();
            let kdd: Vec<f64> = (0..n - 1).map(|i| -60.0 * (2.0 * t0 - i as f64).sin()).collect();
            let jets = CurvatureJets {
                kappa: &k,
                kappa_dot: &kd,
                kappa_ddot: &kdd,
            };
            sh.compute(l1, l2, psi, psid, &jets, true);
            let psidd = 0.4;
            for i in 0..n {
                for c in 0..2 {
                    let v_fd = (rp[i][c] - rm[i][c]) / (2.0 * h);
                    let a_fd = (rp[i][c] - 2.0 * r0[i][c] + rm[i][c]) / (h * h);
                    // rho_ddot = rho0_ddot + psi_ddot k x rho
                    let kxr = perp(sh.rho[i])[c];
                    let a = sh.rho0_ddot[i][c] + psidd * kxr;
                    assert!((sh.rho_dot[i][c] - v_fd).abs() < 1e-8, "v {l1} {i} {c}");
                    assert!((a - a_fd).abs() < 1e-4, "a {l1} {i} {c}: {a} {a_fd}");
                }
            }
        }
    }

    #[test]
    fn chain_geometry_closes_and_is_continuous_at_zero_curvature() {
        let l1 = 0.01;
        let l2 = 0.04;
        let (th, c) = link_frames(l1, l2, [0.0, 0.0], 0.0, &[0.0, 0.0, 0.0]);
        // straight snake along x, head first, spacing 2 l1 + l2
        for i in 0..3 {
            assert!((c[i][0] - c[i + 1][0] - (2.0 * l1 + l2)).abs() < 1e-15);
            assert!(c[i][1].abs() < 1e-15 && th[i].abs() < 1e-15);
        }
        let (_, c1) = link_frames(l1, l2, [0.0, 0.0], 0.0, &[1e-9, 0.0, 0.0]);
        let (_, c2) = link_frames(l1, l2, [0.0, 0.0], 0.0, &[-1e-9, 0.0, 0.0]);
        for i in 0..4 {
            for k in 0..2 {
                assert!((c1[i][k] - c2[i][k]).abs() < 1e-10);
            }
        }
    }

    #[test]
    fn algorithm1_and_2_recover_a_simulated_segment() {
        let l1 = 0.01;
        let l2 = 0.04;
        for &k0 in &[12.0, -7.0, 0.0, 1e-12] {
            let kappa = [k0, 3.0];
            let (th, c) = link_frames(l1, l2, [0.1, -0.2], 0.4, &kappa);
            // markers at both ends of link 1 and link 2 (tail -> head order)
            let (h1, t1) = link_ends(l1, c[0], th[0]);
            let (h2, t2) = link_ends(l1, c[1], th[1]);
            let k = segment_curvature(t1, h1, t2, h2, l2);
            assert!((k - k0).abs() < 1e-9, "{k} vs {k0}");
            // arc from the tail end of link 1 (a) to the head end of link 2 (b)
            let mut pts = Vec::new();
            arc_points(t1, h2, k, 9, &mut pts);
            assert!((pts[0][0] - h2[0]).abs() < 1e-12 && (pts[8][1] - t1[1]).abs() < 1e-12);
            // arc length of the polyline approaches l2, every point at distance 1/|k|
            // from a common centre when curved
            let mut len = 0.0;
            arc_points(t1, h2, k, 400, &mut pts);
            for w in pts.windows(2) {
                len += ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
            }
            assert!((len - l2).abs() < 1e-6, "{len}");
        }
    }
}
