//! Pattern sets: which fringe images a projector shows, in capture order.
//!
//! A phase-shift group of `N` images with period `T` (projector pixels) along an axis shows
//!
//! ```text
//! I_k(c) = ½ + ½ · cos(2π c / T + φ0 + δ_k),   k = 0 … N−1
//! ```
//!
//! where `c` is the projector coordinate along the axis (`u^p` for [`FringeAxis::X`], `v^p` for
//! [`FringeAxis::Y`]) in the pixel convention of the crate docs, and the shifts `δ_k` are equally
//! spaced by `2π/N`. The default three-step shifts are `δ = (−2π/3, 0, +2π/3)`. The wrapped
//! phase recovered from such a group is `φ = (2π c / T + φ0) mod 2π`, so the absolute phase
//! `Φ` gives back `c = (Φ − φ0) · T / (2π)`.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::error::CoreError;

/// The projector axis along which fringe intensity varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FringeAxis {
    /// Intensity varies with the projector column `u^p` (vertical stripes).
    X,
    /// Intensity varies with the projector row `v^p` (horizontal stripes).
    Y,
}

impl FringeAxis {
    /// The coordinate along this axis of a projector pixel `(u, v)`.
    #[inline]
    pub fn pick(self, u: f64, v: f64) -> f64 {
        match self {
            FringeAxis::X => u,
            FringeAxis::Y => v,
        }
    }

    /// Number of projector pixels along this axis.
    pub fn extent(self, width: usize, height: usize) -> usize {
        match self {
            FringeAxis::X => width,
            FringeAxis::Y => height,
        }
    }
}

/// How the projector's native pixels are laid out (manifest `projector_pixels`, calibration
/// `projector_pixels`).
///
/// A **diamond** (half-row) array, as on LightCrafter-class DMDs (the DLP LightCrafter 4500's
/// 912 × 1140), addresses its pixels by native `(column u, row v)` where the rows are at half
/// the column pitch and every odd row is offset by half a column. Patterns and manifests use
/// the native addressing (the images sent to the DMD); a calibration uses the **square frame**
/// of column-pitch units, in which a native coordinate is
///
/// ```text
/// x_s = u + ¼      (the mean of the even rows' 0 and the odd rows' +½ column offset)
/// y_s = v / 2      (native rows at half pitch)
/// ```
///
/// so the square frame of a `W × H` diamond array is `W × H/2` (912 × 570).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PixelGeometry {
    /// Square pixels on a regular grid: native coordinates are the square frame.
    #[default]
    Square,
    /// A diamond (half-row) array: native rows at half the column pitch, odd rows offset by
    /// half a column.
    Diamond,
}

impl PixelGeometry {
    /// Whether this is the default square grid.
    pub fn is_square(&self) -> bool {
        *self == PixelGeometry::Square
    }

    /// The name as written in a manifest or calibration.
    pub fn name(self) -> &'static str {
        match self {
            PixelGeometry::Square => "square",
            PixelGeometry::Diamond => "diamond",
        }
    }

    /// `(scale, shift)` of the native coordinate along `axis` into the square frame:
    /// `c_s = scale · c + shift`.
    #[inline]
    pub fn to_square(self, axis: FringeAxis) -> (f64, f64) {
        match (self, axis) {
            (PixelGeometry::Square, _) => (1.0, 0.0),
            (PixelGeometry::Diamond, FringeAxis::X) => (1.0, 0.25),
            (PixelGeometry::Diamond, FringeAxis::Y) => (0.5, 0.0),
        }
    }

    /// The square-frame size of a `width × height` native grid.
    pub fn square_size(self, width: usize, height: usize) -> (usize, usize) {
        match self {
            PixelGeometry::Square => (width, height),
            PixelGeometry::Diamond => (width, height / 2),
        }
    }
}

/// One phase-shifted set of sinusoidal fringes.
///
/// In a manifest, `shifts` may be left out (equally spaced, [`PhaseShiftGroup::new`]), `steps`
/// may be left out when `shifts` is given, and `"sign": -1` describes patterns whose phase
/// *decreases* along the axis, `cos(−2πc/T + φ0 + δ_k)`; it is stored in the equivalent
/// normal form (`cos` is even: shifts and offset negated), so the written manifest has no sign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PhaseShiftSpec")]
pub struct PhaseShiftGroup {
    pub axis: FringeAxis,
    /// Fringe period in projector pixels.
    pub period: f64,
    /// Number of images `N` (≥ 3).
    pub steps: usize,
    /// Phase shift `δ_k` of each image in radians, in capture order.
    pub shifts: Vec<f64>,
    /// Constant phase offset `φ0` (radians) of the patterns.
    #[serde(default)]
    pub phase_offset: f64,
    /// How the groups of this axis are unwrapped without a Gray code (`None`: automatic, see
    /// [`TemporalUnwrap`]); every group of the axis that names one must name the same.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unwrap: Option<TemporalUnwrap>,
}

/// Temporal (multi-frequency) phase unwrapping of the phase-shift groups along one axis
/// without a Gray code. Sources are in `docs/capture-manifest.md`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TemporalUnwrap {
    /// The coarsest period covers the projector; each finer order comes from the level above.
    Hierarchical,
    /// Multi-frequency heterodyne: differences of wrapped phases of neighbouring periods give
    /// beat phases `1/T_ab = 1/T_a − 1/T_b`, repeated until one beat covers the projector; the
    /// orders are then recovered from the widest beat down to the finest period.
    Heterodyne,
    /// Number-theoretic / exhaustive search: the order of the finest period that makes every
    /// group's wrapped phase agree (least squares over all candidate orders).
    NumberTheoretic,
}

