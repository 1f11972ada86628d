//! The error type of `fringecast-core`.

/// Errors from constructing or validating core types.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum CoreError {
    /// A buffer does not hold `width · height` elements.
    #[error("image buffer has {actual} elements, expected {width}×{height} = {expected}")]
    BufferSize {
        width: usize,
        height: usize,
        expected: usize,
        actual: usize,
    },
    /// Image dimensions are zero or too large.
    #[error("image size {width}×{height} is invalid (expected 1..={max} on each side)")]
    ImageSize {
        width: usize,
        height: usize,
        max: usize,
    },
    /// A model parameter is outside its physically possible range.
    #[error("{what} is {value}, expected {expected}")]
    Parameter {
        what: String,
        value: f64,
        expected: &'static str,
    },
    /// A pattern set is malformed.
    #[error("pattern set: {0}")]
    Pattern(String),
    /// An unknown Bayer layout name.
    #[error("unknown Bayer layout {0:?} (expected one of rggb, bggr, grbg, gbrg, or none)")]
    BayerName(String),
}
