//! Gaits: what drives the segments. The prescribed-curvature serpentine gait
//! (paper Eq. 21), the square-wave valve gait (the gait of the paper's Fig. 17
//! sweep, and the one the environments' gait mode modulates) and a recorded valve
//! schedule. The valve layout is [`crate::model::actuator`]'s.

use crate::error::{check_finite, check_indexed, check_per_segment, check_positive, check_range, Result, SnakeError};
use crate::model::params::{Model, MAX_LINKS, MIN_LINKS};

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

    /// Checks the fields that need no model (the error names the field): a
    /// finite amplitude, `|omega| <= 2 pi 1000` rad/s (the square-wave gait's
    /// 1 kHz: faster is no gait a body follows, and its curvature rates
    /// overflow), `delta` and `phase` within +-MAX_GAIT_PHASE rad.
    pub fn check(&self) -> Result<()> {
        check_finite("amplitude", self.amplitude)?;
        let w = 2.0 * std::f64::consts::PI * 1e3;
        check_range("omega", self.omega, -w, w)?;
        if let Some(d) = self.delta {
            check_range("delta", d, -MAX_GAIT_PHASE, MAX_GAIT_PHASE)?;
        }
        for (i, &p) in self.phase.iter().enumerate() {
            check_indexed("phase", i, |f| check_range(f, p, -MAX_GAIT_PHASE, MAX_GAIT_PHASE))?;
        }
        Ok(())
    }

    /// Checks the gait against a model: list lengths N-1, finite values, and
    /// `|bias_j| + |amplitude scale_j|` within the segment's physical limit.
    pub fn validate(&self, model: &Model) -> Result<()> {
        let n_seg = model.n_segments();
        self.check()?;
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

/// The square-wave valve gait, the one valve gait of the project: the open-loop
/// gait of the paper's Fig. 17 sweep (with its defaults) and the gait that the
/// environments' gait mode and the baseline controllers modulate.
///
/// Segment j runs at the phase `s_j = f t + (phase_j - j delta) / (2 pi)`
/// (cycles). Its right chamber is open while `s_j` is within `duty_j (1 + bias_j) / 4`
/// of 1/4 (mod 1) and its left chamber while it is within `duty_j (1 - bias_j) / 4`
/// of 3/4 ([`square_wave_segment`]). With no bias and full duty that is: right open
/// while `sin(2 pi s_j) > 0`, left open while it is `< 0`. A bias > 0 keeps the right
/// chamber open longer (the segment bends to kappa > 0 on average: the snake turns
/// left); a duty below 1 closes both chambers for part of each half cycle. The
/// supply pressure is `pressure` (psi); the pressure dynamics smooth the square wave
/// into the near-sinusoidal curvatures of the paper's Fig. 11.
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
    /// Duty shift of each segment towards its right chamber, in [-1, 1] (empty: 0).
    pub bias: Vec<f64>,
    /// Open fraction of each segment's half cycles, in [0, 1] (empty: 1).
    pub duty: Vec<f64>,
}

/// Largest |delta| and |phase_j| of a square-wave gait, rad: beyond it the
/// segments' phases swamp `f t` in floating point and switch times stop being
/// representable.
pub const MAX_GAIT_PHASE: f64 = 1e3;

/// Valve states `(left, right)` of one segment of the square-wave gait at phase
/// `s` (cycles, in [0, 1)): right open while `s` is within `duty (1 + bias) / 4` of
/// 1/4, left open while it is within `duty (1 - bias) / 4` of 3/4 (distances on the
/// circle of cycles).
#[inline]
pub fn square_wave_segment(s: f64, bias: f64, duty: f64) -> (bool, bool) {
    let right = circ_dist(s, 0.25) < 0.25 * duty * (1.0 + bias);
    let left = circ_dist(s, 0.75) < 0.25 * duty * (1.0 - bias);
    (left, right)
}

/// Distance between two phases on the unit circle of cycles.
#[inline]
fn circ_dist(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(1.0);
    d.min(1.0 - d)
}

impl SquareWaveValves {
    /// A uniform valve gait with the default phase step.
    pub fn new(frequency: f64, pressure: f64) -> Self {
        SquareWaveValves {
            frequency,
            pressure,
            delta: None,
            phase: Vec::new(),
            bias: Vec::new(),
            duty: Vec::new(),
        }
    }

