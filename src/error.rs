//! Typed errors of the physics core. Every invalid input names its field and the
//! allowed range; every numerical failure names the time it happened.

use thiserror::Error;

/// Errors returned by the core. Nothing in the core panics on user input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SnakeError {
    /// A parameter is outside its allowed range (or not finite).
    #[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
    InvalidParameter {
        field: String,
        value: String,
        allowed: String,
    },
    /// A value of the wrong type (a binding's argument, a config's field).
    #[error("{field} must be {expected}, got {got}")]
    WrongType {
        field: String,
        expected: String,
        got: String,
    },
    /// A name that is not a field of its owner.
    #[error("{owner} got an unexpected keyword argument '{name}' (fields: {allowed})")]
    UnknownField {
        owner: String,
        name: String,
        allowed: String,
    },
    /// A solver was asked for a combination it cannot integrate faithfully.
    #[error("unsupported configuration: {0}")]
    Unsupported(String),
    /// The state stopped being finite (a numerical blow-up).
    #[error(
        "non-finite state at t = {t} s (step {step}): the step is too large for this solver, or the model is ill-posed"
    )]
    NonFinite { t: f64, step: u64 },
    /// The adaptive solver could not meet its tolerance with a usable step.
    #[error("step size underflow at t = {t} s (h = {h} s): the problem is too stiff for dopri5 at this tolerance; use the implicit solver")]
    StepUnderflow { t: f64, h: f64 },
    /// The caller asked the computation to stop (a stop flag was set: Ctrl-C).
    #[error("interrupted at t = {t} s")]
    Interrupted { t: f64 },
    /// A bug: the core panicked (a binding reports the panic's message).
    #[error("internal error: {0} (a bug in softsnake; please report it with the call that raised it)")]
    Internal(String),
    /// A TOML/JSON document could not be parsed into a model.
    #[error("could not parse {format}: {message}")]
    Parse { format: String, message: String },
}

impl SnakeError {
    /// Builds an [`SnakeError::InvalidParameter`].
    pub fn invalid(field: impl Into<String>, value: impl ToString, allowed: impl Into<String>) -> Self {
        SnakeError::InvalidParameter {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }
}

impl SnakeError {
    /// Builds an [`SnakeError::WrongType`].
    pub fn wrong_type(field: impl Into<String>, expected: impl Into<String>, got: impl Into<String>) -> Self {
        SnakeError::WrongType {
            field: field.into(),
            expected: expected.into(),
            got: got.into(),
        }
    }
}

/// Result alias of the core.
pub type Result<T> = std::result::Result<T, SnakeError>;

/// Checks that `value` is finite and within `[lo, hi]` (inclusive bounds).
pub(crate) fn check_range(field: &str, value: f64, lo: f64, hi: f64) -> Result<()> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(SnakeError::invalid(
            field,
            value,
            format!("a finite number in [{lo}, {hi}]"),
        ))
    }
}

/// Checks that `value` is finite and strictly positive.
pub(crate) fn check_positive(field: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SnakeError::invalid(field, value, "a finite number > 0"))
    }
}

/// Checks that `value` is finite and non-negative.
pub(crate) fn check_nonneg(field: &str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SnakeError::invalid(field, value, "a finite number >= 0"))
    }
}

/// Checks that `value` is finite.
pub(crate) fn check_finite(field: &str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(SnakeError::invalid(field, value, "a finite number"))
    }
}

/// Checks a per-segment list: empty (nominal) or exactly `n_seg` finite values.
/// Runs `check` on list item `i` of `field`, naming it `field[i]` in the error;
/// the name is only formatted when the check fails (validation runs at every
/// randomised episode reset).
pub(crate) fn check_indexed(field: &str, i: usize, check: impl Fn(&str) -> Result<()>) -> Result<()> {
    check("").or_else(|_| check(&format!("{field}[{i}]")))
}

pub(crate) fn check_per_segment(field: &str, list: &[f64], n_seg: usize) -> Result<()> {
    if !list.is_empty() && list.len() != n_seg {
        return Err(SnakeError::invalid(
            field,
            format!("a list of {} values", list.len()),
            format!("an empty list or exactly n_links - 1 = {n_seg} values"),
        ));
    }
    for (i, &v) in list.iter().enumerate() {
        check_indexed(field, i, |f| check_finite(f, v))?;
    }
    Ok(())
}

/// A JSON parse error of document `text` as a [`SnakeError::Parse`] that names
/// the field where it happened (`actuator.tau1`, `segments.gain[2]`) beside
/// serde_json's line and column.
pub(crate) fn json_error(text: &str, e: &serde_json::Error) -> SnakeError {
    let path = json_path_at(text, e.line(), e.column());
    let message = if path.is_empty() {
        e.to_string()
    } else {
        format!("{e} (in `{path}`)")
    };
    SnakeError::Parse {
        format: "JSON".into(),
        message,
    }
}

/// The dotted path of the value that line `line`, column `column` (1-based) of
/// a JSON document lies in: the keys of the objects and the indices of the
/// arrays open there.
fn json_path_at(text: &str, line: usize, column: usize) -> String {
    enum Frame {
        Object { key: Option<String>, expect_key: bool },
        Array(usize),
    }
    let start: usize = text
        .split_inclusive('\n')
        .take(line.saturating_sub(1))
        .map(str::len)
        .sum();
    let end = (start + column).min(text.len());
    let mut stack: Vec<Frame> = Vec::new();
    let mut chars = text.char_indices().take_while(|&(i, _)| i < end);
    while let Some((_, c)) = chars.next() {
        match c {
            '{' => stack.push(Frame::Object {
                key: None,
                expect_key: true,
            }),
            '[' => stack.push(Frame::Array(0)),
            '}' | ']' => {
                stack.pop();
            }
            ',' => match stack.last_mut() {
                Some(Frame::Array(i)) => *i += 1,
                Some(Frame::Object { key, expect_key }) => {
                    *key = None;
                    *expect_key = true;
                }
                None => {}
            },
            '"' => {
                let mut s = String::new();
                while let Some((_, c)) = chars.next() {
                    match c {
                        '\\' => {
                            chars.next();
                        }
                        '"' => break,
                        c => s.push(c),
                    }
                }
                if let Some(Frame::Object { key, expect_key }) = stack.last_mut() {
                    if *expect_key {
                        *key = Some(s);
                        *expect_key = false;
                    }
                }
            }
            _ => {}
        }
    }
    let mut path = String::new();
    for f in &stack {
        match f {
            Frame::Object { key: Some(k), .. } => {
                if !path.is_empty() {
                    path.push('.');
                }
                path.push_str(k);
            }
            Frame::Object { key: None, .. } => {}
            Frame::Array(i) => path.push_str(&format!("[{i}]")),
        }
    }
    path
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_errors_name_the_field() {
        let text = "{\n  \"n_links\": 5,\n  \"actuator\": {\"tau1\": 0.1,\n \"tau2\": \"slow\"},\n  \"x\": [1, 2]\n}";
        let e = serde_json::from_str::<crate::SnakeModel>(text).unwrap_err();
        assert!(json_error(text, &e).to_string().contains("(in `actuator.tau2`)"), "{e}");
        assert_eq!(json_path_at("{\"a\": [1, {\"b\": 2}]}", 1, 17), "a[1].b");
        assert_eq!(json_path_at("{\"a\": \"x,{\", \"b\": 1}", 1, 19), "b");
    }
}
