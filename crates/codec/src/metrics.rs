//! Evaluation metrics: bytes per frame and ratio versus OBJ, and the error of decoded 3D
//! against a reference (the uncompressed reconstruction, or the ground truth).
//!
//! # Comparison rule
//!
//! * The **reference mask** is the set of pixels with a finite reference point. It is eroded by
//!   `erosion` pixels with a `(2·erosion+1)²` square, counting pixels outside the image as
//!   invalid; this excludes object boundaries (and the image border), where mixed pixels and
//!   the 3×3 jump-fix / demosaic footprints give the "boundary outliers" the paper excludes.
//! * **compared**: pixels in the eroded reference mask with a finite decoded point.
//! * **missing**: pixels in the eroded reference mask without a decoded point.
//! * **extra**: pixels with a decoded point where the (uneroded) reference has none.
//! * **outliers**: compared pixels whose 3D distance exceeds `outlier_mm` (default 1 mm). They
//!   are *included* in the main statistics and counted; the `inlier_*` fields give the same
//!   statistics without them, for comparison with numbers that exclude outliers.
//! * Statistics are over compared pixels: mean and (population) standard deviation of `|Δz|`
//!   and of the 3D distance `|ΔX|`, RMS and maximum of `|ΔX|`, all in millimetres.

use serde::{Deserialize, Serialize};

use crate::error::{check_len, CodecError};

/// Options of [`compare_with`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CompareOptions {
    /// Erosion of the reference mask (pixels).
    pub erosion: usize,
    /// 3D distance above which a compared pixel counts as an outlier (mm).
    pub outlier_mm: f64,
}

impl Default for CompareOptions {
    fn default() -> Self {
        Self {
            erosion: 2,
            outlier_mm: 1.0,
        }
    }
}

/// Mean and standard deviation of a sample.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    pub mean: f64,
    pub std: f64,
}

#[derive(Default)]
struct Acc {
    n: u64,
    mean: f64,
    m2: f64,
}

impl Acc {
    fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
    }
    fn get(&self) -> MeanStd {
        if self.n == 0 {
            return MeanStd {
                mean: f64::NAN,
                std: f64::NAN,
            };
        }
        MeanStd {
            mean: self.mean,
            std: (self.m2 / self.n as f64).sqrt(),
        }
    }
}

/// The error of decoded 3D against a reference (see the module docs for the rule).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    pub options: CompareOptions,
    /// Pixels valid in the reference (before erosion).
    pub reference_valid: usize,
    /// Pixels in the eroded reference mask.
    pub eroded_valid: usize,
    pub compared: usize,
    pub missing: usize,
    pub extra: usize,
    pub outliers: usize,
    /// `|Δz|` over compared pixels (mm).
    pub abs_dz: MeanStd,
    /// 3D distance over compared pixels (mm).
    pub dist: MeanStd,
    pub rms_dist: f64,
    pub max_dist: f64,
    /// `|Δz|` over compared pixels that are not outliers (mm).
    pub inlier_abs_dz: MeanStd,
    /// 3D distance over compared pixels that are not outliers (mm).
    pub inlier_dist: MeanStd,
}

/// Erode a 0/1 mask by `r` pixels with a square, outside counting as 0 (scalar, separable).
pub fn erode_mask(mask: &[u8], width: usize, height: usize, r: usize) -> Vec<u8> {
    if r == 0 {
        return mask.to_vec();
    }
    // A pixel survives a 1-D pass when all pixels within ±r along the line are set and inside.
    let pass = |src: &[u8], len: usize, count: usize, stride: usize, step: usize| -> Vec<u8> {
        let mut out = vec![0u8; src.len()];
        for l in 0..count {
            let base = l * stride;
            let mut run = 0usize; // consecutive set samples ending at i
            let mut runs = vec![0usize; len];
            for (i, slot) in runs.iter_mut().enumerate() {
                run = if src[base + i * step] != 0 {
                    run + 1
                } else {
                    0
                };
                *slot = run;
            }
            for i in 0..len {
                if i >= r && i + r < len && runs[i + r] > 2 * r {
                    out[base + i * step] = 1;
                }
            }
        }
        out
    };
    let h = pass(mask, width, height, width, 1);
    pass(&h, height, width, 1, width)
}

/// [`compare_with`] with the default outlier threshold (1 mm).
pub fn compare(
    reference_xyz: &[f32],
    decoded_xyz: &[f32],
    width: usize,
    height: usize,
    erosion: usize,
) -> Result<ErrorStats, CodecError> {
    compare_with(
        reference_xyz,
        decoded_xyz,
        width,
        height,
        &CompareOptions {
            erosion,
            ..CompareOptions::default()
        },
    )
}

