//! `fringecast serve`: live 3D video streams over HTTP, WebSocket and HLS.

use anyhow::Result;

pub use crate::serving::ServeArgs as Args;

pub fn run(a: Args) -> Result<()> {
    crate::serving::serve(a)
}
