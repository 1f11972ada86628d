//! Camera → projector correspondences from any pattern set that encodes absolute coordinates:
//! multi-frequency phase shifting, Gray code + phase shifting, or Gray code alone, along `x`,
//! `y` or both (see [`fringecast_core::PatternSet::absolute_plan`]).
//!
//! Per axis and pixel:
//!
//! 1. wrapped phase, amplitude `I''` and mean `I'` of every phase-shift group ([`crate::wrap`]);
//! 2. the fringe order of the coarsest group — from the single-fringe phase itself
//!    (hierarchical) or from the Gray code ([`crate::gray`], with the half-period edge
//!    correction when the cell equals the period);
//! 3. every finer group's order from the level above ([`crate::hierarchical::step`]), a pixel
//!    whose rounding residual exceeds `max_residual` at any level being invalid;
//! 4. the 3×3 median jump fix on the finest absolute phase, then `c = Φ · T_fine / 2π`.
//!
//! **Masks.** A pixel is decoded when, for the axis, every phase group has `I'' ≥ min_amplitude`
//! and `I''/I' ≥ min_modulation` and no clipped sample; the white − black contrast is at least
//! `min_contrast` (when the set has both references); the code is reliable (every bit but those
//! of the weaker cell edge has a margin of at least `min_code_contrast`); and the levels agree.
//! Undecoded pixels are `NaN`. [`DecodeStats`] counts the pixels each test removed.

use std::f32::consts::PI;

use rayon::prelude::*;

use fringecast_core::{FringeAxis, PatternSet, PhaseShiftGroup, UnwrapMethod};

use crate::error::{check_len, PhaseError};
use crate::gray::CodeTable;
use crate::hierarchical::{single_period, step};
use crate::unwrap::jump_fix;
use crate::wrap::{wrap, ShiftTable, Wrapped};
use crate::{Sample, Thresholds};

const TWO_PI: f32 = 2.0 * PI;

/// Thresholds of the decoder (DN for 8-bit captures; scale them for 16-bit ones).
#[derive(Clone, Debug, PartialEq)]
pub struct DecodeConfig {
    /// Smallest fringe amplitude `I''` in every phase group.
    pub min_amplitude: f32,
    /// Smallest data modulation `I''/I'` in every phase group.
    pub min_modulation: f32,
    /// Smallest white − black difference (when the set has both references).
    pub min_contrast: f32,
    /// Smallest margin of a code bit (image − inverse, or image − threshold).
    pub min_code_contrast: f32,
    /// Largest hierarchical rounding residual (radians).
    pub max_residual: f32,
    /// Sample value at which the sensor clips.
    pub saturation: f32,
    /// Apply the 3×3 median jump fix to the finest absolute phase.
    pub jump_fix: bool,
}

impl Default for DecodeConfig {
    /// [`Thresholds::CORRESPONDENCE`] for 8-bit samples.
    fn default() -> Self {
        Self::with_thresholds(Thresholds::CORRESPONDENCE, 8)
    }
}

impl DecodeConfig {
    /// The default thresholds scaled for samples of `bit_depth` bits.
    pub fn for_bit_depth(bit_depth: u8) -> Self {
        Self::with_thresholds(Thresholds::CORRESPONDENCE, bit_depth)
    }

    /// `t` (8-bit scale) for samples of `bit_depth` bits, with their saturation, the default
    /// residual limit and the jump fix.
    pub fn with_thresholds(t: Thresholds, bit_depth: u8) -> Self {
        let t = t.for_bit_depth(bit_depth);
        Self {
            min_amplitude: t.min_amplitude,
            min_modulation: t.min_modulation,
            min_contrast: t.min_contrast,
            min_code_contrast: t.min_code_contrast,
            max_residual: PI / 2.0,
            saturation: Thresholds::saturation(bit_depth),
            jump_fix: true,
        }
    }
}

/// Pixels removed by each test, per axis (a pixel is counted by the first test it fails).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeStats {
    pub decoded: usize,
    pub low_modulation: usize,
    pub low_contrast: usize,
    pub unreliable_code: usize,
    pub inconsistent: usize,
    pub jump_fixed: usize,
}

#[derive(Debug)]
struct Level {
    offset: usize,
    group: PhaseShiftGroup,
    table: ShiftTable,
    phase: Vec<f32>,
    amplitude: Vec<f32>,
    mean: Vec<f32>,
}

