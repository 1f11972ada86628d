//! Codec parameters: everything a decoder needs besides the calibration, serialised as JSON
//! into every encoded frame ([`FrameHeader`]).

use serde::{Deserialize, Serialize};

use fringecast_core::{Calibration, CfaPattern, FringeAxis};

use crate::error::CodecError;
use crate::layout::FrameLayout;

/// The `format` field of every fringecast frame header.
pub const FORMAT_NAME: &str = "fringecast-frame";
/// The header version this crate writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Default safety margin on each side of the decodable range, in `T1` periods (see
/// [`CodecParams::default_scale`]).
pub const DEFAULT_MARGIN_PERIODS: f64 = 0.55;
/// Default `k` of the fine pair of `luma_tiles_dual`.
pub const DEFAULT_FINE_FACTOR: f64 = 4.0;

fn default_fine_factor() -> f64 {
    DEFAULT_FINE_FACTOR
}

fn default_sample_bits() -> u8 {
    8
}

fn is_eight(b: &u8) -> bool {
    *b == 8
}

/// Default validity threshold on the sin/cos radius (DN): half the 127.5 DN amplitude.
pub const DEFAULT_VALID_RADIUS: f64 = 63.75;
/// The value written into both the sin and the cos sample of an invalid pixel.
pub const SENTINEL_VALUE: u8 = 128;

/// What the texture samples hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "mode", rename_all = "snake_case")]
pub enum TextureMode {
    /// One grey level per pixel (decoded to RGB with R = G = B).
    Grey,
    /// The raw colour-filter-array value of each pixel (the mean of the fringe images on a Bayer
    /// sensor); the decoder demosaics it (Malvar–He–Cutler) with this layout.
    Bayer { cfa: CfaPattern },
}

/// How invalid pixels are marked and recognised.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sentinel {
    /// Value written to both the sin and the cos sample of an invalid pixel (128: the centre of
    /// the circle, radius 0.71 DN).
    pub value: u8,
    /// A pixel is valid iff its sin/cos radius `√((S − 127.5)² + (C − 127.5)²)` is at least this
    /// many DN. Valid pixels are written at radius 127.5 ± 0.71.
    pub min_radius: f64,
}

impl Default for Sentinel {
    fn default() -> Self {
        Self {
            value: SENTINEL_VALUE,
            min_radius: DEFAULT_VALID_RADIUS,
        }
    }
}

/// The codec parameters carried by every encoded frame. See the crate docs for the meaning of
/// each field in the wire format.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CodecParams {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub version: u32,
    /// How the samples are arranged in the image.
    pub layout: FrameLayout,
    /// Camera image width (pixels); the encoded image size follows from the layout.
    pub width: usize,
    /// Camera image height (pixels).
    pub height: usize,
    /// The projector axis the phase encodes.
    pub axis: FringeAxis,
    /// The period `T1` (projector pixels) of the absolute phase `Φ = 2π c / T1`.
    pub t1: f64,
    /// The low-frequency period `T2` of the capture, when known (informative: the default scale
    /// was derived from it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t2: Option<f64>,
    /// The scale `s`: the image holds `sin(Φ/s)` and `cos(Φ/s)` (encoded period `s·T1`).
    pub scale: f64,
    /// The decodable range starts this many `T1` periods before the Φmin plane:
    /// `Φ − Φmin ∈ [−2π·margin, 2π·(s − margin))` (for phase increasing with depth).
    pub margin_periods: f64,
    /// The Φmin plane (camera `z`, mm).
    pub z_min: f64,
    /// Invalid-pixel marking.
    pub sentinel: Sentinel,
    /// What the texture samples hold.
    pub texture: TextureMode,
    /// `k` of layouts with a fine phase pair (`luma_tiles_dual`): the fine pair holds `k·Φ/s`.
    /// Ignored by other layouts.
    #[serde(default = "default_fine_factor")]
    pub fine_factor: f64,
    /// Whether the decoder applies the 3×3 median fringe-order fix to the decoded phase.
    pub jump_fix: bool,
    /// Bits per sample of the encoded image: 8 (every layout; absent from the JSON) or 10
    /// (grey layouts only: sin/cos `round(511.5 + 511.5·v)`, texture `4·t`, for 10-bit video
    /// that carries the samples as they are).
    #[serde(default = "default_sample_bits", skip_serializing_if = "is_eight")]
    pub sample_bits: u8,
    /// [`calibration_fingerprint`] of the calibration used to encode.
    pub calibration: String,
}

