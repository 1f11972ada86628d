//! `fringecast import-calibration`: a calibration made by another tool → `calibration.json`.
//!
//! Either an OpenCV FileStorage YAML/XML file (`--opencv`, keys as in
//! `fringecast_calib::yaml`), or plain text matrices (`fringecast_calib::import`): camera and
//! projector 3×3 intrinsics (+ optional distortion vectors) and the pose as `--rotation` +
//! `--translation` files, one 3×4/4×4 `--pose` file, or two world poses
//! (`--camera-pose`, `--projector-pose`); or one 3×4 projection matrix `P = K [R | t]` per
//! device (`--camera-projection`, `--projector-projection`, world → pixels, decomposed into
//! intrinsics and world poses). `--convention` says which way the pose maps;
//! `--unit-mm` scales translations given in other units.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Parser, ValueEnum};

use fringecast_calib::import::{self, ImportOptions, PoseConvention, TextMatrix};
use fringecast_calib::yaml::YamlImport;
use fringecast_calib::CalibrationFile;
use fringecast_core::DepthRange;

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Convention {
    /// X_p = R X_c + t (OpenCV stereoCalibrate with the camera first).
    CameraToProjector,
    /// X_c = R X_p + t (the projector first); inverted on import.
    ProjectorToCamera,
}

#[derive(Debug, Parser)]
pub struct Args {
    /// OpenCV FileStorage calibration (YAML or XML).
    #[arg(long, conflicts_with_all = ["camera_matrix", "projector_matrix"])]
    opencv: Option<PathBuf>,
    /// With --opencv: key names beyond the built-in spellings, as role=key,role=key (roles:
    /// camera_matrix, camera_distortion, projector_matrix, projector_distortion, rotation,
    /// translation, camera_size, projector_size), e.g.
    /// projector_matrix=M4,projector_distortion=D4,rotation=Rlp,translation=Tlp.
    #[arg(long, requires = "opencv")]
    keys: Option<String>,
    /// Camera 3×3 intrinsic matrix (text).
    #[arg(long, requires = "projector_matrix")]
    camera_matrix: Option<PathBuf>,
    /// Camera distortion k1 k2 p1 p2 k3 (text; default none).
    #[arg(long)]
    camera_dist: Option<PathBuf>,
    /// Projector 3×3 intrinsic matrix (text).
    #[arg(long, requires = "camera_matrix")]
    projector_matrix: Option<PathBuf>,
    /// Projector distortion (text; default none).
    #[arg(long)]
    projector_dist: Option<PathBuf>,
    /// Rotation: 3×3 matrix or Rodrigues vector (text).
    #[arg(long, requires = "translation")]
    rotation: Option<PathBuf>,
    /// Translation 3-vector (text).
    #[arg(long, requires = "rotation")]
    translation: Option<PathBuf>,
    /// The pose as one 3×4 [R | t] or 4×4 matrix (text).
    #[arg(long, conflicts_with = "rotation")]
    pose: Option<PathBuf>,
    /// World → camera pose [R | t] (3×4 text), with --projector-pose: the rig pose is combined.
    #[arg(long, requires = "projector_pose", conflicts_with_all = ["rotation", "pose"])]
    camera_pose: Option<PathBuf>,
    /// World → projector pose [R | t] (3×4 text).
    #[arg(long, requires = "camera_pose")]
    projector_pose: Option<PathBuf>,
    /// Camera 3×4 projection matrix P = K [R | t], world → pixels (text); with
    /// --projector-projection in the same world frame.
    #[arg(long, requires = "projector_projection", conflicts_with_all = ["opencv", "camera_matrix", "rotation", "pose", "camera_pose"])]
    camera_projection: Option<PathBuf>,
    /// Projector 3×4 projection matrix (text).
    #[arg(long, requires = "camera_projection")]
    projector_projection: Option<PathBuf>,
    /// What the given pose maps (ignored for world poses and projection matrices).
    #[arg(long, value_enum, default_value = "camera-to-projector")]
    convention: Convention,
    /// Millimetres per unit of the given translations (1000 when they are in metres).
    #[arg(long, default_value_t = 1.0)]
    unit_mm: f64,
    /// Camera image size WxH (pixels; required for text matrices; with --opencv, used when
    /// the file has none).
    #[arg(long, value_parser = parse_size)]
    camera_size: Option<(usize, usize)>,
    /// Projector image size WxH (pixels; required for text matrices; with --opencv, used when
    /// the file has none).
    #[arg(long, value_parser = parse_size)]
    projector_size: Option<(usize, usize)>,
    /// Nearest depth (mm) of the working volume, recorded as depth_range.
    #[arg(long, requires = "z_max")]
    z_min: Option<f64>,
    /// Farthest depth (mm) of the working volume.
    #[arg(long, requires = "z_min")]
    z_max: Option<f64>,
    /// Output calibration.json.
    #[arg(long)]
    out: PathBuf,
    /// Replace the output file if it exists.
    #[arg(long)]
    force: bool,
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s
        .split_once(['x', 'X', '×'])
        .ok_or_else(|| format!("{s:?} is not WxH (e.g. 1920x1080)"))?;
    let p = |v: &str| {
        v.trim()
            .parse::<usize>()
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| format!("{s:?}: {v:?} is not a positive integer"))
    };
    Ok((p(w)?, p(h)?))
}

