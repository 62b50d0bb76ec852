//! Actuation: the prescribed-curvature serpentine gait (paper Eq. 21), the
//! open-loop square-wave valve gait (the gait of the paper's Fig. 17 sweep), and
//! the valve -> chamber pressure -> curvature dynamics (paper Eq. 22, Fig. 5;
//! docs/model.md section 4).
//!
//! Valve layout: chamber `2 j` is the left chamber of segment `j` (0-based, from
//! the head), chamber `2 j + 1` its right chamber. A pressurised chamber lengthens
//! its side of the segment, so the right chamber bends the segment to the left
//! (kappa > 0: the head-side link turns counter-clockwise) and the left chamber
//! bends it to the right. Both open cancel; both closed vent the segment.

use crate::error::{check_finite, check_per_segment, check_positive, check_range, Result, SnakeError};
use crate::model::params::Model;

/// The serpentine gait of Eq. 21 with per-segment freedoms:
/// `kappa_j(t) = bias_j + amplitude * scale_j * sin(omega t - j delta + phase_j)`,
/// j = 0 .. N-2 from the head. With the default `delta = 2 pi / N` the wave runs
/// from head to tail and the snake moves head first.
#[derive(Debug, Clone, PartialEq)]
pub struct Serpentine {
    /// Curvature amplitude alpha, 1/m.
    pub amplitude: f64,
    /// Angular frequency omega, rad/s.
    pub omega: f64,
    /// Phase step between neighbouring segments, rad (None: 2 pi / N).
    pub delta: Option<f64>,
    /// Curvature bias of each segment, 1/m (empty: 0).
    pub bias: Vec<f64>,
    /// Amplitude multiplier of each segment (empty: 1).
    pub amplitude_scale: Vec<f64>,
    /// Extra phase of each segment, rad (empty: 0).
    pub phase: Vec<f64>,
}

impl Serpentine {
    /// A uniform gait with the default phase step.
    pub fn new(amplitude: f64, omega: f64) -> Self {
        Serpentine {
            amplitude,
            omega,
            delta: None,
            bias: Vec::new(),
            amplitude_scale: Vec::new(),
            phase: Vec::new(),
        }
    }

    /// The paper's demonstration gait (Figs. 6-7): alpha = 21 1/m at 3.75 psi,
    /// omega = 2 pi / 3 rad/s.
    pub fn paper() -> Self {
        Serpentine::new(21.0, 2.0 * std::f64::consts::PI / 3.0)
    }

    /// Checks the gait against a model: list lengths N-1, finite values, and
    /// `|bias_j| + |amplitude scale_j|` within the segment's physical limit.
    pub fn validate(&self, model: &Model) -> Result<()> {
        let n_seg = model.n_segments();
        check_finite("amplitude", self.amplitude)?;
        check_finite("omega", self.omega)?;
        if let Some(d) = self.delta {
            check_finite("delta", d)?;
        }
        for (name, list) in [
            ("bias", &self.bias),
            ("amplitude_scale", &self.amplitude_scale),
            ("phase", &self.phase),
        ] {
            check_per_segment(name, list, n_seg)?;
        }
        let lim = model.spec().kappa_limit();
        for j in 0..n_seg {
            let peak = self.bias_of(j).abs() + (self.amplitude * self.scale_of(j)).abs();
            if peak > lim {
                return Err(SnakeError::invalid(
                    if self.bias.is_empty() { "amplitude" } else { "bias" },
                    peak,
                    format!("a peak curvature |bias| + |amplitude| <= 2 pi / l2 = {lim:.6} 1/m"),
                ));
            }
        }
        Ok(())
    }

    #[inline]
    fn bias_of(&self, j: usize) -> f64 {
        self.bias.get(j).copied().unwrap_or(0.0)
    }
    #[inline]
    fn scale_of(&self, j: usize) -> f64 {
        self.amplitude_scale.get(j).copied().unwrap_or(1.0)
    }

