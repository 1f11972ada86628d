//! The per-frame sensing pipeline: fringe images → wrapped phases, modulation and texture →
//! mask → absolute phase (enhanced two-frequency with Φmin) → jump fix → XYZ.
//!
//! [`Reconstructor`] owns every per-pixel map (built once per calibration and pattern set) and
//! every scratch buffer, so processing a frame allocates nothing.

use std::f64::consts::PI;

use fringecast_core::{
    Calibration, CfaPattern, FringeAxis, PatternGroup, PatternSet, PhaseShiftGroup,
};
use fringecast_phase::demosaic::{demosaic_mhc, grey_to_rgb};
use fringecast_phase::unwrap::{jump_fix, two_frequency, TwoFrequency};
use fringecast_phase::wrap::{wrap, ShiftTable, Wrapped};
use fringecast_phase::{Sample, Thresholds};

use crate::error::GeometryError;
use crate::maps::{DepthRangeReport, ReferencePhase, TriangulationMaps};

/// Thresholds and options of the sensing pipeline.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorConfig {
    /// The Φmin plane (mm). `None`: the calibration's `depth_range.z_min`.
    pub z_min: Option<f64>,
    /// Smallest fringe amplitude `I''` (DN) in both frequencies for a valid pixel.
    pub min_amplitude: f32,
    /// Smallest data modulation `γ = I''/I'` in both frequencies for a valid pixel.
    pub min_modulation: f32,
    /// Smallest white − black difference (DN) of a set with both references (absolute
    /// coding only).
    pub min_contrast: f32,
    /// Smallest margin of a Gray-code bit (DN; absolute coding only).
    pub min_code_contrast: f32,
    /// Sample value at which the sensor clips (255 for 8-bit captures).
    pub saturation: f32,
    /// Apply the 3×3 median jump fix.
    pub jump_fix: bool,
    /// Erode the valid mask by this many pixels (removes mixed pixels at edges).
    pub erode: usize,
    /// Use the fused fast path when it applies (8-bit images, two three-step groups, a
    /// projector without lens distortion); `false` forces the scalar oracle.
    pub fast: bool,
    /// Let the fast path use SIMD kernels (AVX2 + FMA) when the CPU has them; `false` keeps
    /// it on the portable code (for testing both).
    pub simd: bool,
    /// With `simd`, let the fast path's first pass use AVX-512F when the CPU has it; `false`
    /// keeps it on AVX2 (for testing both).
    pub avx512: bool,
    /// Absolute-coded sets with both axes: the coordinate to triangulate with; `None` picks
    /// the better-conditioned one from the calibration
    /// ([`crate::absolute::axis_sensitivity`]).
    pub axis: Option<FringeAxis>,
    /// Absolute-coded sets: what a decode that disagrees with its manifest does.
    pub manifest_check: fringecast_phase::correspondence::ManifestCheck,
    /// Absolute-coded sets: phase-error compensation for non-sinusoidal fringes.
    pub compensation: fringecast_phase::compensate::Compensation,
}

impl Default for SensorConfig {
    /// [`Thresholds::SENSING`] for 8-bit samples.
    fn default() -> Self {
        Self::for_capture(Thresholds::SENSING, 8)
    }
}

impl SensorConfig {
    /// The thresholds `t` (8-bit scale, see [`Thresholds`]) for samples of `bit_depth` bits,
    /// with their saturation and the default options.
    pub fn for_capture(t: Thresholds, bit_depth: u8) -> Self {
        let t = t.for_bit_depth(bit_depth);
        Self {
            z_min: None,
            min_amplitude: t.min_amplitude,
            min_modulation: t.min_modulation,
            min_contrast: t.min_contrast,
            min_code_contrast: t.min_code_contrast,
            saturation: Thresholds::saturation(bit_depth),
            jump_fix: true,
            erode: 1,
            fast: true,
            simd: true,
            avx512: true,
            axis: None,
            manifest_check: fringecast_phase::correspondence::ManifestCheck::Auto,
            compensation: fringecast_phase::compensate::Compensation::None,
        }
    }
}

/// One reconstructed frame, organised like the camera image.
#[derive(Clone, Debug)]
pub struct Frame3d {
    pub width: usize,
    pub height: usize,
    /// Absolute phase of the high-frequency group (`2π c / T1`), NaN where invalid.
    pub phase: Vec<f32>,
    /// Interleaved XYZ (mm, camera frame), `3 · width · height`, NaN where invalid.
    pub xyz: Vec<f32>,
    /// Interleaved RGB8 texture, `3 · width · height`.
    pub texture: Vec<u8>,
}

