//! `fringecast._native`: the Python extension module of fringecast (PyO3 + numpy).
//!
//! The Python package `fringecast` (python/fringecast) re-exports everything here; its
//! `__init__.pyi` is the typed API. Images come in as numpy arrays borrowed without a copy
//! (C-contiguous `uint8`/`uint16`), the GIL is released while a frame is computed, and each
//! `Sensor` owns its pipeline and frame buffers, reused from frame to frame.
//!
//! Errors: every library error becomes an instance of `fringecast.InvalidInputError`
//! (a `ValueError`) or `fringecast.FileError` (an `OSError`), both subclasses of
//! `fringecast.FringecastError`, with the library's message. Nothing here panics on input.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyList, PyTuple};

use fringecast_codec::{Container, EncoderConfig, FrameLayout, Limits, TextureMode};
use fringecast_core::{Calibration as CoreCalibration, FringeAxis, PatternSet as CorePatternSet};
use fringecast_geometry::{Frame3d, Frame3dMut, Sensor as CoreSensor, SensorConfig};
use fringecast_io::{CaptureFolder, FrameBuffers};
use fringecast_phase::correspondence::{Correspondence, DecodeConfig, Decoder};
use fringecast_phase::Thresholds;

// ---- errors ----

/// An error of the Python API: which exception class, and the message.
#[derive(Debug)]
enum Error {
    /// Bad input (`fringecast.InvalidInputError`, a `ValueError`).
    Input(String),
    /// A file that cannot be read or written (`fringecast.FileError`, an `OSError`).
    File(String),
    /// A live stream that cannot be reached or ended (`fringecast.StreamError`, a
    /// `ConnectionError`).
    #[cfg_attr(not(feature = "video"), allow(dead_code))]
    Stream(String),
    /// No answer from a live stream in time (`fringecast.StreamTimeout`, a `StreamError` and a
    /// `TimeoutError`).
    #[cfg_attr(not(feature = "video"), allow(dead_code))]
    Timeout(String),
}

impl From<Error> for PyErr {
    fn from(e: Error) -> PyErr {
        let (class, msg) = match e {
            Error::Input(m) => ("InvalidInputError", m),
            Error::File(m) => ("FileError", m),
            Error::Stream(m) => ("StreamError", m),
            Error::Timeout(m) => ("StreamTimeout", m),
        };
        Python::attach(|py| {
            match py
                .import("fringecast._errors")
                .and_then(|m| m.getattr(class))
                .and_then(|c| c.call1((msg.clone(),)))
            {
                Ok(inst) => PyErr::from_value(inst),
                Err(e) => e,
            }
        })
    }
}

fn input(e: impl std::fmt::Display) -> Error {
    Error::Input(e.to_string())
}

fn io_err(e: fringecast_io::IoError) -> Error {
    use fringecast_io::IoError as E;
    match e {
        E::Os { .. } | E::Exists { .. } => Error::File(e.to_string()),
        _ => Error::Input(e.to_string()),
    }
}

type Res<T> = Result<T, Error>;

#[cfg(not(feature = "calibration"))]
fn no_opencv() -> Error {
    Error::Input(
        "OpenCV calibrations need the package's `calibration` feature (this build has none)".into(),
    )
}

#[cfg(feature = "calibration")]
mod calib;
#[cfg(feature = "video")]
mod live;

// ---- calibration ----

/// A camera + projector calibration (fringecast's calibration.json / rig.json).
#[pyclass(module = "fringecast._native", frozen)]
#[derive(Clone, Debug)]
struct Calibration {
    inner: CoreCalibration,
}

