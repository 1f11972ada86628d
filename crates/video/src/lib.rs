//! H.264 video of encoded frames (x264 and FFmpeg's decoder through `ffmpeg-next`), MP4
//! recordings that carry their own parameters, MPEG-TS segments and HLS playlists.
//!
//! The frame codec ([`Encoder`](fringecast_codec::Encoder)) turns each 3D frame into an
//! [`EncodedImage`](fringecast_codec::EncodedImage); this module puts a sequence of them through H.264 and back:
//!
//! ```text
//! EncodedImage ──H264Encoder──► AccessUnit (Annex-B) ──► Mp4Writer (rec.mp4)
//!                                        │              └► TsSegmenter → HLS segments
//!                                        └─► low-latency channel (one AU per frame)
//! rec.mp4 / HLS / AUs ──► H264Decoder ──► EncodedImage ──Decoder──► phase, XYZ, texture
//! ```
//!
//! # How the encoded image becomes planes ([`PixelMode`])
//!
//! | pixel mode | image | planes | colour signalling |
//! | --- | --- | --- | --- |
//! | `gbr` | RGB layouts (`paper`, `paper_mosaic`) | 4:4:4, Y = G, U = B, V = R: the three channels straight to planes, no matrix | matrix 0 (GBR, like libx264rgb), full range |
//! | `yuv420p` | RGB layouts | BT.601 full-range Y′CbCr, chroma the 2×2 mean (centre-sited), decoded with bilinear upsampling | BT.601, full range |
//! | `yuv420p` | grey layouts (`luma_tiles`, `luma_tiles_dual`) | Y = the samples, U = V = 128 | BT.601, full range |
//! | `gray` | grey layouts | 4:0:0, Y = the samples | full range |
//! | `yuv420p10`, `gray10` | as their 8-bit forms | 10-bit: every 8-bit sample `v` becomes `4v` (matrix outputs are rounded in 10 bits); decoded as `⌊(y + 2)/4⌋` | as their 8-bit forms |
//! | `yuv420p10s`, `gray10s` | grey layouts with 10-bit samples (frame header `sample_bits` 10) | 10-bit: Y = the 10-bit samples as they are (sin/cos `round(511.5 + 511.5·v)`, so the phase has 10-bit precision), U = V = 512 for `yuv420p10s`; decoded as they are | as `yuv420p10` / `gray10` |
//!
//! The decoder does not need the pixel mode: it follows from the decoded picture's format
//! (4:4:4 with matrix 0 → GBR; 4:2:0 → BT.601 for RGB layouts, luma for grey ones; 4:0:0 →
//! luma; 10-bit by the format) and the layout's channel count — except that a stream of 10-bit
//! samples (`*10s`) is told to the decoder by the frame header's `sample_bits`
//! ([`VideoDecoder::set_sample_bits`], [`VideoReader::set_sample_bits`]); the `*10s` modes are
//! told apart from `*10` in the bitstream by nothing, so a 10-bit-sample stream read as a ×4
//! one gives 8-bit images, which the frame decoder refuses (its header says 10 bits).
//!
//! [`VideoMode::Lossless`] is x264 at QP 0 (transform bypass, High 4:4:4 Predictive): with `gbr`
//! for RGB layouts and any luma mode for grey layouts it returns exactly the encoded images
//! (tested by hash). `yuv420p` with an RGB layout is refused for lossless (the matrix and the
//! chroma subsampling lose information).
//!
//! # Access units and time
//!
//! Timestamps are in ticks of [`CLOCK_HZ`] (90 kHz, the MPEG-TS clock); frame `i` of a
//! `fps` stream has `pts = round(i · 90000 / fps)` ([`VideoConfig::pts_of`]). Every
//! [`AccessUnit`] is Annex-B (start codes), with an access-unit delimiter first and the SPS and
//! PPS before the slices of every key frame, so a key frame starts a self-contained stream.
//! Key frames come every `keyint` frames (default: one second, fixed: no scene-cut key
//! frames) so that streams cut into one-GOP segments. With `zerolatency` there are no B-frames
//! and no look-ahead: each frame in gives exactly one access unit out, `dts == pts`.
//!
//! # Recordings ([`mp4`])
//!
//! An MP4 with one H.264 track and a [`RecordingHeader`] JSON (the frame codec's
//! [`FrameHeader`](fringecast_codec::FrameHeader): codec parameters and calibration, plus the
//! [`VideoConfig`]) in the metadata tag `fringecast` (an `mdta` key in `moov/meta`, written
//! with FFmpeg's `use_metadata_tags`; `ffprobe -show_format` shows it). Such a file decodes
//! with nothing else.
//!
//! # Streaming ([`hls`])
//!
//! [`TsSegmenter`] cuts access units into MPEG-TS segments in memory (one per GOP, each
//! starting with PAT, PMT and a key frame); [`HlsPlaylist`] renders a rolling or VOD media
//! playlist. Reading HLS back ([`hls::HlsSource`]) takes a local media playlist and its
//! segment files; the parameters come from a sidecar JSON (see [`hls::find_frame_header`]).

