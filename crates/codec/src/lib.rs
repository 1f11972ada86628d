//! The fringecast 3D frame codec: absolute phase as 8-bit sin/cos plus texture in ordinary
//! images (after Bell & Zhang, AIM 2018, and Bell et al., Appl. Opt. 2017), PNG and JPEG
//! containers that carry their own parameters, OBJ export, and rate/error metrics.
//!
//! This is a compute-and-bytes library: no file-system I/O; every function takes and returns
//! buffers. Conventions are those of `fringecast-core` (millimetres, camera frame with OpenCV
//! axes, pixel centres at integer coordinates); phase is `f32` radians, NaN where invalid.
//!
//! # What is encoded
//!
//! The absolute phase of the high-frequency group, `Φ = 2π·c/T1` (`c`: projector coordinate
//! along the fringe axis), is divided by the scale `s` and stored as
//!
//! ```text
//! S = round(127.5 + 127.5·sin(Φ/s)),   C = round(127.5 + 127.5·cos(Φ/s))      (8-bit)
//! ```
//!
//! plus one 8-bit texture sample `B` per pixel. Invalid pixels get the **sentinel**
//! `S = C = 128` (the centre of the circle). The decoder treats a pixel as valid iff its
//! **radius** `√((S − 127.5)² + (C − 127.5)²) ≥ min_radius` (default 63.75 DN, half the
//! amplitude): valid pixels sit at 127.5 ± 0.71, the sentinel at 0.71. A centre sentinel
//! degrades gracefully under lossy codecs: blurring a valid pixel with its invalid neighbour
//! moves it *towards the centre*, which changes its radius but not its angle, so a pixel either
//! keeps a nearly right phase or is dropped (an `R = G = 0` sentinel would drag the angle
//! towards 225°).
//!
//! # Decoding (needs the calibration and the parameters only; no stair image)
//!
//! 1. `φ̃ = atan2(S − 127.5, C − 127.5)`; radius test as above.
//! 2. Fringe order from the calibration: `Φ̃ref = Φmin(s·T1) − 2π·margin/s` (phase increasing
//!    with depth; `+` when decreasing), where `Φmin(s·T1) = 2π·c_min/(s·T1)` is the
//!    [`ReferencePhase`](fringecast_geometry::ReferencePhase) of the plane `z = z_min` for the
//!    encoded period `s·T1`. Then `Φ̃ = φ̃ + 2π·⌈(Φ̃ref − φ̃)/2π⌉` (`⌊⌋` when decreasing).
//! 3. Optional 3×3 median fringe-order fix on `Φ̃` (whole `2π` steps of the *encoded* phase).
//! 4. `Φ = s·Φ̃`, then XYZ by the triangulation maps, `c = Φ·T1/2π`.
//! 5. Texture: grey → RGB, or Bayer → Malvar–He–Cutler demosaic with the stored CFA.
//!
//! A pixel is decodable iff `Φ − Φmin(T1) ∈ [−2π·margin, 2π·(s − margin))` (for increasing
//! phase). The encoder knows the same reference, so it writes pixels outside that range (or
//! within [`EDGE_GUARD`] of its edges) as invalid instead of as a wrong
//! fringe order, and counts them.
//!
//! # The scale
//!
//! Default `s = T2/T1 + 2·margin` with `margin = 0.55` periods: 11.656 for 36/380. The
//! enhanced two-frequency capture gets a pixel right only when `Φ − Φmin(T1)` lies in
//! `(−π, 2π·T2/T1 + π)` (its constrained low-frequency phase is within one `T2` period of the
//! reference, and the rounding to the `T1` order tolerates up to `π`), so this default makes
//! *every* correctly captured pixel decodable with 0.05 periods to spare. `s = T2/T1` exactly
//! (10.56) would lose correctly captured pixels within half a period of either end of the
//! range. A larger `s` widens the range and costs precision in proportion.
//!
//! # Quantisation bound (lossless containers)
//!
//! Rounding each sample moves the point by at most `√½` DN off the radius-127.5 circle, so the
//! decoded `Φ/s` is within `asin(√½/(127.5 − √½)) = 5.577·10⁻³` rad
//! ([`QUANTISATION_BOUND`]) of the encoded one, and `Φ` within
//! `s·5.577·10⁻³` rad (+ `f32` rounding, < `10⁻⁴` rad): 0.0650 rad or 0.372 projector pixels
//! (T1 = 36) for the default `s`. The RMS error is about `s/(√12·127.5)` = 0.0264 rad
//! (0.151 px). That bound is far below the `π·s` a fringe-order error needs, so a PNG round
//! trip has none. For `luma_tiles_dual` the fine pair divides both by `k`: `(s/k)·5.577·10⁻³`
//! = 0.0163 rad (0.093 px) worst case for `k = 4`.
//!
//! # 10-bit samples (`sample_bits` 10)
//!
//! With [`CodecParams::sample_bits`] 10 (grey layouts only: `luma_tiles`, `luma_tiles_dual`)
//! every sample is 10-bit, in [`EncodedImage::data16`]: sin/cos `round(511.5 + 511.5·v)`
//! ([`layout::quantise10`]), texture, sentinel and constants the 8-bit value ×4, the decoder's
//! centre 511.5 and radius threshold `4·min_radius`. The bound becomes
//! `asin((√½ + e)/(511.5 − √½ − e))` = 1.385·10⁻³ rad ([`QUANTISATION_BOUND_10`]), four times
//! tighter. The layouts' geometry (views, tiles) is unchanged; an absent `sample_bits` means 8, so
//! 8-bit headers and files are what they were. 10-bit samples travel in 10-bit video
//! (`fringecast-video`'s `pix=gray10s` / `yuv420p10s`); PNG and JPEG frames refuse them.
//!
//! # Layouts (wire formats)
//!
//! Camera image `W × H`; `W' = ⌈W/16⌉·16` (tiles of multi-tile layouts start on 16-column
//! boundaries, padding columns repeat the tile's last column). Samples are 8-bit, rows
//! top-down, pixel `(x, y)` of the camera at column `x` of its tile.
//!
//! | layout | image | samples |
//! | --- | --- | --- |
//! | `paper` | `W × H` RGB | R = S, G = C, B = texture |
//! | `luma_tiles` | `3W' × H` grey | columns `[0, W')` S, `[W', 2W')` C, `[2W', 3W')` texture |
//! | `paper_mosaic` | `2W' × H` RGB | left tile R = S, G = C, B = 128; right tile R = G = B = texture |
//! | `luma_tiles_dual` | `5W' × H` grey | tiles S, C, S_f, C_f, texture (each `W'` wide, in that order) |
//!
//! * `paper` is the published layout. Under JPEG (and any Y′CbCr codec) the texture in B mixes
//!   into the luma that also carries S and C, and chroma quantisation/subsampling hits S and C.
//! * `luma_tiles` is ours, for lossy codecs and 4:2:0 video: everything is luma (full
//!   resolution, the finer luma quantiser, no colour-matrix mixing), each quantity in its own
//!   block-aligned tile so texture detail never shares a transform block with geometry, and S
//!   and C of the scaled phase are smooth (about `W/(s·T1)` fringes across the frame). It is
//!   three times wider, which costs little because the extra samples are smooth.
//! * `paper_mosaic` is our reading of the paper's 4:2:0 H.264 layout (texture "in a mosaic
//!   fashion to the right"): the texture is grey so it lives in luma; S and C still pass
//!   through chroma. The decoder averages the three texture copies.
//! * `luma_tiles_dual` is ours, for precision: besides S and C of `Φ/s` (the fringe order, as
//!   above) it stores `S_f, C_f = round(127.5 + 127.5·sin/cos(k·Φ/s))` with `k` = `fine_factor`
//!   (default 4). The decoder takes `Φ̃` from the coarse pair (steps 1–3), then
//!   `Φ = (s/k)·(φ_f + 2π·round((k·Φ̃ − φ_f)/2π))`, `φ_f = atan2(S_f − 127.5, C_f − 127.5)`;
//!   this needs the coarse error below `π/k` rad, and makes the quantisation error `k` times
//!   smaller. Invalid pixels have the sentinel in both pairs; both radii must pass. It costs
//!   about 1.5× the bytes of `luma_tiles` for a quarter of the error (see the crate tests).
//!
//! Texture samples ([`TextureMode`]): `grey` (one grey level), or `bayer` with a CFA layout
//! (the raw mosaic value, e.g. the mean of the fringe images on a colour sensor; demosaiced on
//! decode).
//!
//! # Parameters and containers
//!
//! Every frame carries a [`FrameHeader`] as compact JSON: [`CodecParams`] (`format`
//! `"fringecast-frame"`, `version` 1, `layout`, camera `width`/`height`, `axis`, `t1`, `t2`,
//! `scale`, `margin_periods`, `z_min`, `sentinel {value, min_radius}`, `texture`,
//! `fine_factor`, `jump_fix`, `sample_bits` (only when 10),
//! and the `calibration` fingerprint) and, optionally, the whole
//! [`Calibration`] (`calibration`, about 0.6 KB) so the frame
//! decodes stand-alone. The decoder needs from the calibration: the camera model (rays), the
//! projector model and the extrinsics (Φmin map and triangulation); the depth range is not
//! used (`z_min` travels in the parameters). A calibration whose fingerprint differs from the
//! one in the parameters is refused ([`CodecError::CalibrationMismatch`]).
//!
//! PNG stores the header in an uncompressed `iTXt` chunk, keyword `fringecast`, before `IDAT`;
//! JPEG in an `APP11` segment (`fringecast\0`, CRC-32 of the JSON and the rest of the file,
//! JSON). See [`container`].
//!
//! # Video
//!
//! This crate is pure Rust (no FFmpeg). The `fringecast-video` crate puts sequences of
//! [`EncodedImage`]s through H.264 on the FFmpeg libraries: encoder and decoder,
//! self-describing MP4 recordings, MPEG-TS segments and HLS playlists.
//!
//! # Bad input
//!
//! Readers take [`Limits`] and refuse oversized images or headers before allocating;
//! truncated or corrupt files (PNG CRC/Adler-32, our JPEG CRC, missing `EOI`), files without
//! or with foreign parameters, images whose size disagrees with their header, and mismatched
//! calibrations are errors, never partial frames.