fn mat3(py: Python<'_>, m: [[f64; 3]; 3]) -> Bound<'_, PyArray2<f64>> {
    let v: Vec<f64> = m.iter().flatten().copied().collect();
    Array2::from_shape_vec((3, 3), v)
        .unwrap_or_else(|_| Array2::zeros((3, 3)))
        .into_pyarray(py)
}

#[pymethods]
impl Calibration {
    /// Read a calibration file, validated: fringecast JSON (calibration.json, rig.json), or
    /// OpenCV FileStorage YAML/XML by its extension (.yml, .yaml, .xml; the keys of
    /// `fringecast import-calibration --opencv`), as every command reads `--calib`.
    /// For OpenCV files: `keys` maps roles to further key names ({"projector_matrix": "M4"},
    /// the command line's `--keys`), `camera_size`/`projector_size` (width, height) are used
    /// when the file has none.
    #[staticmethod]
    #[pyo3(signature = (path, *, keys=None, camera_size=None, projector_size=None))]
    fn load(
        path: PathBuf,
        keys: Option<std::collections::BTreeMap<String, String>>,
        camera_size: Option<(usize, usize)>,
        projector_size: Option<(usize, usize)>,
    ) -> PyResult<Self> {
        #[cfg(feature = "calibration")]
        {
            let yaml = calib::yaml_import(
                keys.map(|k| k.into_iter().collect()),
                camera_size,
                projector_size,
            )?;
            Ok(Self {
                inner: calib::read_calibration(&path, &yaml)?,
            })
        }
        #[cfg(not(feature = "calibration"))]
        {
            if fringecast_io::is_opencv_calibration(&path) {
                return Err(no_opencv().into());
            }
            if keys.is_some() || camera_size.is_some() || projector_size.is_some() {
                return Err(Error::Input(
                    "keys, camera_size and projector_size apply to OpenCV files".into(),
                )
                .into());
            }
            Ok(Self {
                inner: fringecast_io::read_calibration(&path).map_err(io_err)?,
            })
        }
    }

    /// Parse OpenCV FileStorage text (YAML or XML) as `load` reads a .yml file.
    #[staticmethod]
    #[pyo3(signature = (text, *, keys=None, camera_size=None, projector_size=None))]
    fn from_opencv_yaml(
        text: &str,
        keys: Option<std::collections::BTreeMap<String, String>>,
        camera_size: Option<(usize, usize)>,
        projector_size: Option<(usize, usize)>,
    ) -> PyResult<Self> {
        #[cfg(feature = "calibration")]
        {
            let yaml = calib::yaml_import(
                keys.map(|k| k.into_iter().collect()),
                camera_size,
                projector_size,
            )?;
            Ok(Self {
                inner: fringecast_calib::from_opencv_yaml_with(text, &yaml)
                    .map_err(calib::calib_err)?,
            })
        }
        #[cfg(not(feature = "calibration"))]
        {
            let _ = (text, keys, camera_size, projector_size);
            Err(no_opencv().into())
        }
    }

    /// The calibration as OpenCV FileStorage YAML (K1, D1, K2, D2, R, T, the sizes and the
    /// depth range: what `fringecast calibrate --yaml` writes; 17 significant digits, so
    /// reading it back gives this calibration exactly).
    fn to_opencv_yaml(&self) -> PyResult<String> {
        #[cfg(feature = "calibration")]
        {
            Ok(fringecast_calib::to_opencv_yaml(&self.inner).map_err(calib::calib_err)?)
        }
        #[cfg(not(feature = "calibration"))]
        {
            Err(no_opencv().into())
        }
    }

    /// `fringecast import-calibration --opencv PATH`: an OpenCV FileStorage file (or
    /// fringecast JSON) whose pose is `convention` ("camera-to-projector": X_p = R X_c + t,
    /// "projector-to-camera": inverted), its translations in units of `unit_mm` millimetres,
    /// with `depth_range` (z_min, z_max) recorded when given. `keys`, `camera_size`,
    /// `projector_size` as for `load`.
    #[staticmethod]
    #[pyo3(signature = (path, *, keys=None, camera_size=None, projector_size=None,
        convention="camera-to-projector", unit_mm=1.0, depth_range=None))]
    fn import_opencv(
        path: PathBuf,
        keys: Option<std::collections::BTreeMap<String, String>>,
        camera_size: Option<(usize, usize)>,
        projector_size: Option<(usize, usize)>,
        convention: &str,
        unit_mm: f64,
        depth_range: Option<(f64, f64)>,
    ) -> PyResult<Self> {
        #[cfg(feature = "calibration")]
        {
            let yaml = calib::yaml_import(
                keys.map(|k| k.into_iter().collect()),
                camera_size,
                projector_size,
            )?;
            let opts = calib::options(convention, unit_mm, depth_range)?;
            Ok(Self {
                inner: calib::import_opencv(&path, &yaml, opts)?,
            })
        }
        #[cfg(not(feature = "calibration"))]
        {
            let _ = (
                path,
                keys,
                camera_size,
                projector_size,
                convention,
                unit_mm,
                depth_range,
            );
            Err(no_opencv().into())
        }
    }

    /// `fringecast import-calibration --camera-matrix … --projector-matrix …`: 3×3
    /// intrinsics (+ distortion k1 k2 p1 p2 k3) and one pose: `rotation` (3×3 or Rodrigues)
    /// with `translation`, or `pose` (3×4 [R | t] or 4×4), or the world poses `camera_pose`
    /// and `projector_pose` (3×4 each, combined). Each matrix is an array-like of numbers or
    /// the path of a text matrix file (read as the command reads it). `convention`,
    /// `unit_mm`, `depth_range` as for `import_opencv` (world poses ignore `convention`).
    #[staticmethod]
    #[pyo3(signature = (camera_matrix, projector_matrix, *, camera_size, projector_size,
        camera_distortion=None, projector_distortion=None, rotation=None, translation=None,
        pose=None, camera_pose=None, projector_pose=None, convention="camera-to-projector",
        unit_mm=1.0, depth_range=None))]
    #[allow(clippy::too_many_arguments)]
    fn import_matrices(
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
        convention: &str,
        unit_mm: f64,
        depth_range: Option<(f64, f64)>,
    ) -> PyResult<Self> {
        #[cfg(feature = "calibration")]
        {
            let opts = calib::options(convention, unit_mm, depth_range)?;
            Ok(Self {
                inner: calib::from_matrices(
                    camera_matrix,
                    projector_matrix,
                    camera_size,
                    projector_size,
                    camera_distortion,
                    projector_distortion,
                    rotation,
                    translation,
                    pose,
                    camera_pose,
                    projector_pose,
                    opts,
                )?,
            })
        }
        #[cfg(not(feature = "calibration"))]
        {
            let _ = (
                camera_matrix,
                projector_matrix,
                camera_size,
                projector_size,
                camera_distortion,
                projector_distortion,
                rotation,
                translation,
                pose,
                camera_pose,
                projector_pose,
                convention,
                unit_mm,
                depth_range,
            );
            Err(no_opencv().into())
        }
    }

    /// `fringecast import-calibration --camera-projection … --projector-projection …`: one
    /// 3×4 projection matrix P = K [R | t] per device, world → pixels, in one world frame
    /// (decomposed, the two world poses combined); distortion, `unit_mm` and `depth_range`
    /// as for `import_matrices`.
    #[staticmethod]
    #[pyo3(signature = (camera_projection, projector_projection, *, camera_size,
        projector_size, camera_distortion=None, projector_distortion=None, unit_mm=1.0,
        depth_range=None))]
    #[allow(clippy::too_many_arguments)]
    fn import_projections(
        camera_projection: &Bound<'_, PyAny>,
        projector_projection: &Bound<'_, PyAny>,
        camera_size: (usize, usize),
        projector_size: (usize, usize),
        camera_distortion: Option<&Bound<'_, PyAny>>,
        projector_distortion: Option<&Bound<'_, PyAny>>,
        unit_mm: f64,
        depth_range: Option<(f64, f64)>,
    ) -> PyResult<Self> {
        #[cfg(feature = "calibration")]
        {
            let opts = calib::options("camera-to-projector", unit_mm, depth_range)?;
            Ok(Self {
                inner: calib::from_projections(
                    camera_projection,
                    projector_projection,
                    camera_size,
                    projector_size,
                    camera_distortion,
                    projector_distortion,
                    opts,
                )?,
            })
        }
        #[cfg(not(feature = "calibration"))]
        {
            let _ = (
                camera_projection,
                projector_projection,
                camera_size,
                projector_size,
                camera_distortion,
                projector_distortion,
                unit_mm,
                depth_range,
            );
            Err(no_opencv().into())
        }
    }

    /// Parse a calibration from its JSON text, validated.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let inner: CoreCalibration =
            serde_json::from_str(text).map_err(|e| input(format!("calibration JSON: {e}")))?;
        inner
            .validate()
            .map_err(|e| input(format!("calibration: {e}")))?;
        Ok(Self { inner })
    }

    /// The calibration as pretty JSON text (the format of calibration.json).
    fn to_json(&self) -> PyResult<String> {
        Ok(serde_json::to_string_pretty(&self.inner).map_err(input)?)
    }

    /// Write the calibration: OpenCV YAML for a .yml/.yaml path (`to_opencv_yaml`), else
    /// JSON (`fringecast` writes rig.json the same way).
    fn save(&self, path: PathBuf) -> PyResult<()> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("yml" | "yaml") => {
                let text = self.to_opencv_yaml()?;
                Ok(fringecast_io::output::write_file(&path, text.as_bytes()).map_err(io_err)?)
            }
            Some("xml") => Err(Error::Input(format!(
                "{}: OpenCV XML is read, not written: save as .yml",
                path.display()
            ))
            .into()),
            _ => Ok(fringecast_io::write_calibration(&path, &self.inner).map_err(io_err)?),
        }
    }

    /// The virtual rig's calibration (the rig `fringecast simulate` renders with).
    #[staticmethod]
    fn virtual_rig() -> Self {
        Self {
            inner: fringecast_sim::default_rig(),
        }
    }

    /// Camera matrix K (3×3 float64).
    #[getter]
    fn camera_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat3(py, self.inner.camera.matrix())
    }

    /// Projector matrix K (3×3 float64).
    #[getter]
    fn projector_matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat3(py, self.inner.projector.matrix())
    }

    /// Camera Brown distortion (k1, k2, p1, p2, k3), float64.
    #[getter]
    fn camera_distortion<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_vec(self.inner.camera.distortion.to_array().to_vec()).into_pyarray(py)
    }

    /// Projector Brown distortion (k1, k2, p1, p2, k3), float64.
    #[getter]
    fn projector_distortion<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_vec(self.inner.projector.distortion.to_array().to_vec()).into_pyarray(py)
    }

    /// Rotation R from the camera frame to the projector frame (3×3 float64).
    #[getter]
    fn rotation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let r = self.inner.extrinsics.rotation;
        mat3(py, [r[0], r[1], r[2]])
    }

    /// Translation t (mm) from the camera frame to the projector frame (float64, 3).
    #[getter]
    fn translation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_vec(self.inner.extrinsics.translation.to_vec()).into_pyarray(py)
    }

    /// Camera image size (width, height).
    #[getter]
    fn camera_size(&self) -> (usize, usize) {
        (self.inner.camera.width, self.inner.camera.height)
    }

    /// Projector image size (width, height).
    #[getter]
    fn projector_size(&self) -> (usize, usize) {
        (self.inner.projector.width, self.inner.projector.height)
    }

    /// The depth range (z_min, z_max) in mm, or None.
    #[getter]
    fn depth_range(&self) -> Option<(f64, f64)> {
        self.inner.depth_range.map(|d| (d.z_min, d.z_max))
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }

    fn __repr__(&self) -> String {
        format!(
            "Calibration(camera={}x{}, projector={}x{})",
            self.inner.camera.width,
            self.inner.camera.height,
            self.inner.projector.width,
            self.inner.projector.height
        )
    }
}

// ---- patterns ----

fn parse_axis(axis: &str) -> Res<FringeAxis> {
    match axis {
        "x" => Ok(FringeAxis::X),
        "y" => Ok(FringeAxis::Y),
        other => Err(Error::Input(format!(
            "axis is {other:?}, expected \"x\" or \"y\""
        ))),
    }
}

