//! [`H264Encoder`]: encoded images → H.264 access units (libx264 through FFmpeg).

use ffmpeg_next::codec::{self, threading};
use ffmpeg_next::util::{color, frame, picture};
use ffmpeg_next::{Dictionary, Packet, Rational};

use super::nal::{self, AvcConfig};
use super::planes::{fill_frame, pixel_format};
use super::{ff, init, AccessUnit, PixelMode, VideoConfig, VideoMode, CLOCK_HZ};
use crate::error::VideoError;
use fringecast_codec::layout::EncodedImage;

/// An H.264 encoder for one stream of encoded images (see the [module docs](super)).
///
/// Options given to x264: the preset, `tune` (plus `zerolatency` when asked), `qp=0`
/// (lossless) or `crf=N`, and `keyint=K:min-keyint=K:scenecut=0:aud=1` (fixed GOPs,
/// access-unit delimiters) followed by [`VideoConfig::x264_params`].
pub struct H264Encoder {
    cfg: VideoConfig,
    enc: ffmpeg_next::encoder::video::Encoder,
    frame: frame::Video,
    packet: Packet,
    avc: AvcConfig,
    flushed: bool,
}

impl std::fmt::Debug for H264Encoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("H264Encoder")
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

impl H264Encoder {
    /// Open libx264 for `cfg` (checked with [`VideoConfig::validate`]).
    pub fn new(cfg: &VideoConfig) -> Result<Self, VideoError> {
        cfg.validate()?;
        init()?;
        let codec = ffmpeg_next::encoder::find_by_name("libx264").ok_or_else(|| {
            VideoError::Video(
                "this FFmpeg has no libx264 encoder (install libx264 / an FFmpeg built with it)"
                    .into(),
            )
        })?;
        let mut v = codec::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(|e| ff("libx264 context", e))?;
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
        opts.set("preset", &cfg.preset);
        let tune = match (&cfg.tune, cfg.zerolatency) {
            (Some(t), true) => Some(format!("{t},zerolatency")),
            (Some(t), false) => Some(t.clone()),
            (None, true) => Some("zerolatency".into()),
            (None, false) => None,
        };
        if let Some(t) = &tune {
            opts.set("tune", t);
        }
        match cfg.mode {
            VideoMode::Lossless => opts.set("qp", "0"),
            VideoMode::Crf(c) => opts.set("crf", &c.to_string()),
        }
        let k = cfg.gop();
        let mut params = format!("keyint={k}:min-keyint={k}:scenecut=0:aud=1");
        if !cfg.x264_params.is_empty() {
            params.push(':');
            params.push_str(&cfg.x264_params);
        }
        opts.set("x264-params", &params);
        let enc = v.open_as_with(codec, opts).map_err(|e| {
            ff(
                &format!(
                    "cannot open libx264 ({}×{} {}, preset {:?}, tune {:?}, x264-params {params:?})",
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
        let avc = AvcConfig {
            length_size: 0,
            parameter_sets: nal::parameter_sets(&extradata),
        };
        if avc.parameter_sets.is_empty() {
            return Err(VideoError::Video(
                "libx264 produced no SPS/PPS in its global header".into(),
            ));
        }
        let frame = frame::Video::new(pixel_format(cfg.pixel), cfg.width as u32, cfg.height as u32);
        Ok(Self {
            cfg: cfg.clone(),
            enc,
            frame,
            packet: Packet::empty(),
            avc,
            flushed: false,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &VideoConfig {
        &self.cfg
    }

    /// The stream's parameter sets, SPS then PPS, Annex-B with 4-byte start codes (the same
    /// bytes precede every key frame's slices).
    pub fn extradata(&self) -> &[u8] {
        &self.avc.parameter_sets
    }

    /// Stream parameters for a muxer (with the global header).
    pub(crate) fn parameters(&self) -> codec::Parameters {
        codec::Parameters::from(&self.enc)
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
        if (image.width, image.height, image.channels) != (c.width, c.height, c.channels)
            || image.data.len() != c.width * c.height * c.channels
        {
            return Err(VideoError::Mismatch {
                what: "image to encode",
                expected: format!("{}×{}×{}", c.width, c.height, c.channels),
                actual: format!(
                    "{}×{}×{} ({} bytes)",
                    image.width,
                    image.height,
                    image.channels,
                    image.data.len()
                ),
            });
        }
        fill_frame(image, c.pixel, &mut self.frame);
        self.frame.set_pts(Some(pts));
        self.frame.set_kind(picture::Type::None);
        self.enc
            .send_frame(&self.frame)
            .map_err(|e| ff("libx264 send_frame", e))?;
        self.drain(out)
    }

    /// Finish the stream: the delayed access units (none with `zerolatency`) go to `out`.
    pub fn flush(&mut self, out: &mut Vec<AccessUnit>) -> Result<(), VideoError> {
        if !self.flushed {
            self.flushed = true;
            self.enc.send_eof().map_err(|e| ff("libx264 send_eof", e))?;
        }
        self.drain(out)
    }

    fn drain(&mut self, out: &mut Vec<AccessUnit>) -> Result<(), VideoError> {
        loop {
            match self.enc.receive_packet(&mut self.packet) {
                Ok(()) => {
                    let key = self.packet.is_key();
                    let pts = self.packet.pts().unwrap_or(0);
                    let dts = self.packet.dts().unwrap_or(pts);
                    let mut data = Vec::with_capacity(self.packet.size() + 64);
                    nal::avcc_to_annexb(
                        self.packet.data().unwrap_or(&[]),
                        &self.avc,
                        key,
                        &mut data,
                    )?;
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
                Err(e) => return Err(ff("libx264 receive_packet", e)),
            }
        }
    }
}