pub mod cmaf;
pub mod error;
pub mod eval;
pub mod fmp4;
pub mod hls;
pub mod mp4;
pub mod nal;
pub mod obu;

mod decoder;
mod encoder;
mod ffi;
mod planes;

use serde::{Deserialize, Serialize};

use fringecast_codec::layout::{FrameLayout, LayoutGeometry};

pub use cmaf::{CmafPart, CmafSegmenter};
pub use decoder::{H264Decoder, VideoDecoder};
pub use encoder::{H264Encoder, VideoEncoder};
pub use error::VideoError;
pub use fmp4::{
    recover, Fmp4File, Fmp4Limits, Fmp4Muxer, Fmp4Reader, Fmp4Recorder, Fragment, Recovered,
    TrackConfig, VideoCodec,
};
pub use hls::{HlsPlaylist, MediaSegment, TsSegment, TsSegmenter};
pub use mp4::{AccessUnitSource, Mp4Reader, Mp4Writer, RecordingHeader, VideoReader};

/// The clock of all video timestamps (ticks per second): 90 kHz, as MPEG-TS.
pub const CLOCK_HZ: i64 = 90_000;

/// The video codec of a stream.
///
/// | codec | encoder (FFmpeg) | decoder (FFmpeg) | pixel modes | CRF | lossless |
/// | --- | --- | --- | --- | --- | --- |
/// | `h264` | `libx264` | `h264` | all | 0–51 | QP 0 |
/// | `hevc` | `libx265` | `hevc` | `yuv420p` (Main), `yuv420p10`, `yuv420p10s` (Main 10) | 0–51 | `lossless=1` |
/// | `av1` | `libsvtav1` | `libdav1d`, else `av1` | `yuv420p` (Main 8-bit), `yuv420p10`, `yuv420p10s` (Main 10-bit) | 0–63 | no |
///
/// Encoders and decoders are looked up by name in the linked FFmpeg; one it lacks is an error
/// that names it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Codec {
    #[default]
    H264,
    Hevc,
    Av1,
}

impl Codec {
    /// Every codec.
    pub const ALL: [Codec; 3] = [Codec::H264, Codec::Hevc, Codec::Av1];

    /// The name used in JSON, in the init message and on command lines.
    pub fn name(self) -> &'static str {
        match self {
            Codec::H264 => "h264",
            Codec::Hevc => "hevc",
            Codec::Av1 => "av1",
        }
    }

    /// The FFmpeg encoder used.
    pub fn encoder_name(self) -> &'static str {
        match self {
            Codec::H264 => "libx264",
            Codec::Hevc => "libx265",
            Codec::Av1 => "libsvtav1",
        }
    }

    /// The FFmpeg decoders tried, in order.
    pub fn decoder_names(self) -> &'static [&'static str] {
        match self {
            Codec::H264 => &["h264"],
            Codec::Hevc => &["hevc"],
            Codec::Av1 => &["libdav1d", "av1"],
        }
    }

    /// The encoder's own options key of a [`VideoSpec`] (`x264=`, `x265=`, `svtav1=`).
    pub fn params_key(self) -> &'static str {
        match self {
            Codec::H264 => "x264",
            Codec::Hevc => "x265",
            Codec::Av1 => "svtav1",
        }
    }

    /// The largest CRF.
    pub fn max_crf(self) -> u8 {
        match self {
            Codec::Av1 => 63,
            _ => 51,
        }
    }

    /// Whether units of this codec fit the MPEG-TS HLS segments ([`TsSegmenter`]): H.264 only.
    pub fn in_ts(self) -> bool {
        self == Codec::H264
    }
}