/// A projector pattern set (the `patterns` object of capture.json).
#[pyclass(module = "fringecast._native", frozen)]
#[derive(Clone, Debug)]
struct PatternSet {
    inner: CorePatternSet,
}

#[pymethods]
impl PatternSet {
    /// The paper's set: three-step phase shifts at period `t1`, then at `t2`, along `axis`
    /// (`fringecast simulate` uses 1140×912, "x", 36, 380).
    #[staticmethod]
    #[pyo3(signature = (width=1140, height=912, axis="x", t1=36.0, t2=380.0))]
    fn two_frequency(width: usize, height: usize, axis: &str, t1: f64, t2: f64) -> PyResult<Self> {
        let inner = CorePatternSet::two_frequency(width, height, parse_axis(axis)?, t1, t2);
        inner.validate().map_err(input)?;
        Ok(Self { inner })
    }

    /// Parse a pattern set from JSON text (any set capture.json can hold), validated.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let inner: CorePatternSet =
            serde_json::from_str(text).map_err(|e| input(format!("pattern set JSON: {e}")))?;
        inner.validate().map_err(input)?;
        Ok(Self { inner })
    }

    /// The set as JSON text.
    fn to_json(&self) -> PyResult<String> {
        Ok(serde_json::to_string_pretty(&self.inner).map_err(input)?)
    }

    /// Number of images per 3D frame.
    #[getter]
    fn image_count(&self) -> usize {
        self.inner.image_count()
    }

    /// Projector size (width, height).
    #[getter]
    fn projector_size(&self) -> (usize, usize) {
        (self.inner.projector_width, self.inner.projector_height)
    }

    /// The projector images as an (N, H, W) uint8 array (what `fringecast patterns` writes
    /// as pat_NN.png).
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let set = self.inner.clone();
        let imgs = py
            .detach(|| fringecast_phase::pattern::render_set(&set))
            .map_err(input)?;
        let (w, h) = (set.projector_width, set.projector_height);
        let mut v = Vec::with_capacity(imgs.len() * w * h);
        for p in &imgs {
            v.extend_from_slice(p.as_slice());
        }
        stack(py, v, imgs.len(), h, w)
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner == other.inner
    }

    fn __repr__(&self) -> String {
        format!(
            "PatternSet({} images, projector {}x{})",
            self.inner.image_count(),
            self.inner.projector_width,
            self.inner.projector_height
        )
    }
}

fn stack<T: numpy::Element>(
    py: Python<'_>,
    v: Vec<T>,
    n: usize,
    h: usize,
    w: usize,
) -> PyResult<Bound<'_, PyArray3<T>>> {
    Ok(Array3::from_shape_vec((n, h, w), v)
        .map_err(input)?
        .into_pyarray(py))
}

// ---- capture folders ----

/// A capture folder (capture.json + images), read frame by frame.
#[pyclass(module = "fringecast._native", frozen)]
#[derive(Debug)]
struct Capture {
    folder: CaptureFolder,
}

#[pymethods]
impl Capture {
    /// Open `dir` with `dir/capture.json`, or with `manifest` (a capture.json elsewhere).
    #[new]
    #[pyo3(signature = (dir, manifest=None))]
    fn new(dir: PathBuf, manifest: Option<PathBuf>) -> PyResult<Self> {
        let folder = CaptureFolder::open_any(&dir, manifest.as_deref()).map_err(io_err)?;
        Ok(Self { folder })
    }

    /// Number of 3D frames.
    #[getter]
    fn frames(&self) -> usize {
        self.folder.manifest.frames
    }

    /// Image size (width, height).
    #[getter]
    fn size(&self) -> (usize, usize) {
        (self.folder.manifest.width, self.folder.manifest.height)
    }

    /// Bits per sample (8 or up to 16).
    #[getter]
    fn bit_depth(&self) -> u8 {
        self.folder.manifest.bit_depth
    }

    /// Frames per second.
    #[getter]
    fn frame_rate(&self) -> f64 {
        self.folder.manifest.frame_rate
    }

    /// The Bayer layout ("rggb", …) of a colour camera, or None.
    #[getter]
    fn bayer(&self) -> Option<String> {
        self.folder
            .manifest
            .bayer
            .and_then(|b| serde_json::to_value(b).ok())
            .and_then(|v| v.as_str().map(str::to_string))
    }

    /// The pattern set of the capture.
    #[getter]
    fn patterns(&self) -> PatternSet {
        PatternSet {
            inner: self.folder.manifest.patterns.clone(),
        }
    }

    /// The capture's calibration: `calib` when given (JSON, or OpenCV YAML/XML), else
    /// `dir/rig.json`.
    #[pyo3(signature = (calib=None))]
    fn calibration(&self, calib: Option<PathBuf>) -> PyResult<Calibration> {
        let p = fringecast_io::capture_calibration_path(&self.folder.root, calib.as_deref())
            .map_err(io_err)?;
        Calibration::load(p, None, None, None)
    }

    /// The images of frame `i` as an (N, H, W) array, uint8 for 8-bit captures, else uint16.
    fn read_frame<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyAny>> {
        let m = &self.folder.manifest;
        if i >= m.frames {
            return Err(Error::Input(format!(
                "frame {i} does not exist: the capture has {} frame(s)",
                m.frames
            ))
            .into());
        }
        let mut bufs = self.folder.frame_buffers();
        py.detach(|| self.folder.read_frame(i, &mut bufs))
            .map_err(io_err)?;
        let (w, h) = (m.width, m.height);
        Ok(match bufs {
            FrameBuffers::U8(b) => {
                let n = b.len();
                stack(py, b.concat(), n, h, w)?.into_any()
            }
            FrameBuffers::U16(b) => {
                let n = b.len();
                stack(py, b.concat(), n, h, w)?.into_any()
            }
        })
    }
}

// ---- images in ----

/// Borrowed images of one frame: the numpy borrows keep the memory alive and unchanged.
enum Borrowed<'py> {
    U8(Vec<PyReadonlyArrayDyn<'py, u8>>),
    U16(Vec<PyReadonlyArrayDyn<'py, u16>>),
}

/// Slices of one frame, one per image, borrowed from [`Borrowed`].
enum Slices<'a> {
    U8(Vec<&'a [u8]>),
    U16(Vec<&'a [u16]>),
}

fn dtype_name(a: &Bound<'_, PyUntypedArray>) -> String {
    a.dtype()
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// Accept an (N, H, W) array or a sequence of (H, W) arrays, uint8 or uint16, C-contiguous.
fn borrow_images<'py>(images: &Bound<'py, PyAny>) -> Res<(Borrowed<'py>, usize, usize, usize)> {
    let arrays: Vec<Bound<'py, PyAny>> =
        if images.is_instance_of::<PyList>() || images.is_instance_of::<PyTuple>() {
            images
                .try_iter()
                .map_err(|e| input(format!("images: {e}")))?
                .collect::<PyResult<_>>()
                .map_err(|e| input(format!("images: {e}")))?
        } else {
            vec![images.clone()]
        };
    let stacked = !(images.is_instance_of::<PyList>() || images.is_instance_of::<PyTuple>());
    let want = if stacked { 3 } else { 2 };
    let what = if stacked {
        "an (N, H, W) array"
    } else {
        "a list of (H, W) arrays"
    };
    if arrays.is_empty() {
        return Err(Error::Input("images: the list is empty".into()));
    }
    let mut shape: Option<Vec<usize>> = None;
    let mut u8s = Vec::new();
    let mut u16s = Vec::new();
    for (k, a) in arrays.iter().enumerate() {
        let Ok(u) = a.extract::<Bound<'py, PyUntypedArray>>() else {
            return Err(Error::Input(format!(
                "images: expected {what} (numpy uint8 or uint16), got {} at {k}",
                a.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_else(|_| "?".into())
            )));
        };
        if u.ndim() != want {
            return Err(Error::Input(format!(
                "images: expected {what}, got an array of shape {:?}",
                u.shape()
            )));
        }
        if let Some(s) = &shape {
            if s.as_slice() != u.shape() {
                return Err(Error::Input(format!(
                    "images: image {k} has shape {:?}, the first {:?}",
                    u.shape(),
                    s
                )));
            }
        } else {
            shape = Some(u.shape().to_vec());
        }
        if !u.is_c_contiguous() {
            return Err(Error::Input(format!(
                "images: array {k} is not C-contiguous (pass numpy.ascontiguousarray(images))"
            )));
        }
        if let Ok(r) = a.extract::<PyReadonlyArrayDyn<'py, u8>>() {
            u8s.push(r);
        } else if let Ok(r) = a.extract::<PyReadonlyArrayDyn<'py, u16>>() {
            u16s.push(r);
        } else {
            return Err(Error::Input(format!(
                "images: dtype is {}, expected uint8 or uint16",
                dtype_name(&u)
            )));
        }
    }
    if !u8s.is_empty() && !u16s.is_empty() {
        return Err(Error::Input(
            "images: mixed uint8 and uint16 arrays, expected one dtype".into(),
        ));
    }
    let s = shape.unwrap_or_default();
    let (n, h, w) = if stacked {
        (s[0], s[1], s[2])
    } else {
        (arrays.len(), s[0], s[1])
    };
    let b = if u16s.is_empty() {
        Borrowed::U8(u8s)
    } else {
        Borrowed::U16(u16s)
    };
    Ok((b, n, h, w))
}