#[derive(Debug)]
struct AxisDecoder {
    axis: FringeAxis,
    method: UnwrapMethod,
    /// coarse to fine
    levels: Vec<Level>,
    code: Option<(usize, CodeTable)>,
    /// lower bound of the single-fringe phase (hierarchical)
    lower: f32,
    extent: usize,
}

/// Per-pixel failure codes of the unwrap kernel.
const OK: u8 = 0;
const LOW_MODULATION: u8 = 1;
const LOW_CONTRAST: u8 = 2;
const UNRELIABLE: u8 = 3;
const INCONSISTENT: u8 = 4;

/// The decoded map of one frame.
#[derive(Clone, Debug, Default)]
pub struct Correspondence {
    pub width: usize,
    pub height: usize,
    /// Projector `x` (column coordinate) per camera pixel, `NaN` where undecoded; `None` when
    /// the set does not encode `x`.
    pub x: Option<Vec<f32>>,
    /// Projector `y` (row coordinate) per camera pixel.
    pub y: Option<Vec<f32>>,
    /// Per-axis statistics (`[x, y]`).
    pub stats: [Option<DecodeStats>; 2],
    /// Per axis (`[x, y]`), the fringe amplitude `I''` (DN) of the finest phase group per
    /// camera pixel (phase noise ∝ 1/`I''`, so a weight for fits); `None` for an axis without
    /// a phase group (a Gray code alone) or not in the set.
    pub amplitude: [Option<Vec<f32>>; 2],
    /// Mean intensity (texture, DN): the white reference if the set has one, else the mean of
    /// the phase-shift groups' means.
    pub texture: Vec<f32>,
}

/// The decoder for one pattern set and image size.
#[derive(Debug)]
pub struct Decoder {
    width: usize,
    height: usize,
    image_count: usize,
    axes: Vec<AxisDecoder>,
    white: Option<usize>,
    black: Option<usize>,
    cfg: DecodeConfig,
    raw: Vec<f32>,
    fail: Vec<u8>,
}

impl Decoder {
    /// A decoder for `set` on `width × height` images. Fails (saying why) when no axis of the
    /// set can give an absolute coordinate without a calibration.
    pub fn new(
        set: &PatternSet,
        width: usize,
        height: usize,
        cfg: DecodeConfig,
    ) -> Result<Self, PhaseError> {
        set.validate()?;
        let n = width * height;
        if n == 0 {
            return Err(PhaseError::Parameter {
                what: "image size",
                value: 0.0,
                expected: "at least one pixel",
            });
        }
        let mut axes = Vec::new();
        let mut first_err = None;
        for axis in [FringeAxis::X, FringeAxis::Y] {
            match set.absolute_plan(axis) {
                Ok(Some(plan)) => {
                    let mut levels = Vec::new();
                    for (offset, g) in &plan.phases {
                        levels.push(Level {
                            offset: *offset,
                            group: (*g).clone(),
                            table: ShiftTable::new(g)?,
                            phase: vec![0.0; n],
                            amplitude: vec![0.0; n],
                            mean: vec![0.0; n],
                        });
                    }
                    let extent = axis.extent(set.projector_width, set.projector_height);
                    let lower = match levels.first() {
                        Some(l) => {
                            let t0 = l.group.period;
                            let c_lo = -0.5 - (t0 - extent as f64) / 2.0;
                            (2.0 * std::f64::consts::PI * c_lo / t0) as f32
                        }
                        None => 0.0,
                    };
                    axes.push(AxisDecoder {
                        axis,
                        method: plan.method,
                        levels,
                        code: plan.code.map(|(o, g)| (o, CodeTable::new(g))),
                        lower,
                        extent,
                    });
                }
                Ok(None) => {}
                Err(e) => first_err = first_err.or(Some(e)),
            }
        }
        if axes.is_empty() {
            return Err(match first_err {
                Some(e) => PhaseError::Core(e),
                None => PhaseError::Parameter {
                    what: "number of decodable axes",
                    value: 0.0,
                    expected: "a set encoding x or y absolutely",
                },
            });
        }
        let (white, black) = set.reference_offsets();
        Ok(Self {
            width,
            height,
            image_count: set.image_count(),
            axes,
            white,
            black,
            cfg,
            raw: vec![0.0; n],
            fail: vec![0; n],
        })
    }

    /// The axes this decoder produces.
    pub fn axes(&self) -> Vec<FringeAxis> {
        self.axes.iter().map(|a| a.axis).collect()
    }

