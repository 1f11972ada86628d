//! [`VideoDecoder`]: H.264, HEVC or AV1 access units → encoded images (FFmpeg's decoders).

use ffmpeg_next::codec::{self, threading};
use ffmpeg_next::util::frame;
use ffmpeg_next::{Dictionary, Packet};

use super::planes::{read_frame, read_samples10};
use super::{ff, init, Codec};
use crate::error::VideoError;
use fringecast_codec::layout::{EncodedImage, LayoutGeometry};

/// The decoder of H.264 streams (the name from before there was a choice of codec).
pub type H264Decoder = VideoDecoder;

/// Decodes an H.264, HEVC or AV1 stream back into the encoded images of one layout geometry.
///
/// Feed access units with [`send`](Self::send) (Annex-B, or the samples of the stream the
/// decoder was opened for) and take pictures with [`receive`](Self::receive) until it returns
/// `None`; at the end [`send_eof`](Self::send_eof) and receive the rest. Pictures come out in
/// presentation order. Bitstream errors are errors (FFmpeg's `err_detect=explode`), never
/// concealed pictures; pictures of another size than the layout's are refused.
pub struct VideoDecoder {
    codec: Codec,
    dec: ffmpeg_next::decoder::Video,
    frame: frame::Video,
    width: usize,
    height: usize,
    channels: usize,
    sample_bits: u8,
}

impl std::fmt::Debug for VideoDecoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoDecoder")
            .field("codec", &self.codec)
            .field("width", &self.width)
            .field("height", &self.height)
            .field("channels", &self.channels)
            .finish_non_exhaustive()
    }
}

impl VideoDecoder {
    /// An H.264 decoder for Annex-B access units of `geometry`'s images, with frame threads
    /// (some frames of delay).
    pub fn new(geometry: &LayoutGeometry) -> Result<Self, VideoError> {
        Self::for_codec(Codec::H264, geometry)
    }

    /// A decoder of `codec` for `geometry`'s images (Annex-B for H.264 and HEVC, the
    /// low-overhead OBU format for AV1), with frame threads.
    pub fn for_codec(codec: Codec, geometry: &LayoutGeometry) -> Result<Self, VideoError> {
        Self::with_codec(
            codec,
            geometry.image_width,
            geometry.image_height,
            geometry.channels,
            false,
        )
    }

    /// An H.264 decoder for Annex-B access units of `width × height × channels` images.
    /// `low_latency`: slice threads only, so each access unit in gives its picture out at once.
    pub fn with_options(
        width: usize,
        height: usize,
        channels: usize,
        low_latency: bool,
    ) -> Result<Self, VideoError> {
        Self::with_codec(Codec::H264, width, height, channels, low_latency)
    }

    /// [`with_options`](Self::with_options) for any codec.
    pub fn with_codec(
        kind: Codec,
        width: usize,
        height: usize,
        channels: usize,
        low_latency: bool,
    ) -> Result<Self, VideoError> {
        init()?;
        let names = kind.decoder_names();
        let codec = names
            .iter()
            .find_map(|n| ffmpeg_next::decoder::find_by_name(n))
            .ok_or_else(|| {
                VideoError::Video(format!(
                    "this FFmpeg has no {} decoder (looked for {}; `ffmpeg -decoders` lists \
                     what it has)",
                    kind.name(),
                    names.join(", ")
                ))
            })?;
        let mut ctx = codec::Context::new_with_codec(codec);
        if channels != 1 && channels != 3 {
            return Err(VideoError::Mismatch {
                what: "channels of the decoded images",
                expected: "1 or 3".into(),
                actual: channels.to_string(),
            });
        }
        ctx.set_threading(threading::Config {
            kind: if low_latency {
                threading::Type::Slice
            } else {
                threading::Type::Frame
            },
            count: 0,
            ..Default::default()
        });
        let mut opts = Dictionary::new();
        opts.set("err_detect", "crccheck+bitstream+buffer+explode");
        // Not `ec=0`: FFmpeg 5.1 then flags every multi-slice picture (x264's sliced threads)
        // with DECODE_SLICES although it decoded fully.
        let dec = ctx
            .decoder()
            .open_as_with(codec, opts)
            .and_then(|o| o.video())
            .map_err(|e| ff(&format!("cannot open the {} decoder", kind.name()), e))?;
        Ok(Self {
            codec: kind,
            dec,
            frame: frame::Video::empty(),
            width,
            height,
            channels,
            sample_bits: 8,
        })
    }

