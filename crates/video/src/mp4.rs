//! Self-describing MP4 recordings ([`Mp4Writer`], [`Mp4Reader`]) and decoding any source of
//! access units back into images ([`VideoReader`]).
//!
//! The recording's [`RecordingHeader`] is compact JSON in the MP4 metadata tag
//! [`MP4_TAG`] (`moov/meta` `mdta` key, FFmpeg's `use_metadata_tags`; the file is written
//! with `faststart`, so the metadata and sample tables precede the media data).

use std::path::{Path, PathBuf};

use ffmpeg_next::codec;
use ffmpeg_next::format;
use ffmpeg_next::media;
use ffmpeg_next::{Dictionary, Packet, Rational};
use serde::{Deserialize, Serialize};

use super::nal::{self, AvcConfig};
use super::{ff, init, AccessUnit, H264Decoder, H264Encoder, VideoConfig, CLOCK_HZ};
use crate::error::VideoError;
use fringecast_codec::layout::{EncodedImage, LayoutGeometry};
use fringecast_codec::params::{FrameHeader, Limits};

/// The metadata key holding the [`RecordingHeader`].
pub const MP4_TAG: &str = "fringecast";
/// The `format` of every recording header.
pub const RECORDING_FORMAT: &str = "fringecast-video";
/// The recording header version written and read.
pub const RECORDING_VERSION: u32 = 1;

/// What a recording (or a stream's sidecar) says about its video: the frame codec's header
/// (codec parameters and, usually, the calibration) and the H.264 configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RecordingHeader {
    /// Always [`RECORDING_FORMAT`].
    pub format: String,
    /// Always [`RECORDING_VERSION`].
    pub version: u32,
    /// Codec parameters and calibration of every frame.
    pub frame: FrameHeader,
    /// How the images were put into H.264 (informative for decoding: the decoder reads the
    /// plane mapping from the stream).
    pub video: VideoConfig,
}

impl RecordingHeader {
    /// A header for frames of `frame` encoded with `video`.
    pub fn new(frame: FrameHeader, video: VideoConfig) -> Self {
        Self {
            format: RECORDING_FORMAT.into(),
            version: RECORDING_VERSION,
            frame,
            video,
        }
    }

    /// The layout geometry of the encoded images.
    pub fn geometry(&self) -> LayoutGeometry {
        let p = &self.frame.params;
        p.layout.geometry(p.width, p.height)
    }

    /// Compact JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// Parse and validate outside bytes (the frame header as [`FrameHeader::from_json`], and
    /// the video size against the layout).
    pub fn from_json(bytes: &[u8], limits: &Limits) -> Result<Self, VideoError> {
        if bytes.len() > limits.max_header_bytes {
            return Err(VideoError::TooLarge {
                what: "recording header (bytes)",
                value: bytes.len() as u64,
                limit: limits.max_header_bytes as u64,
            });
        }
        let v: serde_json::Value = serde_json::from_slice(bytes)
            .map_err(|e| VideoError::ForeignParams(format!("recording header is not JSON: {e}")))?;
        let format = v.get("format").and_then(|f| f.as_str());
        if format != Some(RECORDING_FORMAT) {
            return Err(VideoError::ForeignParams(format!(
                "recording header format is {format:?}, expected {RECORDING_FORMAT:?}"
            )));
        }
        let version = v.get("version").and_then(|f| f.as_u64());
        if version != Some(RECORDING_VERSION as u64) {
            return Err(VideoError::ForeignParams(format!(
                "recording header version {version:?}, expected {RECORDING_VERSION}"
            )));
        }
        let frame_json = v
            .get("frame")
            .map(|f| serde_json::to_vec(f).unwrap_or_default())
            .ok_or_else(|| VideoError::ForeignParams("recording header has no frame".into()))?;
        let frame = FrameHeader::from_json(&frame_json, limits.max_header_bytes)?;
        let video: VideoConfig =
            serde_json::from_value(v.get("video").cloned().unwrap_or_default())
                .map_err(|e| VideoError::ForeignParams(format!("recording header video: {e}")))?;
        let h = Self::new(frame, video);
        let g = h.geometry();
        if (g.image_width, g.image_height, g.channels)
            != (h.video.width, h.video.height, h.video.channels)
        {
            return Err(VideoError::ForeignParams(format!(
                "recording header: video {}×{}×{} but layout {} of {}×{} gives {}×{}×{}",
                h.video.width,
                h.video.height,
                h.video.channels,
                g.layout.name(),
                g.width,
                g.height,
                g.image_width,
                g.image_height,
                g.channels
            )));
        }
        if (g.image_width as u64) * (g.image_height as u64) > limits.max_pixels {
            return Err(VideoError::TooLarge {
                what: "video image pixels",
                value: (g.image_width * g.image_height) as u64,
                limit: limits.max_pixels,
            });
        }
        Ok(h)
    }
}

