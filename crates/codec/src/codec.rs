//! The frame encoder and decoder: absolute phase + texture ↔ encoded image, and on to XYZ.

use std::f64::consts::PI;

use fringecast_core::{Calibration, FringeAxis};
use fringecast_geometry::{Frame3d, ReferencePhase, TriangulationMaps};
use fringecast_phase::demosaic::{demosaic_mhc, grey_to_rgb};
use fringecast_phase::unwrap::{jump_fix, Direction};

use crate::error::{check_len, CodecError};
use crate::layout::{
    combine, decode_image, encode_image, DecodeKernel, EncodeKernel, EncodeStats, EncodedImage,
    FrameLayout, LayoutGeometry, Texture,
};
use crate::params::{
    calibration_fingerprint, CodecParams, Sentinel, TextureMode, DEFAULT_FINE_FACTOR,
    DEFAULT_MARGIN_PERIODS, FORMAT_NAME, FORMAT_VERSION,
};

/// Encoded-phase distance (rad) from the edges of the decodable range inside which the encoder
/// drops a pixel: twice the 8-bit quantisation bound ([`QUANTISATION_BOUND`]) so that every
/// pixel it keeps decodes to the right fringe order after lossless storage.
pub const EDGE_GUARD: f32 = 0.0112;

/// Largest error (rad) of the encoded phase `Φ/s` recovered from 8-bit sin/cos samples stored
/// losslessly: `asin((√½ + e) / (127.5 − √½ − e))` with `e = 127.5·√2·4·10⁻⁷` DN. Rounding
/// moves the point by at most `√½` DN off a circle of radius 127.5, and the encoder's fast
/// sin/cos (≤ 4·10⁻⁷ per channel) by at most `e` more, so its angle moves by at most this
/// much. In the absolute phase the bound is `s` times larger (plus `f32` rounding, below
/// `1e-4` rad).
pub const QUANTISATION_BOUND: f64 = 0.005_577_5;

/// [`QUANTISATION_BOUND`] for 10-bit sin/cos samples (`sample_bits` 10):
/// `asin((√½ + e) / (511.5 − √½ − e))` with `e = 511.5·√2·4·10⁻⁷` DN, four times tighter.
pub const QUANTISATION_BOUND_10: f64 = 0.001_385_0;

/// The quantisation bound of `bits`-bit samples ([`QUANTISATION_BOUND`] or
/// [`QUANTISATION_BOUND_10`]).
pub fn quantisation_bound(bits: u8) -> f64 {
    if bits > 8 {
        QUANTISATION_BOUND_10
    } else {
        QUANTISATION_BOUND
    }
}

/// What the encoder needs besides the calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct EncoderConfig {
    pub layout: FrameLayout,
    pub axis: FringeAxis,
    /// The period `T1` of the phase to encode (projector pixels).
    pub t1: f64,
    /// The capture's low-frequency period `T2` (for the default scale).
    pub t2: Option<f64>,
    /// The scale `s`; `None`: [`CodecParams::default_scale`] (needs `t2`).
    pub scale: Option<f64>,
    /// The margin in `T1` periods before the Φmin plane (default 0.55).
    pub margin_periods: f64,
    /// The Φmin plane (mm); `None`: the calibration's `depth_range.z_min`.
    pub z_min: Option<f64>,
    pub texture: TextureMode,
    pub sentinel: Sentinel,
    /// `k` of the fine pair of `luma_tiles_dual` (default 4).
    pub fine_factor: f64,
    /// Tell the decoder to apply the 3×3 median fringe-order fix (default true).
    pub jump_fix: bool,
    /// Write pixels outside (or within [`EDGE_GUARD`] of the edges of) the decodable range as
    /// invalid rather than as a phase that would decode to a wrong fringe order (default true).
    pub drop_out_of_range: bool,
    /// Bits per sample of the encoded image: 8 (default) or 10 (grey layouts; see
    /// [`CodecParams::sample_bits`]).
    pub sample_bits: u8,
}

