//! Multi-frequency (hierarchical) temporal phase unwrapping: absolute phase with no calibration.
//!
//! A chain of phase-shift groups along one projector axis, with periods
//! `T_0 > T_1 > … > T_{n−1}` (projector pixels), where the coarsest period covers the whole
//! projector extent (a single fringe, `T_0 ≥ extent`), so its wrapped phase is already absolute
//! once the wrap cut is placed outside the projector. Each finer phase then takes its fringe
//! order from the absolute phase of the level above:
//!
//! ```text
//! Φ_0 = φ_0 + 2π ⌈(Φ_lo − φ_0) / 2π⌉            (Φ_0 ∈ [Φ_lo, Φ_lo + 2π))
//! k_i = round((Φ_{i−1} · T_{i−1}/T_i − φ_i) / 2π),   Φ_i = φ_i + 2π k_i
//! ```
//!
//! with `Φ_lo = 2π c_lo / T_0` for the lowest projector coordinate `c_lo` the coarse phase may
//! take ([`Hierarchy::new`] puts the cut in the middle of the unused part of the coarse
//! period, `c_lo = −½ − (T_0 − extent)/2`). Level `i` succeeds while the noise of `Φ_{i−1}`
//! stays below `π · T_i / T_{i−1}` (minus the noise of `φ_i`).
//!
//! The result is the absolute phase of the finest group, `Φ = 2π c / T_{n−1}`, in the phase
//! convention of the crate (group phase offsets removed), so `c = Φ · T_{n−1} / 2π`.
//!
//! **Validity check.** Every level's rounding residual
//! `r_i = Φ_{i−1} · T_{i−1}/T_i − φ_i − 2π k_i` is the disagreement of two levels; for
//! consistent data it is noise-sized. A pixel where any `|r_i|` exceeds
//! [`Hierarchy::max_residual`] gets `NaN`, as does a pixel with any `NaN` input: such pixels
//! (shadows, saturation, mixed edges) are not silently given a wrong fringe order.

use std::f32::consts::PI;

use rayon::prelude::*;

use crate::error::{check_len, PhaseError};

const TWO_PI: f32 = 2.0 * PI;
const INV_TWO_PI: f32 = 1.0 / (2.0 * PI);

/// Absolute phase of a single-period (coarsest) wrapped phase whose absolute value is known
/// to lie in `[lower, lower + 2π)`.
#[inline(always)]
pub fn single_period(phi: f32, lower: f32) -> f32 {
    phi + TWO_PI * ((lower - phi) * INV_TWO_PI).ceil()
}

/// One hierarchical step: the absolute phase of a finer level from the absolute phase
/// `coarse` of the level above, `ratio = T_coarse / T_fine`, and the fine wrapped phase.
/// Returns `(Φ_fine, residual)`, the residual being the rounding remainder in radians (in
/// `[−π, π]`; noise-sized when the levels agree).
#[inline(always)]
pub fn step(coarse: f32, ratio: f32, phi_fine: f32) -> (f32, f32) {
    let predicted = coarse * ratio;
    let k = ((predicted - phi_fine) * INV_TWO_PI).round();
    let fine = phi_fine + TWO_PI * k;
    (fine, predicted - fine)
}

/// A chain of periods along one projector axis, coarse to fine.
#[derive(Clone, Debug, PartialEq)]
pub struct Hierarchy {
    /// Periods in projector pixels, strictly decreasing; the first covers the extent.
    periods: Vec<f64>,
    /// `T_{i−1} / T_i` for each level `i ≥ 1`.
    ratios: Vec<f32>,
    /// Lower bound of the coarse absolute phase, `2π c_lo / T_0`.
    lower: f32,
    /// Largest rounding residual (radians) accepted at any level.
    pub max_residual: f32,
}