/// Rate control.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "mode", content = "value", rename_all = "snake_case")]
pub enum VideoMode {
    /// x264 at QP 0: lossless (transform bypass).
    Lossless,
    /// x264 constant rate factor (0–51; lower is better).
    Crf(u8),
}

/// How the encoded image is mapped to H.264 planes (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PixelMode {
    /// 4:4:4, the three channels straight to the planes (G, B, R), no colour matrix.
    Gbr,
    /// 4:2:0; BT.601 full-range matrix for RGB layouts, luma only for grey ones.
    Yuv420p,
    /// 4:2:0 at 10 bits per sample.
    Yuv420p10,
    /// 4:0:0 (luma only); grey layouts only.
    Gray,
    /// 4:0:0 at 10 bits per sample.
    Gray10,
    /// 4:2:0 at 10 bits, the 10-bit samples of a `sample_bits` 10 grey layout as they are.
    Yuv420p10s,
    /// 4:0:0 at 10 bits, the 10-bit samples as they are.
    Gray10s,
}

impl PixelMode {
    /// Every pixel mode.
    pub const ALL: [PixelMode; 7] = [
        PixelMode::Gbr,
        PixelMode::Yuv420p,
        PixelMode::Yuv420p10,
        PixelMode::Gray,
        PixelMode::Gray10,
        PixelMode::Yuv420p10s,
        PixelMode::Gray10s,
    ];

    /// The name used in JSON and on command lines.
    pub fn name(self) -> &'static str {
        match self {
            PixelMode::Gbr => "gbr",
            PixelMode::Yuv420p => "yuv420p",
            PixelMode::Yuv420p10 => "yuv420p10",
            PixelMode::Gray => "gray",
            PixelMode::Gray10 => "gray10",
            PixelMode::Yuv420p10s => "yuv420p10s",
            PixelMode::Gray10s => "gray10s",
        }
    }

    /// Parse a [`name`](Self::name).
    pub fn parse(s: &str) -> Result<Self, VideoError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| VideoError::Mismatch {
                what: "pixel mode",
                expected: "gbr, yuv420p, yuv420p10, gray, gray10, yuv420p10s or gray10s".into(),
                actual: format!("{s:?}"),
            })
    }

    /// Bits per sample in the H.264 stream.
    pub fn bit_depth(self) -> u32 {
        match self {
            PixelMode::Yuv420p10
            | PixelMode::Gray10
            | PixelMode::Yuv420p10s
            | PixelMode::Gray10s => 10,
            _ => 8,
        }
    }

    /// Bits of the encoded image's samples this mode carries: 10 for `yuv420p10s` and
    /// `gray10s` (the frame codec's `sample_bits` must match), 8 otherwise.
    pub fn sample_bits(self) -> u8 {
        match self {
            PixelMode::Yuv420p10s | PixelMode::Gray10s => 10,
            _ => 8,
        }
    }

    /// The default for a layout with `channels` samples per pixel: `gbr` for lossless RGB
    /// layouts, `yuv420p` otherwise (the most widely decodable).
    pub fn default_for(channels: usize, mode: VideoMode) -> Self {
        match (channels, mode) {
            (3, VideoMode::Lossless) => PixelMode::Gbr,
            _ => PixelMode::Yuv420p,
        }
    }
}

/// Everything the video encoder needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VideoConfig {
    /// The codec (H.264 when absent: recordings from before there was a choice).
    #[serde(default)]
    pub codec: Codec,
    /// Size of the encoded image (the layout's image, not the camera's).
    pub width: usize,
    pub height: usize,
    /// Samples per pixel of the encoded image (1 grey, 3 RGB).
    pub channels: usize,
    /// Frames per second.
    pub fps: f64,
    pub mode: VideoMode,
    pub pixel: PixelMode,
    /// Frames between key frames (fixed; `0`: one second, `round(fps)`).
    pub keyint: u32,
    /// No B-frames, no look-ahead, sliced threads: one access unit out per frame in.
    pub zerolatency: bool,
    /// x264 preset (ultrafast … placebo).
    pub preset: String,
    /// x264 tune besides `zerolatency` (film, animation, grain, stillimage, psnr, ssim,
    /// fastdecode), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tune: Option<String>,
    /// Extra x264 options, `key=value:key=value` (x264's own syntax, e.g.
    /// `aq-mode=0:psy-rd=0,0:deblock=-1,-1`). Applied after ours.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub x264_params: String,
    /// Encoder threads (`0`: x264's default).
    #[serde(default)]
    pub threads: usize,
}

