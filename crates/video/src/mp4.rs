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

/// Walk the boxes of an MP4 before FFmpeg sees it: the first must be `ftyp`; every box must
/// end within the file and within the box that holds it (a truncated file has its last box
/// running past the end; FFmpeg reads such files partly without complaint); and every sample
/// table must hold the entries its count declares. FFmpeg's MP4 demuxer allocates some tables
/// by their declared count before reading them: a 2 KB file whose `keys` box declared 2²⁵
/// entries made it allocate (and zero) 256 MiB. With this walk, what FFmpeg allocates for a
/// table is bounded by the bytes of the file.
fn check_boxes(path: &Path) -> Result<(), VideoError> {
    let name = path.display().to_string();
    let io = |e: std::io::Error| VideoError::Video(format!("cannot read {name}: {e}"));
    let mut f = std::fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut walk = BoxWalk {
        file: &mut f,
        len,
        name: &name,
    };
    walk.children(0, len, 0, true)
}

/// Boxes whose payload is a sequence of boxes that FFmpeg's demuxer parses by type (`meta`
/// after its version and flags, when it has them). FFmpeg also reads the boxes after a
/// sample entry's fixed fields this way; no sample table belongs there, and what FFmpeg
/// allocates for one is capped by `av_max_alloc` (`crate::init`).
const CONTAINERS: [&[u8; 4]; 19] = [
    b"moov", b"trak", b"mdia", b"minf", b"stbl", b"edts", b"dinf", b"udta", b"meta", b"ilst",
    b"moof", b"traf", b"mvex", b"mfra", b"tref", b"wave", b"sinf", b"schi", b"hoov",
];

/// Boxes nested deeper than this are refused (ours nest 6 deep).
const MAX_BOX_DEPTH: u32 = 16;

struct BoxWalk<'a> {
    file: &'a mut std::fs::File,
    len: u64,
    name: &'a str,
}

