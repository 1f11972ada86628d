//! The validity thresholds of sensing, defined once for every command and library user.
//!
//! Thresholds are given on the **8-bit scale** (digital numbers of an 8-bit sensor);
//! [`Thresholds::for_bit_depth`] scales the DN thresholds by 257 for 16-bit samples (the
//! modulation, a ratio, is not scaled). [`Thresholds::saturation`] is the clipping value of
//! each sample type.
//!
//! There are three presets, because three kinds of output are made:
//!
//! * [`Thresholds::SENSING`] — 3D sensing (`reconstruct`, `encode`, `eval`, the server's
//!   pipeline, `fringecast_geometry::SensorConfig::default`): a pixel becomes a 3D point, so
//!   the fringe amplitude and modulation must be high enough for millimetre-class depth;
//! * [`Thresholds::CORRESPONDENCE`] — camera → projector maps (`decode-correspondence`,
//!   [`crate::correspondence::DecodeConfig::default`]): coverage matters more than per-pixel
//!   noise (the maps of real captures are checked for coverage and smoothness, and dim
//!   surfaces must still decode);
//! * [`Thresholds::BOARD`] — the projector coordinates of calibration board images
//!   (`calibrate`, `fringecast_calib::DecodeOptions::default`): the board's dark squares have
//!   low modulation by design, so only the amplitude is tested, and each corner averages a
//!   window of pixels.
//!
//! All share the contrast thresholds of the references and of the code bits.

/// The mask thresholds of a pixel (8-bit scale unless scaled by [`Self::for_bit_depth`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds {
    /// Smallest fringe amplitude `I''` (DN) in every phase group.
    pub min_amplitude: f32,
    /// Smallest data modulation `I''/I'` in every phase group.
    pub min_modulation: f32,
    /// Smallest white − black difference (DN), when the set has both references.
    pub min_contrast: f32,
    /// Smallest margin of a code bit (DN): image − inverse, or image − threshold.
    pub min_code_contrast: f32,
}

impl Thresholds {
    /// 3D sensing: reconstruct, encode, eval, the server.
    ///
    /// The amplitude limit is 13 DN (15 until issue #20, briefly 8). It is the lowest limit
    /// of 8, 10, 12, 13, 14 and 15 DN at which every virtual-rig accuracy test stays inside
    /// its bound (gross errors > 1 mm below 10⁻⁴: the bust reaches 3.8·10⁻⁴ at 8 DN,
    /// 1.07·10⁻⁴ at 12 DN and 6.2·10⁻⁵ at 13 DN, from dark pixels whose own phase noise
    /// `σ_φ = √(2/3) σ / I''` passes 1 mm at a grazing angle), and it keeps about half of what
    /// 8 DN added on the real capture kamino410-object1 (52.1 % of the image decoded against
    /// 49.1 % at 15 DN and 55.0 % at 8 DN) with the fewest jump pixels (0.197 %) of any limit
    /// from 8 to 15 DN. Noise alone — a three-step amplitude of `0.82 σ · Rayleigh`, above
    /// 13 DN with probability `exp(−127/σ²)` per group (8·10⁻⁷ at σ = 3 DN) — is not
    /// admitted; the modulation limit (0.15) still removes ambient-lit pixels. A
    /// noise-relative limit (`k · σ̂`, σ̂ from the pixels that carry no fringe) was measured
    /// and not adopted: on the real capture those pixels are clipped black (σ̂ = 0).
    /// Figures: BENCHMARKS.md, "Sensing defaults"; the measurements are the ignored sweep
    /// tests `amplitude_limit_sweep` (`crates/geometry/tests/accuracy.rs`) and
    /// `kamino410_amplitude_limit_sweep` (`crates/io/tests/real_decode.rs`).
    pub const SENSING: Self = Self {
        min_amplitude: 13.0,
        min_modulation: 0.15,
        min_contrast: 10.0,
        min_code_contrast: 3.0,
    };

    /// Camera → projector correspondences: decode-correspondence.
    pub const CORRESPONDENCE: Self = Self {
        min_amplitude: 5.0,
        min_modulation: 0.05,
        min_contrast: 10.0,
        min_code_contrast: 3.0,
    };

    /// Calibration boards: calibrate (amplitude only; dark squares have low modulation).
    pub const BOARD: Self = Self {
        min_amplitude: 8.0,
        min_modulation: 0.0,
        min_contrast: 10.0,
        min_code_contrast: 3.0,
    };

    /// The factor from the 8-bit scale to samples of `bit_depth` bits: 1, or 257 above 8 bits.
    pub fn dn_scale(bit_depth: u8) -> f32 {
        if bit_depth > 8 {
            257.0
        } else {
            1.0
        }
    }

    /// The clipping value of samples of `bit_depth` bits: 255, or 65535 above 8 bits.
    pub fn saturation(bit_depth: u8) -> f32 {
        if bit_depth > 8 {
            65535.0
        } else {
            255.0
        }
    }

    /// These thresholds (8-bit scale) for samples of `bit_depth` bits.
    pub fn for_bit_depth(self, bit_depth: u8) -> Self {
        let k = Self::dn_scale(bit_depth);
        Self {
            min_amplitude: self.min_amplitude * k,
            min_modulation: self.min_modulation,
            min_contrast: self.min_contrast * k,
            min_code_contrast: self.min_code_contrast * k,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sixteen_bit_scales_the_dn_thresholds_only() {
        let t = Thresholds::SENSING.for_bit_depth(16);
        assert_eq!(t.min_amplitude, 13.0 * 257.0);
        assert_eq!(t.min_contrast, 10.0 * 257.0);
        assert_eq!(t.min_code_contrast, 3.0 * 257.0);
        assert_eq!(t.min_modulation, 0.15);
        assert_eq!(Thresholds::SENSING.for_bit_depth(8), Thresholds::SENSING);
        assert_eq!(Thresholds::saturation(8), 255.0);
        assert_eq!(Thresholds::saturation(16), 65535.0);
    }
}
