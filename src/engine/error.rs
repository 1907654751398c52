//! Typed errors of the engine. Input errors name the field at fault so the
//! CLI and the API can point a user at it.

use std::fmt;

/// What is wrong with an area table or with analysis options.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct InputError {
    /// Path of the offending value, e.g. `areas_cm2[3][7]` or `options.harmonics`.
    pub field: String,
    /// What was expected, in words a user can act on.
    pub message: String,
}

impl InputError {
    pub fn new(field: impl fmt::Display, message: impl fmt::Display) -> Self {
        Self {
            field: field.to_string(),
            message: message.to_string(),
        }
    }
}

/// A number as a message shows it: plainly where that is short, otherwise
/// in scientific notation (1e300 is not printed with 301 digits).
pub fn num(v: f64) -> String {
    let a = v.abs();
    if !v.is_finite() || a == 0.0 || (1e-6..1e15).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// Errors of the engine. "No answer" from the mathematics (no feasible alpha,
/// no admissible solution) is not an error: the result says so.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("invalid input: {0}")]
    Input(#[from] InputError),
    #[error("numerical failure: {0}")]
    Numerical(String),
    /// Stopped from outside before the end: canceled or out of time.
    #[error("stopped: {0}")]
    Stopped(#[from] super::stop::Stopped),
}
