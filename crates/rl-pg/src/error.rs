//! The crate's error type.

use kestrel_core::harness::HarnessError;
use kestrel_core::resume::ResumeError;
use kestrel_core::{CheckpointError, ConfigError, EnvError, TrainError};
use kestrel_nn::NnError;
use thiserror::Error;

/// Everything that can go wrong in a policy-gradient learner. Each variant names the
/// offending value; nothing in this crate panics on user input.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum PgError {
    /// A config value is out of range, or a config file does not describe a config.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The env's spaces cannot be handled by this learner.
    #[error("unsupported space: {0}")]
    Space(String),
    /// Two lengths that must agree do not.
    #[error("{what}: expected length {expected}, got {got}")]
    Length {
        /// What was checked.
        what: &'static str,
        /// The length needed.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A NaN or an infinity appeared during training.
    #[error("non-finite {what} at env step {step}: {value}")]
    NonFinite {
        /// What became non-finite (loss, gradient norm, observation...).
        what: &'static str,
        /// Env steps taken when it was found.
        step: u64,
        /// The value found.
        value: f64,
    },
    /// An env failed.
    #[error("env error: {0}")]
    Env(#[from] EnvError),
    /// A network operation failed.
    #[error("network error: {0}")]
    Nn(#[from] NnError),
    /// The harness (run directory, logs, evaluation) failed.
    #[error("harness error: {0}")]
    Harness(#[from] HarnessError),
    /// A run could not be brought back from its checkpoint (a generator state or an
    /// episode cursor is corrupt, or the envs do not replay to the saved observations).
    #[error("resume: {0}")]
    Resume(#[from] ResumeError),
    /// A checkpoint cannot be written, read or resumed (it keeps its cause).
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// Another error of kestrel-core's training vocabulary.
    #[error(transparent)]
    Train(TrainError),
}

/// Shorthand for results of this crate.
pub type Result<T, E = PgError> = std::result::Result<T, E>;

/// Returns a config error unless `ok`.
pub(crate) fn ensure(
    ok: bool,
    field: &'static str,
    value: impl std::fmt::Display,
    reason: &'static str,
) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(PgError::Config(ConfigError::Range {
            field,
            value: value.to_string(),
            reason,
        }))
    }
}

/// kestrel-core's errors in this crate's vocabulary: a config, checkpoint, env or harness
/// error keeps its own variant.
impl From<TrainError> for PgError {
    fn from(e: TrainError) -> Self {
        kestrel_core::offpolicy::into_crate_error(e, Self::Train)
    }
}

/// A checkpoint of this crate that holds a bad value.
pub(crate) fn ck_msg(msg: impl Into<String>) -> PgError {
    PgError::Checkpoint(CheckpointError::corrupt(
        crate::trainer::CHECKPOINT_FILE,
        msg.into(),
    ))
}
