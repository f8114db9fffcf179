//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in `kestrel-nn`. No function of this crate panics on user input:
/// a bad shape, a bad argument or a bad checkpoint file comes back as one of these.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NnError {
    /// Two shapes that must agree do not.
    #[error("{op}: shape mismatch, expected {expected:?}, got {got:?}")]
    ShapeMismatch {
        /// The operation or layer that found the mismatch.
        op: String,
        /// The shape it needed.
        expected: Vec<usize>,
        /// The shape it was given.
        got: Vec<usize>,
    },
    /// An argument is out of its valid range.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// `backward` was called without a matching `forward` before it.
    #[error("{layer}: backward called without a cached forward pass")]
    NoForwardCache {
        /// The layer that had no cache.
        layer: String,
    },
    /// A NaN or an infinity was found.
    #[error("non-finite value in {what} at flat index {index}: {value}")]
    NonFinite {
        /// What was checked.
        what: String,
        /// The first offending index.
        index: usize,
        /// The offending value.
        value: f32,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The bytes are not a valid safetensors file (truncated, corrupt header, overlapping data...).
    #[error("corrupt checkpoint: {0}")]
    CorruptCheckpoint(String),
    /// A tensor the model needs is missing from the checkpoint.
    #[error("checkpoint has no tensor named `{name}`")]
    MissingTensor {
        /// The missing name.
        name: String,
    },
    /// A tensor in the checkpoint has a different shape from the model's parameter.
    #[error("checkpoint tensor `{name}` has shape {found:?}, the model expects {expected:?}")]
    TensorShape {
        /// The tensor name.
        name: String,
        /// The model's shape.
        expected: Vec<usize>,
        /// The file's shape.
        found: Vec<usize>,
    },
    /// A tensor in the checkpoint is not stored as little-endian f32.
    #[error("checkpoint tensor `{name}` has dtype {found}, expected F32")]
    TensorDtype {
        /// The tensor name.
        name: String,
        /// The file's dtype.
        found: String,
    },
    /// A metadata entry is missing or unparsable.
    #[error("checkpoint metadata `{key}`: {problem}")]
    Metadata {
        /// The key.
        key: String,
        /// What is wrong with it.
        problem: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = NnError> = std::result::Result<T, E>;

pub(crate) fn shape_err(op: impl Into<String>, expected: &[usize], got: &[usize]) -> NnError {
    NnError::ShapeMismatch {
        op: op.into(),
        expected: expected.to_vec(),
        got: got.to_vec(),
    }
}
