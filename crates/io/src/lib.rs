//! Files: capture folders with their manifest (`capture.json`), PNG images, calibration JSON,
//! PLY point clouds, NPY arrays, and output directories that appear whole or not at all.
//!
//! Every reader of outside bytes checks sizes before allocating (see [`limits`]).
//!
//! # Capture folder (the contract of `fringecast simulate` and of real captures)
//!
//! ```text
//! DIR/capture.json                      the manifest (CaptureManifest)
//! DIR/rig.json                          calibration (virtual rig: the true one), optional
//! DIR/frame_NNNNNN/img_KK.png           8-bit (or 16-bit) grey captures in pattern order
//! DIR/frame_NNNNNN/truth_xyz.npy        ground truth, H×W×3 float32 mm, NaN where no surface
//! DIR/frame_NNNNNN/truth_texture.png    ground-truth texture (RGB8), virtual rig only
//! DIR/frame_NNNNNN/truth_lit.png        255 lit, 128 surface the projector cannot reach, 0 none
//! ```

pub mod capture;
pub mod error;
pub mod image;
pub mod limits;
pub mod npy;
pub mod output;
pub mod ply;

pub use capture::{CaptureFolder, CaptureManifest, FrameBuffers, FrameSlices};
pub use error::IoError;
pub use output::StagedDir;

use std::path::Path;

use fringecast_core::Calibration;

/// Read and validate a calibration JSON file (`rig.json` or `calibration.json`).
pub fn read_calibration(path: &Path) -> Result<Calibration, IoError> {
    let bytes = limits::read_limited(path, limits::MAX_JSON_BYTES)?;
    let calib: Calibration = serde_json::from_slice(&bytes).map_err(|e| IoError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    calib.validate().map_err(|e| IoError::Invalid {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(calib)
}

/// Whether `path` names an OpenCV FileStorage calibration (`.yml`, `.yaml`, `.xml`), which
/// `fringecast-calib` reads; any other file is fringecast JSON ([`read_calibration`]).
pub fn is_opencv_calibration(path: &Path) -> bool {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    matches!(ext.as_deref(), Some("yml" | "yaml" | "xml"))
}

/// The calibration file of a capture folder: `calib` when given, else `DIR/rig.json` (an
/// error naming the option when there is none).
pub fn capture_calibration_path(
    dir: &Path,
    calib: Option<&Path>,
) -> Result<std::path::PathBuf, IoError> {
    match calib {
        Some(p) => Ok(p.to_path_buf()),
        None => {
            let p = dir.join("rig.json");
            if p.is_file() {
                Ok(p)
            } else {
                Err(IoError::Invalid {
                    path: dir.to_path_buf(),
                    message: "has no rig.json: pass the rig's calibration with --calib FILE".into(),
                })
            }
        }
    }
}

/// Write a calibration as pretty JSON.
pub fn write_calibration(path: &Path, calib: &Calibration) -> Result<(), IoError> {
    let s = serde_json::to_string_pretty(calib).map_err(|e| IoError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    output::write_file(path, s.as_bytes())
}