    /// Writes kappa, its rate and its acceleration at time `t` (s).
    pub fn eval(&self, n_links: usize, t: f64, k: &mut [f64], kd: &mut [f64], kdd: &mut [f64]) {
        let delta = self.delta.unwrap_or(2.0 * std::f64::consts::PI / n_links as f64);
        let w = self.omega;
        for j in 0..n_links - 1 {
            let a = self.amplitude * self.scale_of(j);
            let ph = w * t - j as f64 * delta + self.phase.get(j).copied().unwrap_or(0.0);
            let (s, c) = ph.sin_cos();
            k[j] = self.bias_of(j) + a * s;
            kd[j] = a * w * c;
            kdd[j] = -a * w * w * s;
        }
    }
}

/// The open-loop square-wave valve gait: segment j's right chamber is open while
/// `sin(2 pi f t - j delta + phase_j) > 0`, its left chamber while it is `< 0`,
/// at supply pressure `pressure` (psi). The pressure dynamics smooth the square
/// wave into the near-sinusoidal curvatures of the paper's Fig. 11.
#[derive(Debug, Clone, PartialEq)]
pub struct SquareWaveValves {
    /// Switching frequency, Hz.
    pub frequency: f64,
    /// Regulated supply pressure, psi.
    pub pressure: f64,
    /// Phase step between neighbouring segments, rad (None: 2 pi / N).
    pub delta: Option<f64>,
    /// Extra phase of each segment, rad (empty: 0).
    pub phase: Vec<f64>,
}

impl SquareWaveValves {
    /// A uniform valve gait with the default phase step.
    pub fn new(frequency: f64, pressure: f64) -> Self {
        SquareWaveValves {
            frequency,
            pressure,
            delta: None,
            phase: Vec::new(),
        }
    }

    /// Checks the gait against a model.
    pub fn validate(&self, model: &Model) -> Result<()> {
        check_positive("frequency", self.frequency)?;
        check_range("frequency", self.frequency, 0.0, 1e3)?;
        check_range("pressure", self.pressure, 0.0, model.spec().actuator.p_max)?;
        if let Some(d) = self.delta {
            check_finite("delta", d)?;
        }
        let n_seg = model.n_segments();
        check_per_segment("phase", &self.phase, n_seg)?;
        Ok(())
    }

    fn offset_cycles(&self, n_links: usize, j: usize) -> f64 {
        let delta = self.delta.unwrap_or(2.0 * std::f64::consts::PI / n_links as f64);
        (-(j as f64) * delta + self.phase.get(j).copied().unwrap_or(0.0)) / (2.0 * std::f64::consts::PI)
    }

    /// Valve states (0 closed, 1 open) of all 2(N-1) chambers at time `t`.
    pub fn valves_at(&self, n_links: usize, t: f64, valves: &mut [f64]) {
        for j in 0..n_links - 1 {
            let frac = (self.frequency * t + self.offset_cycles(n_links, j)).rem_euclid(1.0);
            let right = frac > 0.0 && frac < 0.5;
            let left = frac > 0.5;
            valves[2 * j] = if left { 1.0 } else { 0.0 };
            valves[2 * j + 1] = if right { 1.0 } else { 0.0 };
        }
    }

    /// The first valve switching time strictly after `t` (s).
    pub fn next_switch(&self, n_links: usize, t: f64) -> f64 {
        let mut best = f64::INFINITY;
        for j in 0..n_links - 1 {
            // switches where f t + offset is a multiple of 1/2
            let x = 2.0 * (self.frequency * t + self.offset_cycles(n_links, j));
            let mut k = x.floor() + 1.0;
            let mut ts = (k / 2.0 - self.offset_cycles(n_links, j)) / self.frequency;
            if ts <= t {
                k += 1.0;
                ts = (k / 2.0 - self.offset_cycles(n_links, j)) / self.frequency;
            }
            best = best.min(ts);
        }
        best
    }
}

