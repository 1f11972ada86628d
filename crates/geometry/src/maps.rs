//! Per-pixel maps computed once per calibration: camera rays, triangulation coefficients and
//! the Φmin reference phase with its depth range.

use std::f64::consts::PI;

use rayon::prelude::*;

use fringecast_core::{Calibration, FringeAxis, PinholeCamera};
use fringecast_phase::unwrap::Direction;

use crate::error::GeometryError;

/// The undistorted normalised ray `(x, y)` (direction `(x, y, 1)`) of every camera pixel
/// centre, row-major.
pub fn camera_rays(cam: &PinholeCamera) -> Result<Vec<[f64; 2]>, GeometryError> {
    let w = cam.width;
    let rows: Vec<Result<Vec<[f64; 2]>, GeometryError>> = (0..cam.height)
        .into_par_iter()
        .map(|v| {
            (0..w)
                .map(|u| {
                    cam.pixel_to_normalized(u as f64, v as f64)
                        .map(|(x, y)| [x, y])
                        .ok_or(GeometryError::Undistort { u, v })
                })
                .collect()
        })
        .collect();
    let mut out = Vec::with_capacity(w * cam.height);
    for r in rows {
        out.extend(r?);
    }
    Ok(out)
}

/// `z = (n0 + n1·c) / (d0 + d1·c)` for one camera ray (`f64`, absolute `c`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RayCoefficients {
    pub n0: f64,
    pub n1: f64,
    pub d0: f64,
    pub d1: f64,
}

impl RayCoefficients {
    /// The coefficients for the ray `(x, y, 1)`, ignoring projector distortion.
    pub fn new(calib: &Calibration, axis: FringeAxis, ray: [f64; 2]) -> Self {
        let r = fringecast_core::mat3_mul_vec(&calib.extrinsics.rotation, &[ray[0], ray[1], 1.0]);
        let t = calib.extrinsics.translation;
        let p = &calib.projector;
        let (f, c0, ra, ta) = match axis {
            FringeAxis::X => (p.fx, p.cx, r[0], t[0]),
            FringeAxis::Y => (p.fy, p.cy, r[1], t[1]),
        };
        Self {
            n0: f * ta + c0 * t[2],
            n1: -t[2],
            d0: -(c0 * r[2] + f * ra),
            d1: r[2],
        }
    }

    /// Depth `z` for undistorted projector coordinate `c`.
    #[inline]
    pub fn depth(&self, c: f64) -> f64 {
        (self.n0 + self.n1 * c) / (self.d0 + self.d1 * c)
    }
}

/// The projector coordinate along `axis` (with projector distortion) of the point at depth `z`
/// on the camera ray `(x, y, 1)`. `None` behind the projector.
pub fn projector_coordinate(
    calib: &Calibration,
    axis: FringeAxis,
    ray: [f64; 2],
    z: f64,
) -> Option<f64> {
    let p = calib.extrinsics.apply([ray[0] * z, ray[1] * z, z]);
    calib.projector.project(p).map(|(u, v)| axis.pick(u, v))
}

/// Solve `projector_coordinate(z) = c` by secant steps from `z0`. Returns `None` when it does
/// not converge.
fn refine_depth(
    calib: &Calibration,
    axis: FringeAxis,
    ray: [f64; 2],
    c: f64,
    z0: f64,
) -> Option<f64> {
    let g = |z: f64| projector_coordinate(calib, axis, ray, z).map(|v| v - c);
    let (mut za, mut zb) = (z0, z0 + 0.5);
    let (mut ga, mut gb) = (g(za)?, g(zb)?);
    for _ in 0..20 {
        if gb.abs() < 1e-9 {
            return Some(zb);
        }
        let den = gb - ga;
        if den.abs() < 1e-300 || !den.is_finite() {
            return None;
        }
        let zn = zb - gb * (zb - za) / den;
        za = zb;
        ga = gb;
        zb = zn;
        gb = g(zb)?;
    }
    (gb.abs() < 1e-6).then_some(zb)
}

