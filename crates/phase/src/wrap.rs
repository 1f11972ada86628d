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
//! A pixel where any image of the group reaches the saturation level has a clipped sinusoid.
//! With three steps its phase would be biased, so it gets `NaN`. With `N > 3` steps the
//! clipped samples are dropped while at least three remain, and `I'`, `I''` and `φ` are the
//! least-squares fit of `I' + X cos δ_k − Y sin δ_k` (`φ = atan2(Y, X)`) to the others; with
//! fewer than three left the pixel gets `NaN`.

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
    // indexed loops: the image stack is read by column (images[k][i]), which vectorises
    #[allow(clippy::needless_range_loop)]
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
        if clipped && n > 3 {
            if let Some((p, a, m)) = fit_unclipped(table, images, i, saturation) {
                phase[i] = p - table.offset;
                amplitude[i] = a;
                mean[i] = m;
                continue;
            }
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

/// Least-squares phase, amplitude and mean of pixel `i` from its samples below `saturation`
/// (at least three, with shifts that determine the fit); `None` otherwise.
#[cold]
fn fit_unclipped<T: Sample>(
    table: &ShiftTable,
    images: &[&[T]],
    i: usize,
    saturation: f32,
) -> Option<(f32, f32, f32)> {
    // normal equations of v = a + X cos δ − Y sin δ over the unclipped samples
    let mut m = [[0f64; 3]; 3];
    let mut r = [0f64; 3];
    let mut used = 0;
    for ((img, &cs), &sn) in images.iter().zip(&table.cos).zip(&table.sin) {
        let v = img[i].to_f32();
        if v >= saturation {
            continue;
        }
        used += 1;
        let row = [1.0, cs as f64, -(sn as f64)];
        for a in 0..3 {
            for b in 0..3 {
                m[a][b] += row[a] * row[b];
            }
            r[a] += row[a] * v as f64;
        }
    }
    if used < 3 {
        return None;
    }
    // Cramer's rule
    let det3 = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det3(&m);
    if d.abs() < 1e-6 * used as f64 {
        return None;
    }
    let mut sol = [0f64; 3];
    for (c, out) in sol.iter_mut().enumerate() {
        let mut mc = m;
        for (row, rv) in mc.iter_mut().zip(&r) {
            row[c] = *rv;
        }
        *out = det3(&mc) / d;
    }
    let (a, x, y) = (sol[0], sol[1], sol[2]);
    Some((y.atan2(x) as f32, (x * x + y * y).sqrt() as f32, a as f32))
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
    fn clipped_samples_are_dropped_when_enough_remain() {
        // 6 steps, a = 200, b = 100: the peaks clip at 255, the fit of the rest is exact
        for steps in [4usize, 6, 8] {
            let g = PhaseShiftGroup::new(FringeAxis::X, 36.0, steps);
            let t = ShiftTable::new(&g).unwrap();
            for phi in [-2.5f64, -1.0, 0.3, 1.7, 3.0] {
                let px: Vec<f32> = synth(&g, phi, 200.0, 100.0)
                    .iter()
                    .map(|v| v.min(255.0))
                    .collect();
                let clipped = px.iter().filter(|&&v| v >= 255.0).count();
                let imgs: Vec<Vec<f32>> = px.iter().map(|&v| vec![v]).collect();
                let refs: Vec<&[f32]> = imgs.iter().map(|v| v.as_slice()).collect();
                let (mut p, mut am, mut m) = ([0f32], [0f32], [0f32]);
                wrap_scalar(&t, &refs, 255.0, &mut p, &mut am, &mut m);
                if steps - clipped >= 3 {
                    assert!(
                        wrapped_diff(p[0] as f64, phi).abs() < 1e-3,
                        "{steps} {phi}: {}",
                        p[0]
                    );
                    assert!((am[0] - 100.0).abs() < 0.1 && (m[0] - 200.0).abs() < 0.1);
                } else {
                    assert!(p[0].is_nan());
                }
                if clipped == 0 {
                    continue;
                }
                // three steps never drop a sample
                let g3 = PhaseShiftGroup::new(FringeAxis::X, 36.0, 3);
                let t3 = ShiftTable::new(&g3).unwrap();
                let px3: Vec<Vec<f32>> = synth(&g3, phi, 200.0, 100.0)
                    .iter()
                    .map(|v| vec![v.min(255.0)])
                    .collect();
                let r3: Vec<&[f32]> = px3.iter().map(|v| v.as_slice()).collect();
                wrap_scalar(&t3, &r3, 255.0, &mut p, &mut am, &mut m);
                assert_eq!(p[0].is_nan(), px3.iter().any(|v| v[0] >= 255.0));
            }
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
