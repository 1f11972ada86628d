//! MPEG-TS segments and HLS playlists: [`TsSegmenter`] (access units → one segment per GOP,
//! in memory), [`HlsPlaylist`] (rolling or VOD media playlist), and reading a local playlist
//! back ([`parse_playlist`], [`HlsSource`], [`find_frame_header`]).
//!
//! # Segments
//!
//! Each segment starts with a PAT (program 1 → PMT on PID `0x1000`) and a PMT (one H.264
//! stream, `stream_type 0x1B`, on PID `0x0100`, which also carries the PCR), then one PES per
//! access unit (stream id `0xE0`, PTS, and DTS when it differs). The first TS packet of every
//! access unit has an adaptation field with the PCR, and the random-access indicator on key
//! frames. Timestamps are the access units' plus [`TS_OFFSET`] (1.4 s, as FFmpeg's muxer, so
//! that DTS stays positive with B-frames), modulo 2³³. Continuity counters run on across
//! segments. A segment holds exactly one GOP: it starts with a key frame.
//!
//! # Parameters of an HLS stream
//!
//! HLS segments carry no fringecast parameters. A reader gets them from a **sidecar JSON**
//! next to the playlist (the server writes `init.json`, its WebSocket init message;
//! `fringecast encode --hls` writes a [`RecordingHeader`](super::RecordingHeader) there) or
//! from files given on the command line. [`find_frame_header`] accepts any JSON that holds,
//! at the top or nested in objects (up to 4 levels), an object with a member that is a
//! [`CodecParams`](fringecast_codec::CodecParams) (`format` `"fringecast-frame"`; under any key:
//! `params` in a [`FrameHeader`], `encoding` in the server's init message) and optionally a
//! `calibration` member beside it; or a bare `CodecParams`.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use super::mp4::{AccessUnitSource, Demuxed};
use super::{AccessUnit, CLOCK_HZ};
use crate::error::VideoError;
use fringecast_codec::params::{FrameHeader, FORMAT_NAME};

/// Added to every PTS/DTS in the segments (90 kHz ticks): 1.4 s.
pub const TS_OFFSET: i64 = 126_000;
/// PID of the PMT.
pub const PID_PMT: u16 = 0x1000;
/// PID of the H.264 stream (and the PCR).
pub const PID_VIDEO: u16 = 0x0100;

const TS: usize = 188;
const MASK33: i64 = (1 << 33) - 1;

/// One finished media segment: MPEG-TS ([`TsSegmenter`]) or CMAF fMP4
/// ([`CmafSegmenter`](super::cmaf::CmafSegmenter)).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MediaSegment {
    /// 0, 1, 2 … in the order the segmenter produced them (the playlist's media sequence).
    pub sequence: u64,
    /// The segment file's bytes (MPEG-TS: a multiple of 188; fMP4: `moof mdat` …).
    pub data: Vec<u8>,
    /// PTS of its first (key) frame, in the access units' clock (without [`TS_OFFSET`]).
    pub first_pts: i64,
    /// Duration in ticks (up to the next segment's first frame, or the frames' span).
    pub duration_ticks: i64,
    /// Access units in it.
    pub frames: usize,
}

/// An MPEG-TS segment (the name before fMP4 segments existed).
pub type TsSegment = MediaSegment;

impl MediaSegment {
    /// Duration in seconds.
    pub fn duration(&self) -> f64 {
        self.duration_ticks as f64 / CLOCK_HZ as f64
    }
}

#[derive(Debug)]
struct Building {
    data: Vec<u8>,
    first_pts: i64,
    end_pts: i64,
    frames: usize,
    sequence: u64,
}

/// Cuts a stream of access units into MPEG-TS segments, one per GOP.
#[derive(Debug)]
pub struct TsSegmenter {
    frame_ticks: i64,
    cc_pat: u8,
    cc_pmt: u8,
    cc_video: u8,
    current: Option<Building>,
    next_sequence: u64,
}