impl CodecParams {
    /// The default scale for a capture with periods `t1 < t2` and a margin of `margin` `T1`
    /// periods on each side: `s = T2/T1 + 2·margin`.
    ///
    /// Why: the enhanced two-frequency capture gets a pixel right when its constrained
    /// low-frequency phase lies in `[Φmin_l, Φmin_l + 2π)` and `|Φ_l·T2/T1 − Φ| < π`, so every
    /// correctly unwrapped pixel has `Φ − Φmin ∈ (−π, 2π·T2/T1 + π)` (Φmin of `T1`). The
    /// decoder accepts `[−2π·margin, 2π·(s − margin))`; with `margin > ½` and
    /// `s = T2/T1 + 2·margin` that covers the capture's range with `margin − ½` periods to spare
    /// for quantisation and codec noise. For 36/380 and the default margin 0.55 this is
    /// `s = 11.656`.
    pub fn default_scale(t1: f64, t2: f64, margin: f64) -> f64 {
        t2 / t1 + 2.0 * margin
    }

    /// The encoded period `s·T1` (projector pixels): the period of the reference phase map.
    pub fn encoded_period(&self) -> f64 {
        self.scale * self.t1
    }

    /// Check every field (for parameters read from outside bytes).
    pub fn validate(&self) -> Result<(), CodecError> {
        if self.format != FORMAT_NAME {
            return Err(CodecError::ForeignParams(format!(
                "format {:?}, expected {FORMAT_NAME:?}",
                self.format
            )));
        }
        if self.version != FORMAT_VERSION {
            return Err(CodecError::ForeignParams(format!(
                "version {}, expected {FORMAT_VERSION}",
                self.version
            )));
        }
        fringecast_core::plane::check_size(self.width, self.height)?;
        let p = |what, value: f64, ok: bool, expected| {
            if ok {
                Ok(())
            } else {
                Err(CodecError::Parameter {
                    what,
                    value,
                    expected,
                })
            }
        };
        p(
            "t1 (projector px)",
            self.t1,
            self.t1.is_finite() && (3.0..=1e6).contains(&self.t1),
            "a period of 3 to 1e6 projector pixels",
        )?;
        if let Some(t2) = self.t2 {
            p(
                "t2 (projector px)",
                t2,
                t2.is_finite() && t2 > self.t1 && t2 <= 1e7,
                "a period above t1",
            )?;
        }
        p(
            "scale s",
            self.scale,
            self.scale.is_finite() && (0.05..=1e4).contains(&self.scale),
            "0.05 ≤ s ≤ 10000",
        )?;
        p(
            "margin_periods",
            self.margin_periods,
            self.margin_periods.is_finite()
                && self.margin_periods >= 0.0
                && 2.0 * self.margin_periods < self.scale,
            "0 ≤ margin < s/2",
        )?;
        p(
            "fine_factor k",
            self.fine_factor,
            self.fine_factor.is_finite() && (1.0..=64.0).contains(&self.fine_factor),
            "1 ≤ k ≤ 64",
        )?;
        if self.sample_bits != 8
            && !(self.sample_bits == 10 && self.layout.geometry(16, 16).channels == 1)
        {
            return Err(CodecError::Mismatch {
                what: "sample_bits",
                expected: "8, or 10 with a grey layout (luma_tiles, luma_tiles_dual)".into(),
                actual: format!("{} with layout {}", self.sample_bits, self.layout.name()),
            });
        }
        p(
            "z_min (mm)",
            self.z_min,
            self.z_min.is_finite() && self.z_min > 0.0,
            "a positive depth",
        )?;
        p(
            "sentinel min_radius (DN)",
            self.sentinel.min_radius,
            self.sentinel.min_radius.is_finite()
                && self.sentinel.min_radius > 1.0
                && self.sentinel.min_radius < 126.0,
            "between 1 and 126 DN (the sentinel sits at 0.71, valid pixels at 127.5)",
        )?;
        let sv = self.sentinel.value as f64 - 127.5;
        p(
            "sentinel value",
            self.sentinel.value as f64,
            (2.0 * sv * sv).sqrt() < self.sentinel.min_radius,
            "a value whose sin/cos radius is below min_radius (e.g. 128)",
        )?;
        if let TextureMode::Bayer { .. } = self.texture {
            if self.width < 3 || self.height < 3 {
                return Err(CodecError::Parameter {
                    what: "image side for a Bayer texture",
                    value: self.width.min(self.height) as f64,
                    expected: "at least 3 pixels",
                });
            }
        }
        Ok(())
    }
}

