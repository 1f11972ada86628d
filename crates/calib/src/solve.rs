//! The calibration itself: per-view features and projector correspondences, camera and
//! projector intrinsics (`calibrateCamera`), then extrinsics (`stereoCalibrate` with the
//! intrinsics fixed).

use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector, CV_64F};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use fringecast_core::{
    BrownDistortion, Calibration, DepthRange, Extrinsics, PatternSet, PinholeCamera, Plane,
};

use fringecast_phase::Sample;

use crate::capture::{check_board_patterns, BoardGeometry};
use crate::correspondence::{decode, DecodeOptions};
use crate::detect::{detect, mean_image, CornerRefinement};
use crate::error::{cv, CalibError};

/// Which Brown distortion terms are estimated (the others are fixed at zero).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistortionModel {
    /// No distortion.
    None,
    /// `k1`.
    Radial1,
    /// `k1, k2`.
    Radial2,
    /// `k1, k2, p1, p2`.
    Radial2Tangential,
    /// `k1, k2, p1, p2, k3`.
    Full,
}

impl DistortionModel {
    fn flags(self) -> i32 {
        use opencv::calib3d::*;
        match self {
            DistortionModel::None => {
                CALIB_FIX_K1 | CALIB_FIX_K2 | CALIB_FIX_K3 | CALIB_ZERO_TANGENT_DIST
            }
            DistortionModel::Radial1 => CALIB_FIX_K2 | CALIB_FIX_K3 | CALIB_ZERO_TANGENT_DIST,
            DistortionModel::Radial2 => CALIB_FIX_K3 | CALIB_ZERO_TANGENT_DIST,
            DistortionModel::Radial2Tangential => CALIB_FIX_K3,
            DistortionModel::Full => 0,
        }
    }
}

/// Options of [`calibrate`].
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrateOptions {
    /// Fewest usable views accepted (at least 3).
    pub min_views: usize,
    /// Phase decoding and sampling at the features.
    pub decode: DecodeOptions,
    /// Corner localisation.
    pub corners: CornerRefinement,
    /// Distortion terms estimated for the camera.
    pub camera_model: DistortionModel,
    /// Distortion terms estimated for the projector.
    pub projector_model: DistortionModel,
    /// The working volume written into the calibration; `None`: the depth range of the board
    /// features seen, widened by `depth_margin` on both sides and rounded outward to 10 mm.
    pub depth_range: Option<DepthRange>,
    /// Margin (mm) added to the observed board depths when `depth_range` is `None`.
    pub depth_margin: f64,
    /// Let `stereoCalibrate` refine both devices' intrinsics together with the extrinsics
    /// (starting from the separate calibrations), instead of fixing them
    /// (`CALIB_FIX_INTRINSIC`). The joint fit shares each board pose between camera and
    /// projector; OpenCV applies one set of distortion flags to both devices, so the joint fit
    /// uses the camera's model for the camera and fixes the projector's terms only when both
    /// models agree.
    pub joint_refinement: bool,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        Self {
            min_views: 5,
            decode: DecodeOptions::default(),
            corners: CornerRefinement::SubPix { radius: 7 },
            camera_model: DistortionModel::Radial2Tangential,
            projector_model: DistortionModel::Radial2Tangential,
            depth_range: None,
            depth_margin: 30.0,
            joint_refinement: false,
        }
    }
}

/// One board pose's captures: the white-lit image (8-bit, for board detection) and the
/// fringe images in pattern order (8- or 16-bit; the white image may be one of them too, as a
/// `white` group of the set).
#[derive(Clone, Copy, Debug)]
pub struct View<'a, T = u8> {
    /// A name for messages (the pose folder).
    pub name: &'a str,
    pub white: &'a Plane<u8>,
    pub fringes: &'a [Plane<T>],
}

