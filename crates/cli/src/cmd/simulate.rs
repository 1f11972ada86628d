//! `fringecast simulate`: render a capture folder with the virtual rig.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Parser;

#[cfg(feature = "calibration")]
use fringecast_calib::capture::MANIFEST_NAME;
#[cfg(feature = "calibration")]
use fringecast_calib::{BoardGeometry, CalibCapture};
use fringecast_core::{CfaPattern, FringeAxis, PatternSet};
use fringecast_io::{image, npy, CaptureFolder, CaptureManifest, StagedDir};
#[cfg(feature = "calibration")]
use fringecast_sim::board::{calibration_patterns, calibration_poses, BoardRenderer, BoardSpec};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

/// Frame rate of simulated sequences (3D frames per second).
pub const SIM_FPS: f64 = 30.0;

#[derive(Debug, Parser)]
pub struct Args {
    /// Scene: sphere, steps or bust; or calibration (board poses for `fringecast calibrate`).
    #[arg(long)]
    scene: String,
    /// Number of 3D frames (more than one gives motion, at 30 frames per second).
    #[arg(long, default_value_t = 1)]
    frames: usize,
    /// Gaussian sensor noise (DN).
    #[arg(long, default_value_t = 1.0)]
    noise: f64,
    /// Noise seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Projector gamma (1 = linear).
    #[arg(long, default_value_t = 1.0)]
    gamma: f64,
    /// Projector defocus blur, Gaussian σ in projector pixels.
    #[arg(long, default_value_t = 0.0)]
    blur: f64,
    /// Ambient light (DN on a white surface).
    #[arg(long, default_value_t = 10.0)]
    ambient: f64,
    /// Bayer colour camera layout (rggb, bggr, grbg, gbrg); monochrome when absent.
    #[arg(long)]
    bayer: Option<String>,
    /// A pattern set (JSON, the manifest's `patterns` object, docs/capture-manifest.md) to
    /// render instead of the paper's two-frequency set: any kind (Gray, N-ary, heterodyne…).
    /// A 1140 × 912 set renders on the default rig, a 912 × 1140 `"projector_pixels":
    /// "diamond"` set on the diamond-pixel rig.
    #[arg(long, value_name = "FILE")]
    patterns: Option<PathBuf>,
    /// Output capture folder.
    #[arg(long)]
    out: PathBuf,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
}

/// The pattern set of the paper: three steps at T1 = 36 and three at T2 = 380 projector pixels,
/// vertical fringes.
pub fn paper_patterns() -> PatternSet {
    PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0)
}

pub fn run(a: Args) -> Result<()> {
    if a.scene == CALIBRATION_SCENE {
        anyhow::ensure!(
            a.frames == 1,
            "--frames does not apply to --scene calibration (it renders a fixed set of board poses)"
        );
        let bayer = a.bayer.as_deref().map(CfaPattern::parse).transpose()?;
        return simulate_board(BoardSim {
            opts: RenderOptions {
                noise: a.noise,
                ambient: a.ambient,
                gamma: a.gamma,
                blur: a.blur,
                bayer,
                seed: a.seed,
                ..Default::default()
            },
            out: &a.out,
            force: a.force,
        });
    }
    let scene = SceneKind::parse(&a.scene)?;
    anyhow::ensure!(
        a.frames >= 1 && a.frames <= 100_000,
        "--frames is {}, expected 1 to 100000",
        a.frames
    );
    let bayer = a.bayer.as_deref().map(CfaPattern::parse).transpose()?;
    let (rig, patterns) = match &a.patterns {
        None => (default_rig(), paper_patterns()),
        Some(p) => {
            let bytes =
                fringecast_io::limits::read_limited(p, fringecast_io::limits::MAX_JSON_BYTES)?;
            let set: PatternSet = serde_json::from_slice(&bytes)
                .with_context(|| format!("--patterns {}: not a pattern set", p.display()))?;
            set.validate()
                .with_context(|| format!("--patterns {}", p.display()))?;
            let rig = if set.projector_pixels.is_square() {
                default_rig()
            } else {
                fringecast_sim::diamond_rig(false)
            };
            anyhow::ensure!(
                set.square_size() == (rig.projector.width, rig.projector.height),
                "--patterns {}: the projector is {}×{} ({}), expected 1140×912 (square pixels, \
                 the default rig) or 912×1140 with \"projector_pixels\": \"diamond\" (the \
                 diamond-pixel rig)",
                p.display(),
                set.projector_width,
                set.projector_height,
                set.projector_pixels.name()
            );
            (rig, set)
        }
    };
    let opts = RenderOptions {
        noise: a.noise,
        ambient: a.ambient,
        gamma: a.gamma,
        blur: a.blur,
        bayer,
        seed: a.seed,
        ..Default::default()
    };
    let renderer = Renderer::new(&rig, &patterns, opts.clone())?;
    let (w, h) = (rig.camera.width, rig.camera.height);
    let out = StagedDir::new(&a.out, a.force)?;
    fringecast_io::write_calibration(&out.join("rig.json"), &rig)?;
    let mut m = CaptureManifest::new(w, h, bayer, a.frames, SIM_FPS, patterns);
    m.source = serde_json::json!({
        "kind": "virtual-rig",
        "scene": scene.name(),
        "noise_dn": opts.noise,
        "ambient_dn": opts.ambient,
        "gain_dn": opts.gain,
        "gamma": opts.gamma,
        "blur_px": opts.blur,
        "seed": opts.seed,
    });
    CaptureFolder::write_manifest(out.path(), &m)?;
    let folder = CaptureFolder {
        root: out.path().to_path_buf(),
        manifest: m,
    };
    let pb = crate::progress::bar(a.frames as u64, "simulate");
    for i in 0..a.frames {
        let t = i as f64 / SIM_FPS;
        let frame = renderer.render(&scene.build(t), i as u64);
        let dir = folder.frame_dir(i);
        std::fs::create_dir(&dir).with_context(|| format!("creating {}", dir.display()))?;
        for (k, img) in frame.images.iter().enumerate() {
            image::write_grey8(&folder.image_path(i, k), img)?;
        }
        npy::write_xyz(&dir.join("truth_xyz.npy"), w, h, &frame.truth_xyz)?;
        image::write_rgb8(&dir.join("truth_texture.png"), w, h, &frame.truth_texture)?;
        let lit = fringecast_core::Plane::from_vec(w, h, frame.lit)?;
        image::write_grey8(&dir.join("truth_lit.png"), &lit)?;
        pb.inc(1);
    }
    pb.finish_and_clear();
    let path = out.commit()?;
    tracing::info!(
        "simulated {} frame(s) of {:?} into {}",
        a.frames,
        scene.name(),
        path.display()
    );
    Ok(())
}

