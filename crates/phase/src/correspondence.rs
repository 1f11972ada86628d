//! Camera → projector correspondences from any pattern set that encodes absolute coordinates:
//! multi-frequency phase shifting (hierarchical, heterodyne or number-theoretic), Gray code +
//! phase shifting (plain, shifted or complementary Gray code), or Gray code alone, along `x`,
//! `y` or both (see [`fringecast_core::PatternSet::absolute_plan`]).
//!
//! Per axis and pixel:
//!
//! 1. wrapped phase, amplitude `I''` and mean `I'` of every phase-shift group ([`crate::wrap`]);
//! 2. the fringe order of the coarsest group — from the single-fringe phase itself
//!    (hierarchical), from beat phases (heterodyne), from a search over the orders
//!    (number-theoretic), or from the Gray code ([`crate::gray`]);
//! 3. for a Gray code whose cell equals the period, the **spatial order check**: a pixel within
//!    `W/8` of an edge of its decoded cell (where a misread bit gives a whole-period error)
//!    looks along its row and column ([`SEARCH`] pixels, or as far as leaving the edge band
//!    takes, not across undecoded ones) for
//!    the nearest pixels away from the cell edges; each whose coordinate is continuous with
//!    this pixel's (within twice the camera's median sampling step per pixel, plus one
//!    projector pixel, and `T/4`) votes for the order that makes them continuous. The pixel
//!    keeps its own order when any vote agrees (a vote from across a depth edge must not move
//!    a right pixel), else takes the nearest vote;
//! 4. the **code-edge check** (every Gray code with a phase): where neighbouring pixels decode
//!    to neighbouring cells, both coordinates must lie within a quarter cell of the cell edge
//!    between them (the code edge sits where the phase says it is); a pixel that does not is
//!    *inconsistent*;
//! 5. every finer group's order from the level above ([`crate::hierarchical::step`]), a pixel
//!    whose rounding residual exceeds `max_residual` at any level being inconsistent;
//! 6. the 3×3 median jump fix on the finest absolute phase, then `c = Φ · T_fine / 2π`.
//!
//! **Masks.** A pixel is decoded when, for the axis, every phase group has `I'' ≥ min_amplitude`
//! and `I''/I' ≥ min_modulation` and no clipped sample it cannot do without (an `N > 3` group
//! drops clipped samples while three remain, [`crate::wrap`]); the white − black contrast is at
//! least `min_contrast` (when the set has both references, or `2I''` for codes thresholded by
//! `I' ± I''`); the code is reliable (every bit but those of the weaker cell edge has a margin of
//! at least `min_code_contrast`); and the levels, the code and the phase agree. Undecoded pixels
//! are `NaN`. [`DecodeStats`] counts the pixels each test removed.
//!
//! **Wrong manifests.** Pixels whose coordinate does not sit at their code edge are masked
//! (`inconsistent`). When more than `max_disagreement` ([`MAX_DISAGREEMENT`], 30 %) of the
//! code edges (20 % of the modulated pixels) disagree with the phase, the manifest does not
//! describe the capture: the decoder says which field is the likely cause
//! ([`ManifestWarning`]). By default ([`ManifestCheck::Auto`]) it warns and goes on, and
//! refuses the frame only above `fail_disagreement` ([`FAIL_DISAGREEMENT`], 60 % of the
//! edges, 40 % of the pixels); [`ManifestCheck::Fail`] refuses at the warning threshold.

use std::f32::consts::PI;
use std::fmt;

use rayon::prelude::*;

use fringecast_core::{
    heterodyne_beats, FringeAxis, PatternGroup, PatternSet, PhaseShiftGroup, ThresholdSource,
    UnwrapMethod,
};

use crate::compensate::{Compensation, PhaseLut};
use crate::error::{check_len, PhaseError};
use crate::gray::CodeTable;
use crate::hierarchical::{single_period, step};
use crate::unwrap::jump_fix;
use crate::wrap::{wrap, ShiftTable, Wrapped};
use crate::{Sample, Thresholds};

const TWO_PI: f32 = 2.0 * PI;

/// How far (camera pixels, along a row or column) the spatial order check looks at least for
/// a pixel away from the cell edges; further (up to four times as far) where the camera
/// samples the projector coordinate so finely that the band near an edge (`W/8` on either
/// side) is wider than that.
pub const SEARCH: usize = 32;

/// The share of the checked code edges that may disagree with the phase before a decode is
/// judged not to describe its capture and a [`ManifestWarning`] is given (of the modulated
/// pixels, two thirds of it: 20 %).
pub const MAX_DISAGREEMENT: f32 = 0.3;

/// Under [`ManifestCheck::Auto`] (the default), the share of the checked code edges above
/// which the frame fails (of the modulated pixels, two thirds of it: 40 %).
pub const FAIL_DISAGREEMENT: f32 = 0.6;

/// What the decoder does when a large share of the code edges or pixels disagree with the
/// phase (a manifest that does not describe the capture). In every mode but `Off` the pixels
/// whose coordinate does not sit at the code edge are masked and counted as inconsistent.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ManifestCheck {
    /// No verdict on the manifest (inconsistent pixels are still masked).
    Off,
    /// Above `max_disagreement`, record a [`ManifestWarning`] in
    /// [`Correspondence::warnings`] and go on, whatever the share.
    Warn,
    /// Above `max_disagreement` warn, as `Warn`; above `fail_disagreement` fail the frame with
    /// [`PhaseError::Manifest`] (the warning's message). The default: a real capture with a
    /// few bad regions is decoded (loudly), a manifest that describes another capture is not.
    #[default]
    Auto,
    /// Above `max_disagreement`, fail the frame with [`PhaseError::Manifest`].
    Fail,
}

impl ManifestCheck {
    /// The mode named `off`, `warn`, `auto` or `fail`.
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "off" => Self::Off,
            "warn" => Self::Warn,
            "auto" => Self::Auto,
            "fail" => Self::Fail,
            _ => return None,
        })
    }
}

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
    /// Apply the spatial order check to Gray codes whose cell equals the period.
    pub spatial_order: bool,
    /// Largest share of code edges (two thirds of it of modulated pixels) that may disagree
    /// with the phase before the manifest is judged not to describe the capture (a warning,
    /// or a failure with [`ManifestCheck::Fail`]); default [`MAX_DISAGREEMENT`].
    pub max_disagreement: f32,
    /// With [`ManifestCheck::Auto`], the share above which the frame fails; default
    /// [`FAIL_DISAGREEMENT`].
    pub fail_disagreement: f32,
    /// What to do then.
    pub manifest_check: ManifestCheck,
    /// Phase-error compensation of the finest group of each axis ([`crate::compensate`]).
    pub compensation: Compensation,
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

    /// `t` (8-bit scale) for samples of `bit_depth` bits, with their saturation and the
    /// default options: residual limit, jump fix, spatial order check, manifest check
    /// ([`ManifestCheck::Auto`] with [`MAX_DISAGREEMENT`] and [`FAIL_DISAGREEMENT`]), no
    /// phase-error compensation.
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
            spatial_order: true,
            max_disagreement: MAX_DISAGREEMENT,
            fail_disagreement: FAIL_DISAGREEMENT,
            manifest_check: ManifestCheck::default(),
            compensation: Compensation::None,
        }
    }
}

