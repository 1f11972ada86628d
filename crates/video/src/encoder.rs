//! [`VideoEncoder`]: encoded images → H.264, HEVC or AV1 access units (libx264, libx265 or
//! libsvtav1 through FFmpeg).

use ffmpeg_next::codec::{self, threading};
use ffmpeg_next::util::{color, frame, picture};
use ffmpeg_next::{Dictionary, Packet, Rational};

use super::nal::{self, AvcConfig};
use super::planes::{fill_frame, pixel_format};
use super::{ff, init, obu, AccessUnit, Codec, PixelMode, VideoConfig, VideoMode, CLOCK_HZ};
use crate::error::VideoError;
use fringecast_codec::layout::EncodedImage;

/// SVT-AV1's preset when none is given (a live-capable speed at 640×480 on two cores).
pub(crate) const SVT_DEFAULT_PRESET: &str = "10";

/// The encoder of H.264 streams (the name from before there was a choice of codec).
pub type H264Encoder = VideoEncoder;

/// A video encoder for one stream of encoded images (see the [module docs](super)).
///
/// Options given to x264: the preset, `tune` (plus `zerolatency` when asked), `qp=0`
/// (lossless) or `crf=N`, and `keyint=K:min-keyint=K:scenecut=0:aud=1` (fixed GOPs,
/// access-unit delimiters) followed by [`VideoConfig::x264_params`].
///
/// To x265: the preset, `tune`, `crf=N` or `lossless=1`, and
/// `keyint=K:min-keyint=K:scenecut=0:open-gop=0:aud=1:log-level=error` (with `zerolatency`
/// also `bframes=0:rc-lookahead=0`… through x265's own `tune=zerolatency`), then the `x265=`
/// options. To SVT-AV1: the numeric preset, `crf=N`, the GOP as the intra period with
/// `irefresh-type=2` (closed GOPs of key frames), `scd=0`, and with `zerolatency`
/// `pred-struct=1` (low delay, no look-ahead), then the `svtav1=` options.
///
/// Every key-frame access unit holds its codec's parameters: the SPS/PPS (H.264) or
/// VPS/SPS/PPS (HEVC) in Annex-B, or the sequence header OBU (AV1, low-overhead OBU format).
pub struct VideoEncoder {
    cfg: VideoConfig,
    /// `Some` from `open` until `Drop`, which closes it (AV1: under [`SVT_LIFECYCLE`]).
    enc: Option<ffmpeg_next::encoder::video::Encoder>,
    frame: frame::Video,
    packet: Packet,
    avc: AvcConfig,
    flushed: bool,
    /// A frame went in.
    sent: bool,
}

impl std::fmt::Debug for VideoEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoEncoder")
            .field("config", &self.cfg)
            .field("parameter_sets", &self.avc.parameter_sets.len())
            .finish_non_exhaustive()
    }
}

/// The frame rate as a rational (exact for integers and the NTSC rates).
pub(crate) fn fps_rational(fps: f64) -> Rational {
    let ntsc = fps * 1.001;
    if (fps - fps.round()).abs() < 1e-6 {
        Rational::new(fps.round() as i32, 1)
    } else if (ntsc - ntsc.round()).abs() < 1e-6 {
        Rational::new(ntsc.round() as i32 * 1000, 1001)
    } else {
        Rational::new((fps * 1000.0).round() as i32, 1000)
    }
}

/// Held while a libsvtav1 encoder is opened or closed, so that no two SVT-AV1 instances of
/// this process start or end at the same moment. SVT-AV1 1.4 sets process-wide state when an
/// instance starts (its run-time CPU dispatch tables, rewritten by every
/// `svt_av1_enc_init`); CI once saw a test binary that opened AV1 encoders on two threads
/// die of SIGSEGV while one started (not reproduced in 100 runs since). Encoding itself is
/// not serialised.
static SVT_LIFECYCLE: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The error of an encoder used after `Drop` began closing it (cannot happen from outside).
fn closed() -> VideoError {
    VideoError::Video("the encoder is closed".into())
}

fn svt_lifecycle(codec: Codec) -> Option<std::sync::MutexGuard<'static, ()>> {
    // a poisoned lock guards no data: take it anyway
    (codec == Codec::Av1).then(|| SVT_LIFECYCLE.lock().unwrap_or_else(|e| e.into_inner()))
}