impl TemporalUnwrap {
    /// The name as written in a manifest.
    pub fn name(self) -> &'static str {
        match self {
            TemporalUnwrap::Hierarchical => "hierarchical",
            TemporalUnwrap::Heterodyne => "heterodyne",
            TemporalUnwrap::NumberTheoretic => "number_theoretic",
        }
    }
}

/// The manifest form of a [`PhaseShiftGroup`] (optional fields filled in on reading).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PhaseShiftSpec {
    axis: FringeAxis,
    period: f64,
    #[serde(default)]
    steps: Option<usize>,
    #[serde(default)]
    shifts: Option<Vec<f64>>,
    #[serde(default)]
    phase_offset: f64,
    #[serde(default)]
    sign: Option<i32>,
    #[serde(default)]
    unwrap: Option<TemporalUnwrap>,
}

impl TryFrom<PhaseShiftSpec> for PhaseShiftGroup {
    type Error = String;

    fn try_from(s: PhaseShiftSpec) -> Result<Self, String> {
        let steps = match (s.steps, &s.shifts) {
            (Some(n), _) => n,
            (None, Some(v)) => v.len(),
            (None, None) => {
                return Err("phase_shift group: give \"steps\" (and optionally \"shifts\")".into())
            }
        };
        if steps > 64 {
            return Err(format!(
                "phase_shift group: steps is {steps}, expected 3 to 64"
            ));
        }
        let mut g = match s.shifts {
            Some(shifts) => Self {
                axis: s.axis,
                period: s.period,
                steps,
                shifts,
                phase_offset: s.phase_offset,
                unwrap: s.unwrap,
            },
            None => Self {
                phase_offset: s.phase_offset,
                unwrap: s.unwrap,
                ..Self::new(s.axis, s.period, steps)
            },
        };
        match s.sign {
            None | Some(1) => {}
            Some(-1) => {
                for d in &mut g.shifts {
                    *d = -*d;
                }
                g.phase_offset = -g.phase_offset;
            }
            Some(v) => {
                return Err(format!(
                    "phase_shift group: sign is {v}, expected 1 (phase grows with the coordinate) \
                     or -1 (phase falls)"
                ))
            }
        }
        Ok(g)
    }
}

impl PhaseShiftGroup {
    /// `N` images at `period`, shifts `δ_k = 2π (k − ⌊N/2⌋) / N` (for `N = 3`: −2π/3, 0, 2π/3).
    pub fn new(axis: FringeAxis, period: f64, steps: usize) -> Self {
        let shifts = (0..steps)
            .map(|k| 2.0 * PI * (k as f64 - (steps / 2) as f64) / steps as f64)
            .collect();
        Self {
            axis,
            period,
            steps,
            shifts,
            phase_offset: 0.0,
            unwrap: None,
        }
    }

    /// Check the period, the number of steps and that the shifts are equally spaced by 2π/N.
    pub fn validate(&self) -> Result<(), CoreError> {
        if !(self.period.is_finite() && self.period >= 3.0 && self.period <= 1e6) {
            return Err(CoreError::Pattern(format!(
                "period {} is invalid (expected at least 3 projector pixels)",
                self.period
            )));
        }
        if self.steps < 3 || self.steps > 64 {
            return Err(CoreError::Pattern(format!(
                "a phase-shift group needs 3 to 64 steps, got {}",
                self.steps
            )));
        }
        if self.shifts.len() != self.steps {
            return Err(CoreError::Pattern(format!(
                "{} shifts given for {} steps",
                self.shifts.len(),
                self.steps
            )));
        }
        let n = self.steps as f64;
        let step = 2.0 * PI / n;
        // equally spaced by +2π/N or (patterns shifted the other way) by −2π/N throughout
        let first = (self.shifts[1] - self.shifts[0]).rem_euclid(2.0 * PI);
        let dir = if (first - (2.0 * PI - step)).abs() < 1e-6 {
            -1.0
        } else {
            1.0
        };
        for (k, w) in self.shifts.windows(2).enumerate() {
            let d = (w[1] - w[0]).rem_euclid(2.0 * PI);
            let want = (dir * step).rem_euclid(2.0 * PI);
            if (d - want).abs() > 1e-6 {
                return Err(CoreError::Pattern(format!(
                    "shifts {k} and {} differ by {d:.6} rad, expected 2π/{} = {:.6} \
                     (or −2π/{} throughout: equally spaced shifts)",
                    k + 1,
                    self.steps,
                    step,
                    self.steps
                )));
            }
        }
        if !self.phase_offset.is_finite() {
            return Err(CoreError::Pattern("phase_offset is not finite".into()));
        }
        Ok(())
    }

    /// Pattern value in `[0, 1]` of image `k` at projector coordinate `c` along the axis.
    #[inline]
    pub fn value(&self, k: usize, c: f64) -> f64 {
        0.5 + 0.5 * (2.0 * PI * c / self.period + self.phase_offset + self.shifts[k]).cos()
    }
}

/// A group of consecutive images in a pattern sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PatternGroup {
    /// Sinusoidal phase-shifted fringes.
    PhaseShift(PhaseShiftGroup),
    /// Gray-code (or plain binary) stripes, optionally with inverse frames.
    GrayCode(GrayCodeGroup),
    /// One image of the projector at full white (reference for masks and code thresholds).
    White,
    /// One image of the projector at full black.
    Black,
}

