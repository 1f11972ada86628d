//! Ray casting fringe images and ground truth.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use fringecast_core::{
    Calibration, CfaPattern, FringeAxis, PatternGroup, PatternSet, PhaseShiftGroup, Plane,
};

use crate::error::SimError;
use crate::scene::Scene;

/// Options of the image formation model
/// `DN = ρ · (ambient + gain · cos θ_i · P(c)) + noise`, rounded and clamped to 8 bits.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Standard deviation of the Gaussian sensor noise (DN).
    pub noise: f64,
    /// Ambient light (DN on a white surface).
    pub ambient: f64,
    /// Projector full white on a white surface facing it (DN). 250 gives a fringe amplitude
    /// (modulation `I''`) of about 100 DN on the scenes' 0.8 reflectance.
    pub gain: f64,
    /// Projector gamma: the emitted intensity is `P^gamma` (1 = linear).
    pub gamma: f64,
    /// Defocus blur of the projector as a Gaussian σ in projector pixels (0 = sharp).
    pub blur: f64,
    /// Bayer colour camera layout (`None`: monochrome, luminance `0.299 R + 0.587 G + 0.114 B`).
    pub bayer: Option<CfaPattern>,
    /// Seed of the noise.
    pub seed: u64,
    /// Phase-shift fringes shown as square waves (white where the sinusoid is at least ½):
    /// with `blur`, the defocused binary patterns of high-speed systems.
    pub square_fringes: bool,
    /// The projector levels `(dark, bright)` (0 to 1, before gamma) of the Gray-code images; the
    /// white and black references stay at 1 and 0. `(0, 1)` is the ideal code; a dim bright
    /// level gives the unequal bright/dark bit margins of real captures.
    pub code_levels: (f64, f64),
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            noise: 1.0,
            ambient: 10.0,
            gain: 250.0,
            gamma: 1.0,
            blur: 0.0,
            bayer: None,
            seed: 1,
            square_fringes: false,
            code_levels: (0.0, 1.0),
        }
    }
}

impl RenderOptions {
    fn validate(&self) -> Result<(), SimError> {
        let check = |ok: bool, what, value, expected| {
            if ok {
                Ok(())
            } else {
                Err(SimError::Option {
                    what,
                    value,
                    expected,
                })
            }
        };
        check(
            self.noise.is_finite() && (0.0..=100.0).contains(&self.noise),
            "noise (DN)",
            self.noise,
            "0 to 100",
        )?;
        check(
            self.ambient.is_finite() && (0.0..=255.0).contains(&self.ambient),
            "ambient (DN)",
            self.ambient,
            "0 to 255",
        )?;
        check(
            self.gain.is_finite() && self.gain > 0.0 && self.gain <= 1000.0,
            "gain (DN)",
            self.gain,
            "0 to 1000",
        )?;
        check(
            self.gamma.is_finite() && (0.2..=5.0).contains(&self.gamma),
            "projector gamma",
            self.gamma,
            "0.2 to 5",
        )?;
        check(
            self.blur.is_finite() && (0.0..=50.0).contains(&self.blur),
            "defocus blur (px)",
            self.blur,
            "0 to 50 projector pixels",
        )?;
        let (lo, hi) = self.code_levels;
        check(
            lo.is_finite() && hi.is_finite() && (0.0..=1.0).contains(&lo) && hi <= 1.0 && hi > lo,
            "Gray-code bright level",
            hi,
            "dark and bright levels with 0 ≤ dark < bright ≤ 1",
        )?;
        Ok(())
    }
}

/// One rendered 3D frame: the captures and the ground truth.
#[derive(Clone, Debug)]
pub struct RenderedFrame {
    /// The captures in pattern-set order (8-bit; raw Bayer mosaic for colour cameras).
    pub images: Vec<Plane<u8>>,
    /// Interleaved XYZ of the surface seen by each pixel (mm, camera frame), NaN where none.
    pub truth_xyz: Vec<f32>,
    /// Noise-free mean intensity of the captures per RGB channel (interleaved RGB8).
    pub truth_texture: Vec<u8>,
    /// 255 where the projector lights the surface, 128 for surface it cannot reach (shadow or
    /// outside its image), 0 where there is no surface.
    pub lit: Vec<u8>,
}

