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
    #[arg(required_unless_present = "live", conflicts_with = "live")]
    dir: Option<PathBuf>,
    /// Capture the board poses live from the rig of --rig (each pose taken when the board is
    /// found and held still), then calibrate from them (docs/calibration-live.md).
    #[arg(long, requires = "rig", requires = "board")]
    live: bool,
    /// The rig file of --live (docs/rig-file.md); its pattern set is replaced by the board
    /// patterns (white, then vertical and horizontal multi-frequency fringes).
    #[arg(long, requires = "live")]
    rig: Option<PathBuf>,
    /// --live: board poses to collect.
    #[arg(long, default_value_t = 15)]
    poses: usize,
    /// --live: keep the collected poses in this folder (a calibration capture folder that
    /// `fringecast calibrate DIR` reads); default: a temporary folder, removed afterwards.
    #[arg(long, requires = "live")]
    keep: Option<PathBuf>,
    /// --live: consecutive white images in which the board must be found, held still.
    #[arg(long, default_value_t = 5)]
    still_frames: usize,
    /// --live: largest RMS corner motion (camera px) between images that counts as still.
    #[arg(long, default_value_t = 0.5)]
    still_px: f64,
    /// --live: refuse a pose whose corners are within this RMS distance (px) of a pose
    /// already taken (0: take every held pose).
    #[arg(long, default_value_t = 20.0)]
    min_change_px: f64,
    /// --live: give up after this many white images (default: never).
    #[arg(long)]
    max_frames: Option<usize>,
    /// The capture manifest for a capture.json folder (default: DIR/capture.json).
    #[arg(long)]
    manifest: Option<PathBuf>,
    /// The board of a capture.json folder or of --live: COLSxROWS:SQUARE_MM (inner corners,
    /// e.g. 21x15:10).
    #[arg(long, value_parser = parse_board)]
    board: Option<BoardGeometry>,
    /// Output calibration file (JSON).
    #[arg(long, default_value = "calibration.json")]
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
    from: &Path,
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
        .with_context(|| format!("calibrating from {}", from.display()))
}

