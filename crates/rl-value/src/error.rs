//! The crate's error type.

use kestrel_core::harness::HarnessError;
use kestrel_core::{CheckpointError, ConfigError, EnvError, TrainError};
use kestrel_nn::NnError;
use kestrel_replay::ReplayError;
use thiserror::Error;

/// Everything that can go wrong in a value-based learner. Nothing in this crate panics on
/// user input: a bad config, an unsupported space, a corrupt checkpoint or a NaN during
/// training comes back as one of these.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ValueError {
    /// A config field is out of range, or a config file does not describe a config.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The env's spaces cannot be handled (e.g. a continuous action space).
    #[error("unsupported space: {0}")]
    Space(String),
    /// An observation of the wrong length, or with a NaN, was handed to the agent.
    #[error("observation has length {got}, expected {expected}")]
    ObsShape {
        /// Length the network expects.
        expected: usize,
        /// Length passed.
        got: usize,
    },
    /// A NaN or an infinity appeared during training.
    #[error("non-finite {what} at env step {step}: {value}")]
    NonFinite {
        /// What was found non-finite (loss, Q-values, gradient norm, TD target).
        what: &'static str,
        /// The env step at which it appeared.
        step: u64,
        /// The offending value.
        value: f32,
    },
    /// A checkpoint cannot be written, read, or resumed (it keeps its cause).
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The shared training loop failed (a non-finite reward, an observation of the wrong
    /// length).
    #[error(transparent)]
    Train(TrainError),
    /// The env failed.
    #[error("env: {0}")]
    Env(#[from] EnvError),
    /// A run could not be restored from its checkpoint.
    #[error("resume: {0}")]
    Resume(#[from] kestrel_core::resume::ResumeError),
    /// The network library failed (shapes, checkpoint files).
    #[error("nn: {0}")]
    Nn(#[from] NnError),
    /// The replay buffer failed.
    #[error("replay: {0}")]
    Replay(#[from] ReplayError),
    /// The harness failed (run directory I/O, evaluation).
    #[error("harness: {0}")]
    Harness(#[from] HarnessError),
}

pub(crate) fn config_err(
    field: &'static str,
    value: &impl std::fmt::Debug,
    reason: &'static str,
) -> ValueError {
    ValueError::Config(ConfigError::range(field, value, reason))
}

/// The loop's errors in this crate's vocabulary: a config, checkpoint, env or harness
/// error keeps its own variant, so that it reads the same whether the loop or the learner
/// found it.
impl From<TrainError> for ValueError {
    fn from(e: TrainError) -> Self {
        kestrel_core::offpolicy::into_crate_error(e, Self::Train)
    }
}
