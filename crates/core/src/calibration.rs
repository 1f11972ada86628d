//! [`Calibration`]: a camera, a projector and the pose between them.

use serde::{Deserialize, Serialize};

use crate::camera::PinholeCamera;
use crate::error::CoreError;
use crate::pattern::PixelGeometry;
use crate::{mat3_mul, mat3_mul_vec, mat3_transpose, Mat3, Vec3};

/// Rigid transform from the camera frame to the projector frame: `X_p = R · X_c + t`
/// (millimetres). This is OpenCV `stereoCalibrate`'s `(R, T)` with the camera as the first
/// device.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Extrinsics {
    /// Row-major rotation matrix.
    pub rotation: Mat3,
    /// Translation in millimetres.
    pub translation: Vec3,
}

impl Extrinsics {
    /// Map a camera-frame point into the projector frame.
    #[inline]
    pub fn apply(&self, p: Vec3) -> Vec3 {
        let r = mat3_mul_vec(&self.rotation, &p);
        [
            r[0] + self.translation[0],
            r[1] + self.translation[1],
            r[2] + self.translation[2],
        ]
    }

    /// The projector's optical centre in the camera frame, `−Rᵀ t`.
    pub fn projector_centre(&self) -> Vec3 {
        let rt = mat3_transpose(&self.rotation);
        let c = mat3_mul_vec(&rt, &self.translation);
        [-c[0], -c[1], -c[2]]
    }

    /// Distance between the optical centres (mm).
    pub fn baseline(&self) -> f64 {
        let t = self.translation;
        (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt()
    }
}

/// Optional working volume stored with a calibration: the depth range used by the geometric
/// unwrapping constraint (`z_min`) and the farthest depth of interest.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthRange {
    /// Nearest depth (camera `z`, mm) of interest; the Φmin plane.
    pub z_min: f64,
    /// Farthest depth (camera `z`, mm) of interest.
    pub z_max: f64,
}

/// Everything that turns projector coordinates into 3D: the camera, the projector (as an
/// inverse camera) and the camera→projector pose. The world frame is the camera frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    pub camera: PinholeCamera,
    pub projector: PinholeCamera,
    /// Camera frame → projector frame.
    pub extrinsics: Extrinsics,
    /// The working volume, when known (the virtual rig always writes it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_range: Option<DepthRange>,
    /// The projector's native pixel layout. With `diamond` (a LightCrafter-class DMD), the
    /// `projector` intrinsics and size are in the **square frame** of column-pitch units
    /// (`x_s = u + ¼`, `y_s = v/2` of native column `u` and row `v`; 912 × 570 for a 912 × 1140
    /// array), and a pattern set used with it must say `projector_pixels: diamond`
    /// ([`crate::PixelGeometry`]). Default square.
    #[serde(default, skip_serializing_if = "PixelGeometry::is_square")]
    pub projector_pixels: PixelGeometry,
}

impl Calibration {
    /// Check every parameter: intrinsics, distortion invertibility, an orthonormal rotation with
    /// determinant +1, a finite non-zero baseline, and an ordered depth range.
    pub fn validate(&self) -> Result<(), CoreError> {
        self.camera.validate("camera")?;
        self.projector.validate("projector")?;
        let r = &self.extrinsics.rotation;
        let rtr = mat3_mul(&mat3_transpose(r), r);
        let mut dev: f64 = 0.0;
        for (i, row) in rtr.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                let e = if i == j { 1.0 } else { 0.0 };
                dev = dev.max((v - e).abs());
            }
        }
        let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
            - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
            + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
        if !dev.is_finite() || dev > 1e-5 {
            return Err(CoreError::Parameter {
                what: "extrinsics rotation: max |RᵀR − I|".into(),
                value: dev,
                expected: "an orthonormal matrix (below 1e-5)",
            });
        }
        if (det - 1.0).abs() > 1e-5 {
            return Err(CoreError::Parameter {
                what: "extrinsics rotation determinant".into(),
                value: det,
                expected: "+1 (a rotation, not a reflection)",
            });
        }
        let b = self.extrinsics.baseline();
        if !b.is_finite() || !(1e-3..=1e6).contains(&b) {
            return Err(CoreError::Parameter {
                what: "baseline |t| (mm)".into(),
                value: b,
                expected: "finite and between 0.001 mm and 1 km",
            });
        }
        if let Some(d) = self.depth_range {
            if !(d.z_min.is_finite() && d.z_max.is_finite() && d.z_min > 0.0 && d.z_max > d.z_min) {
                return Err(CoreError::Parameter {
                    what: "depth_range z_min (mm)".into(),
                    value: d.z_min,
                    expected: "0 < z_min < z_max, both finite",
                });
            }
        }
        Ok(())
    }

    /// Angle (radians) between the camera ray and the projector ray at a point.
    pub fn triangulation_angle(&self, p: Vec3) -> f64 {
        let c = self.extrinsics.projector_centre();
        let a = p;
        let b = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
        let na = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        let nb = (b[0] * b[0] + b[1] * b[1] + b[2] * b[2]).sqrt();
        (dot / (na * nb)).clamp(-1.0, 1.0).acos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::BrownDistortion;
    use crate::rotation_from_rodrigues;

    fn calib() -> Calibration {
        let cam = PinholeCamera {
            width: 640,
            height: 480,
            fx: 1500.0,
            fy: 1500.0,
            cx: 319.5,
            cy: 239.5,
            distortion: BrownDistortion::default(),
        };
        Calibration {
            camera: cam,
            projector: PinholeCamera {
                width: 1140,
                height: 912,
                fx: 2100.0,
                fy: 2100.0,
                cx: 569.5,
                cy: 455.5,
                distortion: BrownDistortion::default(),
            },
            extrinsics: Extrinsics {
                rotation: rotation_from_rodrigues([0.0, -0.3, 0.0]),
                translation: [-200.0, 0.0, 60.0],
            },
            depth_range: Some(DepthRange {
                z_min: 600.0,
                z_max: 800.0,
            }),
            projector_pixels: PixelGeometry::Square,
        }
    }

    #[test]
    fn valid_calibration_passes_and_round_trips_json() {
        let c = calib();
        c.validate().unwrap();
        let s = serde_json::to_string(&c).unwrap();
        let back: Calibration = serde_json::from_str(&s).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn impossible_values_are_named() {
        let mut c = calib();
        c.extrinsics.rotation[0][0] = 2.0;
        assert!(c.validate().unwrap_err().to_string().contains("rotation"));
        let mut c = calib();
        c.extrinsics.translation = [0.0; 3];
        assert!(c.validate().unwrap_err().to_string().contains("baseline"));
        let mut c = calib();
        c.projector.fy = 0.0;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("projector focal length fy"));
        let mut c = calib();
        c.depth_range = Some(DepthRange {
            z_min: 900.0,
            z_max: 800.0,
        });
        assert!(c.validate().is_err());
    }

    #[test]
    fn projector_centre_maps_to_origin() {
        let c = calib();
        let pc = c.extrinsics.projector_centre();
        let o = c.extrinsics.apply(pc);
        assert!(o.iter().all(|v| v.abs() < 1e-9));
    }
}