impl Drop for VideoEncoder {
    /// An encoder dropped before [`flush`](Self::flush) is flushed first (its access units
    /// discarded): libsvtav1 (SVT-AV1 1.4, FFmpeg 5.1) hangs when closed without its end of
    /// stream, and also when the end of stream comes before any frame, so an AV1 encoder that
    /// encoded nothing first encodes one throwaway frame. Then it is closed (an AV1 encoder
    /// one at a time with every other libsvtav1 encoder of the process).
    fn drop(&mut self) {
        if !self.flushed {
            self.flushed = true;
            self.end_discarding();
        }
        let _svt = svt_lifecycle(self.cfg.codec);
        drop(self.enc.take());
    }
}

impl VideoEncoder {
    /// Open the configuration's encoder for `cfg` (checked with [`VideoConfig::validate`]).
    ///
    /// AV1: libsvtav1's global header (SVT-AV1 1.4) is a sequence header that differs from the
    /// one its key frames carry (coding-tool flags), so the sequence header of
    /// [`extradata`](Self::extradata) is taken from the key frame of a throwaway encoder of the
    /// same configuration (one frame), and every key frame's equals it: an fMP4 track's `av1C`
    /// and the codec string are the stream's own.
    pub fn new(cfg: &VideoConfig) -> Result<Self, VideoError> {
        let mut enc = Self::open(cfg)?;
        if cfg.codec == Codec::Av1 {
            let mut probe = Self::open(cfg)?;
            probe.sent = true;
            for i in 0..probe.frame.planes() {
                probe.frame.data_mut(i).fill(0);
            }
            probe.frame.set_pts(Some(0));
            probe
                .enc
                .as_mut()
                .ok_or_else(closed)?
                .send_frame(&probe.frame)
                .map_err(|e| ff("libsvtav1 send_frame (sequence header probe)", e))?;
            let mut aus = Vec::new();
            probe.flush(&mut aus)?;
            if let Some(au) = aus.iter().find(|a| a.key) {
                if let Some(sh) = obu::sequence_header(&au.data)? {
                    enc.avc.parameter_sets = sh.to_vec();
                }
            }
        }
        Ok(enc)
    }

