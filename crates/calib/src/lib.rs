//! System calibration of a camera + projector rig (Zhang & Huang, Opt. Eng. 45(8) 083601,
//! 2006): the projector "captures" the board through absolute phase maps, so it is
//! calibrated like a camera, then the pair is stereo-calibrated. Uses OpenCV (calib3d,
//! imgproc).
//!
//! # Pipeline ([`calibrate`])
//!
//! 1. For each board pose: a white-lit image and vertical + horizontal patterns that give the
//!    projector coordinate absolutely without calibration (multi-frequency phase shifting,
//!    Gray code + phase shifting, or Gray code alone per axis; 8- or 16-bit samples;
//!    [`capture::check_board_patterns`]).
//! 2. The board's corners are found in the white image with `findChessboardCornersSB`
//!    (`CALIB_CB_ACCURACY`, sub-pixel), [`detect`].
//! 3. Both directions are decoded (`fringecast_phase::correspondence`) into
//!    projector-coordinate maps `u^p(u, v)`, `v^p(u, v)`, which are sampled at every corner
//!    ([`correspondence`]): the corner as the projector "sees" it.
//! 4. `calibrateCamera` for the camera (corners) and for the projector (sampled projector
//!    points), each with its own distortion model; then `stereoCalibrate` with
//!    `CALIB_FIX_INTRINSIC` gives `R, t`.
//! 5. Views whose board is not found or whose phase is invalid at any feature are rejected
//!    and reported with the reason; per-view and overall reprojection RMS are reported for both
//!    devices ([`CalibrationReport`]).
//!
//! # Conventions
//!
//! Those of `fringecast-core`: millimetres; pixel coordinates with the centre of the top-left
//! pixel at `(0, 0)` (OpenCV's, so no half-pixel shifts anywhere); the world frame is the
//! camera frame; `X_p = R X_c + t` (OpenCV `stereoCalibrate`'s `R, T` with the camera as the
//! first device, the projector the second); distortion is OpenCV's `k1, k2, p1, p2, k3`.
//! Projector coordinates are the projector pixel whose pattern value the camera sees,
//! `c = Φ · T / 2π` along each fringe axis (pattern offsets removed).
//!
//! Checkerboard corners are used rather than circle centres: the imaged centre of a tilted
//! circle is not the projection of its centre (for 5 mm circles at 700 mm and 30° that bias is
//! a few hundredths of a pixel, as large as the accuracy wanted here), while a corner is a
//! point and projects exactly.
//!
//! # Accuracy on the virtual rig (σ = 1 DN, 30 poses of a 21 × 15 board; `tests/accuracy.rs`)
//!
//! Corner localisation: `findChessboardCornersSB` alone is off by about 0.1 px; `cornerSubPix`
//! on the mean of all captures of a pose (white + fringes: more light, less noise, no 8-bit
//! steps) brings it to about 0.018 px RMS against the truth. Projector points sampled at the
//! true corners are within about 0.01 projector px. Measured (29 of 30 views used: the
//! detector misses one strongly tilted board, which is rejected): reprojection RMS 0.019 px
//! (camera), 0.027 px (projector); focal lengths within 0.005 %, principal points within
//! 0.1 px (camera) and 0.12 px (projector), baseline within 0.004 %.
//!
//! Reconstructing `sphere`, `steps` and `bust` with the estimated calibration gives an RMS 3D
//! error 1.16×, 1.18× and 1.11× that with the true calibration, in the true camera frame;
//! 1.00× once the estimated camera frame is registered onto the true one. What is left is the
//! orientation of the estimated camera frame, `Δc / f` radians (7·10⁻⁵ rad here): the
//! principal point is told apart from the tangential distortion terms (which the rig's camera
//! has) only by corners far from the image centre, so `fringecast_sim::board`'s poses push
//! a board that nearly fills the field towards every part of the image. With the earlier 15
//! poses of an 11 × 8 board, the principal point was 0.35 px off and the ratios were 2.8–3.5×.
//! Joint refinement (`joint_refinement`, intrinsics free in `stereoCalibrate`), with or
//! without a distortion-free projector model, did not help on this rig: 1.17–1.30× against
//! 1.12–1.20× for separate intrinsics, in a one-off parameter study (same captures, a cruder
//! edge mask).
//!
//! # Live capture
//!
//! [`live::collect_poses`] collects board poses from a running rig through a
//! [`live::BoardSource`] (the CLI's `calibrate --live`, `docs/calibration-live.md`): a pose is
//! taken when the board is found and held still, and discarded when it moved during its
//! sequence.
//!
//! The crate does no I/O: images come in as [`fringecast_core::Plane`]s, and calibration files
//! as text ([`yaml`] for OpenCV FileStorage, [`file::CalibrationFile`] for fringecast's JSON
//! through serde).

pub mod capture;
pub mod correspondence;
pub mod detect;
pub mod error;
pub mod file;
pub mod import;
pub mod live;
pub mod load;
pub mod solve;
pub mod yaml;

pub use capture::{BoardGeometry, CalibCapture};
pub use correspondence::DecodeOptions;
pub use detect::CornerRefinement;
pub use error::CalibError;
pub use file::{CalibrationFile, FringeInfo};
pub use live::{collect_poses, BoardSource, LiveOptions, LivePose, Progress, Sequence};
pub use load::{capture_calibration, read_any_calibration, read_any_calibration_with};
pub use solve::{
    calibrate, CalibrateOptions, CalibrationReport, CalibrationResult, DistortionModel, View,
    ViewReport,
};
pub use yaml::{from_opencv_yaml, from_opencv_yaml_with, to_opencv_yaml, YamlImport};
