//! The error type of `fringecast-phase`.

/// Errors from the phase kernels.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum PhaseError {
    /// Input and output buffers disagree in length.
    #[error("{what}: buffer has {actual} pixels, expected {expected}")]
    Length {
        what: &'static str,
        expected: usize,
        actual: usize,
    },
    /// The wrong number of images for a group.
    #[error("expected {expected} images for the phase-shift group, got {actual}")]
    ImageCount { expected: usize, actual: usize },
    /// A parameter is out of its range.
    #[error("{what} is {value}, expected {expected}")]
    Parameter {
        what: &'static str,
        value: f64,
        expected: &'static str,
    },
    /// The capture disagrees with its manifest (the message names the likely field).
    #[error("{0}")]
    Manifest(String),
    /// A pattern set error from `fringecast-core`.
    #[error(transparent)]
    Core(#[from] fringecast_core::CoreError),
}

pub(crate) fn check_len(
    what: &'static str,
    expected: usize,
    actual: usize,
) -> Result<(), PhaseError> {
    if expected == actual {
        Ok(())
    } else {
        Err(PhaseError::Length {
            what,
            expected,
            actual,
        })
    }
}