fn crc32_mpeg(data: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in data {
        crc ^= (b as u32) << 24;
        for _ in 0..8 {
            crc = if crc & 0x8000_0000 != 0 {
                (crc << 1) ^ 0x04c1_1db7
            } else {
                crc << 1
            };
        }
    }
    crc
}

fn psi_packet(out: &mut Vec<u8>, pid: u16, cc: &mut u8, section: &[u8]) {
    let start = out.len();
    out.extend_from_slice(&[
        0x47,
        0x40 | (pid >> 8) as u8,
        pid as u8,
        0x10 | (*cc & 0x0f),
    ]);
    *cc = cc.wrapping_add(1) & 0x0f;
    out.push(0); // pointer_field
    out.extend_from_slice(section);
    let crc = crc32_mpeg(section);
    out.extend_from_slice(&crc.to_be_bytes());
    out.resize(start + TS, 0xff);
}

fn section(table_id: u8, id: u16, body: &[u8]) -> Vec<u8> {
    // section_length counts from after the length field through the CRC.
    let len = 5 + body.len() + 4;
    let mut s = vec![
        table_id,
        0xb0 | ((len >> 8) as u8 & 0x0f),
        len as u8,
        (id >> 8) as u8,
        id as u8,
        0xc1, // version 0, current_next 1
        0,
        0,
    ];
    s.extend_from_slice(body);
    s
}

fn timestamp(prefix: u8, t: i64) -> [u8; 5] {
    let t = t & MASK33;
    [
        (prefix << 4) | (((t >> 30) as u8 & 0x07) << 1) | 1,
        (t >> 22) as u8,
        (((t >> 15) as u8 & 0x7f) << 1) | 1,
        (t >> 7) as u8,
        ((t as u8 & 0x7f) << 1) | 1,
    ]
}

impl TsSegmenter {
    /// A segmenter for a stream at `fps` (for the last segment's duration).
    pub fn new(fps: f64) -> Self {
        Self {
            frame_ticks: ((CLOCK_HZ as f64 / fps.max(1e-3)).round() as i64).max(1),
            cc_pat: 0,
            cc_pmt: 0,
            cc_video: 0,
            current: None,
            next_sequence: 0,
        }
    }

    fn start(&mut self, pts: i64) -> Building {
        let mut data = Vec::with_capacity(1 << 16);
        let pat = section(0x00, 1, &[0, 1, 0xe0 | (PID_PMT >> 8) as u8, PID_PMT as u8]);
        psi_packet(&mut data, 0, &mut self.cc_pat, &pat);
        let pmt = section(
            0x02,
            1,
            &[
                0xe0 | (PID_VIDEO >> 8) as u8,
                PID_VIDEO as u8,
                0xf0,
                0x00,
                0x1b,
                0xe0 | (PID_VIDEO >> 8) as u8,
                PID_VIDEO as u8,
                0xf0,
                0x00,
            ],
        );
        psi_packet(&mut data, PID_PMT, &mut self.cc_pmt, &pmt);
        let sequence = self.next_sequence;
        self.next_sequence += 1;
        Building {
            data,
            first_pts: pts,
            end_pts: pts,
            frames: 0,
            sequence,
        }
    }

    fn close(&self, b: Building, next_pts: Option<i64>) -> TsSegment {
        let end = next_pts.unwrap_or(b.end_pts + self.frame_ticks);
        TsSegment {
            sequence: b.sequence,
            data: b.data,
            first_pts: b.first_pts,
            duration_ticks: (end - b.first_pts).max(1),
            frames: b.frames,
        }
    }

    /// Add one access unit (decoding order). A key frame closes the segment being built and
    /// returns it; the first access unit must be a key frame.
    pub fn push(&mut self, au: &AccessUnit) -> Result<Option<TsSegment>, VideoError> {
        let mut done = None;
        if au.key {
            if let Some(b) = self.current.take() {
                done = Some(self.close(b, Some(au.pts)));
            }
            self.current = Some(self.start(au.pts));
        }
        let Some(mut b) = self.current.take() else {
            return Err(VideoError::Video(
                "an MPEG-TS segment must start with a key frame".into(),
            ));
        };
        self.write_pes(&mut b.data, au);
        b.frames += 1;
        b.end_pts = b.end_pts.max(au.pts);
        self.current = Some(b);
        Ok(done)
    }

