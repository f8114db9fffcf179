//! Errors of the simulator and the controllers.

use kestrel_core::EnvError;
use thiserror::Error;

/// An error from the quadrotor simulator, a controller or a task. Each variant names the
/// offending value.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum QuadError {
    /// A physical parameter or a config value is out of range.
    #[error("invalid parameter {name} = {value}: {reason}")]
    InvalidParam {
        /// Name of the parameter.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What the value must satisfy.
        reason: &'static str,
    },
    /// A rotor command is NaN or infinite.
    #[error("rotor command {index} is not finite ({value})")]
    NonFiniteCommand {
        /// Rotor index.
        index: usize,
        /// The value given.
        value: f64,
    },
    /// A rotor command lies outside `[omega_min, omega_max]` and the config rejects it.
    #[error("rotor command {index} = {value} is outside [{low}, {high}]")]
    CommandOutOfRange {
        /// Rotor index.
        index: usize,
        /// The value given.
        value: f64,
        /// Lowest allowed speed.
        low: f64,
        /// Highest allowed speed.
        high: f64,
    },
    /// The state passed in is not valid (non-finite, or a zero quaternion).
    #[error("invalid state: {what} = {value}")]
    InvalidState {
        /// Which state component.
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// The integration left the valid range: a non-finite component, or body rates
    /// above the configured bound.
    #[error("simulation diverged: {what} = {value} (bound {bound})")]
    Diverged {
        /// Which quantity.
        what: &'static str,
        /// Its value after the step.
        value: f64,
        /// The bound it broke (infinite for a non-finite value).
        bound: f64,
    },
}

impl From<QuadError> for EnvError {
    fn from(e: QuadError) -> Self {
        match e {
            QuadError::Diverged { .. } | QuadError::InvalidState { .. } => {
                EnvError::Diverged(e.to_string())
            }
            QuadError::NonFiniteCommand { index, value } => {
                EnvError::NonFiniteAction { index, value }
            }
            QuadError::CommandOutOfRange {
                index,
                value,
                low,
                high,
            } => EnvError::ActionOutOfBounds {
                index,
                value,
                low,
                high,
            },
            QuadError::InvalidParam { .. } => EnvError::Config(e.to_string()),
        }
    }
}
