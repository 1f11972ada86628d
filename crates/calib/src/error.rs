//! The error type of `fringecast-calib`.

use fringecast_core::CoreError;
use fringecast_phase::PhaseError;

/// Errors from calibration, decoding and calibration-file conversion.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum CalibError {
    /// Fewer usable board views than the solver needs; `reasons` lists why each rejected view
    /// was rejected.
    #[error("only {usable} usable board view(s), expected at least {required}{reasons}")]
    TooFewViews {
        usable: usize,
        required: usize,
        reasons: String,
    },
    /// The board was found in none of the views.
    #[error("the {cols}×{rows} board was not found in any of the {views} view(s) (expected a checkerboard with {cols}×{rows} inner corners, fully visible and evenly lit)")]
    BoardNeverFound {
        views: usize,
        cols: usize,
        rows: usize,
    },
    /// An image's size differs from the others.
    #[error("view {view}, image {image}: size {actual_w}×{actual_h}, expected {expected_w}×{expected_h} like the first image")]
    ImageSize {
        view: String,
        image: usize,
        expected_w: usize,
        expected_h: usize,
        actual_w: usize,
        actual_h: usize,
    },
    /// A view has the wrong number of images for the pattern set.
    #[error(
        "view {view} has {actual} fringe image(s), expected {expected} (the pattern set's count)"
    )]
    ImageCount {
        view: String,
        expected: usize,
        actual: usize,
    },
    /// The pattern set cannot give absolute phase without a calibration.
    #[error("calibration patterns: {0}")]
    Patterns(String),
    /// A board description is impossible.
    #[error("board: {0}")]
    Board(String),
    /// An option is out of range.
    #[error("{what} is {value}, expected {expected}")]
    Option {
        what: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// An OpenCV call failed.
    #[error("OpenCV {call}: {message}")]
    OpenCv { call: &'static str, message: String },
    /// An OpenCV FileStorage (YAML/XML) calibration could not be read.
    #[error("OpenCV calibration file: {0}")]
    Yaml(String),
    /// A calibration file could not be read (missing, too large, not text, not valid JSON).
    #[error("{0}")]
    File(String),
    /// A plain-text calibration part (matrix, distortion, pose) could not be imported.
    #[error("live capture: {0}")]
    Live(String),

    #[error("calibration import: {0}")]
    Import(String),
    /// The estimated or imported calibration is not physically valid.
    #[error("calibration result is invalid: {0}")]
    Invalid(#[from] CoreError),
    #[error(transparent)]
    Phase(#[from] PhaseError),
}

/// Attach the OpenCV function name to an OpenCV error.
pub(crate) fn cv(call: &'static str) -> impl FnOnce(opencv::Error) -> CalibError {
    move |e| CalibError::OpenCv {
        call,
        message: e.message,
    }
}