/// A known valve schedule, replayed open loop (the input of a system
/// identification experiment): row k holds the 2(N-1) valve states `valves[k]`
/// (0 closed, 1 open, chamber layout as above) at supply pressure `pressure[k]`
/// (psi) from `times[k]` until `times[k+1]` (the last row until the end). Before
/// `times[0]` every valve is closed.
#[derive(Debug, Clone, PartialEq)]
pub struct ValveSchedule {
    /// Switching times, s, strictly increasing, `times[0] >= 0` (K values).
    pub times: Vec<f64>,
    /// Valve states, row-major K x 2(N-1), each in [0, 1].
    pub valves: Vec<f64>,
    /// Supply pressure of each row, psi (K values).
    pub pressure: Vec<f64>,
}

impl ValveSchedule {
    /// Checks the schedule against a model; the error names the entry.
    pub fn validate(&self, model: &Model) -> Result<()> {
        let k = self.times.len();
        let n_valves = 2 * model.n_segments();
        if k == 0 {
            return Err(SnakeError::invalid("times", "an empty list", "at least one row"));
        }
        if self.valves.len() != k * n_valves {
            return Err(SnakeError::invalid(
                "valves",
                format!("{} values", self.valves.len()),
                format!("len(times) x 2 (n_links - 1) = {k} x {n_valves} values"),
            ));
        }
        if self.pressure.len() != k {
            return Err(SnakeError::invalid(
                "pressure",
                format!("{} values", self.pressure.len()),
                format!("one per row: {k} values"),
            ));
        }
        for (i, &t) in self.times.iter().enumerate() {
            check_range(&format!("times[{i}]"), t, 0.0, 1e6)?;
            if i > 0 && t <= self.times[i - 1] {
                return Err(SnakeError::invalid(
                    format!("times[{i}]"),
                    t,
                    format!("strictly increasing times: > times[{}] = {}", i - 1, self.times[i - 1]),
                ));
            }
        }
        for (i, &p) in self.pressure.iter().enumerate() {
            check_range(&format!("pressure[{i}]"), p, 0.0, model.spec().actuator.p_max)?;
        }
        for (i, &v) in self.valves.iter().enumerate() {
            check_range(&format!("valves[{}][{}]", i / n_valves, i % n_valves), v, 0.0, 1.0)?;
        }
        Ok(())
    }

    /// The row in force at time `t` (None before `times[0]`).
    pub fn row_at(&self, t: f64) -> Option<usize> {
        self.times.partition_point(|&s| s <= t).checked_sub(1)
    }

    /// Writes the valve states at time `t` and returns the supply pressure, psi.
    pub fn valves_at(&self, t: f64, valves: &mut [f64]) -> f64 {
        match self.row_at(t) {
            Some(k) => {
                let n = valves.len();
                valves.copy_from_slice(&self.valves[k * n..(k + 1) * n]);
                self.pressure[k]
            }
            None => {
                valves.iter_mut().for_each(|v| *v = 0.0);
                0.0
            }
        }
    }

    /// The first switching time strictly after `t` (infinity after the last row).
    pub fn next_switch(&self, t: f64) -> f64 {
        let k = self.times.partition_point(|&s| s <= t);
        self.times.get(k).copied().unwrap_or(f64::INFINITY)
    }
}

/// Number of actuator state variables per segment: left and right chamber
/// pressure (psi) and the curvature (1/m).
pub const ACT_STATE_PER_SEGMENT: usize = 3;

