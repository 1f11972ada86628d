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
//! [`calibration_poses`] gives 15 poses at 600–850 mm with tilts up to 35° that keep the whole
//! board inside both the camera's and the projector's images of the default rig.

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
    /// 11 × 8 inner corners (12 × 9 squares) of 14 mm with a 10 mm border, reflectance 0.9 and
    /// 0.3, 1 mm edge width (about two camera pixels at 700 mm: with point-sampled rendering a
    /// sharper print would alias and bias the corners by a few hundredths of a pixel).
    fn default() -> Self {
        Self {
            inner_cols: 11,
            inner_rows: 8,
            square: 14.0,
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

/// Fifteen board poses for the default rig (board → camera frame): distances 600–850 mm,
/// tilts up to 35° about both image axes, some in-plane rotation and lateral offsets.
pub fn calibration_poses() -> Vec<Frame> {
    // (x, y, z) mm, rotation vector in degrees
    const POSES: [([f64; 3], [f64; 3]); 15] = [
        ([0.0, 0.0, 700.0], [0.0, 0.0, 0.0]),
        ([0.0, -5.0, 640.0], [25.0, 0.0, 0.0]),
        ([0.0, 5.0, 640.0], [-25.0, 0.0, 0.0]),
        ([-10.0, 0.0, 720.0], [0.0, 30.0, 0.0]),
        ([10.0, 0.0, 720.0], [0.0, -30.0, 0.0]),
        ([-55.0, -35.0, 800.0], [20.0, 20.0, 5.0]),
        ([55.0, -35.0, 800.0], [20.0, -20.0, -5.0]),
        ([-55.0, 35.0, 800.0], [-20.0, 20.0, -5.0]),
        ([55.0, 35.0, 800.0], [-20.0, -20.0, 5.0]),
        ([-40.0, 0.0, 850.0], [10.0, 30.0, 10.0]),
        ([40.0, 0.0, 850.0], [-10.0, -30.0, -10.0]),
        ([0.0, -10.0, 760.0], [32.0, 12.0, 0.0]),
        ([0.0, 10.0, 760.0], [-32.0, -12.0, 0.0]),
        ([-20.0, 0.0, 680.0], [0.0, 35.0, 15.0]),
        ([20.0, 0.0, 680.0], [0.0, -35.0, -15.0]),
    ];
    POSES
        .iter()
        .map(|(o, r)| {
            Frame::new(
                *o,
                [r[0].to_radians(), r[1].to_radians(), r[2].to_radians()],
            )
        })
        .collect()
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
        groups: vec![PatternGroup::PhaseShift(PhaseShiftGroup {
            axis: FringeAxis::X,
            period,
            steps: 3,
            shifts: vec![0.0, 2.0 * PI / 3.0, 4.0 * PI / 3.0],
            phase_offset: -2.0 * PI * centre / period,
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
#[allow(clippy::unwrap_used)]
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
        // the first square (top left) is dark, the border is light
        let c = b.corner(0, 0);
        assert!((b.albedo(c[0] - 0.5 * b.square, c[1] - 0.5 * b.square) - b.dark).abs() < 1e-3);
        let (hx, hy) = b.half_size();
        assert!((b.albedo(-hx + 1.0, -hy + 1.0) - b.light).abs() < 1e-3);
        // a light outer square meets the light border without a seam
        let c = b.corner(1, 0);
        let x = c[0] - 0.5 * b.square;
        let y_edge = c[1] - b.square;
        for dy in [-1.0, -0.3, 0.0, 0.3, 1.0] {
            assert!((b.albedo(x, y_edge + dy) - b.light).abs() < 1e-3, "{dy}");
        }
        // a dark outer square meets it with the blurred edge: the mean at the edge line
        let x = c[0] + 0.5 * b.square;
        assert!((b.albedo(x, y_edge) - mid).abs() < 1e-3);
    }

    #[test]
    fn every_pose_keeps_the_board_inside_camera_and_projector() {
        let rig = default_rig();
        let b = BoardSpec::default();
        let poses = calibration_poses();
        assert!(poses.len() >= 12);
        for (k, f) in poses.iter().enumerate() {
            let m = pose_margin(&rig, &b, f);
            assert!(m > 8.0, "pose {k}: margin {m:.1} px");
            let z = f.origin[2];
            assert!((600.0..=850.0).contains(&z));
        }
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
