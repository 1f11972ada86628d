//! Calibration-board captures in the virtual rig (for `fringecast simulate --scene calibration`).
//!
//! The board is a planar checkerboard printed with a slightly blurred edge profile (as a real
//! print seen by a lens slightly out of focus): in board coordinates `(x, y)` (mm, origin at
//! the board centre, `x` along the columns of inner corners, `y` along the rows) the darkness
//! is `½ (1 + g(u) g(v))` with `g(u) = tanh(s / (π w) · sin(π u))`, `u = (x − x_0) / s`, for
//! square size `s` and edge width `w`. `g` is odd about every edge line, so each inner corner
//! is exactly a saddle point of the reflectance at the intersection of two edge lines (no
//! detection bias, unlike the centre of an imaged circle on a tilted board), and the smooth
//! profile avoids the aliasing a point-sampled hard edge would have. The light and dark
//! reflectances keep the fringe modulation high on every square, so phase is valid at every
//! corner.
//!
//! Each pose is captured as one uniformly lit ("white") image and the fringe images of a
//! pattern set whose absolute phase needs no calibration: [`calibration_patterns`] gives
//! vertical and horizontal multi-frequency sets (a single-period group plus finer groups, four
//! steps each), unwrapped hierarchically by `fringecast_phase::hierarchical`.
//!
//! [`calibration_poses`] gives 30 poses at 640–900 mm with tilts up to 40° that keep the whole
//! board inside both the camera's and the projector's images, pushed towards every part of
//! the camera image.

use std::f64::consts::PI;
use std::sync::Arc;

use fringecast_core::{
    mat3_mul_vec, Calibration, FringeAxis, PatternGroup, PatternSet, PhaseShiftGroup,
    Plane as Image, Vec3,
};

use crate::error::SimError;
use crate::render::{RenderOptions, Renderer};
use crate::scene::{Frame, Plane, Scene};

/// A printed checkerboard.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoardSpec {
    /// Inner corners along a row (OpenCV's pattern width).
    pub inner_cols: usize,
    /// Inner corners along a column (OpenCV's pattern height).
    pub inner_rows: usize,
    /// Square side (mm).
    pub square: f64,
    /// White border around the squares (mm).
    pub margin: f64,
    /// Reflectance of the light squares and border.
    pub light: f32,
    /// Reflectance of the dark squares.
    pub dark: f32,
    /// Edge width `w` of the blurred print profile (mm).
    pub edge_width: f64,
}

impl Default for BoardSpec {
    /// 21 × 15 inner corners (22 × 16 squares) of 10 mm with a 10 mm border (240 × 180 mm,
    /// 80 % of the camera's field width at 700 mm: the corners reach far from the image
    /// centre), reflectance 0.9 and 0.3, 1 mm edge width (about two camera pixels at 700 mm:
    /// with point-sampled rendering a sharper print would alias and bias the corners by a few
    /// hundredths of a pixel).
    fn default() -> Self {
        Self {
            inner_cols: 21,
            inner_rows: 15,
            square: 10.0,
            margin: 10.0,
            light: 0.9,
            dark: 0.3,
            edge_width: 1.0,
        }
    }
}

impl BoardSpec {
    /// Board-frame coordinates (mm, `z = 0`) of inner corner `(i, j)`: column `i`, row `j`,
    /// the order in which OpenCV lists the corners of an unrotated board.
    pub fn corner(&self, i: usize, j: usize) -> Vec3 {
        [
            (i as f64 - (self.inner_cols as f64 - 1.0) / 2.0) * self.square,
            (j as f64 - (self.inner_rows as f64 - 1.0) / 2.0) * self.square,
            0.0,
        ]
    }

    /// All inner corners, row by row.
    pub fn corners(&self) -> Vec<Vec3> {
        (0..self.inner_rows)
            .flat_map(|j| (0..self.inner_cols).map(move |i| (i, j)))
            .map(|(i, j)| self.corner(i, j))
            .collect()
    }

    /// Half extent of the whole board (squares plus border), mm.
    pub fn half_size(&self) -> (f64, f64) {
        (
            (self.inner_cols as f64 + 1.0) * self.square / 2.0 + self.margin,
            (self.inner_rows as f64 + 1.0) * self.square / 2.0 + self.margin,
        )
    }