    /// Close the segment being built, if any.
    pub fn finish(&mut self) -> Option<TsSegment> {
        self.current.take().map(|b| self.close(b, None))
    }

    fn write_pes(&mut self, out: &mut Vec<u8>, au: &AccessUnit) {
        let pts = au.pts + TS_OFFSET;
        let dts = au.dts + TS_OFFSET;
        let with_dts = dts != pts;
        let hdr_len = if with_dts { 10 } else { 5 };
        let mut pes = Vec::with_capacity(au.data.len() + 19);
        pes.extend_from_slice(&[0, 0, 1, 0xe0]);
        let len = 3 + hdr_len + au.data.len();
        let len_field = if len <= 0xffff { len as u16 } else { 0 };
        pes.extend_from_slice(&len_field.to_be_bytes());
        pes.push(0x84); // marker '10', data_alignment_indicator
        pes.push(if with_dts { 0xc0 } else { 0x80 });
        pes.push(hdr_len as u8);
        if with_dts {
            pes.extend_from_slice(&timestamp(3, pts));
            pes.extend_from_slice(&timestamp(1, dts));
        } else {
            pes.extend_from_slice(&timestamp(2, pts));
        }
        pes.extend_from_slice(&au.data);
        let pcr = (dts - self.frame_ticks).max(0) & MASK33;
        let mut at = 0;
        let mut first = true;
        while at < pes.len() {
            let mut af: Vec<u8> = Vec::new(); // adaptation field without its length byte
            if first {
                let flags = 0x10 | if au.key { 0x40 } else { 0 };
                af.push(flags);
                let base = pcr as u64;
                af.extend_from_slice(&[
                    (base >> 25) as u8,
                    (base >> 17) as u8,
                    (base >> 9) as u8,
                    (base >> 1) as u8,
                    ((base as u8 & 1) << 7) | 0x7e,
                    0,
                ]);
            }
            let has_af = !af.is_empty();
            let room = TS - 4 - if has_af { 1 + af.len() } else { 0 };
            let left = pes.len() - at;
            let (n, af_total) = if left >= room {
                (room, if has_af { Some(af.len()) } else { None })
            } else {
                // Stuff with the adaptation field so the payload fills the packet.
                let need = TS - 4 - left; // bytes of adaptation field incl. its length byte
                if need == 1 {
                    af.clear();
                } else {
                    if af.is_empty() {
                        af.push(0x00);
                    }
                    af.resize(need - 1, 0xff);
                }
                (left, Some(need - 1))
            };
            let pid = PID_VIDEO;
            let afc = if af_total.is_some() { 0x30 } else { 0x10 };
            out.extend_from_slice(&[
                0x47,
                if first { 0x40 } else { 0 } | (pid >> 8) as u8,
                pid as u8,
                afc | (self.cc_video & 0x0f),
            ]);
            self.cc_video = self.cc_video.wrapping_add(1) & 0x0f;
            if let Some(l) = af_total {
                out.push(l as u8);
                out.extend_from_slice(&af);
            }
            out.extend_from_slice(&pes[at..at + n]);
            at += n;
            first = false;
        }
    }
}

/// One segment of a media playlist.
#[derive(Clone, Debug, PartialEq)]
pub struct HlsEntry {
    pub sequence: u64,
    pub uri: String,
    /// Seconds.
    pub duration: f64,
}

/// A media playlist: rolling (the last `window` segments, for live) or complete (VOD).
#[derive(Clone, Debug, PartialEq)]
pub struct HlsPlaylist {
    window: usize,
    target_duration: f64,
    entries: VecDeque<HlsEntry>,
    ended: bool,
}

/// The conventional name of segment `sequence`: `seg_NNNNNN.ts`.
pub fn segment_name(sequence: u64) -> String {
    format!("seg_{sequence:06}.ts")
}