impl Frame3d {
    /// An empty frame of the given size.
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            phase: vec![f32::NAN; n],
            xyz: vec![f32::NAN; 3 * n],
            texture: vec![0; 3 * n],
        }
    }

    /// The frame as a [`Frame3dMut`] over its own vectors.
    pub fn as_mut(&mut self) -> Frame3dMut<'_> {
        Frame3dMut {
            width: self.width,
            height: self.height,
            phase: &mut self.phase,
            xyz: &mut self.xyz,
            texture: &mut self.texture,
            mask: None,
        }
    }

    /// Number of pixels with a 3D point.
    pub fn valid_count(&self) -> usize {
        self.xyz
            .chunks_exact(3)
            .filter(|p| p[2].is_finite())
            .count()
    }
}

/// A frame's outputs in memory the caller owns (e.g. numpy arrays): the same layout as
/// [`Frame3d`], every element written by `process_into`.
#[derive(Debug)]
pub struct Frame3dMut<'a> {
    pub width: usize,
    pub height: usize,
    /// `width · height` (see [`Frame3d::phase`]).
    pub phase: &'a mut [f32],
    /// `3 · width · height` (see [`Frame3d::xyz`]).
    pub xyz: &'a mut [f32],
    /// `3 · width · height` (see [`Frame3d::texture`]).
    pub texture: &'a mut [u8],
    /// `width · height`, when wanted: true where the pixel has a 3D point (z finite).
    pub mask: Option<&'a mut [bool]>,
}

impl Frame3dMut<'_> {
    /// Check the view against a pipeline's frame size.
    pub(crate) fn check(&self, w: usize, h: usize) -> Result<(), GeometryError> {
        let n = w * h;
        let got = (
            self.width,
            self.height,
            self.phase.len(),
            self.xyz.len(),
            self.texture.len(),
        );
        if let Some(m) = self.mask.as_deref().filter(|m| m.len() != n) {
            return Err(GeometryError::Mismatch {
                what: "output mask",
                expected: format!("{n} elements ({w}×{h})"),
                actual: m.len().to_string(),
            });
        }
        if got != (w, h, n, 3 * n, 3 * n) {
            return Err(GeometryError::Mismatch {
                what: "output frame",
                expected: format!(
                    "{w}×{h}: phase {n}, xyz {}, texture {} elements",
                    3 * n,
                    3 * n
                ),
                actual: format!(
                    "{}×{}: phase {}, xyz {}, texture {}",
                    got.0, got.1, got.2, got.3, got.4
                ),
            });
        }
        Ok(())
    }
}

/// Per-frame counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FrameStats {
    /// Pixels with a 3D point (for absolute-coded sets: triangulated inside the calibrated
    /// depth range, not merely decoded).
    pub valid: usize,
    /// Pixels that passed the mask (decoded), before triangulation and the depth range.
    pub decoded: usize,
    /// Decoded pixels whose depth fell outside the calibration's depth range (or did not
    /// triangulate), and were dropped.
    pub out_of_range: usize,
    /// Valid pixels whose low-frequency phase lies within 2 % of a period of the depth-range
    /// limits (points there may be outside the usable range and be off by a whole period).
    pub near_limit: usize,
    /// Pixels changed by the jump fix.
    pub jump_fixed: usize,
}

#[derive(Debug)]
struct Group {
    offset: usize,
    group: PhaseShiftGroup,
    table: ShiftTable,
}

#[derive(Debug)]
struct Scratch {
    phi_h: Vec<f32>,
    amp_h: Vec<f32>,
    mean_h: Vec<f32>,
    phi_l: Vec<f32>,
    amp_l: Vec<f32>,
    mean_l: Vec<f32>,
    raw: Vec<f32>,
    mask: Vec<u8>,
    mask_tmp: Vec<u8>,
}

/// The sensing pipeline for one calibration and pattern set.
#[derive(Debug)]
pub struct Reconstructor {
    width: usize,
    height: usize,
    cfa: Option<CfaPattern>,
    high: Group,
    low: Group,
    image_count: usize,
    params: TwoFrequency,
    maps: TriangulationMaps,
    reference: ReferencePhase,
    cfg: SensorConfig,
    s: Scratch,
    fast: Option<crate::fast::FastPlan>,
}

fn find_two_frequency(
    set: &PatternSet,
) -> Result<
    (
        FringeAxis,
        (usize, PhaseShiftGroup),
        (usize, PhaseShiftGroup),
    ),
    GeometryError,
