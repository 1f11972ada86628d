//! The capture manifest (`capture.json`) and capture folders.
//!
//! The full specification, with examples (the virtual rig's two-frequency set, a Gray code +
//! phase-shift set from OpenCV's `structured_light` module, a three-frequency set), is
//! `docs/capture-manifest.md`. In short:
//!
//! # `capture.json` (format `fringecast-capture`, version 1)
//!
//! | field | meaning |
//! | --- | --- |
//! | `format`, `version` | `"fringecast-capture"`, `1` |
//! | `width`, `height` | camera image size in pixels |
//! | `bit_depth` | 8 or 16 bits per sample |
//! | `bayer` | `null` (monochrome) or the CFA layout `"rggb"`, `"bggr"`, `"grbg"`, `"gbrg"` |
//! | `color` | how RGB images become grey: `"luma"` (default), `"red"`, `"green"`, `"blue"` |
//! | `frames` | number of 3D frames |
//! | `frame_rate` | 3D frames per second (for replay and video) |
//! | `patterns` | the pattern set: `projector_width`, `projector_height`, and `groups` in capture order (below) |
//! | `frame_dir` | folder of frame `i` inside the capture folder `DIR`, a template with `{frame}` or `{frame:0N}` (default `frame_{frame:06}`); `"."` for a single frame whose images lie in `DIR` itself (beside `capture.json`, or wherever `--manifest` puts the manifest) |
//! | `images` | instead of `image_name`: the frame's image files in pattern order, each a name in the frame folder or a relative path from it (`../refs/white.png`: shared by every frame) |
//! | `image_name` | file of image `k` (0-based, in pattern order) in a frame folder, with `{index}` or `{index:0N}` (default `img_{index:02}.png`); PNG, BMP or TIFF whatever the extension |
//! | `source` | free-form description (the virtual rig writes its scene and options) |
//!
//! Groups (`"kind"` selects one):
//!
//! * `{"kind": "phase_shift", "axis": "x"|"y", "period": T, "steps": N, "shifts": [δ_k rad],
//!   "phase_offset": φ0, "sign": 1|-1}` shows `I_k(c) = ½ + ½ cos(sign·2πc/T + φ0 + δ_k)`;
//!   `shifts` defaults to `2π(k − ⌊N/2⌋)/N` and may step by `−2π/N`; `sign` defaults to 1.
//! * `{"kind": "gray_code", "axis", "bits", "cell_width", "code": "reflected"|"binary",
//!   "bit_order": "msb_first"|"lsb_first", "inverse": "none"|"interleaved"|"block",
//!   "polarity": "white_is_one"|"white_is_zero", "threshold": DN}` — see
//!   [`fringecast_core::GrayCodeGroup`].
//! * `{"kind": "white"}`, `{"kind": "black"}` — one reference image each.
//!
//! Every group's image count is added up in order to place the images; the manifest is
//! rejected, saying why, when a group kind is unknown, a field is missing or out of range,
//! the references a code needs are absent, or an axis's groups cannot be unwrapped.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use fringecast_core::{CfaPattern, PatternSet};

use crate::error::IoError;
use crate::limits::{read_limited, MAX_JSON_BYTES};

/// The `format` value of a capture manifest.
pub const CAPTURE_FORMAT: &str = "fringecast-capture";
/// File name of the manifest inside a capture folder.
pub const MANIFEST: &str = "capture.json";

fn is_luma(m: &crate::image::ColorMode) -> bool {
    *m == crate::image::ColorMode::Luma
}

fn default_frame_dir() -> String {
    "frame_{frame:06}".into()
}
fn default_image_name() -> String {
    "img_{index:02}.png".into()
}

/// The manifest of a capture folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureManifest {
    pub format: String,
    pub version: u32,
    pub width: usize,
    pub height: usize,
    pub bit_depth: u8,
    #[serde(default)]
    pub bayer: Option<CfaPattern>,
    #[serde(default, skip_serializing_if = "is_luma")]
    pub color: crate::image::ColorMode,
    pub frames: usize,
    pub frame_rate: f64,
    pub patterns: PatternSet,
    #[serde(default = "default_frame_dir")]
    pub frame_dir: String,
    #[serde(default = "default_image_name")]
    pub image_name: String,
    /// Explicit file names of the images of a frame, in pattern order (instead of
    /// `image_name`); their number must match the groups.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub images: Option<Vec<String>>,
    /// The number of images per frame, as a check of the groups' sum (optional).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub images_per_frame: Option<usize>,
    #[serde(default)]
    pub source: serde_json::Value,
    /// Phase-error compensation of the finest phase-shift group (`reconstruct`,
    /// `decode-correspondence`; `--phase-correction` overrides it): `"none"`, `"self"` (a
    /// table from each frame's own phase) or the path of a calibrated phase table
    /// (docs/phase-lut.md), relative to the capture folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phase_correction: Option<String>,
}