impl HlsPlaylist {
    /// `window`: segments kept (0: all, a VOD playlist once [ended](Self::end));
    /// `target_duration`: the nominal segment length (s).
    pub fn new(window: usize, target_duration: f64) -> Self {
        Self {
            window,
            target_duration,
            entries: VecDeque::new(),
            ended: false,
        }
    }

    /// Add a segment; returns the one that fell out of the window (delete its file).
    pub fn push(&mut self, sequence: u64, uri: &str, duration: f64) -> Option<HlsEntry> {
        self.entries.push_back(HlsEntry {
            sequence,
            uri: uri.to_string(),
            duration,
        });
        if self.window > 0 && self.entries.len() > self.window {
            self.entries.pop_front()
        } else {
            None
        }
    }

    /// Mark the stream complete (`#EXT-X-ENDLIST`).
    pub fn end(&mut self) {
        self.ended = true;
    }

    /// The segments listed now.
    pub fn entries(&self) -> impl Iterator<Item = &HlsEntry> {
        self.entries.iter()
    }

    /// The playlist text.
    pub fn render(&self) -> String {
        let longest = self
            .entries
            .iter()
            .map(|e| e.duration)
            .fold(self.target_duration, f64::max);
        let first = self.entries.front().map_or(0, |e| e.sequence);
        let mut s = String::from("#EXTM3U\n#EXT-X-VERSION:3\n");
        s += &format!(
            "#EXT-X-TARGETDURATION:{}\n",
            longest.round().max(1.0) as u64
        );
        s += &format!("#EXT-X-MEDIA-SEQUENCE:{first}\n");
        if self.window == 0 && self.ended {
            s += "#EXT-X-PLAYLIST-TYPE:VOD\n";
        }
        s += "#EXT-X-INDEPENDENT-SEGMENTS\n";
        for e in &self.entries {
            s += &format!("#EXTINF:{:.6},\n{}\n", e.duration, e.uri);
        }
        if self.ended {
            s += "#EXT-X-ENDLIST\n";
        }
        s
    }
}

/// A media playlist's segments and, for fMP4 segments, its init segment (`EXT-X-MAP`).
#[derive(Clone, Debug, PartialEq)]
pub struct MediaPlaylist {
    pub entries: Vec<HlsEntry>,
    /// The `URI` of `EXT-X-MAP` (fMP4 segments); `None`: MPEG-TS segments.
    pub map: Option<String>,
}

fn check_uri(l: &str, what: &str) -> Result<(), VideoError> {
    let p = Path::new(l);
    if l.is_empty()
        || l.contains("://")
        || p.is_absolute()
        || p.components()
            .any(|c| matches!(c, std::path::Component::ParentDir))
    {
        return Err(VideoError::Video(format!(
            "HLS playlist: {what} URI {l:?}: only relative paths below the playlist's folder are read"
        )));
    }
    Ok(())
}

/// The `URI` of an `EXT-X-MAP` tag's attributes; a `BYTERANGE` is refused.
fn map_uri(attrs: &str) -> Result<String, VideoError> {
    let bad = |m: &str| VideoError::Video(format!("HLS playlist: #EXT-X-MAP: {m}"));
    if attrs.contains("BYTERANGE=") {
        return Err(bad("byte ranges of an init segment are not supported"));
    }
    let uri = attrs
        .split_once("URI=\"")
        .and_then(|(_, r)| r.split_once('"'))
        .map(|(u, _)| u.to_string())
        .ok_or_else(|| bad("expected URI=\"…\""))?;
    check_uri(&uri, "init segment")?;
    Ok(uri)
}

/// The segments of a local media playlist (see [`parse_media_playlist`]; its init segment,
/// if any, is not returned).
pub fn parse_playlist(text: &str, max_entries: usize) -> Result<Vec<HlsEntry>, VideoError> {
    parse_media_playlist(text, max_entries).map(|p| p.entries)
}

