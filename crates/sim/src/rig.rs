//! The default virtual rig.

use fringecast_core::{BrownDistortion, Calibration, DepthRange, Extrinsics, PinholeCamera};

/// Triangulation angle of the default rig at 700 mm on the optical axis (degrees).
pub const DEFAULT_ANGLE_DEG: f64 = 18.0;
/// Working distance the default rig is designed for (mm).
pub const WORKING_DISTANCE: f64 = 700.0;

/// The default rig, close to the paper's (camera 480×640, LightCrafter 4500 class projector):
///
/// * camera 640×480, `f = 1500 px` (a 300 mm wide field at 700 mm), principal point near the
///   centre, mild barrel distortion (`k1 = −0.08, k2 = 0.05, p1 = 5e-4, p2 = −3e-4`);
/// * projector 1140×912 (fringes along its 1140-pixel axis: `T2 = 380` is exactly three
///   periods), `f = 2100 px` (about 380 mm wide at 700 mm), no lens distortion;
/// * the projector's centre `227.4 mm` to the camera's right (`+x`), yawed so that its axis
///   crosses the camera axis at 700 mm: an 18° triangulation angle there;
/// * working volume `z_min = 600 mm` (the Φmin plane) to `z_max = 950 mm`.
pub fn default_rig() -> Calibration {
    let theta = DEFAULT_ANGLE_DEG.to_radians();
    let b = WORKING_DISTANCE * theta.tan();
    // Projector axes in the camera frame (columns of R_cp): x_p = (cos θ, 0, sin θ), y_p = y,
    // z_p = (−sin θ, 0, cos θ). R = R_cpᵀ maps camera → projector; t = −R·C.
    let (s, c) = theta.sin_cos();
    let rotation = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]];
    let centre = [b, 0.0, 0.0];
    let translation = [
        -(rotation[0][0] * centre[0] + rotation[0][1] * centre[1] + rotation[0][2] * centre[2]),
        -(rotation[1][0] * centre[0] + rotation[1][1] * centre[1] + rotation[1][2] * centre[2]),
        -(rotation[2][0] * centre[0] + rotation[2][1] * centre[1] + rotation[2][2] * centre[2]),
    ];
    Calibration {
        camera: PinholeCamera {
            width: 640,
            height: 480,
            fx: 1500.0,
            fy: 1500.0,
            cx: 319.3,
            cy: 240.6,
            distortion: BrownDistortion {
                k1: -0.08,
                k2: 0.05,
                p1: 5e-4,
                p2: -3e-4,
                k3: 0.0,
            },
        },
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
            rotation,
            translation,
        },
        depth_range: Some(DepthRange {
            z_min: 600.0,
            z_max: 950.0,
        }),
        projector_pixels: fringecast_core::PixelGeometry::Square,
    }
}

/// The default rig with a camera of `width × height` pixels and the same field of view (the
/// focal length scales with the width; the principal point keeps its relative position).
pub fn rig_with_camera(width: usize, height: usize) -> Calibration {
    let mut r = default_rig();
    let s = width as f64 / r.camera.width as f64;
    let c = &mut r.camera;
    c.cx = (c.cx + 0.5) * s - 0.5;
    c.cy = (c.cy + 0.5) * (height as f64 / c.height as f64) - 0.5;
    c.fx *= s;
    c.fy *= s;
    c.width = width;
    c.height = height;
    r
}

/// The default rig with the projector *above* the camera (`−y`, the same 227.4 mm), pitched so
/// that its axis crosses the camera axis at 700 mm: the baseline is vertical, so the
/// projector's `y` (row) coordinate carries the depth and `x` hardly does.
pub fn vertical_baseline_rig() -> Calibration {
    let mut r = default_rig();
    let theta = DEFAULT_ANGLE_DEG.to_radians();
    let b = WORKING_DISTANCE * theta.tan();
    // projector axes in the camera frame: x_p = x, y_p = (0, cos θ, −sin θ),
    // z_p = (0, sin θ, cos θ) (towards the camera axis at 700 mm from (0, −b, 0))
    let (s, c) = theta.sin_cos();
    let rotation = [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]];
    let centre = [0.0, -b, 0.0];
    let mut translation = [0.0; 3];
    for (t, row) in translation.iter_mut().zip(&rotation) {
        *t = -(row[0] * centre[0] + row[1] * centre[1] + row[2] * centre[2]);
    }
    r.extrinsics = Extrinsics {
        rotation,
        translation,
    };
    r
}

/// A diamond-pixel projector (LightCrafter 4500 class: 912 native columns × 1140 native half
/// rows, [`fringecast_core::PixelGeometry::Diamond`]) on the default rig's geometry, or, with
/// `vertical`, on [`vertical_baseline_rig`]'s: the calibration is in the 912 × 570 square
/// frame (column pitch), `f = 1680 px` (the default projector's field per column), centred.
/// Pattern sets for it are 912 × 1140 with `projector_pixels: diamond`.
pub fn diamond_rig(vertical: bool) -> Calibration {
    let mut r = if vertical {
        vertical_baseline_rig()
    } else {
        default_rig()
    };
    r.projector = PinholeCamera {
        width: 912,
        height: 570,
        fx: 1680.0,
        fy: 1680.0,
        cx: 455.5,
        cy: 284.5,
        distortion: BrownDistortion::default(),
    };
    r.projector_pixels = fringecast_core::PixelGeometry::Diamond;
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_rig_matches_the_design() {
        let r = default_rig();
        r.validate().unwrap();
        // ≈ 300 mm wide field at 700 mm
        let field = r.camera.width as f64 / r.camera.fx * 700.0;
        assert!((field - 300.0).abs() < 5.0, "{field}");
        let angle = r.triangulation_angle([0.0, 0.0, 700.0]).to_degrees();
        assert!((15.0..=20.0).contains(&angle), "{angle}");
        // the projector's axis crosses the camera axis at 700 mm: that point is near the
        // projector's principal point
        let (u, v) = r
            .projector
            .project(r.extrinsics.apply([0.0, 0.0, 700.0]))
            .unwrap();
        assert!(
            (u - 569.5).abs() < 1e-6 && (v - 455.5).abs() < 1e-6,
            "{u} {v}"
        );
    }
}
