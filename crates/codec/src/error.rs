//! The error type of `fringecast-codec`.

use fringecast_core::CoreError;
use fringecast_geometry::GeometryError;
use fringecast_phase::PhaseError;

/// Errors from encoding, decoding, containers, OBJ export and metrics.
///
/// Every message says what was expected. Decoding functions return an error (never a partial
/// result) for truncated, corrupt or foreign input.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum CodecError {
    /// The bytes are neither a PNG nor a JPEG.
    #[error("unrecognised image data (first bytes {head:02x?}): expected a PNG or JPEG fringecast frame")]
    UnknownContainer { head: Vec<u8> },
    /// The PNG could not be read (truncated, bad checksum, unsupported feature …).
    #[error("PNG: {0}")]
    Png(String),
    /// The JPEG could not be read or written.
    #[error("JPEG: {0}")]
    Jpeg(String),
    /// The image carries no fringecast parameters at all.
    #[error("no fringecast codec parameters in this {container} (expected {where_}): not a fringecast frame")]
    MissingParams {
        container: &'static str,
        where_: &'static str,
    },
    /// The image carries parameters that are not ours, of another version, or malformed.
    #[error("foreign or malformed fringecast codec parameters: {0}")]
    ForeignParams(String),
    /// The stored checksum does not match the data.
    #[error("{container} checksum mismatch (stored {stored:08x}, computed {computed:08x}): the file is truncated or corrupted")]
    Checksum {
        container: &'static str,
        stored: u32,
        computed: u32,
    },
    /// A size from the input exceeds a caller-given limit (checked before allocating).
    #[error("{what} is {value}, above the limit of {limit}")]
    TooLarge {
        what: &'static str,
        value: u64,
        limit: u64,
    },
    /// The calibration given to the decoder is not the one the frame was encoded with.
    #[error("calibration mismatch: the frame was encoded with calibration {expected}, the one given is {actual}")]
    CalibrationMismatch { expected: String, actual: String },
    /// The frame carries no calibration and none was given.
    #[error("the frame carries no calibration and none was given: pass the calibration it was encoded with")]
    NoCalibration,
    /// Sizes or kinds of buffers, images and parameters disagree.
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
    /// A container specification string could not be parsed.
    #[error("unknown codec {0:?}: expected png, jpeg:Q (Q = 1..=100) or jpeg:Q:420 / jpeg:Q:444")]
    ContainerName(String),
    /// A video codec run through [`crate::eval::VideoCodec`] failed (its message).
    #[error("video: {0}")]
    Video(String),
    #[error(transparent)]
    Geometry(#[from] GeometryError),
    #[error(transparent)]
    Phase(#[from] PhaseError),
    #[error(transparent)]
    Core(#[from] CoreError),
}

pub(crate) fn check_len(
    what: &'static str,
    expected: usize,
    actual: usize,
) -> Result<(), CodecError> {
    if expected == actual {
        Ok(())
    } else {
        Err(CodecError::Mismatch {
            what,
            expected: expected.to_string(),
            actual: actual.to_string(),
        })
    }
}