    /// Checks what does not depend on a model; the error names the field.
    pub fn check(&self) -> Result<()> {
        check_positive("frequency", self.frequency)?;
        check_range("frequency", self.frequency, 0.0, 1e3)?;
        check_range("pressure", self.pressure, 0.0, f64::MAX)?;
        if let Some(d) = self.delta {
            check_range("delta", d, -MAX_GAIT_PHASE, MAX_GAIT_PHASE)?;
        }
        for (i, &p) in self.phase.iter().enumerate() {
            check_indexed("phase", i, |f| check_range(f, p, -MAX_GAIT_PHASE, MAX_GAIT_PHASE))?;
        }
        for (i, &b) in self.bias.iter().enumerate() {
            check_indexed("bias", i, |f| check_range(f, b, -1.0, 1.0))?;
        }
        for (i, &d) in self.duty.iter().enumerate() {
            check_indexed("duty", i, |f| check_range(f, d, 0.0, 1.0))?;
        }
        Ok(())
    }

    /// Checks the gait against a model.
    pub fn validate(&self, model: &Model) -> Result<()> {
        self.check()?;
        check_range("pressure", self.pressure, 0.0, model.spec().actuator.p_max)?;
        let n_seg = model.n_segments();
        check_per_segment("phase", &self.phase, n_seg)?;
        check_per_segment("bias", &self.bias, n_seg)?;
        check_per_segment("duty", &self.duty, n_seg)?;
        Ok(())
    }

    /// Whether every segment has no bias and full duty (the paper's gait).
    fn symmetric(&self) -> bool {
        self.bias.iter().all(|&b| b == 0.0) && self.duty.iter().all(|&d| d == 1.0)
    }

    fn offset_cycles(&self, n_links: usize, j: usize) -> f64 {
        let delta = self.delta.unwrap_or(2.0 * std::f64::consts::PI / n_links as f64);
        (-(j as f64) * delta + self.phase.get(j).copied().unwrap_or(0.0)) / (2.0 * std::f64::consts::PI)
    }

    fn bias_duty(&self, j: usize) -> (f64, f64) {
        (
            self.bias.get(j).copied().unwrap_or(0.0),
            self.duty.get(j).copied().unwrap_or(1.0),
        )
    }

    /// Valve states (0 closed, 1 open) of all 2(N-1) chambers at time `t`.
    pub fn valves_at(&self, n_links: usize, t: f64, valves: &mut [f64]) {
        for j in 0..n_links - 1 {
            let s = (self.frequency * t + self.offset_cycles(n_links, j)).rem_euclid(1.0);
            let (bias, duty) = self.bias_duty(j);
            let (left, right) = square_wave_segment(s, bias, duty);
            valves[2 * j] = if left { 1.0 } else { 0.0 };
            valves[2 * j + 1] = if right { 1.0 } else { 0.0 };
        }
    }

    /// Valve states of all 2(N-1) chambers of a snake of `n_links` links at time
    /// `t`, with the gait and the arguments checked (errors name them).
    pub fn valves_for(&self, n_links: usize, t: f64) -> Result<Vec<f64>> {
        self.check()?;
        if !(MIN_LINKS..=MAX_LINKS).contains(&n_links) {
            return Err(SnakeError::invalid(
                "n_links",
                n_links,
                format!("an integer in [{MIN_LINKS}, {MAX_LINKS}]"),
            ));
        }
        check_finite("t", t)?;
        for (name, list) in [("phase", &self.phase), ("bias", &self.bias), ("duty", &self.duty)] {
            check_per_segment(name, list, n_links - 1)?;
        }
        let mut v = vec![0.0; 2 * (n_links - 1)];
        self.valves_at(n_links, t, &mut v);
        Ok(v)
    }