impl EncoderConfig {
    /// The defaults for a capture with periods `t1 < t2` along `axis`: s = T2/T1 + 1.1,
    /// margin 0.55 periods, grey texture, jump fix on, out-of-range pixels dropped.
    pub fn new(layout: FrameLayout, axis: FringeAxis, t1: f64, t2: f64) -> Self {
        Self {
            layout,
            axis,
            t1,
            t2: Some(t2),
            scale: None,
            margin_periods: DEFAULT_MARGIN_PERIODS,
            z_min: None,
            texture: TextureMode::Grey,
            sentinel: Sentinel::default(),
            fine_factor: DEFAULT_FINE_FACTOR,
            jump_fix: true,
            drop_out_of_range: true,
            sample_bits: 8,
        }
    }
}

/// The decoder's reference map `Φ̃ref = Φmin(s·T1) ∓ 2π·margin/s` and its direction.
fn reference(
    calib: &Calibration,
    maps: &TriangulationMaps,
    p: &CodecParams,
) -> Result<(Vec<f32>, Direction), CodecError> {
    let r = ReferencePhase::new(calib, maps, p.encoded_period(), p.z_min)?;
    let off = (2.0 * PI * p.margin_periods / p.scale) as f32;
    let off = match r.direction {
        Direction::Increasing => -off,
        Direction::Decreasing => off,
    };
    let mut phase = r.phase;
    for v in &mut phase {
        *v += off;
    }
    Ok((phase, r.direction))
}

fn check_calibration(calib: &Calibration, p: &CodecParams) -> Result<(), CodecError> {
    calib.validate()?;
    if (calib.camera.width, calib.camera.height) != (p.width, p.height) {
        return Err(CodecError::Mismatch {
            what: "calibration camera size",
            expected: format!("{}×{} (the frame)", p.width, p.height),
            actual: format!("{}×{}", calib.camera.width, calib.camera.height),
        });
    }
    Ok(())
}

/// Encodes frames of one calibration and configuration. Holds the reference map; encoding a
/// frame allocates only when the output buffer must grow.
#[derive(Debug)]
pub struct Encoder {
    params: CodecParams,
    geometry: LayoutGeometry,
    reference: Vec<f32>,
    direction: Direction,
    drop_out_of_range: bool,
}

impl Encoder {
    /// Build the encoder (computes the Φmin map of the encoded period once).
    pub fn new(calib: &Calibration, cfg: &EncoderConfig) -> Result<Self, CodecError> {
        let scale =
            match (cfg.scale, cfg.t2) {
                (Some(s), _) => s,
                (None, Some(t2)) => CodecParams::default_scale(cfg.t1, t2, cfg.margin_periods),
                (None, None) => return Err(CodecError::Parameter {
                    what: "scale s",
                    value: f64::NAN,
                    expected:
                        "a scale, or the capture's T2 to derive the default s = T2/T1 + 2·margin",
                }),
            };
        let z_min =
            cfg.z_min
                .or(calib.depth_range.map(|d| d.z_min))
                .ok_or(CodecError::Parameter {
                what: "z_min (mm)",
                value: f64::NAN,
                expected:
                    "a Φmin plane depth: set depth_range in the calibration or z_min in the config",
            })?;
        let params = CodecParams {
            format: FORMAT_NAME.into(),
            version: FORMAT_VERSION,
            layout: cfg.layout,
            width: calib.camera.width,
            height: calib.camera.height,
            axis: cfg.axis,
            t1: cfg.t1,
            t2: cfg.t2,
            scale,
            margin_periods: cfg.margin_periods,
            z_min,
            sentinel: cfg.sentinel,
            texture: cfg.texture,
            fine_factor: cfg.fine_factor,
            jump_fix: cfg.jump_fix,
            sample_bits: cfg.sample_bits,
            calibration: calibration_fingerprint(calib),
        };
        params.validate()?;
        check_calibration(calib, &params)?;
        let maps = TriangulationMaps::new(calib, params.axis)?;
        let (reference, direction) = reference(calib, &maps, &params)?;
        Ok(Self {
            geometry: params.layout.geometry(params.width, params.height),
            params,
            reference,
            direction,
            drop_out_of_range: cfg.drop_out_of_range,
        })
    }

    /// The parameters every frame of this encoder carries.
    pub fn params(&self) -> &CodecParams {
        &self.params
    }

    /// The encoded image geometry.
    pub fn geometry(&self) -> &LayoutGeometry {
        &self.geometry
    }