/// Time derivative of the actuator states and the curvature jets.
///
/// `act` holds `[p_left, p_right, kappa]` per segment; `valves` the 2(N-1) valve
/// states (0 or 1, fractional values mean a partly open valve); `pressure` the
/// supply pressure (psi). Writes `d act / dt` and kappa, kappa_dot, kappa_ddot.
#[allow(clippy::too_many_arguments)]
pub fn actuator_rates(
    model: &Model,
    act: &[f64],
    valves: &[f64],
    pressure: f64,
    dact: &mut [f64],
    k: &mut [f64],
    kd: &mut [f64],
    kdd: &mut [f64],
) {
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

    /// [`actuator_step_exponential`] with the factors of `h` cached.
    pub fn step(&mut self, model: &Model, act: &mut [f64], valves: &[f64], pressure: f64, h: f64) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::params::SnakeModel;

    #[test]
    fn square_wave_switch_times_are_where_valves_change() {
        let m = Model::new(SnakeModel::paper_simulation()).unwrap();
        let g = SquareWaveValves::new(0.7, 3.75);
        let mut t = 0.013;
        let mut a = vec![0.0; 8];
        let mut b = vec![0.0; 8];
        for _ in 0..30 {
            let ts = g.next_switch(5, t);
            assert!(ts > t);
            g.valves_at(5, 0.5 * (t + ts), &mut a);
            g.valves_at(5, t + 0.999 * (ts - t), &mut b);
            assert_eq!(a, b, "no switch inside ({t}, {ts})");
            g.valves_at(5, ts + 1e-9, &mut b);
            assert_ne!(a, b, "a switch at {ts}");
            t = ts;
        }
        g.validate(&m).unwrap();
    }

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
    fn valve_schedule_rows_hold_until_the_next_time() {
        let m = Model::new(SnakeModel::paper_simulation()).unwrap();
        let mut rows = vec![0.0; 16];
        rows[1] = 1.0;
        rows[8] = 1.0;
        let s = ValveSchedule {
            times: vec![0.5, 1.0],
            valves: rows,
            pressure: vec![3.0, 4.0],
        };
        s.validate(&m).unwrap();
        let mut v = vec![9.0; 8];
        assert_eq!(s.valves_at(0.2, &mut v), 0.0);
        assert_eq!(v, vec![0.0; 8]);
        assert_eq!(s.valves_at(0.5, &mut v), 3.0);
        assert_eq!(v[1], 1.0);
        assert_eq!(s.valves_at(7.0, &mut v), 4.0);
        assert_eq!((v[0], v[1]), (1.0, 0.0));
        assert_eq!(s.next_switch(0.0), 0.5);
        assert_eq!(s.next_switch(0.5), 1.0);
        assert_eq!(s.next_switch(1.0), f64::INFINITY);
        let mut bad = s.clone();
        bad.times = vec![1.0, 1.0];
        assert!(bad.validate(&m).unwrap_err().to_string().contains("times[1]"));
        let mut bad = s.clone();
        bad.valves[3] = 1.5;
        assert!(bad.validate(&m).unwrap_err().to_string().contains("valves[0][3]"));
        let mut bad = s;
        bad.pressure.pop();
        assert!(bad.validate(&m).unwrap_err().to_string().contains("pressure"));
    }

    #[test]
    fn rates_match_exponential_step_for_small_h() {
        let m = Model::new(SnakeModel::paper_simulation()).unwrap();
        let act0 = vec![1.0, 0.5, 3.0, 0.0, 2.0, -4.0, 0.3, 0.3, 0.0, 2.0, 0.0, 10.0];
        let valves = vec![1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0];
        let (mut d, mut k, mut kd, mut kdd) = (vec![0.0; 12], vec![0.0; 4], vec![0.0; 4], vec![0.0; 4]);
        actuator_rates(&m, &act0, &valves, 4.0, &mut d, &mut k, &mut kd, &mut kdd);
        let h = 1e-6;
        let mut act = act0.clone();
        actuator_step_exponential(&m, &mut act, &valves, 4.0, h);
        for i in 0..12 {
            assert!(((act[i] - act0[i]) / h - d[i]).abs() < 1e-3 * (1.0 + d[i].abs()), "{i}");
        }
        // kappa_ddot is the derivative of kappa_dot
        let mut d2 = vec![0.0; 12];
        let (mut k2, mut kd2, mut kdd2) = (vec![0.0; 4], vec![0.0; 4], vec![0.0; 4]);
        actuator_rates(&m, &act, &valves, 4.0, &mut d2, &mut k2, &mut kd2, &mut kdd2);
        for j in 0..4 {
            assert!(
                ((kd2[j] - kd[j]) / h - kdd[j]).abs() < 1e-3 * (1.0 + kdd[j].abs()),
                "{j}"
            );
        }
    }
}