    /// Reflectance at board coordinates `(x, y)` (mm).
    pub fn albedo(&self, x: f64, y: f64) -> f32 {
        let s = self.square;
        let x0 = -(self.inner_cols as f64 + 1.0) * s / 2.0;
        let y0 = -(self.inner_rows as f64 + 1.0) * s / 2.0;
        let (u, v) = ((x - x0) / s, (y - y0) / s);
        let k = s / (PI * self.edge_width);
        let g = |t: f64| (k * (PI * t).sin()).tanh();
        // The ideal print is dark where ½ (χ + s(u) s(v)) = 1, with χ the indicator of the
        // checker region and s the ±1 square waves (χ-windowed); both terms are separable, so
        // the blurred print is ½ (W(x) W(y) + G(x) G(y)) with W the blurred window and G the
        // blurred windowed square wave.
        let w = self.edge_width;
        let win = |p: f64, lo: f64, hi: f64| {
            0.25 * (1.0 + ((p - lo) / w).tanh()) * (1.0 + ((hi - p) / w).tanh())
        };
        let (nu, nv) = ((self.inner_cols + 1) as f64, (self.inner_rows + 1) as f64);
        let wave = |t: f64, n: f64, window: f64| {
            if t < 0.5 {
                window
            } else if t > n - 0.5 {
                // sign of the last square, (−1)^(n−1)
                if (n as i64 - 1) % 2 == 0 {
                    window
                } else {
                    -window
                }
            } else {
                g(t)
            }
        };
        let (wx, wy) = (win(x, x0, -x0), win(y, y0, -y0));
        let dark = 0.5 * (wx * wy + wave(u, nu, wx) * wave(v, nv, wy));
        (self.light as f64 - (self.light - self.dark) as f64 * dark) as f32
    }

    /// The board as a bounded plane posed by `frame` (board → camera frame).
    pub fn surface(&self, frame: Frame) -> Plane {
        let spec = *self;
        Plane {
            frame,
            half_size: Some(self.half_size()),
            albedo: Arc::new(move |x, y| {
                let a = spec.albedo(x, y);
                [a, a, a]
            }),
        }
    }
}

/// The camera-frame point of board point `p` under `frame`.
pub fn board_to_camera(frame: &Frame, p: Vec3) -> Vec3 {
    let r = mat3_mul_vec(&frame.rotation, &p);
    [
        r[0] + frame.origin[0],
        r[1] + frame.origin[1],
        r[2] + frame.origin[2],
    ]
}

/// Number of board poses of [`calibration_poses`].
pub const CALIBRATION_POSES: usize = 30;

/// Largest tilt of the board against the camera's image plane in [`calibration_poses`]
/// (degrees).
pub const CALIBRATION_TILT_DEG: f64 = 40.0;

/// Depths of the board centres in [`calibration_poses`] before any push back (mm): the
/// measurement volume of the scenes (about 650–850 mm) and a little more.
pub const CALIBRATION_DEPTHS: (f64, f64) = (640.0, 860.0);

/// Smallest distance (pixels) kept between the board's outline and the border of the camera
/// and projector images in [`calibration_poses`].
pub const CALIBRATION_MARGIN_PX: f64 = 20.0;

/// Smallest width (camera pixels) of a foreshortened square in [`calibration_poses`]: the
/// checkerboard detector needs squares of about this size on a strongly tilted board.
pub const CALIBRATION_MIN_SQUARE_PX: f64 = 16.0;