/// A local media playlist: its segments (MPEG-TS, or fMP4 after one init segment,
/// `EXT-X-MAP`). Low-Latency HLS tags (parts, preload hints) are skipped: the segments hold
/// the same bytes. Refused: master playlists, encryption, a second, different init segment,
/// init segment byte ranges, URIs with a scheme, absolute paths or `..`, and more than
/// `max_entries` segments.
pub fn parse_media_playlist(text: &str, max_entries: usize) -> Result<MediaPlaylist, VideoError> {
    let bad = |m: String| VideoError::Video(format!("HLS playlist: {m}"));
    let mut map: Option<String> = None;
    let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
    if lines.next() != Some("#EXTM3U") {
        return Err(bad("does not start with #EXTM3U".into()));
    }
    let mut out = Vec::new();
    let mut sequence = 0u64;
    let mut exhausted = false;
    let mut duration: Option<f64> = None;
    for l in lines {
        if let Some(v) = l.strip_prefix("#EXT-X-MEDIA-SEQUENCE:") {
            sequence = v
                .parse()
                .map_err(|_| bad(format!("bad media sequence {v:?}")))?;
        } else if let Some(v) = l.strip_prefix("#EXTINF:") {
            let d = v.split(',').next().unwrap_or("");
            duration = Some(
                d.parse()
                    .ok()
                    .filter(|d: &f64| d.is_finite() && *d >= 0.0)
                    .ok_or_else(|| bad(format!("bad #EXTINF duration {d:?}")))?,
            );
        } else if l.starts_with("#EXT-X-STREAM-INF") {
            return Err(bad(
                "this is a master playlist; give the media playlist it points to".into(),
            ));
        } else if let Some(v) = l.strip_prefix("#EXT-X-KEY:") {
            if !v.contains("METHOD=NONE") {
                return Err(bad("encrypted segments are not supported".into()));
            }
        } else if let Some(v) = l.strip_prefix("#EXT-X-MAP:") {
            let uri = map_uri(v)?;
            if map.as_ref().is_some_and(|m| *m != uri) {
                return Err(bad(format!(
                    "a second init segment ({uri:?} after {:?}): a stream whose parameters \
                     change is not read; cut it at the #EXT-X-DISCONTINUITY",
                    map.unwrap_or_default()
                )));
            }
            if !out.is_empty() && map.is_none() {
                return Err(bad(format!(
                    "#EXT-X-MAP {uri:?} after {} MPEG-TS segments: mixed segment formats",
                    out.len()
                )));
            }
            map = Some(uri);
        } else if l.starts_with('#') {
            continue;
        } else {
            check_uri(l, "segment")?;
            if exhausted {
                return Err(bad(format!(
                    "segment {l:?} follows media sequence number {}, the largest there is",
                    u64::MAX
                )));
            }
            if out.len() >= max_entries {
                return Err(VideoError::TooLarge {
                    what: "HLS playlist segments",
                    value: out.len() as u64 + 1,
                    limit: max_entries as u64,
                });
            }
            out.push(HlsEntry {
                sequence,
                uri: l.to_string(),
                duration: duration
                    .take()
                    .ok_or_else(|| bad(format!("segment {l:?} has no #EXTINF before it")))?,
            });
            sequence = match sequence.checked_add(1) {
                Some(next) => next,
                None => {
                    exhausted = true;
                    sequence
                }
            };
        }
    }
    if out.is_empty() {
        return Err(bad("lists no segments".into()));
    }
    Ok(MediaPlaylist { entries: out, map })
}

/// The access units of the segments of a playlist, in order: MPEG-TS, or fMP4 after an init
/// segment ([`with_map`](Self::with_map)).
pub struct HlsSource {
    files: VecDeque<PathBuf>,
    current: Option<Demuxed>,
    fmp4: Option<(super::fmp4::Fmp4Reader, super::fmp4::Fmp4Limits)>,
    pending: VecDeque<AccessUnit>,
}

impl std::fmt::Debug for HlsSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HlsSource")
            .field("files_left", &self.files.len())
            .finish_non_exhaustive()
    }
}