fn split<'a, T: numpy::Element>(
    arrays: &'a [PyReadonlyArrayDyn<'_, T>],
    n: usize,
    hw: usize,
) -> Res<Vec<&'a [T]>> {
    let mut out = Vec::with_capacity(n);
    for a in arrays {
        let s = a
            .as_slice()
            .map_err(|_| Error::Input("images: array is not C-contiguous".into()))?;
        if arrays.len() == 1 {
            // one (N, H, W) array, or a list of one image
            out.extend(s.chunks_exact(hw.max(1)));
        } else {
            out.push(s);
        }
    }
    Ok(out)
}

impl Borrowed<'_> {
    fn slices(&self, n: usize, hw: usize) -> Res<Slices<'_>> {
        Ok(match self {
            Borrowed::U8(a) => Slices::U8(split(a, n, hw)?),
            Borrowed::U16(a) => Slices::U16(split(a, n, hw)?),
        })
    }
}

// ---- sensing ----

/// One reconstructed frame.
#[pyclass(module = "fringecast._native", frozen)]
#[derive(Debug)]
struct Frame {
    /// XYZ (mm, camera frame), (H, W, 3) float32, NaN where invalid.
    #[pyo3(get)]
    xyz: Py<PyArray3<f32>>,
    /// RGB texture, (H, W, 3) uint8.
    #[pyo3(get)]
    texture: Py<PyArray3<u8>>,
    /// Absolute phase of the high-frequency group (2π c / T1), (H, W) float32, NaN where
    /// invalid.
    #[pyo3(get)]
    phase: Py<PyArray2<f32>>,
    /// Fringe amplitude I'' (DN) of the high-frequency group, (H, W) float32; None for
    /// absolute-coding sets and for frames of the fused fast path (8-bit images, fast=True),
    /// which does not compute it.
    #[pyo3(get)]
    modulation: Option<Py<PyArray2<f32>>>,
    /// Validity mask, (H, W) bool: True where the pixel has a 3D point.
    #[pyo3(get)]
    mask: Py<PyArray2<bool>>,
    /// Number of valid pixels (updated when the frame is reused with `process(…, out=)`).
    valid: AtomicUsize,
}

impl Frame {
    /// A frame of zeros (numpy's calloc: the pages are touched when written).
    fn zeros(py: Python<'_>, w: usize, h: usize, modulation: bool) -> Self {
        Self {
            xyz: PyArray3::zeros(py, [h, w, 3], false).unbind(),
            texture: PyArray3::zeros(py, [h, w, 3], false).unbind(),
            phase: PyArray2::zeros(py, [h, w], false).unbind(),
            modulation: modulation.then(|| PyArray2::zeros(py, [h, w], false).unbind()),
            mask: PyArray2::zeros(py, [h, w], false).unbind(),
            valid: AtomicUsize::new(0),
        }
    }

    /// A copy of the arrays as a [`Frame3d`] (for the encoder).
    fn to_frame3d(&self, py: Python<'_>) -> Res<Frame3d> {
        let xyz = self.xyz.bind(py).readonly();
        let (h, w) = (xyz.shape()[0], xyz.shape()[1]);
        let nc = |what: &str| Error::Input(format!("frame.{what} is not C-contiguous"));
        Ok(Frame3d {
            width: w,
            height: h,
            xyz: xyz.as_slice().map_err(|_| nc("xyz"))?.to_vec(),
            phase: self
                .phase
                .bind(py)
                .readonly()
                .as_slice()
                .map_err(|_| nc("phase"))?
                .to_vec(),
            texture: self
                .texture
                .bind(py)
                .readonly()
                .as_slice()
                .map_err(|_| nc("texture"))?
                .to_vec(),
        })
    }
}

#[pymethods]
impl Frame {
    /// Number of valid pixels.
    #[getter]
    fn valid(&self) -> usize {
        self.valid.load(Ordering::Relaxed)
    }
}

/// Writable views of a [`Frame`]'s arrays, for `process(…, out=frame)`.
struct OutViews<'py> {
    xyz: numpy::PyReadwriteArray3<'py, f32>,
    texture: numpy::PyReadwriteArray3<'py, u8>,
    phase: numpy::PyReadwriteArray2<'py, f32>,
    modulation: Option<numpy::PyReadwriteArray2<'py, f32>>,
    mask: numpy::PyReadwriteArray2<'py, bool>,
}

fn writable<'py, T: numpy::Element, D: numpy::ndarray::Dimension>(
    py: Python<'py>,
    a: &Py<numpy::PyArray<T, D>>,
    what: &str,
) -> Res<numpy::PyReadwriteArray<'py, T, D>> {
    a.bind(py)
        .try_readwrite()
        .map_err(|e| Error::Input(format!("out.{what} cannot be written: {e}")))
}

impl<'py> OutViews<'py> {
    fn new(py: Python<'py>, f: &Frame, w: usize, h: usize) -> Res<Self> {
        let v = Self {
            xyz: writable(py, &f.xyz, "xyz")?,
            texture: writable(py, &f.texture, "texture")?,
            phase: writable(py, &f.phase, "phase")?,
            modulation: f
                .modulation
                .as_ref()
                .map(|m| writable(py, m, "modulation"))
                .transpose()?,
            mask: writable(py, &f.mask, "mask")?,
        };
        let want3 = [h, w, 3];
        let want2 = [h, w];
        let shapes_ok = v.xyz.shape() == want3
            && v.texture.shape() == want3
            && v.phase.shape() == want2
            && v.mask.shape() == want2
            && v.modulation.as_ref().is_none_or(|m| m.shape() == want2);
        if !shapes_ok {
            return Err(Error::Input(format!(
                "out is a frame of another size (xyz {:?}), the sensor's frames are {w}×{h}",
                v.xyz.shape()
            )));
        }
        Ok(v)
    }

    /// The slices to write, checked contiguous.
    #[allow(clippy::type_complexity)]
    fn slices(
        &mut self,
    ) -> Res<(
        &mut [f32],
        &mut [u8],
        &mut [f32],
        Option<&mut [f32]>,
        &mut [bool],
    )> {
        let nc = |what: &str| Error::Input(format!("out.{what} is not C-contiguous"));
        Ok((
            self.xyz.as_slice_mut().map_err(|_| nc("xyz"))?,
            self.texture.as_slice_mut().map_err(|_| nc("texture"))?,
            self.phase.as_slice_mut().map_err(|_| nc("phase"))?,
            match &mut self.modulation {
                Some(m) => Some(m.as_slice_mut().map_err(|_| nc("modulation"))?),
                None => None,
            },
            self.mask.as_slice_mut().map_err(|_| nc("mask"))?,
        ))
    }
}

