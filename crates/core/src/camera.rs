//! Pinhole camera with Brown–Conrady distortion (OpenCV's model with `k1, k2, p1, p2, k3`).
//!
//! A projector is modelled the same way, as an inverse camera: its "image" is the pattern it
//! shows, and [`PinholeCamera::project`] gives the projector pixel that lights a 3D point.

use serde::{Deserialize, Serialize};

use crate::error::CoreError;
use crate::plane::check_size;
use crate::Vec3;

/// Brown–Conrady lens distortion on normalised image coordinates (OpenCV's
/// `(k1, k2, p1, p2, k3)`):
///
/// ```text
/// r² = x² + y²,  g = 1 + k1 r² + k2 r⁴ + k3 r⁶
/// x_d = x g + 2 p1 x y + p2 (r² + 2x²)
/// y_d = y g + p1 (r² + 2y²) + 2 p2 x y
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BrownDistortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
}

impl BrownDistortion {
    /// True when every coefficient is zero.
    pub fn is_zero(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0 && self.k3 == 0.0
    }

    /// OpenCV order `[k1, k2, p1, p2, k3]`.
    pub fn to_array(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// From OpenCV order `[k1, k2, p1, p2, k3]`.
    pub fn from_array(a: [f64; 5]) -> Self {
        Self {
            k1: a[0],
            k2: a[1],
            p1: a[2],
            p2: a[3],
            k3: a[4],
        }
    }

    /// Distort undistorted normalised coordinates.
    #[inline]
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let g = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        (
            x * g + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * g + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// Jacobian of [`distort`](Self::distort): `[[∂xd/∂x, ∂xd/∂y], [∂yd/∂x, ∂yd/∂y]]`.
    #[inline]
    pub fn jacobian(&self, x: f64, y: f64) -> [[f64; 2]; 2] {
        let r2 = x * x + y * y;
        let g = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let dg = 2.0 * (self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2)); // ∂g/∂x = x·dg
        [
            [
                g + x * x * dg + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
                x * y * dg + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
            ],
            [
                x * y * dg + 2.0 * self.p1 * x + 2.0 * self.p2 * y,
                g + y * y * dg + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
            ],
        ]
    }

    /// Invert [`distort`](Self::distort) by Newton's method. Returns `None` when it does not
    /// converge (far outside the region where the model is invertible).
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        if self.is_zero() {
            return Some((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..50 {
            let (fx, fy) = self.distort(x, y);
            let (ex, ey) = (fx - xd, fy - yd);
            if ex.abs() < 1e-14 && ey.abs() < 1e-14 {
                return self.on_monotonic_branch(x, y).then_some((x, y));
            }
            let j = self.jacobian(x, y);
            let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
            if det.abs() < 1e-12 || !det.is_finite() {
                return None;
            }
            x -= (j[1][1] * ex - j[0][1] * ey) / det;
            y -= (-j[1][0] * ex + j[0][0] * ey) / det;
        }
        let (fx, fy) = self.distort(x, y);
        ((fx - xd).abs() < 1e-10 && (fy - yd).abs() < 1e-10 && self.on_monotonic_branch(x, y))
            .then_some((x, y))
    }

    /// True when `(x, y)` is on the physically meaningful branch of the model: the map keeps
    /// its orientation (positive Jacobian determinant) and a positive radial factor along the
    /// whole segment from the optical axis to the point.
    fn on_monotonic_branch(&self, x: f64, y: f64) -> bool {
        (1..=16).all(|i| {
            let t = i as f64 / 16.0;
            let (xt, yt) = (x * t, y * t);
            let r2 = xt * xt + yt * yt;
            let g = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
            let j = self.jacobian(xt, yt);
            g > 0.0 && j[0][0] * j[1][1] - j[0][1] * j[1][0] > 0.0
        })
    }
}

/// A pinhole camera (or projector) of `width × height` pixels with zero skew and Brown
/// distortion. Pixel coordinates follow the crate convention (centre of the top-left pixel is
/// `(0, 0)`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PinholeCamera {
    pub width: usize,
    pub height: usize,
    /// Focal length in pixels along `u`.
    pub fx: f64,
    /// Focal length in pixels along `v`.
    pub fy: f64,
    /// Principal point `u`.
    pub cx: f64,
    /// Principal point `v`.
    pub cy: f64,
    #[serde(default)]
    pub distortion: BrownDistortion,
}

impl PinholeCamera {
    /// The 3×3 camera matrix `K`.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Pixel of undistorted normalised coordinates `(x, y) = (X/Z, Y/Z)`.
    #[inline]
    pub fn normalized_to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        let (xd, yd) = self.distortion.distort(x, y);
        (self.fx * xd + self.cx, self.fy * yd + self.cy)
    }

    /// Undistorted normalised coordinates of pixel `(u, v)`: the ray `(x, y, 1)` in this
    /// device's frame. `None` if the distortion model cannot be inverted there.
    #[inline]
    pub fn pixel_to_normalized(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        self.distortion
            .undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)
    }

    /// The pixel where the point `p` (in this device's frame) is imaged, or `None` when the
    /// point is not in front of the device.
    #[inline]
    pub fn project(&self, p: Vec3) -> Option<(f64, f64)> {
        if p[2] <= 1e-9 {
            return None;
        }
        Some(self.normalized_to_pixel(p[0] / p[2], p[1] / p[2]))
    }

