//! The live side of fringecast: sources of fringe captures behind [`CaptureSource`], the
//! per-stream pipeline of named stages (capture → sense: absolute phase and frame encoding →
//! video: video encoding and delivery) on their own threads with bounded queues, the stream's
//! state (live, stalled, down: [`state`]), and the HTTP/WebSocket/HLS server. The wire protocol is specified in
//! `docs/streaming.md` at the repository root and in [`protocol`].
//!
//! A slow or stalled client never slows the pipeline: every client reads from a bounded
//! broadcast ring; a client that falls behind loses access units, is told how many, and
//! resumes at the next key frame.

pub mod capture;
pub mod hub;
pub mod pipeline;
pub mod protocol;
pub mod publish;
pub mod replay;
pub mod server;
pub mod soak;
pub mod source;
pub mod state;
pub mod video;
pub mod web;

pub use capture::{CaptureEvent, CaptureImages, CaptureSource, Pacer, SourceInfo};
pub use hub::{HlsFormat, Hub, Metrics};
pub use pipeline::{Stream, StreamConfig};
pub use server::{router, self_signed_names, serve, serve_on, ServerConfig, TlsIdentity};
pub use source::{Capture, Source, SourceSpec};
pub use state::StreamState;
pub use video::HlsOptions;

/// Errors of sources, pipelines and the server.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StreamError {
    #[error(transparent)]
    Sim(#[from] fringecast_sim::SimError),
    #[error(transparent)]
    Geometry(#[from] fringecast_geometry::GeometryError),
    #[error(transparent)]
    Codec(#[from] fringecast_codec::CodecError),
    #[error(transparent)]
    Video(#[from] fringecast_video::VideoError),
    #[error(transparent)]
    Io(#[from] fringecast_io::IoError),
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        addr: String,
        #[source]
        source: std::io::Error,
    },
    #[error("server: {0}")]
    Server(#[source] std::io::Error),
    /// A TLS certificate or key file that cannot be read.
    /// (The I/O error is in the message, not a `source`, so that it is printed once.)
    #[error("cannot read the TLS {what} file {}: {error}", path.display())]
    TlsFile {
        path: std::path::PathBuf,
        what: &'static str,
        error: std::io::Error,
    },
    /// A TLS file that does not hold what it should.
    #[error("{}: expected {expected}, found {found}", path.display())]
    TlsPem {
        path: std::path::PathBuf,
        expected: &'static str,
        found: String,
    },
    /// A private key that is not the certificate's.
    #[error(
        "the TLS private key {} does not belong to the certificate {} (expected the key whose public key the certificate carries)",
        key.display(),
        cert.display()
    )]
    TlsKeyMismatch {
        cert: std::path::PathBuf,
        key: std::path::PathBuf,
    },
    #[error("TLS: {0}")]
    Tls(String),
    #[error("{0}")]
    Config(String),
    /// A capture source reported [`CaptureEvent::End`].
    #[error("the source has no more frames")]
    SourceEnded,
}
