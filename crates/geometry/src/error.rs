//! The error type of `fringecast-geometry`.

use fringecast_core::CoreError;
use fringecast_phase::PhaseError;

/// Errors from building maps or reconstructing frames.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum GeometryError {
    #[error("invalid calibration: {0}")]
    Calibration(#[from] CoreError),
    #[error(transparent)]
    Phase(#[from] PhaseError),
    /// Lens distortion cannot be inverted at a pixel.
    #[error("camera lens distortion cannot be inverted at pixel ({u}, {v})")]
    Undistort { u: usize, v: usize },
    /// The geometry cannot separate depths along some camera rays.
    #[error("degenerate geometry: {0}")]
    Degenerate(String),
    /// The pattern set is not one this reconstructor handles.
    #[error("unsupported pattern set: {0}")]
    Patterns(String),
    /// Sizes of calibration, patterns and images disagree.
    #[error("{what} is {actual}, expected {expected}")]
    Mismatch {
        what: &'static str,
        expected: String,
        actual: String,
    },
    /// A parameter is out of range.
    #[error("{what} is {value}, expected {expected}")]
    Parameter {
        what: &'static str,
        value: f64,
        expected: &'static str,
    },
}
