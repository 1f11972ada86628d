//! OpenCV FileStorage calibrations and the import forms of `fringecast import-calibration`
//! (crates/cli/src/cmd/import_calibration.rs), on `fringecast-calib` (OpenCV for YAML/XML;
//! the text-matrix import is plain Rust in the same crate).

use std::path::{Path, PathBuf};

use numpy::{PyArrayMethods, PyUntypedArrayMethods};

use pyo3::prelude::*;

use fringecast_calib::import::{self, ImportOptions, PoseConvention, TextMatrix};
use fringecast_calib::yaml::YamlImport;
use fringecast_calib::CalibError;
use fringecast_core::{Calibration as CoreCalibration, DepthRange};

use super::{Error, Res};

/// A calibration error: bad input (files that cannot be opened are checked before, see
/// [`read_calibration`]).
pub(crate) fn calib_err(e: CalibError) -> Error {
    Error::Input(e.to_string())
}

/// Read a calibration file as every command does: fringecast JSON, or OpenCV YAML/XML by its
/// extension (with `yaml`'s extra key names and sizes).
pub(crate) fn read_calibration(path: &Path, yaml: &YamlImport) -> Res<CoreCalibration> {
    if !fringecast_io::is_opencv_calibration(path) {
        return fringecast_io::read_calibration(path).map_err(super::io_err);
    }
    if let Err(e) = std::fs::File::open(path) {
        return Err(Error::File(format!("{}: {e}", path.display())));
    }
    fringecast_calib::read_any_calibration_with(path, yaml).map_err(calib_err)
}

/// `YamlImport` from the Python arguments: `keys` a {role: key} mapping.
pub(crate) fn yaml_import(
    keys: Option<Vec<(String, String)>>,
    camera_size: Option<(usize, usize)>,
    projector_size: Option<(usize, usize)>,
) -> Res<YamlImport> {
    let keys = match keys {
        Some(k) => {
            // the command line's role=key,… grammar checks the roles and names them
            let text = k
                .iter()
                .map(|(r, v)| {
                    if r.contains([',', '=']) || v.contains([',', '=']) || v.trim().is_empty() {
                        Err(Error::Input(format!(
                            "keys: {r:?}: {v:?} is not a role and a key name"
                        )))
                    } else {
                        Ok(format!("{r}={v}"))
                    }
                })
                .collect::<Res<Vec<_>>>()?
                .join(",");
            YamlImport::parse_keys(&text).map_err(calib_err)?
        }
        None => Vec::new(),
    };
    Ok(YamlImport {
        keys,
        camera_size,
        projector_size,
    })
}

pub(crate) fn options(
    convention: &str,
    unit_mm: f64,
    depth_range: Option<(f64, f64)>,
) -> Res<ImportOptions> {
    let convention = match convention {
        "camera-to-projector" => PoseConvention::CameraToProjector,
        "projector-to-camera" => PoseConvention::ProjectorToCamera,
        c => {
            return Err(Error::Input(format!(
                "convention is {c:?}, expected \"camera-to-projector\" or \"projector-to-camera\""
            )))
        }
    };
    Ok(ImportOptions {
        convention,
        unit_mm,
        depth_range: depth_range.map(|(z_min, z_max)| DepthRange { z_min, z_max }),
    })
}

/// A matrix argument: a path to a text matrix file (read as `import-calibration` reads it),
/// or an array-like of numbers (1-D: one row).
pub(crate) fn matrix(what: &str, m: &Bound<'_, PyAny>) -> Res<TextMatrix> {
    if let Ok(p) = m.extract::<PathBuf>() {
        return read_matrix(&p);
    }
    let np = m
        .py()
        .import("numpy")
        .map_err(|e| Error::Input(e.to_string()))?;
    let a = np
        .call_method1("ascontiguousarray", (m, "float64"))
        .map_err(|e| Error::Input(format!("{what}: not a path nor an array of numbers ({e})")))?;
    let a = a
        .cast_into::<numpy::PyArrayDyn<f64>>()
        .map_err(|e| Error::Input(format!("{what}: {e}")))?;
    let shape = a.shape().to_vec();
    let (rows, cols) = match shape.as_slice() {
        [n] => (1, *n),
        [r, c] => (*r, *c),
        s => {
            return Err(Error::Input(format!(
                "{what}: an array of {} dimensions, expected 1 or 2",
                s.len()
            )))
        }
    };
    let ro = a.readonly();
    let data: Vec<f64> = ro
        .as_slice()
        .map_err(|_| Error::Input(format!("{what}: cannot read the array")))?
        .to_vec();
    if data.is_empty() {
        return Err(Error::Input(format!("{what}: an empty array")));
    }
    if let Some(v) = data.iter().find(|v| !v.is_finite()) {
        return Err(Error::Input(format!("{what}: {v} is not a finite number")));
    }
    Ok(TextMatrix { rows, cols, data })
}

fn read_matrix(path: &Path) -> Res<TextMatrix> {
    let bytes = fringecast_io::limits::read_limited(path, import::MAX_MATRIX_BYTES as u64)
        .map_err(super::io_err)?;
    let text = String::from_utf8(bytes)
        .map_err(|_| Error::Input(format!("{}: not UTF-8 text", path.display())))?;
    import::parse_text_matrix(&path.display().to_string(), &text).map_err(calib_err)
}

fn opt(what: &str, m: Option<&Bound<'_, PyAny>>) -> Res<Option<TextMatrix>> {
    m.map(|m| matrix(what, m)).transpose()
}

