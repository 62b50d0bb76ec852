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
