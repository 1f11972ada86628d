//! Reading a calibration in any supported format, for every command that needs one.
//!
//! * fringecast JSON (`rig.json`, `calibration.json`, a [`crate::CalibrationFile`]): any
//!   extension but the ones below;
//! * OpenCV FileStorage, `.yml` / `.yaml` / `.xml` (K1, D1, K2, D2, R, T and the image sizes;
//!   see [`crate::yaml`]).

use std::path::{Path, PathBuf};

use fringecast_core::Calibration;

use crate::error::CalibError;
use crate::yaml::YamlImport;

fn file_error(path: &Path, message: impl std::fmt::Display) -> CalibError {
    CalibError::File(format!("{}: {message}", path.display()))
}

/// Read a calibration file: fringecast JSON, or OpenCV YAML/XML by its extension.
pub fn read_any_calibration(path: &Path) -> Result<Calibration, CalibError> {
    read_any_calibration_with(path, &YamlImport::default())
}

/// [`read_any_calibration`] with extra OpenCV key names and fallback image sizes
/// ([`YamlImport`]; they apply to OpenCV files only).
pub fn read_any_calibration_with(
    path: &Path,
    opts: &YamlImport,
) -> Result<Calibration, CalibError> {
    match fringecast_io::is_opencv_calibration(path) {
        true => {
            let bytes =
                fringecast_io::limits::read_limited(path, crate::yaml::MAX_YAML_BYTES as u64)
                    .map_err(|e| file_error(path, e))?;
            let text = String::from_utf8(bytes).map_err(|_| file_error(path, "not UTF-8 text"))?;
            crate::yaml::from_opencv_yaml_with(&text, opts).map_err(|e| file_error(path, e))
        }
        // the io error names the path already
        false => fringecast_io::read_calibration(path).map_err(|e| CalibError::File(e.to_string())),
    }
}

/// The calibration of a capture folder: the file `calib` when given, else `DIR/rig.json`.
/// Returns the path read and the calibration.
pub fn capture_calibration(
    dir: &Path,
    calib: Option<&Path>,
) -> Result<(PathBuf, Calibration), CalibError> {
    let path = fringecast_io::capture_calibration_path(dir, calib)
        .map_err(|e| CalibError::File(e.to_string()))?;
    let c = read_any_calibration(&path)?;
    Ok((path, c))
}
