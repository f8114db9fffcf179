//! The crate's error type.

/// Everything that can go wrong when building primitives, cameras and scenes, or when
/// rendering into a caller's buffer. Nothing in this crate panics on user input.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RaycastError {
    /// A coordinate, length or angle was NaN or infinite.
    #[error("{what} must be finite, got {value}")]
    NonFinite {
        /// Which input was bad.
        what: &'static str,
        /// The offending value (the first non-finite component).
        value: f64,
    },
    /// A direction or normal vector had zero length (or too small to normalize).
    #[error("{what} must be a non-zero vector, got length {length}")]
    ZeroVector {
        /// Which vector.
        what: &'static str,
        /// Its length.
        length: f64,
    },
    /// A radius, extent, range or length was negative (or zero where zero is not allowed).
    #[error("{what} must be {requirement}, got {value}")]
    OutOfRange {
        /// Which input.
        what: &'static str,
        /// What it must be, e.g. ">= 0" or "in (0, 180) degrees".
        requirement: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A box's minimum corner exceeded its maximum corner on some axis.
    #[error("box min must be <= max on every axis, axis {axis}: min {min} > max {max}")]
    InvertedBox {
        /// Axis index (0 = x, 1 = y, 2 = z).
        axis: usize,
        /// The minimum coordinate.
        min: f64,
        /// The maximum coordinate.
        max: f64,
    },
    /// A camera was asked for zero pixels or an absurd resolution.
    #[error("camera resolution must be between 1x1 and 16384x16384, got {width}x{height}")]
    BadResolution {
        /// Requested width.
        width: usize,
        /// Requested height.
        height: usize,
    },
    /// The output buffer does not have the expected number of elements.
    #[error("output buffer has {got} elements, expected {expected}")]
    BufferSize {
        /// Elements required.
        expected: usize,
        /// Elements given.
        got: usize,
    },
    /// A primitive index does not exist in the scene.
    #[error("primitive index {index} out of range for a scene of {len} primitives")]
    NoSuchPrimitive {
        /// The index asked for.
        index: usize,
        /// The number of primitives.
        len: usize,
    },
    /// Writing an image failed.
    #[error("image write failed: {0}")]
    Io(#[from] std::io::Error),
}

/// Checks that every component is finite.
pub(crate) fn finite(what: &'static str, values: &[f64]) -> Result<(), RaycastError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(RaycastError::NonFinite { what, value }),
        None => Ok(()),
    }
}

/// Checks `value >= 0` and finite.
pub(crate) fn non_negative(what: &'static str, value: f64) -> Result<(), RaycastError> {
    finite(what, &[value])?;
    if value < 0.0 {
        return Err(RaycastError::OutOfRange {
            what,
            requirement: ">= 0",
            value,
        });
    }
    Ok(())
}