/// A frame's outputs copied out of the pipeline's buffers (plain Rust, built without the GIL).
struct Owned {
    width: usize,
    height: usize,
    xyz: Vec<f32>,
    texture: Vec<u8>,
    phase: Vec<f32>,
    modulation: Option<Vec<f32>>,
    mask: Vec<bool>,
    valid: usize,
}

impl Owned {
    fn new(f: &Frame3d, amplitude: Option<&[f32]>, valid: usize) -> Self {
        let n = f.width * f.height;
        Self {
            width: f.width,
            height: f.height,
            xyz: f.xyz.clone(),
            texture: f.texture.clone(),
            phase: f.phase.clone(),
            modulation: amplitude.filter(|a| a.len() == n).map(<[f32]>::to_vec),
            mask: f.xyz.chunks_exact(3).map(|p| p[2].is_finite()).collect(),
            valid,
        }
    }

    /// The numpy arrays, taking over the vectors (no copy).
    fn into_py(self, py: Python<'_>) -> PyResult<Frame> {
        let (w, h) = (self.width, self.height);
        let modulation = match self.modulation {
            Some(a) => Some(
                Array2::from_shape_vec((h, w), a)
                    .map_err(input)?
                    .into_pyarray(py)
                    .unbind(),
            ),
            None => None,
        };
        Ok(Frame {
            xyz: Array3::from_shape_vec((h, w, 3), self.xyz)
                .map_err(input)?
                .into_pyarray(py)
                .unbind(),
            texture: Array3::from_shape_vec((h, w, 3), self.texture)
                .map_err(input)?
                .into_pyarray(py)
                .unbind(),
            phase: Array2::from_shape_vec((h, w), self.phase)
                .map_err(input)?
                .into_pyarray(py)
                .unbind(),
            modulation,
            mask: Array2::from_shape_vec((h, w), self.mask)
                .map_err(input)?
                .into_pyarray(py)
                .unbind(),
            valid: AtomicUsize::new(self.valid),
        })
    }
}

#[derive(Debug)]
struct SensorState {
    sensor: CoreSensor,
    processed: bool,
    /// The frame of `_time_native` (allocated on its first call).
    native: Option<Frame3d>,
}

/// The sensing pipeline for one calibration, pattern set and image size.
#[pyclass(module = "fringecast._native", frozen)]
#[derive(Debug)]
struct Sensor {
    calib: CoreCalibration,
    patterns: CorePatternSet,
    width: usize,
    height: usize,
    bit_depth: u8,
    bayer: Option<fringecast_core::CfaPattern>,
    /// The two-frequency pipeline (it has an amplitude I'').
    two_frequency: bool,
    /// It takes the fused fast path for 8-bit images.
    fast: bool,
    state: Mutex<SensorState>,
    /// The frame of the last `process` (for `encode`); locked only with the GIL held, briefly.
    last: Mutex<Option<Py<Frame>>>,
}

fn lock_last(m: &Mutex<Option<Py<Frame>>>) -> std::sync::MutexGuard<'_, Option<Py<Frame>>> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// `FRINGECAST_PY_PROFILE=1`: `process` prints the time of its pieces to stderr.
fn profiling() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var_os("FRINGECAST_PY_PROFILE").is_some_and(|v| v != "0"))
}

fn lock(m: &Mutex<SensorState>) -> std::sync::MutexGuard<'_, SensorState> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