/// How to evaluate one projector image along its axis.
#[derive(Clone, Debug)]
enum PatternEval {
    /// Exact sinusoid (linear projector, no blur).
    Exact(PhaseShiftGroup, usize),
    /// Tabulated profile with gamma and blur applied: value at `c` is interpolated from
    /// `values[(c − start) / step]`.
    Table {
        axis: FringeAxis,
        start: f64,
        step: f64,
        values: Vec<f32>,
    },
}

impl PatternEval {
    fn axis(&self) -> FringeAxis {
        match self {
            PatternEval::Exact(g, _) => g.axis,
            PatternEval::Table { axis, .. } => *axis,
        }
    }

    #[inline]
    fn value(&self, c: f64) -> f64 {
        match self {
            PatternEval::Exact(g, k) => g.value(*k, c),
            PatternEval::Table {
                start,
                step,
                values,
                ..
            } => {
                let x = (c - start) / step;
                let i = x.floor();
                if i < 0.0 || i as usize + 1 >= values.len() {
                    return 0.0;
                }
                let f = x - i;
                let i = i as usize;
                values[i] as f64 * (1.0 - f) + values[i + 1] as f64 * f
            }
        }
    }
}

const TABLE_SAMPLES_PER_PX: f64 = 8.0;

fn build_eval(
    group: &PhaseShiftGroup,
    k: usize,
    extent: usize,
    opts: &RenderOptions,
) -> PatternEval {
    if opts.gamma == 1.0 && opts.blur == 0.0 && !opts.square_fringes {
        return PatternEval::Exact(group.clone(), k);
    }
    if opts.square_fringes {
        return build_table(group.axis, extent, opts, |c| {
            if group.value(k, c) >= 0.5 {
                1.0
            } else {
                0.0
            }
        });
    }
    build_table(group.axis, extent, opts, |c| group.value(k, c))
}

/// A binary pattern (Gray code bit, white, black): always tabulated, so its edges are
/// resolved to 1/8 projector pixel and blurred like the fringes.
fn build_binary_eval(
    group: &fringecast_core::PatternGroup,
    k: usize,
    patterns: &PatternSet,
    opts: &RenderOptions,
) -> PatternEval {
    let axis = match group {
        fringecast_core::PatternGroup::GrayCode(g) => g.axis,
        _ => FringeAxis::X,
    };
    let extent = axis.extent(patterns.projector_width, patterns.projector_height);
    let (lo, hi) = match group {
        fringecast_core::PatternGroup::GrayCode(_) => opts.code_levels,
        _ => (0.0, 1.0),
    };
    build_table(axis, extent, opts, |c| {
        lo + (hi - lo) * group.value(k, c, c)
    })
}

fn build_table(
    axis: FringeAxis,
    extent: usize,
    opts: &RenderOptions,
    profile: impl Fn(f64) -> f64,
) -> PatternEval {
    let pad = (4.0 * opts.blur).ceil() + 2.0;
    let step = 1.0 / TABLE_SAMPLES_PER_PX;
    let start = -0.5 - pad;
    let n = ((extent as f64 + 2.0 * pad) * TABLE_SAMPLES_PER_PX).ceil() as usize + 1;
    let raw: Vec<f64> = (0..n)
        .map(|j| {
            let c = start + j as f64 * step;
            if c >= -0.5 && c < extent as f64 - 0.5 {
                profile(c).powf(opts.gamma)
            } else {
                0.0
            }
        })
        .collect();
    let values = if opts.blur > 0.0 {
        let s = opts.blur * TABLE_SAMPLES_PER_PX;
        let r = (4.0 * s).ceil() as isize;
        let kernel: Vec<f64> = (-r..=r)
            .map(|i| (-(i * i) as f64 / (2.0 * s * s)).exp())
            .collect();
        let norm: f64 = kernel.iter().sum();
        (0..n as isize)
            .map(|j| {
                let mut acc = 0.0;
                for (o, w) in (-r..=r).zip(&kernel) {
                    let idx = j + o;
                    if idx >= 0 && (idx as usize) < n {
                        acc += w * raw[idx as usize];
                    }
                }
                (acc / norm) as f32
            })
            .collect()
    } else {
        raw.iter().map(|&v| v as f32).collect()
    };
    PatternEval::Table {
        axis,
        start,
        step,
        values,
    }
}

