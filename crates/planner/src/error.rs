//! Why a request cannot be planned: a kind (for an API to pick its status), the offending
//! field with its index (`points[3].x_m`), and a sentence for a person.

/// The class of a planning error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// A number is NaN or infinite.
    NotFinite,
    /// A number is outside its allowed range (for example a limit ≤ 0).
    OutOfRange,
    /// Fewer than two points.
    TooFewPoints,
    /// Two consecutive points coincide.
    RepeatedPoint,
    /// More points, metres or seconds than the planner accepts.
    TooLong,
    /// A requested heading cannot be met within the limits.
    UnreachableHeading,
    /// The path folds back on itself (a cusp), or needs a turn too tight for the limits.
    Infeasible,
    /// Timestamps do not increase strictly.
    NotIncreasing,
    /// A timed pose list drives faster than the limits allow.
    LimitExceeded,
}

/// A planning error naming the field at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {detail}")]
pub struct PlanError {
    /// The class of the error.
    pub kind: ErrorKind,
    /// The offending field, with its index where it has one, e.g. `points[3].heading_rad`.
    pub field: String,
    /// What is wrong, with the value and what is allowed.
    pub detail: String,
}

impl PlanError {
    /// An error of `kind` for `field`.
    pub fn new(kind: ErrorKind, field: impl Into<String>, detail: impl Into<String>) -> Self {
        PlanError { kind, field: field.into(), detail: detail.into() }
    }
}

/// `value` must be finite.
pub fn finite(field: impl Fn() -> String, value: f64) -> Result<f64, PlanError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(PlanError::new(
            ErrorKind::NotFinite,
            field(),
            format!("{value} is not a finite number"),
        ))
    }
}

/// `value` must be finite and > 0.
pub fn positive(field: impl Fn() -> String, value: f64) -> Result<f64, PlanError> {
    finite(&field, value)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(PlanError::new(
            ErrorKind::OutOfRange,
            field(),
            format!("{value} is out of range: must be > 0"),
        ))
    }
}