#[pymethods]
impl Sensor {
    /// Build the pipeline. The defaults are those of `fringecast reconstruct`
    /// (Thresholds.SENSING, erode 1, jump fix on, the calibration's z_min).
    #[new]
    #[pyo3(signature = (calibration, patterns, *, size=None, bit_depth=8, bayer=None,
        z_min=None, min_amplitude=None, min_modulation=None, min_contrast=None,
        min_code_contrast=None, erode=1, jump_fix=true, fast=true))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        calibration: &Calibration,
        patterns: &PatternSet,
        size: Option<(usize, usize)>,
        bit_depth: u8,
        bayer: Option<&str>,
        z_min: Option<f64>,
        min_amplitude: Option<f32>,
        min_modulation: Option<f32>,
        min_contrast: Option<f32>,
        min_code_contrast: Option<f32>,
        erode: usize,
        jump_fix: bool,
        fast: bool,
    ) -> PyResult<Self> {
        if !(1..=16).contains(&bit_depth) {
            return Err(Error::Input(format!("bit_depth is {bit_depth}, expected 1 to 16")).into());
        }
        let d = Thresholds::SENSING;
        let t = Thresholds {
            min_amplitude: min_amplitude.unwrap_or(d.min_amplitude),
            min_modulation: min_modulation.unwrap_or(d.min_modulation),
            min_contrast: min_contrast.unwrap_or(d.min_contrast),
            min_code_contrast: min_code_contrast.unwrap_or(d.min_code_contrast),
        };
        let cfg = SensorConfig {
            z_min,
            erode,
            jump_fix,
            fast,
            ..SensorConfig::for_capture(t, bit_depth)
        };
        let c = &calibration.inner;
        let (width, height) = size.unwrap_or((c.camera.width, c.camera.height));
        let bayer = bayer
            .map(fringecast_core::CfaPattern::parse)
            .transpose()
            .map_err(input)?;
        let sensor = CoreSensor::new(c, &patterns.inner, width, height, bayer, cfg)
            .map_err(|e| input(format!("calibration does not fit the capture: {e}")))?;
        Ok(Self {
            calib: c.clone(),
            patterns: patterns.inner.clone(),
            width,
            height,
            bit_depth,
            bayer,
            two_frequency: matches!(sensor, CoreSensor::TwoFrequency(_)),
            fast: matches!(&sensor, CoreSensor::TwoFrequency(r) if r.uses_fast_path()),
            state: Mutex::new(SensorState {
                sensor,
                processed: false,
                native: None,
            }),
            last: Mutex::new(None),
        })
    }

    /// A sensor for a capture folder, as `fringecast reconstruct DIR` builds it.
    #[staticmethod]
    #[pyo3(signature = (capture, calibration=None, **options))]
    fn for_capture(
        py: Python<'_>,
        capture: &Capture,
        calibration: Option<&Calibration>,
        options: Option<&Bound<'_, pyo3::types::PyDict>>,
    ) -> PyResult<Py<Sensor>> {
        let calib = match calibration {
            Some(c) => c.clone(),
            None => capture.calibration(None)?,
        };
        let m = &capture.folder.manifest;
        let kwargs = pyo3::types::PyDict::new(py);
        if let Some(o) = options {
            kwargs.update(o.as_mapping())?;
        }
        kwargs.set_item("size", (m.width, m.height))?;
        kwargs.set_item("bit_depth", m.bit_depth)?;
        kwargs.set_item("bayer", capture.bayer())?;
        let cls = py.get_type::<Sensor>();
        let s = cls.call(
            (
                Py::new(py, calib)?,
                Py::new(
                    py,
                    PatternSet {
                        inner: m.patterns.clone(),
                    },
                )?,
            ),
            Some(&kwargs),
        )?;
        Ok(s.extract::<Py<Sensor>>()?)
    }

    /// Images per 3D frame.
    #[getter]
    fn image_count(&self) -> usize {
        self.patterns.image_count()
    }

    /// Image size (width, height).
    #[getter]
    fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The period behind `Frame.phase` (projector pixels).
    #[getter]
    fn period(&self, py: Python<'_>) -> f64 {
        // never wait for the lock while holding the GIL (process holds it without the GIL)
        py.detach(|| lock(&self.state).sensor.period())
    }

    /// Reconstruct one frame from its images: an (N, H, W) uint8/uint16 array or a list of
    /// (H, W) arrays, C-contiguous, in pattern-set order. The GIL is released meanwhile;
    /// concurrent calls on one sensor run one after the other.
    ///
    /// `out`: a Frame of this sensor's size to write into (the pipeline writes straight into
    /// its arrays, no copy and no new memory per frame); it is returned. Without it each call
    /// returns new arrays (written the same way).
    #[pyo3(signature = (images, *, out=None))]
    fn process(
        &self,
        py: Python<'_>,
        images: &Bound<'_, PyAny>,
        out: Option<Py<Frame>>,
    ) -> PyResult<Py<Frame>> {
        let prof = profiling();
        let tin = prof.then(Instant::now);
        let (b, n, h, w) = borrow_images(images)?;
        if (w, h) != (self.width, self.height) {
            return Err(Error::Input(format!(
                "images are {w}×{h}, the sensor expects {}×{}",
                self.width, self.height
            ))
            .into());
        }
        if n != self.patterns.image_count() {
            return Err(Error::Input(format!(
                "{n} images given, the pattern set has {}",
                self.patterns.image_count()
            ))
            .into());
        }
        let slices = b.slices(n, w * h)?;
        // the fused fast path (8-bit images) does not compute the amplitude I''
        let modulation = self.two_frequency && !(self.fast && matches!(slices, Slices::U8(_)));
        let out = match out {
            Some(o) => o,
            None => Py::new(py, Frame::zeros(py, w, h, modulation))?,
        };
        let target = out.get();
        let mut views = OutViews::new(py, target, w, h)?;
        let (xyz, texture, phase, modulation_out, mask) = views.slices()?;
        let t0 = prof.then(Instant::now);
        let state = &self.state;
        // the pipeline writes straight into the numpy arrays, without the GIL
        let (valid, times) = py.detach(|| -> Res<(usize, [Option<Instant>; 3])> {
            let mut st = lock(state);
            let t1 = prof.then(Instant::now);
            let f = Frame3dMut {
                width: w,
                height: h,
                phase: &mut *phase,
                xyz: &mut *xyz,
                texture: &mut *texture,
                mask: Some(&mut *mask),
            };
            let stats = match &slices {
                Slices::U8(s) => st.sensor.process_into(s, f),
                Slices::U16(s) => st.sensor.process_into(s, f),
            }
            .map_err(input)?;
            st.processed = true;
            let t2 = prof.then(Instant::now);
            if let Some(dst) = modulation_out {
                match &st.sensor {
                    CoreSensor::TwoFrequency(r) if modulation => {
                        let src = r.high_amplitude();
                        if src.len() == dst.len() {
                            dst.copy_from_slice(src);
                        }
                    }
                    _ => dst.fill(f32::NAN),
                }
            }
            let t3 = prof.then(Instant::now);
            Ok((stats.valid, [t1, t2, t3]))
        })?;
        drop(views);
        target.valid.store(valid, Ordering::Relaxed);
        *lock_last(&self.last) = Some(out.clone_ref(py));
        if let (Some(tin), Some(t0), [Some(t1), Some(t2), Some(t3)]) = (tin, t0, times) {
            let us = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e6;
            eprintln!(
                "fringecast-profile: checks+views {:.1} us, detach+lock {:.1} us, \
                 pipeline+mask {:.1} us, modulation {:.1} us, attach+finish {:.1} us",
                us(tin, t0),
                us(t0, t1),
                us(t1, t2),
                us(t2, t3),
                us(t3, Instant::now())
            );
        }
        Ok(out)
    }

    /// For benchmarks: the seconds one `Reconstructor::process` of `images` into a Rust-owned,
    /// reused frame takes inside the extension (what `fast_path_loop` times: no numpy outputs,
    /// no mask, no Python call), so that a script can pair it call by call with `process`.
    fn _time_native(&self, py: Python<'_>, images: &Bound<'_, PyAny>) -> PyResult<f64> {
        let (b, n, h, w) = borrow_images(images)?;
        if (w, h) != (self.width, self.height) || n != self.patterns.image_count() {
            return Err(Error::Input(format!(
                "images: {n} of {w}×{h}, the sensor expects {} of {}×{}",
                self.patterns.image_count(),
                self.width,
                self.height
            ))
            .into());
        }
        let slices = b.slices(n, w * h)?;
        let state = &self.state;
        Ok(py.detach(|| -> Res<f64> {
            let mut st = lock(state);
            let SensorState { sensor, native, .. } = &mut *st;
            let frame = native.get_or_insert_with(|| Frame3d::new(w, h));
            let t = Instant::now();
            match &slices {
                Slices::U8(s) => sensor.process(s, frame),
                Slices::U16(s) => sensor.process(s, frame),
            }
            .map_err(input)?;
            Ok(t.elapsed().as_secs_f64())
        })?)
    }

    /// Encode the last processed frame as a phase-encoded image (PNG or JPEG bytes, the
    /// format `fringecast encode` writes): container "png", "jpeg:Q", "jpeg:Q:420"; layout
    /// "paper", "luma_tiles", "luma_tiles_dual" or "paper_mosaic".
    #[pyo3(signature = (container="png", layout="paper", scale=None, embed_calibration=true))]
    fn encode<'py>(
        &self,
        py: Python<'py>,
        container: &str,
        layout: &str,
        scale: Option<f64>,
        embed_calibration: bool,
    ) -> PyResult<Bound<'py, PyBytes>> {
        let container = Container::parse(container).map_err(input)?;
        let layout = FrameLayout::parse(layout).map_err(input)?;
        let periods: Vec<(FringeAxis, f64)> = self
            .patterns
            .groups
            .iter()
            .filter_map(|g| g.as_phase_shift().map(|p| (p.axis, p.period)))
            .collect();
        let axis = periods.first().map(|p| p.0).unwrap_or(FringeAxis::X);
        let last = lock_last(&self.last)
            .as_ref()
            .map(|f| f.clone_ref(py))
            .ok_or_else(|| {
                Error::Input("encode: no frame processed yet (call process first)".into())
            })?;
        let frame = last.get().to_frame3d(py)?;
        let bytes = py.detach(|| -> Res<Vec<u8>> {
            let st = lock(&self.state);
            let t1 = st.sensor.period();
            let t2 = periods.iter().map(|p| p.1).fold(t1, f64::max);
            let texture = match self.bayer {
                Some(cfa) => TextureMode::Bayer { cfa },
                None => TextureMode::Grey,
            };
            let cfg = EncoderConfig {
                scale,
                texture,
                ..EncoderConfig::new(layout, axis, t1, t2)
            };
            let (b, _) = fringecast_codec::encode_frame_bytes(
                &self.calib,
                &cfg,
                &frame,
                container,
                embed_calibration,
            )
            .map_err(input)?;
            Ok(b)
        })?;
        let _ = self.bit_depth;
        Ok(PyBytes::new(py, &bytes))
    }
}

/// Decode a phase-encoded frame (PNG/JPEG bytes from `Sensor.encode` or `fringecast encode`)
/// back to 3D. `calibration` is needed when the frame does not embed one.
#[pyfunction]
#[pyo3(signature = (data, calibration=None))]
fn decode_frame(py: Python<'_>, data: &[u8], calibration: Option<&Calibration>) -> PyResult<Frame> {
    let calib = calibration.map(|c| c.inner.clone());
    let (_, f, _) = py
        .detach(|| fringecast_codec::decode_frame_bytes(data, calib.as_ref(), &Limits::default()))
        .map_err(input)?;
    let valid = f.valid_count();
    Owned::new(&f, None, valid).into_py(py)
}