impl HlsSource {
    /// Read the segments `entries` of a playlist in folder `dir`.
    pub fn new(dir: &Path, entries: &[HlsEntry]) -> Self {
        Self {
            files: entries.iter().map(|e| dir.join(&e.uri)).collect(),
            current: None,
            fmp4: None,
            pending: VecDeque::new(),
        }
    }

    /// Read the segments of a [`MediaPlaylist`] in folder `dir`: fMP4 after its init segment
    /// when it has one (read now, within `limits`), else MPEG-TS.
    pub fn with_map(
        dir: &Path,
        playlist: &MediaPlaylist,
        limits: &super::fmp4::Fmp4Limits,
    ) -> Result<Self, VideoError> {
        let mut s = Self::new(dir, &playlist.entries);
        if let Some(m) = &playlist.map {
            let path = dir.join(m);
            let init = read_bounded(&path, limits.max_init_bytes, "fMP4 init segment (bytes)")?;
            let r = super::fmp4::Fmp4Reader::parse(&init, limits)
                .map_err(|e| VideoError::Video(format!("{}: {e}", path.display())))?;
            s.fmp4 = Some((r, limits.clone()));
        }
        Ok(s)
    }
}

impl HlsSource {
    /// The codec of the segments: the init segment's (fMP4), H.264 (MPEG-TS).
    pub fn codec(&self) -> super::Codec {
        self.fmp4
            .as_ref()
            .map_or(super::Codec::H264, |(r, _)| r.codec().codec())
    }
}

/// A whole file of at most `limit` bytes (checked before reading).
fn read_bounded(path: &Path, limit: u64, what: &'static str) -> Result<Vec<u8>, VideoError> {
    let io = |e: std::io::Error| VideoError::Video(format!("{}: {e}", path.display()));
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > limit {
        return Err(VideoError::TooLarge {
            what,
            value: len,
            limit,
        });
    }
    std::fs::read(path).map_err(io)
}

impl AccessUnitSource for HlsSource {
    fn next_access_unit(&mut self) -> Result<Option<AccessUnit>, VideoError> {
        if let Some((r, limits)) = &self.fmp4 {
            loop {
                if let Some(au) = self.pending.pop_front() {
                    return Ok(Some(au));
                }
                let Some(p) = self.files.pop_front() else {
                    return Ok(None);
                };
                let seg = read_bounded(&p, limits.max_fragment_bytes, "fMP4 segment (bytes)")?;
                let mut aus = Vec::new();
                let mut at = 0;
                while at < seg.len() {
                    let info = r.read_fragment(&seg[at..], &mut aus).map_err(|e| {
                        VideoError::Video(format!("{} at byte {at}: {e}", p.display()))
                    })?;
                    at += info.bytes.max(1);
                }
                self.pending.extend(aus);
            }
        }
        loop {
            if let Some(d) = &mut self.current {
                if let Some(au) = d.next_access_unit()? {
                    return Ok(Some(au));
                }
                self.current = None;
            }
            match self.files.pop_front() {
                Some(p) => self.current = Some(Demuxed::open(&p)?),
                None => return Ok(None),
            }
        }
    }
}