    /// True when `(u, v)` lies inside the image (within the outer pixel edges).
    #[inline]
    pub fn contains(&self, u: f64, v: f64) -> bool {
        u >= -0.5 && v >= -0.5 && u < self.width as f64 - 0.5 && v < self.height as f64 - 0.5
    }

    /// Check that the parameters are physically possible and that distortion is invertible
    /// over the whole image.
    pub fn validate(&self, what: &'static str) -> Result<(), CoreError> {
        check_size(self.width, self.height)?;
        let param = |ok: bool, name: &'static str, value: f64, expected: &'static str| {
            if ok {
                Ok(())
            } else {
                Err(CoreError::Parameter {
                    what: format!("{what} {name}"),
                    value,
                    expected,
                })
            }
        };
        let (w, h) = (self.width as f64, self.height as f64);
        param(
            self.fx.is_finite() && self.fx > 1.0 && self.fx < 1e6,
            "focal length fx",
            self.fx,
            "a finite value in (1, 1e6) pixels",
        )?;
        param(
            self.fy.is_finite() && self.fy > 1.0 && self.fy < 1e6,
            "focal length fy",
            self.fy,
            "a finite value in (1, 1e6) pixels",
        )?;
        param(
            self.cx.is_finite() && self.cx > -w && self.cx < 2.0 * w,
            "principal point cx",
            self.cx,
            "within one image width of the image",
        )?;
        param(
            self.cy.is_finite() && self.cy > -h && self.cy < 2.0 * h,
            "principal point cy",
            self.cy,
            "within one image height of the image (projectors may have a large offset)",
        )?;
        for (name, v) in [
            ("distortion k1", self.distortion.k1),
            ("distortion k2", self.distortion.k2),
            ("distortion p1", self.distortion.p1),
            ("distortion p2", self.distortion.p2),
            ("distortion k3", self.distortion.k3),
        ] {
            param(
                v.is_finite() && v.abs() < 100.0,
                name,
                v,
                "a finite value below 100 in magnitude",
            )?;
        }
        // Distortion must be invertible at the image corners and edge midpoints.
        for (u, v) in [
            (-0.5, -0.5),
            (w - 0.5, -0.5),
            (-0.5, h - 0.5),
            (w - 0.5, h - 0.5),
            (w / 2.0, -0.5),
            (-0.5, h / 2.0),
        ] {
            if self.pixel_to_normalized(u, v).is_none() {
                return Err(CoreError::Parameter {
                    what: format!("{what} lens distortion at u"),
                    value: u,
                    expected: "a model that can be inverted over the whole image",
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn lens() -> BrownDistortion {
        BrownDistortion {
            k1: -0.12,
            k2: 0.08,
            p1: 0.001,
            p2: -0.0007,
            k3: -0.01,
        }
    }

    proptest! {
        #[test]
        fn undistort_inverts_distort(x in -0.4f64..0.4, y in -0.3f64..0.3) {
            let d = lens();
            let (xd, yd) = d.distort(x, y);
            let (xu, yu) = d.undistort(xd, yd).unwrap();
            prop_assert!((xu - x).abs() < 1e-10 && (yu - y).abs() < 1e-10);
        }

        #[test]
        fn jacobian_matches_finite_differences(x in -0.4f64..0.4, y in -0.3f64..0.3) {
            let d = lens();
            let j = d.jacobian(x, y);
            let h = 1e-6;
            let (a, b) = d.distort(x + h, y);
            let (c, e) = d.distort(x - h, y);
            prop_assert!(((a - c) / (2.0 * h) - j[0][0]).abs() < 1e-6);
            prop_assert!(((b - e) / (2.0 * h) - j[1][0]).abs() < 1e-6);
            let (a, b) = d.distort(x, y + h);
            let (c, e) = d.distort(x, y - h);
            prop_assert!(((a - c) / (2.0 * h) - j[0][1]).abs() < 1e-6);
            prop_assert!(((b - e) / (2.0 * h) - j[1][1]).abs() < 1e-6);
        }
    }

    #[test]
    fn project_then_back_is_the_ray() {
        let cam = PinholeCamera {
            width: 640,
            height: 480,
            fx: 1500.0,
            fy: 1500.0,
            cx: 319.5,
            cy: 239.5,
            distortion: lens(),
        };
        let p = [40.0, -25.0, 700.0];
        let (u, v) = cam.project(p).unwrap();
        let (x, y) = cam.pixel_to_normalized(u, v).unwrap();
        assert!((x - p[0] / p[2]).abs() < 1e-12 && (y - p[1] / p[2]).abs() < 1e-12);
        assert!(cam.validate("camera").is_ok());
    }

    #[test]
    fn impossible_values_are_rejected() {
        let mut cam = PinholeCamera {
            width: 640,
            height: 480,
            fx: 1500.0,
            fy: 1500.0,
            cx: 319.5,
            cy: 239.5,
            distortion: BrownDistortion::default(),
        };
        cam.fx = -3.0;
        let e = cam.validate("camera").unwrap_err().to_string();
        assert!(e.contains("fx"), "{e}");
        cam.fx = 1500.0;
        cam.distortion.k1 = f64::NAN;
        assert!(cam.validate("camera").is_err());
        cam.distortion.k1 = -40.0;
        assert!(
            cam.validate("camera").is_err(),
            "non-invertible lens accepted"
        );
    }
}
