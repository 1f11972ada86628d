//! The error type of `fringecast-sim`.

/// Errors from the virtual rig.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum SimError {
    #[error(transparent)]
    Core(#[from] fringecast_core::CoreError),
    /// An unknown scene name.
    #[error("unknown scene {0:?} (expected one of: {1})")]
    UnknownScene(String, &'static str),
    /// A render option is out of range.
    #[error("{what} is {value}, expected {expected}")]
    Option {
        what: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// Lens distortion cannot be inverted at a camera pixel.
    #[error("camera lens distortion cannot be inverted at pixel ({0}, {1})")]
    Undistort(usize, usize),
}