/// Per-pixel triangulation maps for one fringe axis (see the crate docs for the formula).
#[derive(Clone, Debug)]
pub struct TriangulationMaps {
    width: usize,
    height: usize,
    axis: FringeAxis,
    c_ref: f32,
    n0: Vec<f32>,
    n1: Vec<f32>,
    d0: Vec<f32>,
    d1: Vec<f32>,
    dx: Vec<f32>,
    dy: Vec<f32>,
    /// Present when the projector has lens distortion: the exact slow path needs the rays.
    exact: Option<(Calibration, Vec<[f64; 2]>)>,
}

impl TriangulationMaps {
    /// Build the maps for a validated calibration and the fringe axis of the phase used.
    pub fn new(calib: &Calibration, axis: FringeAxis) -> Result<Self, GeometryError> {
        calib.validate()?;
        let rays = camera_rays(&calib.camera)?;
        let c_ref = match axis {
            FringeAxis::X => calib.projector.width as f64 / 2.0,
            FringeAxis::Y => calib.projector.height as f64 / 2.0,
        };
        let n = rays.len();
        let (mut n0, mut n1, mut d0, mut d1) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        let (mut dx, mut dy) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for ray in &rays {
            let k = RayCoefficients::new(calib, axis, *ray);
            n0.push((k.n0 + k.n1 * c_ref) as f32);
            n1.push(k.n1 as f32);
            d0.push((k.d0 + k.d1 * c_ref) as f32);
            d1.push(k.d1 as f32);
            dx.push(ray[0] as f32);
            dy.push(ray[1] as f32);
        }
        let exact = (!calib.projector.distortion.is_zero()).then(|| (calib.clone(), rays));
        Ok(Self {
            width: calib.camera.width,
            height: calib.camera.height,
            axis,
            c_ref: c_ref as f32,
            n0,
            n1,
            d0,
            d1,
            dx,
            dy,
            exact,
        })
    }

    /// Camera image size.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The fringe axis the maps were built for.
    pub fn axis(&self) -> FringeAxis {
        self.axis
    }

    /// True when depths are refined on the exact projection because the projector has lens
    /// distortion (the slow path).
    pub fn is_refined(&self) -> bool {
        self.exact.is_some()
    }

    /// The stored coefficients of pixel `i` as `(n0, n1, d0, d1, dx, dy)`, for a coordinate
    /// measured relative to [`c_ref`](Self::c_ref).
    pub fn coefficients(&self, i: usize) -> [f32; 6] {
        [
            self.n0[i], self.n1[i], self.d0[i], self.d1[i], self.dx[i], self.dy[i],
        ]
    }

    /// The undistorted camera rays `(d_x, d_y)` of every pixel as `f32` maps.
    pub fn rays(&self) -> (&[f32], &[f32]) {
        (&self.dx, &self.dy)
    }

    /// The map-wide reference coordinate that stored coefficients are relative to.
    pub fn c_ref(&self) -> f32 {
        self.c_ref
    }

    /// Depth of pixel `i` for projector coordinate `c` (exact, `f64`).
    pub fn depth_exact(&self, i: usize, c: f64) -> Option<f64> {
        let cr = c - self.c_ref as f64;
        let z0 = (self.n0[i] as f64 + self.n1[i] as f64 * cr)
            / (self.d0[i] as f64 + self.d1[i] as f64 * cr);
        match &self.exact {
            None => (z0.is_finite() && z0 > 0.0).then_some(z0),
            Some((calib, rays)) => refine_depth(calib, self.axis, rays[i], c, z0),
        }
    }

