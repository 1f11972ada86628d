//! The rig crate's error type.

use thiserror::Error;

/// Everything that can go wrong driving live hardware. Messages name the device and what was
/// expected.
#[derive(Debug, Error)]
pub enum RigError {
    /// A rig file or option is invalid.
    #[error("{0}")]
    Config(String),
    /// No camera or display with the given name or id.
    #[error("{device}: not found ({detail})")]
    NotFound { device: String, detail: String },
    /// The device delivered something other than what was configured.
    #[error("{device}: {detail}")]
    Unexpected { device: String, detail: String },
    /// No frame arrived in time.
    #[error("{device}: no frame within {waited_ms} ms (expected one per trigger)")]
    Timeout { device: String, waited_ms: u64 },
    /// The device went away mid-stream (unplugged, process gone, network lost).
    #[error("{device}: disconnected: {detail}")]
    Disconnected { device: String, detail: String },
    /// The display cannot show what was asked (size, window system).
    #[error("display: {0}")]
    Display(String),
    /// A pattern sequence failed its synchronisation checks.
    #[error("sequence {sequence}: {detail}")]
    Slip { sequence: u64, detail: String },
    /// Errors of the lower crates.
    #[error(transparent)]
    Core(#[from] fringecast_core::CoreError),
    #[error(transparent)]
    Phase(#[from] fringecast_phase::PhaseError),
    #[error(transparent)]
    Files(#[from] fringecast_io::IoError),
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}