> {
    let offsets = set.group_offsets();
    if let Some(g) = set
        .groups
        .iter()
        .find(|g| !matches!(g, PatternGroup::PhaseShift(_)))
    {
        return Err(GeometryError::Patterns(format!(
            "the enhanced two-frequency method takes two phase-shift groups only, the set also has \
             a {} group (sets with codes or references unwrap without the geometric constraint)",
            g.kind()
        )));
    }
    let groups: Vec<(usize, &PhaseShiftGroup)> = offsets
        .iter()
        .zip(&set.groups)
        .filter_map(|(&o, g)| g.as_phase_shift().map(|p| (o, p)))
        .collect();
    if groups.len() != 2 || groups[0].1.axis != groups[1].1.axis {
        return Err(GeometryError::Patterns(format!(
            "the enhanced two-frequency method needs exactly two phase-shift groups along one axis, \
             found {} group(s)",
            groups.len()
        )));
    }
    let (a, b) = (groups[0], groups[1]);
    let (hi, lo) = if a.1.period < b.1.period {
        (a, b)
    } else {
        (b, a)
    };
    if hi.1.period == lo.1.period {
        return Err(GeometryError::Patterns(
            "the two phase-shift groups have the same period".into(),
        ));
    }
    Ok((a.1.axis, (hi.0, hi.1.clone()), (lo.0, lo.1.clone())))
}

/// The calibration's camera must match the capture size and its projector the pattern set's.
pub(crate) fn check_sizes(
    calib: &Calibration,
    patterns: &PatternSet,
    width: usize,
    height: usize,
) -> Result<(), GeometryError> {
    if (calib.camera.width, calib.camera.height) != (width, height) {
        return Err(GeometryError::Mismatch {
            what: "calibration camera size",
            expected: format!("{width}×{height} (the capture)"),
            actual: format!("{}×{}", calib.camera.width, calib.camera.height),
        });
    }
    if !calib.projector_pixels.is_square() && patterns.projector_pixels.is_square() {
        return Err(GeometryError::Mismatch {
            what: "projector pixel geometry",
            expected: format!(
                "\"projector_pixels\": \"{}\" in the manifest's patterns, as in the calibration \
                 (a diamond-pixel DMD: the patterns are in native columns × half rows, the \
                 calibration in its square frame)",
                calib.projector_pixels.name()
            ),
            actual: "square (the manifest's default)".into(),
        });
    }
    let square = patterns.square_size();
    if (calib.projector.width, calib.projector.height) != square {
        let (pw, ph) = (patterns.projector_width, patterns.projector_height);
        let hint = if patterns.projector_pixels.is_square()
            && pw == calib.projector.width
            && ph == 2 * calib.projector.height
        {
            " — a diamond-pixel projector (LightCrafter class) whose calibration is in its square \
             frame? Then give the manifest's patterns \"projector_pixels\": \"diamond\""
        } else {
            ""
        };
        return Err(GeometryError::Mismatch {
            what: "calibration projector size",
            expected: if patterns.projector_pixels.is_square() {
                format!("{pw}×{ph} (the pattern set){hint}")
            } else {
                format!(
                    "{}×{} (the square frame of the pattern set's {pw}×{ph} diamond array)",
                    square.0, square.1
                )
            },
            actual: format!("{}×{}", calib.projector.width, calib.projector.height),
        });
    }
    Ok(())
}