    /// Decode one frame: `images` in pattern-set order.
    pub fn decode<T: Sample>(
        &mut self,
        images: &[&[T]],
        out: &mut Correspondence,
    ) -> Result<(), PhaseError> {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        if images.len() != self.image_count {
            return Err(PhaseError::ImageCount {
                expected: self.image_count,
                actual: images.len(),
            });
        }
        for img in images {
            check_len("capture", n, img.len())?;
        }
        out.width = w;
        out.height = h;
        // the previous frame's buffers are reused (no allocation per frame once warm)
        let mut coords = [out.x.take(), out.y.take()];
        let mut amps = std::mem::take(&mut out.amplitude);
        out.stats = [None, None];
        out.texture.clear();
        out.texture.resize(n, 0.0);
        let cfg = self.cfg.clone();
        let refs = match (self.white, self.black) {
            (Some(a), Some(b)) => Some((images[a], images[b])),
            _ => None,
        };
        let mut texture_groups = 0usize;
        for ax in &mut self.axes {
            for l in &mut ax.levels {
                wrap(
                    &l.table,
                    &images[l.offset..l.offset + l.group.steps],
                    w,
                    cfg.saturation,
                    Wrapped {
                        phase: &mut l.phase,
                        amplitude: &mut l.amplitude,
                        mean: &mut l.mean,
                    },
                )?;
                if self.white.is_none() {
                    for (t, m) in out.texture.iter_mut().zip(&l.mean) {
                        *t += m;
                    }
                    texture_groups += 1;
                }
            }
            let code_images: Vec<&[T]> = match &ax.code {
                Some((o, t)) => images[*o..*o + t.group.image_count()].to_vec(),
                None => Vec::new(),
            };
            let ax_ref = &*ax;
            let chunk = 4096;
            self.raw
                .par_chunks_mut(chunk)
                .zip(self.fail.par_chunks_mut(chunk))
                .enumerate()
                .for_each(|(ci, (raw, fail))| {
                    let s = ci * chunk;
                    for (k, (r, f)) in raw.iter_mut().zip(fail.iter_mut()).enumerate() {
                        let (v, code) = unwrap_pixel(ax_ref, &cfg, s + k, &code_images, refs);
                        *r = v;
                        *f = code;
                    }
                });
            let mut st = DecodeStats::default();
            for f in &self.fail {
                match *f {
                    OK => st.decoded += 1,
                    LOW_MODULATION => st.low_modulation += 1,
                    LOW_CONTRAST => st.low_contrast += 1,
                    UNRELIABLE => st.unreliable_code += 1,
                    _ => st.inconsistent += 1,
                }
            }
            let slot = match ax.axis {
                FringeAxis::X => 0,
                FringeAxis::Y => 1,
            };
            let mut coord = coords[slot].take().unwrap_or_default();
            coord.clear();
            coord.resize(n, f32::NAN);
            let fine = ax.levels.last().map(|l| l.group.period).unwrap_or(1.0);
            if cfg.jump_fix && !ax.levels.is_empty() {
                st.jump_fixed = jump_fix(&self.raw, w, h, &mut coord)?;
            } else {
                coord.copy_from_slice(&self.raw);
            }
            if !ax.levels.is_empty() {
                let scale = (fine / (2.0 * std::f64::consts::PI)) as f32;
                for c in &mut coord {
                    *c *= scale;
                }
            }
            out.stats[slot] = Some(st);
            out.amplitude[slot] = ax.levels.last().map(|l| {
                let mut a = amps[slot].take().unwrap_or_default();
                a.clear();
                a.extend_from_slice(&l.amplitude);
                a
            });
            match ax.axis {
                FringeAxis::X => out.x = Some(coord),
                FringeAxis::Y => out.y = Some(coord),
            }
        }
        if let Some(wi) = self.white {
            for (t, v) in out.texture.iter_mut().zip(images[wi]) {
                *t = v.to_f32();
            }
        } else if texture_groups > 0 {
            let k = 1.0 / texture_groups as f32;
            for t in &mut out.texture {
                *t *= k;
            }
        }
        Ok(())
    }
}

