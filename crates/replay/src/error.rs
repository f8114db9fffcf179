//! The error type of every fallible operation in this crate.

use thiserror::Error;

/// An error from a replay buffer, a tree or a decoder. Each variant names the offending value.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// A configuration value is out of range.
    #[error("invalid config: {name} = {value} ({reason})")]
    Config {
        /// The field.
        name: &'static str,
        /// The value that was passed, formatted.
        value: String,
        /// What the field requires.
        reason: &'static str,
    },
    /// A slice passed in has the wrong length.
    #[error("{field} has length {got}, expected {expected}")]
    Length {
        /// Which input (`obs`, `action`, `next_obs`, `td_errors`, ...).
        field: &'static str,
        /// Length required.
        expected: usize,
        /// Length passed.
        got: usize,
    },
    /// A value pushed into the buffer is NaN or infinite.
    #[error("{field}[{index}] is not finite ({value})")]
    NonFinite {
        /// Which input.
        field: &'static str,
        /// Position inside the input.
        index: usize,
        /// The value found.
        value: f32,
    },
    /// A depth pixel pushed into a [`FrameReplay`](crate::FrameReplay) is NaN or outside
    /// the normalized range [0, 1] that its 8-bit levels cover.
    #[error(
        "{field}[{index}] = {value} is a depth pixel outside [0, 1] (frames are stored as 8-bit levels of normalized depth)"
    )]
    PixelOutOfRange {
        /// `obs` or `next_obs`.
        field: &'static str,
        /// Position inside the observation.
        index: usize,
        /// The value found.
        value: f32,
    },
    /// A priority (or TD error) is NaN, infinite or negative.
    #[error("invalid priority {value} for item {index}: priorities must be finite and >= 0")]
    InvalidPriority {
        /// The slot (or batch row) it was meant for.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// A TD error passed to a priority update is NaN or infinite. Nothing was applied.
    #[error("non-finite TD error {value} at {at} {index}")]
    NonFiniteTdError {
        /// What `index` counts: `"batch row"` or `"slot"`.
        at: &'static str,
        /// The batch row or the slot.
        index: usize,
        /// The value found.
        value: f32,
    },
    /// A priority, given or computed from a TD error, is above the largest value a tree
    /// or buffer keeps, `f64::MAX / (2 · capacity)`: a larger one could make the sum of
    /// all priorities overflow to +∞. Nothing was applied.
    #[error(
        "priority {value} at {at} {index} is above the limit {limit} (f64::MAX / (2 * capacity), so that the total stays finite)"
    )]
    PriorityTooLarge {
        /// What `index` counts: `"batch row"`, `"slot"` or `"leaf"`.
        at: &'static str,
        /// The batch row, slot or leaf.
        index: usize,
        /// The priority.
        value: f64,
        /// The largest priority accepted.
        limit: f64,
    },
    /// A priority update got a batch that no `sample_into` has filled (a fresh
    /// [`Batch`](crate::Batch), or one whose last sample failed). Nothing was applied.
    #[error(
        "batch was never filled by sample_into (or its last sample failed), so it names no sampled rows"
    )]
    UnsampledBatch,
    /// A priority update got a batch sampled from another buffer. Slots and stamps of
    /// two buffers can agree by chance, so such an update is refused. Nothing was applied.
    #[error("batch was sampled from another buffer")]
    ForeignBatch,
    /// An index is outside the tree or the buffer.
    #[error("index {index} is out of range 0..{len}")]
    IndexOutOfRange {
        /// The index passed.
        index: usize,
        /// The number of valid indices.
        len: usize,
    },
    /// Sampling from a buffer that holds no transition.
    #[error("cannot sample from an empty buffer")]
    Empty,
    /// Every stored item has priority zero, so no item can be sampled.
    #[error("all {len} stored items have priority zero")]
    ZeroTotalPriority {
        /// Number of stored items.
        len: usize,
    },
    /// Sampling without replacement asks for more distinct items than are stored.
    #[error("batch of {batch} distinct items requested from a buffer holding {len}")]
    NotEnoughItems {
        /// Requested batch size.
        batch: usize,
        /// Stored items.
        len: usize,
    },
    /// The batch was allocated for other observation or action sizes.
    #[error("batch has obs_dim {batch_obs} and act_dim {batch_act}, buffer has {obs} and {act}")]
    BatchShape {
        /// Batch observation size.
        batch_obs: usize,
        /// Batch action size.
        batch_act: usize,
        /// Buffer observation size.
        obs: usize,
        /// Buffer action size.
        act: usize,
    },
    /// A byte dump could not be decoded.
    #[error("corrupt replay dump: {0}")]
    Corrupt(String),
}

pub(crate) fn config_err(
    name: &'static str,
    value: &impl ToString,
    reason: &'static str,
) -> ReplayError {
    ReplayError::Config {
        name,
        value: value.to_string(),
        reason,
    }
}