/// Substitute `{name}` / `{name:0N}` in a template.
pub fn fill_template(template: &str, name: &str, value: usize) -> Result<String, String> {
    let mut out = String::new();
    let mut rest = template;
    let mut found = false;
    while let Some(start) = rest.find('{') {
        out.push_str(&rest[..start]);
        let end = rest[start..]
            .find('}')
            .ok_or_else(|| format!("unclosed '{{' in {template:?}"))?
            + start;
        let spec = &rest[start + 1..end];
        let (key, fmt) = spec.split_once(':').unwrap_or((spec, ""));
        if key != name {
            return Err(format!(
                "unknown placeholder {{{spec}}} in {template:?} (expected {{{name}}})"
            ));
        }
        found = true;
        if fmt.is_empty() {
            out.push_str(&value.to_string());
        } else {
            let width: usize = fmt
                .strip_prefix('0')
                .and_then(|w| w.parse().ok())
                .filter(|w| *w <= 12)
                .ok_or_else(|| {
                    format!("bad format {{{spec}}} in {template:?} (expected e.g. {{{name}:06}})")
                })?;
            out.push_str(&format!("{value:0width$}"));
        }
        rest = &rest[end + 1..];
    }
    out.push_str(rest);
    if !found {
        return Err(format!("{template:?} has no {{{name}}} placeholder"));
    }
    if out.contains('/')
        || out.contains('\\')
        || out == ".."
        || out.starts_with('.') && out.len() <= 2
    {
        return Err(format!(
            "{template:?} must name a plain file or folder, not a path"
        ));
    }
    Ok(out)
}

impl CaptureManifest {
    /// A manifest with the default file naming.
    pub fn new(
        width: usize,
        height: usize,
        bayer: Option<CfaPattern>,
        frames: usize,
        frame_rate: f64,
        patterns: PatternSet,
    ) -> Self {
        Self {
            format: CAPTURE_FORMAT.into(),
            version: 1,
            width,
            height,
            bit_depth: 8,
            bayer,
            color: crate::image::ColorMode::Luma,
            frames,
            frame_rate,
            patterns,
            frame_dir: default_frame_dir(),
            image_name: default_image_name(),
            images: None,
            images_per_frame: None,
            source: serde_json::Value::Null,
            phase_correction: None,
        }
    }

    /// Check every field; the message says what was expected.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(p) = &self.phase_correction {
            if p.is_empty() || p.len() > 4096 || p.contains('\0') {
                return Err(format!(
                    "phase_correction is {:?}, expected \"none\", \"self\" or the path of a \
                     phase table (1 to 4096 bytes, no NUL)",
                    p.chars().take(80).collect::<String>()
                ));
            }
        }
        if self.format != CAPTURE_FORMAT {
            return Err(format!(
                "format is {:?}, expected {CAPTURE_FORMAT:?}",
                self.format
            ));
        }
        if self.version != 1 {
            return Err(format!("version is {}, expected 1", self.version));
        }
        fringecast_core::plane::check_size(self.width, self.height).map_err(|e| e.to_string())?;
        if self.bit_depth != 8 && self.bit_depth != 16 {
            return Err(format!("bit_depth is {}, expected 8 or 16", self.bit_depth));
        }
        if self.frames == 0 || self.frames > 10_000_000 {
            return Err(format!(
                "frames is {}, expected 1 to 10,000,000",
                self.frames
            ));
        }
        if !(self.frame_rate.is_finite() && self.frame_rate > 0.0 && self.frame_rate <= 10_000.0) {
            return Err(format!(
                "frame_rate is {}, expected 0 to 10,000 frames per second",
                self.frame_rate
            ));
        }
        self.patterns.validate().map_err(|e| e.to_string())?;
        if self.frame_dir == "." {
            if self.frames != 1 {
                return Err(format!(
                    "frame_dir is \".\" (images beside capture.json), which holds one frame, but \
                     frames is {}",
                    self.frames
                ));
            }
        } else {
            fill_template(&self.frame_dir, "frame", 0).map_err(|e| format!("frame_dir: {e}"))?;
        }
        fill_template(&self.image_name, "index", 0).map_err(|e| format!("image_name: {e}"))?;
        let sum = self.patterns.image_count();
        let breakdown = || {
            self.patterns
                .groups
                .iter()
                .map(|g| format!("{} {}", g.kind(), g.image_count()))
                .collect::<Vec<_>>()
                .join(" + ")
        };
        if let Some(n) = self.images_per_frame {
            if n != sum {
                return Err(format!(
                    "images_per_frame is {n}, but the pattern groups add up to {sum} images ({})",
                    breakdown()
                ));
            }
        }
        if let Some(list) = &self.images {
            if list.len() != sum {
                return Err(format!(
                    "images lists {} files, but the pattern groups add up to {sum} images ({})",
                    list.len(),
                    breakdown()
                ));
            }
            for name in list {
                let p = Path::new(name);
                let last = p.file_name().and_then(|f| f.to_str());
                if name.is_empty()
                    || name.contains('\\')
                    || name.contains('\0')
                    || p.is_absolute()
                    || name.starts_with('/')
                    || last.is_none()
                    || name.ends_with('/')
                {
                    return Err(format!(
                        "images: {name:?} must name a file in the frame folder, or a relative \
                         path from it with `/` (e.g. \"../refs/white.png\" for a reference \
                         image shared by every frame), not an absolute path or a folder"
                    ));
                }
            }
        }
        Ok(())
    }

    /// Images per 3D frame.
    pub fn images_per_frame(&self) -> usize {
        self.patterns.image_count()
    }
}

