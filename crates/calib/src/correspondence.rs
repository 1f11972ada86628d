//! Camera → projector correspondence from absolute phase: the projector "captures" the board.
//!
//! Both axes are decoded by `fringecast_phase::correspondence::Decoder` — any set that encodes
//! the projector coordinate absolutely (multi-frequency phase shifting, Gray code + phase
//! shifting, a Gray code alone; 8- or 16-bit samples) — giving per camera pixel the projector
//! coordinate `c = Φ · T_fine / 2π` along that axis (`u^p` from vertical fringes, `v^p` from
//! horizontal ones), `NaN` where invalid (low amplitude, clipping, an unreliable code, levels
//! that disagree).
//!
//! At a board feature `(u, v)` (sub-pixel), the projector point is read from these maps by a
//! weighted least-squares fit of a quadratic `c(x, y)` over a `(2r+1)²` window centred on the
//! feature, evaluated at the feature: on a plane the map is smooth (a homography, plus lens
//! distortion), so the fit is unbiased while averaging the phase noise of ~`(2r+1)²` pixels.
//! The weights are the squared fringe amplitudes of the finest group (phase variance ∝
//! 1/amplitude²), so dark squares count less (equal weights for a Gray code alone). Pixels
//! farther than `outlier_px` from a first fit (a wrong fringe order, a specular spot) are
//! dropped and the fit repeated. With `radius = 0` this is plain bilinear interpolation of the
//! four neighbours.

use fringecast_core::PatternSet;
use fringecast_phase::correspondence::{Correspondence, DecodeConfig, Decoder};
use fringecast_phase::{Sample, Thresholds};

use crate::capture::check_board_patterns;
use crate::error::CalibError;

/// Options of decoding and sampling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DecodeOptions {
    /// Smallest fringe amplitude `I''` (DN) accepted in every group.
    pub min_amplitude: f32,
    /// Sample value at which the sensor clips.
    pub saturation: f32,
    /// Half size `r` of the sampling window (pixels); 0 = bilinear interpolation.
    pub radius: usize,
    /// Fraction of the window's pixels that must be valid.
    pub min_valid_fraction: f64,
    /// Distance (projector pixels) from the first fit beyond which a pixel is an outlier.
    pub outlier_px: f64,
}

impl Default for DecodeOptions {
    fn default() -> Self {
        Self {
            min_amplitude: Thresholds::BOARD.min_amplitude,
            saturation: 255.0,
            radius: 6,
            min_valid_fraction: 0.6,
            outlier_px: 1.0,
        }
    }
}

/// Per camera pixel, the projector coordinates and the weight of each.
#[derive(Clone, Debug)]
pub struct ProjectorMaps {
    pub width: usize,
    pub height: usize,
    /// `u^p` (projector column) per camera pixel, `NaN` where invalid.
    pub u: Vec<f32>,
    /// `v^p` (projector row) per camera pixel, `NaN` where invalid.
    pub v: Vec<f32>,
    /// Fine-group amplitude (DN) of the vertical fringes.
    pub amp_u: Vec<f32>,
    /// Fine-group amplitude (DN) of the horizontal fringes.
    pub amp_v: Vec<f32>,
}

/// Decode both projector coordinates. `images` are the fringe images in pattern-set order,
/// each `width × height`, on the sensor's own scale (`opts.min_amplitude` and
/// `opts.saturation` are in the same digital numbers).
pub fn decode<T: Sample>(
    patterns: &PatternSet,
    images: &[&[T]],
    width: usize,
    height: usize,
    opts: &DecodeOptions,
) -> Result<ProjectorMaps, CalibError> {
    check_board_patterns(patterns)?;
    let k = opts.saturation / 255.0;
    let cfg = DecodeConfig {
        min_amplitude: opts.min_amplitude,
        // board squares are dark and bright: the amplitude test alone (Thresholds::BOARD)
        min_modulation: Thresholds::BOARD.min_modulation,
        min_contrast: Thresholds::BOARD.min_contrast * k,
        min_code_contrast: Thresholds::BOARD.min_code_contrast * k,
        saturation: opts.saturation,
        // an isolated wrong fringe order (next to a Gray-code edge) is 1 period off: it would
        // drag the window's first fit away from every other pixel
        jump_fix: true,
        ..DecodeConfig::default()
    };
    let mut dec = Decoder::new(patterns, width, height, cfg)?;
    let mut c = Correspondence::default();
    dec.decode(images, &mut c)?;
    let n = width * height;
    let take = |coord: Option<Vec<f32>>, amp: Option<Vec<f32>>| {
        let coord = coord.unwrap_or_else(|| vec![f32::NAN; n]);
        let amp = amp.unwrap_or_else(|| vec![1.0; n]);
        (coord, amp)
    };
    let [ax, ay] = std::mem::take(&mut c.amplitude);
    let (u, amp_u) = take(c.x.take(), ax);
    let (v, amp_v) = take(c.y.take(), ay);
    Ok(ProjectorMaps {
        width,
        height,
        u,
        v,
        amp_u,
        amp_v,
    })
}

