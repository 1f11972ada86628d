//! `fringecast capture`: a live rig (docs/live-rig.md) → a capture folder like the virtual
//! rig's (`fringecast_rig::capture`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_rig::capture::{capture_folder, stats_line, CaptureOptions};

#[derive(Debug, Parser)]
pub struct Args {
    /// The rig file (docs/rig-file.md).
    #[arg(long)]
    rig: PathBuf,
    /// Good 3D frames (pattern sequences) to write.
    #[arg(long)]
    frames: usize,
    /// Output capture folder.
    #[arg(long)]
    out: PathBuf,
    /// Most sequences to try, good or not (default: 2 × frames + 20).
    #[arg(long)]
    max_attempts: Option<usize>,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
}

pub fn run(a: Args) -> Result<()> {
    anyhow::ensure!(a.frames > 0, "--frames 0: expected at least one frame");
    let stop = crate::serving::stop_on_signal()?;
    let pb = crate::progress::bar(a.frames as u64, "capture");
    let opts = CaptureOptions {
        frames: a.frames,
        max_attempts: a.max_attempts,
        replace: a.force,
    };
    let s = capture_folder(&a.rig, &a.out, &opts, &stop, &mut |n| {
        pb.set_position(n as u64)
    })
    .with_context(|| format!("capturing with {}", a.rig.display()))?;
    pb.finish_and_clear();
    println!(
        "wrote {} frames into {} at {:.2} 3D frames/s ({})",
        s.frames,
        s.path.display(),
        s.frame_rate,
        stats_line(&s.stats)
    );
    Ok(())
}