/// What happened to one view.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ViewReport {
    pub name: String,
    /// True when the view took part in the calibration.
    pub used: bool,
    /// Why the view was rejected.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rejected: Option<String>,
    /// Camera reprojection RMS (px) of the intrinsic calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_rms: Option<f64>,
    /// Projector reprojection RMS (projector px) of the intrinsic calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub projector_rms: Option<f64>,
    /// Camera and projector RMS of the stereo solution (one board pose for both).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stereo_rms: Option<[f64; 2]>,
}

/// Fit quality of a calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationReport {
    /// Overall camera reprojection RMS (px) of `calibrateCamera`.
    pub camera_rms: f64,
    /// Overall projector reprojection RMS (projector px) of `calibrateCamera`.
    pub projector_rms: f64,
    /// Overall RMS (px) of `stereoCalibrate` over both devices.
    pub stereo_rms: f64,
    /// Views used.
    pub used_views: usize,
    /// Features per view.
    pub features_per_view: usize,
    /// Standard deviations of the camera's `fx, fy, cx, cy` (px) as estimated by OpenCV.
    pub camera_std: [f64; 4],
    /// Standard deviations of the projector's `fx, fy, cx, cy` (px).
    pub projector_std: [f64; 4],
    pub camera_model: DistortionModel,
    pub projector_model: DistortionModel,
    /// Every view, in input order.
    pub views: Vec<ViewReport>,
}

/// A calibration and how well it fits.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrationResult {
    pub calibration: Calibration,
    pub report: CalibrationReport,
}

fn criteria(count: i32, eps: f64) -> Result<TermCriteria, CalibError> {
    TermCriteria::new(
        TermCriteria_Type::COUNT as i32 | TermCriteria_Type::EPS as i32,
        count,
        eps,
    )
    .map_err(cv("TermCriteria"))
}

fn intrinsics_from(
    k: &Mat,
    d: &Mat,
    width: usize,
    height: usize,
) -> Result<PinholeCamera, CalibError> {
    let at = |m: &Mat, i: i32, j: i32| m.at_2d::<f64>(i, j).copied().map_err(cv("Mat::at_2d"));
    let dv: Vec<f64> = d
        .data_typed::<f64>()
        .map_err(cv("Mat::data_typed"))?
        .to_vec();
    let g = |i: usize| dv.get(i).copied().unwrap_or(0.0);
    Ok(PinholeCamera {
        width,
        height,
        fx: at(k, 0, 0)?,
        fy: at(k, 1, 1)?,
        cx: at(k, 0, 2)?,
        cy: at(k, 1, 2)?,
        distortion: BrownDistortion::from_array([g(0), g(1), g(2), g(3), g(4)]),
    })
}

struct Intrinsics {
    k: Mat,
    d: Mat,
    rms: f64,
    per_view: Vec<f64>,
    std: [f64; 4],
    rvecs: Vector<Mat>,
    tvecs: Vector<Mat>,
}

fn calibrate_device(
    object: &Vector<Vector<Point3f>>,
    image: &Vector<Vector<Point2f>>,
    size: (usize, usize),
    model: DistortionModel,
) -> Result<Intrinsics, CalibError> {
    let mut k = Mat::default();
    let mut d = Mat::default();
    let mut rvecs: Vector<Mat> = Vector::new();
    let mut tvecs: Vector<Mat> = Vector::new();
    let (mut std_i, mut std_e, mut per_view) = (Mat::default(), Mat::default(), Mat::default());
    let rms = opencv::calib3d::calibrate_camera_extended(
        object,
        image,
        Size::new(size.0 as i32, size.1 as i32),
        &mut k,
        &mut d,
        &mut rvecs,
        &mut tvecs,
        &mut std_i,
        &mut std_e,
        &mut per_view,
        model.flags(),
        criteria(200, 1e-12)?,
    )
    .map_err(cv("calibrateCamera"))?;
    let si = std_i.data_typed::<f64>().map_err(cv("Mat::data_typed"))?;
    let std = [0, 1, 2, 3].map(|i| si.get(i).copied().unwrap_or(f64::NAN));
    let per_view = per_view
        .data_typed::<f64>()
        .map_err(cv("Mat::data_typed"))?
        .to_vec();
    Ok(Intrinsics {
        k,
        d,
        rms,
        per_view,
        std,
        rvecs,
        tvecs,
    })
}

