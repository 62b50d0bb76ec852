//! Actuation: the valve -> chamber pressure -> curvature dynamics (paper Eq. 22,
//! Fig. 5; docs/model.md section 4). The gaits that drive the valves are in
//! [`crate::model::gaits`].
//!
//! Valve layout: chamber `2 j` is the left chamber of segment `j` (0-based, from
//! the head), chamber `2 j + 1` its right chamber. A pressurised chamber lengthens
//! its side of the segment, so the right chamber bends the segment to the left
//! (kappa > 0: the head-side link turns counter-clockwise) and the left chamber
//! bends it to the right. Both open cancel; both closed vent the segment.

use crate::model::geometry::CurvatureBuffers;
use crate::model::params::Model;

/// Number of actuator state variables per segment: left and right chamber
/// pressure (psi) and the curvature (1/m).
pub const ACT_STATE_PER_SEGMENT: usize = 3;

/// Time derivative of the actuator states and the curvature jets.
///
/// `act` holds `[p_left, p_right, kappa]` per segment; `valves` the 2(N-1) valve
/// states (0 or 1, fractional values mean a partly open valve); `pressure` the
/// supply pressure (psi). Writes `d act / dt` and the curvature jets into `jets`.
pub fn actuator_rates(
    model: &Model,
    act: &[f64],
    valves: &[f64],
    pressure: f64,
    dact: &mut [f64],
    jets: &mut CurvatureBuffers,
) {
    let (k, kd, kdd) = (&mut jets.kappa[..], &mut jets.kappa_dot[..], &mut jets.kappa_ddot[..]);
    let a = &model.spec().actuator;
    let inv_psat = 1.0 / a.p_sat;
    for j in 0..model.n_segments() {
        let (pl, pr, kap) = (act[3 * j], act[3 * j + 1], act[3 * j + 2]);
        let inv_t1 = 1.0 / model.seg_tau1[j];
        let inv_t2 = 1.0 / model.seg_tau2[j];
        let dpl = (pressure * valves[2 * j] - pl) * inv_t1;
        let dpr = (pressure * valves[2 * j + 1] - pr) * inv_t1;
        let asym = model.seg_asym[j];
        let dp = (1.0 + asym) * pr - (1.0 - asym) * pl;
        let ddp = (1.0 + asym) * dpr - (1.0 - asym) * dpl;
        let th = crate::model::friction::tanh_fast(dp * inv_psat);
        let gain = model.seg_gain[j];
        let kss = gain * a.kappa_max * th + model.seg_offset[j];
        let dkss = gain * a.kappa_max * inv_psat * (1.0 - th * th);
        let kdot = (kss - kap) * inv_t2;
        dact[3 * j] = dpl;
        dact[3 * j + 1] = dpr;
        dact[3 * j + 2] = kdot;
        k[j] = kap;
        kd[j] = kdot;
        kdd[j] = (dkss * ddp - kdot) * inv_t2;
    }
}

/// The chamber pressures' rates of a compliant model and each segment's pressure
/// moment (docs/model.md section 8.2), N m:
/// `a_j(dp_j) = EI_j g_j kappa_max tanh(dp_j / p_sat)`, the moment that holds the
/// unloaded segment at today's steady curvature `kappa_ss` against its elastic
/// moment `EI_j (kappa_j - b_j)`.
///
/// `act` holds `[p_left, p_right, kappa]` per segment (the kinematic layout); the
/// curvature entries of `dact` are left to the caller (they are the curvature
/// rates, which are states of a compliant model).
pub fn compliant_pressure_rates(
    model: &Model,
    act: &[f64],
    valves: &[f64],
    pressure: f64,
    dact: &mut [f64],
    moment: &mut [f64],
) {
    for j in 0..model.n_segments() {
        let (pl, pr) = (act[3 * j], act[3 * j + 1]);
        let inv_t1 = 1.0 / model.seg_tau1[j];
        dact[3 * j] = (pressure * valves[2 * j] - pl) * inv_t1;
        dact[3 * j + 1] = (pressure * valves[2 * j + 1] - pr) * inv_t1;
    }
    compliant_moments(model, act, moment);
}

/// The pressure moments `a_j(dp_j)` of [`compliant_pressure_rates`] alone, N m.
pub fn compliant_moments(model: &Model, act: &[f64], moment: &mut [f64]) {
    let a = &model.spec().actuator;
    for j in 0..model.n_segments() {
        let (pl, pr) = (act[3 * j], act[3 * j + 1]);
        let asym = model.seg_asym[j];
        let dp = (1.0 + asym) * pr - (1.0 - asym) * pl;
        moment[j] = model.seg_stiffness[j] * model.seg_gain[j] * a.kappa_sat(dp);
    }
}

/// The curvatures and their rates of [`actuator_rates`] alone (no state rates, no
/// curvature accelerations): what the implicit step and the observations need.
pub fn actuator_curvatures(model: &Model, act: &[f64], k: &mut [f64], kd: &mut [f64]) {
    let a = &model.spec().actuator;
    for j in 0..model.n_segments() {
        let (pl, pr, kap) = (act[3 * j], act[3 * j + 1], act[3 * j + 2]);
        let asym = model.seg_asym[j];
        let dp = (1.0 + asym) * pr - (1.0 - asym) * pl;
        let kss = model.seg_gain[j] * a.kappa_sat(dp) + model.seg_offset[j];
        k[j] = kap;
        kd[j] = (kss - kap) / model.seg_tau2[j];
    }
}

