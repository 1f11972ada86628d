//! Phase-error compensation for non-sinusoidal fringes (projector gamma, defocused binary
//! patterns).
//!
//! An `N`-step phase computed from fringes that are not pure sinusoids carries a periodic error
//! `Δφ(φ)` — for three steps and a gamma projector mostly the third harmonic, a ripple three
//! (or six) times per fringe. Following the look-up-table approach of Zhang & Huang
//! ("Phase error compensation for a 3-D shape measurement system based on the phase-shifting
//! method", *Opt. Eng.* 46(6), 063601, 2007) and Zhang & Yau ("Generic nonsinusoidal phase
//! error correction for three-dimensional shape measurement using a digital video projector",
//! *Appl. Opt.* 46(1), 36–43, 2007), the error is removed with a table indexed by the measured
//! wrapped phase. The table is either
//!
//! * **calibrated**: built once with [`PhaseLut::from_phase`] from a capture of a flat board (or
//!   any scene spanning many fringes) and reused ([`Compensation::Lut`]); or
//! * **self-calibrated** per frame ([`Compensation::SelfCalibrated`]): the same construction on
//!   the frame's own phase. It rests on the true phase being uniformly distributed over a
//!   period across the modulated pixels (true when the scene spans many fringes), so that the
//!   measured phase's cumulative distribution `F` gives the correction, `φ' = 2π F(φ) + κ`,
//!   with `κ` making the mean correction zero.
//!
//! The correction is monotonic and periodic, applied to the finest phase-shift group of each
//! axis (the one that sets the accuracy; coarser levels only pick fringe orders).

use std::f32::consts::PI;

const TWO_PI: f32 = 2.0 * PI;

/// A periodic phase correction table over `[0, 2π)`.
#[derive(Clone, Debug, PartialEq)]
pub struct PhaseLut {
    /// Corrected phase at the bin edges `2π k / n`, `k = 0 … n` (the last is the first + 2π).
    table: Vec<f32>,
}

/// Which correction the decoder applies.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum Compensation {
    /// None.
    #[default]
    None,
    /// A table built from each frame's own phase.
    SelfCalibrated,
    /// A calibrated table.
    Lut(PhaseLut),
}

impl PhaseLut {
    /// Build the table from a wrapped phase map (any range; taken modulo 2π) over the pixels
    /// `use_pixel` accepts, with `bins` bins (16 to 65536). `None` with fewer than `50 · bins`
    /// pixels or an empty bin (the phase does not cover the period evenly enough).
    pub fn from_phase(
        phase: &[f32],
        use_pixel: impl Fn(usize) -> bool,
        bins: usize,
    ) -> Option<Self> {
        if !(16..=65536).contains(&bins) {
            return None;
        }
        let mut hist = vec![0u64; bins];
        let mut n = 0u64;
        for (i, &p) in phase.iter().enumerate() {
            if !p.is_finite() || !use_pixel(i) {
                continue;
            }
            let u = p.rem_euclid(TWO_PI);
            let b = ((u / TWO_PI * bins as f32) as usize).min(bins - 1);
            hist[b] += 1;
            n += 1;
        }
        if n < 50 * bins as u64 || hist.contains(&0) {
            return None;
        }
        let mut table = Vec::with_capacity(bins + 1);
        let mut acc = 0u64;
        table.push(0.0f32);
        for h in &hist {
            acc += h;
            table.push((TWO_PI as f64 * acc as f64 / n as f64) as f32);
        }
        // κ: zero mean correction over the period
        let mut mean = 0f64;
        for (k, t) in table[..bins].iter().enumerate() {
            let centre = (k as f64 + 0.5) / bins as f64 * TWO_PI as f64;
            let tc = 0.5 * (*t as f64 + table[k + 1] as f64);
            mean += tc - centre;
        }
        let kappa = (mean / bins as f64) as f32;
        for t in &mut table {
            *t -= kappa;
        }
        Some(Self { table })
    }

    /// The corrected phase of `p` (same 2π branch as `p`).
    #[inline]
    pub fn correct(&self, p: f32) -> f32 {
        if !p.is_finite() {
            return p;
        }
        let n = self.table.len() - 1;
        let u = p.rem_euclid(TWO_PI);
        let base = p - u;
        let x = u / TWO_PI * n as f32;
        let k = (x as usize).min(n - 1);
        let f = x - k as f32;
        base + self.table[k] * (1.0 - f) + self.table[k + 1] * f
    }

    /// Correct a phase map in place.
    pub fn apply(&self, phase: &mut [f32]) {
        for p in phase {
            *p = self.correct(*p);
        }
    }

    /// The largest correction (radians) the table makes.
    pub fn max_correction(&self) -> f32 {
        let n = self.table.len() - 1;
        self.table
            .iter()
            .enumerate()
            .map(|(k, t)| (t - TWO_PI * k as f32 / n as f32).abs())
            .fold(0.0, f32::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_distorted_uniform_phase_is_straightened() {
        // true phase uniform over many periods, measured with a third-harmonic error
        let err = |t: f32| 0.08 * (3.0 * t).sin() + 0.03 * (3.0 * t).cos();
        // exactly 25 periods, so the true phase is uniform over one
        let step = TWO_PI * 25.0 / 200_000.0;
        let truth: Vec<f32> = (0..200_000).map(|i| i as f32 * step - 40.0).collect();
        let measured: Vec<f32> = truth.iter().map(|&t| t + err(t)).collect();
        let lut = PhaseLut::from_phase(&measured, |_| true, 512).unwrap();
        assert!(
            (lut.max_correction() - 0.085).abs() < 0.02,
            "{}",
            lut.max_correction()
        );
        let (mut before, mut after) = (0f64, 0f64);
        for (&t, &m) in truth.iter().zip(&measured) {
            before = before.max((m - t).abs() as f64);
            after = after.max((lut.correct(m) - t).abs() as f64);
        }
        assert!(before > 0.08 && after < 0.01, "{before} → {after}");
        // too few pixels: no table
        assert!(PhaseLut::from_phase(&measured[..1000], |_| true, 512).is_none());
        assert!(PhaseLut::from_phase(&measured, |_| true, 4).is_none());
    }
}