impl PatternGroup {
    /// Number of images the group contributes.
    pub fn image_count(&self) -> usize {
        match self {
            PatternGroup::PhaseShift(g) => g.steps,
            PatternGroup::GrayCode(g) => g.image_count(),
            PatternGroup::White | PatternGroup::Black => 1,
        }
    }

    /// The phase-shift group, if this is one.
    pub fn as_phase_shift(&self) -> Option<&PhaseShiftGroup> {
        match self {
            PatternGroup::PhaseShift(p) => Some(p),
            _ => None,
        }
    }

    /// The group's kind as written in a manifest.
    pub fn kind(&self) -> &'static str {
        match self {
            PatternGroup::PhaseShift(_) => "phase_shift",
            PatternGroup::GrayCode(_) => "gray_code",
            PatternGroup::White => "white",
            PatternGroup::Black => "black",
        }
    }

    /// Pattern value in `[0, 1]` of image `k` of the group at projector pixel `(u, v)`.
    pub fn value(&self, k: usize, u: f64, v: f64) -> f64 {
        match self {
            PatternGroup::PhaseShift(p) => p.value(k, p.axis.pick(u, v)),
            PatternGroup::GrayCode(g) => g.value(k, g.axis.pick(u, v)),
            PatternGroup::White => 1.0,
            PatternGroup::Black => 0.0,
        }
    }
}

/// Which binary code a [`GrayCodeGroup`] shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CodeKind {
    /// The reflected binary (Gray) code: neighbouring cells differ in exactly one bit.
    #[default]
    Reflected,
    /// The plain binary code of the cell index.
    Binary,
}

/// The order of the bit images of a [`GrayCodeGroup`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BitOrder {
    /// The most significant bit (widest stripes) first.
    #[default]
    MsbFirst,
    /// The least significant bit first.
    LsbFirst,
}

/// Where the inverse (complement) images of a [`GrayCodeGroup`] are.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InverseLayout {
    /// No inverse images: bits are decided against a threshold.
    #[default]
    None,
    /// Each bit image is directly followed by its inverse.
    Interleaved,
    /// All bit images, then all inverses in the same bit order.
    Block,
}

/// Which projector level shows a code bit of 1 (in the non-inverse image).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Polarity {
    /// White where the bit is 1.
    #[default]
    WhiteIsOne,
    /// White where the bit is 0 (OpenCV's `structured_light::GrayCodePattern`).
    WhiteIsZero,
}

/// Where the decision level of a code bit without inverse images comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThresholdSource {
    /// The midpoint of the set's white and black reference images (per pixel).
    #[default]
    References,
    /// The per-pixel mean `I′` of the coarsest phase-shift group along the code's axis (any
    /// axis when the code's has none).
    PhaseMean,
    /// `I′ ± I″` of that phase group as the pixel's white and black levels: the decision level
    /// is their midpoint `I′`, and the white − black contrast `2I″` is tested like the
    /// references' (`min_contrast`).
    PhaseEnvelope,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

fn is_default_threshold(v: &ThresholdSource) -> bool {
    *v == ThresholdSource::References
}

/// Gray-code stripes: `bits` images (plus inverses) coding the index `j` of the cell of
/// `cell_width` projector pixels that contains the coordinate `c` along `axis`.
///
/// Cell `j` covers the projector coordinates `[j·W − ½ + o, (j+1)·W − ½ + o)` (the pixels
/// `j·W … j·W + W − 1` for an integer width `W` and offset `o = 0`), so with `o = 0` the first
/// cell starts at the left (top) edge of the projector's first pixel; a *shifted* Gray code
/// (cell edges half a cell away from the phase wraps) has `o = −W/2`. The cell index is
/// clamped to `0 … 2^bits − 1`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GrayCodeGroup {
    pub axis: FringeAxis,
    /// Number of code bits (1 to 24).
    pub bits: usize,
    /// Width of one code cell in projector pixels.
    pub cell_width: f64,
    #[serde(default)]
    pub code: CodeKind,
    #[serde(default)]
    pub bit_order: BitOrder,
    #[serde(default)]
    pub inverse: InverseLayout,
    #[serde(default)]
    pub polarity: Polarity,
    /// Without inverse images: the fixed decision level (DN); `None` uses the midpoint of the
    /// set's white and black reference images.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub threshold: Option<f64>,
    /// Without inverse images and without `threshold`: where the per-pixel decision level
    /// comes from (default: the white and black references).
    #[serde(default, skip_serializing_if = "is_default_threshold")]
    pub threshold_from: ThresholdSource,
    /// Shift `o` of the cell grid in projector pixels, `−W < o ≤ 0` (shifted Gray code:
    /// `−W/2`); default 0.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub offset: f64,
    /// Intensity levels per code image: 2 for a binary (Gray) code, 3 to 8 for an **N-ary
    /// grey-level code** (base-`levels` reflected Gray code, `bits` digits, digit `d` shown at
    /// `d/(levels − 1)` of full white). N-ary digits are read against the per-pixel white and
    /// black levels (the references, or `threshold_from: "phase_envelope"`), so they take no
    /// inverse images and no fixed threshold.
    #[serde(default = "two", skip_serializing_if = "is_two")]
    pub levels: usize,
}

fn two() -> usize {
    2
}

fn is_two(v: &usize) -> bool {
    *v == 2
}

/// Largest number of cells of a code (`levels^bits`).
pub const MAX_CODE_CELLS: u64 = 1 << 24;