/// Advances the actuator states by `h` (s) with valves held: the chamber
/// pressures exactly (they are linear), the curvature with an exponential
/// integrator that is stable for every `h`. Used by the implicit solver.
pub fn actuator_step_exponential(model: &Model, act: &mut [f64], valves: &[f64], pressure: f64, h: f64) {
    let mut decay = ActuatorDecay::default();
    decay.step(model, act, valves, pressure, h);
}

/// The per-segment decay factors `exp(-h / tau1)`, `exp(-h / tau2)` of the
/// exponential actuator step for the last step size `h`, kept while `h` repeats
/// (the steps of a smooth stretch are equal): [`ActuatorDecay::step`] is
/// [`actuator_step_exponential`] without its `2 (N-1)` exponentials per step.
#[derive(Debug, Clone, Default)]
pub struct ActuatorDecay {
    h: f64,
    e1: Vec<f64>,
    e2: Vec<f64>,
}

impl ActuatorDecay {
    /// Forgets the factors (the model's time constants changed).
    pub fn invalidate(&mut self) {
        self.e1.clear();
    }

    /// The factors for the step `h` (recomputed when `h` or the model's size changed).
    #[inline]
    fn refresh(&mut self, model: &Model, h: f64) {
        let n_seg = model.n_segments();
        if self.e1.len() != n_seg || self.h != h {
            self.h = h;
            self.e1.clear();
            self.e2.clear();
            for j in 0..n_seg {
                self.e1.push((-h / model.seg_tau1[j]).exp());
                self.e2.push((-h / model.seg_tau2[j]).exp());
            }
        }
    }

    /// [`actuator_step_exponential`] with the factors of `h` cached.
    pub fn step(&mut self, model: &Model, act: &mut [f64], valves: &[f64], pressure: f64, h: f64) {
        let n_seg = model.n_segments();
        self.refresh(model, h);
        let a = &model.spec().actuator;
        for j in 0..n_seg {
            let e1 = self.e1[j];
            let pl_inf = pressure * valves[2 * j];
            let pr_inf = pressure * valves[2 * j + 1];
            let pl = pl_inf + (act[3 * j] - pl_inf) * e1;
            let pr = pr_inf + (act[3 * j + 1] - pr_inf) * e1;
            let asym = model.seg_asym[j];
            // kappa_ss at the mean pressure difference over the step (exact for the
            // linear pressure part, second order for the saturation).
            let pl_mid = 0.5 * (act[3 * j] + pl);
            let pr_mid = 0.5 * (act[3 * j + 1] + pr);
            let dp = (1.0 + asym) * pr_mid - (1.0 - asym) * pl_mid;
            let kss = model.seg_gain[j] * a.kappa_sat(dp) + model.seg_offset[j];
            act[3 * j] = pl;
            act[3 * j + 1] = pr;
            act[3 * j + 2] = kss + (act[3 * j + 2] - kss) * self.e2[j];
        }
    }
}

impl ActuatorDecay {
    /// The chamber pressures of `act` (the kinematic layout) advanced exactly by
    /// `h` with valves held, the curvatures left as they are: the part of the
    /// exponential step that a compliant model's implicit step takes (its
    /// curvatures are degrees of freedom of the body's step).
    pub fn step_pressures(&mut self, model: &Model, act: &mut [f64], valves: &[f64], pressure: f64, h: f64) {
        let n_seg = model.n_segments();
        self.refresh(model, h);
        for j in 0..n_seg {
            let e1 = self.e1[j];
            for (slot, valve) in [(3 * j, 2 * j), (3 * j + 1, 2 * j + 1)] {
                let p_inf = pressure * valves[valve];
                act[slot] = p_inf + (act[slot] - p_inf) * e1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::params::SnakeModel;

    #[test]
    fn step_response_has_the_papers_steady_amplitude() {
        // one chamber open at 3.75 psi: kappa -> about 21 1/m (Table 2, alpha)
        let m = Model::new(SnakeModel::paper_simulation()).unwrap();
        let mut act = vec![0.0; 12];
        let mut valves = vec![0.0; 8];
        valves[1] = 1.0; // right chamber of segment 0
        for _ in 0..5000 {
            actuator_step_exponential(&m, &mut act, &valves, 3.75, 1e-3);
        }
        assert!((act[2] - 21.0).abs() < 0.1, "{}", act[2]);
        assert!(act[5].abs() < 1e-12);
    }

    #[test]
    fn rates_match_exponential_step_for_small_h() {
        let m = Model::new(SnakeModel::paper_simulation()).unwrap();
        let act0 = vec![1.0, 0.5, 3.0, 0.0, 2.0, -4.0, 0.3, 0.3, 0.0, 2.0, 0.0, 10.0];
        let valves = vec![1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0];
        let (mut d, mut jets) = (vec![0.0; 12], CurvatureBuffers::new(4));
        actuator_rates(&m, &act0, &valves, 4.0, &mut d, &mut jets);
        let (kd, kdd) = (&jets.kappa_dot, &jets.kappa_ddot);
        let h = 1e-6;
        let mut act = act0.clone();
        actuator_step_exponential(&m, &mut act, &valves, 4.0, h);
        for i in 0..12 {
            assert!(((act[i] - act0[i]) / h - d[i]).abs() < 1e-3 * (1.0 + d[i].abs()), "{i}");
        }
        // kappa_ddot is the derivative of kappa_dot
        let mut d2 = vec![0.0; 12];
        let mut jets2 = CurvatureBuffers::new(4);
        actuator_rates(&m, &act, &valves, 4.0, &mut d2, &mut jets2);
        let kd2 = &jets2.kappa_dot;
        for j in 0..4 {
            assert!(
                ((kd2[j] - kd[j]) / h - kdd[j]).abs() < 1e-3 * (1.0 + kdd[j].abs()),
                "{j}"
            );
        }
    }
}
