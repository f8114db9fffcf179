//! Errors of the double-integrator crate.

use kestrel_core::EnvError;
use thiserror::Error;

/// An error from the physics, the world geometry or a scenario config. Each variant
/// names the offending value.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum DiError {
    /// An input number (state, command, geometry) is NaN or infinite.
    #[error("{what}[{axis}] is not finite ({value})")]
    NonFinite {
        /// Which input: `position`, `velocity`, `acceleration`, ...
        what: &'static str,
        /// The axis (element) index.
        axis: usize,
        /// The value found.
        value: f64,
    },
    /// The time step is not a finite positive number.
    #[error("time step dt must be finite and > 0, got {0}")]
    InvalidDt(f64),
    /// The next state is not finite (the inputs were so large that the update overflowed).
    #[error("the next state is not finite: {what}[{axis}] = {value}")]
    Diverged {
        /// `position` or `velocity`.
        what: &'static str,
        /// The axis.
        axis: usize,
        /// The value computed.
        value: f64,
    },
    /// A configuration value is out of range.
    #[error("invalid config field `{field}`: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Rejection sampling could not find a valid start, goal or obstacle placement.
    #[error(
        "could not sample a valid {what} in {attempts} attempts: the workspace is too cluttered"
    )]
    Sampling {
        /// `start`, `goal` or `obstacle`.
        what: &'static str,
        /// Attempts made.
        attempts: usize,
    },
    /// A state given explicitly (a fixed start, a reset override) is not valid.
    #[error("invalid {what}: {reason}")]
    InvalidState {
        /// `start` or `goal`.
        what: &'static str,
        /// Why it is not valid.
        reason: String,
    },
}

impl DiError {
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> Self {
        Self::Config {
            field,
            reason: reason.into(),
        }
    }
}

impl From<DiError> for EnvError {
    fn from(e: DiError) -> Self {
        match e {
            DiError::Diverged { .. } => EnvError::Diverged(e.to_string()),
            DiError::Config { .. } | DiError::InvalidDt(_) => EnvError::Config(e.to_string()),
            _ => EnvError::Invalid(e.to_string()),
        }
    }
}

/// Checks that every element of `x` is finite, naming the first that is not.
pub(crate) fn check_finite(what: &'static str, x: &[f64]) -> Result<(), DiError> {
    match x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        Some((axis, &value)) => Err(DiError::NonFinite { what, axis, value }),
        None => Ok(()),
    }
}