impl GrayCodeGroup {
    /// A reflected code, most significant bit first, each image followed by its inverse.
    pub fn new(axis: FringeAxis, bits: usize, cell_width: f64) -> Self {
        Self {
            axis,
            bits,
            cell_width,
            code: CodeKind::Reflected,
            bit_order: BitOrder::MsbFirst,
            inverse: InverseLayout::Interleaved,
            polarity: Polarity::WhiteIsOne,
            threshold: None,
            threshold_from: ThresholdSource::References,
            offset: 0.0,
            levels: 2,
        }
    }

    /// An N-ary grey-level code: `digits` images of `levels` intensities each, reflected (each
    /// neighbouring pair of cells differs in one digit by one level), most significant digit
    /// first, without inverse images (digits read against the white and black references).
    pub fn nary(axis: FringeAxis, levels: usize, digits: usize, cell_width: f64) -> Self {
        Self {
            inverse: InverseLayout::None,
            levels,
            ..Self::new(axis, digits, cell_width)
        }
    }

    /// `levels^p`, the weight of digit `p` in a code word.
    #[inline]
    pub fn weight(&self, p: usize) -> u32 {
        (self.levels as u32).pow(p as u32)
    }

    /// Digit `p` of a code word.
    #[inline]
    pub fn digit(&self, word: u32, p: usize) -> u32 {
        if self.levels == 2 {
            (word >> p) & 1
        } else {
            (word / self.weight(p)) % self.levels as u32
        }
    }

    /// Number of images: `bits`, doubled with inverse images.
    pub fn image_count(&self) -> usize {
        match self.inverse {
            InverseLayout::None => self.bits,
            _ => 2 * self.bits,
        }
    }

    /// Number of cells the code can name, `levels^bits` (`2^bits` for a binary code).
    pub fn cells(&self) -> u64 {
        if self.levels == 2 {
            1u64 << self.bits.min(40)
        } else {
            (self.levels.clamp(2, 16) as u64).saturating_pow(self.bits.min(40) as u32)
        }
    }

    /// The projector pixels the code covers along its axis from the projector's first pixel,
    /// `2^bits · cell_width + offset`.
    pub fn coverage(&self) -> f64 {
        self.cells() as f64 * self.cell_width + self.offset
    }

    /// The left (top) edge of cell `j`, `j·W − ½ + o`.
    #[inline]
    pub fn cell_start(&self, j: i64) -> f64 {
        j as f64 * self.cell_width - 0.5 + self.offset
    }

    /// The centre of cell `j`, `(j + ½)·W − ½ + o`.
    #[inline]
    pub fn cell_centre(&self, j: u32) -> f64 {
        (j as f64 + 0.5) * self.cell_width - 0.5 + self.offset
    }

    /// Image `k` of the group: `(p, inverse)`, where bit `p` has weight `2^p` in the code word
    /// and `inverse` says the image is the complement.
    pub fn image_bit(&self, k: usize) -> (usize, bool) {
        let (slot, inv) = match self.inverse {
            InverseLayout::None => (k, false),
            InverseLayout::Interleaved => (k / 2, k % 2 == 1),
            InverseLayout::Block => (k % self.bits, k >= self.bits),
        };
        let p = match self.bit_order {
            BitOrder::MsbFirst => self.bits - 1 - slot.min(self.bits - 1),
            BitOrder::LsbFirst => slot,
        };
        (p, inv)
    }

    /// The code word of cell `j` (base `levels`: digit `p` has weight `levels^p`).
    #[inline]
    pub fn encode(&self, j: u32) -> u32 {
        if self.levels != 2 {
            return self.encode_nary(j);
        }
        match self.code {
            CodeKind::Reflected => j ^ (j >> 1),
            CodeKind::Binary => j,
        }
    }

    /// Base-N code word: plain digits of `j`, or (reflected) digit `p` mirrored,
    /// `N − 1 − b_p`, where the number formed by the higher digits, `⌊j / N^(p+1)⌋`, is odd.
    fn encode_nary(&self, j: u32) -> u32 {
        let n = self.levels as u32;
        let mut word = 0u32;
        for p in 0..self.bits {
            let w = self.weight(p);
            let b = (j / w) % n;
            let higher = j / w / n;
            let g = if self.code == CodeKind::Reflected && higher % 2 == 1 {
                n - 1 - b
            } else {
                b
            };
            word += g * w;
        }
        word
    }

    /// The cell index of a base-N code word (inverse of [`Self::encode_nary`]).
    fn decode_nary(&self, word: u32) -> u32 {
        let n = self.levels as u32;
        let mut j = 0u32;
        for p in (0..self.bits).rev() {
            let g = self.digit(word, p);
            let b = if self.code == CodeKind::Reflected && j % 2 == 1 {
                n - 1 - g
            } else {
                g
            };
            j = j * n + b;
        }
        j
    }

    /// The cell index of a code word.
    #[inline]
    pub fn decode(&self, word: u32) -> u32 {
        if self.levels != 2 {
            return self.decode_nary(word);
        }
        match self.code {
            CodeKind::Reflected => {
                let mut j = word;
                let mut s = word >> 1;
                while s != 0 {
                    j ^= s;
                    s >>= 1;
                }
                j
            }
            CodeKind::Binary => word,
        }
    }

    /// The cell containing coordinate `c` (clamped to the code's cells).
    #[inline]
    pub fn cell_of(&self, c: f64) -> u32 {
        let j = ((c + 0.5 - self.offset) / self.cell_width).floor();
        j.clamp(0.0, (self.cells() - 1) as f64) as u32
    }