    /// Encode an absolute phase map (`2π c / T1`, NaN where invalid) and a texture.
    pub fn encode(
        &self,
        phase: &[f32],
        texture: Texture<'_>,
        out: &mut EncodedImage,
    ) -> Result<EncodeStats, CodecError> {
        let g = &self.geometry;
        let n = g.width * g.height;
        check_len("phase map length", n, phase.len())?;
        texture.check(n)?;
        out.reshape_bits(
            g.image_width,
            g.image_height,
            g.channels,
            self.params.sample_bits,
        );
        let k = EncodeKernel {
            geometry: g,
            inv_scale: (1.0 / self.params.scale) as f32,
            reference: &self.reference,
            direction: self.direction,
            drop_out_of_range: self.drop_out_of_range,
            guard: EDGE_GUARD,
            sentinel: self.params.sentinel.value,
            texture_mode: self.params.texture,
            fine_factor: self.params.fine_factor as f32,
        };
        Ok(if self.params.sample_bits > 8 {
            encode_image(&k, phase, texture, &mut out.data16)
        } else {
            encode_image(&k, phase, texture, &mut out.data)
        })
    }

    /// Encode a reconstructed frame (its phase and RGB texture).
    pub fn encode_frame(
        &self,
        frame: &Frame3d,
        out: &mut EncodedImage,
    ) -> Result<EncodeStats, CodecError> {
        check_frame_size(frame, &self.params)?;
        self.encode(&frame.phase, Texture::Rgb(&frame.texture), out)
    }
}

fn check_frame_size(frame: &Frame3d, p: &CodecParams) -> Result<(), CodecError> {
    if (frame.width, frame.height) != (p.width, p.height) {
        return Err(CodecError::Mismatch {
            what: "frame size",
            expected: format!("{}×{}", p.width, p.height),
            actual: format!("{}×{}", frame.width, frame.height),
        });
    }
    Ok(())
}

/// Counters of one decoded frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct DecodeStats {
    /// Pixels whose sin/cos radius passed the validity test.
    pub valid: usize,
    /// Pixels whose fringe order the jump fix changed.
    pub jump_fixed: usize,
    /// Valid pixels with a 3D point.
    pub with_xyz: usize,
}

/// Decodes frames of one calibration and parameter set. Holds the Φmin map of the encoded
/// period and the triangulation maps, plus scratch buffers: decoding a frame into a
/// [`Frame3d`] of the right size allocates nothing.
#[derive(Debug)]
pub struct Decoder {
    params: CodecParams,
    geometry: LayoutGeometry,
    maps: TriangulationMaps,
    reference: Vec<f32>,
    direction: Direction,
    encoded: Vec<f32>,
    fine: Vec<f32>,
    texture: Vec<f32>,
}

impl Decoder {
    /// Build the decoder for frames with `params`. The calibration must be the one the frames
    /// were encoded with (checked by fingerprint and camera size).
    pub fn new(calib: &Calibration, params: &CodecParams) -> Result<Self, CodecError> {
        params.validate()?;
        check_calibration(calib, params)?;
        let fp = calibration_fingerprint(calib);
        if fp != params.calibration {
            return Err(CodecError::CalibrationMismatch {
                expected: params.calibration.clone(),
                actual: fp,
            });
        }
        let maps = TriangulationMaps::new(calib, params.axis)?;
        let (reference, direction) = reference(calib, &maps, params)?;
        let n = params.width * params.height;
        Ok(Self {
            geometry: params.layout.geometry(params.width, params.height),
            params: params.clone(),
            maps,
            reference,
            direction,
            encoded: vec![0.0; n],
            fine: vec![0.0; n],
            texture: vec![0.0; n],
        })
    }

    /// The parameters this decoder was built for.
    pub fn params(&self) -> &CodecParams {
        &self.params
    }

    /// The triangulation maps.
    pub fn maps(&self) -> &TriangulationMaps {
        &self.maps
    }

    /// The reference map `Φ̃ref` (encoded-phase units, margin applied), one per camera pixel.
    pub fn reference(&self) -> &[f32] {
        &self.reference
    }

    /// Whether phase grows or shrinks with depth.
    pub fn direction(&self) -> Direction {
        self.direction
    }