    /// Scalar oracle: for pixels `start .. start + coord.len()`, absolute phase `phase` (NaN
    /// where invalid) with `scale = T/2π` → interleaved XYZ (NaN where invalid or behind the
    /// camera).
    pub fn phase_to_xyz_scalar(&self, start: usize, phase: &[f32], scale: f32, xyz: &mut [f32]) {
        for (j, &ph) in phase.iter().enumerate() {
            let i = start + j;
            let c = ph * scale - self.c_ref;
            let mut z = (self.n0[i] + self.n1[i] * c) / (self.d0[i] + self.d1[i] * c);
            if let Some((calib, rays)) = &self.exact {
                if z.is_finite() {
                    z = refine_depth(calib, self.axis, rays[i], (ph * scale) as f64, z as f64)
                        .map_or(f32::NAN, |v| v as f32);
                }
            }
            let o = &mut xyz[3 * j..3 * j + 3];
            if z.is_finite() && z > 0.0 {
                o[0] = z * self.dx[i];
                o[1] = z * self.dy[i];
                o[2] = z;
            } else {
                o.fill(f32::NAN);
            }
        }
    }

    /// [`phase_to_xyz_scalar`](Self::phase_to_xyz_scalar) over the whole image, in parallel.
    pub fn phase_to_xyz(
        &self,
        phase: &[f32],
        scale: f32,
        xyz: &mut [f32],
    ) -> Result<(), GeometryError> {
        let n = self.width * self.height;
        if phase.len() != n || xyz.len() != 3 * n {
            return Err(GeometryError::Mismatch {
                what: "phase/XYZ buffer length",
                expected: format!("{n} / {}", 3 * n),
                actual: format!("{} / {}", phase.len(), xyz.len()),
            });
        }
        let chunk = 4096;
        xyz.par_chunks_mut(3 * chunk)
            .zip(phase.par_chunks(chunk))
            .enumerate()
            .for_each(|(j, (o, p))| self.phase_to_xyz_scalar(j * chunk, p, scale, o));
        Ok(())
    }

    /// `|dX/dc|` (mm per projector pixel) at pixel `i` and coordinate `c`: how far the
    /// reconstructed point moves per pixel of projector-coordinate error.
    pub fn sensitivity(&self, i: usize, c: f64) -> f64 {
        let h = 0.01;
        match (self.depth_exact(i, c - h), self.depth_exact(i, c + h)) {
            (Some(a), Some(b)) => {
                let dz = (b - a) / (2.0 * h);
                let (dx, dy) = (self.dx[i] as f64, self.dy[i] as f64);
                dz.abs() * (dx * dx + dy * dy + 1.0).sqrt()
            }
            _ => f64::NAN,
        }
    }
}

/// The usable depth range of the geometric constraint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthRangeReport {
    /// The Φmin plane depth (mm).
    pub z_min: f64,
    /// The smallest far limit over all pixels: every pixel unwraps correctly for depths in
    /// `[z_min, z_max_guaranteed)`.
    pub z_max_guaranteed: f64,
    /// The largest far limit over all pixels.
    pub z_max_largest: f64,
    /// The far limit at the image centre.
    pub z_max_centre: f64,
}

/// The reference phase map of the geometric constraint for one period: the absolute phase
/// (`2π c / T`) that the plane `z = z_min` produces at each camera pixel.
#[derive(Clone, Debug)]
pub struct ReferencePhase {
    pub period: f64,
    pub direction: Direction,
    pub phase: Vec<f32>,
    pub range: DepthRangeReport,
}

