//! `fringecast calibrate`: board captures → `calibration.json` (Zhang & Huang 2006), and the
//! board captures of the virtual rig (`fringecast simulate --scene calibration`).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_calib::capture::MANIFEST_NAME;
use fringecast_calib::{
    calibrate, BoardGeometry, CalibCapture, CalibrateOptions, CalibrationFile, DistortionModel,
    FringeInfo, View,
};
use fringecast_core::{DepthRange, FringeAxis, Plane};
use fringecast_io::image::{read_grey, GreyImage};

use fringecast_io::FrameBuffers;

fn parse_model(s: &str) -> Result<DistortionModel, String> {
    match s {
        "none" => Ok(DistortionModel::None),
        "k1" => Ok(DistortionModel::Radial1),
        "k1k2" => Ok(DistortionModel::Radial2),
        "k1k2p1p2" => Ok(DistortionModel::Radial2Tangential),
        "full" => Ok(DistortionModel::Full),
        _ => Err(format!(
            "unknown distortion model {s:?} (expected none, k1, k1k2, k1k2p1p2 or full)"
        )),
    }
}

fn parse_board(s: &str) -> Result<BoardGeometry, String> {
    let bad = || {
        format!(
            "board {s:?}: expected COLSxROWS:SQUARE_MM (inner corners and square size, e.g. 21x15:10)"
        )
    };
    let (grid, square) = s.split_once(':').ok_or_else(bad)?;
    let (c, r) = grid.split_once(['x', '×']).ok_or_else(bad)?;
    let b = BoardGeometry::Chessboard {
        inner_cols: c.trim().parse().map_err(|_| bad())?,
        inner_rows: r.trim().parse().map_err(|_| bad())?,
        square_mm: square.trim().parse().map_err(|_| bad())?,
    };
    b.validate().map_err(|e| format!("{}: {e}", bad()))?;
    Ok(b)
}

fn parse_axis(s: &str) -> Result<FringeAxis, String> {
    match s {
        "x" => Ok(FringeAxis::X),
        "y" => Ok(FringeAxis::Y),
        _ => Err(format!("unknown fringe axis {s:?} (expected x or y)")),
    }
}

#[derive(Debug, Parser)]
pub struct Args {
    /// Calibration capture folder: with calib_capture.json, or a capture folder with
    /// capture.json (or --manifest) whose frames are the board poses.
    dir: PathBuf,
    /// The capture manifest for a capture.json folder (default: DIR/capture.json).
    #[arg(long)]
    manifest: Option<PathBuf>,
    /// The board of a capture.json folder: COLSxROWS:SQUARE_MM (inner corners, e.g. 21x15:10).
    #[arg(long, value_parser = parse_board)]
    board: Option<BoardGeometry>,
    /// Output calibration file (JSON).
    #[arg(long)]
    out: PathBuf,
    /// Also export the calibration as OpenCV FileStorage YAML (K1, D1, K2, D2, R, T).
    #[arg(long)]
    yaml: Option<PathBuf>,
    /// Fewest usable board views accepted.
    #[arg(long, default_value_t = 5)]
    min_views: usize,
    /// Camera distortion terms: none, k1, k1k2, k1k2p1p2 or full.
    #[arg(long, default_value = "k1k2p1p2", value_parser = parse_model)]
    camera_model: DistortionModel,
    /// Projector distortion terms: none, k1, k1k2, k1k2p1p2 or full.
    #[arg(long, default_value = "k1k2p1p2", value_parser = parse_model)]
    projector_model: DistortionModel,
    /// Refine both devices' intrinsics in the stereo step instead of fixing them.
    #[arg(long)]
    joint: bool,
    /// Nearest depth (mm) of the working volume (the Φmin plane); default: the boards' range.
    #[arg(long, requires = "z_max")]
    z_min: Option<f64>,
    /// Farthest depth (mm) of the working volume.
    #[arg(long, requires = "z_min")]
    z_max: Option<f64>,
    /// Fringe axis of the measurement patterns, recorded in the file (x or y).
    #[arg(long, default_value = "x", value_parser = parse_axis)]
    fringe_axis: FringeAxis,
    /// Periods of the measurement patterns (projector px), high frequency first.
    #[arg(long, value_delimiter = ',', default_value = "36,380")]
    periods: Vec<f64>,
    /// Replace the output files if they exist.
    #[arg(long)]
    force: bool,
}