/// Writes access units of one [`H264Encoder`] into an MP4 file with a [`RecordingHeader`].
pub struct Mp4Writer {
    octx: format::context::Output,
    stream_tb: Rational,
    frame_ticks: i64,
    written: u64,
    path: PathBuf,
}

impl std::fmt::Debug for Mp4Writer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mp4Writer")
            .field("path", &self.path)
            .field("written", &self.written)
            .finish_non_exhaustive()
    }
}

impl Mp4Writer {
    /// Create `path` for the stream of `encoder`, tagged with `header`.
    pub fn create(
        path: &Path,
        encoder: &H264Encoder,
        header: &RecordingHeader,
    ) -> Result<Self, VideoError> {
        init()?;
        let name = path.display().to_string();
        let mut octx =
            format::output_as(path, "mp4").map_err(|e| ff(&format!("cannot create {name}"), e))?;
        let codec = ffmpeg_next::encoder::find(codec::Id::H264);
        {
            let mut ost = octx
                .add_stream(codec)
                .map_err(|e| ff("MP4 video stream", e))?;
            ost.set_parameters(encoder.parameters());
            ost.set_time_base(Rational::new(1, CLOCK_HZ as i32));
        }
        let mut meta = Dictionary::new();
        meta.set(MP4_TAG, &header.to_json());
        octx.set_metadata(meta);
        let mut opts = Dictionary::new();
        opts.set("movflags", "+faststart+use_metadata_tags");
        octx.write_header_with(opts)
            .map_err(|e| ff(&format!("cannot write the MP4 header of {name}"), e))?;
        let stream_tb = octx
            .stream(0)
            .map(|s| s.time_base())
            .unwrap_or(Rational::new(1, CLOCK_HZ as i32));
        Ok(Self {
            octx,
            stream_tb,
            frame_ticks: encoder.config().frame_ticks(),
            written: 0,
            path: path.to_path_buf(),
        })
    }

    /// Append one access unit (in decoding order, as the encoder gives them).
    pub fn write(&mut self, au: &AccessUnit) -> Result<(), VideoError> {
        let mut p = Packet::copy(&au.data);
        p.set_pts(Some(au.pts));
        p.set_dts(Some(au.dts));
        // A zero duration makes the muxer's edit list drop the last frame.
        p.set_duration(self.frame_ticks);
        if au.key {
            p.set_flags(codec::packet::Flags::KEY);
        }
        p.set_stream(0);
        p.rescale_ts(Rational::new(1, CLOCK_HZ as i32), self.stream_tb);
        p.write_interleaved(&mut self.octx)
            .map_err(|e| ff(&format!("cannot write to {}", self.path.display()), e))?;
        self.written += 1;
        Ok(())
    }

    /// Access units written so far.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Write the index and close the file.
    pub fn finish(mut self) -> Result<(), VideoError> {
        self.octx
            .write_trailer()
            .map_err(|e| ff(&format!("cannot finish {}", self.path.display()), e))
    }
}

/// Anything that yields H.264 access units in decoding order (Annex-B, parameter sets before
/// key frames).
pub trait AccessUnitSource {
    /// The next access unit, `None` at the end.
    fn next_access_unit(&mut self) -> Result<Option<AccessUnit>, VideoError>;
}

/// One demuxed H.264 stream of a file (MP4, MPEG-TS …), as Annex-B access units.
pub(crate) struct Demuxed {
    ictx: format::context::Input,
    index: usize,
    tb: Rational,
    avc: AvcConfig,
    packet: Packet,
    pub(crate) expected: Option<u64>,
    pub(crate) read: u64,
    name: String,
}

impl Demuxed {
    pub(crate) fn open(path: &Path) -> Result<Self, VideoError> {
        init()?;
        let name = path.display().to_string();
        if !path.is_file() {
            return Err(VideoError::Video(format!("{name}: no such file")));
        }
        let ictx = format::input(path).map_err(|e| {
            ff(
                &format!("{name} is not a readable video file (truncated or corrupt?)"),
                e,
            )
        })?;
        let (index, tb, params, frames) = {
            let s = ictx
                .streams()
                .best(media::Type::Video)
                .ok_or_else(|| VideoError::Video(format!("{name} has no video stream")))?;
            (s.index(), s.time_base(), s.parameters(), s.frames())
        };
        if params.id() != codec::Id::H264 {
            return Err(VideoError::Video(format!(
                "{name}: the video stream is {:?}, expected H.264",
                params.id()
            )));
        }
        let extradata = super::ffi::parameters_extradata(&params);
        let avc = if extradata.is_empty() {
            AvcConfig {
                length_size: 0,
                parameter_sets: Vec::new(),
            }
        } else {
            nal::parse_avcc(&extradata)?
        };
        Ok(Self {
            ictx,
            index,
            tb,
            avc,
            packet: Packet::empty(),
            expected: (frames > 0).then_some(frames as u64),
            read: 0,
            name,
        })
    }