    /// Bits of the encoded image's samples the stream carries (the frame header's
    /// `sample_bits`): 8 (default; 10-bit pictures of `yuv420p10`/`gray10` are divided by 4) or
    /// 10 (`yuv420p10s`/`gray10s`: the 10-bit luma as it is, grey layouts only).
    pub fn set_sample_bits(&mut self, bits: u8) -> Result<(), VideoError> {
        if bits != 8 && !(bits == 10 && self.channels == 1) {
            return Err(VideoError::Mismatch {
                what: "sample bits of the decoded images",
                expected: "8, or 10 for a grey layout".into(),
                actual: format!("{bits} with {} channels", self.channels),
            });
        }
        self.sample_bits = bits;
        Ok(())
    }

    /// Give the decoder one access unit (or MP4 sample) with its presentation time.
    pub fn send(&mut self, data: &[u8], pts: i64) -> Result<(), VideoError> {
        let mut p = Packet::copy(data);
        p.set_pts(Some(pts));
        self.dec.send_packet(&p).map_err(|e| {
            ff(
                &format!(
                    "{} decoding failed (corrupt or not {})",
                    self.codec.name(),
                    self.codec.name()
                ),
                e,
            )
        })
    }

    /// Signal the end of the stream (then [`receive`](Self::receive) the delayed pictures).
    pub fn send_eof(&mut self) -> Result<(), VideoError> {
        match self.dec.send_eof() {
            Ok(()) | Err(ffmpeg_next::Error::Eof) => Ok(()),
            Err(e) => Err(ff(
                &format!("{} decoder end of stream", self.codec.name()),
                e,
            )),
        }
    }

    /// The next decoded picture into `out`, with its timestamp; `None` when the decoder needs
    /// more input (or has none left after [`send_eof`](Self::send_eof)).
    pub fn receive(&mut self, out: &mut EncodedImage) -> Result<Option<i64>, VideoError> {
        match self.dec.receive_frame(&mut self.frame) {
            Ok(()) => {}
            Err(ffmpeg_next::Error::Eof) => return Ok(None),
            Err(ffmpeg_next::Error::Other { errno }) if errno == ffmpeg_next::error::EAGAIN => {
                return Ok(None)
            }
            Err(e) => {
                return Err(ff(
                    &format!("{} decoding failed (corrupt stream)", self.codec.name()),
                    e,
                ))
            }
        }
        if self.frame.is_corrupt() || self.frame.has_decode_errors() {
            return Err(VideoError::Video(format!(
                "{} decoding failed: the decoder flagged a corrupt picture (pts {:?}, \
                 corrupt {}, error flags {:?})",
                self.codec.name(),
                self.frame.pts(),
                self.frame.is_corrupt(),
                self.frame.decode_error_flags()
            )));
        }
        let (w, h) = (self.frame.width() as usize, self.frame.height() as usize);
        if (w, h) != (self.width, self.height) {
            return Err(VideoError::Mismatch {
                what: "decoded picture size",
                expected: format!("{}×{} (the layout's image)", self.width, self.height),
                actual: format!("{w}×{h}"),
            });
        }
        if self.sample_bits > 8 {
            read_samples10(&self.frame, out)?;
        } else {
            read_frame(&self.frame, self.channels, out)?;
        }
        Ok(Some(
            self.frame.timestamp().or(self.frame.pts()).unwrap_or(0),
        ))
    }
}