pub mod codec;
pub mod container;
pub mod error;
pub mod eval;
pub mod layout;
pub mod metrics;
pub mod obj;
pub mod params;

pub use codec::{
    quantisation_bound, DecodeStats, Decoder, Encoder, EncoderConfig, EDGE_GUARD,
    QUANTISATION_BOUND, QUANTISATION_BOUND_10,
};
pub use container::{read, read_into, write, ChromaSubsampling, Container, PngCompression};
pub use error::CodecError;
pub use layout::{EncodeStats, EncodedImage, FrameLayout, LayoutGeometry, Sample, Texture};
pub use metrics::{compare, compare_with, CompareOptions, ErrorStats, FrameEval, RateStats};
pub use obj::{mtl_bytes, obj_bytes, texture_png, ObjCounts};
pub use params::{
    calibration_fingerprint, CodecParams, FrameHeader, Limits, Sentinel, TextureMode,
};

use fringecast_core::Calibration;
use fringecast_geometry::Frame3d;

/// Encode a reconstructed frame into container bytes in one call (builds an [`Encoder`]; use
/// one directly for sequences). `embed_calibration` stores the calibration in the header.
pub fn encode_frame_bytes(
    calib: &Calibration,
    cfg: &EncoderConfig,
    frame: &Frame3d,
    container: Container,
    embed_calibration: bool,
) -> Result<(Vec<u8>, EncodeStats), CodecError> {
    let enc = Encoder::new(calib, cfg)?;
    let mut img = EncodedImage::default();
    let st = enc.encode_frame(frame, &mut img)?;
    let header = FrameHeader {
        params: enc.params().clone(),
        calibration: embed_calibration.then(|| calib.clone()),
    };
    Ok((write(&header, &img, container)?, st))
}

/// Decode container bytes into a frame in one call (builds a [`Decoder`]). `calib`: the
/// calibration to use, checked against the frame's fingerprint; `None`: the calibration
/// embedded in the frame ([`CodecError::NoCalibration`] when there is none).
pub fn decode_frame_bytes(
    bytes: &[u8],
    calib: Option<&Calibration>,
    limits: &Limits,
) -> Result<(FrameHeader, Frame3d, DecodeStats), CodecError> {
    let (header, img) = read(bytes, limits)?;
    let c = match (calib, &header.calibration) {
        (Some(c), _) => c,
        (None, Some(c)) => c,
        (None, None) => return Err(CodecError::NoCalibration),
    };
    let mut dec = Decoder::new(c, &header.params)?;
    let mut frame = Frame3d::new(header.params.width, header.params.height);
    let st = dec.decode(&img, &mut frame)?;
    Ok((header, frame, st))
}