impl VideoConfig {
    /// Defaults for the encoded images of `geometry`: 1 s key-frame interval, preset
    /// `medium`, no zerolatency, the [default pixel mode](PixelMode::default_for).
    pub fn for_layout(geometry: &LayoutGeometry, fps: f64, mode: VideoMode) -> Self {
        Self {
            codec: Codec::H264,
            width: geometry.image_width,
            height: geometry.image_height,
            channels: geometry.channels,
            fps,
            mode,
            pixel: PixelMode::default_for(geometry.channels, mode),
            keyint: 0,
            zerolatency: false,
            preset: "medium".into(),
            tune: None,
            x264_params: String::new(),
            threads: 0,
        }
    }

    /// The key-frame interval in frames (`keyint`, or one second when 0).
    pub fn gop(&self) -> u32 {
        if self.keyint > 0 {
            self.keyint
        } else {
            (self.fps.round() as u32).max(1)
        }
    }

    /// The timestamp ([`CLOCK_HZ`] ticks) of frame `index`.
    pub fn pts_of(&self, index: u64) -> i64 {
        (index as f64 * CLOCK_HZ as f64 / self.fps).round() as i64
    }

    /// One frame's duration in ticks (at least 1).
    pub fn frame_ticks(&self) -> i64 {
        ((CLOCK_HZ as f64 / self.fps).round() as i64).max(1)
    }

    /// Check the configuration (sizes, rates, mode/pixel/layout combinations).
    pub fn validate(&self) -> Result<(), VideoError> {
        let bad = |what, value: f64, expected| {
            Err(VideoError::Parameter {
                what,
                value,
                expected,
            })
        };
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 1000.0) {
            return bad("fps", self.fps, "0 < fps ≤ 1000");
        }
        if self.channels != 1 && self.channels != 3 {
            return bad(
                "channels",
                self.channels as f64,
                "1 (grey) or 3 (RGB) samples per pixel",
            );
        }
        if self.width < 16 || self.height < 16 || self.width > 16384 || self.height > 16384 {
            return Err(VideoError::Mismatch {
                what: "video image size",
                expected: "16 to 16384 pixels a side".into(),
                actual: format!("{}×{}", self.width, self.height),
            });
        }
        let subsampled = matches!(
            self.pixel,
            PixelMode::Yuv420p | PixelMode::Yuv420p10 | PixelMode::Yuv420p10s
        );
        if self.pixel.sample_bits() > 8 && self.channels != 1 {
            return Err(VideoError::Mismatch {
                what: "pixel mode for an RGB layout",
                expected: "gbr, yuv420p or yuv420p10 (10-bit samples are for grey layouts)".into(),
                actual: self.pixel.name().into(),
            });
        }
        if subsampled && (!self.width.is_multiple_of(2) || !self.height.is_multiple_of(2)) {
            return Err(VideoError::Mismatch {
                what: "4:2:0 image size",
                expected: "even width and height".into(),
                actual: format!("{}×{}", self.width, self.height),
            });
        }
        if self.codec != Codec::H264 {
            if !subsampled {
                return Err(VideoError::Mismatch {
                    what: "pixel mode for HEVC/AV1",
                    expected: "yuv420p or yuv420p10 (Main / Main 10, what phones and browsers \
                               decode), or yuv420p10s (10-bit samples)"
                        .into(),
                    actual: self.pixel.name().into(),
                });
            }
            if self.codec == Codec::Av1 && self.mode == VideoMode::Lossless {
                return Err(VideoError::Mismatch {
                    what: "AV1 rate control",
                    expected: "crf=N (libsvtav1 has no lossless mode)".into(),
                    actual: "lossless".into(),
                });
            }
            if let VideoMode::Crf(c) = self.mode {
                if c > self.codec.max_crf() {
                    return bad(
                        "CRF",
                        c as f64,
                        if self.codec == Codec::Av1 {
                            "0 to 63"
                        } else {
                            "0 to 51"
                        },
                    );
                }
                return Ok(());
            }
        }
        match (self.channels, self.pixel, self.mode) {
            (1, PixelMode::Gbr, _) => Err(VideoError::Mismatch {
                what: "pixel mode for a grey layout",
                expected: "yuv420p, yuv420p10, gray or gray10".into(),
                actual: "gbr".into(),
            }),
            (3, PixelMode::Gray | PixelMode::Gray10, _) => Err(VideoError::Mismatch {
                what: "pixel mode for an RGB layout",
                expected: "gbr, yuv420p or yuv420p10".into(),
                actual: self.pixel.name().into(),
            }),
            (3, PixelMode::Yuv420p | PixelMode::Yuv420p10, VideoMode::Lossless) => {
                Err(VideoError::Mismatch {
                    what: "pixel mode for lossless video of an RGB layout",
                    expected: "gbr (4:2:0 and the colour matrix lose information)".into(),
                    actual: self.pixel.name().into(),
                })
            }
            (_, _, VideoMode::Crf(c)) if c > 51 => bad("CRF", c as f64, "0 to 51"),
            _ => Ok(()),
        }
    }
}

