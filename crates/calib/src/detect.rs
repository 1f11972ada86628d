//! Board feature detection with OpenCV.

use opencv::core::{Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector};

use fringecast_core::Plane;
use fringecast_phase::Sample;

use crate::capture::BoardGeometry;
use crate::error::{cv, CalibError};

/// How the checkerboard corners are located after `findChessboardCornersSB` has found them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CornerRefinement {
    /// `findChessboardCornersSB`'s own sub-pixel estimate (`CALIB_CB_ACCURACY`) only.
    SectorBased,
    /// Then `cornerSubPix` (gradient-orthogonality iteration) in a `(2r+1)²` window, clamped
    /// to stay inside the squares next to each corner.
    SubPix { radius: i32 },
}

/// The image used for refinement: the mean of the white image and all fringe images, in DN.
/// Each phase-shift group's images sum to a uniformly lit image, so this is a uniformly lit
/// view of the board with the noise of many captures averaged and 8-bit quantisation largely
/// removed (about 2.6× the signal-to-noise ratio of the white image alone for 24 fringe
/// images).
pub fn mean_image<T: Sample>(white: &Plane<u8>, fringes: &[Plane<T>]) -> Vec<f32> {
    let mut acc: Vec<f32> = white.as_slice().iter().map(|&v| v as f32).collect();
    // fringes on the 8-bit scale of the white image
    let k = 255.0 / T::FULL_SCALE;
    for f in fringes {
        for (a, &v) in acc.iter_mut().zip(f.as_slice()) {
            *a += v.to_f32() * k;
        }
    }
    let inv = 1.0 / (1 + fringes.len()) as f32;
    for a in acc.iter_mut() {
        *a *= inv;
    }
    acc
}

/// Find the board's features in an 8-bit grey image (the white-lit capture), and refine them
/// on `refine_on` (same size; e.g. [`mean_image`]) or on the image itself. Returns the
/// sub-pixel corner positions (pixel-centre convention of `fringecast-core`, which is
/// OpenCV's), row by row as OpenCV orders them, or `None` when the board is not found.
pub fn detect(
    image: &Plane<u8>,
    refine_on: Option<&[f32]>,
    board: &BoardGeometry,
    refinement: CornerRefinement,
) -> Result<Option<Vec<[f64; 2]>>, CalibError> {
    let (cols, rows) = board.pattern_size();
    let (w, h) = image.size();
    let mat = Mat::new_rows_cols_with_data(h as i32, w as i32, image.as_slice())
        .map_err(cv("Mat::new_rows_cols_with_data"))?;
    let mut corners: Vector<Point2f> = Vector::new();
    let flags = opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE
        | opencv::calib3d::CALIB_CB_EXHAUSTIVE
        | opencv::calib3d::CALIB_CB_ACCURACY;
    let found = opencv::calib3d::find_chessboard_corners_sb(
        &mat,
        Size::new(cols as i32, rows as i32),
        &mut corners,
        flags,
    )
    .map_err(cv("findChessboardCornersSB"))?;
    if !found || corners.len() != cols * rows {
        return Ok(None);
    }
    if let CornerRefinement::SubPix { radius } = refinement {
        // keep the window inside the four squares around each corner
        let pts: Vec<Point2f> = corners.iter().collect();
        let mut spacing = f32::INFINITY;
        for j in 0..rows {
            for i in 0..cols {
                let p = pts[j * cols + i];
                if i + 1 < cols {
                    let q = pts[j * cols + i + 1];
                    spacing = spacing.min(((p.x - q.x).powi(2) + (p.y - q.y).powi(2)).sqrt());
                }
                if j + 1 < rows {
                    let q = pts[(j + 1) * cols + i];
                    spacing = spacing.min(((p.x - q.x).powi(2) + (p.y - q.y).powi(2)).sqrt());
                }
            }
        }
        let r = radius.min((spacing / 2.0 - 2.0).floor() as i32).max(2);
        let criteria = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 | TermCriteria_Type::EPS as i32,
            100,
            1e-5,
        )
        .map_err(cv("TermCriteria"))?;
        match refine_on {
            Some(f) => {
                if f.len() != w * h {
                    return Err(CalibError::Option {
                        what: "refinement image pixels",
                        value: f.len() as f64,
                        expected: "the detection image's pixel count",
                    });
                }
                let fm = Mat::new_rows_cols_with_data(h as i32, w as i32, f)
                    .map_err(cv("Mat::new_rows_cols_with_data"))?;
                opencv::imgproc::corner_sub_pix(
                    &fm,
                    &mut corners,
                    Size::new(r, r),
                    Size::new(-1, -1),
                    criteria,
                )
                .map_err(cv("cornerSubPix"))?;
            }
            None => opencv::imgproc::corner_sub_pix(
                &mat,
                &mut corners,
                Size::new(r, r),
                Size::new(-1, -1),
                criteria,
            )
            .map_err(cv("cornerSubPix"))?,
        }
    }
    Ok(Some(
        corners.iter().map(|p| [p.x as f64, p.y as f64]).collect(),
    ))
}