    /// The first valve switching time strictly after `t` (s).
    pub fn next_switch(&self, n_links: usize, t: f64) -> f64 {
        let f = self.frequency;
        let mut best = f64::INFINITY;
        for j in 0..n_links - 1 {
            let off = self.offset_cycles(n_links, j);
            if self.symmetric() {
                // switches where f t + offset is a multiple of 1/2
                let x = 2.0 * (f * t + off);
                let mut k = x.floor() + 1.0;
                let mut ts = (k / 2.0 - off) / f;
                if ts <= t {
                    k += 1.0;
                    ts = (k / 2.0 - off) / f;
                }
                best = best.min(ts);
            } else {
                // switches where f t + offset meets an edge of an open interval
                let (bias, duty) = self.bias_duty(j);
                let (wr, wl) = (0.25 * duty * (1.0 + bias), 0.25 * duty * (1.0 - bias));
                for edge in [0.25 - wr, 0.25 + wr, 0.75 - wl, 0.75 + wl] {
                    let k = (f * t + off - edge).floor() + 1.0;
                    let mut ts = (k + edge - off) / f;
                    if ts <= t {
                        ts = (k + 1.0 + edge - off) / f;
                    }
                    best = best.min(ts);
                }
            }
        }
        // never stall: at least the next representable time (the phase bounds of
        // `check` keep the computed switch times above `t` in practice)
        if best <= t {
            best = next_after(t);
        }
        best
    }
}

/// The next representable number above a finite `t`.
fn next_after(t: f64) -> f64 {
    if t == 0.0 {
        f64::from_bits(1)
    } else if t > 0.0 {
        f64::from_bits(t.to_bits() + 1)
    } else {
        f64::from_bits(t.to_bits() - 1)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::params::SnakeModel;

    #[test]
    fn square_wave_switch_times_are_where_valves_change() {
        let m = Model::new(SnakeModel::paper_simulation()).unwrap();
        let mut biased = SquareWaveValves::new(0.7, 3.75);
        biased.bias = vec![0.3, -0.5, 0.0, 0.9];
        biased.duty = vec![1.0, 0.6, 0.25, 0.8];
        biased.phase = vec![0.1, 0.0, -2.0, 0.4];
        for g in [SquareWaveValves::new(0.7, 3.75), biased] {
            let mut t = 0.013;
            let mut a = vec![0.0; 8];
            let mut b = vec![0.0; 8];
            for _ in 0..60 {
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
    }

    #[test]
    fn square_wave_bias_and_duty_set_the_open_fractions() {
        // over one period, the right chamber of a segment is open for duty (1 + b) / 2
        // of it and the left one for duty (1 - b) / 2
        let mut g = SquareWaveValves::new(1.0, 3.75);
        g.bias = vec![0.5, -0.2, 0.0, 1.0];
        g.duty = vec![1.0, 0.5, 0.3, 0.8];
        let (n, mut v) = (100_000, vec![0.0; 8]);
        let mut open = [0.0f64; 8];
        for i in 0..n {
            g.valves_at(5, (i as f64 + 0.5) / n as f64, &mut v);
            for (o, x) in open.iter_mut().zip(&v) {
                *o += x / n as f64;
            }
        }
        for j in 0..4 {
            let (b, d) = (g.bias[j], g.duty[j]);
            assert!(
                (open[2 * j + 1] - d * (1.0 + b) / 2.0).abs() < 1e-4,
                "right {j}: {}",
                open[2 * j + 1]
            );
            assert!(
                (open[2 * j] - d * (1.0 - b) / 2.0).abs() < 1e-4,
                "left {j}: {}",
                open[2 * j]
            );
        }
    }

    #[test]
    fn square_wave_phases_that_swamp_the_clock_are_refused_by_name() {
        let m = Model::new(SnakeModel::paper_simulation()).unwrap();
        let mut g = SquareWaveValves::new(0.5, 3.75);
        g.delta = Some(1e16);
        assert!(g.validate(&m).unwrap_err().to_string().contains("`delta`"));
        let mut g = SquareWaveValves::new(0.5, 3.75);
        g.phase = vec![0.0, 1e17, 0.0, 0.0];
        assert!(g.validate(&m).unwrap_err().to_string().contains("`phase[1]`"));
        let mut g = SquareWaveValves::new(0.5, 3.75);
        g.bias = vec![0.0, 0.0, 1.5, 0.0];
        assert!(g.validate(&m).unwrap_err().to_string().contains("`bias[2]`"));
        let mut g = SquareWaveValves::new(0.5, 3.75);
        g.duty = vec![0.5; 3];
        assert!(g.validate(&m).unwrap_err().to_string().contains("`duty`"));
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
}
