//! Tests of the exact Coulomb solver: analytic cases, a brute-force reference,
//! random, adversarial and snake-shaped problems, determinism and no allocation.

use super::*;
use proptest::prelude::*;
use proptest::test_runner::FileFailurePersistence;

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
    // a failing case's seed is saved beside this file (contact/tests.proptest-regressions)
    #![proptest_config(ProptestConfig {
        cases: 300,
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("proptest-regressions"))),
        ..ProptestConfig::default()
    })]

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
