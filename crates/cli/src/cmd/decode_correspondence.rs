//! `fringecast decode-correspondence`: capture folder → camera → projector maps.
//!
//! Writes, per frame `NNNNNN`:
//!
//! * `frame_NNNNNN_correspondence.npy` — `H×W×2` float32: projector `x`, `y` (pixels, centre of
//!   the projector's top-left pixel at `(0, 0)`) per camera pixel, `NaN` where undecoded or
//!   where the set does not encode that axis;
//! * `frame_NNNNNN_correspondence.png` — visualisation: red = `x / projector width`, green =
//!   `y / projector height`, blue = 128 where decoded, black where not;
//! * `frame_NNNNNN_mod256.png` — the convention of kamino410/phase-shifting's `vizualized.png`
//!   (blue = `x mod 256`, green = `y mod 256`, red = 128 where decoded), for side-by-side checks;
//!
//! and `summary.json`: per frame and axis the decoded pixel count, coverage (decoded / all
//! camera pixels) and the pixels each mask test removed.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_io::{npy, FrameSlices, StagedDir};
use fringecast_phase::correspondence::{Correspondence, Decoder};

use crate::common::{CaptureArgs, DecodeThresholdArgs};

#[derive(Debug, Parser)]
pub struct Args {
    #[command(flatten)]
    capture: CaptureArgs,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    thresholds: DecodeThresholdArgs,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
    /// Write the phase-error table of frame 0 to FILE (docs/phase-lut.md): decode a flat
    /// board (or any scene spanning many fringes) with `--phase-correction self` and reuse the
    /// table with `--phase-correction FILE` (the first coded axis's table, x before y).
    #[arg(long, value_name = "FILE")]
    write_phase_table: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let cap = a.capture.open()?;
    let m = cap.manifest.clone();
    let comp = a
        .thresholds
        .decoder
        .compensation(m.phase_correction.as_deref(), &cap.root)?;
    let cfg = a.thresholds.decode_config(m.bit_depth, comp)?;
    let mut dec = Decoder::new(&m.patterns, m.width, m.height, cfg).with_context(|| {
        format!(
            "the pattern set of {} gives no absolute projector coordinate",
            a.capture.dir.display()
        )
    })?;
    cap.check_files()?;
    let out = StagedDir::new(&a.out, a.force)?;
    let mut bufs = cap.frame_buffers();
    let (pw, ph) = (m.patterns.projector_width, m.patterns.projector_height);
    let mut corr = Correspondence::default();
    let mut frames = Vec::new();
    let pb = crate::progress::bar(m.frames as u64, "decode");
    for i in 0..m.frames {
        cap.read_frame(i, &mut bufs)?;
        match bufs.as_slices() {
            FrameSlices::U8(s) => dec.decode(&s, &mut corr),
            FrameSlices::U16(s) => dec.decode(&s, &mut corr),
        }
        .with_context(|| format!("frame {i}"))?;
        for w in &corr.warnings {
            tracing::warn!("frame {i}: {w}");
        }
        if i == 0 {
            if let Some(path) = &a.write_phase_table {
                let lut = corr.phase_luts.iter().flatten().next().with_context(|| {
                    format!(
                        "--write-phase-table {}: frame 0 gave no phase table (decode with \
                         --phase-correction self a capture spanning many fringes; the table \
                         needs at least 50 modulated pixels per bin in every bin)",
                        path.display()
                    )
                })?;
                crate::common::write_staged_file(path, lut.to_text().as_bytes(), true)?;
                tracing::info!(
                    "wrote the phase table ({} bins, largest correction {:.4} rad) to {}",
                    lut.table().len() - 1,
                    lut.max_correction(),
                    path.display()
                );
            }
        }
        let np = m.width * m.height;
        let mut xy = vec![f32::NAN; 2 * np];
        for p in 0..np {
            if let Some(x) = &corr.x {
                xy[2 * p] = x[p];
            }
            if let Some(y) = &corr.y {
                xy[2 * p + 1] = y[p];
            }
        }
        npy::write_f32(
            &out.join(format!("frame_{i:06}_correspondence.npy")),
            m.width,
            m.height,
            2,
            &xy,
        )?;
        let (viz, viz256) = visualise(&xy, pw, ph);
        fringecast_io::image::write_rgb8(
            &out.join(format!("frame_{i:06}_correspondence.png")),
            m.width,
            m.height,
            &viz,
        )?;
        fringecast_io::image::write_rgb8(
            &out.join(format!("frame_{i:06}_mod256.png")),
            m.width,
            m.height,
            &viz256,
        )?;
        let both = (0..np)
            .filter(|&p| {
                corr.x.as_ref().is_none_or(|x| x[p].is_finite())
                    && corr.y.as_ref().is_none_or(|y| y[p].is_finite())
            })
            .count();
        let axis = |s: &Option<fringecast_phase::correspondence::DecodeStats>| {
            s.map(|s| {
                serde_json::json!({
                    "decoded": s.decoded,
                    "coverage": s.decoded as f64 / np as f64,
                    "removed": {
                        "low_modulation": s.low_modulation,
                        "saturated": s.saturated,
                        "low_white_black_contrast": s.low_contrast,
                        "unreliable_code": s.unreliable_code,
                        "inconsistent_levels": s.inconsistent,
                    },
                    "jump_fixed": s.jump_fixed,
                    "order_fixed": s.order_fixed,
                    "code_edges": s.code_edges,
                    "code_edges_mismatched": s.code_edges_mismatched,
                    "code_edges_displaced": s.code_edges_displaced,
                })
            })
        };
        tracing::info!(
            "frame {i}: {:.1}% of camera pixels decoded ({} of {np})",
            100.0 * both as f64 / np as f64,
            both
        );
        frames.push(serde_json::json!({
            "frame": i,
            "pixels": np,
            "decoded_all_axes": both,
            "coverage": both as f64 / np as f64,
            "x": axis(&corr.stats[0]),
            "y": axis(&corr.stats[1]),
            "warnings": corr.warnings.iter().map(|w| w.message.clone()).collect::<Vec<_>>(),
        }));
        pb.inc(1);
    }
    pb.finish_and_clear();
    let summary = serde_json::json!({
        "capture": a.capture.dir,
        "projector": [pw, ph],
        "camera": [m.width, m.height],
        "axes": dec.axes().iter().map(|a| format!("{a:?}").to_lowercase()).collect::<Vec<_>>(),
        "frames": frames,
    });
    fringecast_io::output::write_file(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    let path = out.commit()?;
    tracing::info!("wrote correspondences into {}", path.display());
    Ok(())
}

/// The two visualisations of an interleaved x, y map.
fn visualise(xy: &[f32], pw: usize, ph: usize) -> (Vec<u8>, Vec<u8>) {
    let n = xy.len() / 2;
    let mut a = vec![0u8; 3 * n];
    let mut b = vec![0u8; 3 * n];
    for p in 0..n {
        let (x, y) = (xy[2 * p], xy[2 * p + 1]);
        if !(x.is_finite() || y.is_finite()) {
            continue;
        }
        let q = |v: f32, ext: usize| {
            if v.is_finite() {
                (255.0 * v / (ext.max(2) - 1) as f32)
                    .round()
                    .clamp(0.0, 255.0) as u8
            } else {
                0
            }
        };
        let m = |v: f32| {
            if v.is_finite() {
                v.max(0.0) as u32 as u8
            } else {
                0
            }
        };
        a[3 * p] = q(x, pw);
        a[3 * p + 1] = q(y, ph);
        a[3 * p + 2] = 128;
        b[3 * p] = 128;
        b[3 * p + 1] = m(y);
        b[3 * p + 2] = m(x);
    }
    (a, b)
}