/// One encoded H.264 access unit (one frame).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct AccessUnit {
    /// Annex-B NAL units (access-unit delimiter first; SPS and PPS before every key frame).
    pub data: Vec<u8>,
    /// Presentation and decoding timestamps ([`CLOCK_HZ`] ticks).
    pub pts: i64,
    pub dts: i64,
    /// An IDR frame: decoding can start here.
    pub key: bool,
}

/// A parsed video codec specification (the command line's `--codec` / `--video`).
///
/// Grammar: a codec prefix, `h264:`, `hevc:` (Main), `hevc10:` (Main 10), `av1:` (8-bit) or
/// `av110:` (10-bit), then `lossless` or `crf=N`, then optional `:key=value` options —
/// `pix=gbr|yuv420p|yuv420p10|gray|gray10|yuv420p10s|gray10s` (the `…10s` modes carry 10-bit
/// samples, see [`PixelMode`]), `preset=P`, `tune=T`, `keyint=K`, `zerolatency`,
/// `layout=L` (overrides the command's `--layout`), `fine=K` (fine factor of
/// `luma_tiles_dual`), and last the encoder's own options (the rest of the string, `k=v:k=v`):
/// `x264=…`, `x265=…` or `svtav1=…`. `hevc10` and `av110` default to `pix=yuv420p10`, `hevc`
/// and `av1` to `yuv420p`. For AV1 the preset is SVT-AV1's number (0–13).
#[derive(Clone, Debug, PartialEq)]
pub struct VideoSpec {
    /// The string it was parsed from.
    pub text: String,
    pub codec: Codec,
    pub mode: VideoMode,
    pub pixel: Option<PixelMode>,
    pub preset: Option<String>,
    pub tune: Option<String>,
    pub keyint: Option<u32>,
    pub zerolatency: bool,
    pub layout: Option<FrameLayout>,
    pub fine_factor: Option<f64>,
    /// The encoder's own options (`x264=`, `x265=` or `svtav1=`).
    pub x264_params: String,
}

/// The codec prefixes of [`VideoSpec`]: name, codec, default pixel mode.
const PREFIXES: [(&str, Codec, Option<PixelMode>); 5] = [
    ("h264", Codec::H264, None),
    ("hevc", Codec::Hevc, Some(PixelMode::Yuv420p)),
    ("hevc10", Codec::Hevc, Some(PixelMode::Yuv420p10)),
    ("av1", Codec::Av1, Some(PixelMode::Yuv420p)),
    ("av110", Codec::Av1, Some(PixelMode::Yuv420p10)),
];

impl VideoSpec {
    /// True when `s` names a video codec (`h264`, `hevc`, `hevc10`, `av1`, `av110`, alone or
    /// followed by `:`).
    pub fn is_video(s: &str) -> bool {
        fringecast_codec::eval::is_video_codec(s)
    }

