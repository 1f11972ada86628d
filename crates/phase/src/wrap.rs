//! Wrapped phase, amplitude (`I''`) and mean intensity (`I'`) of an N-step phase-shift group.
//!
//! With `I_k = I' + I'' cos(φ + δ_k)` and equally spaced `δ_k`:
//!
//! ```text
//! S = Σ I_k sin δ_k,  C = Σ I_k cos δ_k
//! φ = atan2(−S, C) − φ0,   I'' = (2/N) √(S² + C²),   I' = Σ I_k / N
//! ```
//!
//! For the default three-step shifts `(−2π/3, 0, 2π/3)` this is
//! `φ = atan2(√3 (I1 − I3), 2 I2 − I1 − I3)` and `I'' = √(3 (I1 − I3)² + (2 I2 − I1 − I3)²) / 3`.
//! The data modulation is `γ = I'' / I'`.
//!
//! A pixel where any image of the group reaches the saturation level gets `NaN` phase: its
//! sinusoid was clipped, so its phase is biased.

use rayon::prelude::*;

use fringecast_core::PhaseShiftGroup;

use crate::error::{check_len, PhaseError};
use crate::{Sample, STRIP_ROWS};

/// Per-group constants of the wrapped-phase kernel.
#[derive(Clone, Debug)]
pub struct ShiftTable {
    sin: Vec<f32>,
    cos: Vec<f32>,
    offset: f32,
    inv_n: f32,
}

impl ShiftTable {
    /// The table for a validated group.
    pub fn new(group: &PhaseShiftGroup) -> Result<Self, PhaseError> {
        group.validate()?;
        Ok(Self {
            sin: group.shifts.iter().map(|d| d.sin() as f32).collect(),
            cos: group.shifts.iter().map(|d| d.cos() as f32).collect(),
            offset: group.phase_offset as f32,
            inv_n: 1.0 / group.steps as f32,
        })
    }

    /// Number of images the group has.
    pub fn steps(&self) -> usize {
        self.sin.len()
    }
}

/// Outputs of [`wrap`] for one group; every slice has one element per pixel.
#[derive(Debug)]
pub struct Wrapped<'a> {
    /// Wrapped phase (radians), congruent to `2π c / T` mod `2π`; `NaN` where saturated.
    pub phase: &'a mut [f32],
    /// Fringe amplitude `I''` (DN).
    pub amplitude: &'a mut [f32],
    /// Mean intensity `I'` (DN).
    pub mean: &'a mut [f32],
}

/// The scalar oracle: wrapped phase, amplitude and mean for pixels `images[k][i]`.
pub fn wrap_scalar<T: Sample>(
    table: &ShiftTable,
    images: &[&[T]],
    saturation: f32,
    phase: &mut [f32],
    amplitude: &mut [f32],
    mean: &mut [f32],
) {
    let n = table.steps();
    for i in 0..phase.len() {
        let (mut s, mut c, mut sum) = (0.0f32, 0.0f32, 0.0f32);
        let mut clipped = false;
        for k in 0..n {
            let v = images[k][i].to_f32();
            clipped |= v >= saturation;
            s += v * table.sin[k];
            c += v * table.cos[k];
            sum += v;
        }
        phase[i] = if clipped {
            f32::NAN
        } else {
            (-s).atan2(c) - table.offset
        };
        amplitude[i] = 2.0 * table.inv_n * (s * s + c * c).sqrt();
        mean[i] = sum * table.inv_n;
    }
}