    fn check_image(&self, img: &EncodedImage) -> Result<(), CodecError> {
        let g = &self.geometry;
        let bits = self.params.sample_bits;
        if img.bit_depth != bits {
            return Err(CodecError::Mismatch {
                what: "encoded image bit depth",
                expected: format!("{bits}-bit samples (the frame header's sample_bits)"),
                actual: format!("{}-bit samples", img.bit_depth),
            });
        }
        if bits > 8 {
            let max = (1u32 << bits) - 1;
            if let Some(v) = img.data16.iter().find(|&&v| v as u32 > max) {
                return Err(CodecError::Mismatch {
                    what: "encoded image sample",
                    expected: format!("0 to {max} ({bits}-bit samples)"),
                    actual: v.to_string(),
                });
            }
        }
        if (img.width, img.height, img.channels) != (g.image_width, g.image_height, g.channels)
            || img.samples() != g.image_bytes()
            || (bits > 8 && !img.data.is_empty())
        {
            return Err(CodecError::Mismatch {
                what: "encoded image",
                expected: format!(
                    "{}×{}×{} ({} layout of a {}×{} frame)",
                    g.image_width,
                    g.image_height,
                    g.channels,
                    g.layout.name(),
                    g.width,
                    g.height
                ),
                actual: format!(
                    "{}×{}×{} ({} bytes)",
                    img.width,
                    img.height,
                    img.channels,
                    img.samples()
                ),
            });
        }
        Ok(())
    }

    /// Decode the absolute phase only (`2π c / T1`, NaN where invalid) into `phase`; the
    /// texture samples (DN) stay in the decoder (see [`decode`](Self::decode)).
    pub fn decode_phase(
        &mut self,
        img: &EncodedImage,
        phase: &mut [f32],
    ) -> Result<DecodeStats, CodecError> {
        self.check_image(img)?;
        let (w, h) = (self.params.width, self.params.height);
        check_len("phase output length", w * h, phase.len())?;
        let r = self.params.sentinel.min_radius as f32;
        let k = DecodeKernel {
            geometry: &self.geometry,
            reference: &self.reference,
            direction: self.direction,
            min_radius_sq: r * r,
        };
        let valid = if img.bit_depth > 8 {
            decode_image(
                &k,
                &img.data16,
                &mut self.encoded,
                &mut self.fine,
                &mut self.texture,
            )
        } else {
            decode_image(
                &k,
                &img.data,
                &mut self.encoded,
                &mut self.fine,
                &mut self.texture,
            )
        };
        // The jump fix works on the coarse encoded phase (whole 2π steps of Φ/s); `phase` holds
        // the fixed coarse phase until `combine` turns it into Φ in place.
        let jump_fixed = if self.params.jump_fix {
            jump_fix(&self.encoded, w, h, phase)?
        } else {
            phase.copy_from_slice(&self.encoded);
            0
        };
        self.encoded.copy_from_slice(phase);
        let fine = self.geometry.fine.is_some().then_some(&self.fine[..]);
        combine(
            &self.encoded,
            fine,
            self.params.scale as f32,
            self.params.fine_factor as f32,
            phase,
        );
        Ok(DecodeStats {
            valid,
            jump_fixed,
            with_xyz: 0,
        })
    }

    /// Decode a frame: absolute phase, XYZ (mm, camera frame; NaN where invalid) and the RGB
    /// texture (demosaiced when the texture is Bayer). `out` is resized when its size differs.
    pub fn decode(
        &mut self,
        img: &EncodedImage,
        out: &mut Frame3d,
    ) -> Result<DecodeStats, CodecError> {
        let (w, h) = (self.params.width, self.params.height);
        if (out.width, out.height) != (w, h)
            || out.phase.len() != w * h
            || out.xyz.len() != 3 * w * h
            || out.texture.len() != 3 * w * h
        {
            *out = Frame3d::new(w, h);
        }
        let mut st = self.decode_phase(img, &mut out.phase)?;
        let scale = (self.params.t1 / (2.0 * PI)) as f32;
        self.maps.phase_to_xyz(&out.phase, scale, &mut out.xyz)?;
        st.with_xyz = out.xyz.chunks_exact(3).filter(|p| p[2].is_finite()).count();
        match self.params.texture {
            TextureMode::Grey => grey_to_rgb(&self.texture, 1.0, &mut out.texture)?,
            TextureMode::Bayer { cfa } => {
                demosaic_mhc(&self.texture, w, h, cfa, 1.0, &mut out.texture)?
            }
        }
        Ok(st)
    }

    /// The texture samples (DN, one per camera pixel, before demosaicing) of the last decoded
    /// frame.
    pub fn texture_samples(&self) -> &[f32] {
        &self.texture
    }
}