    /// Parse a specification (see the type docs).
    pub fn parse(s: &str) -> Result<Self, VideoError> {
        let bad = |why: &str| {
            VideoError::Video(format!(
                "codec {s:?}: {why}; expected h264:, hevc:, hevc10:, av1: or av110:, then \
                 lossless or crf=N, then options \
                 :pix=…:preset=…:tune=…:keyint=K:zerolatency:layout=…:fine=K:x264=…|x265=…|svtav1=…"
            ))
        };
        let (prefix, rest) = s.split_once(':').unwrap_or((s, ""));
        let &(_, codec, default_pixel) = PREFIXES
            .iter()
            .find(|p| p.0 == prefix)
            .ok_or_else(|| bad("unknown codec"))?;
        let key = format!("{}=", codec.params_key());
        let (head, params) = match rest.find(&key) {
            Some(i) => (&rest[..i], rest[i + key.len()..].to_string()),
            None => (rest, String::new()),
        };
        let mut spec = VideoSpec {
            text: s.to_string(),
            codec,
            mode: VideoMode::Lossless,
            pixel: default_pixel,
            preset: None,
            tune: None,
            keyint: None,
            zerolatency: false,
            layout: None,
            fine_factor: None,
            x264_params: params,
        };
        let max = codec.max_crf();
        let crf_range = format!("CRF must be 0–{max}");
        let mut mode = None;
        for part in head.split(':').filter(|p| !p.is_empty()) {
            let (k, v) = part.split_once('=').unwrap_or((part, ""));
            match k {
                "lossless" if v.is_empty() => mode = Some(VideoMode::Lossless),
                "crf" => {
                    let c: u8 = v.parse().map_err(|_| bad(&crf_range))?;
                    if c > max {
                        return Err(bad(&crf_range));
                    }
                    mode = Some(VideoMode::Crf(c));
                }
                "pix" => spec.pixel = Some(PixelMode::parse(v)?),
                "preset" if !v.is_empty() => spec.preset = Some(v.into()),
                "tune" if !v.is_empty() => spec.tune = Some(v.into()),
                "keyint" => {
                    spec.keyint = Some(
                        v.parse()
                            .ok()
                            .filter(|&k| k > 0)
                            .ok_or_else(|| bad("keyint must be a positive frame count"))?,
                    )
                }
                "zerolatency" if v.is_empty() => spec.zerolatency = true,
                "layout" => spec.layout = Some(FrameLayout::parse(v)?),
                "fine" => {
                    spec.fine_factor = Some(
                        v.parse()
                            .ok()
                            .filter(|k: &f64| k.is_finite() && *k >= 1.0)
                            .ok_or_else(|| bad("fine must be a number ≥ 1"))?,
                    )
                }
                _ => return Err(bad(&format!("unknown option {part:?}"))),
            }
        }
        spec.mode = mode.ok_or_else(|| bad("give lossless or crf=N"))?;
        Ok(spec)
    }

    /// The encoder configuration for the images of `geometry` at `fps`.
    pub fn config(&self, geometry: &LayoutGeometry, fps: f64) -> VideoConfig {
        let mut c = VideoConfig::for_layout(geometry, fps, self.mode);
        c.codec = self.codec;
        if self.codec == Codec::Av1 && self.preset.is_none() {
            c.preset = encoder::SVT_DEFAULT_PRESET.into();
        }
        if let Some(p) = self.pixel {
            c.pixel = p;
        }
        if let Some(p) = &self.preset {
            c.preset = p.clone();
        }
        c.tune = self.tune.clone();
        if let Some(k) = self.keyint {
            c.keyint = k;
        }
        c.zerolatency = self.zerolatency;
        c.x264_params = self.x264_params.clone();
        c
    }
}

/// FFmpeg's error as ours.
pub(crate) fn ff(context: &str, e: ffmpeg_next::Error) -> VideoError {
    VideoError::Video(format!("{context}: {e}"))
}

/// The largest block FFmpeg may allocate at once in this process (`av_max_alloc`; FFmpeg's own
/// default is 2 GiB). Above every block fringecast needs: a 32 Mpx 16-bit plane is 64 MiB,
/// the demuxer's index of a 96-hour 30 fps recording about 250 MiB. It bounds what a demuxer
/// allocates for a table whose declared count no box check caught (a 2 KB MP4 once made FFmpeg
/// allocate 256 MiB for its `keys` table; [`mp4`] now refuses that file first).
pub const MAX_FFMPEG_BLOCK: usize = 256 << 20;

/// Initialise FFmpeg once (quiet logging: errors come back as [`VideoError`]s; single
/// allocations capped at [`MAX_FFMPEG_BLOCK`]).
pub(crate) fn init() -> Result<(), VideoError> {
    static INIT: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    INIT.get_or_init(|| {
        ffmpeg_next::init().map_err(|e| e.to_string())?;
        ffmpeg_next::util::log::set_level(ffmpeg_next::util::log::Level::Fatal);
        ffi::limit_block_size(MAX_FFMPEG_BLOCK);
        Ok(())
    })
    .clone()
    .map_err(|e| VideoError::Video(format!("cannot initialise FFmpeg: {e}")))
}