fn stream_seed(seed: u64, frame: u64, image: u64, row: u64) -> u64 {
    // splitmix64 over the combined key: independent streams per (frame, image, row)
    let mut z = seed
        ^ frame.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ image.wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ row.wrapping_mul(0x1656_67B1_9E37_79F9);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A virtual rig ready to render: camera rays and pattern profiles computed once.
#[derive(Debug)]
pub struct Renderer {
    calib: Calibration,
    /// The projector is a diamond-pixel array: patterns are evaluated at native coordinates.
    diamond: bool,
    rays: Vec<[f64; 3]>,
    patterns: Vec<PatternEval>,
    opts: RenderOptions,
}

const LUMA: [f64; 3] = [0.299, 0.587, 0.114];

impl Renderer {
    /// Prepare rendering of `patterns` with the rig `calib`.
    pub fn new(
        calib: &Calibration,
        patterns: &PatternSet,
        opts: RenderOptions,
    ) -> Result<Self, SimError> {
        calib.validate()?;
        patterns.validate()?;
        opts.validate()?;
        if patterns.square_size() != (calib.projector.width, calib.projector.height) {
            return Err(SimError::Option {
                what: "pattern set projector width",
                value: patterns.projector_width as f64,
                expected: "the rig's projector size (for a diamond-pixel set: the square frame, \
                           native width × half the native rows)",
            });
        }
        if !calib.projector_pixels.is_square() && patterns.projector_pixels.is_square() {
            return Err(SimError::Option {
                what: "pattern set projector_pixels (square)",
                value: 0.0,
                expected: "\"diamond\", as the rig's projector",
            });
        }
        let cam = &calib.camera;
        let mut rays = Vec::with_capacity(cam.width * cam.height);
        for v in 0..cam.height {
            for u in 0..cam.width {
                let (x, y) = cam
                    .pixel_to_normalized(u as f64, v as f64)
                    .ok_or(SimError::Undistort(u, v))?;
                let n = (x * x + y * y + 1.0).sqrt();
                rays.push([x / n, y / n, 1.0 / n]);
            }
        }
        let mut evals = Vec::new();
        for g in &patterns.groups {
            match g {
                PatternGroup::PhaseShift(p) => {
                    let extent = p
                        .axis
                        .extent(patterns.projector_width, patterns.projector_height);
                    for k in 0..p.steps {
                        evals.push(build_eval(p, k, extent, &opts));
                    }
                }
                other => {
                    for k in 0..other.image_count() {
                        evals.push(build_binary_eval(other, k, patterns, &opts));
                    }
                }
            }
        }
        Ok(Self {
            calib: calib.clone(),
            diamond: patterns.projector_pixels == fringecast_core::PixelGeometry::Diamond,
            rays,
            patterns: evals,
            opts,
        })
    }

    /// Render frame `index` of `scene` (the index only selects the noise stream).
    pub fn render(&self, scene: &Scene, index: u64) -> RenderedFrame {
        let (w, h) = (self.calib.camera.width, self.calib.camera.height);
        let nimg = self.patterns.len();
        let cp = self.calib.extrinsics.projector_centre();
        let o = &self.opts;
        let rows: Vec<(Vec<Vec<u8>>, Vec<f32>, Vec<u8>, Vec<u8>)> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut rngs: Vec<ChaCha8Rng> = (0..nimg)
                    .map(|k| {
                        ChaCha8Rng::seed_from_u64(stream_seed(o.seed, index, k as u64, y as u64))
                    })
                    .collect();
                let mut imgs = vec![vec![0u8; w]; nimg];
                let mut xyz = vec![f32::NAN; 3 * w];
                let mut tex = vec![0u8; 3 * w];
                let mut lit = vec![0u8; w];
                let mut radiance = vec![0f64; nimg];
                for x in 0..w {
                    let d = self.rays[y * w + x];
                    radiance.fill(0.0);
                    let mut mean_rgb = [0f64; 3];
                    if let Some(hit) = scene.intersect([0.0; 3], d, 1e5) {
                        let p = [d[0] * hit.t, d[1] * hit.t, d[2] * hit.t];
                        xyz[3 * x..3 * x + 3].copy_from_slice(&[
                            p[0] as f32,
                            p[1] as f32,
                            p[2] as f32,
                        ]);
                        let to_p = [cp[0] - p[0], cp[1] - p[1], cp[2] - p[2]];
                        let dist =
                            (to_p[0] * to_p[0] + to_p[1] * to_p[1] + to_p[2] * to_p[2]).sqrt();
                        let l = [to_p[0] / dist, to_p[1] / dist, to_p[2] / dist];
                        let n = hit.normal;
                        let cos_i = n[0] * l[0] + n[1] * l[1] + n[2] * l[2];
                        let proj = self.calib.projector.project(self.calib.extrinsics.apply(p));
                        let mut lit_here = false;
                        if let Some((up, vp)) = proj {
                            if cos_i > 0.0 && self.calib.projector.contains(up, vp) {
                                let start = [
                                    p[0] + 0.01 * n[0] + 0.01 * l[0],
                                    p[1] + 0.01 * n[1] + 0.01 * l[1],
                                    p[2] + 0.01 * n[2] + 0.01 * l[2],
                                ];
                                if !scene.occluded(start, l, dist - 1.0) {
                                    lit_here = true;
                                    for (r, e) in radiance.iter_mut().zip(&self.patterns) {
                                        let v = if self.diamond {
                                            diamond_value(e, up, vp)
                                        } else {
                                            e.value(e.axis().pick(up, vp))
                                        };
                                        *r = o.gain * cos_i * v;
                                    }
                                }
                            }
                        }
                        lit[x] = if lit_here { 255 } else { 128 };
                        let albedo = hit.albedo.map(f64::from);
                        let mean_light = o.ambient + radiance.iter().sum::<f64>() / nimg as f64;
                        for c in 0..3 {
                            mean_rgb[c] = albedo[c] * mean_light;
                        }
                        let rho = match o.bayer {
                            Some(cfa) => albedo[cfa.channel_at(x, y)],
                            None => albedo[0] * LUMA[0] + albedo[1] * LUMA[1] + albedo[2] * LUMA[2],
                        };
                        for r in radiance.iter_mut() {
                            *r = rho * (o.ambient + *r);
                        }
                        let t = match o.bayer {
                            Some(_) => mean_rgb,
                            None => {
                                let g = rho * mean_light;
                                [g, g, g]
                            }
                        };
                        for c in 0..3 {
                            tex[3 * x + c] = t[c].round().clamp(0.0, 255.0) as u8;
                        }
                    }
                    for k in 0..nimg {
                        let noise: f64 = if o.noise > 0.0 {
                            let z: f64 = StandardNormal.sample(&mut rngs[k]);
                            z * o.noise
                        } else {
                            0.0
                        };
                        imgs[k][x] = (radiance[k] + noise).round().clamp(0.0, 255.0) as u8;
                    }
                }
                (imgs, xyz, tex, lit)
            })
            .collect();
        let mut images: Vec<Vec<u8>> = vec![Vec::with_capacity(w * h); nimg];
        let mut truth_xyz = Vec::with_capacity(3 * w * h);
        let mut truth_texture = Vec::with_capacity(3 * w * h);
        let mut lit = Vec::with_capacity(w * h);
        for (imgs, xyz, tex, l) in rows {
            for (dst, src) in images.iter_mut().zip(imgs) {
                dst.extend_from_slice(&src);
            }
            truth_xyz.extend_from_slice(&xyz);
            truth_texture.extend_from_slice(&tex);
            lit.extend_from_slice(&l);
        }
        RenderedFrame {
            images: images
                .into_iter()
                .map(|v| Plane::from_vec(w, h, v).expect("size checked by construction"))
                .collect(),
            truth_xyz,
            truth_texture,
            lit,
        }
    }
}

