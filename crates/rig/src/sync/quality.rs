//! The per-sequence quality check: does every image show the pattern it is assigned to?
//!
//! For each phase-shift group `g` of `N_g` images with shifts `δ_k`, per pixel
//!
//! ```text
//! I'_g = Σ I_k / N,   B = (2/N) Σ I_k cos δ_k,   D = (2/N) Σ I_k sin δ_k,   I''_g = √(B² + D²)
//! ```
//!
//! Every phase-shift pattern has the same mean (½ of full white), so the DC terms of all groups
//! agree up to noise; an image that shows another pattern moves its group's `I'` by about
//! `0.58 I''` (3 steps). Over the valid pixels `P` (no sample saturated, every group's `I''` at
//! least [`QualityOptions::min_modulation`]):
//!
//! ```text
//! dc_mismatch = Σ_P Σ_g |I'_g − mean_g I'_g|  /  Σ_P Σ_g I''_g          (needs ≥ 2 groups)
//! ls_residual = Σ_P Σ_{g: N≥4} rms_k(I_k − I'_g − B cos δ_k − D sin δ_k)  /  Σ_P Σ_{g: N≥4} I''_g
//! ```
//!
//! The sequence's quality value is `dc_mismatch` when the set has two or more phase-shift
//! groups, else `ls_residual` (one group of four or more steps), else there is none (one
//! three-step group: timing checks only). The residual is reported for every group of 4+ steps
//! but decides only without a DC check, because an uncompensated projector gamma puts the
//! pattern's second harmonic into it (about 0.18 at γ = 2.2 for 4 steps, as large as a wrong
//! image), while the DC terms of all groups move together with gamma. The sequence fails when
//! the value exceeds [`QualityOptions::limit`], or when fewer than
//! [`QualityOptions::min_valid_fraction`] of the examined pixels are valid (nothing modulated
//! to check against).

use fringecast_core::{PatternGroup, PatternSet};

use crate::{FrameData, RigError};

/// Thresholds of the quality check.
#[derive(Clone, Debug, PartialEq)]
pub struct QualityOptions {
    /// The largest acceptable quality value (dimensionless, see the module docs).
    pub limit: f64,
    /// The smallest modulation `I''` of a valid pixel, in DN of an 8-bit image (scaled by
    /// `full_scale / 255` for 16-bit data).
    pub min_modulation: f64,
    /// The smallest fraction of examined pixels that must be valid.
    pub min_valid_fraction: f64,
    /// The sample value at which 16-bit data saturates (4095 for Mono12, 65535 for Mono16);
    /// 8-bit data saturates at 255.
    pub full_scale_u16: f64,
    /// At most this many pixels are examined (a regular subsample of larger images).
    pub max_pixels: usize,
}

impl Default for QualityOptions {
    fn default() -> Self {
        Self {
            limit: DEFAULT_QUALITY_LIMIT,
            min_modulation: 3.0,
            min_valid_fraction: 0.01,
            full_scale_u16: 65535.0,
            max_pixels: 1 << 18,
        }
    }
}

/// The default [`QualityOptions::limit`] (see `docs/synchronisation.md` for how it was chosen).
pub const DEFAULT_QUALITY_LIMIT: f64 = 0.05;

/// The quality of one sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Quality {
    /// The DC-term mismatch across phase-shift groups (`None` with fewer than 2 groups).
    pub dc_mismatch: Option<f64>,
    /// The least-squares residual of the groups with 4 or more steps (`None` without any).
    pub ls_residual: Option<f64>,
    /// The fraction of examined pixels that were valid.
    pub valid_fraction: f64,
    /// Pixels examined.
    pub examined: usize,
}

impl Quality {
    /// The value compared with the limit: the DC mismatch when the set has two or more
    /// phase-shift groups, else the least-squares residual (a single group of 4 or more
    /// steps), else `None`.
    pub fn value(&self) -> Option<f64> {
        self.dc_mismatch.or(self.ls_residual)
    }

    /// `Err(reason)` when the sequence fails the check.
    pub fn check(&self, opts: &QualityOptions) -> Result<(), String> {
        if self.value().is_none() {
            return Ok(());
        }
        if self.valid_fraction < opts.min_valid_fraction {
            return Err(format!(
                "only {:.2}% of the pixels are modulated (expected at least {:.2}%): nothing \
                 to check the patterns against",
                100.0 * self.valid_fraction,
                100.0 * opts.min_valid_fraction
            ));
        }
        match self.value() {
            Some(v) if v.is_nan() || v > opts.limit => Err(format!(
                "quality {v:.3} above the limit {:.3} (dc mismatch {}, ls residual {}): an \
                 image shows the wrong pattern",
                opts.limit,
                fmt_opt(self.dc_mismatch),
                fmt_opt(self.ls_residual)
            )),
            _ => Ok(()),
        }
    }
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map_or_else(|| "n/a".into(), |v| format!("{v:.3}"))
}

struct GroupPlan {
    offset: usize,
    cos: Vec<f64>,
    sin: Vec<f64>,
}

