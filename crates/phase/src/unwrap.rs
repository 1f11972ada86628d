//! Absolute phase: the geometric constraint (Φmin), the enhanced two-frequency method, and the
//! median jump fix.
//!
//! # Geometric constraint (An, Hyun & Zhang 2016)
//!
//! For a camera pixel, the projector coordinate of the surface it sees moves monotonically with
//! depth. A reference map `Φref` (the phase that the plane `z = z_min` would have at each pixel,
//! computed from the calibration) bounds the absolute phase on one side:
//!
//! * [`Direction::Increasing`] (phase grows with depth): `Φ ∈ [Φref, Φref + 2π)`,
//!   `Φ = φ + 2π ⌈(Φref − φ) / 2π⌉`;
//! * [`Direction::Decreasing`]: `Φ ∈ (Φref − 2π, Φref]`, `Φ = φ + 2π ⌊(Φref − φ) / 2π⌋`.
//!
//! # Enhanced two-frequency
//!
//! The low-frequency phase (period `T2`) is made absolute by the constraint, then it fixes the
//! fringe order of the high-frequency phase (period `T1`) by rounding:
//! `k = round((Φ_l · T2/T1 − φ_h) / 2π)`, `Φ_h = φ_h + 2π k`. This succeeds while the noise of
//! `Φ_l` stays below `π · T1 / T2`.
//!
//! # Jump fix
//!
//! Isolated whole-period errors are removed with a 3×3 median: `Δk = round((Φ − median)/2π)`,
//! `Φ −= 2π Δk`. Only whole periods change; the fine phase is untouched.

use std::f32::consts::PI;

use rayon::prelude::*;

use crate::error::{check_len, PhaseError};
use crate::STRIP_ROWS;

const TWO_PI: f32 = 2.0 * PI;
const INV_TWO_PI: f32 = 1.0 / (2.0 * PI);

/// How the absolute phase at a camera pixel changes as the surface moves away from the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Direction {
    /// Phase grows with depth: the reference is a lower bound.
    Increasing,
    /// Phase shrinks with depth: the reference is an upper bound.
    Decreasing,
}

/// Absolute phase from a wrapped phase and the reference bound (scalar, one pixel).
#[inline(always)]
pub fn constrain(phi: f32, reference: f32, direction: Direction) -> f32 {
    let k = (reference - phi) * INV_TWO_PI;
    let k = match direction {
        Direction::Increasing => k.ceil(),
        Direction::Decreasing => k.floor(),
    };
    phi + TWO_PI * k
}

/// Parameters of the enhanced two-frequency method.
#[derive(Clone, Copy, Debug)]
pub struct TwoFrequency {
    /// `T2 / T1`.
    pub ratio: f32,
    pub direction: Direction,
    /// Pixels whose low-frequency phase lies within this fraction of a period of either end of
    /// the constrained range are counted as near the depth-range limit.
    pub limit_margin: f32,
}

impl TwoFrequency {
    /// Parameters for periods `t1 < t2`.
    pub fn new(t1: f64, t2: f64, direction: Direction) -> Result<Self, PhaseError> {
        if !(t1.is_finite() && t2.is_finite() && t1 > 0.0 && t2 > t1) {
            return Err(PhaseError::Parameter {
                what: "low/high period ratio T2/T1",
                value: t2 / t1,
                expected: "T2 > T1 > 0",
            });
        }
        Ok(Self {
            ratio: (t2 / t1) as f32,
            direction,
            limit_margin: 0.02,
        })
    }
}

/// The scalar oracle of the enhanced two-frequency method over a run of pixels. Writes the
/// absolute high-frequency phase and returns the number of valid pixels near the range limit.
/// `NaN` in either wrapped phase propagates to `NaN`.
pub fn two_frequency_scalar(
    p: &TwoFrequency,
    phi_h: &[f32],
    phi_l: &[f32],
    reference_l: &[f32],
    out: &mut [f32],
) -> usize {
    let mut near = 0;
    let lo = p.limit_margin;
    let hi = 1.0 - p.limit_margin;
    for i in 0..out.len() {
        let abs_l = constrain(phi_l[i], reference_l[i], p.direction);
        let frac = ((abs_l - reference_l[i]) * INV_TWO_PI).abs();
        near += usize::from(frac < lo || frac > hi);
        let k = ((abs_l * p.ratio - phi_h[i]) * INV_TWO_PI).round();
        out[i] = phi_h[i] + TWO_PI * k;
    }
    near
}

/// [`two_frequency_scalar`] over a whole image in parallel.
pub fn two_frequency(
    p: &TwoFrequency,
    phi_h: &[f32],
    phi_l: &[f32],
    reference_l: &[f32],
    out: &mut [f32],
) -> Result<usize, PhaseError> {
    let n = out.len();
    check_len("high-frequency phase", n, phi_h.len())?;
    check_len("low-frequency phase", n, phi_l.len())?;
    check_len("reference phase", n, reference_l.len())?;
    let chunk = 4096;
    Ok(out
        .par_chunks_mut(chunk)
        .enumerate()
        .map(|(j, o)| {
            let s = j * chunk;
            let e = s + o.len();
            two_frequency_scalar(p, &phi_h[s..e], &phi_l[s..e], &reference_l[s..e], o)
        })
        .sum())
}

/// Median of the finite values of a small array (lower median for even counts); `None` when
/// fewer than `min_count` values are finite.
#[inline]
fn median_finite(vals: &mut [f32; 9], n: usize, min_count: usize) -> Option<f32> {
    if n < min_count {
        return None;
    }
    let v = &mut vals[..n];
    // insertion sort: n ≤ 9
    for i in 1..v.len() {
        let x = v[i];
        let mut j = i;
        while j > 0 && v[j - 1] > x {
            v[j] = v[j - 1];
            j -= 1;
        }
        v[j] = x;
    }
    Some(v[(n - 1) / 2])
}