impl Hierarchy {
    /// A hierarchy for `periods` (coarse to fine) on a projector axis of `extent` pixels.
    ///
    /// Requires at least one period, strictly decreasing periods, a coarsest period of at least
    /// `extent` pixels, and finite values. The default residual limit is `π/2` per level.
    pub fn new(periods: &[f64], extent: usize) -> Result<Self, PhaseError> {
        if periods.is_empty() {
            return Err(PhaseError::Parameter {
                what: "number of periods",
                value: 0.0,
                expected: "at least one (the single-period group)",
            });
        }
        for &t in periods {
            if !(t.is_finite() && t >= 2.0) {
                return Err(PhaseError::Parameter {
                    what: "period (projector px)",
                    value: t,
                    expected: "a finite period of at least 2 pixels",
                });
            }
        }
        for w in periods.windows(2) {
            if w[1] >= w[0] {
                return Err(PhaseError::Parameter {
                    what: "period after a coarser one",
                    value: w[1],
                    expected: "periods strictly decreasing from coarse to fine",
                });
            }
        }
        let extent_f = extent as f64;
        if extent == 0 || periods[0] < extent_f {
            return Err(PhaseError::Parameter {
                what: "coarsest period (projector px)",
                value: periods[0],
                expected: "at least the projector extent along the fringe axis (one fringe across)",
            });
        }
        let c_lo = -0.5 - (periods[0] - extent_f) / 2.0;
        Ok(Self {
            periods: periods.to_vec(),
            ratios: periods.windows(2).map(|w| (w[0] / w[1]) as f32).collect(),
            lower: (2.0 * std::f64::consts::PI * c_lo / periods[0]) as f32,
            max_residual: PI / 2.0,
        })
    }

    /// The periods, coarse to fine.
    pub fn periods(&self) -> &[f64] {
        &self.periods
    }

    /// The finest period: the absolute phase is `2π c / finest_period()`.
    pub fn finest_period(&self) -> f64 {
        self.periods[self.periods.len() - 1]
    }

    /// Number of levels (wrapped phases per pixel).
    pub fn levels(&self) -> usize {
        self.periods.len()
    }

    /// The scalar kernel for one pixel: `wrapped[i]` is the wrapped phase of level `i`.
    /// Returns the finest absolute phase, or `NaN` (invalid input or inconsistent levels).
    #[inline]
    pub fn unwrap_pixel(&self, wrapped: &[f32]) -> f32 {
        let phi0 = wrapped[0];
        if !phi0.is_finite() {
            return f32::NAN;
        }
        let mut abs = single_period(phi0, self.lower);
        for (phi, &ratio) in wrapped[1..].iter().zip(&self.ratios) {
            if !phi.is_finite() {
                return f32::NAN;
            }
            let (fine, residual) = step(abs, ratio, *phi);
            if residual.abs() > self.max_residual {
                return f32::NAN;
            }
            abs = fine;
        }
        abs
    }

    /// The scalar oracle over a run of pixels: `wrapped[i][p]` is level `i` at pixel `p`.
    pub fn unwrap_scalar(&self, wrapped: &[&[f32]], out: &mut [f32]) {
        let mut px = [0f32; 16];
        let n = wrapped.len().min(16);
        for (p, o) in out.iter_mut().enumerate() {
            for (slot, w) in px.iter_mut().zip(wrapped) {
                *slot = w[p];
            }
            *o = self.unwrap_pixel(&px[..n]);
        }
    }

