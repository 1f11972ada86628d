//! Texture: grey to RGB, and Bayer demosaicing by Malvar–He–Cutler (ICASSP 2004) — fixed 5×5
//! gradient-corrected bilinear kernels. Borders use mirror (reflect-101) indexing, which keeps
//! the colour-filter phase.

use rayon::prelude::*;

use fringecast_core::CfaPattern;

use crate::error::{check_len, PhaseError};
use crate::STRIP_ROWS;

#[inline(always)]
fn to_u8(v: f32) -> u8 {
    // NaN → 0 by the saturating cast
    v.round().clamp(0.0, 255.0) as u8
}

/// Grey `f32` image → interleaved RGB8 (R = G = B), rounding and clamping to 0–255.
pub fn grey_to_rgb(grey: &[f32], scale: f32, out_rgb: &mut [u8]) -> Result<(), PhaseError> {
    check_len("RGB texture", grey.len() * 3, out_rgb.len())?;
    out_rgb
        .par_chunks_mut(3 * 4096)
        .zip(grey.par_chunks(4096))
        .for_each(|(o, g)| {
            for (px, &v) in o.chunks_exact_mut(3).zip(g) {
                let b = to_u8(v * scale);
                px.copy_from_slice(&[b, b, b]);
            }
        });
    Ok(())
}

#[inline(always)]
fn mirror(i: isize, n: usize) -> usize {
    let n = n as isize;
    let mut i = i;
    if i < 0 {
        i = -i;
    }
    if i >= n {
        i = 2 * (n - 1) - i;
    }
    i.clamp(0, n - 1) as usize
}

/// Demosaic rows `y0 ..` of a raw Bayer image (scalar oracle) into interleaved RGB8.
pub fn demosaic_mhc_rows(
    raw: &[f32],
    width: usize,
    height: usize,
    cfa: CfaPattern,
    scale: f32,
    y0: usize,
    out_rgb: &mut [u8],
) {
    let at = |x: isize, y: isize| raw[mirror(y, height) * width + mirror(x, width)];
    let rows = out_rgb.len() / (3 * width);
    for r in 0..rows {
        let y = y0 + r;
        for x in 0..width {
            let (xi, yi) = (x as isize, y as isize);
            let c = at(xi, yi);
            let ch = cfa.channel_at(x, y);
            // Common neighbourhood sums.
            let n4 = at(xi - 1, yi) + at(xi + 1, yi) + at(xi, yi - 1) + at(xi, yi + 1);
            let far4 = at(xi - 2, yi) + at(xi + 2, yi) + at(xi, yi - 2) + at(xi, yi + 2);
            let diag =
                at(xi - 1, yi - 1) + at(xi + 1, yi - 1) + at(xi - 1, yi + 1) + at(xi + 1, yi + 1);
            let h2 = at(xi - 1, yi) + at(xi + 1, yi);
            let v2 = at(xi, yi - 1) + at(xi, yi + 1);
            let hfar = at(xi - 2, yi) + at(xi + 2, yi);
            let vfar = at(xi, yi - 2) + at(xi, yi + 2);
            let mut rgb = [0f32; 3];
            if ch == 1 {
                // Green site: the horizontal neighbours carry one of R/B, the vertical the other.
                let hch = cfa.channel_at(x + 1, y);
                let vch = 2 - hch;
                let row_k = (5.0 * c + 4.0 * h2 - diag - hfar + 0.5 * vfar) / 8.0;
                let col_k = (5.0 * c + 4.0 * v2 - diag - vfar + 0.5 * hfar) / 8.0;
                rgb[1] = c;
                rgb[hch] = row_k;
                rgb[vch] = col_k;
            } else {
                // Red or blue site.
                let g = (4.0 * c + 2.0 * n4 - far4) / 8.0;
                let other = (6.0 * c + 2.0 * diag - 1.5 * far4) / 8.0;
                rgb[ch] = c;
                rgb[1] = g;
                rgb[2 - ch] = other;
            }
            let o = &mut out_rgb[(r * width + x) * 3..(r * width + x) * 3 + 3];
            o[0] = to_u8(rgb[0] * scale);
            o[1] = to_u8(rgb[1] * scale);
            o[2] = to_u8(rgb[2] * scale);
        }
    }
}

/// Demosaic a raw Bayer image (`f32`, e.g. the mean of the fringe images) into interleaved RGB8
/// with Malvar–He–Cutler, in parallel row strips. `scale` multiplies values before rounding.
pub fn demosaic_mhc(
    raw: &[f32],
    width: usize,
    height: usize,
    cfa: CfaPattern,
    scale: f32,
    out_rgb: &mut [u8],
) -> Result<(), PhaseError> {
    check_len("Bayer image", width * height, raw.len())?;
    check_len("RGB texture", width * height * 3, out_rgb.len())?;
    if width < 3 || height < 3 {
        return Err(PhaseError::Parameter {
            what: "Bayer image side",
            value: width.min(height) as f64,
            expected: "at least 3 pixels",
        });
    }
    out_rgb
        .par_chunks_mut(width * 3 * STRIP_ROWS)
        .enumerate()
        .for_each(|(j, o)| demosaic_mhc_rows(raw, width, height, cfa, scale, j * STRIP_ROWS, o));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mosaic(
        w: usize,
        h: usize,
        cfa: CfaPattern,
        f: impl Fn(usize, usize) -> [f32; 3],
    ) -> Vec<f32> {
        (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                f(x, y)[cfa.channel_at(x, y)]
            })
            .collect()
    }

    #[test]
    fn constant_colour_is_exact_for_every_layout() {
        let (w, h) = (16, 12);
        for cfa in [
            CfaPattern::Rggb,
            CfaPattern::Bggr,
            CfaPattern::Grbg,
            CfaPattern::Gbrg,
        ] {
            let raw = mosaic(w, h, cfa, |_, _| [200.0, 120.0, 40.0]);
            let mut out = vec![0u8; w * h * 3];
            demosaic_mhc(&raw, w, h, cfa, 1.0, &mut out).unwrap();
            for px in out.chunks_exact(3) {
                assert_eq!(px, &[200, 120, 40], "{cfa:?}");
            }
        }
    }

    #[test]
    fn smooth_colour_ramp_is_close() {
        let (w, h) = (64, 48);
        let f = |x: usize, y: usize| {
            [
                60.0 + 2.0 * x as f32,
                100.0 + 1.5 * y as f32,
                180.0 - 1.0 * x as f32 - 0.5 * y as f32,
            ]
        };
        let raw = mosaic(w, h, CfaPattern::Rggb, f);
        let mut out = vec![0u8; w * h * 3];
        demosaic_mhc(&raw, w, h, CfaPattern::Rggb, 1.0, &mut out).unwrap();
        let mut worst = 0f32;
        for y in 2..h - 2 {
            for x in 2..w - 2 {
                let t = f(x, y);
                for c in 0..3 {
                    worst = worst.max((out[(y * w + x) * 3 + c] as f32 - t[c]).abs());
                }
            }
        }
        assert!(worst <= 1.0, "worst interior error {worst}");
    }
}