/// The quality of one sequence's images (in pattern-set order, all 8-bit or all 16-bit).
pub fn sequence_quality(
    set: &PatternSet,
    images: &[FrameData],
    opts: &QualityOptions,
) -> Result<Quality, RigError> {
    if images.len() != set.image_count() {
        return Err(RigError::Config(format!(
            "quality check: {} images for a pattern set of {}",
            images.len(),
            set.image_count()
        )));
    }
    let mut plans = Vec::new();
    for (o, g) in set.group_offsets().into_iter().zip(&set.groups) {
        if let PatternGroup::PhaseShift(p) = g {
            plans.push(GroupPlan {
                offset: o,
                cos: p.shifts.iter().map(|d| d.cos()).collect(),
                sin: p.shifts.iter().map(|d| d.sin()).collect(),
            });
        }
    }
    let Some(first) = images.first() else {
        return Err(RigError::Config("quality check: no images".into()));
    };
    let size = first.size();
    if images.iter().any(|i| i.size() != size) {
        return Err(RigError::Config(
            "quality check: the images differ in size".into(),
        ));
    }
    match first {
        FrameData::U8(_) => {
            let v: Option<Vec<&[u8]>> = images
                .iter()
                .map(|i| match i {
                    FrameData::U8(p) => Some(p.as_slice()),
                    FrameData::U16(_) => None,
                })
                .collect();
            let v = v.ok_or_else(mixed)?;
            Ok(compute(&plans, &v, size, 255.0, opts))
        }
        FrameData::U16(_) => {
            let v: Option<Vec<&[u16]>> = images
                .iter()
                .map(|i| match i {
                    FrameData::U16(p) => Some(p.as_slice()),
                    FrameData::U8(_) => None,
                })
                .collect();
            let v = v.ok_or_else(mixed)?;
            Ok(compute(&plans, &v, size, opts.full_scale_u16, opts))
        }
    }
}

fn mixed() -> RigError {
    RigError::Config("quality check: the images mix 8-bit and 16-bit data".into())
}

fn compute<T: Copy + Into<f64>>(
    plans: &[GroupPlan],
    images: &[&[T]],
    (w, h): (usize, usize),
    full_scale: f64,
    opts: &QualityOptions,
) -> Quality {
    let step = (((w * h) as f64 / opts.max_pixels.max(1) as f64)
        .sqrt()
        .ceil() as usize)
        .max(1);
    let min_mod = opts.min_modulation * full_scale / 255.0;
    let (mut dc_num, mut dc_den, mut ls_num, mut ls_den) = (0.0, 0.0, 0.0, 0.0);
    let (mut examined, mut valid) = (0usize, 0usize);
    let has_ls = plans.iter().any(|p| p.cos.len() >= 4);
    let mut means = vec![0.0f64; plans.len()];
    let mut mods = vec![0.0f64; plans.len()];
    let mut rms = vec![0.0f64; plans.len()];
    for y in (0..h).step_by(step) {
        for x in (0..w).step_by(step) {
            let i = y * w + x;
            examined += 1;
            let mut ok = true;
            for (g, p) in plans.iter().enumerate() {
                let n = p.cos.len();
                let (mut sum, mut c, mut s) = (0.0, 0.0, 0.0);
                for k in 0..n {
                    let v: f64 = images[p.offset + k][i].into();
                    ok &= v < full_scale;
                    sum += v;
                    c += v * p.cos[k];
                    s += v * p.sin[k];
                }
                let nf = n as f64;
                let (mean, b, d) = (sum / nf, 2.0 * c / nf, 2.0 * s / nf);
                means[g] = mean;
                mods[g] = (b * b + d * d).sqrt();
                ok &= mods[g] >= min_mod;
                if n >= 4 {
                    let mut r2 = 0.0;
                    for k in 0..n {
                        let v: f64 = images[p.offset + k][i].into();
                        let r = v - mean - b * p.cos[k] - d * p.sin[k];
                        r2 += r * r;
                    }
                    rms[g] = (r2 / nf).sqrt();
                }
            }
            if !ok {
                continue;
            }
            valid += 1;
            let avg = means.iter().sum::<f64>() / means.len() as f64;
            for (g, p) in plans.iter().enumerate() {
                dc_num += (means[g] - avg).abs();
                dc_den += mods[g];
                if p.cos.len() >= 4 {
                    ls_num += rms[g];
                    ls_den += mods[g];
                }
            }
        }
    }
    let ratio = |n: f64, d: f64| if d > 0.0 { n / d } else { f64::INFINITY };
    Quality {
        dc_mismatch: (plans.len() >= 2).then(|| ratio(dc_num, dc_den)),
        ls_residual: has_ls.then(|| ratio(ls_num, ls_den)),
        valid_fraction: if examined > 0 {
            valid as f64 / examined as f64
        } else {
            0.0
        },
        examined,
    }
}

/// The mean sample value of a frame, over a regular subsample of at most 65536 pixels.
pub fn frame_mean(f: &FrameData) -> f64 {
    fn mean<T: Copy + Into<f64>>(v: &[T]) -> f64 {
        if v.is_empty() {
            return 0.0;
        }
        let step = (v.len() / 65536).max(1);
        let (mut s, mut n) = (0.0, 0usize);
        for x in v.iter().step_by(step) {
            s += (*x).into();
            n += 1;
        }
        s / n as f64
    }
    match f {
        FrameData::U8(p) => mean(p.as_slice()),
        FrameData::U16(p) => mean(p.as_slice()),
    }
}
