//! The crate's error type.

use kestrel_core::EnvError;
use kestrel_quad::QuadError;
use kestrel_raycast::RaycastError;

/// Everything that can go wrong when building or stepping an arena. Each variant names the
/// offending value; nothing in this crate panics on user input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CorridorError {
    /// A configuration value is out of range.
    #[error("invalid config: {what} must be {requirement}, got {value}")]
    Config {
        /// Which field.
        what: &'static str,
        /// What it must be.
        requirement: &'static str,
        /// The offending value.
        value: f64,
    },
    /// The geometry or camera layer rejected an input.
    #[error("raycast: {0}")]
    Raycast(#[from] RaycastError),
    /// The quadrotor model rejected an input or diverged.
    #[error("quadrotor: {0}")]
    Quad(#[from] QuadError),
    /// A dataset file is malformed or truncated.
    #[error("dataset: {0}")]
    Dataset(String),
    /// Reading or writing a file failed.
    #[error("io: {0}")]
    Io(#[from] std::io::Error),
}

impl From<CorridorError> for EnvError {
    fn from(e: CorridorError) -> Self {
        match e {
            CorridorError::Config { .. } => EnvError::Config(e.to_string()),
            CorridorError::Quad(QuadError::Diverged { .. }) => EnvError::Diverged(e.to_string()),
            other => EnvError::Invalid(other.to_string()),
        }
    }
}

/// Checks that `value` is finite and inside `[lo, hi]`.
pub(crate) fn check_range(
    what: &'static str,
    requirement: &'static str,
    value: f64,
    lo: f64,
    hi: f64,
) -> Result<(), CorridorError> {
    if value.is_finite() && value >= lo && value <= hi {
        Ok(())
    } else {
        Err(CorridorError::Config {
            what,
            requirement,
            value,
        })
    }
}

/// Checks that `value` is finite and `> 0` and at most `hi`.
pub(crate) fn check_positive(
    what: &'static str,
    requirement: &'static str,
    value: f64,
    hi: f64,
) -> Result<(), CorridorError> {
    if value.is_finite() && value > 0.0 && value <= hi {
        Ok(())
    } else {
        Err(CorridorError::Config {
            what,
            requirement,
            value,
        })
    }
}