/// Read a calibration capture folder's manifest.
pub fn read_manifest(dir: &Path) -> Result<CalibCapture> {
    let path = dir.join(MANIFEST_NAME);
    anyhow::ensure!(
        path.is_file(),
        "{} has no {MANIFEST_NAME}: expected a calibration capture folder (made by `fringecast simulate --scene calibration` or by a rig)",
        dir.display()
    );
    let bytes = fringecast_io::limits::read_limited(&path, fringecast_io::limits::MAX_JSON_BYTES)?;
    let m: CalibCapture = serde_json::from_slice(&bytes).with_context(|| {
        format!(
            "{}: not a valid calibration capture manifest",
            path.display()
        )
    })?;
    m.validate()
        .with_context(|| format!("{}", path.display()))?;
    Ok(m)
}

fn read_image(path: &Path, w: usize, h: usize) -> Result<Plane<u8>> {
    match read_grey(path, None)? {
        GreyImage::U8(p) => {
            anyhow::ensure!(
                p.size() == (w, h),
                "{}: image is {}×{} pixels, expected {w}×{h} (camera_width × camera_height in {MANIFEST_NAME})",
                path.display(),
                p.width(),
                p.height()
            );
            Ok(p)
        }
        GreyImage::U16(_) => anyhow::bail!(
            "{}: 16-bit image; calibration captures must be 8-bit grey",
            path.display()
        ),
    }
}

/// One board pose: its name, the 8-bit white image for detection, the fringe images.
type Pose<T> = (String, Plane<u8>, Vec<Plane<T>>);