/// The JSON embedded in every encoded image: the codec parameters and, optionally, the
/// calibration itself (then the frame decodes with nothing else).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameHeader {
    pub params: CodecParams,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<Calibration>,
}

impl FrameHeader {
    /// Serialise to compact JSON.
    pub fn to_json(&self) -> Vec<u8> {
        // Serialising these plain structs cannot fail.
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// Parse and validate a header read from outside bytes (at most `max_bytes` long).
    pub fn from_json(bytes: &[u8], max_bytes: usize) -> Result<Self, CodecError> {
        if bytes.len() > max_bytes {
            return Err(CodecError::TooLarge {
                what: "codec parameter block (bytes)",
                value: bytes.len() as u64,
                limit: max_bytes as u64,
            });
        }
        // Check the format name first so that foreign JSON gets a precise message.
        let v: serde_json::Value = serde_json::from_slice(bytes)
            .map_err(|e| CodecError::ForeignParams(format!("not JSON: {e}")))?;
        let format = v
            .get("params")
            .and_then(|p| p.get("format"))
            .and_then(|f| f.as_str());
        if format != Some(FORMAT_NAME) {
            return Err(CodecError::ForeignParams(format!(
                "params.format is {format:?}, expected {FORMAT_NAME:?}"
            )));
        }
        let h: FrameHeader =
            serde_json::from_value(v).map_err(|e| CodecError::ForeignParams(e.to_string()))?;
        h.params.validate()?;
        if let Some(c) = &h.calibration {
            c.validate()?;
            let fp = calibration_fingerprint(c);
            if fp != h.params.calibration {
                return Err(CodecError::ForeignParams(format!(
                    "the embedded calibration has fingerprint {fp}, but params say {}",
                    h.params.calibration
                )));
            }
        }
        Ok(h)
    }
}

/// A short fingerprint of what decoding depends on in a calibration (camera, projector,
/// extrinsics; not the depth range): `fnv1a64:` + 16 hex digits of the 64-bit FNV-1a hash of
/// their compact JSON. It detects a wrong calibration; it is not a cryptographic hash.
pub fn calibration_fingerprint(calib: &Calibration) -> String {
    let json = serde_json::to_vec(&(&calib.camera, &calib.projector, &calib.extrinsics))
        .unwrap_or_default();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in json {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("fnv1a64:{h:016x}")
}

/// Limits for decoding outside bytes; checked before anything is allocated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Largest encoded image, in pixels (width × height of the image, not of the camera).
    pub max_pixels: u64,
    /// Largest embedded parameter block, in bytes.
    pub max_header_bytes: usize,
}

impl Default for Limits {
    /// 32 Mpx (a 3×-tiled 4K frame fits) and 64 KiB of header.
    fn default() -> Self {
        Self {
            max_pixels: 32 << 20,
            max_header_bytes: 64 << 10,
        }
    }
}