/// The scalar kernel: the finest absolute phase (or, for a code alone, the coordinate) of
/// pixel `i` along one axis, and the failure code.
#[inline]
fn unwrap_pixel<T: Sample>(
    ax: &AxisDecoder,
    cfg: &DecodeConfig,
    i: usize,
    code_images: &[&[T]],
    refs: Option<(&[T], &[T])>,
) -> (f32, u8) {
    for l in &ax.levels {
        let (p, a, m) = (l.phase[i], l.amplitude[i], l.mean[i]);
        if !p.is_finite() || a < cfg.min_amplitude || a < cfg.min_modulation * m {
            return (f32::NAN, LOW_MODULATION);
        }
    }
    let mut threshold = 0.0;
    if let Some((wh, bl)) = refs {
        let (wv, bv) = (wh[i].to_f32(), bl[i].to_f32());
        if wv - bv < cfg.min_contrast {
            return (f32::NAN, LOW_CONTRAST);
        }
        threshold = 0.5 * (wv + bv);
    }
    let mut abs;
    match (&ax.code, ax.method) {
        (Some((_, table)), method) => {
            let thr = table.group.threshold.map(|t| t as f32).unwrap_or(threshold);
            let r = table.read(|k| code_images[k][i].to_f32(), thr);
            let (j, reliability) = table.cell(&r);
            if reliability < cfg.min_code_contrast {
                return (f32::NAN, UNRELIABLE);
            }
            match (method, ax.levels.first()) {
                (UnwrapMethod::GrayCode { aligned }, Some(l)) => {
                    let f = (l.phase[i] / TWO_PI).rem_euclid(1.0);
                    let f = if f >= 1.0 { 0.0 } else { f };
                    let order = table.fringe_order(&r, j, f, l.group.period, aligned);
                    abs = TWO_PI * (order as f32 + f);
                }
                _ => {
                    // a code alone: the cell centre is the coordinate
                    let c = table.cell_centre(j);
                    if c > ax.extent as f64 {
                        return (f32::NAN, INCONSISTENT);
                    }
                    return (c as f32, OK);
                }
            }
        }
        (None, _) => {
            let Some(l) = ax.levels.first() else {
                return (f32::NAN, INCONSISTENT);
            };
            abs = single_period(l.phase[i], ax.lower);
        }
    }
    for w in ax.levels.windows(2) {
        let ratio = (w[0].group.period / w[1].group.period) as f32;
        let (fine, residual) = step(abs, ratio, w[1].phase[i]);
        if residual.abs() > cfg.max_residual {
            return (f32::NAN, INCONSISTENT);
        }
        abs = fine;
    }
    // a misread code can put the coordinate off the projector: such a pixel is inconsistent
    if let Some(l) = ax.levels.last() {
        let c = abs as f64 * l.group.period / std::f64::consts::TAU;
        if !(-1.0..=ax.extent as f64).contains(&c) {
            return (f32::NAN, INCONSISTENT);
        }
    }
    (abs, OK)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fringecast_core::{GrayCodeGroup, InverseLayout, PatternGroup, Polarity};

    /// Render a set for a camera that sees projector coordinate `(u, v) = (a·x + b, c·y + d)`,
    /// with amplitude 100 DN on 20 DN ambient and a 1-px box blur along each axis.
    fn render(
        set: &PatternSet,
        w: usize,
        h: usize,
        map: impl Fn(usize, usize) -> (f64, f64),
    ) -> Vec<Vec<u8>> {
        let mut imgs = Vec::new();
        for g in &set.groups {
            for k in 0..g.image_count() {
                let mut img = vec![0u8; w * h];
                for y in 0..h {
                    for x in 0..w {
                        let (u, v) = map(x, y);
                        let mut acc = 0.0;
                        for d in [-0.25, 0.0, 0.25] {
                            acc += g.value(k, u + d, v + d);
                        }
                        img[y * w + x] = (20.0 + 200.0 * acc / 3.0).round() as u8;
                    }
                }
                imgs.push(img);
            }
        }
        imgs
    }

    fn check(set: &PatternSet, tol: f32) {
        let (w, h) = (160, 90);
        let map = |x: usize, y: usize| (x as f64 * 11.9 + 3.0, y as f64 * 11.9 + 1.0);
        let imgs = render(set, w, h, map);
        let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
        let mut d = Decoder::new(set, w, h, DecodeConfig::default()).unwrap();
        let mut out = Correspondence::default();
        d.decode(&refs, &mut out).unwrap();
        for (axis, m) in [(0, out.x.as_ref()), (1, out.y.as_ref())] {
            let Some(m) = m else { continue };
            let mut bad = 0;
            let mut decoded = 0;
            for y in 0..h {
                for x in 0..w {
                    let (u, v) = map(x, y);
                    let want = if axis == 0 { u } else { v } as f32;
                    let got = m[y * w + x];
                    if got.is_finite() {
                        decoded += 1;
                        if (got - want).abs() > tol {
                            bad += 1;
                        }
                    }
                }
            }
            let extent = if axis == 0 { 1920.0 } else { 1080.0 };
            let inside = (0..w * h)
                .filter(|&i| {
                    let (u, v) = map(i % w, i / w);
                    (if axis == 0 { u } else { v }) < extent - 1.0
                })
                .count();
            eprintln!("axis {axis}: {:?}", out.stats[axis]);
            assert_eq!(bad, 0, "axis {axis}: {bad} pixels off by more than {tol}");
            assert!(
                decoded * 100 >= inside * 97,
                "axis {axis}: decoded {decoded} of {inside}"
            );
        }
    }

    fn gray(axis: FringeAxis, bits: usize, cell: f64) -> PatternGroup {
        PatternGroup::GrayCode(GrayCodeGroup {
            polarity: Polarity::WhiteIsZero,
            ..GrayCodeGroup::new(axis, bits, cell)
        })
    }

    fn ps(axis: FringeAxis, t: f64, n: usize) -> PatternGroup {
        PatternGroup::PhaseShift(PhaseShiftGroup::new(axis, t, n))
    }

    #[test]
    fn gray_code_plus_phase_aligned_both_axes() {
        // the kamino410 layout: cells of 100 px = the coarse period, a finer period 66.67
        let set = PatternSet {
            projector_width: 1920,
            projector_height: 1080,
            groups: vec![
                ps(FringeAxis::X, 200.0 / 3.0, 3),
                ps(FringeAxis::X, 100.0, 3),
                ps(FringeAxis::Y, 200.0 / 3.0, 3),
                ps(FringeAxis::Y, 100.0, 3),
                gray(FringeAxis::X, 5, 100.0),
                gray(FringeAxis::Y, 4, 100.0),
                PatternGroup::White,
                PatternGroup::Black,
            ],
        };
        check(&set, 0.6);
    }

    #[test]
    fn gray_code_half_cells_and_threshold_from_references() {
        let set = PatternSet {
            projector_width: 1920,
            projector_height: 1080,
            groups: vec![
                PatternGroup::GrayCode(GrayCodeGroup {
                    inverse: InverseLayout::None,
                    ..GrayCodeGroup::new(FringeAxis::X, 7, 16.0)
                }),
                ps(FringeAxis::X, 32.0, 4),
                PatternGroup::White,
                PatternGroup::Black,
            ],
        };
        check(&set, 0.6);
    }

    #[test]
    fn three_frequency_hierarchy() {
        let set = PatternSet {
            projector_width: 1920,
            projector_height: 1080,
            groups: vec![
                ps(FringeAxis::X, 2000.0, 4),
                ps(FringeAxis::X, 200.0, 4),
                ps(FringeAxis::X, 25.0, 4),
            ],
        };
        check(&set, 0.6);
    }

    #[test]
    fn sets_that_cannot_be_unwrapped_are_named() {
        let set = PatternSet {
            projector_width: 1920,
            projector_height: 1080,
            groups: vec![
                ps(FringeAxis::X, 100.0, 3),
                ps(FringeAxis::X, 66.0, 3),
                ps(FringeAxis::X, 30.0, 3),
            ],
        };
        let e = Decoder::new(&set, 8, 8, DecodeConfig::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("coarsest x period is 100") && e.contains("1920"),
            "{e}"
        );
        let set = PatternSet {
            projector_width: 1920,
            projector_height: 1080,
            groups: vec![gray(FringeAxis::X, 5, 100.0), ps(FringeAxis::X, 60.0, 3)],
        };
        let e = set.validate().unwrap_err().to_string();
        assert!(e.contains("cell is 100 px") && e.contains("60"), "{e}");
        let set = PatternSet {
            projector_width: 1920,
            projector_height: 1080,
            groups: vec![gray(FringeAxis::X, 4, 100.0), ps(FringeAxis::X, 100.0, 3)],
        };
        let e = set.validate().unwrap_err().to_string();
        assert!(e.contains("1600 px") && e.contains("1920"), "{e}");
    }
}