/// The scene name of board captures for `fringecast simulate`.
pub const CALIBRATION_SCENE: &str = "calibration";

/// Render options of `simulate --scene calibration`.
#[derive(Debug)]
#[cfg_attr(not(feature = "calibration"), allow(dead_code))]
pub struct BoardSim<'a> {
    pub opts: RenderOptions,
    pub out: &'a Path,
    pub force: bool,
}

#[cfg(not(feature = "calibration"))]
pub fn simulate_board(_: BoardSim<'_>) -> Result<()> {
    anyhow::bail!(
        "--scene calibration writes board captures for `fringecast calibrate`, which needs \
         OpenCV; this fringecast was built without its `calibration` feature"
    )
}

/// Render the board poses of the virtual rig into a calibration capture folder:
/// `rig.json` (the true rig), `calib_capture.json`, `pose_NN/img_KK.png` (`img_00` white, then
/// the fringe images in pattern order) and `pose_NN/truth_corners.json` (true camera and
/// projector pixels of every corner).
#[cfg(feature = "calibration")]
pub fn simulate_board(s: BoardSim<'_>) -> Result<()> {
    anyhow::ensure!(
        s.opts.bayer.is_none(),
        "--bayer is not supported for --scene calibration (board captures are monochrome)"
    );
    let rig = default_rig();
    let spec = BoardSpec::default();
    let patterns = calibration_patterns(rig.projector.width, rig.projector.height);
    let renderer = BoardRenderer::new(&rig, spec, &patterns, s.opts.clone())?;
    let poses = calibration_poses(&rig, &spec);
    let names: Vec<String> = (0..poses.len()).map(|i| format!("pose_{i:02}")).collect();
    let board = BoardGeometry::Chessboard {
        inner_cols: spec.inner_cols,
        inner_rows: spec.inner_rows,
        square_mm: spec.square,
    };
    let manifest = CalibCapture::new(
        rig.camera.width,
        rig.camera.height,
        board,
        patterns,
        names.clone(),
    );
    manifest.validate()?;
    let out = StagedDir::new(s.out, s.force)?;
    fringecast_io::write_calibration(&out.join("rig.json"), &rig)?;
    fringecast_io::output::write_file(
        &out.join(MANIFEST_NAME),
        serde_json::to_string_pretty(&manifest)?.as_bytes(),
    )?;
    let pb = crate::progress::bar(poses.len() as u64, "simulate");
    for (i, (frame, name)) in poses.into_iter().zip(&names).enumerate() {
        let cap = renderer.render(frame, i as u64);
        let dir = out.join(name);
        std::fs::create_dir(&dir).with_context(|| format!("creating {}", dir.display()))?;
        for (k, img) in std::iter::once(&cap.white).chain(&cap.fringes).enumerate() {
            fringecast_io::image::write_grey8(&dir.join(CalibCapture::image_name(k)), img)?;
        }
        let truth = serde_json::json!({
            "camera_px": cap.camera_corners,
            "projector_px": cap.projector_corners,
        });
        fringecast_io::output::write_file(
            &dir.join("truth_corners.json"),
            serde_json::to_string(&truth)?.as_bytes(),
        )?;
        pb.inc(1);
    }
    pb.finish_and_clear();
    let path = out.commit()?;
    tracing::info!(
        "simulated {} calibration board poses ({}×{} inner corners, {} mm squares) into {}",
        names.len(),
        spec.inner_cols,
        spec.inner_rows,
        spec.square,
        path.display()
    );
    Ok(())
}
