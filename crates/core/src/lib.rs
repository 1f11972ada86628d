//! Shared types for fringecast.
//!
//! # Conventions (used by every crate of the workspace)
//!
//! * **Units.** Lengths are millimetres. Angles are radians. Image values are digital numbers
//!   (DN, 0–255 for 8-bit captures) unless a type says otherwise.
//! * **World frame.** The *camera frame* with OpenCV axes: origin at the camera's optical centre,
//!   `+x` right, `+y` down, `+z` forward (into the scene). Every 3D point fringecast produces is
//!   in this frame.
//! * **Projector pose.** [`Extrinsics`] maps camera-frame points into the projector frame:
//!   `X_p = R · X_c + t` (OpenCV's `stereoCalibrate` convention with the camera first).
//! * **Pixel coordinates.** OpenCV's: the *centre* of the top-left pixel is `(0, 0)`, `u` grows
//!   to the right (columns), `v` grows downward (rows). A pixel `(i, j)` covers
//!   `[i − ½, i + ½] × [j − ½, j + ½]`. The projector uses the same convention in its own image.
//! * **Images.** [`Plane`] is row-major, tightly packed: element `(x, y)` is at `y · width + x`.
//! * **Phase.** A phase-shift group with period `T` along an axis encodes the projector
//!   coordinate `c` as absolute phase `Φ = 2π · c / T + φ0` (see [`pattern`]).

pub mod bayer;
pub mod calibration;
pub mod camera;
pub mod error;
pub mod pattern;
pub mod plane;

pub use bayer::CfaPattern;
pub use calibration::{Calibration, DepthRange, Extrinsics};
pub use camera::{BrownDistortion, PinholeCamera};
pub use error::CoreError;
pub use pattern::{
    heterodyne_beats, heterodyne_period, AxisPlan, BitOrder, CodeKind, FringeAxis, GrayCodeGroup,
    InverseLayout, PatternGroup, PatternSet, PhaseShiftGroup, PixelGeometry, Polarity,
    TemporalUnwrap, ThresholdSource, UnwrapMethod,
};
pub use plane::Plane;

/// A 3-vector of `f64` (millimetres when it is a point).
pub type Vec3 = [f64; 3];
/// A row-major 3×3 matrix of `f64`.
pub type Mat3 = [[f64; 3]; 3];

/// `m · v`.
#[inline]
pub fn mat3_mul_vec(m: &Mat3, v: &Vec3) -> Vec3 {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// `a · b` for 3×3 matrices.
pub fn mat3_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}

/// Transpose of a 3×3 matrix.
pub fn mat3_transpose(m: &Mat3) -> Mat3 {
    let mut r = [[0.0; 3]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, cell) in row.iter_mut().enumerate() {
            *cell = m[j][i];
        }
    }
    r
}

/// Rotation matrix from a rotation vector (axis × angle, radians; Rodrigues' formula).
pub fn rotation_from_rodrigues(r: Vec3) -> Mat3 {
    let theta = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    if theta < 1e-15 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let k = [r[0] / theta, r[1] / theta, r[2] / theta];
    let (s, c) = theta.sin_cos();
    let v = 1.0 - c;
    [
        [
            c + k[0] * k[0] * v,
            k[0] * k[1] * v - k[2] * s,
            k[0] * k[2] * v + k[1] * s,
        ],
        [
            k[1] * k[0] * v + k[2] * s,
            c + k[1] * k[1] * v,
            k[1] * k[2] * v - k[0] * s,
        ],
        [
            k[2] * k[0] * v - k[1] * s,
            k[2] * k[1] * v + k[0] * s,
            c + k[2] * k[2] * v,
        ],
    ]
}