fn read_matrix(path: &Path) -> Result<TextMatrix> {
    let bytes = fringecast_io::limits::read_limited(path, import::MAX_MATRIX_BYTES as u64)?;
    let text =
        String::from_utf8(bytes).with_context(|| format!("{}: not UTF-8 text", path.display()))?;
    Ok(import::parse_text_matrix(
        &path.display().to_string(),
        &text,
    )?)
}

pub fn run(a: Args) -> Result<()> {
    let opts = ImportOptions {
        convention: match a.convention {
            Convention::CameraToProjector => PoseConvention::CameraToProjector,
            Convention::ProjectorToCamera => PoseConvention::ProjectorToCamera,
        },
        unit_mm: a.unit_mm,
        depth_range: match (a.z_min, a.z_max) {
            (Some(z_min), Some(z_max)) => Some(DepthRange { z_min, z_max }),
            _ => None,
        },
    };
    let calib = if let Some(p) = &a.opencv {
        let yaml = YamlImport {
            keys: match &a.keys {
                Some(k) => YamlImport::parse_keys(k)?,
                None => Vec::new(),
            },
            camera_size: a.camera_size,
            projector_size: a.projector_size,
        };
        anyhow::ensure!(
            a.keys.is_none() || fringecast_io::is_opencv_calibration(p),
            "{}: --keys applies to OpenCV FileStorage files (.yml, .yaml or .xml)",
            p.display()
        );
        let c = fringecast_calib::read_any_calibration_with(p, &yaml)?;
        import::reinterpret(c, opts).with_context(|| format!("{}", p.display()))?
    } else if let (Some(pc), Some(pp)) = (&a.camera_projection, &a.projector_projection) {
        let cs = a
            .camera_size
            .context("--camera-size WxH is needed with projection matrices")?;
        let ps = a
            .projector_size
            .context("--projector-size WxH is needed with projection matrices")?;
        let dist = |p: &Option<PathBuf>| p.as_deref().map(read_matrix).transpose();
        let (kc, world_c) = import::decompose_projection(
            &format!("camera projection {}", pc.display()),
            &read_matrix(pc)?,
        )?;
        let (kp, world_p) = import::decompose_projection(
            &format!("projector projection {}", pp.display()),
            &read_matrix(pp)?,
        )?;
        let cam = import::intrinsics("camera", &kc, dist(&a.camera_dist)?.as_ref(), cs)?;
        let proj = import::intrinsics("projector", &kp, dist(&a.projector_dist)?.as_ref(), ps)?;
        import::assemble(
            cam,
            proj,
            import::from_world_poses(world_c, world_p),
            ImportOptions {
                convention: PoseConvention::CameraToProjector,
                ..opts
            },
        )?
    } else {
        let (Some(km), Some(pm)) = (&a.camera_matrix, &a.projector_matrix) else {
            anyhow::bail!(
                "nothing to import: pass --opencv FILE, --camera-matrix and --projector-matrix with a pose, or --camera-projection and --projector-projection"
            );
        };
        let cs = a
            .camera_size
            .context("--camera-size WxH is needed with text matrices")?;
        let ps = a
            .projector_size
            .context("--projector-size WxH is needed with text matrices")?;
        let dist = |p: &Option<PathBuf>| p.as_deref().map(read_matrix).transpose();
        let cam = import::intrinsics(
            "camera",
            &read_matrix(km)?,
            dist(&a.camera_dist)?.as_ref(),
            cs,
        )?;
        let proj = import::intrinsics(
            "projector",
            &read_matrix(pm)?,
            dist(&a.projector_dist)?.as_ref(),
            ps,
        )?;
        let (pose, opts) = if let (Some(c), Some(p)) = (&a.camera_pose, &a.projector_pose) {
            let cp = import::pose("camera pose", &read_matrix(c)?)?;
            let pp = import::pose("projector pose", &read_matrix(p)?)?;
            (
                import::from_world_poses(cp, pp),
                ImportOptions {
                    convention: PoseConvention::CameraToProjector,
                    ..opts
                },
            )
        } else if let Some(p) = &a.pose {
            (import::pose("pose", &read_matrix(p)?)?, opts)
        } else if let (Some(r), Some(t)) = (&a.rotation, &a.translation) {
            (
                (
                    import::rotation("rotation", &read_matrix(r)?)?,
                    import::translation("translation", &read_matrix(t)?)?,
                ),
                opts,
            )
        } else {
            anyhow::bail!(
                "no pose: pass --rotation and --translation, --pose, or --camera-pose and --projector-pose"
            );
        };
        import::assemble(cam, proj, pose, opts)?
    };
    let file = CalibrationFile::new(calib.clone(), None, None);
    let text = serde_json::to_string_pretty(&file)?;
    crate::common::write_staged_file(&a.out, text.as_bytes(), a.force)?;
    tracing::info!(
        "wrote {} (camera {}×{}, projector {}×{}, baseline {:.1} mm)",
        a.out.display(),
        calib.camera.width,
        calib.camera.height,
        calib.projector.width,
        calib.projector.height,
        calib.extrinsics.baseline()
    );
    Ok(())
}