    /// [`unwrap_scalar`](Self::unwrap_scalar) over a whole image in parallel. Returns the
    /// number of `NaN` (invalid) output pixels.
    pub fn unwrap(&self, wrapped: &[&[f32]], out: &mut [f32]) -> Result<usize, PhaseError> {
        if wrapped.len() != self.levels() || wrapped.len() > 16 {
            return Err(PhaseError::ImageCount {
                expected: self.levels(),
                actual: wrapped.len(),
            });
        }
        for w in wrapped {
            check_len("wrapped phase", out.len(), w.len())?;
        }
        let chunk = 4096;
        out.par_chunks_mut(chunk).enumerate().for_each(|(j, o)| {
            let s = j * chunk;
            let e = s + o.len();
            let mut parts: [&[f32]; 16] = [&[]; 16];
            for (slot, w) in parts.iter_mut().zip(wrapped) {
                *slot = &w[s..e];
            }
            self.unwrap_scalar(&parts[..wrapped.len()], o);
        });
        Ok(out.iter().filter(|v| v.is_nan()).count())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn wrap(x: f64) -> f32 {
        ((x + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI)
            as f32
    }

    fn phase(c: f64, t: f64) -> f64 {
        2.0 * std::f64::consts::PI * c / t
    }

    proptest! {
        /// With noise inside each level's tolerance, the finest absolute phase is the true one
        /// (plus the fine noise), over the whole projector extent including its edge pixels.
        #[test]
        fn recovers_the_coordinate(c in -0.5f64..1139.5, n0 in -1.0f64..1.0, n1 in -1.0f64..1.0,
                                   n2 in -1.0f64..1.0) {
            let periods = [1200.0, 120.0, 24.0];
            let h = Hierarchy::new(&periods, 1140).unwrap();
            // each level's noise, scaled to the next level, stays within 0.4π (+ the next
            // level's own noise), inside both the rounding tolerance π and the residual limit π/2
            let pi = std::f64::consts::PI;
            let e0 = n0 * 0.4 * pi / 10.0;
            let e1 = n1 * 0.4 * pi / 5.0;
            let e2 = n2 * 0.05;
            let w = [wrap(phase(c, 1200.0) + e0), wrap(phase(c, 120.0) + e1), wrap(phase(c, 24.0) + e2)];
            let got = h.unwrap_pixel(&w) as f64;
            let want = phase(c, 24.0) + e2;
            prop_assert!((got - want).abs() < 2e-3, "c = {c}: {got} vs {want}");
        }

        /// The single-period step is exact over its range, including the wrap cut.
        #[test]
        fn single_period_is_absolute(c in -30.0f64..1169.4) {
            let h = Hierarchy::new(&[1200.0], 1140).unwrap();
            let got = h.unwrap_pixel(&[wrap(phase(c, 1200.0))]) as f64;
            prop_assert!((got - phase(c, 1200.0)).abs() < 1e-4);
        }
    }

    #[test]
    fn inconsistent_levels_and_nan_are_invalid() {
        let h = Hierarchy::new(&[1200.0, 120.0, 24.0], 1140).unwrap();
        let c = 500.0;
        let good = [
            wrap(phase(c, 1200.0)),
            wrap(phase(c, 120.0)),
            wrap(phase(c, 24.0)),
        ];
        assert!((h.unwrap_pixel(&good) as f64 - phase(c, 24.0)).abs() < 1e-3);
        // the middle level disagrees by half a fringe: residual π > π/2
        let bad = [good[0], wrap(phase(c, 120.0) + 3.1), good[2]];
        assert!(h.unwrap_pixel(&bad).is_nan());
        let nan = [good[0], f32::NAN, good[2]];
        assert!(h.unwrap_pixel(&nan).is_nan());
    }

    #[test]
    fn parallel_equals_scalar_and_bad_parameters_are_named() {
        let h = Hierarchy::new(&[960.0, 96.0, 24.0], 912).unwrap();
        let n = 10_000;
        let cs: Vec<f64> = (0..n).map(|i| i as f64 * 912.0 / n as f64 - 0.4).collect();
        let lv: Vec<Vec<f32>> = [960.0, 96.0, 24.0]
            .iter()
            .map(|&t| cs.iter().map(|&c| wrap(phase(c, t))).collect())
            .collect();
        let refs: Vec<&[f32]> = lv.iter().map(|v| v.as_slice()).collect();
        let mut a = vec![0f32; n];
        let mut b = vec![0f32; n];
        assert_eq!(h.unwrap(&refs, &mut a).unwrap(), 0);
        h.unwrap_scalar(&refs, &mut b);
        assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
        for (v, &c) in a.iter().zip(&cs) {
            assert!((*v as f64 * 24.0 / (2.0 * std::f64::consts::PI) - c).abs() < 1e-3);
        }
        let e = Hierarchy::new(&[900.0, 96.0], 912).unwrap_err().to_string();
        assert!(e.contains("extent"), "{e}");
        assert!(Hierarchy::new(&[960.0, 960.0], 912).is_err());
        assert!(Hierarchy::new(&[], 912).is_err());
        assert!(h.unwrap(&refs[..2], &mut a).is_err());
    }
}