/// Find the frame header in a sidecar JSON (see the module docs), validated.
pub fn find_frame_header(bytes: &[u8], max_bytes: usize) -> Result<FrameHeader, VideoError> {
    if bytes.len() > max_bytes {
        return Err(VideoError::TooLarge {
            what: "sidecar JSON (bytes)",
            value: bytes.len() as u64,
            limit: max_bytes as u64,
        });
    }
    let v: serde_json::Value = serde_json::from_slice(bytes)
        .map_err(|e| VideoError::ForeignParams(format!("sidecar is not JSON: {e}")))?;
    fn is_params(v: &serde_json::Value) -> bool {
        v.get("format").and_then(|f| f.as_str()) == Some(FORMAT_NAME)
    }
    fn search(v: &serde_json::Value, depth: usize) -> Option<serde_json::Value> {
        if is_params(v) {
            let mut h = serde_json::Map::new();
            h.insert("params".into(), v.clone());
            return Some(serde_json::Value::Object(h));
        }
        let obj = v.as_object()?;
        // A member holding the parameters (`params`, the init message's `encoding` …), with
        // the calibration beside it.
        if let Some(p) = obj.values().find(|m| is_params(m)) {
            let mut h = serde_json::Map::new();
            h.insert("params".into(), p.clone());
            if let Some(c) = obj.get("calibration").filter(|c| c.is_object()) {
                h.insert("calibration".into(), c.clone());
            }
            return Some(serde_json::Value::Object(h));
        }
        if depth == 0 {
            return None;
        }
        obj.values().find_map(|c| search(c, depth - 1))
    }
    let found = search(&v, 4).ok_or(VideoError::MissingParams {
        container: "sidecar JSON",
        where_: "an object with codec parameters (format \"fringecast-frame\") as a member, and optionally \"calibration\" beside it",
    })?;
    FrameHeader::from_json(&serde_json::to_vec(&found).unwrap_or_default(), max_bytes)
        .map_err(VideoError::from)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_of_a_known_pat() {
        // The PAT FFmpeg writes for program 1 / PMT 0x1000 (tsid 1).
        let pat = section(0x00, 1, &[0, 1, 0xf0, 0x00]);
        assert_eq!(crc32_mpeg(&pat), 0x2ab1_04b2);
    }

    #[test]
    fn packets_are_aligned_and_segments_start_with_key_frames() {
        let mut s = TsSegmenter::new(30.0);
        let au = |i: i64, key: bool, n: usize| AccessUnit {
            data: vec![0x42; n],
            pts: 3000 * i,
            dts: 3000 * i,
            key,
        };
        assert!(s.push(&au(0, false, 10)).is_err());
        assert!(s.push(&au(0, true, 1000)).expect("ok").is_none());
        for (i, n) in [(1, 170), (2, 171), (3, 183), (4, 184), (5, 1)] {
            assert!(s.push(&au(i, false, n)).expect("ok").is_none());
        }
        let seg = s.push(&au(6, true, 5)).expect("ok").expect("a segment");
        assert_eq!(seg.data.len() % TS, 0);
        assert_eq!(seg.frames, 6);
        assert_eq!(seg.duration_ticks, 18000);
        assert!(seg.data.chunks(TS).all(|p| p[0] == 0x47));
        let last = s.finish().expect("a segment");
        assert_eq!(
            (last.sequence, last.frames, last.duration_ticks),
            (1, 1, 3000)
        );
    }

    #[test]
    fn playlist_round_trip_and_refusals() {
        let mut p = HlsPlaylist::new(2, 1.0);
        assert!(p.push(0, "seg_000000.ts", 1.0).is_none());
        assert!(p.push(1, "seg_000001.ts", 1.0).is_none());
        assert_eq!(p.push(2, "seg_000002.ts", 0.5).map(|e| e.sequence), Some(0));
        let text = p.render();
        assert!(text.contains("#EXT-X-MEDIA-SEQUENCE:1"));
        let e = parse_playlist(&text, 10).expect("valid");
        assert_eq!(e.len(), 2);
        assert_eq!((e[1].sequence, e[1].duration), (2, 0.5));
        for bad in [
            "not a playlist",
            "#EXTM3U\n#EXTINF:1,\n../x.ts\n",
            "#EXTM3U\n#EXTINF:1,\nhttp://h/x.ts\n",
            "#EXTM3U\n#EXT-X-STREAM-INF:BANDWIDTH=1\nx.m3u8\n",
            "#EXTM3U\n",
        ] {
            assert!(parse_playlist(bad, 10).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_media_sequence_at_the_top_of_its_range_is_refused_not_a_panic() {
        let last = format!(
            "#EXTM3U\n#EXT-X-MEDIA-SEQUENCE:{}\n#EXTINF:1,\na.ts\n",
            u64::MAX
        );
        assert_eq!(
            parse_playlist(&last, 10).expect("valid")[0].sequence,
            u64::MAX
        );
        let e = parse_playlist(&format!("{last}#EXTINF:1,\nb.ts\n"), 10)
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"b.ts\"") && e.contains("largest"), "{e}");
    }
}
