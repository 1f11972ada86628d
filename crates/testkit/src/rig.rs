//! The virtual rig's calibration at any scale and phase maps of simple scenes computed
//! through the exact projector model (no rendering, no noise): the inputs of the codec and
//! video tests.

use std::f64::consts::PI;

use fringecast_core::{Calibration, DepthRange, FringeAxis};
use fringecast_geometry::maps::projector_coordinate;
use fringecast_geometry::{camera_rays, ReferencePhase, TriangulationMaps};

pub const T1: f64 = 36.0;
pub const T2: f64 = 380.0;
pub const Z_MIN: f64 = 600.0;

/// The virtual rig ([`fringecast_sim::rig_with_camera`]) with its camera scaled by `1/k`
/// (640×480 / k, the same field of view) and the depth range `[Z_MIN, 1000]` mm.
pub fn rig_scaled(k: usize) -> Calibration {
    let mut c = fringecast_sim::rig_with_camera(640 / k, 480 / k);
    c.depth_range = Some(DepthRange {
        z_min: Z_MIN,
        z_max: 1000.0,
    });
    c
}

pub fn rig() -> Calibration {
    rig_scaled(1)
}

/// A scene: depth along each camera ray `(x, y, 1)`, or `None` for no surface.
pub type Scene = dyn Fn([f64; 2]) -> Option<f64>;

/// A sphere of radius `r` centred at `c` in front of a plane `z = zp + ax·X + ay·Y`.
pub fn sphere_on_plane(
    c: [f64; 3],
    r: f64,
    zp: f64,
    ax: f64,
    ay: f64,
) -> impl Fn([f64; 2]) -> Option<f64> {
    move |ray: [f64; 2]| {
        let d = [ray[0], ray[1], 1.0];
        let dd = d[0] * d[0] + d[1] * d[1] + 1.0;
        let dc = d[0] * c[0] + d[1] * c[1] + d[2] * c[2];
        let cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
        let disc = dc * dc - dd * (cc - r * r);
        if disc > 0.0 {
            let t = (dc - disc.sqrt()) / dd;
            if t > 0.0 {
                return Some(t);
            }
        }
        // plane: z = zp + ax·(t dx) + ay·(t dy) with z = t
        let den = 1.0 - ax * ray[0] - ay * ray[1];
        (den > 1e-6).then(|| zp / den)
    }
}

/// Absolute phase `2π c / T1` of a scene at every camera pixel (NaN where there is no surface
/// or the projector does not light it), and the depth used.
pub fn phase_map(calib: &Calibration, scene: &Scene) -> (Vec<f32>, Vec<f64>) {
    let rays = camera_rays(&calib.camera).expect("rays");
    let mut phase = vec![f32::NAN; rays.len()];
    let mut depth = vec![f64::NAN; rays.len()];
    for (i, r) in rays.iter().enumerate() {
        if let Some(z) = scene(*r) {
            if let Some(c) = projector_coordinate(calib, FringeAxis::X, *r, z) {
                if (0.0..calib.projector.width as f64).contains(&c) {
                    phase[i] = (2.0 * PI * c / T1) as f32;
                    depth[i] = z;
                }
            }
        }
    }
    (phase, depth)
}

/// A smooth texture with some detail (0–255).
pub fn texture(w: usize, h: usize) -> Vec<u8> {
    (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            (128.0
                + 80.0 * (x / 23.0).sin() * (y / 17.0).cos()
                + 30.0 * ((x + 2.0 * y) / 3.1).sin())
            .round()
            .clamp(0.0, 255.0) as u8
        })
        .collect()
}

/// The Φmin map of period `period` at `Z_MIN` and whether phase grows with depth.
pub fn phi_min(calib: &Calibration, period: f64) -> (Vec<f32>, bool) {
    let maps = TriangulationMaps::new(calib, FringeAxis::X).expect("maps");
    let r = ReferencePhase::new(calib, &maps, period, Z_MIN).expect("reference");
    (
        r.phase,
        r.direction == fringecast_phase::unwrap::Direction::Increasing,
    )
}

/// XYZ of a phase map through the triangulation maps.
pub fn xyz_of(calib: &Calibration, phase: &[f32]) -> Vec<f32> {
    let maps = TriangulationMaps::new(calib, FringeAxis::X).expect("maps");
    let mut xyz = vec![0f32; 3 * phase.len()];
    maps.phase_to_xyz(phase, (T1 / (2.0 * PI)) as f32, &mut xyz)
        .expect("xyz");
    xyz
}
