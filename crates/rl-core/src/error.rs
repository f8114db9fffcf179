//! Errors raised by environments and wrappers.

use thiserror::Error;

/// An error from an [`Env`](crate::Env) or a wrapper. Each variant names the offending value.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum EnvError {
    /// The action has the wrong number of elements.
    #[error("action has length {got}, expected {expected}")]
    ActionShape {
        /// Length the action space requires.
        expected: usize,
        /// Length that was passed.
        got: usize,
    },
    /// An action element is NaN or infinite.
    #[error("action element {index} is not finite ({value})")]
    NonFiniteAction {
        /// Position of the element.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// An action element lies outside the action space bounds.
    #[error("action element {index} = {value} is outside [{low}, {high}]")]
    ActionOutOfBounds {
        /// Position of the element.
        index: usize,
        /// The value found.
        value: f64,
        /// Lower bound of the element.
        low: f64,
        /// Upper bound of the element.
        high: f64,
    },
    /// A discrete action is not smaller than the number of actions.
    #[error("discrete action {action} is out of range 0..{n}")]
    InvalidDiscreteAction {
        /// The action passed.
        action: usize,
        /// Number of actions.
        n: usize,
    },
    /// `step` was called before `reset`, or after the episode ended.
    #[error("step called on an episode that has ended (or never started): call reset first")]
    NeedsReset,
    /// The simulation state became non-finite or left its valid range.
    #[error("simulation diverged: {0}")]
    Diverged(String),
    /// A configuration value is out of range.
    #[error("invalid config: {0}")]
    Config(String),
    /// A wrapper or vector env received inconsistent input.
    #[error("{0}")]
    Invalid(String),
}

/// Shorthand for results of env calls.
pub type Result<T, E = EnvError> = std::result::Result<T, E>;
