//! The live side of fringecast: a pipeline that runs a source (the virtual rig) through the
//! sensing path at its frame rate, and an HTTP server on top of it.
//!
//! This first version serves the live reconstruction as images (texture and a colour-coded
//! depth map) and statistics; the HLS/WebSocket 3D video stream builds on the same pipeline.

pub mod live;
pub mod server;

pub use live::{LiveConfig, LivePipeline, Snapshot};
pub use server::{router, serve};

/// Errors of the live pipeline and the server.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StreamError {
    #[error(transparent)]
    Sim(#[from] fringecast_sim::SimError),
    #[error(transparent)]
    Geometry(#[from] fringecast_geometry::GeometryError),
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        addr: String,
        #[source]
        source: std::io::Error,
    },
    #[error("server: {0}")]
    Server(#[source] std::io::Error),
    #[error("{0}")]
    Config(String),
}