/// Calibrate from a capture folder (`calibrate DIR`).
fn from_folder(
    a: &Args,
    dir: &Path,
    depth_range: Option<DepthRange>,
) -> Result<fringecast_calib::CalibrationResult> {
    Ok(if dir.join(MANIFEST_NAME).is_file() {
        anyhow::ensure!(
            a.manifest.is_none() && a.board.is_none(),
            "{} has {MANIFEST_NAME}, which names the board and the patterns: --manifest and --board \
             are for capture.json folders",
            dir.display()
        );
        let m = read_manifest(dir)?;
        let poses = read_calib_poses(dir, &m)?;
        solve(
            a,
            dir,
            &m.board,
            &m.patterns,
            &poses,
            m.saturation,
            depth_range,
        )?
    } else if a.manifest.is_some() || dir.join(fringecast_io::capture::MANIFEST).is_file() {
        let cap = fringecast_io::CaptureFolder::open_any(dir, a.manifest.as_deref())?;
        let board = a.board.ok_or_else(|| {
            anyhow::anyhow!(
                "{}: a capture.json folder does not name the board: pass --board COLSxROWS:SQUARE_MM",
                dir.display()
            )
        })?;
        let m = &cap.manifest;
        anyhow::ensure!(
            m.bayer.is_none(),
            "{}: Bayer captures are not supported for calibration (board detection needs a \
             monochrome camera, or images converted to grey)",
            dir.display()
        );
        fringecast_calib::capture::check_board_patterns(&m.patterns)
            .with_context(|| format!("the pattern set of {}", dir.display()))?;
        cap.check_files()?;
        match read_capture_poses(&cap)? {
            CapturePoses::U8(p) => solve(a, dir, &board, &m.patterns, &p, 255.0, depth_range)?,
            CapturePoses::U16(p) => solve(a, dir, &board, &m.patterns, &p, 65535.0, depth_range)?,
        }
    } else {
        anyhow::bail!(
            "{} has no {MANIFEST_NAME} and no capture.json: expected a calibration capture folder \
             (made by `fringecast simulate --scene calibration` or by a rig), or a capture folder \
             whose frames are board poses (with --board)",
            dir.display()
        );
    })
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
    let result = if a.live {
        run_live(&a, depth_range)?
    } else {
        let dir = a
            .dir
            .as_deref()
            .context("expected a capture folder or --live")?;
        from_folder(&a, dir, depth_range)?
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

#[cfg(not(feature = "rig"))]
fn run_live(_: &Args, _: Option<DepthRange>) -> Result<fringecast_calib::CalibrationResult> {
    anyhow::bail!(
        "calibrate --live drives a live rig; this fringecast was built without its `rig` feature"
    )
}

/// `calibrate --live`: collect the poses into a calibration capture folder (--keep or a
/// temporary one), then calibrate from that folder as `calibrate DIR` does.
#[cfg(feature = "rig")]
fn run_live(
    a: &Args,
    depth_range: Option<DepthRange>,
) -> Result<fringecast_calib::CalibrationResult> {
    let rig_path = a.rig.as_deref().context("--live needs --rig RIG.toml")?;
    let board = a
        .board
        .context("--live needs --board COLSxROWS:SQUARE_MM (the board's inner corners)")?;
    let opts = fringecast_calib::LiveOptions {
        poses: a.poses,
        still_frames: a.still_frames,
        still_rms_px: a.still_px,
        min_change_px: a.min_change_px,
        max_frames: a.max_frames,
    };
    opts.validate()?;
    let (folder, _temp) = match &a.keep {
        Some(k) => {
            anyhow::ensure!(
                a.force || !k.join(MANIFEST_NAME).exists(),
                "{} already holds a calibration capture (pass --force to replace it)",
                k.display()
            );
            std::fs::create_dir_all(k).with_context(|| format!("creating {}", k.display()))?;
            (k.clone(), None)
        }
        None => {
            let t = live::TempDir::new()?;
            (t.0.clone(), Some(t))
        }
    };
    let rig = fringecast_rig::RigFile::load(rig_path)?;
    let manifest = live::collect(&rig, &board, &opts, &folder)?;
    let m = read_manifest(&folder)?;
    anyhow::ensure!(
        m == manifest,
        "{}: the manifest changed while calibrating",
        folder.display()
    );
    let poses = read_calib_poses(&folder, &m)?;
    solve(
        a,
        &folder,
        &m.board,
        &m.patterns,
        &poses,
        m.saturation,
        depth_range,
    )
}

#[cfg(feature = "rig")]
mod live {
    use std::path::{Path, PathBuf};
    use std::time::Duration;

    use anyhow::{Context, Result};

    use fringecast_calib::capture::MANIFEST_NAME;
    use fringecast_calib::live::{collect_poses, BoardSource, LiveOptions, Progress, Sequence};
    use fringecast_calib::{BoardGeometry, CalibCapture, CalibError};
    use fringecast_core::{PatternGroup, Plane};
    use fringecast_rig::{FrameData, LiveRig, RigError, RigFile, SequenceOutcome, Still, SyncMode};

    /// A temporary pose folder, removed when dropped.
    pub struct TempDir(pub PathBuf);

    impl TempDir {
        pub fn new() -> Result<Self> {
            let p = std::env::temp_dir().join(format!(
                "fringecast-calibrate-live-{}-{}",
                std::process::id(),
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_nanos())
                    .unwrap_or(0)
            ));
            std::fs::create_dir_all(&p).with_context(|| format!("creating {}", p.display()))?;
            Ok(Self(p))
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn to_u8(f: FrameData) -> Result<Plane<u8>, String> {
        match f {
            FrameData::U8(p) => Ok(p),
            FrameData::U16(_) => Err("16-bit camera frames: live calibration stores 8-bit board \
                 images (set camera.pixel_format = \"Mono8\")"
                .into()),
        }
    }

    /// The rig as a board source. With a software-triggered camera a white image is one
    /// trigger under a white still; otherwise it is the white image of a full sequence.
    struct RigSource {
        live: LiveRig,
        direct: bool,
        settle: Duration,
        timeout: Duration,
        reset: bool,
        buf: Vec<FrameData>,
    }

    impl BoardSource for RigSource {
        fn white(&mut self) -> Result<Option<Plane<u8>>, String> {
            if self.direct {
                self.reset = true;
                self.live
                    .projector
                    .show(Still::White)
                    .map_err(|e| e.to_string())?;
                std::thread::sleep(self.settle);
                self.live.camera.trigger().map_err(|e| e.to_string())?;
                return match self.live.camera.next_frame(self.timeout) {
                    Ok(f) => to_u8(f.data).map(Some),
                    Err(e @ RigError::Timeout { .. }) => {
                        tracing::warn!("{e}");
                        Ok(None)
                    }
                    Err(e) => Err(e.to_string()),
                };
            }
            match self.live.next_sequence(&mut self.buf) {
                Ok(SequenceOutcome::Good(_)) => match self.buf.first() {
                    Some(f) => to_u8(f.clone()).map(Some),
                    None => Ok(None),
                },
                Ok(_) => Ok(None),
                Err(e) => Err(e.to_string()),
            }
        }

        fn sequence(&mut self) -> Result<Sequence, String> {
            if std::mem::take(&mut self.reset) {
                // the white images were taken past the sequencer: drain before the next run
                self.live.sequencer.reset();
            }
            match self
                .live
                .next_sequence(&mut self.buf)
                .map_err(|e| e.to_string())?
            {
                SequenceOutcome::Good(_) => {
                    let mut imgs = self
                        .buf
                        .drain(..)
                        .map(to_u8)
                        .collect::<Result<Vec<_>, _>>()?;
                    if imgs.is_empty() {
                        return Ok(Sequence::Dropped("no images".into()));
                    }
                    let white = imgs.remove(0);
                    Ok(Sequence::Images {
                        white,
                        fringes: imgs,
                    })
                }
                SequenceOutcome::Dropped(_, why) => Ok(Sequence::Dropped(why)),
                SequenceOutcome::Stalled(e) => {
                    Ok(Sequence::Dropped(format!("camera stalled: {e}")))
                }
            }
        }
    }

    /// Collect the poses from the rig into `folder` (pose_NN/img_KK.png, then
    /// calib_capture.json) and return the manifest.
    pub fn collect(
        rig: &RigFile,
        board: &BoardGeometry,
        opts: &LiveOptions,
        folder: &Path,
    ) -> Result<CalibCapture> {
        let (pw, ph) = (
            rig.calibration.projector.width,
            rig.calibration.projector.height,
        );
        let fringes = fringecast_sim::board::calibration_patterns(pw, ph);
        let mut sequence = fringes.clone();
        sequence.groups.insert(0, PatternGroup::White);
        let mut board_rig = rig.clone();
        board_rig.patterns = sequence;
        let live = LiveRig::open(&board_rig)
            .with_context(|| format!("opening the rig of {}", rig.path.display()))?;
        let sync = live.sequencer.options().clone();
        tracing::info!(
            "live calibration on {}: {} poses of the {}×{} board, {} images each",
            rig.path.display(),
            opts.poses,
            board.pattern_size().0,
            board.pattern_size().1,
            1 + fringes.image_count()
        );
        let mut src = RigSource {
            direct: sync.mode == SyncMode::Software,
            settle: sync.settle,
            timeout: sync.timeout,
            live,
            reset: false,
            buf: Vec::new(),
        };
        let pb = crate::progress::bar(opts.poses as u64, "poses");
        let mut names = Vec::new();
        let mut size = None;
        let frames = collect_poses(
            &mut src,
            board,
            opts,
            &mut |i, p| {
                let name = format!("pose_{i:02}");
                let dir = folder.join(&name);
                if dir.exists() {
                    std::fs::remove_dir_all(&dir)
                        .map_err(|e| CalibError::File(format!("{}: {e}", dir.display())))?;
                }
                std::fs::create_dir(&dir)
                    .map_err(|e| CalibError::File(format!("{}: {e}", dir.display())))?;
                for (k, img) in std::iter::once(&p.white).chain(&p.fringes).enumerate() {
                    fringecast_io::image::write_grey8(&dir.join(CalibCapture::image_name(k)), img)
                        .map_err(|e| CalibError::File(e.to_string()))?;
                }
                size = Some(p.white.size());
                names.push(name);
                Ok(())
            },
            &mut |p| {
                match p {
                    Progress::Taken { .. } => {
                        pb.inc(1);
                        tracing::info!("{p}");
                    }
                    Progress::Moved { .. }
                    | Progress::Dropped { .. }
                    | Progress::TooSimilar { .. } => tracing::info!("{p}"),
                    _ => tracing::debug!("{p}"),
                }
                pb.set_message(p.to_string());
            },
        );
        pb.finish_and_clear();
        let frames = frames?;
        let (w, h) = size.context("no pose collected")?;
        tracing::info!(
            "{} poses collected from {frames} white images; {:?}",
            names.len(),
            src.live.stats()
        );
        let manifest = CalibCapture::new(w, h, *board, fringes, names);
        manifest.validate()?;
        fringecast_io::output::write_file(
            &folder.join(MANIFEST_NAME),
            serde_json::to_string_pretty(&manifest)?.as_bytes(),
        )?;
        Ok(manifest)
    }
}