/// An opened capture folder.
#[derive(Clone, Debug)]
pub struct CaptureFolder {
    pub root: PathBuf,
    pub manifest: CaptureManifest,
}

impl CaptureFolder {
    /// Open `dir` and validate its `capture.json`.
    pub fn open(dir: &Path) -> Result<Self, IoError> {
        Self::open_with(dir, &dir.join(MANIFEST))
    }

    /// Open the capture folder `dir` described by the manifest file `path` (which may live
    /// elsewhere, e.g. for a read-only folder made by another tool).
    pub fn open_with(dir: &Path, path: &Path) -> Result<Self, IoError> {
        let path = path.to_path_buf();
        if !dir.is_dir() {
            return Err(IoError::Invalid {
                path: dir.to_path_buf(),
                message: "not a directory (expected a capture folder with capture.json)".into(),
            });
        }
        let bytes = read_limited(&path, MAX_JSON_BYTES)?;
        let manifest: CaptureManifest =
            serde_json::from_slice(&bytes).map_err(|e| IoError::Json {
                path: path.clone(),
                message: e.to_string(),
            })?;
        manifest.validate().map_err(|message| IoError::Invalid {
            path: path.clone(),
            message,
        })?;
        Ok(Self {
            root: dir.to_path_buf(),
            manifest,
        })
    }

    /// Folder of frame `i`.
    pub fn frame_dir(&self, i: usize) -> PathBuf {
        if self.manifest.frame_dir == "." {
            return self.root.clone();
        }
        // validated in `open`
        self.root
            .join(fill_template(&self.manifest.frame_dir, "frame", i).unwrap_or_default())
    }

    /// Path of image `k` of frame `i`.
    pub fn image_path(&self, i: usize, k: usize) -> PathBuf {
        if let Some(name) = self.manifest.images.as_ref().and_then(|l| l.get(k)) {
            return self.frame_dir(i).join(name);
        }
        self.frame_dir(i)
            .join(fill_template(&self.manifest.image_name, "index", k).unwrap_or_default())
    }