/// The pattern value a camera pixel sees at square-frame projector point `(x_s, y_s)` of a
/// diamond-pixel projector (native column `u`, row `v`; see [`fringecast_core::PixelGeometry`]):
/// along `y` the native row coordinate `v = 2 y_s`; along `x` the even rows show the pattern at
/// `u = x_s` and the odd rows, offset by half a column, at `u = x_s − ½`, and the camera pixel
/// (several native half-rows tall on any practical rig) integrates both.
#[inline]
fn diamond_value(e: &PatternEval, xs: f64, ys: f64) -> f64 {
    match e.axis() {
        FringeAxis::X => 0.5 * (e.value(xs) + e.value(xs - 0.5)),
        FringeAxis::Y => e.value(2.0 * ys),
    }
}

/// Render one frame of `scene` at time `t` (seconds) with noise stream `index`: a convenience
/// over [`Renderer`] for single frames.
pub fn render_frame(
    calib: &Calibration,
    patterns: &PatternSet,
    opts: RenderOptions,
    scene: &Scene,
    index: u64,
) -> Result<RenderedFrame, SimError> {
    Ok(Renderer::new(calib, patterns, opts)?.render(scene, index))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::default_rig;
    use crate::scene::SceneKind;

    fn small() -> (Calibration, PatternSet) {
        let mut c = default_rig();
        // a 160×120 camera with the same field of view
        c.camera.width = 160;
        c.camera.height = 120;
        c.camera.fx /= 4.0;
        c.camera.fy /= 4.0;
        c.camera.cx = 79.5;
        c.camera.cy = 59.5;
        let p = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
        (c, p)
    }

    #[test]
    fn deterministic_for_a_seed_and_different_across_seeds() {
        let (c, p) = small();
        let scene = SceneKind::Sphere.build(0.0);
        let a = render_frame(&c, &p, RenderOptions::default(), &scene, 0).unwrap();
        let b = render_frame(&c, &p, RenderOptions::default(), &scene, 0).unwrap();
        assert_eq!(a.images, b.images);
        let o = RenderOptions {
            seed: 2,
            ..Default::default()
        };
        let d = render_frame(&c, &p, o, &scene, 0).unwrap();
        assert_ne!(a.images, d.images);
        assert_eq!(a.truth_texture, d.truth_texture);
    }

    #[test]
    fn noise_free_images_follow_the_formation_model() {
        let (c, p) = small();
        let scene = SceneKind::Steps.build(0.0);
        let o = RenderOptions {
            noise: 0.0,
            ..Default::default()
        };
        let f = render_frame(&c, &p, o, &scene, 0).unwrap();
        // At a lit pixel, the three high-frequency images satisfy the three-step model with the
        // true projector coordinate.
        let (w, _) = (160, 120);
        let i = 60 * w + 80;
        assert_eq!(f.lit[i], 255);
        let pt = [
            f.truth_xyz[3 * i] as f64,
            f.truth_xyz[3 * i + 1] as f64,
            f.truth_xyz[3 * i + 2] as f64,
        ];
        let (up, _) = c.projector.project(c.extrinsics.apply(pt)).unwrap();
        let i1 = f.images[0].as_slice()[i] as f64;
        let i2 = f.images[1].as_slice()[i] as f64;
        let i3 = f.images[2].as_slice()[i] as f64;
        let phi = (3f64.sqrt() * (i1 - i3)).atan2(2.0 * i2 - i1 - i3);
        let want = (2.0 * std::f64::consts::PI * up / 36.0).rem_euclid(2.0 * std::f64::consts::PI);
        let d = (phi - want + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
            - std::f64::consts::PI;
        assert!(d.abs() < 0.02, "phase error {d} (8-bit rounding only)");
        assert!(f.lit.contains(&128), "the steps cast shadows");
    }

    #[test]
    fn gamma_and_blur_change_the_profile_and_bayer_samples_channels() {
        let (c, p) = small();
        let scene = SceneKind::Bust.build(0.0);
        let base = render_frame(
            &c,
            &p,
            RenderOptions {
                noise: 0.0,
                ..Default::default()
            },
            &scene,
            0,
        )
        .unwrap();
        let g = render_frame(
            &c,
            &p,
            RenderOptions {
                noise: 0.0,
                gamma: 2.2,
                blur: 1.5,
                ..Default::default()
            },
            &scene,
            0,
        )
        .unwrap();
        assert_ne!(base.images[0], g.images[0]);
        let b = render_frame(
            &c,
            &p,
            RenderOptions {
                noise: 0.0,
                bayer: Some(CfaPattern::Rggb),
                ..Default::default()
            },
            &scene,
            0,
        )
        .unwrap();
        // colour truth texture is not grey on the bust
        assert!(b
            .truth_texture
            .chunks_exact(3)
            .any(|t| t[0] as i32 - t[2] as i32 > 30));
        assert!(render_frame(
            &c,
            &p,
            RenderOptions {
                gamma: 0.0,
                ..Default::default()
            },
            &scene,
            0
        )
        .is_err());
    }
}