    /// Pattern value of image `k` at coordinate `c` along the axis: 0 or 1 for a binary code,
    /// `d/(levels − 1)` for digit `d` of an N-ary code.
    pub fn value(&self, k: usize, c: f64) -> f64 {
        let (p, inv) = self.image_bit(k);
        if self.levels != 2 {
            let top = (self.levels - 1) as f64;
            let d = self.digit(self.encode(self.cell_of(c)), p) as f64;
            return if self.polarity == Polarity::WhiteIsZero {
                (top - d) / top
            } else {
                d / top
            };
        }
        let bit = (self.encode(self.cell_of(c)) >> p) & 1 == 1;
        let white = bit ^ (self.polarity == Polarity::WhiteIsZero) ^ inv;
        if white {
            1.0
        } else {
            0.0
        }
    }

    /// Check the sizes; the message says what was expected.
    pub fn validate(&self) -> Result<(), CoreError> {
        if !(1..=24).contains(&self.bits) {
            return Err(CoreError::Pattern(format!(
                "gray_code bits is {}, expected 1 to 24",
                self.bits
            )));
        }
        if !(2..=8).contains(&self.levels) {
            return Err(CoreError::Pattern(format!(
                "gray_code levels is {}, expected 2 (binary) to 8 (an N-ary grey-level code)",
                self.levels
            )));
        }
        if self.levels > 2 {
            let cells = (self.levels as u64).saturating_pow(self.bits as u32);
            if cells > MAX_CODE_CELLS {
                return Err(CoreError::Pattern(format!(
                    "gray_code with {} levels and {} digits names {cells} cells, expected at \
                     most 2^24 (fewer digits)",
                    self.levels, self.bits
                )));
            }
            if self.inverse != InverseLayout::None
                || self.threshold.is_some()
                || self.threshold_from == ThresholdSource::PhaseMean
            {
                return Err(CoreError::Pattern(format!(
                    "gray_code with {} levels (an N-ary code) reads each digit against the \
                     pixel's black and white levels: expected no inverse images, no fixed \
                     threshold, and threshold_from \"references\" (white and black groups) or \
                     \"phase_envelope\"",
                    self.levels
                )));
            }
        }
        if !(self.cell_width.is_finite() && self.cell_width >= 1.0 && self.cell_width <= 1e6) {
            return Err(CoreError::Pattern(format!(
                "gray_code cell_width is {}, expected at least 1 projector pixel",
                self.cell_width
            )));
        }
        if !(self.offset.is_finite() && self.offset <= 0.0 && self.offset > -self.cell_width) {
            return Err(CoreError::Pattern(format!(
                "gray_code offset is {}, expected −cell_width < offset ≤ 0 (cell 0 must start at \
                 or before the projector's first pixel; a code shifted by +s is described as \
                 offset s − cell_width, with cells covering the projector)",
                self.offset
            )));
        }
        if self.threshold.is_some() && self.threshold_from != ThresholdSource::References {
            return Err(CoreError::Pattern(
                "gray_code has both a fixed threshold and threshold_from: give one".into(),
            ));
        }
        if self.threshold_from != ThresholdSource::References && self.inverse != InverseLayout::None
        {
            return Err(CoreError::Pattern(
                "gray_code has inverse images and threshold_from: bits are decided against the \
                 inverse images, so leave threshold_from out"
                    .into(),
            ));
        }
        if let Some(t) = self.threshold {
            if !t.is_finite() {
                return Err(CoreError::Pattern(
                    "gray_code threshold is not finite".into(),
                ));
            }
            if self.inverse != InverseLayout::None {
                return Err(CoreError::Pattern(
                    "gray_code has both inverse images and a threshold: bits are decided \
                     against the inverse images, so leave threshold out"
                        .into(),
                ));
            }
        }
        Ok(())
    }
}

/// How an axis's absolute coordinate is obtained (see [`PatternSet::absolute_plan`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnwrapMethod {
    /// The coarsest period covers the projector (one fringe), each finer group takes its
    /// fringe order from the one above (multi-frequency hierarchical unwrapping).
    Hierarchical,
    /// Multi-frequency heterodyne: beat phases of neighbouring periods, repeated until one beat
    /// covers the projector (see [`heterodyne_beats`]).
    Heterodyne,
    /// The order of the finest period found by searching every candidate for the one on which
    /// all groups agree (number-theoretic / exhaustive temporal unwrapping).
    NumberTheoretic,
    /// The Gray code gives the fringe order of the coarsest phase group, then hierarchical.
    /// `aligned`: cell width = period (the code alone is not redundant: the decoder's spatial
    /// order check repairs misreads next to code edges); otherwise the cell is at most half the
    /// period (plain rounding, every pixel checked against the code).
    GrayCode { aligned: bool },
    /// A Gray code alone: the coordinate is the centre of the decoded cell.
    CodeOnly,
}

/// The beat frequencies (1/px, signed) of multi-frequency heterodyne unwrapping: row 0 holds
/// `1/T_i` for the periods sorted from fine to coarse, row `ℓ` the differences of neighbouring
/// entries of row `ℓ − 1` (`ν_i − ν_{i+1}`), up to the single top beat. The wrapped beat
/// phase of an entry is the same difference of wrapped phases, so it is the phase of a fringe
/// of period `1/|ν|`; the top beat must cover the projector.
pub fn heterodyne_beats(periods_fine_to_coarse: &[f64]) -> Vec<Vec<f64>> {
    let mut rows = vec![periods_fine_to_coarse
        .iter()
        .map(|t| 1.0 / t)
        .collect::<Vec<f64>>()];
    while rows.last().is_some_and(|r| r.len() > 1) {
        let r = rows
            .last()
            .map(|r| r.windows(2).map(|w| w[0] - w[1]).collect());
        if let Some(r) = r {
            rows.push(r);
        }
    }
    rows
}