/// [`CALIBRATION_POSES`] board poses (board → camera frame) for the rig `calib` and the board
/// `spec`, chosen for a well-conditioned calibration:
///
/// * depths spread over [`CALIBRATION_DEPTHS`] (golden-ratio sequence);
/// * tilts of [`CALIBRATION_TILT_DEG`] (every third pose 60 % of it; the first pose facing the
///   camera) about axes turning by the golden angle from pose to pose, so that every direction
///   of foreshortening appears; less where the squares would be foreshortened below
///   [`CALIBRATION_MIN_SQUARE_PX`];
/// * in-plane rotations of 0, ±9° and ±15°;
/// * each board pushed sideways (in a direction turning by another golden angle) as far as it
///   stays [`CALIBRATION_MARGIN_PX`] inside both images (every fourth pose half as far), so
///   the corners reach into every part of the camera image: the principal point and the
///   tangential distortion terms are told apart only by features far from the centre.
///
/// A board that does not fit at its depth is moved back in 10 mm steps until it does.
/// Deterministic.
pub fn calibration_poses(calib: &Calibration, spec: &BoardSpec) -> Vec<Frame> {
    let golden_angle = 137.507_764_f64.to_radians();
    let (z_near, z_far) = CALIBRATION_DEPTHS;
    let tilt = CALIBRATION_TILT_DEG;
    let mut out = Vec::with_capacity(CALIBRATION_POSES);
    for k in 0..CALIBRATION_POSES {
        let kf = k as f64;
        let mut z = z_near + (z_far - z_near) * ((kf * 0.618_034) % 1.0);
        let phi = kf * golden_angle;
        let mag = match k {
            0 => 0.0,
            _ if k % 3 == 2 => 0.6 * tilt,
            _ => tilt,
        };
        let psi = [0.0, 9.0, -9.0, 15.0, -15.0][k % 5];
        // at depth z the tilt is also kept small enough for the squares to stay at least
        // CALIBRATION_MIN_SQUARE_PX wide in the image once foreshortened
        let rotation = |z: f64| {
            let cos_min = CALIBRATION_MIN_SQUARE_PX * z / (spec.square * calib.camera.fx);
            let m = mag.min(cos_min.clamp(0.0, 1.0).acos().to_degrees());
            [
                (m * phi.cos()).to_radians(),
                (m * phi.sin()).to_radians(),
                f64::to_radians(psi),
            ]
        };
        let dir_angle = kf * 2.399_963 + 1.0;
        let dir = [dir_angle.cos(), dir_angle.sin()];
        let at = |z: f64, s: f64| Frame::new([dir[0] * s * z, dir[1] * s * z, z], rotation(z));
        while pose_margin(calib, spec, &at(z, 0.0)) < CALIBRATION_MARGIN_PX && z < 2000.0 {
            z += 10.0;
        }
        // the sideways offset (as a fraction of the depth) that just keeps the margin
        let (mut lo, mut hi) = (0.0, 0.5);
        for _ in 0..30 {
            let m = 0.5 * (lo + hi);
            if pose_margin(calib, spec, &at(z, m)) >= CALIBRATION_MARGIN_PX {
                lo = m;
            } else {
                hi = m;
            }
        }
        out.push(at(z, if k % 4 == 3 { 0.5 * lo } else { lo }));
    }
    out
}

/// Vertical then horizontal multi-frequency fringes whose absolute phase needs no calibration:
/// along each axis a single-period group (period the extent rounded up to a multiple of 120,
/// plus at least 40 px), then periods 120 and 24, each four-step.
pub fn calibration_patterns(projector_width: usize, projector_height: usize) -> PatternSet {
    let coarse = |extent: usize| ((extent as f64 + 40.0) / 120.0).ceil() * 120.0;
    let mut groups = Vec::new();
    for (axis, extent) in [
        (FringeAxis::X, projector_width),
        (FringeAxis::Y, projector_height),
    ] {
        for period in [coarse(extent), 120.0, 24.0] {
            groups.push(PatternGroup::PhaseShift(PhaseShiftGroup::new(
                axis, period, 4,
            )));
        }
    }
    PatternSet {
        projector_width,
        projector_height,
        projector_pixels: Default::default(),
        groups,
    }
}

/// A pattern set whose first image is uniform full white (to within 4·10⁻⁶ over the
/// projector): one group of period 10⁶ px, centred on the projector, with shift 0 first.
/// The sequence form of the white image lets the fringe renderer draw it.
pub fn white_pattern(projector_width: usize, projector_height: usize) -> PatternSet {
    let period = 1e6;
    let centre = (projector_width as f64 - 1.0) / 2.0;
    PatternSet {
        projector_width,
        projector_height,
        projector_pixels: Default::default(),
        groups: vec![PatternGroup::PhaseShift(PhaseShiftGroup {
            axis: FringeAxis::X,
            period,
            steps: 3,
            shifts: vec![0.0, 2.0 * PI / 3.0, 4.0 * PI / 3.0],
            phase_offset: -2.0 * PI * centre / period,
            unwrap: None,
        })],
    }
}

