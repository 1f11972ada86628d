//! `fringecast reconstruct`: capture folder → PLY (+ NPY, texture) per frame.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_core::Calibration;
use fringecast_geometry::{Frame3d, FrameStats, Sensor, SensorConfig};
use fringecast_io::image::{read_capture, GreyImage};
use fringecast_io::{npy, ply, CaptureFolder, StagedDir};

#[derive(Debug, Parser)]
pub struct Args {
    /// Capture folder (with capture.json, or described by --manifest).
    dir: PathBuf,
    /// The manifest (default: DIR/capture.json), for folders made by other tools.
    #[arg(long)]
    manifest: Option<PathBuf>,
    /// Calibration file: JSON (rig.json, calibration.json) or OpenCV YAML/XML (default:
    /// DIR/rig.json).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Also write frame_NNNNNN_xyz.npy (H×W×3 float32 mm, NaN where invalid).
    #[arg(long)]
    xyz: bool,
    /// The Φmin plane depth in mm (default: the calibration's depth_range.z_min).
    #[arg(long)]
    z_min: Option<f64>,
    /// Smallest fringe amplitude (DN) for a valid pixel.
    #[arg(long)]
    min_amplitude: Option<f32>,
    /// Smallest data modulation I''/I' for a valid pixel.
    #[arg(long)]
    min_modulation: Option<f32>,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
}

/// Load a calibration for a capture: `--calib FILE`, else `DIR/rig.json`.
pub fn load_calibration(dir: &Path, calib: Option<&Path>) -> Result<(PathBuf, Calibration)> {
    let path = match calib {
        Some(p) => p.to_path_buf(),
        None => {
            let p = dir.join("rig.json");
            anyhow::ensure!(
                p.is_file(),
                "{} has no rig.json: pass the rig's calibration with --calib FILE",
                dir.display()
            );
            p
        }
    };
    let c = super::calibrate::read_any_calibration(&path)?;
    Ok((path, c))
}

/// Read image `k` of frame `i` as the capture's sample type, into one of two buffers.
pub(crate) enum Buffers {
    U8(Vec<Vec<u8>>),
    U16(Vec<Vec<u16>>),
}

pub(crate) fn read_frame(cap: &CaptureFolder, i: usize, bufs: &mut Buffers) -> Result<()> {
    let m = &cap.manifest;
    for k in 0..m.images_per_frame() {
        let p = cap.image_path(i, k);
        let img = read_capture(&p, Some((m.width, m.height)), m.color)?;
        match (img, &mut *bufs) {
            (GreyImage::U8(im), Buffers::U8(b)) => b[k] = im.into_vec(),
            (GreyImage::U16(im), Buffers::U16(b)) => b[k] = im.into_vec(),
            (im, _) => anyhow::bail!(
                "{}: {}-bit image, but capture.json says bit_depth {}",
                p.display(),
                im.bit_depth(),
                m.bit_depth
            ),
        }
    }
    Ok(())
}

pub fn run(a: Args) -> Result<()> {
    let cap = super::correspondence::open_capture(&a.dir, a.manifest.as_deref())?;
    let m = cap.manifest.clone();
    let (calib_path, calib) = load_calibration(&a.dir, a.calib.as_deref())?;
    let mut cfg = SensorConfig {
        z_min: a.z_min,
        saturation: if m.bit_depth == 16 { 65535.0 } else { 255.0 },
        ..Default::default()
    };
    if m.bit_depth == 16 {
        cfg.min_amplitude *= 257.0;
    }
    if let Some(v) = a.min_amplitude {
        cfg.min_amplitude = v;
    }
    if let Some(v) = a.min_modulation {
        cfg.min_modulation = v;
    }
    let mut rec =
        Sensor::new(&calib, &m.patterns, m.width, m.height, m.bayer, cfg).with_context(|| {
            format!(
                "calibration {} does not fit capture {}",
                calib_path.display(),
                a.dir.display()
            )
        })?;
    cap.check_files()?;
    let range = match &rec {
        Sensor::TwoFrequency(r) => {
            let range = r.depth_range();
            tracing::info!(
                "usable depth range: z_min {:.1} mm to z_max {:.1} mm (every pixel; {:.1} mm at the image centre)",
                range.z_min,
                range.z_max_guaranteed,
                range.z_max_centre
            );
            Some(range)
        }
        Sensor::Absolute(r) => {
            tracing::info!(
                "absolute coding: triangulating projector {:?} decoded without the depth-range constraint",
                r.axis()
            );
            None
        }
    };

    let out = StagedDir::new(&a.out, a.force)?;
    let n = m.images_per_frame();
    let mut bufs = if m.bit_depth == 16 {
        Buffers::U16(vec![Vec::new(); n])
    } else {
        Buffers::U8(vec![Vec::new(); n])
    };
    let mut frame = Frame3d::new(m.width, m.height);
    let mut stats: Vec<FrameStats> = Vec::with_capacity(m.frames);
    let pb = crate::progress::bar(m.frames as u64, "reconstruct");
    for i in 0..m.frames {
        read_frame(&cap, i, &mut bufs)?;
        let s = match &bufs {
            Buffers::U8(b) => {
                let refs: Vec<&[u8]> = b.iter().map(Vec::as_slice).collect();
                rec.process(&refs, &mut frame)?
            }
            Buffers::U16(b) => {
                let refs: Vec<&[u16]> = b.iter().map(Vec::as_slice).collect();
                rec.process(&refs, &mut frame)?
            }
        };
        if let Some(range) = range.filter(|_| s.valid > 0 && s.near_limit * 200 > s.valid) {
            tracing::warn!(
                "frame {i}: {} of {} valid pixels lie within 2% of the depth-range limits ({:.0}–{:.0} mm): \
                 surfaces outside the range come back off by whole fringe periods; move the object or set --z-min",
                s.near_limit,
                s.valid,
                range.z_min,
                range.z_max_guaranteed
            );
        }
        ply::write_ply(
            &out.join(format!("frame_{i:06}.ply")),
            &frame.xyz,
            &frame.texture,
        )?;
        fringecast_io::image::write_rgb8(
            &out.join(format!("frame_{i:06}_texture.png")),
            m.width,
            m.height,
            &frame.texture,
        )?;
        if a.xyz {
            npy::write_xyz(
                &out.join(format!("frame_{i:06}_xyz.npy")),
                m.width,
                m.height,
                &frame.xyz,
            )?;
        }
        stats.push(s);
        pb.inc(1);
    }
    pb.finish_and_clear();
    let summary = serde_json::json!({
        "capture": a.dir,
        "calibration": calib_path,
        "frames": m.frames,
        "depth_range_mm": range.map(|range| serde_json::json!({
            "z_min": range.z_min,
            "z_max_guaranteed": range.z_max_guaranteed,
            "z_max_centre": range.z_max_centre,
        })),
        "per_frame": stats.iter().map(|s| serde_json::json!({
            "valid": s.valid, "near_limit": s.near_limit, "jump_fixed": s.jump_fixed,
        })).collect::<Vec<_>>(),
    });
    fringecast_io::output::write_file(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    let path = out.commit()?;
    let valid: usize = stats.iter().map(|s| s.valid).sum();
    tracing::info!(
        "reconstructed {} frame(s) into {} ({:.1}% of pixels valid)",
        m.frames,
        path.display(),
        100.0 * valid as f64 / (m.frames * m.width * m.height) as f64
    );
    Ok(())
}
