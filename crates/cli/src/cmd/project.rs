//! `fringecast project`: show the rig's projector window, holding a still (white to focus,
//! black, one pattern) or cycling the pattern sequence, until Ctrl-C or Escape/Q on the window.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_rig::projector::{run_project, ProjectMode};
use fringecast_rig::{RigFile, Still};

#[derive(Debug, Parser)]
pub struct Args {
    /// The rig file (docs/rig-file.md).
    #[arg(long)]
    rig: PathBuf,
    /// Hold one image: white, black or a pattern index (0, 1, …). Default: white.
    #[arg(long)]
    still: Option<Still>,
    /// Show the pattern sequence again and again instead.
    #[arg(long)]
    cycle: bool,
}

pub fn run(a: Args) -> Result<()> {
    let rig = RigFile::load(&a.rig)?;
    let mode = ProjectMode::from_args(a.still, a.cycle)?;
    let stop = crate::serving::stop_on_signal()?;
    run_project(&rig.projector, &rig.patterns, mode, &stop)
        .with_context(|| format!("projecting for {}", a.rig.display()))?;
    Ok(())
}