impl Reconstructor {
    /// Build every map for a calibration and pattern set. The calibration's camera must match
    /// the capture size and its projector the pattern set's projector size.
    pub fn new(
        calib: &Calibration,
        patterns: &PatternSet,
        width: usize,
        height: usize,
        cfa: Option<CfaPattern>,
        cfg: SensorConfig,
    ) -> Result<Self, GeometryError> {
        calib.validate()?;
        patterns.validate().map_err(GeometryError::Calibration)?;
        check_sizes(calib, patterns, width, height)?;
        // a diamond-pixel projector: the same fringes described in the calibration's square
        // frame (periods along y halve, x phases take the mean row offset)
        let square = patterns
            .in_square_frame()
            .map_err(GeometryError::Calibration)?;
        let patterns = &square;
        let (axis, (ho, hg), (lo, lg)) = find_two_frequency(patterns)?;
        let z_min =
            cfg.z_min
                .or(calib.depth_range.map(|d| d.z_min))
                .ok_or(GeometryError::Parameter {
                what: "z_min",
                value: f64::NAN,
                expected:
                    "a depth for the Φmin plane: set depth_range in the calibration or pass z_min",
            })?;
        let maps = TriangulationMaps::new(calib, axis)?;
        let reference = ReferencePhase::new(calib, &maps, lg.period, z_min)?;
        let params = TwoFrequency::new(hg.period, lg.period, reference.direction)?;
        let fast = (crate::fast::eligible(&hg) && crate::fast::eligible(&lg) && !maps.is_refined())
            .then(|| {
                crate::fast::FastPlan::new(
                    calib,
                    axis,
                    maps.rays(),
                    &reference.phase,
                    reference.direction,
                    (ho, &hg),
                    (lo, &lg),
                    crate::fast::FastThresholds {
                        min_amplitude: cfg.min_amplitude,
                        min_modulation: cfg.min_modulation,
                        saturation: cfg.saturation,
                        erode: cfg.erode,
                        jump_fix: cfg.jump_fix,
                        limit_margin: params.limit_margin,
                        simd: cfg.simd,
                        avx512: cfg.avx512,
                    },
                )
            });
        let n = width * height;
        let s = Scratch {
            phi_h: vec![0.0; n],
            amp_h: vec![0.0; n],
            mean_h: vec![0.0; n],
            phi_l: vec![0.0; n],
            amp_l: vec![0.0; n],
            mean_l: vec![0.0; n],
            raw: vec![0.0; n],
            mask: vec![0; n],
            mask_tmp: vec![0; n],
        };
        Ok(Self {
            width,
            height,
            cfa,
            high: Group {
                offset: ho,
                table: ShiftTable::new(&hg)?,
                group: hg,
            },
            low: Group {
                offset: lo,
                table: ShiftTable::new(&lg)?,
                group: lg,
            },
            image_count: patterns.image_count(),
            params,
            maps,
            reference,
            cfg,
            s,
            fast,
        })
    }

    /// True when frames of 8-bit images take the fused fast path.
    pub fn uses_fast_path(&self) -> bool {
        self.cfg.fast && self.fast.is_some()
    }

    /// The usable depth range of the geometric constraint.
    pub fn depth_range(&self) -> DepthRangeReport {
        self.reference.range
    }

    /// The triangulation maps.
    pub fn maps(&self) -> &TriangulationMaps {
        &self.maps
    }

    /// The high-frequency period `T1` (projector pixels).
    pub fn high_period(&self) -> f64 {
        self.high.group.period
    }

    /// The number of steps of the high-frequency group.
    pub fn high_steps(&self) -> usize {
        self.high.group.steps
    }

    /// The fringe amplitude `I''` of the high-frequency group in the last frame processed by
    /// the scalar path (the fused fast path does not keep it).
    pub fn high_amplitude(&self) -> &[f32] {
        &self.s.amp_h
    }

    /// Images per 3D frame.
    pub fn image_count(&self) -> usize {
        self.image_count
    }

    /// Process one frame: `images` are the captures in pattern-set order. `out` is resized
    /// to the pipeline's frame size when it has another.
    pub fn process<T: Sample>(
        &mut self,
        images: &[&[T]],
        out: &mut Frame3d,
    ) -> Result<FrameStats, GeometryError> {
        if (out.width, out.height) != (self.width, self.height) {
            *out = Frame3d::new(self.width, self.height);
        }
        self.process_into(images, out.as_mut())
    }

