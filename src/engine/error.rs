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

/// Errors of the engine. "No answer" from the mathematics (no feasible alpha,
/// no admissible solution) is not an error: the result says so.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    #[error("invalid input: {0}")]
    Input(#[from] InputError),
    #[error("numerical failure: {0}")]
    Numerical(String),
}