impl ReferencePhase {
    /// Build the reference for `period` at the plane `z_min` (mm), with per-pixel far limits.
    pub fn new(
        calib: &Calibration,
        maps: &TriangulationMaps,
        period: f64,
        z_min: f64,
    ) -> Result<Self, GeometryError> {
        if !(z_min.is_finite() && z_min > 0.0) {
            return Err(GeometryError::Parameter {
                what: "z_min (mm)",
                value: z_min,
                expected: "a positive depth in front of the camera",
            });
        }
        if !(period.is_finite() && period > 0.0) {
            return Err(GeometryError::Parameter {
                what: "period",
                value: period,
                expected: "positive projector pixels",
            });
        }
        let axis = maps.axis();
        let rays = camera_rays(&calib.camera)?;
        let per_pixel: Vec<(f64, f64, f64)> = rays
            .par_iter()
            .enumerate()
            .map(|(i, &ray)| {
                let c0 = projector_coordinate(calib, axis, ray, z_min).unwrap_or(f64::NAN);
                let c1 = projector_coordinate(calib, axis, ray, z_min + 1.0).unwrap_or(f64::NAN);
                let s = (c1 - c0).signum();
                let far = maps
                    .depth_exact(i, c0 + s * period)
                    .filter(|z| *z > z_min)
                    .unwrap_or(f64::INFINITY);
                (c0, s, far)
            })
            .collect();
        let (mut inc, mut dec) = (0usize, 0usize);
        for &(c0, s, _) in &per_pixel {
            if !c0.is_finite() {
                return Err(GeometryError::Degenerate(format!(
                    "the plane z_min = {z_min} mm is behind the projector for some camera pixels"
                )));
            }
            if s > 0.0 {
                inc += 1;
            } else {
                dec += 1;
            }
        }
        if inc > 0 && dec > 0 {
            return Err(GeometryError::Degenerate(format!(
                "projector coordinate grows with depth at {inc} pixels and shrinks at {dec}: the \
                 projector's centre is inside the camera's view, so the geometric constraint cannot be used"
            )));
        }
        let direction = if inc > 0 {
            Direction::Increasing
        } else {
            Direction::Decreasing
        };
        let phase = per_pixel
            .iter()
            .map(|&(c0, _, _)| (2.0 * PI * c0 / period) as f32)
            .collect();
        let fars: Vec<f64> = per_pixel.iter().map(|p| p.2).collect();
        let (w, h) = maps.size();
        let range = DepthRangeReport {
            z_min,
            z_max_guaranteed: fars.iter().copied().fold(f64::INFINITY, f64::min),
            z_max_largest: fars.iter().copied().fold(0.0, f64::max),
            z_max_centre: fars[(h / 2) * w + w / 2],
        };
        Ok(Self {
            period,
            direction,
            phase,
            range,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fringecast_core::{rotation_from_rodrigues, BrownDistortion, DepthRange, Extrinsics};
    use proptest::prelude::*;

    pub(crate) fn rig(proj_dist: bool) -> Calibration {
        Calibration {
            camera: PinholeCamera {
                width: 64,
                height: 48,
                fx: 150.0,
                fy: 151.0,
                cx: 31.7,
                cy: 24.2,
                distortion: BrownDistortion {
                    k1: -0.1,
                    k2: 0.05,
                    p1: 0.001,
                    p2: -0.001,
                    k3: 0.0,
                },
            },
            projector: PinholeCamera {
                width: 114,
                height: 91,
                fx: 210.0,
                fy: 210.0,
                cx: 57.0,
                cy: 45.0,
                distortion: if proj_dist {
                    BrownDistortion {
                        k1: -0.05,
                        k2: 0.02,
                        p1: 0.0005,
                        p2: 0.0,
                        k3: 0.0,
                    }
                } else {
                    BrownDistortion::default()
                },
            },
            extrinsics: Extrinsics {
                rotation: rotation_from_rodrigues([0.01, 0.31, -0.02]),
                translation: [-220.0, 3.0, 40.0],
            },
            depth_range: Some(DepthRange {
                z_min: 600.0,
                z_max: 900.0,
            }),
            projector_pixels: fringecast_core::PixelGeometry::Square,
        }
    }

    proptest! {
        /// Triangulating a projected point returns the point (random poses and intrinsics).
        #[test]
        fn triangulation_returns_the_projected_point(
            rx in -0.1f64..0.1, ry in 0.15f64..0.5, rz in -0.1f64..0.1,
            tx in -300.0f64..-80.0, ty in -30.0f64..30.0, tz in -50.0f64..80.0,
            fx in 500.0f64..3000.0, fy in 500.0f64..3000.0, cx in 200.0f64..900.0, cy in 200.0f64..700.0,
            px in -100.0f64..100.0, py in -80.0f64..80.0, pz in 400.0f64..1200.0,
            vertical in proptest::bool::ANY,
        ) {
            let mut c = rig(false);
            c.extrinsics = Extrinsics { rotation: rotation_from_rodrigues([rx, ry, rz]), translation: [tx, ty, tz] };
            c.projector = PinholeCamera { width: 1140, height: 912, fx, fy, cx, cy, distortion: BrownDistortion::default() };
            let axis = if vertical { FringeAxis::X } else { FringeAxis::Y };
            let p = [px, py, pz];
            let pp = c.extrinsics.apply(p);
            prop_assume!(pp[2] > 10.0);
            let (u, v) = c.projector.project(pp).unwrap();
            let k = RayCoefficients::new(&c, axis, [px / pz, py / pz]);
            let den = k.d0 + k.d1 * axis.pick(u, v);
            prop_assume!(den.abs() > 1e-3 * (k.d0.abs() + k.d1.abs() * 1000.0));
            let z = k.depth(axis.pick(u, v));
            prop_assert!((z - pz).abs() < 1e-6 * pz, "z {z} vs {pz}");
        }
    }

    #[test]
    fn maps_reconstruct_points_at_every_pixel_with_and_without_projector_distortion() {
        for dist in [false, true] {
            let c = rig(dist);
            let maps = TriangulationMaps::new(&c, FringeAxis::X).unwrap();
            assert_eq!(maps.is_refined(), dist);
            let rays = camera_rays(&c.camera).unwrap();
            let n = rays.len();
            let mut phase = vec![0f32; n];
            let mut want = vec![0f64; 3 * n];
            let period = 36.0f64;
            for (i, r) in rays.iter().enumerate() {
                let z = 650.0 + 100.0 * ((i * 7919) % 97) as f64 / 97.0;
                let coord = projector_coordinate(&c, FringeAxis::X, *r, z).unwrap();
                phase[i] = (2.0 * PI * coord / period) as f32;
                want[3 * i..3 * i + 3].copy_from_slice(&[r[0] * z, r[1] * z, z]);
            }
            let mut xyz = vec![0f32; 3 * n];
            maps.phase_to_xyz(&phase, (period / (2.0 * PI)) as f32, &mut xyz)
                .unwrap();
            let worst = xyz
                .iter()
                .zip(&want)
                .map(|(a, b)| (*a as f64 - b).abs())
                .fold(0.0, f64::max);
            // f32 phase of ~60 rad has ~4e-6 rad resolution → ~0.03 mm at this toy rig's scale
            assert!(worst < 0.05, "distortion {dist}: worst error {worst} mm");
        }
    }

    #[test]
    fn reference_phase_bounds_the_range() {
        let c = rig(false);
        let maps = TriangulationMaps::new(&c, FringeAxis::X).unwrap();
        let r = ReferencePhase::new(&c, &maps, 38.0, 600.0).unwrap();
        assert!(r.range.z_max_guaranteed > 600.0 && r.range.z_max_guaranteed.is_finite());
        // A point inside the range has absolute phase within one period of the reference.
        let rays = camera_rays(&c.camera).unwrap();
        let i = 24 * 64 + 32;
        let z = 600.0 + 0.5 * (r.range.z_max_centre - 600.0);
        let coord = projector_coordinate(&c, FringeAxis::X, rays[i], z).unwrap();
        let phi = 2.0 * PI * coord / 38.0;
        let d = match r.direction {
            Direction::Increasing => phi - r.phase[i] as f64,
            Direction::Decreasing => r.phase[i] as f64 - phi,
        };
        assert!(d > 0.0 && d < 2.0 * PI, "{d}");
        assert!(ReferencePhase::new(&c, &maps, 38.0, -5.0).is_err());
    }
}