/// Calibrate a camera + projector rig from board views (Zhang & Huang 2006).
///
/// Each view is checked (image sizes, image count), the board is detected in its white image
/// (or, failing that, in the mean of all its captures),
/// and the projector point of every feature is read from the absolute phase maps. A view is
/// rejected (and reported, with the reason) when the board is not found or the phase is
/// invalid at any feature. The rest are calibrated: the camera and the projector separately
/// (`calibrateCamera` with the chosen distortion models), then `stereoCalibrate` with fixed
/// intrinsics gives `R, t` (camera → projector).
///
/// Errors: inconsistent image sizes or counts, a pattern set without absolute phase along
/// both axes, a board never found, fewer than `min_views` usable views, a failing OpenCV
/// solver, or a physically invalid result.
pub fn calibrate<T: Sample>(
    board: &BoardGeometry,
    patterns: &PatternSet,
    views: &[View<'_, T>],
    opts: &CalibrateOptions,
) -> Result<CalibrationResult, CalibError> {
    board.validate()?;
    check_board_patterns(patterns)?;
    if opts.min_views < 3 {
        return Err(CalibError::Option {
            what: "min_views",
            value: opts.min_views as f64,
            expected: "at least 3",
        });
    }
    let Some(first) = views.first() else {
        return Err(CalibError::TooFewViews {
            usable: 0,
            required: opts.min_views,
            reasons: " (no views given)".into(),
        });
    };
    let (w, h) = first.white.size();
    let nimg = patterns.image_count();
    for v in views {
        if v.fringes.len() != nimg {
            return Err(CalibError::ImageCount {
                view: v.name.into(),
                expected: nimg,
                actual: v.fringes.len(),
            });
        }
        let sizes = std::iter::once(v.white.size()).chain(v.fringes.iter().map(|p| p.size()));
        for (k, size) in sizes.enumerate() {
            if size != (w, h) {
                return Err(CalibError::ImageSize {
                    view: v.name.into(),
                    image: k,
                    expected_w: w,
                    expected_h: h,
                    actual_w: size.0,
                    actual_h: size.1,
                });
            }
        }
    }
    let (pw, ph) = (patterns.projector_width, patterns.projector_height);
    let object: Vec<Point3f> = board
        .object_points()
        .iter()
        .map(|p| Point3f::new(p[0] as f32, p[1] as f32, p[2] as f32))
        .collect();
    let mut reports = Vec::with_capacity(views.len());
    let mut cam_pts: Vector<Vector<Point2f>> = Vector::new();
    let mut proj_pts: Vector<Vector<Point2f>> = Vector::new();
    let mut used_idx = Vec::new();
    let mut found_any = false;
    for (vi, v) in views.iter().enumerate() {
        let reject = |reason: String| ViewReport {
            name: v.name.into(),
            used: false,
            rejected: Some(reason),
            camera_rms: None,
            projector_rms: None,
            stereo_rms: None,
        };
        let mean = mean_image(v.white, v.fringes);
        let corners = match detect(v.white, Some(&mean), board, opts.corners)? {
            Some(c) => Some(c),
            // the mean of all captures is a less noisy view of the board (a strongly
            // foreshortened board is sometimes found in it and not in the white image alone)
            None => detect(&mean_u8(&mean, w, h)?, Some(&mean), board, opts.corners)?,
        };
        let Some(corners) = corners else {
            reports.push(reject(
                "board not found in the white image nor in the mean of its captures".into(),
            ));
            continue;
        };
        found_any = true;
        let imgs: Vec<&[T]> = v.fringes.iter().map(|p| p.as_slice()).collect();
        let maps = decode(patterns, &imgs, w, h, &opts.decode)?;
        let mut proj = Vec::with_capacity(corners.len());
        let mut failures = Vec::new();
        for (k, c) in corners.iter().enumerate() {
            match maps.sample(c[0], c[1], &opts.decode) {
                Ok(p) if p[0] >= -0.5 && p[1] >= -0.5 && p[0] <= pw as f64 - 0.5 && p[1] <= ph as f64 - 0.5 => proj.push(p),
                Ok(p) => failures.push(format!(
                    "feature {k} at ({:.1}, {:.1}) maps outside the projector image to ({:.1}, {:.1})",
                    c[0], c[1], p[0], p[1]
                )),
                Err(e) => failures.push(format!("feature {k} at ({:.1}, {:.1}): {e}", c[0], c[1])),
            }
        }
        if !failures.is_empty() {
            let more = if failures.len() > 1 {
                format!(" (and {} more)", failures.len() - 1)
            } else {
                String::new()
            };
            reports.push(reject(format!(
                "phase invalid at {} of {} features: {}{more}",
                failures.len(),
                corners.len(),
                failures[0]
            )));
            continue;
        }
        cam_pts.push(
            corners
                .iter()
                .map(|c| Point2f::new(c[0] as f32, c[1] as f32))
                .collect(),
        );
        proj_pts.push(
            proj.iter()
                .map(|c| Point2f::new(c[0] as f32, c[1] as f32))
                .collect(),
        );
        used_idx.push(vi);
        reports.push(ViewReport {
            name: v.name.into(),
            used: true,
            rejected: None,
            camera_rms: None,
            projector_rms: None,
            stereo_rms: None,
        });
    }
    if !found_any {
        let (cols, rows) = board.pattern_size();
        return Err(CalibError::BoardNeverFound {
            views: views.len(),
            cols,
            rows,
        });
    }
    if used_idx.len() < opts.min_views {
        let reasons: Vec<String> = reports
            .iter()
            .filter_map(|r| r.rejected.as_ref().map(|why| format!("{}: {why}", r.name)))
            .collect();
        return Err(CalibError::TooFewViews {
            usable: used_idx.len(),
            required: opts.min_views,
            reasons: format!("; rejected: {}", reasons.join("; ")),
        });
    }
    let objects: Vector<Vector<Point3f>> = used_idx
        .iter()
        .map(|_| Vector::from_slice(&object))
        .collect();
    let cam = calibrate_device(&objects, &cam_pts, (w, h), opts.camera_model)?;
    let proj = calibrate_device(&objects, &proj_pts, (pw, ph), opts.projector_model)?;
    let (mut k1, mut d1, mut k2, mut d2) =
        (cam.k.clone(), cam.d.clone(), proj.k.clone(), proj.d.clone());
    let (mut r, mut t, mut e, mut f, mut per_view) = (
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
        Mat::default(),
    );
    let stereo_rms = opencv::calib3d::stereo_calibrate_extended(
        &objects,
        &cam_pts,
        &proj_pts,
        &mut k1,
        &mut d1,
        &mut k2,
        &mut d2,
        Size::new(w as i32, h as i32),
        &mut r,
        &mut t,
        &mut e,
        &mut f,
        &mut per_view,
        if opts.joint_refinement {
            opencv::calib3d::CALIB_USE_INTRINSIC_GUESS | opts.camera_model.flags()
        } else {
            opencv::calib3d::CALIB_FIX_INTRINSIC
        },
        criteria(200, 1e-12)?,
    )
    .map_err(cv("stereoCalibrate"))?;
    let at = |m: &Mat, i: i32, j: i32| m.at_2d::<f64>(i, j).copied().map_err(cv("Mat::at_2d"));
    let mut rotation = [[0.0; 3]; 3];
    for (i, row) in rotation.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = at(&r, i as i32, j as i32)?;
        }
    }
    let tv = t.data_typed::<f64>().map_err(cv("Mat::data_typed"))?;
    if tv.len() != 3 {
        return Err(CalibError::OpenCv {
            call: "stereoCalibrate",
            message: format!("translation has {} elements, expected 3", tv.len()),
        });
    }
    let translation = [tv[0], tv[1], tv[2]];
    // depth range of the features seen (camera board poses)
    let (mut zlo, mut zhi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (rv, tvec) in cam.rvecs.iter().zip(cam.tvecs.iter()) {
        let mut rm = Mat::default();
        opencv::calib3d::rodrigues_def(&rv, &mut rm).map_err(cv("Rodrigues"))?;
        let tt = tvec
            .data_typed::<f64>()
            .map_err(cv("Mat::data_typed"))?
            .to_vec();
        for p in board.object_points() {
            let z = at(&rm, 2, 0)? * p[0] + at(&rm, 2, 1)? * p[1] + at(&rm, 2, 2)? * p[2] + tt[2];
            zlo = zlo.min(z);
            zhi = zhi.max(z);
        }
    }
    let depth_range = match opts.depth_range {
        Some(d) => d,
        None => DepthRange {
            z_min: (((zlo - opts.depth_margin) / 10.0).floor() * 10.0).max(1.0),
            z_max: ((zhi + opts.depth_margin) / 10.0).ceil() * 10.0,
        },
    };
    let calibration = Calibration {
        camera: intrinsics_from(&k1, &d1, w, h)?,
        projector: intrinsics_from(&k2, &d2, pw, ph)?,
        extrinsics: Extrinsics {
            rotation,
            translation,
        },
        depth_range: Some(depth_range),
        projector_pixels: fringecast_core::PixelGeometry::Square,
    };
    calibration.validate()?;
    let stereo_pv = per_view
        .data_typed::<f64>()
        .map_err(cv("Mat::data_typed"))?
        .to_vec();
    for (n, &vi) in used_idx.iter().enumerate() {
        let rep = &mut reports[vi];
        rep.camera_rms = cam.per_view.get(n).copied();
        rep.projector_rms = proj.per_view.get(n).copied();
        rep.stereo_rms = match (stereo_pv.get(2 * n), stereo_pv.get(2 * n + 1)) {
            (Some(&a), Some(&b)) => Some([a, b]),
            _ => None,
        };
    }
    Ok(CalibrationResult {
        calibration,
        report: CalibrationReport {
            camera_rms: cam.rms,
            projector_rms: proj.rms,
            stereo_rms,
            used_views: used_idx.len(),
            features_per_view: board.feature_count(),
            camera_std: cam.std,
            projector_std: proj.std,
            camera_model: opts.camera_model,
            projector_model: opts.projector_model,
            views: reports,
        },
    })
}

/// The mean image rounded to 8 bits.
fn mean_u8(mean: &[f32], w: usize, h: usize) -> Result<Plane<u8>, CalibError> {
    let data = mean
        .iter()
        .map(|&v| v.round().clamp(0.0, 255.0) as u8)
        .collect();
    Plane::from_vec(w, h, data).map_err(|e| CalibError::OpenCv {
        call: "mean image",
        message: e.to_string(),
    })
}

/// A 3×3 `f64` matrix as an OpenCV `Mat`.
pub(crate) fn mat3(m: &[[f64; 3]; 3]) -> Result<Mat, CalibError> {
    Mat::from_slice_2d(m).map_err(cv("Mat::from_slice_2d"))
}

/// A row of `f64` as a `rows × cols` OpenCV `Mat`.
pub(crate) fn mat_from(values: &[f64], rows: i32, cols: i32) -> Result<Mat, CalibError> {
    let mut m = Mat::new_rows_cols_with_default(rows, cols, CV_64F, opencv::core::Scalar::all(0.0))
        .map_err(cv("Mat::new"))?;
    m.data_typed_mut::<f64>()
        .map_err(cv("Mat::data_typed_mut"))?
        .copy_from_slice(values);
    Ok(m)
}