/// Projector correspondence of a frame of any absolute pattern set (what
/// `fringecast decode-correspondence` writes): (H, W, 2) float32 projector x, y (NaN where
/// undecoded or not encoded). Defaults: Thresholds.CORRESPONDENCE.
#[pyfunction]
#[pyo3(signature = (images, patterns, *, bit_depth=8, min_amplitude=None, min_modulation=None,
    min_contrast=None, min_code_contrast=None))]
#[allow(clippy::too_many_arguments)]
fn decode_correspondence<'py>(
    py: Python<'py>,
    images: &Bound<'py, PyAny>,
    patterns: &PatternSet,
    bit_depth: u8,
    min_amplitude: Option<f32>,
    min_modulation: Option<f32>,
    min_contrast: Option<f32>,
    min_code_contrast: Option<f32>,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let (b, n, h, w) = borrow_images(images)?;
    let d = Thresholds::CORRESPONDENCE;
    let t = Thresholds {
        min_amplitude: min_amplitude.unwrap_or(d.min_amplitude),
        min_modulation: min_modulation.unwrap_or(d.min_modulation),
        min_contrast: min_contrast.unwrap_or(d.min_contrast),
        min_code_contrast: min_code_contrast.unwrap_or(d.min_code_contrast),
    };
    if n != patterns.inner.image_count() {
        return Err(Error::Input(format!(
            "{n} images given, the pattern set has {}",
            patterns.inner.image_count()
        ))
        .into());
    }
    let slices = b.slices(n, w * h)?;
    let set = patterns.inner.clone();
    let out = py.detach(|| -> Res<Vec<f32>> {
        let mut dec =
            Decoder::new(&set, w, h, DecodeConfig::with_thresholds(t, bit_depth)).map_err(input)?;
        let mut c = Correspondence::default();
        match &slices {
            Slices::U8(s) => dec.decode(s, &mut c),
            Slices::U16(s) => dec.decode(s, &mut c),
        }
        .map_err(input)?;
        let mut v = vec![f32::NAN; 2 * w * h];
        for (axis, src) in [&c.x, &c.y].into_iter().enumerate() {
            if let Some(src) = src {
                for (i, &x) in src.iter().enumerate() {
                    v[2 * i + axis] = x;
                }
            }
        }
        Ok(v)
    })?;
    Ok(Array3::from_shape_vec((h, w, 2), out)
        .map_err(input)?
        .into_pyarray(py))
}

// ---- the virtual rig ----

/// One rendered frame of the virtual rig: the captures and the ground truth.
#[pyclass(module = "fringecast._native", frozen, get_all)]
#[derive(Debug)]
struct SimFrame {
    /// The captures, (N, H, W) uint8 in pattern-set order.
    images: Py<PyArray3<u8>>,
    /// Ground-truth XYZ (mm), (H, W, 3) float32, NaN where no surface.
    truth_xyz: Py<PyArray3<f32>>,
    /// Noise-free texture, (H, W, 3) uint8.
    truth_texture: Py<PyArray3<u8>>,
}

/// Render `frames` frames of a scene with the virtual rig, exactly as `fringecast simulate`
/// does (its rig, `PatternSet.two_frequency()`, 30 fps, the same noise seed). Returns the
/// frames; `Calibration.virtual_rig()` and `PatternSet.two_frequency()` reconstruct them.
#[pyfunction]
#[pyo3(signature = (scene, *, frames=1, noise=1.0, seed=1, gamma=1.0, blur=0.0, ambient=10.0,
    bayer=None))]
#[allow(clippy::too_many_arguments)]
fn simulate(
    py: Python<'_>,
    scene: &str,
    frames: usize,
    noise: f64,
    seed: u64,
    gamma: f64,
    blur: f64,
    ambient: f64,
    bayer: Option<&str>,
) -> PyResult<Vec<SimFrame>> {
    let kind = fringecast_sim::SceneKind::parse(scene).map_err(input)?;
    if !(1..=100_000).contains(&frames) {
        return Err(Error::Input(format!("frames is {frames}, expected 1 to 100000")).into());
    }
    let bayer = bayer
        .map(fringecast_core::CfaPattern::parse)
        .transpose()
        .map_err(input)?;
    let rig = fringecast_sim::default_rig();
    let patterns = CorePatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let opts = fringecast_sim::RenderOptions {
        noise,
        ambient,
        gamma,
        blur,
        bayer,
        seed,
        ..Default::default()
    };
    let renderer = fringecast_sim::render::Renderer::new(&rig, &patterns, opts).map_err(input)?;
    let (w, h) = (rig.camera.width, rig.camera.height);
    let mut out = Vec::with_capacity(frames);
    for i in 0..frames {
        let f = py.detach(|| renderer.render(&kind.build(i as f64 / 30.0), i as u64));
        let n = f.images.len();
        let mut v = Vec::with_capacity(n * w * h);
        for p in &f.images {
            v.extend_from_slice(p.as_slice());
        }
        out.push(SimFrame {
            images: stack(py, v, n, h, w)?.unbind(),
            truth_xyz: Array3::from_shape_vec((h, w, 3), f.truth_xyz)
                .map_err(input)?
                .into_pyarray(py)
                .unbind(),
            truth_texture: Array3::from_shape_vec((h, w, 3), f.truth_texture)
                .map_err(input)?
                .into_pyarray(py)
                .unbind(),
        });
    }
    Ok(out)
}

/// Read an NPY file of float32 XYZ (H×W×3) as `fringecast reconstruct --xyz` writes it.
#[pyfunction]
fn read_xyz_npy<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let (w, h, v) = fringecast_io::npy::read_xyz(&path).map_err(io_err)?;
    Ok(Array3::from_shape_vec((h, w, 3), v)
        .map_err(input)?
        .into_pyarray(py))
}

/// The NPY bytes `fringecast reconstruct --xyz` writes for an (H, W, 3) float32 array.
#[pyfunction]
fn xyz_npy_bytes<'py>(
    py: Python<'py>,
    xyz: PyReadonlyArrayDyn<'py, f32>,
) -> PyResult<Bound<'py, PyBytes>> {
    let s = xyz.shape().to_vec();
    if s.len() != 3 || s[2] != 3 {
        return Err(Error::Input(format!("xyz has shape {s:?}, expected (H, W, 3)")).into());
    }
    let v = xyz
        .as_slice()
        .map_err(|_| Error::Input("xyz is not C-contiguous".into()))?;
    let b = fringecast_io::npy::encode_xyz(s[1], s[0], v).map_err(Error::Input)?;
    Ok(PyBytes::new(py, &b))
}

// ---- video: MP4 recordings and HLS playlists ----

#[cfg(feature = "video")]
mod video {
    use std::path::{Path, PathBuf};
    use std::sync::Mutex;

    use fringecast_codec::{Decoder as FrameDecoder, EncodedImage, FrameHeader, Limits};
    use fringecast_geometry::Frame3d;
    use fringecast_video::hls::{find_frame_header, parse_media_playlist, HlsSource};
    use fringecast_video::{Mp4Reader, VideoError, VideoReader};
    use pyo3::prelude::*;

    use super::{input, Calibration, Error, Frame, Owned, Res};

    /// The CLI's limits for `decode index.m3u8` (crates/cli/src/cmd/decode.rs).
    const MAX_PLAYLIST_BYTES: u64 = 4 << 20;
    const MAX_SEGMENTS: usize = 100_000;

    fn video_err(e: VideoError) -> Error {
        Error::Input(e.to_string())
    }

    fn read(path: &Path) -> Res<Vec<u8>> {
        fringecast_io::limits::read_limited(path, MAX_PLAYLIST_BYTES).map_err(super::io_err)
    }

    // one per open video, for its lifetime: the size difference costs nothing
    #[allow(clippy::large_enum_variant)]
    enum Source {
        Mp4(VideoReader<Mp4Reader>),
        Hls(VideoReader<HlsSource>),
    }

    struct State {
        source: Source,
        decoder: FrameDecoder,
        image: EncodedImage,
        frame: Frame3d,
        decoded: usize,
        done: bool,
    }

