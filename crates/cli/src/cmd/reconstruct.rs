//! `fringecast reconstruct`: capture folder → PLY (+ NPY, texture) per frame.

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;

use fringecast_core::FringeAxis;
use fringecast_geometry::{FrameStats, Sensor};
use fringecast_io::StagedDir;

use crate::common::{CaptureArgs, SensedCapture, SensingArgs};

#[derive(Debug, Parser)]
pub struct Args {
    #[command(flatten)]
    capture: CaptureArgs,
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
    #[command(flatten)]
    sensing: SensingArgs,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
}

pub fn run(a: Args) -> Result<()> {
    let mut sc = SensedCapture::open(&a.capture, a.calib.as_deref(), &a.sensing, a.z_min)?;
    let m = sc.cap.manifest.clone();
    let calib_path = sc.calib_path.clone();
    let range = match &sc.sensor {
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
            let [sx, sy] = r.sensitivity();
            tracing::info!(
                "absolute coding: triangulating with projector {} (projector px per mm of depth: x {sx:.3}, y {sy:.3}){}",
                axis_name(r.axis()),
                match sc.calib.depth_range {
                    Some(d) => format!(
                        "; points outside the calibration's depth range {:.0}–{:.0} mm (±2 %) are dropped",
                        d.z_min, d.z_max
                    ),
                    None => "; the calibration has no depth range".into(),
                }
            );
            None
        }
    };
    let (axis, sensitivity) = match &sc.sensor {
        Sensor::TwoFrequency(r) => (r.maps().axis(), None),
        Sensor::Absolute(r) => (r.axis(), Some(r.sensitivity())),
    };

    let out = StagedDir::new(&a.out, a.force)?;
    let mut stats: Vec<FrameStats> = Vec::with_capacity(m.frames);
    let mut saturated: Vec<Option<usize>> = Vec::with_capacity(m.frames);
    let mut warnings: Vec<Vec<String>> = Vec::with_capacity(m.frames);
    let pb = crate::progress::bar(m.frames as u64, "reconstruct");
    for i in 0..m.frames {
        let s = sc.sense(i)?;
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
        let f = &sc.frame;
        fringecast_io::output::write_frame(
            out.path(),
            &format!("frame_{i:06}"),
            m.width,
            m.height,
            &f.xyz,
            &f.texture,
            a.xyz,
        )?;
        stats.push(s);
        saturated.push(sc.saturated());
        warnings.push(
            sc.sensor
                .warnings()
                .iter()
                .map(|w| w.message.clone())
                .collect(),
        );
        pb.inc(1);
    }
    pb.finish_and_clear();
    let summary = serde_json::json!({
        "capture": a.capture.dir,
        "calibration": calib_path,
        "frames": m.frames,
        "depth_range_mm": match range {
            Some(range) => serde_json::json!({
                "z_min": range.z_min,
                "z_max_guaranteed": range.z_max_guaranteed,
                "z_max_centre": range.z_max_centre,
            }),
            None => match sc.calib.depth_range {
                Some(d) => serde_json::json!({ "z_min": d.z_min, "z_max": d.z_max }),
                None => serde_json::Value::Null,
            },
        },
        "triangulation_axis": axis_name(axis),
        "axis_sensitivity_px_per_mm": sensitivity.map(|[x, y]| serde_json::json!({ "x": x, "y": y })),
        "per_frame": stats.iter().zip(&saturated).zip(&warnings).map(|((s, sat), w)| serde_json::json!({
            "valid": s.valid,
            "decoded": s.decoded,
            "out_of_range": s.out_of_range,
            "saturated": sat,
            "near_limit": s.near_limit,
            "jump_fixed": s.jump_fixed,
            "warnings": w,
        })).collect::<Vec<_>>(),
    });
    fringecast_io::output::write_file(
        &out.join("summary.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    let path = out.commit()?;
    let valid: usize = stats.iter().map(|s| s.valid).sum();
    let decoded: usize = stats.iter().map(|s| s.decoded).sum();
    let all = (m.frames * m.width * m.height).max(1) as f64;
    tracing::info!(
        "reconstructed {} frame(s) into {}: {valid} 3D points ({:.1}% of pixels; {decoded} decoded, {} dropped outside the depth range)",
        m.frames,
        path.display(),
        100.0 * valid as f64 / all,
        decoded - valid
    );
    Ok(())
}

fn axis_name(a: FringeAxis) -> &'static str {
    match a {
        FringeAxis::X => "x",
        FringeAxis::Y => "y",
    }
}
