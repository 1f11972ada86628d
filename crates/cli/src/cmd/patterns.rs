//! `fringecast patterns`: projector images for a real rig.

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;

use fringecast_core::{FringeAxis, PatternGroup, PatternSet, PhaseShiftGroup};
use fringecast_io::{image, StagedDir};

#[derive(Debug, Parser)]
pub struct Args {
    /// Output folder: pat_KK.png in capture order and patterns.json (the pattern set for
    /// capture.json).
    #[arg(long)]
    out: PathBuf,
    /// Projector width in pixels.
    #[arg(long, default_value_t = 1140)]
    width: usize,
    /// Projector height in pixels.
    #[arg(long, default_value_t = 912)]
    height: usize,
    /// Fringe axis: x (vertical fringes, intensity varies along columns) or y.
    #[arg(long, default_value = "x")]
    axis: String,
    /// Fringe periods in projector pixels, in capture order.
    #[arg(long, value_delimiter = ',', default_values_t = vec![36.0, 380.0])]
    periods: Vec<f64>,
    /// Phase steps per period.
    #[arg(long, default_value_t = 3)]
    steps: usize,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
}

pub fn run(a: Args) -> Result<()> {
    let axis = match a.axis.as_str() {
        "x" => FringeAxis::X,
        "y" => FringeAxis::Y,
        other => anyhow::bail!("--axis is {other:?}, expected x or y"),
    };
    let set = PatternSet {
        projector_width: a.width,
        projector_height: a.height,
        projector_pixels: Default::default(),
        groups: a
            .periods
            .iter()
            .map(|&t| PatternGroup::PhaseShift(PhaseShiftGroup::new(axis, t, a.steps)))
            .collect(),
    };
    set.validate()?;
    let imgs = fringecast_phase::pattern::render_set(&set)?;
    let out = StagedDir::new(&a.out, a.force)?;
    for (k, img) in imgs.iter().enumerate() {
        image::write_grey8(&out.join(format!("pat_{k:02}.png")), img)?;
    }
    fringecast_io::output::write_file(
        &out.join("patterns.json"),
        serde_json::to_string_pretty(&set)?.as_bytes(),
    )?;
    let path = out.commit()?;
    tracing::info!(
        "wrote {} patterns ({}×{}) to {}",
        imgs.len(),
        a.width,
        a.height,
        path.display()
    );
    Ok(())
}
