//! `fringecast serve`: live 3D video streams over HTTP, WebSocket and HLS.

use anyhow::Result;

pub use crate::common::ServeArgs as Args;

pub fn run(a: Args) -> Result<()> {
    crate::common::serve(a)
}