/// Pixels removed by each test, per axis (a pixel is counted by the first test it fails), and
/// the checks' counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeStats {
    pub decoded: usize,
    pub low_modulation: usize,
    /// Pixels with a clipped sample in a phase group that could not do without it.
    pub saturated: usize,
    pub low_contrast: usize,
    pub unreliable_code: usize,
    pub inconsistent: usize,
    pub jump_fixed: usize,
    /// Pixels whose Gray-code order the spatial order check changed.
    pub order_fixed: usize,
    /// Neighbouring pixel pairs across a code edge (cells differing by one) that were checked.
    pub code_edges: usize,
    /// Of those, the pairs whose coordinates do not sit at the edge.
    pub code_edges_mismatched: usize,
    /// Of those, the pairs where **both** coordinates are off the edge: the edge itself is
    /// displaced (what a wrong manifest does). A pair with one coordinate off is a local
    /// misread next to the edge (its pixel is masked), and does not count against the manifest.
    pub code_edges_displaced: usize,
    /// Neighbouring pixel pairs whose cells differ by more than one.
    pub code_jumps: usize,
}

/// A decode that disagrees with its manifest: which field is the likely cause.
#[derive(Clone, Debug, PartialEq)]
pub struct ManifestWarning {
    pub axis: FringeAxis,
    /// The share of the checked code edges or pixels that disagree.
    pub share: f32,
    /// How many were checked.
    pub checked: usize,
    /// The manifest field(s) most likely wrong, e.g. `"gray_code offset"`.
    pub likely: &'static str,
    /// The whole explanation.
    pub message: String,
}

impl fmt::Display for ManifestWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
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

impl Level {
    fn new(offset: usize, g: &PhaseShiftGroup, n: usize) -> Result<Self, PhaseError> {
        Ok(Self {
            offset,
            group: g.clone(),
            table: ShiftTable::new(g)?,
            phase: vec![0.0; n],
            amplitude: vec![0.0; n],
            mean: vec![0.0; n],
        })
    }
}

/// Beat-phase constants of heterodyne unwrapping (levels indexed fine to coarse).
#[derive(Debug)]
struct Heterodyne {
    /// `rows[ℓ][i]`: beat frequency (1/px), row 0 the levels' `1/T` fine to coarse.
    rows: Vec<Vec<f64>>,
    /// Lower bound of the top beat's absolute phase.
    lower: f32,
}

#[derive(Debug)]
struct AxisDecoder {
    axis: FringeAxis,
    method: UnwrapMethod,
    /// coarse to fine
    levels: Vec<Level>,
    code: Option<(usize, CodeTable)>,
    /// the phase group whose mean thresholds the code, when it is not `levels[0]`
    threshold_level: Option<Level>,
    /// lower bound of the single-fringe phase (hierarchical)
    lower: f32,
    heterodyne: Option<Heterodyne>,
    extent: usize,
}

/// Per-pixel failure codes of the unwrap kernel.
const OK: u8 = 0;
const LOW_MODULATION: u8 = 1;
const LOW_CONTRAST: u8 = 2;
const UNRELIABLE: u8 = 3;
const INCONSISTENT: u8 = 4;
const SATURATED: u8 = 5;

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
    /// Disagreements between the capture and its manifest found in this frame (with
    /// [`ManifestCheck::Warn`], or [`ManifestCheck::Auto`] below its failure share).
    pub warnings: Vec<ManifestWarning>,
    /// Per axis (`[x, y]`), the phase-error table applied to the finest group in this frame
    /// (with [`Compensation::SelfCalibrated`]: the table built from this frame's phase — from a
    /// flat board, the calibrated table to reuse with [`Compensation::Lut`]).
    pub phase_luts: [Option<PhaseLut>; 2],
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
    tmp: Vec<f32>,
    cell: Vec<i32>,
    fail: Vec<u8>,
}

fn axis_name(a: FringeAxis) -> &'static str {
    match a {
        FringeAxis::X => "x",
        FringeAxis::Y => "y",
    }
}