impl BoxWalk<'_> {
    /// Up to `buf.len()` bytes at `at`, no further than `end`; returns how many were read.
    fn read_at(&mut self, at: u64, end: u64, buf: &mut [u8]) -> Result<usize, VideoError> {
        use std::io::{Read, Seek, SeekFrom};
        let n = (end.saturating_sub(at)).min(buf.len() as u64) as usize;
        let io = |e: std::io::Error| VideoError::Video(format!("cannot read {}: {e}", self.name));
        self.file.seek(SeekFrom::Start(at)).map_err(io)?;
        self.file.read_exact(&mut buf[..n]).map_err(io)?;
        Ok(n)
    }

    fn corrupt(&self, what: String) -> VideoError {
        VideoError::Video(format!("{} is truncated or corrupt: {what}", self.name))
    }

    /// The boxes from `start` to `end` (the file, or a container's payload).
    fn children(&mut self, start: u64, end: u64, depth: u32, top: bool) -> Result<(), VideoError> {
        let mut at = start;
        let mut count = 0u64;
        while at < end {
            let mut head = [0u8; 16];
            let n = self.read_at(at, end, &mut head)?;
            if n < 8 {
                return Err(if top {
                    VideoError::Video(format!(
                        "{} is truncated: {n} stray bytes at offset {at} where a box header \
                         should be",
                        self.name
                    ))
                } else {
                    self.corrupt(format!(
                        "{n} stray bytes at offset {at} where a box header should be, inside \
                         a box that ends at {end}"
                    ))
                });
            }
            let kind = [head[4], head[5], head[6], head[7]];
            let label = || String::from_utf8_lossy(&kind).into_owned();
            if top && count == 0 && &kind != b"ftyp" {
                return Err(VideoError::Video(format!(
                    "{} is not a readable video file: it does not start with an MP4 ftyp box",
                    self.name
                )));
            }
            let (size, header) = match u32::from_be_bytes([head[0], head[1], head[2], head[3]]) {
                0 => (end - at, 8),
                1 if n >= 16 => (
                    u64::from_be_bytes(head[8..16].try_into().expect("8 bytes")),
                    16,
                ),
                s => (u64::from(s), 8),
            };
            if size < header || at.checked_add(size).is_none_or(|e| e > end) {
                let within = if top {
                    format!("the file ends at {}", self.len)
                } else {
                    format!("the box holding it ends at {end}")
                };
                return Err(self.corrupt(format!(
                    "box {:?} at offset {at} declares {size} bytes, {within}",
                    label()
                )));
            }
            if &kind == b"cmov" {
                return Err(VideoError::Video(format!(
                    "{}: box \"cmov\" at offset {at} is a compressed movie header, which is \
                     not read (expected a recording's plain moov)",
                    self.name
                )));
            }
            let payload = at + header;
            let box_end = at + size;
            // (FFmpeg reads a `free` box that holds an `mvhd` or `cmov` as the moov)
            let mut moov_in_free = false;
            if &kind == b"free" {
                let mut peek = [0u8; 8];
                moov_in_free = self.read_at(payload, box_end, &mut peek)? == 8
                    && matches!(&peek[4..8], b"mvhd" | b"cmov");
            }
            if CONTAINERS.contains(&&kind) || moov_in_free {
                if depth + 1 > MAX_BOX_DEPTH {
                    return Err(self.corrupt(format!(
                        "box {:?} at offset {at} is nested more than {MAX_BOX_DEPTH} deep",
                        label()
                    )));
                }
                let mut first = payload;
                if &kind == b"meta" {
                    // ISO `meta` is a full box (version and flags first); QuickTime's may not be
                    let mut peek = [0u8; 8];
                    if self.read_at(payload, box_end, &mut peek)? == 8 && &peek[4..8] != b"hdlr" {
                        first += 4;
                    }
                }
                self.children(first.min(box_end), box_end, depth + 1, false)?;
            } else {
                self.table(&kind, at, payload, box_end)?;
            }
            at = box_end;
            count += 1;
        }
        Ok(())
    }

    /// A sample table (or `keys`) must hold the entries its count declares.
    fn table(&mut self, kind: &[u8; 4], at: u64, payload: u64, end: u64) -> Result<(), VideoError> {
        let mut b = [0u8; 24];
        let n = self.read_at(payload, end, &mut b)?;
        let word = |i: usize| -> Option<u64> {
            (i + 4 <= n)
                .then(|| u64::from(u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])))
        };
        let version = b[0];
        let flags = word(0).map_or(0, |w| w & 0x00ff_ffff);
        // (where the count is from the payload's start, the bytes between the count and the
        // entries, the bytes of each entry in the box; and, for entries whose data is
        // elsewhere, the file's bytes each stands for at least)
        let (count_at, gap, per_entry, in_file): (usize, u64, u64, u64) = match kind {
            b"stts" | b"ctts" | b"co64" | b"keys" => (4, 0, 8, 0),
            b"stsc" => (4, 0, 12, 0),
            b"stco" | b"stss" | b"stps" => (4, 0, 4, 0),
            b"elst" => (4, 0, if version == 1 { 20 } else { 12 }, 0),
            b"sbgp" => (if version == 1 { 12 } else { 8 }, 0, 8, 0),
            b"stsz" => match word(4) {
                Some(0) | None => (8, 0, 4, 0),
                Some(sample_size) => (8, 0, 0, sample_size),
            },
            b"trun" => {
                // data offset and first-sample flags, then per sample: duration, size, flags,
                // composition offset, each when its flag is set; every sample has a byte
                let fields = [0x100, 0x200, 0x400, 0x800]
                    .iter()
                    .filter(|&&f| flags & f != 0)
                    .count();
                let gap = 4 * u64::from(flags & 1 != 0) + 4 * u64::from(flags & 4 != 0);
                (4, gap, 4 * fields as u64, 1)
            }
            b"tfra" => {
                let sizes = word(8).unwrap_or(0);
                let time_and_offset = if version == 1 { 16 } else { 8 };
                let per =
                    time_and_offset + ((sizes >> 4) & 3) + ((sizes >> 2) & 3) + (sizes & 3) + 3;
                (12, 0, per, 0)
            }
            b"saiz" => {
                let skip = if flags & 1 != 0 { 8 } else { 0 };
                let default_size = u64::from(b[4 + skip]);
                (5 + skip, 0, u64::from(default_size == 0), default_size)
            }
            b"saio" => (
                4 + if flags & 1 != 0 { 8 } else { 0 },
                0,
                if version == 1 { 8 } else { 4 },
                0,
            ),
            _ => return Ok(()),
        };
        let label = String::from_utf8_lossy(kind).into_owned();
        let Some(count) = word(count_at) else {
            return Err(self.corrupt(format!(
                "box {label:?} at offset {at} ends before its entry count"
            )));
        };
        let room = (end - (payload + count_at as u64 + 4)).saturating_sub(gap);
        if count.saturating_mul(per_entry) > room {
            return Err(self.corrupt(format!(
                "box {label:?} at offset {at} declares {count} entries of {per_entry} bytes, \
                 but holds {room} bytes after its count (expected a count its box can hold)"
            )));
        }
        if count.saturating_mul(in_file) > self.len {
            return Err(self.corrupt(format!(
                "box {label:?} at offset {at} declares {count} samples of at least {in_file} \
                 bytes each, more than the whole file holds ({} bytes)",
                self.len
            )));
        }
        Ok(())
    }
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

    /// A box of `kind` around `body`.
    fn bx(kind: &[u8; 4], body: &[u8]) -> Vec<u8> {
        let mut b = ((body.len() + 8) as u32).to_be_bytes().to_vec();
        b.extend_from_slice(kind);
        b.extend_from_slice(body);
        b
    }

    /// A full box (version 0, `flags`) of `kind`: `words`, then `rest`.
    fn full(kind: &[u8; 4], flags: u32, words: &[u32], rest: &[u8]) -> Vec<u8> {
        let mut body = flags.to_be_bytes().to_vec();
        for w in words {
            body.extend_from_slice(&w.to_be_bytes());
        }
        body.extend_from_slice(rest);
        bx(kind, &body)
    }

    /// `ftyp`, then `moov` holding `moov_body`, then 64 bytes of `mdat`; checked.
    fn check(moov_body: &[u8]) -> Result<(), String> {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("t.mp4");
        let mut bytes = bx(b"ftyp", b"isom\0\0\0\0");
        bytes.extend(bx(b"moov", moov_body));
        bytes.extend(bx(b"mdat", &[0u8; 64]));
        std::fs::write(&path, &bytes).expect("write");
        check_boxes(&path).map_err(|e| e.to_string())
    }

    fn stbl(tables: &[Vec<u8>]) -> Vec<u8> {
        let stbl = bx(b"stbl", &tables.concat());
        bx(b"trak", &bx(b"mdia", &bx(b"minf", &stbl)))
    }

    #[test]
    fn sample_tables_that_hold_their_counts_pass() {
        let tables = [
            full(b"stts", 0, &[1, 3, 512], &[]),
            full(b"stsc", 0, &[1, 1, 3, 1], &[]),
            full(b"stsz", 0, &[0, 3, 10, 10, 10], &[]),
            full(b"stsz", 0, &[20, 3], &[]), // 3 samples of 20 bytes: in the file's 64
            full(b"stco", 0, &[1, 40], &[]),
            full(b"stss", 0, &[1, 1], &[]),
        ];
        let keys = full(b"keys", 0, &[1], &bx(b"mdta", b"fringecast"));
        let meta = full(b"meta", 0, &[], &[bx(b"hdlr", &[0; 25]), keys].concat());
        let trun = full(b"trun", 0x301, &[2, 8, 100, 10, 100, 10], &[]);
        let moof = bx(b"moof", &bx(b"traf", &trun));
        assert_eq!(
            check(&[stbl(&tables), bx(b"udta", &meta), moof].concat()),
            Ok(())
        );
    }

    #[test]
    fn a_table_whose_count_its_box_cannot_hold_is_refused_before_ffmpeg_allocates_it() {
        // The fuzzer's input (fuzz/regressions/video_mp4/): `keys` declaring 2^25 entries in a
        // 49-byte box made FFmpeg allocate and zero 256 MiB.
        let keys = full(b"keys", 0, &[1 << 25], &bx(b"mdta", b"fringecast"));
        let meta = full(b"meta", 0, &[], &[bx(b"hdlr", &[0; 25]), keys].concat());
        let e = check(&bx(b"udta", &meta)).unwrap_err();
        assert!(
            e.contains("box \"keys\"")
                && e.contains("declares 33554432 entries of 8 bytes")
                && e.contains("expected a count its box can hold"),
            "{e}"
        );
        for (table, name) in [
            (full(b"stsc", 0, &[2, 1, 1, 1], &[]), "stsc"),
            (full(b"stco", 0, &[u32::MAX], &[]), "stco"),
            (full(b"ctts", 0, &[1 << 28], &[]), "ctts"),
            (full(b"elst", 0, &[2, 0, 0, 0], &[]), "elst"),
        ] {
            let e = check(&stbl(&[table])).unwrap_err();
            assert!(
                e.contains(&format!("box \"{name}\"")) && e.contains("entries"),
                "{e}"
            );
        }
        // Per-sample fields of a fragment's run: sizes and flags (8 bytes each), 3 declared, 2 held.
        let trun = full(b"trun", 0x600, &[3, 100, 10, 100, 10], &[]);
        let e = check(&bx(b"moof", &bx(b"traf", &trun))).unwrap_err();
        assert!(
            e.contains("\"trun\"") && e.contains("declares 3 entries of 8 bytes"),
            "{e}"
        );
        // Samples of a constant size whose data cannot be in the file.
        let e = check(&stbl(&[full(b"stsz", 0, &[1000, 1000], &[])])).unwrap_err();
        assert!(
            e.contains("declares 1000 samples of at least 1000 bytes"),
            "{e}"
        );
        // A count with no room for it.
        let e = check(&stbl(&[full(b"stts", 0, &[], &[])])).unwrap_err();
        assert!(e.contains("ends before its entry count"), "{e}");
    }

    #[test]
    fn a_box_that_runs_past_the_box_holding_it_is_refused() {
        let mut trak = bx(b"trak", &bx(b"mdia", &[0; 16]));
        trak[8..12].copy_from_slice(&100u32.to_be_bytes()); // mdia claims 100 bytes in a 32-byte trak
        let e = check(&trak).unwrap_err();
        assert!(
            e.contains("box \"mdia\" at offset") && e.contains("the box holding it ends at"),
            "{e}"
        );
        // and a moov hidden in a `free` box, which FFmpeg reads as the moov, is walked too
        let keys = full(b"keys", 0, &[1 << 25], &[]);
        let free = bx(
            b"free",
            &[
                full(b"mvhd", 0, &[0; 24], &[]),
                bx(b"udta", &full(b"meta", 0, &[], &keys)),
            ]
            .concat(),
        );
        assert!(check(&free).unwrap_err().contains("\"keys\""));
    }

    #[test]
    fn boxes_nested_too_deep_or_compressed_movie_headers_are_refused() {
        let mut b = bx(b"trak", &[]);
        for _ in 0..20 {
            b = bx(b"trak", &b);
        }
        assert!(check(&b).unwrap_err().contains("nested more than 16 deep"));
        assert!(check(&bx(b"cmov", &[0; 8]))
            .unwrap_err()
            .contains("compressed movie header"));
    }
}