/// Compare interleaved XYZ maps (mm, NaN invalid) of one `width × height` frame.
pub fn compare_with(
    reference_xyz: &[f32],
    decoded_xyz: &[f32],
    width: usize,
    height: usize,
    opts: &CompareOptions,
) -> Result<ErrorStats, CodecError> {
    let n = width * height;
    check_len("reference XYZ length", 3 * n, reference_xyz.len())?;
    check_len("decoded XYZ length", 3 * n, decoded_xyz.len())?;
    if !(opts.outlier_mm.is_finite() && opts.outlier_mm > 0.0) {
        return Err(CodecError::Parameter {
            what: "outlier threshold (mm)",
            value: opts.outlier_mm,
            expected: "a positive distance",
        });
    }
    let ok = |p: &[f32]| p.iter().all(|v| v.is_finite());
    let mask: Vec<u8> = reference_xyz
        .chunks_exact(3)
        .map(|p| u8::from(ok(p)))
        .collect();
    let eroded = erode_mask(&mask, width, height, opts.erosion);
    let (mut dz, mut dd, mut idz, mut idd) = (
        Acc::default(),
        Acc::default(),
        Acc::default(),
        Acc::default(),
    );
    let (mut missing, mut extra, mut outliers) = (0, 0, 0);
    let (mut sq, mut max) = (0.0f64, 0.0f64);
    for i in 0..n {
        let r = &reference_xyz[3 * i..3 * i + 3];
        let d = &decoded_xyz[3 * i..3 * i + 3];
        let dv = ok(d);
        if mask[i] == 0 {
            extra += usize::from(dv);
            continue;
        }
        if eroded[i] == 0 {
            continue;
        }
        if !dv {
            missing += 1;
            continue;
        }
        let e: [f64; 3] = [0, 1, 2].map(|k| d[k] as f64 - r[k] as f64);
        let dist = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
        dz.push(e[2].abs());
        dd.push(dist);
        sq += dist * dist;
        max = max.max(dist);
        if dist > opts.outlier_mm {
            outliers += 1;
        } else {
            idz.push(e[2].abs());
            idd.push(dist);
        }
    }
    let compared = dd.n as usize;
    Ok(ErrorStats {
        options: *opts,
        reference_valid: mask.iter().map(|&m| m as usize).sum(),
        eroded_valid: eroded.iter().map(|&m| m as usize).sum(),
        compared,
        missing,
        extra,
        outliers,
        abs_dz: dz.get(),
        dist: dd.get(),
        rms_dist: if compared > 0 {
            (sq / compared as f64).sqrt()
        } else {
            f64::NAN
        },
        max_dist: if compared > 0 { max } else { f64::NAN },
        inlier_abs_dz: idz.get(),
        inlier_dist: idd.get(),
    })
}

/// Size of one encoded frame against its OBJ.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RateStats {
    /// Bytes of the encoded frame (container included: header, parameters, embedded
    /// calibration if any).
    pub encoded_bytes: usize,
    /// Bytes of the OBJ of the same frame ([`obj_bytes`](crate::obj::obj_bytes), the text file
    /// only, without material or texture image).
    pub obj_bytes: usize,
    /// `obj_bytes / encoded_bytes`.
    pub ratio: f64,
    /// Encoded bits per camera pixel.
    pub bits_per_pixel: f64,
}

impl RateStats {
    pub fn new(encoded_bytes: usize, obj_bytes: usize, pixels: usize) -> Self {
        Self {
            encoded_bytes,
            obj_bytes,
            ratio: obj_bytes as f64 / encoded_bytes.max(1) as f64,
            bits_per_pixel: 8.0 * encoded_bytes as f64 / pixels.max(1) as f64,
        }
    }

    /// Bit rate (megabits per second) at `fps` frames per second.
    pub fn mbps(&self, fps: f64) -> f64 {
        self.encoded_bytes as f64 * 8.0 * fps / 1e6
    }
}

/// The evaluation of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameEval {
    pub rate: RateStats,
    /// Decoded against the uncompressed reconstruction.
    pub vs_reconstruction: ErrorStats,
    /// Decoded against the ground truth, when present.
    pub vs_truth: Option<ErrorStats>,
    /// The uncompressed reconstruction against the ground truth (the capture's own error),
    /// when present.
    pub reconstruction_vs_truth: Option<ErrorStats>,
}