/// The smallest RMS disagreement (radians) of a wrong finest-period order over the projector:
/// the margin the number-theoretic search has against noise.
fn search_margin(levels: &[Level], extent: usize) -> f64 {
    let fine = &levels[levels.len() - 1].group;
    let tf = fine.period;
    let mut margin = f64::INFINITY;
    let mut c = -0.5;
    while c <= extent as f64 - 0.5 {
        let n_true = (c / tf).floor();
        let f = c / tf - n_true;
        let n_max = (extent as f64 / tf).ceil() as i64 + 1;
        for n in -1..=n_max {
            if n as f64 == n_true {
                continue;
            }
            let cc = (n as f64 + f) * tf;
            // candidates one whole projector apart are the same for fringe counts that are
            // integers across it; the search keeps them apart by its range
            if !(-1.0..extent as f64 - 1.0).contains(&cc) || (cc - c).abs() >= extent as f64 - 2.0 {
                continue;
            }
            let mut e2 = 0.0;
            for l in &levels[..levels.len() - 1] {
                let d = std::f64::consts::TAU * (cc - c) / l.group.period;
                let d = (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                e2 += d * d;
            }
            margin = margin.min((e2 / (levels.len() - 1) as f64).sqrt());
        }
        c += 0.5;
    }
    margin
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
                        levels.push(Level::new(*offset, g, n)?);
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
                    if plan.method == UnwrapMethod::Heterodyne && levels.len() > 8 {
                        return Err(PhaseError::Parameter {
                            what: "heterodyne phase groups along one axis",
                            value: levels.len() as f64,
                            expected: "2 to 8",
                        });
                    }
                    let heterodyne = (plan.method == UnwrapMethod::Heterodyne).then(|| {
                        let periods: Vec<f64> =
                            levels.iter().rev().map(|l| l.group.period).collect();
                        let rows = heterodyne_beats(&periods);
                        let nu = rows[rows.len() - 1][0];
                        let tau = std::f64::consts::TAU;
                        let a = tau * nu * -0.5;
                        let b = tau * nu * (extent as f64 - 0.5);
                        let span = (b - a).abs();
                        let lower = (a.min(b) - (tau - span).max(0.0) / 2.0) as f32;
                        Heterodyne { rows, lower }
                    });
                    if plan.method == UnwrapMethod::NumberTheoretic {
                        let m = search_margin(&levels, extent);
                        if m < 0.3 {
                            return Err(PhaseError::Core(fringecast_core::CoreError::Pattern(
                                format!(
                                    "\"unwrap\": \"number_theoretic\" along {}: the periods {:?} \
                                     do not tell the fringe orders apart over the projector's \
                                     {extent} px (a wrong order disagrees by only {m:.2} rad RMS; \
                                     expected at least 0.3: choose periods whose fringe counts \
                                     are coprime)",
                                    axis_name(axis),
                                    levels.iter().map(|l| l.group.period).collect::<Vec<_>>()
                                ),
                            )));
                        }
                    }
                    let code = plan.code.map(|(o, g)| (o, CodeTable::new(g)));
                    let threshold_level = match &code {
                        Some((_, t))
                            if t.group.threshold_from != ThresholdSource::References
                                && levels.is_empty() =>
                        {
                            let (o, g) = set
                                .group_offsets()
                                .into_iter()
                                .zip(&set.groups)
                                .find_map(|(o, g)| match g {
                                    PatternGroup::PhaseShift(p) => Some((o, p)),
                                    _ => None,
                                })
                                .ok_or(PhaseError::Parameter {
                                    what: "phase groups for threshold_from",
                                    value: 0.0,
                                    expected: "a phase_shift group in the set",
                                })?;
                            Some(Level::new(o, g, n)?)
                        }
                        _ => None,
                    };
                    axes.push(AxisDecoder {
                        axis,
                        method: plan.method,
                        levels,
                        code,
                        threshold_level,
                        lower,
                        heterodyne,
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
            tmp: vec![0.0; n],
            cell: vec![0; n],
            fail: vec![0; n],
        })
    }

    /// The axes this decoder produces.
    pub fn axes(&self) -> Vec<FringeAxis> {
        self.axes.iter().map(|a| a.axis).collect()
    }

    /// How each axis is unwrapped.
    pub fn methods(&self) -> Vec<(FringeAxis, UnwrapMethod)> {
        self.axes.iter().map(|a| (a.axis, a.method)).collect()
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
        out.phase_luts = [None, None];
        out.warnings.clear();
        out.texture.clear();
        out.texture.resize(n, 0.0);
        let cfg = self.cfg.clone();
        let refs = match (self.white, self.black) {
            (Some(a), Some(b)) => Some((images[a], images[b])),
            _ => None,
        };
        let mut texture_groups = 0usize;
        for ax in &mut self.axes {
            for l in ax.levels.iter_mut().chain(ax.threshold_level.as_mut()) {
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
            }
            if let Some(l) = ax.levels.last_mut() {
                let (a_min, m_min) = (cfg.min_amplitude, cfg.min_modulation);
                let lut = match &cfg.compensation {
                    Compensation::None => None,
                    Compensation::Lut(t) => Some(t.clone()),
                    Compensation::SelfCalibrated => PhaseLut::from_phase(
                        &l.phase,
                        |i| l.amplitude[i] >= a_min && l.amplitude[i] >= m_min * l.mean[i],
                        256,
                    ),
                };
                if let Some(t) = lut {
                    t.apply(&mut l.phase);
                    let slot = match ax.axis {
                        FringeAxis::X => 0,
                        FringeAxis::Y => 1,
                    };
                    out.phase_luts[slot] = Some(t);
                }
            }
            if self.white.is_none() {
                for l in &ax.levels {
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
            let coded = ax.code.is_some() && !ax.levels.is_empty();
            self.raw
                .par_chunks_mut(chunk)
                .zip(self.fail.par_chunks_mut(chunk))
                .zip(self.cell.par_chunks_mut(chunk))
                .enumerate()
                .for_each(|(ci, ((raw, fail), cell))| {
                    let s = ci * chunk;
                    for (k, ((r, f), j)) in raw
                        .iter_mut()
                        .zip(fail.iter_mut())
                        .zip(cell.iter_mut())
                        .enumerate()
                    {
                        let (v, cj, code) =
                            first_pixel(ax_ref, &cfg, s + k, images, &code_images, refs);
                        *r = v;
                        *j = cj;
                        *f = code;
                    }
                });
            let mut st = DecodeStats::default();
            if let (Some((_, table)), Some(l0)) = (&ax.code, ax.levels.first()) {
                let t0 = l0.group.period;
                if matches!(ax.method, UnwrapMethod::GrayCode { aligned: true })
                    && cfg.spatial_order
                {
                    st.order_fixed = spatial_orders(
                        &self.raw,
                        &self.fail,
                        &mut self.cell,
                        w,
                        h,
                        table,
                        t0,
                        &mut self.tmp,
                    );
                    std::mem::swap(&mut self.raw, &mut self.tmp);
                }
            }
            let edges = match &ax.code {
                Some((_, table)) => Some(edge_check(
                    &self.raw,
                    &mut self.fail,
                    &self.cell,
                    w,
                    h,
                    table,
                    ax.levels.first().map(|l| l.group.period),
                )),
                None => None,
            };
            if coded {
                let ax_ref = &*ax;
                self.raw
                    .par_chunks_mut(chunk)
                    .zip(self.fail.par_chunks_mut(chunk))
                    .enumerate()
                    .for_each(|(ci, (raw, fail))| {
                        let s = ci * chunk;
                        for (k, (r, f)) in raw.iter_mut().zip(fail.iter_mut()).enumerate() {
                            if *f == OK {
                                let (v, code) = refine_pixel(ax_ref, &cfg, s + k, *r);
                                *r = v;
                                *f = code;
                            }
                        }
                    });
            }
            for (f, r) in self.fail.iter().zip(self.raw.iter_mut()) {
                // pixels a check failed after the first pass (code edges) still hold a value
                if *f != OK {
                    *r = f32::NAN;
                }
                match *f {
                    OK => st.decoded += 1,
                    LOW_MODULATION => st.low_modulation += 1,
                    SATURATED => st.saturated += 1,
                    LOW_CONTRAST => st.low_contrast += 1,
                    UNRELIABLE => st.unreliable_code += 1,
                    _ => st.inconsistent += 1,
                }
            }
            if let Some(e) = &edges {
                st.code_edges = e.edges;
                st.code_edges_mismatched = e.mismatched;
                st.code_edges_displaced = e.displaced;
                st.code_jumps = e.jumps;
            }
            if cfg.manifest_check != ManifestCheck::Off {
                if let Some(wn) = judge(ax, &st, edges.as_ref(), cfg.max_disagreement) {
                    let fail = match cfg.manifest_check {
                        ManifestCheck::Fail => true,
                        ManifestCheck::Auto => {
                            judge(ax, &st, edges.as_ref(), cfg.fail_disagreement).is_some()
                        }
                        _ => false,
                    };
                    if fail {
                        return Err(PhaseError::Manifest(wn.message));
                    }
                    out.warnings.push(wn);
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

/// Results of the code-edge check.
#[derive(Clone, Copy, Debug, Default)]
struct EdgeReport {
    edges: usize,
    mismatched: usize,
    /// mismatched pairs with both coordinates off the edge
    displaced: usize,
    jumps: usize,
    /// mismatched pairs whose coordinates both sit about half a cell from the edge
    half: usize,
    /// mismatched pairs whose coordinates both sit about a whole cell from the edge
    reversed: usize,
    /// edge pairs along the image direction in which the phase changes most (an x code's
    /// transitions lie along the x phase's gradient unless the axes are swapped)
    along_phase: usize,
}

/// The pixel-share limit relative to the code-edge one: a right manifest leaves almost no
/// pixel inconsistent, so a fifth of them (with the default 0.3) already means a wrong one
/// (and 40 % fails the frame under [`ManifestCheck::Auto`]).
const PIXEL_SHARE: f32 = 2.0 / 3.0;

/// Whether the decode of one axis describes its capture; `None` when it does.
fn judge(
    ax: &AxisDecoder,
    st: &DecodeStats,
    edges: Option<&EdgeReport>,
    limit: f32,
) -> Option<ManifestWarning> {
    let name = axis_name(ax.axis);
    let nary = match &ax.code {
        Some((_, t)) if t.group.levels > 2 => {
            "; with an N-ary code also its `levels` (digits read with another number of levels)"
        }
        _ => "",
    };
    let warn = |share: f32, checked: usize, likely: &'static str, what: String| ManifestWarning {
        axis: ax.axis,
        share,
        checked,
        likely,
        message: format!(
            "the {name} decode disagrees with the manifest at {:.0} % of {checked} {what}; \
             likely cause: {likely}{nary} (the capture is not what the manifest describes; \
             decoding it would give wrong coordinates)",
            100.0 * share
        ),
    };
    if let Some(e) = edges {
        let transitions = e.edges + e.jumps;
        if transitions >= 100 && e.jumps as f32 > limit * transitions as f32 {
            return Some(warn(
                e.jumps as f32 / transitions as f32,
                transitions,
                "the gray_code `bit_order`, `code` (reflected or binary), `levels`, `polarity` \
                 or `inverse` layout",
                format!(
                    "code transitions: neighbouring pixels decode to cells that are not \
                     neighbours ({name} gray_code)"
                ),
            ));
        }
        if !ax.levels.is_empty() && e.edges >= 100 && e.displaced as f32 > limit * e.edges as f32 {
            let share = e.displaced as f32 / e.edges as f32;
            let (likely, how) = if 2 * e.along_phase < e.edges {
                (
                    "the `axis` of the gray_code or phase_shift groups (swapped?)",
                    "the code changes across the fringes' direction, not along the phase",
                )
            } else if 2 * e.half >= e.displaced {
                (
                    "the gray_code `offset` (a shifted Gray code has offset −cell_width/2) or \
                     the phase_shift `phase_offset` (off by π)",
                    "the code edges sit half a cell from where the phase puts them",
                )
            } else if 2 * e.reversed >= e.displaced {
                (
                    "the phase_shift `sign` (or the direction of its `shifts`): the phase runs \
                     against the code",
                    "the phase runs from the far side of each cell",
                )
            } else {
                (
                    "the gray_code `cell_width` against the `period`, the `axis` of the groups, \
                     or the image order",
                    "the code edges are not where the phase puts them",
                )
            };
            return Some(warn(
                share,
                e.edges,
                likely,
                format!("code edges ({how}; {name} gray_code against the {name} phase)"),
            ));
        }
    }
    let modulated = st.decoded + st.inconsistent;
    if !ax.levels.is_empty()
        && modulated >= 500
        && st.inconsistent as f32 > PIXEL_SHARE * limit * modulated as f32
    {
        let likely = match (&ax.code, ax.method) {
            (Some(_), _) => {
                "the gray_code `offset`, `cell_width` or `bit_order`, or the phase_shift \
                 `period`, `phase_offset` or `sign`"
            }
            (None, UnwrapMethod::Heterodyne) | (None, UnwrapMethod::NumberTheoretic) => {
                "the phase_shift `period`s (each group's, in the images' order), the shifts' \
                 direction (`sign`) or the `unwrap` method"
            }
            _ => "the phase_shift `period`s, their image order or the shifts' direction (`sign`)",
        };
        return Some(warn(
            st.inconsistent as f32 / modulated as f32,
            modulated,
            likely,
            "modulated pixels (the levels or the code and the phase disagree)".to_string(),
        ));
    }
    None
}

/// Whether a phase level's `NaN` at pixel `i` comes from a clipped sample.
#[inline]
fn clipped<T: Sample>(l: &Level, images: &[&[T]], i: usize, saturation: f32) -> bool {
    images[l.offset..l.offset + l.group.steps]
        .iter()
        .any(|img| img[i].to_f32() >= saturation)
}

/// The first pass of pixel `i` along one axis: the absolute phase (the coarsest level's for
/// a code with phases, the finest otherwise; the coordinate for a code alone), the decoded
/// cell (or −1), and the failure code.
#[inline]
fn first_pixel<T: Sample>(
    ax: &AxisDecoder,
    cfg: &DecodeConfig,
    i: usize,
    images: &[&[T]],
    code_images: &[&[T]],
    refs: Option<(&[T], &[T])>,
) -> (f32, i32, u8) {
    for l in &ax.levels {
        let (p, a, m) = (l.phase[i], l.amplitude[i], l.mean[i]);
        if !p.is_finite() {
            let code = if clipped(l, images, i, cfg.saturation) {
                SATURATED
            } else {
                LOW_MODULATION
            };
            return (f32::NAN, -1, code);
        }
        if a < cfg.min_amplitude || a < cfg.min_modulation * m {
            return (f32::NAN, -1, LOW_MODULATION);
        }
    }
    let mut threshold = 0.0;
    let mut span = 0.0;
    if let Some((wh, bl)) = refs {
        let (wv, bv) = (wh[i].to_f32(), bl[i].to_f32());
        if wv - bv < cfg.min_contrast {
            return (f32::NAN, -1, LOW_CONTRAST);
        }
        threshold = 0.5 * (wv + bv);
        span = wv - bv;
    }
    let mut abs;
    match (&ax.code, ax.method) {
        (Some((_, table)), method) => {
            let from = table.group.threshold_from;
            if from != ThresholdSource::References {
                let Some(l) = ax.threshold_level.as_ref().or(ax.levels.first()) else {
                    return (f32::NAN, -1, INCONSISTENT);
                };
                if !l.phase[i].is_finite() {
                    return (f32::NAN, -1, LOW_MODULATION);
                }
                if from == ThresholdSource::PhaseEnvelope && 2.0 * l.amplitude[i] < cfg.min_contrast
                {
                    return (f32::NAN, -1, LOW_CONTRAST);
                }
                threshold = l.mean[i];
                span = 2.0 * l.amplitude[i];
            }
            let thr = table.group.threshold.map(|t| t as f32).unwrap_or(threshold);
            let r = table.read(|k| code_images[k][i].to_f32(), thr, span);
            let (j, reliability) = table.cell(&r);
            if reliability < cfg.min_code_contrast {
                return (f32::NAN, -1, UNRELIABLE);
            }
            match (method, ax.levels.first()) {
                (UnwrapMethod::GrayCode { aligned }, Some(l)) => {
                    let f = (l.phase[i] / TWO_PI).rem_euclid(1.0);
                    let f = if f >= 1.0 { 0.0 } else { f };
                    let order = table.fringe_order(j, f, l.group.period, aligned);
                    if !aligned {
                        let c = (order as f64 + f as f64) * l.group.period;
                        if !table.consistent(j, c, l.group.period) {
                            return (f32::NAN, j as i32, INCONSISTENT);
                        }
                    }
                    abs = TWO_PI * (order as f32 + f);
                    return (abs, j as i32, OK);
                }
                _ => {
                    // a code alone: the cell centre is the coordinate
                    let c = table.cell_centre(j);
                    if c > ax.extent as f64 {
                        return (f32::NAN, j as i32, INCONSISTENT);
                    }
                    return (c as f32, j as i32, OK);
                }
            }
        }
        (None, UnwrapMethod::Heterodyne) => {
            let Some(het) = &ax.heterodyne else {
                return (f32::NAN, -1, INCONSISTENT);
            };
            match heterodyne_pixel(ax, het, cfg, i) {
                Some(v) => abs = v,
                None => return (f32::NAN, -1, INCONSISTENT),
            }
        }
        (None, UnwrapMethod::NumberTheoretic) => match search_pixel(ax, cfg, i) {
            Some(v) => abs = v,
            None => return (f32::NAN, -1, INCONSISTENT),
        },
        (None, _) => {
            let Some(l) = ax.levels.first() else {
                return (f32::NAN, -1, INCONSISTENT);
            };
            abs = single_period(l.phase[i], ax.lower);
            for w in ax.levels.windows(2) {
                let ratio = (w[0].group.period / w[1].group.period) as f32;
                let (fine, residual) = step(abs, ratio, w[1].phase[i]);
                if residual.abs() > cfg.max_residual {
                    return (f32::NAN, -1, INCONSISTENT);
                }
                abs = fine;
            }
        }
    }
    if let Some(l) = ax.levels.last() {
        let c = abs as f64 * l.group.period / std::f64::consts::TAU;
        if !(-1.0..=ax.extent as f64).contains(&c) {
            return (f32::NAN, -1, INCONSISTENT);
        }
    }
    (abs, -1, OK)
}

/// Heterodyne unwrapping of pixel `i`: the finest level's absolute phase, `None` when a level
/// disagrees.
#[inline]
fn heterodyne_pixel(
    ax: &AxisDecoder,
    het: &Heterodyne,
    cfg: &DecodeConfig,
    i: usize,
) -> Option<f32> {
    let m = ax.levels.len();
    // beat phases, fine to coarse: tri[ℓ][k] for ℓ + k < m (at most 8 levels)
    let mut tri = [[0f32; 8]; 8];
    for (t, l) in tri[0].iter_mut().zip(ax.levels.iter().rev()) {
        *t = l.phase[i];
    }
    for l in 1..m {
        for k in 0..m - l {
            tri[l][k] = tri[l - 1][k] - tri[l - 1][k + 1];
        }
    }
    let mut abs = single_period(tri[m - 1][0], het.lower);
    for l in (1..m).rev() {
        let ratio = (het.rows[l - 1][0] / het.rows[l][0]) as f32;
        let (fine, residual) = step(abs, ratio, tri[l - 1][0]);
        if residual.abs() > cfg.max_residual {
            return None;
        }
        abs = fine;
    }
    Some(abs)
}

/// Number-theoretic (exhaustive) unwrapping of pixel `i`: the order of the finest level on
/// which every level agrees best; `None` when even the best disagrees.
#[inline]
fn search_pixel(ax: &AxisDecoder, cfg: &DecodeConfig, i: usize) -> Option<f32> {
    let fine = ax.levels.last()?;
    let tf = fine.group.period;
    let f = (fine.phase[i] / TWO_PI).rem_euclid(1.0) as f64;
    let n_max = (ax.extent as f64 / tf).ceil() as i64 + 1;
    let mut best = (f32::INFINITY, 0i64, f32::INFINITY);
    for n in -1..=n_max {
        let c = (n as f64 + f) * tf;
        if !(-1.0..ax.extent as f64 - 1.0).contains(&c) {
            continue;
        }
        let (mut e2, mut worst) = (0f32, 0f32);
        for l in &ax.levels[..ax.levels.len() - 1] {
            let d = (std::f64::consts::TAU * c / l.group.period) as f32 - l.phase[i];
            let d = (d + PI).rem_euclid(TWO_PI) - PI;
            e2 += d * d;
            worst = worst.max(d.abs());
        }
        if e2 < best.0 {
            best = (e2, n, worst);
        }
    }
    if best.2 > cfg.max_residual {
        return None;
    }
    Some(TWO_PI * (best.1 as f32 + f as f32))
}

/// The finer levels of a Gray-coded pixel from its coarsest absolute phase `abs`.
#[inline]
fn refine_pixel(ax: &AxisDecoder, cfg: &DecodeConfig, i: usize, mut abs: f32) -> (f32, u8) {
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

/// The spatial order check (cell = period `t0`): every decoded pixel within `W/8` of an edge
/// of its cell takes the order continuous with the nearest decoded pixel away from the edges
/// (along its row or column, [`SEARCH`] pixels or more, not across undecoded pixels), when that
/// pixel's coordinate is within `T/4` of the result. Writes the coarse absolute phases to
/// `out`, updates the cells of changed pixels and returns how many changed.
#[allow(clippy::too_many_arguments)]
fn spatial_orders(
    raw: &[f32],
    fail: &[u8],
    cell: &mut [i32],
    w: usize,
    h: usize,
    table: &CodeTable,
    t0: f64,
    out: &mut [f32],
) -> usize {
    let wc = table.group.cell_width;
    let k = t0 / std::f64::consts::TAU;
    let coord = |i: usize| raw[i] as f64 * k;
    let safe = |i: usize, cell: &[i32]| {
        if fail[i] != OK || cell[i] < 0 {
            return false;
        }
        let c = coord(i);
        let j = cell[i] as u32;
        let (l, r) = (table.cell_start(j), table.cell_start(j + 1));
        c - l >= wc / 8.0 && r - c >= wc / 8.0
    };
    let cells: &[i32] = cell;
    let spacing = sampling(raw, fail, cells, w, h, k);
    // steps to leave the unsafe band (W/8 each side of an edge) with a margin
    let steps = spacing.map(|sp| {
        let need = if sp > 0.0 {
            (1.5 * wc / 8.0 / sp).ceil()
        } else {
            f64::INFINITY
        };
        need.clamp(SEARCH as f64, 4.0 * SEARCH as f64) as usize
    });
    let changes: Vec<(usize, f32, i32)> = (0..h)
        .into_par_iter()
        .flat_map_iter(|y| {
            let mut ch = Vec::new();
            for x in 0..w {
                let i = y * w + x;
                if fail[i] != OK || safe(i, cells) {
                    continue;
                }
                let f = (raw[i] / TWO_PI).rem_euclid(1.0) as f64;
                let f = if f >= 1.0 { 0.0 } else { f };
                let mut found: [(usize, usize, usize); 4] = [(usize::MAX, 0, 0); 4];
                for (d, (dx, dy)) in [(1isize, 0isize), (-1, 0), (0, 1), (0, -1)]
                    .into_iter()
                    .enumerate()
                {
                    let (mut xx, mut yy) = (x as isize, y as isize);
                    for step in 1..=steps[d / 2] {
                        xx += dx;
                        yy += dy;
                        if xx < 0 || yy < 0 || xx >= w as isize || yy >= h as isize {
                            break;
                        }
                        let j = yy as usize * w + xx as usize;
                        if fail[j] != OK {
                            break;
                        }
                        if safe(j, cells) {
                            found[d] = (step, j, d / 2);
                            break;
                        }
                    }
                }
                found.sort_unstable();
                // the votes of the pixels found (nearest first) that are continuous with this
                // one; its own order stands when any of them agrees (a vote from across a
                // depth edge must not move a right pixel)
                let own = (raw[i] as f64 / std::f64::consts::TAU - f).round();
                let mut first = None;
                let mut agrees = false;
                for &(dist, j, dir) in &found {
                    if dist == usize::MAX {
                        break;
                    }
                    let cs = coord(j);
                    let n = (cs / t0 - f).round();
                    let c = (n + f) * t0;
                    // continuous: no further than the camera's sampling allows (twice the
                    // median step per pixel, plus one projector pixel), and within T/4
                    let reach = (2.0 * spacing[dir] * dist as f64 + 1.0).min(t0 / 4.0);
                    if (c - cs).abs() <= reach {
                        agrees |= n == own;
                        first = first.or(Some((n, c)));
                    }
                }
                if let (Some((n, c)), false) = (first, agrees) {
                    let v = (std::f64::consts::TAU * (n + f)) as f32;
                    ch.push((i, v, table.group.cell_of(c) as i32));
                }
            }
            ch
        })
        .collect();
    out.copy_from_slice(raw);
    for &(i, v, j) in &changes {
        out[i] = v;
        cell[i] = j;
    }
    changes.len()
}

/// The camera's sampling of the projector coordinate along rows and along columns: the median
/// step (projector pixels) between decoded neighbours in one cell (`k` turns `raw` into
/// projector pixels).
fn sampling(raw: &[f32], fail: &[u8], cell: &[i32], w: usize, h: usize, k: f64) -> [f64; 2] {
    let mut spacing = [0.0f64; 2];
    for (d, step) in [(0usize, 1usize), (1, w)] {
        let mut v: Vec<f32> = Vec::new();
        for i in (0..w * h).step_by(3) {
            let j = i + step;
            if j >= w * h || (d == 0 && (i + 1) % w == 0) {
                continue;
            }
            if fail[i] == OK && fail[j] == OK && cell[i] == cell[j] {
                v.push((raw[j] - raw[i]).abs());
            }
        }
        if !v.is_empty() {
            let m = v.len() / 2;
            let (_, med, _) = v.select_nth_unstable_by(m, f32::total_cmp);
            spacing[d] = *med as f64 * k;
        }
    }
    spacing
}

/// The code-edge check: marks pixels whose coordinate is more than a quarter cell from the
/// code edge they sit at as inconsistent, and counts the transitions.
fn edge_check(
    raw: &[f32],
    fail: &mut [u8],
    cell: &[i32],
    w: usize,
    h: usize,
    table: &CodeTable,
    period: Option<f64>,
) -> EdgeReport {
    let wc = table.group.cell_width;
    let k = period.map(|t| t / std::f64::consts::TAU);
    let mut rep = EdgeReport::default();
    let spacing = match k {
        Some(k) => sampling(raw, fail, cell, w, h, k),
        None => [0.0; 2],
    };
    let mut bad = Vec::new();
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if fail[i] != OK {
                continue;
            }
            for (d, j) in [
                (0usize, (x + 1 < w).then_some(i + 1)),
                (1, (y + 1 < h).then_some(i + w)),
            ] {
                let Some(j) = j else { continue };
                if fail[j] != OK || cell[i] == cell[j] || cell[i] < 0 || cell[j] < 0 {
                    continue;
                }
                if (cell[i] - cell[j]).abs() > 1 {
                    rep.jumps += 1;
                    continue;
                }
                rep.edges += 1;
                let Some(k) = k else { continue };
                let main = usize::from(spacing[1] > spacing[0]);
                rep.along_phase += usize::from(d == main);
                let tol = 0.25f64.max(spacing[d] / wc);
                let (lo, hi) = if cell[i] < cell[j] { (i, j) } else { (j, i) };
                let e = table.cell_start(cell[hi] as u32);
                let d_lo = (e - raw[lo] as f64 * k) / wc;
                let d_hi = (raw[hi] as f64 * k - e) / wc;
                let (ok_lo, ok_hi) = (d_lo.abs() <= tol, d_hi.abs() <= tol);
                if ok_lo && ok_hi {
                    continue;
                }
                rep.mismatched += 1;
                rep.displaced += usize::from(!ok_lo && !ok_hi);
                let around = |d: f64, m: f64| (d - m).abs() < 0.25;
                if around(d_lo, 0.5) && around(d_hi, 0.5) {
                    rep.half += 1;
                } else if around(d_lo, 1.0) && around(d_hi, 1.0) {
                    rep.reversed += 1;
                }
                if !ok_lo {
                    bad.push(lo);
                }
                if !ok_hi {
                    bad.push(hi);
                }
            }
        }
    }
    for i in bad {
        fail[i] = INCONSISTENT;
    }
    rep
}

#[cfg(test)]
mod tests {
    use super::*;
    use fringecast_core::{GrayCodeGroup, InverseLayout, Polarity};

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
        check_with(set, tol, DecodeConfig::default());
    }

    fn check_with(set: &PatternSet, tol: f32, cfg: DecodeConfig) {
        let (w, h) = (160, 90);
        let map = |x: usize, y: usize| (x as f64 * 11.9 + 3.0, y as f64 * 11.9 + 1.0);
        let imgs = render(set, w, h, map);
        let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
        let mut d = Decoder::new(set, w, h, cfg).unwrap();
        let mut out = Correspondence::default();
        d.decode(&refs, &mut out).unwrap();
        assert!(out.warnings.is_empty(), "{:?}", out.warnings);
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
            projector_pixels: Default::default(),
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
            projector_pixels: Default::default(),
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
            projector_pixels: Default::default(),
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
            projector_pixels: Default::default(),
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
            projector_pixels: Default::default(),
            groups: vec![gray(FringeAxis::X, 5, 100.0), ps(FringeAxis::X, 60.0, 3)],
        };
        let e = set.validate().unwrap_err().to_string();
        assert!(e.contains("cell is 100 px") && e.contains("60"), "{e}");
        let set = PatternSet {
            projector_width: 1920,
            projector_height: 1080,
            projector_pixels: Default::default(),
            groups: vec![gray(FringeAxis::X, 4, 100.0), ps(FringeAxis::X, 100.0, 3)],
        };
        let e = set.validate().unwrap_err().to_string();
        assert!(e.contains("1600 px") && e.contains("1920"), "{e}");
    }

    // ---- new kinds, wrong manifests, independent decodes ----

    const PW: usize = 1140;
    const PH: usize = 912;

    /// A finer camera: `u = 3.3 x + 5`, `v = 2.9 y + 4` over 320 × 300 pixels.
    fn fine_map(x: usize, y: usize) -> (f64, f64) {
        (x as f64 * 3.3 + 5.0, y as f64 * 2.9 + 4.0)
    }

    fn set(groups: Vec<PatternGroup>) -> PatternSet {
        PatternSet {
            projector_width: PW,
            projector_height: PH,
            projector_pixels: Default::default(),
            groups,
        }
    }

    fn decode_as(
        shown: &PatternSet,
        described: &PatternSet,
        cfg: DecodeConfig,
    ) -> Result<Correspondence, PhaseError> {
        let (w, h) = (320, 300);
        let imgs = render(shown, w, h, fine_map);
        let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
        let mut d = Decoder::new(described, w, h, cfg)?;
        let mut out = Correspondence::default();
        d.decode(&refs, &mut out)?;
        Ok(out)
    }

    /// Decoded share and worst error (px) against the true coordinate along x.
    fn score_x(out: &Correspondence) -> (f64, f64) {
        let (w, h) = (320, 300);
        let x = out.x.as_ref().unwrap();
        let (mut n, mut worst) = (0usize, 0f64);
        for yy in 0..h {
            for xx in 0..w {
                let v = x[yy * w + xx];
                if v.is_finite() {
                    n += 1;
                    worst = worst.max((v as f64 - fine_map(xx, yy).0).abs());
                }
            }
        }
        (n as f64 / (w * h) as f64, worst)
    }

    fn psg(t: f64, n: usize) -> PhaseShiftGroup {
        PhaseShiftGroup::new(FringeAxis::X, t, n)
    }

    fn gc(bits: usize, cell: f64) -> GrayCodeGroup {
        GrayCodeGroup::new(FringeAxis::X, bits, cell)
    }

    fn industrial(code: GrayCodeGroup, phase: PhaseShiftGroup) -> PatternSet {
        set(vec![
            PatternGroup::GrayCode(code),
            PatternGroup::PhaseShift(phase),
            PatternGroup::White,
            PatternGroup::Black,
        ])
    }

    /// The message of `ManifestCheck::Fail` (the check at the warning share).
    fn warn_of(shown: &PatternSet, described: &PatternSet) -> String {
        let cfg = DecodeConfig {
            manifest_check: ManifestCheck::Fail,
            ..DecodeConfig::default()
        };
        match decode_as(shown, described, cfg) {
            Err(PhaseError::Manifest(m)) => {
                eprintln!("{m}");
                m
            }
            Err(e) => panic!("expected a manifest error, got {e}"),
            Ok(out) => panic!(
                "a wrong manifest decoded without complaint: {:?}, {:?}",
                out.stats[0],
                score_x(&out)
            ),
        }
    }

    #[test]
    fn new_kinds_decode_without_warnings() {
        let cases: Vec<(&str, PatternSet)> = vec![
            (
                "shifted Gray code (offset −T/2)",
                industrial(
                    GrayCodeGroup {
                        offset: -18.0,
                        ..gc(6, 36.0)
                    },
                    psg(36.0, 3),
                ),
            ),
            (
                "complementary Gray code (one more bit, cell T/2)",
                industrial(gc(7, 18.0), psg(36.0, 4)),
            ),
            (
                "Gray code thresholded by the phase mean",
                set(vec![
                    PatternGroup::PhaseShift(psg(36.0, 4)),
                    PatternGroup::GrayCode(GrayCodeGroup {
                        inverse: InverseLayout::None,
                        threshold_from: ThresholdSource::PhaseMean,
                        ..gc(5, 36.0)
                    }),
                ]),
            ),
            (
                "Gray code thresholded by I′ ± I″",
                set(vec![
                    PatternGroup::PhaseShift(psg(36.0, 3)),
                    PatternGroup::GrayCode(GrayCodeGroup {
                        inverse: InverseLayout::None,
                        threshold_from: ThresholdSource::PhaseEnvelope,
                        ..gc(6, 18.0)
                    }),
                ]),
            ),
            (
                "three-frequency heterodyne (fringe counts 32, 28, 25)",
                set(vec![
                    PatternGroup::PhaseShift(psg(1140.0 / 32.0, 4)),
                    PatternGroup::PhaseShift(psg(1140.0 / 28.0, 4)),
                    PatternGroup::PhaseShift(psg(1140.0 / 25.0, 4)),
                ]),
            ),
            (
                "number-theoretic search",
                set(vec![
                    PatternGroup::PhaseShift(PhaseShiftGroup {
                        unwrap: Some(fringecast_core::TemporalUnwrap::NumberTheoretic),
                        ..psg(1140.0 / 32.0, 4)
                    }),
                    PatternGroup::PhaseShift(psg(1140.0 / 27.0, 4)),
                    PatternGroup::PhaseShift(psg(1140.0 / 23.0, 4)),
                ]),
            ),
        ];
        for (name, s) in cases {
            let out = decode_as(&s, &s, DecodeConfig::default())
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let (share, worst) = score_x(&out);
            eprintln!(
                "{name}: {:?}, decoded {share:.3}, worst {worst:.3} px",
                out.stats[0]
            );
            assert!(out.warnings.is_empty(), "{name}");
            assert!(share > 0.97, "{name}: decoded {share}");
            assert!(worst < 0.6, "{name}: worst error {worst} px");
        }
    }

    #[test]
    fn wrong_manifests_warn_or_fail_naming_the_field() {
        let base = industrial(gc(6, 36.0), psg(36.0, 3));
        // a shifted Gray code described without its offset
        let shifted = industrial(
            GrayCodeGroup {
                offset: -18.0,
                ..gc(6, 36.0)
            },
            psg(36.0, 3),
        );
        let m = warn_of(&shifted, &base);
        assert!(m.contains("`offset`") && m.contains("half a cell"), "{m}");
        // the phase off by π
        let pi = industrial(
            gc(6, 36.0),
            PhaseShiftGroup {
                phase_offset: std::f64::consts::PI,
                ..psg(36.0, 3)
            },
        );
        let m = warn_of(&pi, &base);
        assert!(m.contains("`phase_offset`"), "{m}");
        // fringes whose phase falls with the coordinate, described as rising
        let mut falling = psg(36.0, 3);
        for d in &mut falling.shifts {
            *d = -*d;
        }
        // (the images show cos(−2πc/T + δ_k) = cos(2πc/T − δ_k); the manifest says +δ_k)
        let fall = industrial(gc(6, 36.0), falling);
        let m = warn_of(&fall, &base);
        assert!(m.contains("`sign`"), "{m}");
        // the bits in the other order
        let lsb = industrial(
            GrayCodeGroup {
                bit_order: fringecast_core::BitOrder::LsbFirst,
                ..gc(6, 36.0)
            },
            psg(36.0, 3),
        );
        let m = warn_of(&lsb, &base);
        assert!(m.contains("`bit_order`"), "{m}");
        // the code shown along y, described along x
        let swap_shown = industrial(GrayCodeGroup::new(FringeAxis::Y, 6, 36.0), psg(36.0, 3));
        let m = warn_of(&swap_shown, &base);
        assert!(m.contains("`axis`") && m.contains("swapped"), "{m}");
        // a complementary code whose offset is wrong by half a cell
        let comp = industrial(gc(7, 18.0), psg(36.0, 4));
        let comp_shifted = industrial(
            GrayCodeGroup {
                offset: -9.0,
                ..gc(7, 18.0)
            },
            psg(36.0, 4),
        );
        let m = warn_of(&comp_shifted, &comp);
        assert!(m.contains("`offset`"), "{m}");
        // the default (`Auto`): a manifest that describes another capture (every code edge
        // off) fails; the complementary code's wrong offset leaves a quarter of the pixels
        // inconsistent, below the failure share: it warns, masks them, and the rest is right
        assert_eq!(DecodeConfig::default().manifest_check, ManifestCheck::Auto);
        for (what, shown) in [("shifted", &shifted), ("π", &pi), ("lsb", &lsb)] {
            match decode_as(shown, &base, DecodeConfig::default()) {
                Err(PhaseError::Manifest(m)) => assert!(m.contains("likely cause"), "{what}"),
                other => panic!("{what}: expected a manifest failure, got {other:?}"),
            }
        }
        let out = decode_as(&comp_shifted, &comp, DecodeConfig::default()).unwrap();
        assert_eq!(out.warnings.len(), 1);
        assert!(out.warnings[0].likely.contains("`offset`"));
        let share = out.warnings[0].share;
        assert!(
            share > PIXEL_SHARE * MAX_DISAGREEMENT && share <= PIXEL_SHARE * FAIL_DISAGREEMENT,
            "{share}"
        );
        let (decoded, worst) = score_x(&out);
        assert!(
            decoded > 0.5 && worst < 0.6,
            "{decoded} decoded, worst {worst} px"
        );
        // heterodyne periods given in the wrong order
        let het = |a: f64, b: f64, c: f64| {
            set(vec![
                PatternGroup::PhaseShift(psg(1140.0 / a, 4)),
                PatternGroup::PhaseShift(psg(1140.0 / b, 4)),
                PatternGroup::PhaseShift(psg(1140.0 / c, 4)),
            ])
        };
        // multi-frequency mistakes: never a silent wrong answer (a warning, or decoded pixels
        // that are right and the rest masked)
        let cfg = DecodeConfig {
            manifest_check: ManifestCheck::Warn,
            ..DecodeConfig::default()
        };
        let flipped = {
            let mut s = het(32.0, 28.0, 25.0);
            if let PatternGroup::PhaseShift(g) = &mut s.groups[2] {
                for d in &mut g.shifts {
                    *d = -*d;
                }
            }
            s
        };
        let mut warned = 0;
        for (what, described) in [
            ("two periods swapped", het(28.0, 32.0, 25.0)),
            ("every period off by one fringe", het(33.0, 29.0, 26.0)),
            ("one group's shifts the wrong way", flipped),
        ] {
            let out = decode_as(&het(32.0, 28.0, 25.0), &described, cfg.clone()).unwrap();
            let (share, worst) = score_x(&out);
            eprintln!(
                "heterodyne, {what}: decoded {share:.2}, worst {worst:.3} px, {:?}",
                out.warnings.iter().map(|w| w.likely).collect::<Vec<_>>()
            );
            if !out.warnings.is_empty() {
                warned += 1;
                assert!(out.warnings[0].message.contains("`period`"), "{what}");
            } else {
                assert!(worst < 0.6, "{what}: a silent wrong answer ({worst} px)");
            }
        }
        assert!(warned >= 1);
        // with Warn the same decode goes on and records the warning
        let cfg = DecodeConfig {
            manifest_check: ManifestCheck::Warn,
            ..DecodeConfig::default()
        };
        let out = decode_as(&shifted, &base, cfg).unwrap();
        assert_eq!(out.warnings.len(), 1);
        assert!(out.warnings[0].likely.contains("offset"));
    }

    /// N-ary (multi-level) Gray codes: 3 and 4 levels, cell = period and cell = T/2, digits
    /// read against the references or `I′ ± I″`; then each wrong description warns (or fails)
    /// naming the field.
    #[test]
    fn nary_codes_decode_and_wrong_descriptions_are_named() {
        let nary = |levels: usize, digits: usize, cell: f64| {
            GrayCodeGroup::nary(FringeAxis::X, levels, digits, cell)
        };
        let cases: Vec<(&str, PatternSet)> = vec![
            (
                "3 levels, 4 digits, cell = T",
                industrial(nary(3, 4, 36.0), psg(36.0, 3)),
            ),
            (
                "4 levels, 3 digits, cell = T/2",
                industrial(nary(4, 3, 18.0), psg(36.0, 4)),
            ),
            (
                "3 levels, shifted (offset −T/2)",
                industrial(
                    GrayCodeGroup {
                        offset: -18.0,
                        ..nary(3, 4, 36.0)
                    },
                    psg(36.0, 3),
                ),
            ),
            (
                "4 levels thresholded by I′ ± I″",
                set(vec![
                    PatternGroup::PhaseShift(psg(36.0, 3)),
                    PatternGroup::GrayCode(GrayCodeGroup {
                        threshold_from: ThresholdSource::PhaseEnvelope,
                        ..nary(4, 3, 36.0)
                    }),
                ]),
            ),
            (
                "5 levels alone (a code without phase)",
                set(vec![
                    PatternGroup::GrayCode(nary(5, 4, 4.0)),
                    PatternGroup::White,
                    PatternGroup::Black,
                ]),
            ),
        ];
        for (name, s) in cases {
            let out = decode_as(&s, &s, DecodeConfig::default())
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let (share, worst) = score_x(&out);
            eprintln!(
                "N-ary {name}: {:?}, decoded {share:.3}, worst {worst:.3} px",
                out.stats[0]
            );
            assert!(out.warnings.is_empty(), "{name}: {:?}", out.warnings);
            assert!(share > 0.97, "{name}: decoded {share}");
            // a code alone gives the centre of its 4 px cell (within 2 px); with a phase, the
            // phase's accuracy
            let bound = if name.contains("alone") { 2.1 } else { 0.6 };
            assert!(worst < bound, "{name}: worst error {worst} px");
        }
        let base = industrial(nary(3, 4, 36.0), psg(36.0, 3));
        // a shifted N-ary code described without its offset
        let shifted = industrial(
            GrayCodeGroup {
                offset: -18.0,
                ..nary(3, 4, 36.0)
            },
            psg(36.0, 3),
        );
        let m = warn_of(&shifted, &base);
        assert!(m.contains("`offset`") && m.contains("half a cell"), "{m}");
        // the digits in the other order
        let lsb = industrial(
            GrayCodeGroup {
                bit_order: fringecast_core::BitOrder::LsbFirst,
                ..nary(3, 4, 36.0)
            },
            psg(36.0, 3),
        );
        let m = warn_of(&lsb, &base);
        assert!(m.contains("`bit_order`"), "{m}");
        // 4 levels shown, 3 described (levels misread: the cells jump)
        let four = industrial(nary(4, 4, 36.0), psg(36.0, 3));
        let m = warn_of(&four, &base);
        assert!(m.contains("`levels`"), "{m}");
        // the phase off by π
        let pi = industrial(
            nary(3, 4, 36.0),
            PhaseShiftGroup {
                phase_offset: std::f64::consts::PI,
                ..psg(36.0, 3)
            },
        );
        let m = warn_of(&pi, &base);
        assert!(m.contains("`phase_offset`"), "{m}");
        // the default check fails the frame for a manifest describing another capture
        match decode_as(&shifted, &base, DecodeConfig::default()) {
            Err(PhaseError::Manifest(m)) => assert!(m.contains("likely cause")),
            other => panic!("expected a manifest failure, got {other:?}"),
        }
    }

    /// An independent decode of the common layouts, written from the textbook formulas in
    /// `f64` (no code shared with the decoder): N-step phase, complementary Gray code
    /// (Zhang et al.), three-frequency heterodyne.
    #[test]
    #[allow(clippy::needless_range_loop)]
    fn common_layouts_agree_with_an_independent_decode() {
        let (w, h) = (320, 300);
        let tau = std::f64::consts::TAU;
        let nstep = |imgs: &[Vec<u8>], i: usize| {
            let n = imgs.len();
            let (mut s, mut c) = (0.0, 0.0);
            for (k, im) in imgs.iter().enumerate() {
                let d = tau * (k as f64 - (n / 2) as f64) / n as f64;
                s += im[i] as f64 * d.sin();
                c += im[i] as f64 * d.cos();
            }
            (-s).atan2(c).rem_euclid(tau)
        };
        // N-step (4) + complementary Gray code: 6 bits of cell T plus one bit of cell T/2,
        // shown as the 7-bit code of cell T/2 with inverses
        let s = industrial(gc(7, 18.0), psg(36.0, 4));
        let imgs = render(&s, w, h, fine_map);
        let out = decode_as(&s, &s, DecodeConfig::default()).unwrap();
        let x = out.x.as_ref().unwrap();
        let (mut compared, mut worst) = (0, 0f64);
        for i in 0..w * h {
            let phi = nstep(&imgs[14..18], i);
            // Gray bits (interleaved with inverses), MSB first
            let mut g = 0u32;
            for b in 0..7 {
                if imgs[2 * b][i] > imgs[2 * b + 1][i] {
                    g |= 1 << (6 - b);
                }
            }
            let mut j = g;
            let mut sh = g >> 1;
            while sh != 0 {
                j ^= sh;
                sh >>= 1;
            }
            // k1 = ⌊j/2⌋ (the 6-bit code), k2 = ⌊(j + 1)/2⌋ (with the extra bit)
            let (k1, k2) = ((j / 2) as f64, j.div_ceil(2) as f64);
            let order = if phi <= tau / 4.0 {
                k2
            } else if phi >= 3.0 * tau / 4.0 {
                k2 - 1.0
            } else {
                k1
            };
            let c = (phi / tau + order) * 36.0;
            if x[i].is_finite() {
                compared += 1;
                worst = worst.max((x[i] as f64 - c).abs());
            }
        }
        eprintln!("complementary Gray code: {compared} px, worst {worst:.4} px");
        assert!(compared > w * h * 9 / 10);
        // the decoder's jump fix and median leave the phase itself alone
        assert!(worst < 0.05, "worst {worst}");
        // three-frequency heterodyne, 4 steps, fringe counts 32, 28, 25 (periods T1 < T2 < T3)
        let t = [1140.0 / 32.0, 1140.0 / 28.0, 1140.0 / 25.0];
        let s = set(t
            .iter()
            .map(|&p| PatternGroup::PhaseShift(psg(p, 4)))
            .collect());
        let imgs = render(&s, w, h, fine_map);
        let out = decode_as(&s, &s, DecodeConfig::default()).unwrap();
        let x = out.x.as_ref().unwrap();
        let (mut compared, mut worst) = (0, 0f64);
        for i in 0..w * h {
            let p: Vec<f64> = (0..3).map(|g| nstep(&imgs[4 * g..4 * g + 4], i)).collect();
            let t12 = t[0] * t[1] / (t[1] - t[0]);
            let t23 = t[1] * t[2] / (t[2] - t[1]);
            let t123 = t12 * t23 / (t23 - t12);
            let p12 = (p[0] - p[1]).rem_euclid(tau);
            let p23 = (p[1] - p[2]).rem_euclid(tau);
            let p123 = (p12 - p23).rem_euclid(tau);
            // the top beat covers the projector: its phase is absolute
            let k12 = ((p123 * t123 / t12 - p12) / tau).round();
            let a12 = p12 + tau * k12;
            let k1 = ((a12 * t12 / t[0] - p[0]) / tau).round();
            let c = (p[0] + tau * k1) * t[0] / tau;
            if x[i].is_finite() {
                compared += 1;
                worst = worst.max((x[i] as f64 - c).abs());
            }
        }
        eprintln!("heterodyne: {compared} px, worst {worst:.4} px");
        assert!(compared > w * h * 9 / 10);
        assert!(worst < 0.05, "worst {worst}");
    }
}
