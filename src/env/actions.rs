//! Actions as clients hand them over, checked here and only here: their shape,
//! their type and every value, with errors that name the entry. The batch steps
//! only actions that passed.

use crate::env::scene::ActionMode;
use crate::error::{Result, SnakeError};

/// The actions of one step, one row per environment, as the batch steps them.
#[derive(Debug, Clone, Copy)]
pub enum Actions<'a> {
    /// Valve mode: B x 2(N-1) states, 0 (closed) or 1 (open).
    Valves(&'a [u8]),
    /// Gait mode: B x (2(N-1) + 1) values in [-1, 1].
    Gait(&'a [f32]),
}

/// Actions in the element type a client has them in, before they are checked.
#[derive(Debug, Clone, Copy)]
pub enum ActionSource<'a> {
    /// Booleans (valve mode only).
    Bool(&'a [bool]),
    /// Bytes (valve mode: 0 or 1).
    U8(&'a [u8]),
    /// Signed integers (valve mode: 0 or 1).
    I64(&'a [i64]),
    /// Unsigned integers (valve mode: 0 or 1).
    U64(&'a [u64]),
    /// Single-precision reals.
    F32(&'a [f32]),
    /// Double-precision reals.
    F64(&'a [f64]),
}

/// What the valve mode allows.
pub const VALVE_RULE: &str = "a valve state: 0 (closed) or 1 (open)";
/// What the gait mode allows.
pub const GAIT_RULE: &str = "a finite number in [-1, 1]";

/// The checked actions of a batch, kept between steps so that loading allocates
/// nothing.
#[derive(Debug, Clone, Default)]
pub struct ActionBuffer {
    valves: Vec<u8>,
    gait: Vec<f32>,
    mode: Option<ActionMode>,
}

/// `name[i, j]` (or `name[j]` for a one-dimensional shape) of flat entry `k`.
fn entry(name: &str, shape: &[usize], k: usize) -> String {
    match shape {
        [_, a] if *a > 0 => format!("{name}[{}, {}]", k / a, k % a),
        _ => format!("{name}[{k}]"),
    }
}

/// A shape as Python writes it: `(8,)`, `(3, 8)`.
pub fn shape_str(shape: &[usize]) -> String {
    match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape.iter().map(|n| n.to_string()).collect::<Vec<_>>().join(", ")
        ),
    }
}

/// Checks that `shape` is `want`.
pub fn check_shape(name: &str, shape: &[usize], want: &[usize]) -> Result<()> {
    if shape == want {
        return Ok(());
    }
    Err(SnakeError::invalid(
        name,
        format!("an array of shape {}", shape_str(shape)),
        format!("shape {}", shape_str(want)),
    ))
}

/// Checks valve states (0 or 1) of `shape`; the error names the entry.
pub fn check_valves(name: &str, a: &[u8], shape: &[usize]) -> Result<()> {
    match a.iter().position(|&v| v > 1) {
        Some(k) => Err(SnakeError::invalid(entry(name, shape, k), a[k], VALVE_RULE)),
        None => Ok(()),
    }
}

/// Checks gait actions (finite, in [-1, 1]) of `shape`; the error names the entry.
pub fn check_gait(name: &str, a: &[f32], shape: &[usize]) -> Result<()> {
    match a.iter().position(|v| !(v.is_finite() && (-1.0..=1.0).contains(v))) {
        Some(k) => Err(SnakeError::invalid(entry(name, shape, k), a[k], GAIT_RULE)),
        None => Ok(()),
    }
}

fn load_valves<T: Copy + std::fmt::Display>(
    name: &str,
    src: &[T],
    shape: &[usize],
    out: &mut Vec<u8>,
    as_state: impl Fn(T) -> Option<u8>,
) -> Result<()> {
    out.clear();
    for (k, &v) in src.iter().enumerate() {
        match as_state(v) {
            Some(s) => out.push(s),
            None => return Err(SnakeError::invalid(entry(name, shape, k), v, VALVE_RULE)),
        }
    }
    Ok(())
}

fn load_gait<T: Copy + std::fmt::Display>(
    name: &str,
    src: &[T],
    shape: &[usize],
    out: &mut Vec<f32>,
    as_real: impl Fn(T) -> f64,
) -> Result<()> {
    out.clear();
    for (k, &v) in src.iter().enumerate() {
        let x = as_real(v);
        if !(x.is_finite() && (-1.0..=1.0).contains(&x)) {
            return Err(SnakeError::invalid(entry(name, shape, k), v, GAIT_RULE));
        }
        out.push(x as f32);
    }
    Ok(())
}

fn state_of(x: f64) -> Option<u8> {
    if x == 0.0 {
        Some(0)
    } else if x == 1.0 {
        Some(1)
    } else {
        None
    }
}

impl ActionBuffer {
    /// Checks `src` (of `shape`, which must be `want`: `(B, A)`, or `(A,)` for a
    /// single environment, in `mode`) and keeps it as the actions of the next
    /// step. Errors name `name`, or the entry and its allowed values.
    pub fn load(
        &mut self,
        name: &str,
        mode: ActionMode,
        src: ActionSource<'_>,
        shape: &[usize],
        want: &[usize],
    ) -> Result<()> {
        self.mode = None;
        check_shape(name, shape, want)?;
        match mode {
            ActionMode::Valves => {
                let out = &mut self.valves;
                match src {
                    ActionSource::Bool(s) => load_valves(name, s, shape, out, |v| Some(u8::from(v))),
                    ActionSource::U8(s) => load_valves(name, s, shape, out, |v| (v <= 1).then_some(v)),
                    ActionSource::I64(s) => {
                        load_valves(name, s, shape, out, |v| u8::try_from(v).ok().filter(|&v| v <= 1))
                    }
                    ActionSource::U64(s) => {
                        load_valves(name, s, shape, out, |v| u8::try_from(v).ok().filter(|&v| v <= 1))
                    }
                    ActionSource::F32(s) => load_valves(name, s, shape, out, |v| state_of(f64::from(v))),
                    ActionSource::F64(s) => load_valves(name, s, shape, out, state_of),
                }?
            }
            ActionMode::Gait => {
                let out = &mut self.gait;
                match src {
                    ActionSource::F32(s) => load_gait(name, s, shape, out, f64::from),
                    ActionSource::F64(s) => load_gait(name, s, shape, out, |v| v),
                    ActionSource::I64(s) => load_gait(name, s, shape, out, |v| v as f64),
                    ActionSource::U64(s) => load_gait(name, s, shape, out, |v| v as f64),
                    ActionSource::U8(s) => load_gait(name, s, shape, out, f64::from),
                    ActionSource::Bool(_) => Err(SnakeError::wrong_type(
                        name,
                        "an array of numbers in [-1, 1] in gait mode",
                        "an array of dtype bool",
                    )),
                }?
            }
        }
        self.mode = Some(mode);
        Ok(())
    }

    /// The loaded actions (None before a successful [`ActionBuffer::load`]).
    pub fn actions(&self) -> Option<Actions<'_>> {
        match self.mode? {
            ActionMode::Valves => Some(Actions::Valves(&self.valves)),
            ActionMode::Gait => Some(Actions::Gait(&self.gait)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_element_type_loads_and_bad_entries_are_named() {
        let mut buf = ActionBuffer::default();
        let (v, g) = (ActionMode::Valves, ActionMode::Gait);
        let mut load = |name: &str, mode, src, shape: &[usize], want: &[usize]| {
            buf.load(name, mode, src, shape, want)
                .map(|_| buf.actions().map(|a| format!("{a:?}")))
        };
        let ok = load("actions", v, ActionSource::I64(&[0, 1, 1, 0]), &[2, 2], &[2, 2]).unwrap();
        assert_eq!(ok.as_deref(), Some("Valves([0, 1, 1, 0])"));
        load("action", v, ActionSource::Bool(&[true, false]), &[2], &[2]).unwrap();
        load("actions", v, ActionSource::F32(&[1.0, 0.0]), &[1, 2], &[1, 2]).unwrap();
        let e = load("actions", v, ActionSource::I64(&[0, 1, 2, 0]), &[2, 2], &[2, 2]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid value for `actions[1, 0]`: 2 (allowed: a valve state: 0 (closed) or 1 (open))"
        );
        let e = load("action", v, ActionSource::F64(&[0.0, 0.5]), &[2], &[2]).unwrap_err();
        assert!(e.to_string().contains("`action[1]`: 0.5"), "{e}");
        for src in [
            ActionSource::U8(&[0, 3]),
            ActionSource::U64(&[0, 3]),
            ActionSource::F32(&[0.0, 3.0]),
        ] {
            let e = load("action", v, src, &[2], &[2]).unwrap_err();
            assert!(e.to_string().contains("`action[1]`: 3"), "{e}");
        }
        let e = load("action", v, ActionSource::U8(&[0, 1]), &[1, 2], &[2]).unwrap_err();
        assert!(
            e.to_string().contains("an array of shape (1, 2) (allowed: shape (2,))"),
            "{e}"
        );
        let ok = load("actions", g, ActionSource::F64(&[0.25, -1.0]), &[1, 2], &[1, 2]).unwrap();
        assert_eq!(ok.as_deref(), Some("Gait([0.25, -1.0])"));
        let e = load("actions", g, ActionSource::F32(&[f32::NAN, 0.0]), &[1, 2], &[1, 2]).unwrap_err();
        assert!(e.to_string().contains("`actions[0, 0]`: NaN"), "{e}");
        load("actions", g, ActionSource::I64(&[0, 1]), &[1, 2], &[1, 2]).unwrap();
        let e = load("actions", g, ActionSource::Bool(&[true, false]), &[1, 2], &[1, 2]).unwrap_err();
        assert!(e.to_string().contains("dtype bool"), "{e}");
        // a failed load leaves no actions
        assert!(buf.actions().is_none());
    }
}