    fn open(cfg: &VideoConfig) -> Result<Self, VideoError> {
        cfg.validate()?;
        init()?;
        let name = cfg.codec.encoder_name();
        let codec = ffmpeg_next::encoder::find_by_name(name).ok_or_else(|| {
            VideoError::Video(format!(
                "this FFmpeg has no {name} encoder, needed for {} (install an FFmpeg built \
                 with {name}; `ffmpeg -encoders` lists what it has)",
                cfg.codec.name()
            ))
        })?;
        let mut v = codec::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(|e| ff(&format!("{name} context"), e))?;
        v.set_width(cfg.width as u32);
        v.set_height(cfg.height as u32);
        v.set_format(pixel_format(cfg.pixel));
        v.set_time_base(Rational::new(1, CLOCK_HZ as i32));
        v.set_frame_rate(Some(fps_rational(cfg.fps)));
        v.set_gop(cfg.gop());
        if cfg.zerolatency {
            v.set_max_b_frames(0);
        }
        v.set_colorspace(if cfg.pixel == PixelMode::Gbr {
            color::Space::RGB
        } else {
            color::Space::BT470BG
        });
        v.set_color_range(color::Range::JPEG);
        // (libsvtav1's global header is its sequence header OBU; key frames that lack it get it
        // in `drain`, as H.264/HEVC key frames get their parameter sets)
        v.set_flags(codec::Flags::GLOBAL_HEADER);
        // libx264 takes sliced threads from the thread type (zerolatency needs them: frame
        // threads delay the output).
        v.set_threading(threading::Config {
            kind: if cfg.zerolatency {
                threading::Type::Slice
            } else {
                threading::Type::Frame
            },
            count: cfg.threads,
            ..Default::default()
        });
        let mut opts = Dictionary::new();
        let k = cfg.gop();
        let tune = match (&cfg.tune, cfg.zerolatency) {
            (Some(t), true) => Some(format!("{t},zerolatency")),
            (Some(t), false) => Some(t.clone()),
            (None, true) => Some("zerolatency".into()),
            (None, false) => None,
        };
        let (key, mut params) = match cfg.codec {
            Codec::H264 => {
                opts.set("preset", &cfg.preset);
                if let Some(t) = &tune {
                    opts.set("tune", t);
                }
                match cfg.mode {
                    VideoMode::Lossless => opts.set("qp", "0"),
                    VideoMode::Crf(c) => opts.set("crf", &c.to_string()),
                }
                (
                    "x264-params",
                    format!("keyint={k}:min-keyint={k}:scenecut=0:aud=1"),
                )
            }
            Codec::Hevc => {
                opts.set("preset", &cfg.preset);
                // x265 takes one tune only: zerolatency wins (psnr/ssim go into x265= options)
                let tune = if cfg.zerolatency {
                    Some("zerolatency".to_string())
                } else {
                    cfg.tune.clone()
                };
                if let Some(t) = &tune {
                    opts.set("tune", t);
                }
                let mut p = format!(
                    "keyint={k}:min-keyint={k}:scenecut=0:open-gop=0:aud=1:log-level=error"
                );
                match cfg.mode {
                    VideoMode::Lossless => p.push_str(":lossless=1"),
                    VideoMode::Crf(c) => opts.set("crf", &c.to_string()),
                }
                if cfg.zerolatency {
                    p.push_str(":bframes=0:rc-lookahead=0:frame-threads=1");
                }
                ("x265-params", p)
            }
            Codec::Av1 => {
                let preset: i32 = cfg.preset.parse().map_err(|_| VideoError::Mismatch {
                    what: "SVT-AV1 preset",
                    expected: "a number, 0 (slowest) to 13 (fastest)".into(),
                    actual: format!("{:?}", cfg.preset),
                })?;
                opts.set("preset", &preset.to_string());
                if let VideoMode::Crf(c) = cfg.mode {
                    opts.set("crf", &c.to_string());
                }
                let mut p = "irefresh-type=2:scd=0".to_string();
                if cfg.zerolatency {
                    p.push_str(":pred-struct=1");
                }
                if cfg.tune.as_deref() == Some("psnr") {
                    p.push_str(":tune=1");
                }
                ("svtav1-params", p)
            }
        };
        if !cfg.x264_params.is_empty() {
            params.push(':');
            params.push_str(&cfg.x264_params);
        }
        opts.set(key, &params);
        let svt = svt_lifecycle(cfg.codec);
        let enc = v.open_as_with(codec, opts);
        drop(svt);
        let enc = enc.map_err(|e| {
            ff(
                &format!(
                    "cannot open {name} ({}×{} {}, preset {:?}, tune {:?}, {key} {params:?})",
                    cfg.width,
                    cfg.height,
                    cfg.pixel.name(),
                    cfg.preset,
                    tune
                ),
                e,
            )
        })?;
        let extradata = super::ffi::context_extradata(&enc);
        let parameter_sets = match cfg.codec {
            Codec::H264 => nal::parameter_sets(&extradata),
            Codec::Hevc => nal::hevc_parameter_sets(&extradata),
            Codec::Av1 => obu::sequence_header(&extradata)?
                .map(<[u8]>::to_vec)
                .unwrap_or_default(),
        };
        if parameter_sets.is_empty() {
            return Err(VideoError::Video(format!(
                "{name} produced no parameter sets in its global header"
            )));
        }
        let avc = AvcConfig {
            length_size: 0,
            parameter_sets,
        };
        let frame = frame::Video::new(pixel_format(cfg.pixel), cfg.width as u32, cfg.height as u32);
        Ok(Self {
            cfg: cfg.clone(),
            enc: Some(enc),
            frame,
            packet: Packet::empty(),
            avc,
            flushed: false,
            sent: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &VideoConfig {
        &self.cfg
    }

    /// The stream's parameter sets, Annex-B with 4-byte start codes: SPS then PPS (H.264),
    /// VPS, SPS, PPS (HEVC); the same bytes precede every key frame's slices. For AV1 the
    /// sequence header OBU (in every key frame's temporal unit too).
    pub fn extradata(&self) -> &[u8] {
        &self.avc.parameter_sets
    }

    /// Stream parameters for a muxer (with the global header).
    pub(crate) fn parameters(&self) -> codec::Parameters {
        self.enc
            .as_ref()
            .map_or_else(codec::Parameters::new, codec::Parameters::from)
    }

    /// Encode one image with timestamp `pts` ([`CLOCK_HZ`] ticks; strictly increasing). The
    /// access units that come out are appended to `out` (with `zerolatency` exactly one).
    pub fn encode(
        &mut self,
        image: &EncodedImage,
        pts: i64,
        out: &mut Vec<AccessUnit>,
    ) -> Result<(), VideoError> {
        if self.flushed {
            return Err(VideoError::Video("encode after flush".into()));
        }
        let c = &self.cfg;
        if image.bit_depth != c.pixel.sample_bits() {
            return Err(VideoError::Mismatch {
                what: "bit depth of the image to encode",
                expected: format!(
                    "{}-bit samples (pixel mode {}; 10-bit samples take yuv420p10s or gray10s)",
                    c.pixel.sample_bits(),
                    c.pixel.name()
                ),
                actual: format!("{}-bit samples", image.bit_depth),
            });
        }
        if (image.width, image.height, image.channels) != (c.width, c.height, c.channels)
            || image.samples() != c.width * c.height * c.channels
        {
            return Err(VideoError::Mismatch {
                what: "image to encode",
                expected: format!("{}×{}×{}", c.width, c.height, c.channels),
                actual: format!(
                    "{}×{}×{} ({} bytes)",
                    image.width,
                    image.height,
                    image.channels,
                    image.samples()
                ),
            });
        }
        fill_frame(image, c.pixel, &mut self.frame);
        self.frame.set_pts(Some(pts));
        self.frame.set_kind(picture::Type::None);
        self.sent = true;
        self.enc
            .as_mut()
            .ok_or_else(closed)?
            .send_frame(&self.frame)
            .map_err(|e| ff(&format!("{} send_frame", self.cfg.codec.encoder_name()), e))?;
        self.drain(out)
    }

    /// Finish the stream: the delayed access units (none with `zerolatency`) go to `out`.
    pub fn flush(&mut self, out: &mut Vec<AccessUnit>) -> Result<(), VideoError> {
        if !self.flushed && !self.sent && self.cfg.codec == Codec::Av1 {
            // (nothing to give back; see `Drop`)
            self.flushed = true;
            self.end_discarding();
            return Ok(());
        }
        if !self.flushed {
            self.flushed = true;
            self.enc
                .as_mut()
                .ok_or_else(closed)?
                .send_eof()
                .map_err(|e| ff(&format!("{} send_eof", self.cfg.codec.encoder_name()), e))?;
        }
        self.drain(out)
    }

    /// End the stream and throw its last access units away (see `Drop`).
    fn end_discarding(&mut self) {
        let Some(enc) = self.enc.as_mut() else {
            return;
        };
        if self.cfg.codec == Codec::Av1 && !self.sent {
            self.frame.set_pts(Some(0));
            self.sent = enc.send_frame(&self.frame).is_ok();
        }
        if enc.send_eof().is_ok() {
            while enc.receive_packet(&mut self.packet).is_ok() {}
        }
    }

    fn drain(&mut self, out: &mut Vec<AccessUnit>) -> Result<(), VideoError> {
        let enc = self.enc.as_mut().ok_or_else(closed)?;
        loop {
            match enc.receive_packet(&mut self.packet) {
                Ok(()) => {
                    let key = self.packet.is_key();
                    let pts = self.packet.pts().unwrap_or(0);
                    let dts = self.packet.dts().unwrap_or(pts);
                    let mut data = Vec::with_capacity(self.packet.size() + 64);
                    let bytes = self.packet.data().unwrap_or(&[]);
                    match self.cfg.codec {
                        Codec::H264 => nal::avcc_to_annexb(bytes, &self.avc, key, &mut data)?,
                        Codec::Hevc => {
                            nal::hevc_with_parameter_sets(
                                bytes,
                                &self.avc.parameter_sets,
                                key,
                                &mut data,
                            );
                        }
                        Codec::Av1 => {
                            if key {
                                if let Some(sh) = obu::sequence_header(bytes)? {
                                    self.avc.parameter_sets = sh.to_vec();
                                }
                            }
                            obu::with_sequence_header(
                                bytes,
                                &self.avc.parameter_sets,
                                key,
                                &mut data,
                            )?;
                        }
                    }
                    out.push(AccessUnit {
                        data,
                        pts,
                        dts,
                        key,
                    });
                }
                Err(ffmpeg_next::Error::Eof) => return Ok(()),
                Err(ffmpeg_next::Error::Other { errno }) if errno == ffmpeg_next::error::EAGAIN => {
                    return Ok(())
                }
                Err(e) => {
                    return Err(ff(
                        &format!("{} receive_packet", self.cfg.codec.encoder_name()),
                        e,
                    ))
                }
            }
        }
    }
}
