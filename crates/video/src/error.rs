//! The error type of `fringecast-video`.

use fringecast_codec::CodecError;

/// Errors from video encoding and decoding, MP4 recordings, MPEG-TS segments and HLS
/// playlists.
///
/// Every message says what was expected. Readers of outside bytes return an error (never a
/// partial result) for truncated, corrupt or foreign input.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum VideoError {
    /// H.264 encoding/decoding, MP4/MPEG-TS/HLS containers (FFmpeg's message, or ours).
    #[error("video: {0}")]
    Video(String),
    /// The file carries no fringecast parameters at all.
    #[error("no fringecast codec parameters in this {container} (expected {where_}): not a fringecast recording")]
    MissingParams {
        container: &'static str,
        where_: &'static str,
    },
    /// The file carries parameters that are not ours, of another version, or malformed.
    #[error("foreign or malformed fringecast codec parameters: {0}")]
    ForeignParams(String),
    /// A size from the input exceeds a caller-given limit (checked before allocating).
    #[error("{what} is {value}, above the limit of {limit}")]
    TooLarge {
        what: &'static str,
        value: u64,
        limit: u64,
    },
    /// Sizes or kinds of pictures, images and parameters disagree.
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
    /// The frame codec's errors (layouts, parameters, containers).
    #[error(transparent)]
    Codec(#[from] CodecError),
}
