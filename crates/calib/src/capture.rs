//! Board geometry and the manifest of a calibration capture folder.
//!
//! A calibration capture folder (written by `fringecast simulate --scene calibration`, or by
//! a real rig) holds:
//!
//! * `calib_capture.json` — a [`CalibCapture`]: camera image size, the board, the pattern set
//!   of the fringe images, and the pose folders in order;
//! * `POSE/img_00.png` — the uniformly lit ("white") image of each pose, then
//!   `POSE/img_01.png …` — the fringe images in pattern-set order (8-bit grey);
//! * optionally `rig.json` — the true calibration of a simulated rig, for comparison.
//!
//! This crate reads no files: the caller decodes the images and hands them in as planes.

use serde::{Deserialize, Serialize};

use fringecast_core::{FringeAxis, PatternSet};

use crate::error::CalibError;

/// Manifest format name of [`CalibCapture`].
pub const FORMAT: &str = "fringecast-calibration-capture";
/// Manifest version this crate writes and reads.
pub const VERSION: u32 = 1;
/// File name of the manifest inside a capture folder.
pub const MANIFEST_NAME: &str = "calib_capture.json";

/// A planar calibration target.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum BoardGeometry {
    /// A checkerboard: `inner_cols × inner_rows` inner corners (OpenCV's pattern size) with
    /// squares of `square_mm`. Object point `(i, j)` (column `i`, row `j`) is
    /// `(i · square_mm, j · square_mm, 0)` in the board frame.
    Chessboard {
        inner_cols: usize,
        inner_rows: usize,
        square_mm: f64,
    },
}

impl BoardGeometry {
    /// Check the corner counts (3 to 64 each way) and the square size.
    pub fn validate(&self) -> Result<(), CalibError> {
        match *self {
            BoardGeometry::Chessboard {
                inner_cols,
                inner_rows,
                square_mm,
            } => {
                if !(3..=64).contains(&inner_cols) || !(3..=64).contains(&inner_rows) {
                    return Err(CalibError::Board(format!(
                        "{inner_cols}×{inner_rows} inner corners (expected 3 to 64 each way)"
                    )));
                }
                if inner_cols == inner_rows {
                    return Err(CalibError::Board(format!(
                        "a square {inner_cols}×{inner_rows} corner grid is ambiguous in orientation \
                         (expected different column and row counts)"
                    )));
                }
                if !(square_mm.is_finite() && square_mm > 0.0 && square_mm < 1e4) {
                    return Err(CalibError::Board(format!(
                        "square size {square_mm} mm (expected a positive size below 10 m)"
                    )));
                }
                Ok(())
            }
        }
    }

    /// `(inner_cols, inner_rows)`.
    pub fn pattern_size(&self) -> (usize, usize) {
        match *self {
            BoardGeometry::Chessboard {
                inner_cols,
                inner_rows,
                ..
            } => (inner_cols, inner_rows),
        }
    }

    /// Number of features.
    pub fn feature_count(&self) -> usize {
        let (c, r) = self.pattern_size();
        c * r
    }

    /// Board-frame object points (mm), row by row: the order OpenCV reports corners in.
    pub fn object_points(&self) -> Vec<[f64; 3]> {
        match *self {
            BoardGeometry::Chessboard {
                inner_cols,
                inner_rows,
                square_mm,
            } => (0..inner_rows)
                .flat_map(|j| {
                    (0..inner_cols).map(move |i| [i as f64 * square_mm, j as f64 * square_mm, 0.0])
                })
                .collect(),
        }
    }
}

/// The manifest of a calibration capture folder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibCapture {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// Camera image width (pixels).
    pub camera_width: usize,
    /// Camera image height (pixels).
    pub camera_height: usize,
    pub board: BoardGeometry,
    /// The fringe images of each pose, in order (they follow the white image).
    pub patterns: PatternSet,
    /// Pose folder names, in capture order.
    pub poses: Vec<String>,
    /// Sensor saturation level (DN); pixels reaching it in any fringe image are invalid.
    #[serde(default = "default_saturation")]
    pub saturation: f32,
}

fn default_saturation() -> f32 {
    255.0
}

impl CalibCapture {
    /// A manifest for the given parts.
    pub fn new(
        camera_width: usize,
        camera_height: usize,
        board: BoardGeometry,
        patterns: PatternSet,
        poses: Vec<String>,
    ) -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            camera_width,
            camera_height,
            board,
            patterns,
            poses,
            saturation: 255.0,
        }
    }

    /// Images per pose: the white image plus the fringe images.
    pub fn images_per_pose(&self) -> usize {
        1 + self.patterns.image_count()
    }

    /// File name of image `k` of a pose (`img_KK.png`; `k = 0` is the white image).
    pub fn image_name(k: usize) -> String {
        format!("img_{k:02}.png")
    }

    /// Check the format, the board, the patterns (they must give absolute phase along both
    /// axes without calibration, see [`check_board_patterns`]) and the pose names (plain
    /// relative folder names, no path separators).
    pub fn validate(&self) -> Result<(), CalibError> {
        if self.format != FORMAT {
            return Err(CalibError::Patterns(format!(
                "manifest format {:?} (expected {FORMAT:?})",
                self.format
            )));
        }
        if self.version != VERSION {
            return Err(CalibError::Patterns(format!(
                "manifest version {} (expected {VERSION})",
                self.version
            )));
        }
        fringecast_core::plane::check_size(self.camera_width, self.camera_height)
            .map_err(|e| CalibError::Patterns(format!("camera image: {e}")))?;
        self.board.validate()?;
        check_board_patterns(&self.patterns)?;
        if self.poses.len() > 1000 {
            return Err(CalibError::Option {
                what: "number of poses",
                value: self.poses.len() as f64,
                expected: "at most 1000",
            });
        }
        for p in &self.poses {
            let ok = !p.is_empty()
                && p != "."
                && p != ".."
                && p.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.');
            if !ok {
                return Err(CalibError::Patterns(format!(
                    "pose folder name {p:?} (expected a plain name of letters, digits, '_', '-', '.')"
                )));
            }
        }
        if !(self.saturation.is_finite() && self.saturation > 0.0) {
            return Err(CalibError::Option {
                what: "saturation (DN)",
                value: self.saturation as f64,
                expected: "a positive level",
            });
        }
        Ok(())
    }
}

/// Check that `patterns` gives the absolute projector coordinate along both axes without a
/// calibration (`fringecast_core::PatternSet::absolute_plan`): multi-frequency phase shifting
/// whose coarsest period covers the projector, Gray code + phase shifting, or a Gray code
/// alone, per axis; white and black references may be part of the set.
pub fn check_board_patterns(patterns: &PatternSet) -> Result<(), CalibError> {
    patterns
        .validate()
        .map_err(|e| CalibError::Patterns(e.to_string()))?;
    for axis in [FringeAxis::X, FringeAxis::Y] {
        let name = match axis {
            FringeAxis::X => "vertical (x)",
            FringeAxis::Y => "horizontal (y)",
        };
        match patterns.absolute_plan(axis) {
            Ok(Some(_)) => {}
            Ok(None) => {
                return Err(CalibError::Patterns(format!(
                    "no {name} fringe or code groups (board captures need the projector \
                     coordinate along both axes: vertical and horizontal multi-frequency or Gray \
                     code + phase-shift sets)"
                )))
            }
            Err(e) => return Err(CalibError::Patterns(e.to_string())),
        }
    }
    Ok(())
}