fn read_calib_poses(dir: &Path, m: &CalibCapture) -> Result<Vec<Pose<u8>>> {
    let (w, h) = (m.camera_width, m.camera_height);
    let nimg = m.images_per_pose();
    let pb = crate::progress::bar(m.poses.len() as u64, "read");
    let mut poses = Vec::with_capacity(m.poses.len());
    for name in &m.poses {
        let pdir = dir.join(name);
        anyhow::ensure!(
            pdir.is_dir(),
            "{}: pose folder listed in {MANIFEST_NAME} is missing",
            pdir.display()
        );
        let mut imgs = (0..nimg)
            .map(|k| read_image(&pdir.join(CalibCapture::image_name(k)), w, h))
            .collect::<Result<Vec<_>>>()?;
        let white = imgs.remove(0);
        poses.push((name.clone(), white, imgs));
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(poses)
}

enum CapturePoses {
    U8(Vec<Pose<u8>>),
    U16(Vec<Pose<u16>>),
}

/// The frames of a capture folder as board poses: every image of a frame is a fringe image
/// (in pattern-set order, the references included); the white reference, or the mean of the
/// frame's images without one, is the detection image (scaled to 8 bits).
fn read_capture_poses(cap: &fringecast_io::CaptureFolder) -> Result<CapturePoses> {
    let m = &cap.manifest;
    let (white_idx, _) = m.patterns.reference_offsets();
    let name = |i: usize| {
        let d = cap.frame_dir(i);
        if m.frame_dir == "." {
            format!("frame {i}")
        } else {
            d.file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_else(|| format!("frame {i}"))
        }
    };
    fn to_planes<T: Copy + Default>(b: &mut [Vec<T>], w: usize, h: usize) -> Result<Vec<Plane<T>>> {
        b.iter_mut()
            .map(|v| Ok(Plane::from_vec(w, h, std::mem::take(v))?))
            .collect()
    }
    fn detection_image<T: fringecast_phase::Sample>(
        imgs: &[Plane<T>],
        white: Option<usize>,
        w: usize,
        h: usize,
    ) -> Result<Plane<u8>> {
        let k = 255.0 / T::FULL_SCALE;
        let v: Vec<u8> = match white {
            Some(i) => imgs[i]
                .as_slice()
                .iter()
                .map(|s| (s.to_f32() * k).round().clamp(0.0, 255.0) as u8)
                .collect(),
            None => {
                let mut acc = vec![0f32; w * h];
                for im in imgs {
                    for (a, s) in acc.iter_mut().zip(im.as_slice()) {
                        *a += s.to_f32();
                    }
                }
                let kk = k / imgs.len().max(1) as f32;
                acc.iter()
                    .map(|a| (a * kk).round().clamp(0.0, 255.0) as u8)
                    .collect()
            }
        };
        Ok(Plane::from_vec(w, h, v)?)
    }
    /// Every frame as a pose, the samples taken out of `bufs` by `get` (which picks the
    /// variant `read_frame` fills for this bit depth).
    fn poses<T: fringecast_phase::Sample + Default>(
        cap: &fringecast_io::CaptureFolder,
        mut bufs: FrameBuffers,
        get: fn(&mut FrameBuffers) -> Option<&mut Vec<Vec<T>>>,
        name: &dyn Fn(usize) -> String,
        white: Option<usize>,
    ) -> Result<Vec<Pose<T>>> {
        let m = &cap.manifest;
        let pb = crate::progress::bar(m.frames as u64, "read");
        let mut out = Vec::with_capacity(m.frames);
        for i in 0..m.frames {
            cap.read_frame(i, &mut bufs)?;
            let b = get(&mut bufs).context("image buffers of another bit depth")?;
            let imgs = to_planes(b, m.width, m.height)?;
            let det = detection_image(&imgs, white, m.width, m.height)?;
            out.push((name(i), det, imgs));
            pb.inc(1);
        }
        pb.finish_and_clear();
        Ok(out)
    }
    Ok(if m.bit_depth == 16 {
        CapturePoses::U16(poses(
            cap,
            FrameBuffers::U16(Vec::new()),
            |b| match b {
                FrameBuffers::U16(v) => Some(v),
                FrameBuffers::U8(_) => None,
            },
            &name,
            white_idx,
        )?)
    } else {
        CapturePoses::U8(poses(
            cap,
            FrameBuffers::U8(Vec::new()),
            |b| match b {
                FrameBuffers::U8(v) => Some(v),
                FrameBuffers::U16(_) => None,
            },
            &name,
            white_idx,
        )?)
    })
}

/// Calibrate from the poses and log the per-view results.
fn solve<T: fringecast_phase::Sample>(
    a: &Args,
    board: &BoardGeometry,
    patterns: &fringecast_core::PatternSet,
    poses: &[Pose<T>],
    saturation: f32,
    depth_range: Option<DepthRange>,
) -> Result<fringecast_calib::CalibrationResult> {
    let views: Vec<View<'_, T>> = poses
        .iter()
        .map(|(name, white, fringes)| View {
            name,
            white,
            fringes,
        })
        .collect();
    let mut opts = CalibrateOptions {
        min_views: a.min_views,
        camera_model: a.camera_model,
        projector_model: a.projector_model,
        joint_refinement: a.joint,
        depth_range,
        ..Default::default()
    };
    opts.decode.saturation = saturation;
    // the amplitude threshold is given on the 8-bit scale
    opts.decode.min_amplitude *= T::FULL_SCALE / 255.0;
    calibrate(board, patterns, &views, &opts)
        .with_context(|| format!("calibrating from {}", a.dir.display()))
}

pub fn run(a: Args) -> Result<()> {
    anyhow::ensure!(
        !a.periods.is_empty() && a.periods.iter().all(|t| t.is_finite() && *t >= 3.0),
        "--periods {:?}: expected one or more periods of at least 3 projector pixels",
        a.periods
    );
    let depth_range = match (a.z_min, a.z_max) {
        (Some(z_min), Some(z_max)) => {
            anyhow::ensure!(
                z_min.is_finite() && z_max.is_finite() && 0.0 < z_min && z_min < z_max,
                "--z-min {z_min} / --z-max {z_max}: expected 0 < z_min < z_max"
            );
            Some(DepthRange { z_min, z_max })
        }
        _ => None,
    };
    for p in std::iter::once(&a.out).chain(a.yaml.as_ref()) {
        anyhow::ensure!(
            a.force || !p.exists(),
            "{} already exists (pass --force to replace it)",
            p.display()
        );
    }
    let result = if a.dir.join(MANIFEST_NAME).is_file() {
        anyhow::ensure!(
            a.manifest.is_none() && a.board.is_none(),
            "{} has {MANIFEST_NAME}, which names the board and the patterns: --manifest and --board \
             are for capture.json folders",
            a.dir.display()
        );
        let m = read_manifest(&a.dir)?;
        let poses = read_calib_poses(&a.dir, &m)?;
        solve(&a, &m.board, &m.patterns, &poses, m.saturation, depth_range)?
    } else if a.manifest.is_some() || a.dir.join(fringecast_io::capture::MANIFEST).is_file() {
        let cap = fringecast_io::CaptureFolder::open_any(&a.dir, a.manifest.as_deref())?;
        let board = a.board.ok_or_else(|| {
            anyhow::anyhow!(
                "{}: a capture.json folder does not name the board: pass --board COLSxROWS:SQUARE_MM",
                a.dir.display()
            )
        })?;
        let m = &cap.manifest;
        anyhow::ensure!(
            m.bayer.is_none(),
            "{}: Bayer captures are not supported for calibration (board detection needs a \
             monochrome camera, or images converted to grey)",
            a.dir.display()
        );
        fringecast_calib::capture::check_board_patterns(&m.patterns)
            .with_context(|| format!("the pattern set of {}", a.dir.display()))?;
        cap.check_files()?;
        match read_capture_poses(&cap)? {
            CapturePoses::U8(p) => solve(&a, &board, &m.patterns, &p, 255.0, depth_range)?,
            CapturePoses::U16(p) => solve(&a, &board, &m.patterns, &p, 65535.0, depth_range)?,
        }
    } else {
        anyhow::bail!(
            "{} has no {MANIFEST_NAME} and no capture.json: expected a calibration capture folder \
             (made by `fringecast simulate --scene calibration` or by a rig), or a capture folder \
             whose frames are board poses (with --board)",
            a.dir.display()
        );
    };
    let rep = &result.report;
    for v in &rep.views {
        match (&v.rejected, v.camera_rms, v.projector_rms) {
            (Some(why), _, _) => tracing::warn!("{}: rejected: {why}", v.name),
            (None, Some(c), Some(p)) => tracing::info!(
                "{}: reprojection RMS camera {c:.4} px, projector {p:.4} px",
                v.name
            ),
            _ => {}
        }
    }
    let c = &result.calibration;
    tracing::info!(
        "{} of {} views used; reprojection RMS camera {:.4} px, projector {:.4} px, stereo {:.4} px",
        rep.used_views,
        rep.views.len(),
        rep.camera_rms,
        rep.projector_rms,
        rep.stereo_rms
    );
    tracing::info!(
        "camera f = ({:.2}, {:.2}) c = ({:.2}, {:.2}); projector f = ({:.2}, {:.2}) c = ({:.2}, {:.2}); baseline {:.3} mm; depth range {:?}",
        c.camera.fx,
        c.camera.fy,
        c.camera.cx,
        c.camera.cy,
        c.projector.fx,
        c.projector.fy,
        c.projector.cx,
        c.projector.cy,
        c.extrinsics.baseline(),
        c.depth_range
    );
    let file = CalibrationFile::new(
        c.clone(),
        Some(FringeInfo {
            axis: a.fringe_axis,
            periods: a.periods.clone(),
            phase_offset: 0.0,
        }),
        Some(result.report.clone()),
    );
    let json = serde_json::to_string_pretty(&file)?;
    let yaml = match &a.yaml {
        Some(_) => Some(fringecast_calib::to_opencv_yaml(c)?),
        None => None,
    };
    crate::common::write_staged_file(&a.out, json.as_bytes(), a.force)?;
    if let (Some(p), Some(y)) = (&a.yaml, &yaml) {
        crate::common::write_staged_file(p, y.as_bytes(), a.force)?;
    }
    tracing::info!("wrote {}", a.out.display());
    Ok(())
}