/// The import of `import-calibration --camera-matrix … --projector-matrix …` with one of the
/// three pose forms.
#[allow(clippy::too_many_arguments)]
pub(crate) fn from_matrices(
    camera_matrix: &Bound<'_, PyAny>,
    projector_matrix: &Bound<'_, PyAny>,
    camera_size: (usize, usize),
    projector_size: (usize, usize),
    camera_distortion: Option<&Bound<'_, PyAny>>,
    projector_distortion: Option<&Bound<'_, PyAny>>,
    rotation: Option<&Bound<'_, PyAny>>,
    translation: Option<&Bound<'_, PyAny>>,
    pose: Option<&Bound<'_, PyAny>>,
    camera_pose: Option<&Bound<'_, PyAny>>,
    projector_pose: Option<&Bound<'_, PyAny>>,
    opts: ImportOptions,
) -> Res<CoreCalibration> {
    let cam = import::intrinsics(
        "camera",
        &matrix("camera_matrix", camera_matrix)?,
        opt("camera_distortion", camera_distortion)?.as_ref(),
        camera_size,
    )
    .map_err(calib_err)?;
    let proj = import::intrinsics(
        "projector",
        &matrix("projector_matrix", projector_matrix)?,
        opt("projector_distortion", projector_distortion)?.as_ref(),
        projector_size,
    )
    .map_err(calib_err)?;
    let forms = [
        rotation.is_some() || translation.is_some(),
        pose.is_some(),
        camera_pose.is_some() || projector_pose.is_some(),
    ];
    if forms.iter().filter(|f| **f).count() != 1 {
        return Err(Error::Input(
            "expected one pose: rotation= and translation=, pose=, or camera_pose= and \
             projector_pose="
                .into(),
        ));
    }
    let (pose, opts) = match (rotation, translation, pose, camera_pose, projector_pose) {
        (Some(r), Some(t), None, None, None) => (
            (
                import::rotation("rotation", &matrix("rotation", r)?).map_err(calib_err)?,
                import::translation("translation", &matrix("translation", t)?)
                    .map_err(calib_err)?,
            ),
            opts,
        ),
        (None, None, Some(p), None, None) => (
            import::pose("pose", &matrix("pose", p)?).map_err(calib_err)?,
            opts,
        ),
        (None, None, None, Some(c), Some(p)) => {
            let cp = import::pose("camera pose", &matrix("camera_pose", c)?).map_err(calib_err)?;
            let pp =
                import::pose("projector pose", &matrix("projector_pose", p)?).map_err(calib_err)?;
            (
                import::from_world_poses(cp, pp),
                ImportOptions {
                    convention: PoseConvention::CameraToProjector,
                    ..opts
                },
            )
        }
        (Some(_), None, ..) | (None, Some(_), ..) => {
            return Err(Error::Input(
                "rotation= and translation= go together".into(),
            ))
        }
        _ => {
            return Err(Error::Input(
                "camera_pose= and projector_pose= go together".into(),
            ))
        }
    };
    import::assemble(cam, proj, pose, opts).map_err(calib_err)
}

/// The import of `import-calibration --camera-projection … --projector-projection …`.
pub(crate) fn from_projections(
    camera_projection: &Bound<'_, PyAny>,
    projector_projection: &Bound<'_, PyAny>,
    camera_size: (usize, usize),
    projector_size: (usize, usize),
    camera_distortion: Option<&Bound<'_, PyAny>>,
    projector_distortion: Option<&Bound<'_, PyAny>>,
    opts: ImportOptions,
) -> Res<CoreCalibration> {
    let name = |what: &str, m: &Bound<'_, PyAny>| match m.extract::<PathBuf>() {
        Ok(p) => format!("{what} {}", p.display()),
        Err(_) => what.to_string(),
    };
    let (kc, world_c) = import::decompose_projection(
        &name("camera projection", camera_projection),
        &matrix("camera_projection", camera_projection)?,
    )
    .map_err(calib_err)?;
    let (kp, world_p) = import::decompose_projection(
        &name("projector projection", projector_projection),
        &matrix("projector_projection", projector_projection)?,
    )
    .map_err(calib_err)?;
    let cam = import::intrinsics(
        "camera",
        &kc,
        opt("camera_distortion", camera_distortion)?.as_ref(),
        camera_size,
    )
    .map_err(calib_err)?;
    let proj = import::intrinsics(
        "projector",
        &kp,
        opt("projector_distortion", projector_distortion)?.as_ref(),
        projector_size,
    )
    .map_err(calib_err)?;
    import::assemble(
        cam,
        proj,
        import::from_world_poses(world_c, world_p),
        ImportOptions {
            convention: PoseConvention::CameraToProjector,
            ..opts
        },
    )
    .map_err(calib_err)
}

/// `import-calibration --opencv FILE`: read it (YAML/XML, or fringecast JSON) and reinterpret
/// its pose by `opts`.
pub(crate) fn import_opencv(
    path: &Path,
    yaml: &YamlImport,
    opts: ImportOptions,
) -> Res<CoreCalibration> {
    if !yaml.keys.is_empty() && !fringecast_io::is_opencv_calibration(path) {
        return Err(Error::Input(format!(
            "{}: keys apply to OpenCV FileStorage files (.yml, .yaml or .xml)",
            path.display()
        )));
    }
    let c = read_calibration(path, yaml)?;
    import::reinterpret(c, opts).map_err(|e| Error::Input(format!("{}: {e}", path.display())))
}