/// The period (px) of the top heterodyne beat of `periods` (any order), `∞` for equal
/// neighbours' differences that cancel.
pub fn heterodyne_period(periods: &[f64]) -> f64 {
    let mut p: Vec<f64> = periods.to_vec();
    p.sort_by(f64::total_cmp);
    let rows = heterodyne_beats(&p);
    rows.last()
        .and_then(|r| r.first())
        .map(|v| 1.0 / v.abs())
        .unwrap_or(0.0)
}

/// The groups that give one axis's absolute coordinate.
#[derive(Clone, Debug, PartialEq)]
pub struct AxisPlan<'a> {
    pub axis: FringeAxis,
    /// Phase-shift groups along the axis, coarse to fine, with their first image index.
    pub phases: Vec<(usize, &'a PhaseShiftGroup)>,
    /// The Gray code along the axis, with its first image index.
    pub code: Option<(usize, &'a GrayCodeGroup)>,
    pub method: UnwrapMethod,
}

/// The whole sequence of projector images per 3D frame, in capture order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatternSet {
    /// Projector columns (native addressing).
    pub projector_width: usize,
    /// Projector rows (native addressing: a diamond array's half rows).
    pub projector_height: usize,
    pub groups: Vec<PatternGroup>,
    /// The projector's native pixel layout; the groups' coordinates are native (see
    /// [`PixelGeometry`]). Default square.
    #[serde(default, skip_serializing_if = "PixelGeometry::is_square")]
    pub projector_pixels: PixelGeometry,
}

impl PatternSet {
    /// The paper's set: three steps at `t1` then three steps at `t2`, both along `axis`.
    pub fn two_frequency(
        projector_width: usize,
        projector_height: usize,
        axis: FringeAxis,
        t1: f64,
        t2: f64,
    ) -> Self {
        Self {
            projector_width,
            projector_height,
            groups: vec![
                PatternGroup::PhaseShift(PhaseShiftGroup::new(axis, t1, 3)),
                PatternGroup::PhaseShift(PhaseShiftGroup::new(axis, t2, 3)),
            ],
            projector_pixels: PixelGeometry::Square,
        }
    }

    /// The square-frame size of the projector ([`PixelGeometry::square_size`]): what a
    /// calibration of this projector names.
    pub fn square_size(&self) -> (usize, usize) {
        self.projector_pixels
            .square_size(self.projector_width, self.projector_height)
    }

    /// A set of phase-shift groups (and references) on a diamond-pixel projector as the
    /// equivalent set in the square frame: along `y` the period halves, along `x` the phase
    /// offset takes the ¼-column mean row offset (`2π(x_s − ¼)/T = 2πx_s/T − π/(2T)`). The
    /// set itself for square pixels; an error for a set with a Gray code (decode natively and
    /// map the coordinates with [`PixelGeometry::to_square`] instead).
    pub fn in_square_frame(&self) -> Result<PatternSet, CoreError> {
        if self.projector_pixels.is_square() {
            return Ok(self.clone());
        }
        let (w, h) = self.square_size();
        let mut groups = Vec::with_capacity(self.groups.len());
        for g in &self.groups {
            groups.push(match g {
                PatternGroup::PhaseShift(p) => {
                    let (scale, shift) = self.projector_pixels.to_square(p.axis);
                    let mut q = p.clone();
                    q.period = p.period * scale;
                    q.phase_offset = p.phase_offset - 2.0 * PI * shift / q.period;
                    PatternGroup::PhaseShift(q)
                }
                PatternGroup::GrayCode(_) => {
                    return Err(CoreError::Pattern(
                        "a Gray code on a diamond-pixel projector has no square-frame \
                         equivalent set (its coordinates are mapped after decoding)"
                            .into(),
                    ))
                }
                other => other.clone(),
            });
        }
        Ok(PatternSet {
            projector_width: w,
            projector_height: h,
            groups,
            projector_pixels: PixelGeometry::Square,
        })
    }

    /// Total number of images.
    pub fn image_count(&self) -> usize {
        self.groups.iter().map(PatternGroup::image_count).sum()
    }

    /// The first index of each group's images.
    pub fn group_offsets(&self) -> Vec<usize> {
        let mut off = 0;
        self.groups
            .iter()
            .map(|g| {
                let o = off;
                off += g.image_count();
                o
            })
            .collect()
    }