    /// The 3D frames of a recording (`rec.mp4` of `fringecast record` / `serve --record`) or
    /// of an HLS playlist (`index.m3u8` with its segments), decoded one by one as
    /// `fringecast decode` does. Iterate it for `Frame`s.
    #[pyclass(module = "fringecast._native", frozen)]
    pub(crate) struct Video {
        width: usize,
        height: usize,
        frames: Option<u64>,
        frame_rate: Option<f64>,
        header: String,
        state: Mutex<State>,
    }

    impl std::fmt::Debug for Video {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("Video")
                .field("width", &self.width)
                .field("height", &self.height)
                .field("frames", &self.frames)
                .finish_non_exhaustive()
        }
    }

    fn lock(m: &Mutex<State>) -> std::sync::MutexGuard<'_, State> {
        m.lock().unwrap_or_else(|p| p.into_inner())
    }

    #[pymethods]
    impl Video {
        /// Open `path`: an `.mp4` recording (it carries its codec parameters and usually the
        /// calibration) or an `.m3u8` playlist, whose parameters come from `params` (default:
        /// `init.json` beside the playlist: the server's init message or a recording header).
        /// `calibration` is needed when the stream does not embed one.
        #[new]
        #[pyo3(signature = (path, *, calibration=None, params=None))]
        fn new(
            py: Python<'_>,
            path: PathBuf,
            calibration: Option<&Calibration>,
            params: Option<PathBuf>,
        ) -> PyResult<Self> {
            let calib = calibration.map(|c| c.inner.clone());
            Ok(py.detach(move || open(&path, calib, params.as_deref()))?)
        }

        /// Image size (width, height) of the decoded frames.
        #[getter]
        fn size(&self) -> (usize, usize) {
            (self.width, self.height)
        }

        /// Frames in the MP4's index (None for playlists, or an MP4 without an index).
        #[getter]
        fn frames(&self) -> Option<u64> {
            self.frames
        }

        /// The recording's frame rate (None for playlists).
        #[getter]
        fn frame_rate(&self) -> Option<f64> {
            self.frame_rate
        }

        /// The codec parameters and calibration of the frames (the frame header) as JSON.
        #[getter]
        fn header(&self) -> String {
            self.header.clone()
        }

        fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
            slf
        }

        /// The next decoded frame; StopIteration at the end.
        fn __next__(&self, py: Python<'_>) -> PyResult<Option<Frame>> {
            let owned = py.detach(|| -> Res<Option<Owned>> {
                let mut st = lock(&self.state);
                if st.done {
                    return Ok(None);
                }
                let State {
                    source,
                    decoder,
                    image,
                    frame,
                    decoded,
                    done,
                } = &mut *st;
                let got = match source {
                    Source::Mp4(r) => r.next_image(image),
                    Source::Hls(r) => r.next_image(image),
                };
                let got = match got {
                    Ok(g) => g,
                    Err(e) => {
                        *done = true;
                        return Err(video_err(e));
                    }
                };
                if got.is_none() {
                    *done = true;
                    if *decoded == 0 {
                        return Err(Error::Input("the video holds no frames".into()));
                    }
                    return Ok(None);
                }
                let stats = decoder.decode(image, frame).map_err(input)?;
                *decoded += 1;
                Ok(Some(Owned::new(frame, None, stats.valid)))
            })?;
            owned.map(|o| o.into_py(py)).transpose()
        }

        fn __repr__(&self) -> String {
            format!(
                "Video({}x{}, frames={:?})",
                self.width, self.height, self.frames
            )
        }
    }

    fn open(
        path: &Path,
        calib: Option<fringecast_core::Calibration>,
        params: Option<&Path>,
    ) -> Res<Video> {
        let name = path.display().to_string();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .unwrap_or_default();
        let limits = Limits::default();
        let (header, frames, frame_rate, source) = match ext.as_str() {
            "mp4" => {
                if params.is_some() {
                    return Err(Error::Input(
                        "params is for HLS playlists; a recording carries its own".into(),
                    ));
                }
                let r = Mp4Reader::open(path, &limits)
                    .map_err(|e| Error::Input(format!("{name}: {e}")))?;
                let header = r.header().frame.clone();
                let (frames, fps) = (r.frames(), r.header().video.fps);
                let g = header
                    .params
                    .layout
                    .geometry(header.params.width, header.params.height);
                let mut reader = VideoReader::new(r, &g).map_err(video_err)?;
                reader
                    .set_sample_bits(header.params.sample_bits)
                    .map_err(video_err)?;
                (header, frames, Some(fps), Source::Mp4(reader))
            }
            "m3u8" => {
                let text = String::from_utf8(read(path)?)
                    .map_err(|_| Error::Input(format!("{name} is not UTF-8 text")))?;
                let playlist = parse_media_playlist(&text, MAX_SEGMENTS)
                    .map_err(|e| Error::Input(format!("{name}: {e}")))?;
                let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
                let side = params.map_or_else(|| dir.join("init.json"), Path::to_path_buf);
                if !side.is_file() {
                    return Err(Error::File(format!(
                        "{name}: an HLS stream carries no fringecast parameters; pass params= or \
                         put init.json (the server's init message or a recording header) beside \
                         the playlist ({} does not exist)",
                        side.display()
                    )));
                }
                let bytes = read(&side)?;
                let header: FrameHeader =
                    find_frame_header(&bytes, bytes.len().max(1)).map_err(|e| {
                        Error::Input(format!("parameters from {}: {e}", side.display()))
                    })?;
                let g = header
                    .params
                    .layout
                    .geometry(header.params.width, header.params.height);
                // MPEG-TS segments, or fMP4 after their init segment (H.264 or HEVC)
                let src =
                    HlsSource::with_map(&dir, &playlist, &fringecast_video::Fmp4Limits::default())
                        .map_err(|e| Error::Input(format!("{name}: {e}")))?;
                let codec = src.codec();
                let mut reader = VideoReader::with_codec(src, &g, codec).map_err(video_err)?;
                reader
                    .set_sample_bits(header.params.sample_bits)
                    .map_err(video_err)?;
                (header, None, None, Source::Hls(reader))
            }
            _ => {
                return Err(Error::Input(format!(
                    "{name}: expected an .mp4 recording or an .m3u8 playlist"
                )))
            }
        };
        let c = match (calib, &header.calibration) {
            (Some(c), _) => c,
            (None, Some(c)) => c.clone(),
            (None, None) => {
                return Err(Error::Input(format!(
                    "{name}: the stream embeds no calibration: pass calibration="
                )))
            }
        };
        let p = &header.params;
        let decoder = FrameDecoder::new(&c, p).map_err(input)?;
        let json = String::from_utf8(header.to_json()).unwrap_or_default();
        Ok(Video {
            width: p.width,
            height: p.height,
            frames,
            frame_rate,
            header: json,
            state: Mutex::new(State {
                source,
                decoder,
                image: EncodedImage::default(),
                frame: Frame3d::new(p.width, p.height),
                decoded: 0,
                done: false,
            }),
        })
    }
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Calibration>()?;
    m.add_class::<PatternSet>()?;
    m.add_class::<Capture>()?;
    m.add_class::<Sensor>()?;
    m.add_class::<Frame>()?;
    m.add_class::<SimFrame>()?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(decode_frame, m)?)?;
    m.add_function(wrap_pyfunction!(decode_correspondence, m)?)?;
    m.add_function(wrap_pyfunction!(read_xyz_npy, m)?)?;
    m.add_function(wrap_pyfunction!(xyz_npy_bytes, m)?)?;
    #[cfg(feature = "video")]
    m.add_class::<video::Video>()?;
    #[cfg(feature = "video")]
    m.add_class::<live::Live>()?;
    m.add("HAS_VIDEO", cfg!(feature = "video"))?;
    m.add("HAS_OPENCV", cfg!(feature = "calibration"))?;
    Ok(())
}