    pub(crate) fn metadata(&self, key: &str) -> Option<String> {
        self.ictx.metadata().get(key).map(str::to_string)
    }
}

impl AccessUnitSource for Demuxed {
    fn next_access_unit(&mut self) -> Result<Option<AccessUnit>, VideoError> {
        loop {
            match self.packet.read(&mut self.ictx) {
                Ok(()) => {}
                Err(ffmpeg_next::Error::Eof) => {
                    if let Some(n) = self.expected.filter(|&n| n > self.read) {
                        return Err(VideoError::Video(format!(
                            "{} is truncated: its index lists {n} frames, only {} could be read",
                            self.name, self.read
                        )));
                    }
                    return Ok(None);
                }
                Err(e) => {
                    return Err(ff(
                        &format!("{}: read error after {} frames", self.name, self.read),
                        e,
                    ))
                }
            }
            if self.packet.stream() != self.index {
                continue;
            }
            if self.packet.is_corrupt() {
                return Err(VideoError::Video(format!(
                    "{}: frame {} is flagged corrupt by the demuxer (truncated?)",
                    self.name, self.read
                )));
            }
            let key = self.packet.is_key();
            let to = Rational::new(1, CLOCK_HZ as i32);
            let rs = |t: Option<i64>| t.map(|t| t.rescale(self.tb, to));
            let pts = rs(self.packet.pts());
            let dts = rs(self.packet.dts()).or(pts).unwrap_or(0);
            let mut data = Vec::with_capacity(self.packet.size() + 64);
            nal::avcc_to_annexb(self.packet.data().unwrap_or(&[]), &self.avc, key, &mut data)
                .map_err(|e| VideoError::Video(format!("{}: {e}", self.name)))?;
            self.read += 1;
            return Ok(Some(AccessUnit {
                data,
                pts: pts.unwrap_or(dts),
                dts,
                key,
            }));
        }
    }
}

use ffmpeg_next::util::mathematics::Rescale;

/// Reads a recording written by [`Mp4Writer`]: its header and its access units.
pub struct Mp4Reader {
    demux: Demuxed,
    header: RecordingHeader,
}

impl std::fmt::Debug for Mp4Reader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mp4Reader")
            .field("file", &self.demux.name)
            .field("header", &self.header)
            .finish_non_exhaustive()
    }
}

impl Mp4Reader {
    /// Open a recording. Errors: not a readable MP4 (truncated index, foreign bytes), a
    /// video stream that is not H.264, no or foreign [`RecordingHeader`].
    pub fn open(path: &Path, limits: &Limits) -> Result<Self, VideoError> {
        check_boxes(path)?;
        let demux = Demuxed::open(path)?;
        let json = demux.metadata(MP4_TAG).ok_or(VideoError::MissingParams {
            container: "MP4",
            where_: "a \"fringecast\" metadata tag (moov/meta) with the recording header",
        })?;
        let header = RecordingHeader::from_json(json.as_bytes(), limits)?;
        Ok(Self { demux, header })
    }

    /// The recording's header.
    pub fn header(&self) -> &RecordingHeader {
        &self.header
    }

    /// Frames in the file's index, when it has one.
    pub fn frames(&self) -> Option<u64> {
        self.demux.expected
    }
}

impl AccessUnitSource for Mp4Reader {
    fn next_access_unit(&mut self) -> Result<Option<AccessUnit>, VideoError> {
        self.demux.next_access_unit()
    }
}