/// The captures of one board pose, with the true corner positions.
#[derive(Clone, Debug)]
pub struct BoardCapture {
    /// The uniformly lit image.
    pub white: Image<u8>,
    /// The fringe images in pattern-set order.
    pub fringes: Vec<Image<u8>>,
    /// True camera pixel of each inner corner (row by row, see [`BoardSpec::corners`]).
    pub camera_corners: Vec<[f64; 2]>,
    /// True projector pixel of each inner corner.
    pub projector_corners: Vec<[f64; 2]>,
}

/// Renders board poses: a white image and the fringe images per pose.
#[derive(Debug)]
pub struct BoardRenderer {
    calib: Calibration,
    spec: BoardSpec,
    white: Renderer,
    fringes: Renderer,
}

impl BoardRenderer {
    /// Prepare rendering of `spec` with the rig `calib` and the fringe set `patterns`.
    pub fn new(
        calib: &Calibration,
        spec: BoardSpec,
        patterns: &PatternSet,
        opts: RenderOptions,
    ) -> Result<Self, SimError> {
        let white_opts = RenderOptions {
            seed: opts.seed ^ 0x5748_4954_4500_0000,
            ..opts.clone()
        };
        let white = Renderer::new(
            calib,
            &white_pattern(calib.projector.width, calib.projector.height),
            white_opts,
        )?;
        let fringes = Renderer::new(calib, patterns, opts)?;
        Ok(Self {
            calib: calib.clone(),
            spec,
            white,
            fringes,
        })
    }

    /// Render pose `index` with the board posed by `frame`.
    pub fn render(&self, frame: Frame, index: u64) -> BoardCapture {
        let scene = Scene {
            surfaces: vec![Box::new(self.spec.surface(frame))],
        };
        let mut w = self.white.render(&scene, index);
        let fringes = self.fringes.render(&scene, index).images;
        let (mut cam, mut proj) = (Vec::new(), Vec::new());
        for p in self.spec.corners() {
            let x = board_to_camera(&frame, p);
            let c = self.calib.camera.project(x).unwrap_or((f64::NAN, f64::NAN));
            let q = self
                .calib
                .projector
                .project(self.calib.extrinsics.apply(x))
                .unwrap_or((f64::NAN, f64::NAN));
            cam.push([c.0, c.1]);
            proj.push([q.0, q.1]);
        }
        BoardCapture {
            white: w.images.swap_remove(0),
            fringes,
            camera_corners: cam,
            projector_corners: proj,
        }
    }
}