/// Jump fix of rows `y0 .. y0 + out.len()/width` (scalar oracle). Each output pixel looks at the
/// 3×3 neighbourhood of `phase` (the whole image); needs at least 5 finite values there.
pub fn jump_fix_rows(phase: &[f32], width: usize, height: usize, y0: usize, out: &mut [f32]) {
    let rows = out.len() / width;
    for r in 0..rows {
        let y = y0 + r;
        for x in 0..width {
            let c = phase[y * width + x];
            let o = &mut out[r * width + x];
            if !c.is_finite() {
                *o = c;
                continue;
            }
            let mut vals = [0f32; 9];
            let mut n = 0;
            for yy in y.saturating_sub(1)..=(y + 1).min(height - 1) {
                for xx in x.saturating_sub(1)..=(x + 1).min(width - 1) {
                    let v = phase[yy * width + xx];
                    if v.is_finite() {
                        vals[n] = v;
                        n += 1;
                    }
                }
            }
            *o = match median_finite(&mut vals, n, 5) {
                Some(m) => c - TWO_PI * ((c - m) * INV_TWO_PI).round(),
                None => c,
            };
        }
    }
}

/// The 3×3 median jump fix over a whole image, in parallel row strips. Returns the number of
/// pixels that changed by whole periods.
pub fn jump_fix(
    phase: &[f32],
    width: usize,
    height: usize,
    out: &mut [f32],
) -> Result<usize, PhaseError> {
    check_len("phase", width * height, phase.len())?;
    check_len("jump-fix output", width * height, out.len())?;
    out.par_chunks_mut(width * STRIP_ROWS)
        .enumerate()
        .for_each(|(j, o)| jump_fix_rows(phase, width, height, j * STRIP_ROWS, o));
    Ok(phase
        .iter()
        .zip(out.iter())
        .filter(|(a, b)| a.to_bits() != b.to_bits())
        .count())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn wrap(x: f32) -> f32 {
        (x + PI).rem_euclid(TWO_PI) - PI
    }

    proptest! {
        /// Inside the constrained range, the constraint recovers the absolute phase exactly
        /// (up to f32 rounding) in both directions.
        #[test]
        fn constraint_recovers_inside_range(reference in 0.0f32..60.0, frac in 0.001f32..0.999) {
            let truth = reference + frac * TWO_PI;
            let got = constrain(wrap(truth), reference, Direction::Increasing);
            prop_assert!((got - truth).abs() < 1e-3, "{got} vs {truth}");
            let truth = reference - frac * TWO_PI;
            let got = constrain(wrap(truth), reference, Direction::Decreasing);
            prop_assert!((got - truth).abs() < 1e-3, "{got} vs {truth}");
        }

        /// Two-frequency unwrapping returns the true fringe order whenever the low-frequency
        /// noise is within its tolerance π·T1/T2 (here 90 % of it) and the noisy low-frequency
        /// phase stays inside the constrained range (the noise is below 5 % of a period).
        #[test]
        fn two_frequency_recovers_order(c in 0.0f32..1140.0, z in 0.05f32..0.95,
                                        nl in -1.0f32..1.0, nh in -0.3f32..0.3) {
            let (t1, t2) = (36.0f32, 380.0f32);
            let truth_h = TWO_PI * c / t1;
            let truth_l = TWO_PI * c / t2;
            let reference = truth_l - z * TWO_PI;
            let tol = PI * t1 / t2 * 0.9 - nh.abs() * t1 / t2;
            let phi_l = wrap(truth_l + nl * tol);
            let phi_h = wrap(truth_h + nh);
            let p = TwoFrequency::new(t1 as f64, t2 as f64, Direction::Increasing).unwrap();
            let mut out = [0f32];
            two_frequency_scalar(&p, &[phi_h], &[phi_l], &[reference], &mut out);
            prop_assert!((out[0] - (truth_h + nh)).abs() < 2e-3, "{} vs {}", out[0], truth_h + nh);
        }
    }

    #[test]
    fn jump_fix_removes_isolated_period_errors_and_keeps_fine_phase() {
        let (w, h) = (20, 15);
        let truth: Vec<f32> = (0..w * h)
            .map(|i| 0.2 * (i % w) as f32 + 0.05 * (i / w) as f32 + 0.001 * ((i * 37 % 11) as f32))
            .collect();
        let mut bad = truth.clone();
        bad[5 * w + 7] += TWO_PI;
        bad[10 * w + 3] -= 2.0 * TWO_PI;
        bad[0] += TWO_PI; // corner: 4 values → not enough neighbours, left alone
        bad[3 * w + 12] = f32::NAN;
        let mut out = vec![0f32; w * h];
        let changed = jump_fix(&bad, w, h, &mut out).unwrap();
        assert_eq!(changed, 2);
        for i in 0..w * h {
            if i == 0 || i == 3 * w + 12 {
                continue;
            }
            assert!(
                (out[i] - truth[i]).abs() < 1e-5,
                "pixel {i}: {} vs {}",
                out[i],
                truth[i]
            );
        }
        assert!(out[3 * w + 12].is_nan());
        // parallel and scalar agree
        let mut scalar = vec![0f32; w * h];
        jump_fix_rows(&bad, w, h, 0, &mut scalar);
        assert!(scalar
            .iter()
            .zip(&out)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}