    /// Check every group, the projector size, the references the groups need, and that each
    /// axis's groups can give an absolute coordinate (see [`PatternSet::absolute_plan`]) —
    /// except for the enhanced two-frequency set (two phase-shift groups along one axis, no
    /// code), which is unwrapped with the calibration's geometric constraint instead.
    pub fn validate(&self) -> Result<(), CoreError> {
        crate::plane::check_size(self.projector_width, self.projector_height)?;
        if self.projector_pixels == PixelGeometry::Diamond
            && !self.projector_height.is_multiple_of(2)
        {
            return Err(CoreError::Pattern(format!(
                "projector_pixels is \"diamond\" but projector_height is {}: expected an even \
                 number of native (half) rows, e.g. 1140 for the 912 × 570 square frame",
                self.projector_height
            )));
        }
        if self.groups.is_empty() {
            return Err(CoreError::Pattern("no pattern groups".into()));
        }
        if self.image_count() > 4096 {
            return Err(CoreError::Pattern(format!(
                "{} images per frame, expected at most 4096",
                self.image_count()
            )));
        }
        for (i, g) in self.groups.iter().enumerate() {
            let r = match g {
                PatternGroup::PhaseShift(p) => p.validate(),
                PatternGroup::GrayCode(c) => c.validate(),
                PatternGroup::White | PatternGroup::Black => Ok(()),
            };
            r.map_err(|e| CoreError::Pattern(format!("group {i} ({}): {e}", g.kind())))?;
        }
        for kind in ["white", "black"] {
            let n = self.groups.iter().filter(|g| g.kind() == kind).count();
            if n > 1 {
                return Err(CoreError::Pattern(format!(
                    "{n} {kind} reference groups, expected at most one"
                )));
            }
        }
        let refs = self.reference_offsets();
        for (i, g) in self.groups.iter().enumerate() {
            if let PatternGroup::GrayCode(c) = g {
                if c.threshold_from != ThresholdSource::References
                    && !self
                        .groups
                        .iter()
                        .any(|g| matches!(g, PatternGroup::PhaseShift(_)))
                {
                    return Err(CoreError::Pattern(format!(
                        "group {i} (gray_code) takes its threshold from a phase-shift group \
                         (threshold_from), but the set has none"
                    )));
                }
                if c.inverse == InverseLayout::None
                    && c.threshold.is_none()
                    && c.threshold_from == ThresholdSource::References
                    && (refs.0.is_none() || refs.1.is_none())
                {
                    return Err(CoreError::Pattern(format!(
                        "group {i} (gray_code) has no inverse images and no threshold, so its bits \
                         are decided against the midpoint of the white and black references, but \
                         the set has {}: add {{\"kind\": \"white\"}} and {{\"kind\": \"black\"}} \
                         groups, inverse images, or a threshold",
                        match refs {
                            (None, None) => "neither",
                            (None, _) => "no white reference",
                            _ => "no black reference",
                        }
                    )));
                }
            }
        }
        let mut axes = 0;
        for axis in [FringeAxis::X, FringeAxis::Y] {
            match self.absolute_plan(axis) {
                Ok(Some(_)) => axes += 1,
                Ok(None) => {}
                Err(e) => {
                    if self.two_frequency_axis() != Some(axis) {
                        return Err(e);
                    }
                    axes += 1;
                }
            }
        }
        if axes == 0 {
            return Err(CoreError::Pattern(
                "no phase_shift or gray_code group: nothing encodes a projector coordinate".into(),
            ));
        }
        Ok(())
    }

    /// The image indices of the white and black reference images, if the set has them.
    pub fn reference_offsets(&self) -> (Option<usize>, Option<usize>) {
        let mut r = (None, None);
        for (o, g) in self.group_offsets().into_iter().zip(&self.groups) {
            match g {
                PatternGroup::White => r.0 = Some(o),
                PatternGroup::Black => r.1 = Some(o),
                _ => {}
            }
        }
        r
    }

    /// The axis of the enhanced two-frequency set (exactly two phase-shift groups, both along
    /// that axis, with different periods, and no Gray code), if this is one.
    pub fn two_frequency_axis(&self) -> Option<FringeAxis> {
        let ps: Vec<&PhaseShiftGroup> = self
            .groups
            .iter()
            .filter_map(PatternGroup::as_phase_shift)
            .collect();
        let codes = self
            .groups
            .iter()
            .any(|g| matches!(g, PatternGroup::GrayCode(_)));
        (ps.len() == 2 && ps[0].axis == ps[1].axis && ps[0].period != ps[1].period && !codes)
            .then(|| ps[0].axis)
    }