/// Walk the top-level boxes of an MP4: the first must be `ftyp`, and every box must end
/// within the file (a truncated file has its last box running past the end; FFmpeg reads
/// such files partly without complaint).
fn check_boxes(path: &Path) -> Result<(), VideoError> {
    use std::io::{Read, Seek, SeekFrom};
    let name = path.display();
    let io = |e: std::io::Error| VideoError::Video(format!("cannot read {name}: {e}"));
    let mut f = std::fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut at = 0u64;
    let mut count = 0;
    while at < len {
        let mut head = [0u8; 16];
        let n = (len - at).min(16) as usize;
        f.seek(SeekFrom::Start(at)).map_err(io)?;
        f.read_exact(&mut head[..n]).map_err(io)?;
        if n < 8 {
            return Err(VideoError::Video(format!(
                "{name} is truncated: {n} stray bytes at offset {at} where a box header should be"
            )));
        }
        let kind = String::from_utf8_lossy(&head[4..8]).into_owned();
        if count == 0 && kind != "ftyp" {
            return Err(VideoError::Video(format!(
                "{name} is not a readable video file: it does not start with an MP4 ftyp box"
            )));
        }
        let size = match u32::from_be_bytes([head[0], head[1], head[2], head[3]]) as u64 {
            0 => len - at,
            1 if n >= 16 => u64::from_be_bytes([
                head[8], head[9], head[10], head[11], head[12], head[13], head[14], head[15],
            ]),
            s => s,
        };
        if size < 8 || at.checked_add(size).is_none_or(|end| end > len) {
            return Err(VideoError::Video(format!(
                "{name} is truncated or corrupt: box {kind:?} at offset {at} declares {size} \
                 bytes, the file ends at {len}"
            )));
        }
        at += size;
        count += 1;
    }
    Ok(())
}

/// Decodes the access units of a source into encoded images of one layout geometry, in
/// presentation order, and checks at the end that every access unit gave a picture.
pub struct VideoReader<S: AccessUnitSource> {
    source: S,
    decoder: H264Decoder,
    eof: bool,
    sent: u64,
    decoded: u64,
}

impl<S: AccessUnitSource> std::fmt::Debug for VideoReader<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VideoReader")
            .field("sent", &self.sent)
            .field("decoded", &self.decoded)
            .finish_non_exhaustive()
    }
}

impl<S: AccessUnitSource> VideoReader<S> {
    /// Decode `source`'s H.264 access units as images of `geometry`.
    pub fn new(source: S, geometry: &LayoutGeometry) -> Result<Self, VideoError> {
        Self::with_codec(source, geometry, crate::Codec::H264)
    }

    /// Decode `source`'s access units of `codec` as images of `geometry`.
    pub fn with_codec(
        source: S,
        geometry: &LayoutGeometry,
        codec: crate::Codec,
    ) -> Result<Self, VideoError> {
        Ok(Self {
            source,
            decoder: H264Decoder::for_codec(codec, geometry)?,
            eof: false,
            sent: 0,
            decoded: 0,
        })
    }

    /// Bits of the encoded image's samples (see [`H264Decoder::set_sample_bits`]).
    pub fn set_sample_bits(&mut self, bits: u8) -> Result<(), VideoError> {
        self.decoder.set_sample_bits(bits)
    }

    /// The source.
    pub fn source(&self) -> &S {
        &self.source
    }

    /// The next image into `out` with its timestamp ([`CLOCK_HZ`] ticks), `None` at the end.
    pub fn next_image(&mut self, out: &mut EncodedImage) -> Result<Option<i64>, VideoError> {
        loop {
            if let Some(pts) = self.decoder.receive(out)? {
                self.decoded += 1;
                return Ok(Some(pts));
            }
            if self.eof {
                if self.decoded < self.sent {
                    return Err(VideoError::Video(format!(
                        "only {} of {} access units decoded to pictures (corrupt stream?)",
                        self.decoded, self.sent
                    )));
                }
                return Ok(None);
            }
            match self.source.next_access_unit()? {
                Some(au) => {
                    if self.sent == 0 && !au.key {
                        return Err(VideoError::Video(
                            "the stream does not start with a key frame".into(),
                        ));
                    }
                    self.decoder.send(&au.data, au.pts)?;
                    self.sent += 1;
                }
                None => {
                    self.decoder.send_eof()?;
                    self.eof = true;
                }
            }
        }
    }

    /// Images decoded so far.
    pub fn decoded(&self) -> u64 {
        self.decoded
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_size_that_overflows_the_cursor_is_refused_not_a_panic() {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("huge.mp4");
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&16u32.to_be_bytes());
        bytes.extend_from_slice(b"ftypisom\0\0\0\0");
        // a box with a 64-bit size of u64::MAX: `at + size` overflows
        bytes.extend_from_slice(&1u32.to_be_bytes());
        bytes.extend_from_slice(b"mdat");
        bytes.extend_from_slice(&u64::MAX.to_be_bytes());
        std::fs::write(&path, &bytes).expect("write");
        let e = check_boxes(&path).unwrap_err().to_string();
        assert!(
            e.contains("\"mdat\"") && e.contains("truncated or corrupt"),
            "{e}"
        );
    }
}