/// The smallest distance (pixels) from any point of the board's outline (sampled along its
/// edges) to the border of the camera image and of the projector image; negative when part of
/// the board is outside either.
pub fn pose_margin(calib: &Calibration, spec: &BoardSpec, frame: &Frame) -> f64 {
    let (hx, hy) = spec.half_size();
    let mut m = f64::INFINITY;
    let n = 20;
    for k in 0..=n {
        let t = -1.0 + 2.0 * k as f64 / n as f64;
        for p in [
            [t * hx, -hy, 0.0],
            [t * hx, hy, 0.0],
            [-hx, t * hy, 0.0],
            [hx, t * hy, 0.0],
        ] {
            let x = board_to_camera(frame, p);
            for (cam, q) in [
                (&calib.camera, x),
                (&calib.projector, calib.extrinsics.apply(x)),
            ] {
                let d = match cam.project(q) {
                    Some((u, v)) => (u + 0.5)
                        .min(v + 0.5)
                        .min(cam.width as f64 - 0.5 - u)
                        .min(cam.height as f64 - 0.5 - v),
                    None => -1e9,
                };
                m = m.min(d);
            }
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::default_rig;

    #[test]
    fn corners_are_exact_saddles_of_the_print() {
        let b = BoardSpec::default();
        let mid = 0.5 * (b.light + b.dark);
        for (i, j) in [(0, 0), (5, 3), (10, 7)] {
            let c = b.corner(i, j);
            // at the corner the reflectance is the mean; along the diagonals it is light / dark
            assert!((b.albedo(c[0], c[1]) - mid).abs() < 1e-6);
            let d = 0.3 * b.square;
            let a = b.albedo(c[0] + d, c[1] + d);
            let e = b.albedo(c[0] + d, c[1] - d);
            assert!((a - e).abs() > 0.5, "{a} {e}");
            assert!((a - b.albedo(c[0] - d, c[1] - d)).abs() < 1e-6);
        }
        // the first square (top left) is dark, the border is light (to the blur of the print:
        // at the centre of a 10 mm square the 1 mm edge profile is within 0.4 % of its plateau)
        let c = b.corner(0, 0);
        assert!((b.albedo(c[0] - 0.5 * b.square, c[1] - 0.5 * b.square) - b.dark).abs() < 5e-3);
        let (hx, hy) = b.half_size();
        assert!((b.albedo(-hx + 1.0, -hy + 1.0) - b.light).abs() < 5e-3);
        // a light outer square meets the light border without a seam
        let c = b.corner(1, 0);
        let x = c[0] - 0.5 * b.square;
        let y_edge = c[1] - b.square;
        for dy in [-1.0, -0.3, 0.0, 0.3, 1.0] {
            assert!((b.albedo(x, y_edge + dy) - b.light).abs() < 5e-3, "{dy}");
        }
        // a dark outer square meets it with the blurred edge: the mean at the edge line
        let x = c[0] + 0.5 * b.square;
        assert!((b.albedo(x, y_edge) - mid).abs() < 1e-3);
    }

    #[test]
    fn every_pose_keeps_the_board_inside_camera_and_projector() {
        let rig = default_rig();
        let b = BoardSpec::default();
        let poses = calibration_poses(&rig, &b);
        assert_eq!(poses.len(), CALIBRATION_POSES);
        let (mut zlo, mut zhi, mut tilt_max) = (f64::INFINITY, 0.0f64, 0.0f64);
        for (k, f) in poses.iter().enumerate() {
            let m = pose_margin(&rig, &b, f);
            assert!(
                m >= CALIBRATION_MARGIN_PX - 1e-6,
                "pose {k}: margin {m:.1} px"
            );
            let z = f.origin[2];
            assert!((640.0..=900.0).contains(&z), "pose {k}: z = {z}");
            zlo = zlo.min(z);
            zhi = zhi.max(z);
            // angle between the board normal and the optical axis
            tilt_max = tilt_max.max(f.rotation[2][2].acos().to_degrees());
        }
        assert!(zlo < 660.0 && zhi > 840.0, "{zlo} {zhi}");
        assert!(tilt_max > 39.0 && tilt_max <= 40.0 + 1e-9, "{tilt_max}");
        // the corners reach every part of the camera image: each of the 3 × 3 cells of the
        // image holds corners of some pose
        let mut cells = [false; 9];
        for f in &poses {
            for p in b.corners() {
                let (u, v) = rig.camera.project(board_to_camera(f, p)).unwrap();
                let (i, j) = ((3.0 * u / 640.0) as usize, (3.0 * v / 480.0) as usize);
                cells[3 * j.min(2) + i.min(2)] = true;
            }
        }
        assert!(cells.iter().all(|&c| c), "{cells:?}");
    }

    #[test]
    fn white_pattern_is_white_and_sets_are_valid() {
        let w = white_pattern(1140, 912);
        w.validate().unwrap();
        let Some(g) = w.groups[0].as_phase_shift() else {
            panic!("white_pattern is a phase-shift group")
        };
        for c in [-0.5, 0.0, 569.5, 1139.5] {
            assert!((g.value(0, c) - 1.0).abs() < 4e-6);
        }
        let p = calibration_patterns(1140, 912);
        p.validate().unwrap();
        assert_eq!(p.image_count(), 24);
        let periods: Vec<f64> = p
            .phase_groups(FringeAxis::Y)
            .iter()
            .map(|(_, g)| g.period)
            .collect();
        assert_eq!(periods, vec![960.0, 120.0, 24.0]);
        let periods: Vec<f64> = p
            .phase_groups(FringeAxis::X)
            .iter()
            .map(|(_, g)| g.period)
            .collect();
        assert_eq!(periods, vec![1200.0, 120.0, 24.0]);
    }
}