/// Why a feature has no projector point.
#[derive(Clone, Debug, PartialEq)]
pub enum SampleFailure {
    /// The feature is too close to the image border for the window.
    Border,
    /// Too few valid phase pixels around the feature.
    Invalid { valid: usize, needed: usize },
}

impl std::fmt::Display for SampleFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SampleFailure::Border => write!(f, "too close to the image border"),
            SampleFailure::Invalid { valid, needed } => {
                write!(
                    f,
                    "only {valid} valid phase pixels around it, expected at least {needed}"
                )
            }
        }
    }
}

/// Solve the symmetric positive 6×6 system `a x = b` (Cholesky); `None` if singular.
#[allow(clippy::needless_range_loop)]
fn solve6(a: &[[f64; 6]; 6], b: &[f64; 6]) -> Option<[f64; 6]> {
    let mut l = [[0f64; 6]; 6];
    for i in 0..6 {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if s.is_nan() || s <= 1e-12 * a[0][0].abs().max(1e-300) {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = [0f64; 6];
    for i in 0..6 {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    let mut x = [0f64; 6];
    for i in (0..6).rev() {
        let mut s = y[i];
        for k in i + 1..6 {
            s -= l[k][i] * x[k];
        }
        x[i] = s / l[i][i];
    }
    Some(x)
}

fn bilinear(
    map: &[f32],
    width: usize,
    height: usize,
    u: f64,
    v: f64,
) -> Result<f64, SampleFailure> {
    if !(u >= 0.0 && v >= 0.0 && u <= (width - 1) as f64 && v <= (height - 1) as f64) {
        return Err(SampleFailure::Border);
    }
    let (x0, y0) = (
        (u.floor() as usize).min(width.saturating_sub(2)),
        (v.floor() as usize).min(height.saturating_sub(2)),
    );
    let (fx, fy) = (u - x0 as f64, v - y0 as f64);
    let at = |x: usize, y: usize| map[y * width + x] as f64;
    let s = at(x0, y0) * (1.0 - fx) * (1.0 - fy)
        + at(x0 + 1, y0) * fx * (1.0 - fy)
        + at(x0, y0 + 1) * (1.0 - fx) * fy
        + at(x0 + 1, y0 + 1) * fx * fy;
    if s.is_finite() {
        Ok(s)
    } else {
        Err(SampleFailure::Invalid {
            valid: 0,
            needed: 4,
        })
    }
}

/// The value of `map` at sub-pixel `(u, v)` (see the module docs), weights `weight²`.
pub fn sample(
    map: &[f32],
    weight: &[f32],
    width: usize,
    height: usize,
    u: f64,
    v: f64,
    opts: &DecodeOptions,
) -> Result<f64, SampleFailure> {
    let r = opts.radius as i64;
    if r == 0 {
        return bilinear(map, width, height, u, v);
    }
    let (cx, cy) = (u.round() as i64, v.round() as i64);
    if !(u.is_finite() && v.is_finite())
        || cx - r < 0
        || cy - r < 0
        || cx + r >= width as i64
        || cy + r >= height as i64
    {
        return Err(SampleFailure::Border);
    }
    let side = (2 * r + 1) as usize;
    let needed = ((side * side) as f64 * opts.min_valid_fraction).ceil() as usize;
    let mut pts: Vec<(f64, f64, f64, f64)> = Vec::with_capacity(side * side);
    for y in cy - r..=cy + r {
        for x in cx - r..=cx + r {
            let i = y as usize * width + x as usize;
            let c = map[i];
            if c.is_finite() {
                let w = (weight[i] as f64).powi(2).max(1e-6);
                // coordinates scaled to about ±1 for conditioning
                pts.push((
                    (x as f64 - u) / r as f64,
                    (y as f64 - v) / r as f64,
                    c as f64,
                    w,
                ));
            }
        }
    }
    #[allow(clippy::needless_range_loop)]
    let fit = |pts: &[(f64, f64, f64, f64)], keep: &dyn Fn(usize) -> bool| -> Option<[f64; 6]> {
        let mut a = [[0f64; 6]; 6];
        let mut b = [0f64; 6];
        // subtract a reference so the normal equations stay well scaled
        let c0 = pts.first().map_or(0.0, |p| p.2);
        for (k, &(dx, dy, c, w)) in pts.iter().enumerate() {
            if !keep(k) {
                continue;
            }
            let f = [1.0, dx, dy, dx * dx, dx * dy, dy * dy];
            for i in 0..6 {
                b[i] += w * f[i] * (c - c0);
                for j in 0..=i {
                    a[i][j] += w * f[i] * f[j];
                }
            }
        }
        for i in 0..6 {
            for j in i + 1..6 {
                a[i][j] = a[j][i];
            }
        }
        let mut x = solve6(&a, &b)?;
        x[0] += c0;
        Some(x)
    };
    if pts.len() < needed {
        return Err(SampleFailure::Invalid {
            valid: pts.len(),
            needed,
        });
    }
    let eval = |x: &[f64; 6], dx: f64, dy: f64| {
        x[0] + x[1] * dx + x[2] * dy + x[3] * dx * dx + x[4] * dx * dy + x[5] * dy * dy
    };
    let first = fit(&pts, &|_| true).ok_or(SampleFailure::Invalid {
        valid: pts.len(),
        needed,
    })?;
    let inlier: Vec<bool> = pts
        .iter()
        .map(|p| (eval(&first, p.0, p.1) - p.2).abs() <= opts.outlier_px)
        .collect();
    let kept = inlier.iter().filter(|&&k| k).count();
    if kept == pts.len() {
        return Ok(first[0]);
    }
    if kept < needed {
        return Err(SampleFailure::Invalid {
            valid: kept,
            needed,
        });
    }
    let second = fit(&pts, &|k| inlier[k]).ok_or(SampleFailure::Invalid {
        valid: kept,
        needed,
    })?;
    Ok(second[0])
}

impl ProjectorMaps {
    /// The projector point `(u^p, v^p)` seen at camera pixel `(u, v)`.
    pub fn sample(&self, u: f64, v: f64, opts: &DecodeOptions) -> Result<[f64; 2], SampleFailure> {
        let up = sample(&self.u, &self.amp_u, self.width, self.height, u, v, opts)?;
        let vp = sample(&self.v, &self.amp_v, self.width, self.height, u, v, opts)?;
        Ok([up, vp])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quadratic_fit_recovers_a_smooth_map_and_ignores_outliers() {
        let (w, h) = (40, 30);
        let f = |x: f64, y: f64| 100.0 + 1.4 * x - 0.3 * y + 0.002 * x * x + 0.001 * x * y;
        let mut map: Vec<f32> = (0..w * h)
            .map(|i| f((i % w) as f64, (i / w) as f64) as f32)
            .collect();
        let weight = vec![50f32; w * h];
        // a wrong fringe order (24 px) and an invalid pixel near the feature
        map[15 * w + 21] += 24.0;
        map[14 * w + 19] = f32::NAN;
        let opts = DecodeOptions::default();
        let got = sample(&map, &weight, w, h, 20.3, 15.7, &opts).unwrap();
        assert!((got - f(20.3, 15.7)).abs() < 1e-3, "{got}");
        let bil = sample(
            &map,
            &weight,
            w,
            h,
            10.25,
            5.5,
            &DecodeOptions { radius: 0, ..opts },
        )
        .unwrap();
        assert!((bil - f(10.25, 5.5)).abs() < 0.01, "{bil}");
        assert_eq!(
            sample(&map, &weight, w, h, 2.0, 15.0, &opts),
            Err(SampleFailure::Border)
        );
        let nan = vec![f32::NAN; w * h];
        assert!(matches!(
            sample(&nan, &weight, w, h, 20.0, 15.0, &opts),
            Err(SampleFailure::Invalid { .. })
        ));
    }
}
