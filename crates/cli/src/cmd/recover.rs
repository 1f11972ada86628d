//! `fringecast recover FILE [--repair]`: read a fragmented-MP4 recording that may have been
//! cut at any byte (a crash, a full disk) and report what it holds: complete fragments,
//! frames, the good length and the torn tail. With `--repair`, cut the torn tail off.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_video::Fmp4Limits;

#[derive(Debug, Parser)]
pub struct Args {
    /// The recording (from `serve --record`).
    pub input: PathBuf,
    /// Truncate the file to its last complete fragment.
    #[arg(long)]
    pub repair: bool,
}

pub fn run(a: Args) -> Result<()> {
    let limits = Fmp4Limits::default();
    let name = a.input.display().to_string();
    let r = if a.repair {
        fringecast_video::fmp4::repair(&a.input, &limits)
    } else {
        fringecast_video::recover(&a.input, &limits)
    }
    .with_context(|| format!("{name}: nothing recoverable"))?;
    let keys = r.access_units.iter().filter(|u| u.key).count();
    println!(
        "{name}: {} complete fragment(s), {} frame(s) ({keys} key), {} good byte(s), torn tail \
         {} byte(s){}",
        r.complete_fragments,
        r.access_units.len(),
        r.good_bytes,
        r.torn_tail_bytes,
        match &r.tail {
            Some(why) => format!(" ({why})"),
            None => String::new(),
        }
    );
    println!(
        "header: {}",
        if r.header.is_some() {
            "present (frame parameters and calibration)"
        } else {
            "absent"
        }
    );
    if r.torn_tail_bytes > 0 {
        if a.repair {
            println!("repaired: {name} now ends at byte {}", r.good_bytes);
        } else {
            println!(
                "(run with --repair to cut the torn tail off; `decode` reads the file as it is)"
            );
        }
    }
    Ok(())
}