    /// How the absolute projector coordinate along `axis` comes from this set without a
    /// calibration: `Ok(None)` when no group encodes that axis, an error saying exactly why when
    /// the groups cannot give it.
    pub fn absolute_plan(&self, axis: FringeAxis) -> Result<Option<AxisPlan<'_>>, CoreError> {
        let name = match axis {
            FringeAxis::X => "x",
            FringeAxis::Y => "y",
        };
        let extent = axis.extent(self.projector_width, self.projector_height);
        let mut phases = self.phase_groups(axis);
        phases.sort_by(|a, b| b.1.period.total_cmp(&a.1.period));
        let codes: Vec<(usize, &GrayCodeGroup)> = self
            .group_offsets()
            .into_iter()
            .zip(&self.groups)
            .filter_map(|(o, g)| match g {
                PatternGroup::GrayCode(c) if c.axis == axis => Some((o, c)),
                _ => None,
            })
            .collect();
        if phases.is_empty() && codes.is_empty() {
            return Ok(None);
        }
        if codes.len() > 1 {
            return Err(CoreError::Pattern(format!(
                "{} gray_code groups along {name}, expected at most one per axis",
                codes.len()
            )));
        }
        for w in phases.windows(2) {
            if w[0].1.period == w[1].1.period {
                return Err(CoreError::Pattern(format!(
                    "two {name} phase_shift groups share the period {} px: a hierarchy needs \
                     distinct periods",
                    w[0].1.period
                )));
            }
        }
        let code = codes.first().copied();
        let method = if let Some((_, c)) = code {
            if c.coverage() + 1e-9 < extent as f64 {
                return Err(CoreError::Pattern(format!(
                    "the {name} gray_code names {} cells of {} px = {} px, fewer than the \
                     projector's {extent} px along {name} (expected bits ≥ {})",
                    c.cells(),
                    c.cell_width,
                    c.coverage(),
                    ((extent as f64 / c.cell_width).ln() / (c.levels.max(2) as f64).ln())
                        .ceil()
                        .max(1.0)
                )));
            }
            match phases.first() {
                None => UnwrapMethod::CodeOnly,
                Some((_, p)) => {
                    let w = c.cell_width;
                    if (w - p.period).abs() <= 1e-6 * p.period {
                        UnwrapMethod::GrayCode { aligned: true }
                    } else if w <= p.period / 2.0 + 1e-9 {
                        UnwrapMethod::GrayCode { aligned: false }
                    } else {
                        return Err(CoreError::Pattern(format!(
                            "the {name} gray_code cell is {w} px but the coarsest {name} period is \
                             {} px: the code cannot give that fringe's order (expected a cell equal \
                             to the period, or at most half of it)",
                            p.period
                        )));
                    }
                }
            }
        } else {
            let coarsest = phases[0].1.period;
            let mut named: Option<TemporalUnwrap> = None;
            for (_, g) in &phases {
                if let Some(u) = g.unwrap {
                    if named.is_some_and(|n| n != u) {
                        return Err(CoreError::Pattern(format!(
                            "the {name} phase_shift groups name different unwrap methods ({} and \
                             {}): give one for the axis",
                            named.map(TemporalUnwrap::name).unwrap_or(""),
                            u.name()
                        )));
                    }
                    named = Some(u);
                }
            }
            let periods: Vec<f64> = phases.iter().map(|(_, g)| g.period).collect();
            let beat = if periods.len() >= 2 {
                heterodyne_period(&periods)
            } else {
                0.0
            };
            let covers = coarsest >= extent as f64;
            match named {
                Some(TemporalUnwrap::Hierarchical) | None if covers => UnwrapMethod::Hierarchical,
                None if beat >= extent as f64 => UnwrapMethod::Heterodyne,
                Some(TemporalUnwrap::Heterodyne) => {
                    if periods.len() < 2 || beat < extent as f64 {
                        return Err(CoreError::Pattern(format!(
                            "\"unwrap\": \"heterodyne\" along {name}: the top beat period of \
                             the {name} periods {periods:?} is {beat:.1} px, shorter than the \
                             projector's {extent} px (expected periods whose successive beats \
                             1/|1/T_a − 1/T_b| reach the extent, e.g. fringe counts 64, 58, 53 \
                             across it)"
                        )));
                    }
                    UnwrapMethod::Heterodyne
                }
                Some(TemporalUnwrap::NumberTheoretic) => {
                    if periods.len() < 2 {
                        return Err(CoreError::Pattern(format!(
                            "\"unwrap\": \"number_theoretic\" along {name} needs at least two \
                             phase_shift groups"
                        )));
                    }
                    UnwrapMethod::NumberTheoretic
                }
                _ => {
                    return Err(CoreError::Pattern(format!(
                        "the coarsest {name} period is {coarsest} px, shorter than the projector's \
                         {extent} px along {name}, and there is no {name} gray_code: the fringe order \
                         is ambiguous (add a group with a period of at least {extent} px or a Gray \
                         code; periods whose heterodyne beat covers the projector (theirs is \
                         {beat:.1} px) unwrap with \"unwrap\": \"heterodyne\", and \
                         \"unwrap\": \"number_theoretic\" searches the orders; or, with exactly \
                         two groups along one axis, reconstruct with a calibration, which unwraps \
                         by the geometric constraint)"
                    )));
                }
            }
        };
        Ok(Some(AxisPlan {
            axis,
            phases,
            code,
            method,
        }))
    }

    /// The phase-shift groups along `axis`, in capture order, with their image offsets.
    pub fn phase_groups(&self, axis: FringeAxis) -> Vec<(usize, &PhaseShiftGroup)> {
        self.group_offsets()
            .into_iter()
            .zip(&self.groups)
            .filter_map(|(o, g)| match g {
                PatternGroup::PhaseShift(p) if p.axis == axis => Some((o, p)),
                _ => None,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_without_phase_shifts_is_no_two_frequency_set_and_does_not_panic() {
        // found by the io_manifest fuzzer (fuzz/regressions/io_manifest): `then_some` built
        // its value (`ps[0]`) before the test that there are two
        let s = PatternSet {
            projector_width: 1920,
            projector_height: 1080,
            projector_pixels: Default::default(),
            groups: vec![PatternGroup::White, PatternGroup::Black],
        };
        assert_eq!(s.two_frequency_axis(), None);
        // (validate asks two_frequency_axis too: it returns now, whatever it says of the set)
        let _ = s.validate();
    }

    #[test]
    fn default_three_step_shifts() {
        let g = PhaseShiftGroup::new(FringeAxis::X, 36.0, 3);
        assert!((g.shifts[0] + 2.0 * PI / 3.0).abs() < 1e-12);
        assert!(g.shifts[1].abs() < 1e-12);
        assert!((g.shifts[2] - 2.0 * PI / 3.0).abs() < 1e-12);
        g.validate().unwrap();
    }

    #[test]
    fn bad_groups_say_what_is_wrong() {
        let mut g = PhaseShiftGroup::new(FringeAxis::X, 36.0, 4);
        g.shifts.swap(1, 2);
        assert!(g.validate().unwrap_err().to_string().contains("differ"));
        let g = PhaseShiftGroup::new(FringeAxis::X, 1.0, 3);
        assert!(g.validate().unwrap_err().to_string().contains("period"));
        let s = PatternSet {
            projector_width: 1140,
            projector_height: 912,
            projector_pixels: Default::default(),
            groups: vec![],
        };
        assert!(s.validate().is_err());
    }

    #[test]
    fn paper_set_has_six_images() {
        let s = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
        assert_eq!(s.image_count(), 6);
        assert_eq!(s.group_offsets(), vec![0, 3]);
        s.validate().unwrap();
    }
}