/// Wrapped phase, amplitude and mean of a whole image, in parallel row strips. `images` holds
/// the group's `N` captures in order, each `width · rows` pixels. `saturation` is the sample
/// value at which a sensor clips (255 for 8-bit); use `f32::INFINITY` to disable the test.
pub fn wrap<T: Sample>(
    table: &ShiftTable,
    images: &[&[T]],
    width: usize,
    saturation: f32,
    out: Wrapped<'_>,
) -> Result<(), PhaseError> {
    if images.len() != table.steps() {
        return Err(PhaseError::ImageCount {
            expected: table.steps(),
            actual: images.len(),
        });
    }
    let len = out.phase.len();
    for img in images {
        check_len("fringe image", len, img.len())?;
    }
    check_len("amplitude", len, out.amplitude.len())?;
    check_len("mean", len, out.mean.len())?;
    if width == 0 || !len.is_multiple_of(width) {
        return Err(PhaseError::Parameter {
            what: "image width",
            value: width as f64,
            expected: "a non-zero divisor of the buffer length",
        });
    }
    let strip = width * STRIP_ROWS;
    out.phase
        .par_chunks_mut(strip)
        .zip(out.amplitude.par_chunks_mut(strip))
        .zip(out.mean.par_chunks_mut(strip))
        .enumerate()
        .for_each(|(j, ((p, a), m))| {
            let start = j * strip;
            let end = start + p.len();
            let mut parts: [&[T]; 64] = [&[]; 64];
            for (slot, img) in parts.iter_mut().zip(images) {
                *slot = &img[start..end];
            }
            wrap_scalar(table, &parts[..images.len()], saturation, p, a, m);
        });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use fringecast_core::FringeAxis;
    use proptest::prelude::*;
    use std::f64::consts::PI;

    fn synth(group: &PhaseShiftGroup, phi: f64, a: f64, b: f64) -> Vec<f32> {
        group
            .shifts
            .iter()
            .map(|d| (a + b * (phi + group.phase_offset + d).cos()) as f32)
            .collect()
    }

    fn wrapped_diff(a: f64, b: f64) -> f64 {
        (a - b + PI).rem_euclid(2.0 * PI) - PI
    }

    proptest! {
        #[test]
        fn recovers_generating_phase(phi in -10.0f64..10.0, a in 40.0f64..200.0, frac in 0.05f64..0.95,
                                     steps in 3usize..9, offset in -1.0f64..1.0) {
            let mut g = PhaseShiftGroup::new(FringeAxis::X, 36.0, steps);
            g.phase_offset = offset;
            let b = a * frac;
            let px = synth(&g, phi, a, b);
            let imgs: Vec<Vec<f32>> = px.iter().map(|&v| vec![v]).collect();
            let refs: Vec<&[f32]> = imgs.iter().map(|v| v.as_slice()).collect();
            let t = ShiftTable::new(&g).unwrap();
            let (mut p, mut am, mut m) = ([0f32], [0f32], [0f32]);
            wrap_scalar(&t, &refs, f32::INFINITY, &mut p, &mut am, &mut m);
            prop_assert!(wrapped_diff(p[0] as f64, phi).abs() < 1e-4, "phase {} vs {}", p[0], phi);
            prop_assert!((am[0] as f64 - b).abs() < 1e-3 * a);
            prop_assert!((m[0] as f64 - a).abs() < 1e-3 * a);
        }
    }

    #[test]
    fn matches_the_closed_three_step_formula() {
        let g = PhaseShiftGroup::new(FringeAxis::X, 36.0, 3);
        let t = ShiftTable::new(&g).unwrap();
        let (i1, i2, i3) = (100.0f32, 180.0f32, 40.0f32);
        let (mut p, mut a, mut m) = ([0f32], [0f32], [0f32]);
        wrap_scalar(
            &t,
            &[&[i1][..], &[i2], &[i3]],
            f32::INFINITY,
            &mut p,
            &mut a,
            &mut m,
        );
        let want = (3f32.sqrt() * (i1 - i3)).atan2(2.0 * i2 - i1 - i3);
        assert!((p[0] - want).abs() < 1e-5);
        let amp = (3.0 * (i1 - i3).powi(2) + (2.0 * i2 - i1 - i3).powi(2)).sqrt() / 3.0;
        assert!((a[0] - amp).abs() < 1e-3);
        assert!((m[0] - 320.0 / 3.0).abs() < 1e-4);
    }

    #[test]
    fn saturated_pixels_are_invalid_and_parallel_equals_scalar() {
        let g = PhaseShiftGroup::new(FringeAxis::X, 36.0, 3);
        let t = ShiftTable::new(&g).unwrap();
        let (w, h) = (37, 41);
        let imgs: Vec<Vec<u8>> = (0..3)
            .map(|k| (0..w * h).map(|i| ((i * 7 + k * 50) % 256) as u8).collect())
            .collect();
        let refs: Vec<&[u8]> = imgs.iter().map(|v| v.as_slice()).collect();
        let mut a = vec![0f32; w * h];
        let (mut p1, mut a1, mut m1) = (a.clone(), a.clone(), a.clone());
        wrap(
            &t,
            &refs,
            w,
            255.0,
            Wrapped {
                phase: &mut p1,
                amplitude: &mut a1,
                mean: &mut m1,
            },
        )
        .unwrap();
        let (mut p2, mut m2) = (a.clone(), a.clone());
        wrap_scalar(&t, &refs, 255.0, &mut p2, &mut a, &mut m2);
        for i in 0..w * h {
            assert!(p1[i].to_bits() == p2[i].to_bits(), "pixel {i}");
            let clipped = refs.iter().any(|r| r[i] == 255);
            assert_eq!(p1[i].is_nan(), clipped);
        }
        assert_eq!(a1, a);
        assert_eq!(m1, m2);
        let short = vec![0u8; 10];
        let e = wrap(
            &t,
            &[&short[..], &short, &short],
            w,
            255.0,
            Wrapped {
                phase: &mut p1,
                amplitude: &mut a1,
                mean: &mut m1,
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("expected"), "{e}");
    }
}