    /// [`Reconstructor::process`] into caller-owned buffers of exactly the frame's size
    /// (every element is written; nothing is allocated).
    pub fn process_into<T: Sample>(
        &mut self,
        images: &[&[T]],
        mut out: Frame3dMut<'_>,
    ) -> Result<FrameStats, GeometryError> {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        out.check(w, h)?;
        if images.len() != self.image_count {
            return Err(GeometryError::Mismatch {
                what: "number of images",
                expected: self.image_count.to_string(),
                actual: images.len().to_string(),
            });
        }
        if let Some(bad) = images.iter().position(|i| i.len() != n) {
            return Err(GeometryError::Mismatch {
                what: "image pixel count",
                expected: format!("{n} ({w}×{h})"),
                actual: format!("{} (image {bad})", images[bad].len()),
            });
        }
        let tex_scale = 255.0 / self.cfg.saturation.max(1.0);
        if self.cfg.fast {
            if let Some(plan) = self.fast.as_mut() {
                let mut bytes: [&[u8]; 64] = [&[]; 64];
                let mut all = images.len() <= 64;
                for (slot, img) in bytes.iter_mut().zip(images) {
                    match T::as_bytes(img) {
                        Some(b) => *slot = b,
                        None => all = false,
                    }
                }
                if all {
                    let c = plan.run(
                        &bytes[..images.len()],
                        out.phase,
                        out.xyz,
                        out.texture,
                        self.cfa.map(|_| &mut self.s.raw[..]),
                        out.mask.as_deref_mut(),
                        tex_scale,
                    );
                    if let Some(cfa) = self.cfa {
                        demosaic_mhc(&self.s.raw, w, h, cfa, tex_scale, out.texture)?;
                    }
                    return Ok(FrameStats {
                        valid: c.valid,
                        decoded: c.valid,
                        out_of_range: 0,
                        near_limit: c.near_limit,
                        jump_fixed: c.jump_fixed,
                    });
                }
            }
        }
        let s = &mut self.s;
        let hi = &images[self.high.offset..self.high.offset + self.high.group.steps];
        let lo = &images[self.low.offset..self.low.offset + self.low.group.steps];
        wrap(
            &self.high.table,
            hi,
            w,
            self.cfg.saturation,
            Wrapped {
                phase: &mut s.phi_h,
                amplitude: &mut s.amp_h,
                mean: &mut s.mean_h,
            },
        )?;
        wrap(
            &self.low.table,
            lo,
            w,
            self.cfg.saturation,
            Wrapped {
                phase: &mut s.phi_l,
                amplitude: &mut s.amp_l,
                mean: &mut s.mean_l,
            },
        )?;

        // Mask.
        let (bmin, gmin) = (self.cfg.min_amplitude, self.cfg.min_modulation);
        for i in 0..n {
            let ok = s.phi_h[i].is_finite()
                && s.phi_l[i].is_finite()
                && s.amp_h[i] >= bmin
                && s.amp_l[i] >= bmin
                && s.amp_h[i] >= gmin * s.mean_h[i]
                && s.amp_l[i] >= gmin * s.mean_l[i];
            s.mask[i] = u8::from(ok);
        }
        for _ in 0..self.cfg.erode {
            erode3x3(&s.mask, w, h, &mut s.mask_tmp);
            std::mem::swap(&mut s.mask, &mut s.mask_tmp);
        }
        let mut valid = 0;
        for i in 0..n {
            if s.mask[i] == 0 {
                s.phi_h[i] = f32::NAN;
                s.phi_l[i] = f32::NAN;
            } else {
                valid += 1;
            }
        }

        // Absolute phase.
        let near_limit = two_frequency(
            &self.params,
            &s.phi_h,
            &s.phi_l,
            &self.reference.phase,
            &mut s.raw,
        )?;
        let jump_fixed = if self.cfg.jump_fix {
            jump_fix(&s.raw, w, h, out.phase)?
        } else {
            out.phase.copy_from_slice(&s.raw);
            0
        };

        // XYZ.
        let scale = (self.high.group.period / (2.0 * PI)) as f32;
        self.maps.phase_to_xyz(out.phase, scale, out.xyz)?;

        // Texture: the mean of every fringe image.
        let (nh, nl) = (self.high.group.steps as f32, self.low.group.steps as f32);
        let (wh, wl) = (nh / (nh + nl), nl / (nh + nl));
        for i in 0..n {
            s.raw[i] = wh * s.mean_h[i] + wl * s.mean_l[i];
        }
        match self.cfa {
            Some(cfa) => demosaic_mhc(&s.raw, w, h, cfa, tex_scale, out.texture)?,
            None => grey_to_rgb(&s.raw, tex_scale, out.texture)?,
        }
        if let Some(m) = out.mask {
            fill_mask(out.xyz, m);
        }
        Ok(FrameStats {
            valid,
            decoded: valid,
            out_of_range: 0,
            near_limit,
            jump_fixed,
        })
    }
}

/// `mask[i]` = pixel `i` of interleaved XYZ has a 3D point (z finite).
pub(crate) fn fill_mask(xyz: &[f32], mask: &mut [bool]) {
    for (m, p) in mask.iter_mut().zip(xyz.chunks_exact(3)) {
        *m = p[2].is_finite();
    }
}

/// 3×3 erosion of a 0/1 mask (pixels outside the image count as valid).
pub(crate) fn erode3x3(mask: &[u8], w: usize, h: usize, out: &mut [u8]) {
    for y in 0..h {
        for x in 0..w {
            let mut m = 1u8;
            for yy in y.saturating_sub(1)..=(y + 1).min(h - 1) {
                for xx in x.saturating_sub(1)..=(x + 1).min(w - 1) {
                    m &= mask[yy * w + xx];
                }
            }
            out[y * w + x] = m;
        }
    }
}