    /// Check that every image file of every frame exists (before any output is written).
    pub fn check_files(&self) -> Result<(), IoError> {
        for i in 0..self.manifest.frames {
            for k in 0..self.manifest.images_per_frame() {
                let p = self.image_path(i, k);
                if !p.is_file() {
                    return Err(IoError::Invalid {
                        path: p,
                        message: format!(
                            "missing: capture.json lists {} frames of {} images",
                            self.manifest.frames,
                            self.manifest.images_per_frame()
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// Open `dir` with its own `capture.json`, or with the manifest file `manifest` when given.
    pub fn open_any(dir: &Path, manifest: Option<&Path>) -> Result<Self, IoError> {
        match manifest {
            Some(m) => Self::open_with(dir, m),
            None => Self::open(dir),
        }
    }

    /// Buffers for one frame of this capture, of its sample type (8- or 16-bit).
    pub fn frame_buffers(&self) -> FrameBuffers {
        FrameBuffers::for_bit_depth(self.manifest.bit_depth)
    }

    /// Read every image of frame `i` into `bufs` (reusing its allocations). Each image must
    /// have the manifest's size and bit depth.
    pub fn read_frame(&self, i: usize, bufs: &mut FrameBuffers) -> Result<(), IoError> {
        let m = &self.manifest;
        let n = m.images_per_frame();
        bufs.resize(n);
        for k in 0..n {
            let p = self.image_path(i, k);
            let img = crate::image::read_capture(&p, Some((m.width, m.height)), m.color)?;
            match (img, &mut *bufs) {
                (crate::image::GreyImage::U8(im), FrameBuffers::U8(b)) => b[k] = im.into_vec(),
                (crate::image::GreyImage::U16(im), FrameBuffers::U16(b)) => b[k] = im.into_vec(),
                (im, _) => {
                    return Err(IoError::Invalid {
                        path: p,
                        message: format!(
                            "{}-bit image, but capture.json says bit_depth {}",
                            im.bit_depth(),
                            m.bit_depth
                        ),
                    })
                }
            }
        }
        Ok(())
    }

    /// Write `capture.json` into `dir`.
    pub fn write_manifest(dir: &Path, m: &CaptureManifest) -> Result<(), IoError> {
        let path = dir.join("capture.json");
        let s = serde_json::to_string_pretty(m).map_err(|e| IoError::Json {
            path: path.clone(),
            message: e.to_string(),
        })?;
        crate::output::write_file(&path, s.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fringecast_core::FringeAxis;

    #[test]
    fn templates() {
        assert_eq!(
            fill_template("frame_{frame:06}", "frame", 42).unwrap(),
            "frame_000042"
        );
        assert_eq!(
            fill_template("pat{index}.png", "index", 7).unwrap(),
            "pat7.png"
        );
        assert!(fill_template("x", "index", 1).is_err());
        assert!(fill_template("{frame}", "index", 1).is_err());
        assert!(fill_template("../{index}", "index", 1).is_err());
        assert!(fill_template("{index:6}", "index", 1).is_err());
    }

    #[test]
    fn manifest_round_trip_and_validation() {
        let m = CaptureManifest::new(
            640,
            480,
            Some(CfaPattern::Rggb),
            3,
            30.0,
            PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0),
        );
        m.validate().unwrap();
        let s = serde_json::to_string(&m).unwrap();
        let back: CaptureManifest = serde_json::from_str(&s).unwrap();
        assert_eq!(back, m);
        let mut bad = m.clone();
        bad.bit_depth = 12;
        assert!(bad.validate().unwrap_err().contains("bit_depth"));
        let mut bad = m.clone();
        bad.frames = 0;
        assert!(bad.validate().is_err());
        assert!(
            serde_json::from_str::<CaptureManifest>(&s.replace("\"frames\"", "\"framez\""))
                .is_err()
        );
    }

    #[test]
    fn open_reports_missing_images() {
        let dir = tempfile::tempdir().unwrap();
        let m = CaptureManifest::new(
            8,
            8,
            None,
            1,
            30.0,
            PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0),
        );
        CaptureFolder::write_manifest(dir.path(), &m).unwrap();
        let c = CaptureFolder::open(dir.path()).unwrap();
        let e = c.check_files().unwrap_err().to_string();
        assert!(e.contains("img_00.png") && e.contains("missing"), "{e}");
        std::fs::write(dir.path().join("capture.json"), b"{").unwrap();
        assert!(CaptureFolder::open(dir.path())
            .unwrap_err()
            .to_string()
            .contains("capture.json"));
    }
}

/// The images of one frame, as the capture's sample type: one tightly packed row-major buffer
/// per image, in manifest order. Reused across frames by [`CaptureFolder::read_frame`].
#[derive(Clone, Debug, PartialEq)]
pub enum FrameBuffers {
    U8(Vec<Vec<u8>>),
    U16(Vec<Vec<u16>>),
}

impl FrameBuffers {
    /// Empty buffers for 8-bit (`bit_depth` 8) or 16-bit (anything above 8) samples.
    pub fn for_bit_depth(bit_depth: u8) -> Self {
        if bit_depth > 8 {
            FrameBuffers::U16(Vec::new())
        } else {
            FrameBuffers::U8(Vec::new())
        }
    }

    /// The number of images held.
    pub fn len(&self) -> usize {
        match self {
            FrameBuffers::U8(b) => b.len(),
            FrameBuffers::U16(b) => b.len(),
        }
    }

    /// Whether no image is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Bits per sample: 8 or 16.
    pub fn bit_depth(&self) -> u8 {
        match self {
            FrameBuffers::U8(_) => 8,
            FrameBuffers::U16(_) => 16,
        }
    }

    fn resize(&mut self, n: usize) {
        match self {
            FrameBuffers::U8(b) => b.resize_with(n, Vec::new),
            FrameBuffers::U16(b) => b.resize_with(n, Vec::new),
        }
    }

    /// Borrow the images as slices, for the sensing and decoding APIs.
    pub fn as_slices(&self) -> FrameSlices<'_> {
        match self {
            FrameBuffers::U8(b) => FrameSlices::U8(b.iter().map(Vec::as_slice).collect()),
            FrameBuffers::U16(b) => FrameSlices::U16(b.iter().map(Vec::as_slice).collect()),
        }
    }
}

/// Borrowed images of one frame (see [`FrameBuffers::as_slices`]).
#[derive(Debug)]
pub enum FrameSlices<'a> {
    U8(Vec<&'a [u8]>),
    U16(Vec<&'a [u16]>),
}
