//! Fragmented MP4 (CMAF): an in-memory muxer ([`Fmp4Muxer`]), a bounded reader
//! ([`Fmp4Reader`], [`Fmp4File`]), crash-safe recordings ([`Fmp4Recorder`]) and their
//! recovery ([`recover`]). The layout is specified in `docs/fmp4.md`.
//!
//! ```text
//! AccessUnit (Annex-B) ──Fmp4Muxer──► init segment (ftyp moov)      once
//!                                     └► Fragment (moof mdat) …     one per GOP, or per part
//! Fmp4Recorder: init + fragments appended to one file, synced per SyncRule
//! init + fragments ──Fmp4Reader──► AccessUnit (Annex-B, parameter sets on key frames)
//! ```
//!
//! * One video track (ID 1), timescale 90 kHz ([`CLOCK_HZ`]), sample entry `avc1`+`avcC`
//!   (H.264) or `hvc1`+`hvcC` (HEVC) with the parameter sets out of band: the muxer drops
//!   access-unit delimiters and parameter sets from the samples (in-band parameter sets must
//!   equal the configured ones), the reader puts them back before every key frame.
//!   AV1: sample entry `av01`+`av1C` (AV1-ISOBMFF), the sequence header OBU in `configOBUs`;
//!   samples are temporal units without their temporal delimiter, sync samples (key frames)
//!   keep their sequence header (it must be the track's); the reader puts the temporal
//!   delimiter back.
//! * Decode times in the file are `dts + shift`, `shift` = `pts − dts` of the first access
//!   unit (the B-frame delay; 0 without B-frames), with signed composition offsets (`trun`
//!   version 1), so presentation times are the access units' `pts` exactly and the first
//!   sample has composition offset 0. The reader returns `dts` on the file's decode timeline.
//! * The [`RecordingHeader`] is the `fringecast` key of a `moov/meta` box (handler `mdta`,
//!   `keys` + `ilst`), as FFmpeg writes metadata with `use_metadata_tags`: `ffprobe
//!   -show_format` shows it and [`Mp4Reader`](super::Mp4Reader) reads it.

use std::collections::VecDeque;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::Path;

use super::mp4::{AccessUnitSource, RecordingHeader, MP4_TAG};
use super::nal::{self, AvcConfig};
use super::obu;
use super::{AccessUnit, H264Encoder, CLOCK_HZ};
use crate::error::VideoError;
use fringecast_codec::params::Limits;

/// The video track's ID.
pub const TRACK_ID: u32 = 1;

/// `trun` sample flags of a sync sample (depends on no other sample).
pub const SYNC_FLAGS: u32 = 0x0200_0000;
/// `trun` sample flags of a non-sync sample (depends on others, `sample_is_non_sync`).
pub const NON_SYNC_FLAGS: u32 = 0x0101_0000;

/// Added to the flags of a leading picture that may depend on the GOP before its key frame
/// (`sample_is_leading` 1: not decodable when decoding starts at that key frame).
pub const LEADING_FLAGS: u32 = 0x0400_0000;

/// HEVC NAL unit types used here.
pub const HEVC_VPS: u8 = 32;
pub const HEVC_SPS: u8 = 33;
pub const HEVC_PPS: u8 = 34;
pub const HEVC_AUD: u8 = 35;

/// The type of an HEVC NAL unit (bits 1–6 of its first byte).
pub fn hevc_nal_type(nal: &[u8]) -> u8 {
    nal.first().map_or(0, |b| (b >> 1) & 0x3f)
}

fn err(m: impl Into<String>) -> VideoError {
    VideoError::Video(m.into())
}

// ───────────────────────────── track configuration ─────────────────────────────

/// The video codec of a track.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VideoCodec {
    /// H.264 / AVC: sample entry `avc1` with `avcC`.
    H264,
    /// H.265 / HEVC: sample entry `hvc1` with `hvcC`.
    Hevc,
    /// AV1: sample entry `av01` with `av1C` (AV1-ISOBMFF); samples are temporal units
    /// without their temporal delimiter.
    Av1,
}

impl VideoCodec {
    /// The sample entry's four-character code.
    pub fn sample_entry(self) -> &'static str {
        match self {
            VideoCodec::H264 => "avc1",
            VideoCodec::Hevc => "hvc1",
            VideoCodec::Av1 => "av01",
        }
    }

    /// The stream codec (for a decoder).
    pub fn codec(self) -> crate::Codec {
        match self {
            VideoCodec::H264 => crate::Codec::H264,
            VideoCodec::Hevc => crate::Codec::Hevc,
            VideoCodec::Av1 => crate::Codec::Av1,
        }
    }
}

/// What the muxer needs to know about the one video track.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TrackConfig {
    pub codec: VideoCodec,
    /// Picture size (the sample entry's and `tkhd`'s width and height).
    pub width: u32,
    pub height: u32,
    /// Nominal frame duration in [`CLOCK_HZ`] ticks: the duration of the last sample of a
    /// fragment cut before the next access unit is known ([`Fmp4Muxer::cut_part`],
    /// [`Fmp4Muxer::finish`]).
    pub frame_ticks: i64,
    /// The parameter sets, Annex-B: SPS and PPS (H.264) or VPS, SPS and PPS (HEVC); for AV1
    /// the sequence header OBU (low-overhead format).
    pub parameter_sets: Vec<u8>,
}

impl TrackConfig {
    /// The track of an [`H264Encoder`]'s stream.
    pub fn h264(encoder: &H264Encoder) -> Self {
        let c = encoder.config();
        Self {
            codec: VideoCodec::H264,
            width: c.width as u32,
            height: c.height as u32,
            frame_ticks: c.frame_ticks(),
            parameter_sets: encoder.extradata().to_vec(),
        }
    }

    /// The track of any encoder's stream: [`h264`](Self::h264), [`hevc`](Self::hevc) or
    /// [`av1`](Self::av1).
    pub fn of_encoder(encoder: &H264Encoder) -> Result<Self, VideoError> {
        let c = encoder.config();
        match c.codec {
            crate::Codec::H264 => Ok(Self::h264(encoder)),
            crate::Codec::Hevc => Self::hevc(encoder.extradata(), c.fps),
            crate::Codec::Av1 => Self::av1(encoder.extradata(), c.fps),
        }
    }

    /// An AV1 track from its sequence header OBU (the encoder's, which every key frame's
    /// temporal unit carries too); the picture size is the sequence's maximum frame size.
    pub fn av1(sequence_header: &[u8], fps: f64) -> Result<Self, VideoError> {
        let obus = obu::split(sequence_header)?;
        let sh = obus
            .iter()
            .find(|o| o.kind == obu::OBU_SEQUENCE_HEADER)
            .ok_or_else(|| err("AV1 track: no sequence header OBU (type 1)"))?;
        let info = obu::SequenceInfo::parse(sh.payload)?;
        Ok(Self {
            codec: VideoCodec::Av1,
            width: info.max_width,
            height: info.max_height,
            frame_ticks: frame_ticks(fps)?,
            parameter_sets: sh.bytes.to_vec(),
        })
    }

    /// An HEVC track from its parameter sets (Annex-B VPS, SPS, PPS); the picture size is
    /// read from the SPS (conformance window applied).
    pub fn hevc(parameter_sets: &[u8], fps: f64) -> Result<Self, VideoError> {
        let sps = nal::split_annexb(parameter_sets)
            .into_iter()
            .find(|n| hevc_nal_type(n) == HEVC_SPS)
            .ok_or_else(|| err("HEVC parameter sets: no SPS (NAL type 33)"))?;
        let info = HevcSps::parse(sps)?;
        Ok(Self {
            codec: VideoCodec::Hevc,
            width: info.width,
            height: info.height,
            frame_ticks: frame_ticks(fps)?,
            parameter_sets: parameter_sets.to_vec(),
        })
    }

    /// The RFC 6381 codec string for HLS `CODECS` (e.g. `avc1.64001f`, `hvc1.1.6.L93.B0`,
    /// `av01.0.04M.08`).
    pub fn codec_string(&self) -> Result<String, VideoError> {
        let sets = || ParamSets::split(self.codec, &self.parameter_sets);
        let first = |s: &ParamSets| s.sps.first().cloned().unwrap_or_default();
        match self.codec {
            VideoCodec::Av1 => obu::codec_string(&self.parameter_sets),
            VideoCodec::H264 => {
                let sps = first(&sets()?);
                let s = sps
                    .get(1..4)
                    .ok_or_else(|| err("H.264 SPS shorter than 4 bytes"))?;
                Ok(format!("avc1.{:02x}{:02x}{:02x}", s[0], s[1], s[2]))
            }
            VideoCodec::Hevc => {
                let p = HevcSps::parse(&first(&sets()?))?;
                let space = ["", "A", "B", "C"][p.profile_space as usize & 3];
                // The compatibility flags in reverse bit order, hex, no leading zeros.
                let compat = p.compat_flags.reverse_bits();
                let mut s = format!(
                    "hvc1.{space}{}.{:X}.{}{}",
                    p.profile_idc,
                    compat,
                    if p.tier { 'H' } else { 'L' },
                    p.level_idc
                );
                let mut c = p.constraint.to_be_bytes()[2..].to_vec();
                while c.last() == Some(&0) {
                    c.pop();
                }
                for b in c {
                    s.push_str(&format!(".{b:X}"));
                }
                Ok(s)
            }
        }
    }
}

/// A nominal frame duration in [`CLOCK_HZ`] ticks.
fn frame_ticks(fps: f64) -> Result<i64, VideoError> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(VideoError::Parameter {
            what: "fps",
            value: fps,
            expected: "a positive frame rate",
        });
    }
    Ok(((CLOCK_HZ as f64 / fps).round() as i64).max(1))
}

/// The parameter sets of a track, by kind (NAL payloads without start codes).
#[derive(Clone, Debug, Default)]
struct ParamSets {
    vps: Vec<Vec<u8>>,
    sps: Vec<Vec<u8>>,
    pps: Vec<Vec<u8>>,
}

impl ParamSets {
    fn split(codec: VideoCodec, annexb: &[u8]) -> Result<Self, VideoError> {
        let mut p = ParamSets::default();
        for n in nal::split_annexb(annexb) {
            match (codec, n) {
                (VideoCodec::H264, n) if nal::nal_type(n) == nal::NAL_SPS => p.sps.push(n.to_vec()),
                (VideoCodec::H264, n) if nal::nal_type(n) == nal::NAL_PPS => p.pps.push(n.to_vec()),
                (VideoCodec::Hevc, n) if hevc_nal_type(n) == HEVC_VPS => p.vps.push(n.to_vec()),
                (VideoCodec::Hevc, n) if hevc_nal_type(n) == HEVC_SPS => p.sps.push(n.to_vec()),
                (VideoCodec::Hevc, n) if hevc_nal_type(n) == HEVC_PPS => p.pps.push(n.to_vec()),
                _ => {}
            }
        }
        let need_vps = codec == VideoCodec::Hevc;
        if p.sps.is_empty() || p.pps.is_empty() || (need_vps && p.vps.is_empty()) {
            return Err(err(format!(
                "{} parameter sets: expected {} (Annex-B), found {} VPS, {} SPS, {} PPS",
                codec.sample_entry(),
                if need_vps {
                    "a VPS, an SPS and a PPS"
                } else {
                    "an SPS and a PPS"
                },
                p.vps.len(),
                p.sps.len(),
                p.pps.len()
            )));
        }
        if p.vps.len() + p.sps.len() + p.pps.len() > 64
            || p.sps
                .iter()
                .chain(&p.pps)
                .chain(&p.vps)
                .any(|n| n.len() > 0xffff)
        {
            return Err(err(
                "parameter sets: more than 64 or one longer than 65535 bytes",
            ));
        }
        Ok(p)
    }

    fn contains(&self, n: &[u8]) -> bool {
        self.vps
            .iter()
            .chain(&self.sps)
            .chain(&self.pps)
            .any(|p| p == n)
    }
}

/// Whether an H.264 SEI NAL unit holds a recovery point message (payload type 6): x264
/// marks the non-IDR I pictures it flags as key frames (with B-frames) this way.
fn has_recovery_point(sei: &[u8]) -> bool {
    let b = Bits::new(sei.get(1..).unwrap_or(&[])).data;
    let mut at = 0;
    while at < b.len() && b[at] != 0x80 {
        let mut read = || {
            let mut v = 0usize;
            while let Some(&x) = b.get(at) {
                at += 1;
                v += x as usize;
                if x != 0xff {
                    return Some(v);
                }
            }
            None
        };
        let (Some(kind), Some(size)) = (read(), read()) else {
            return false;
        };
        if kind == 6 {
            return true;
        }
        at = at.saturating_add(size);
    }
    false
}

// ───────────────────────────── bit reading (SPS) ─────────────────────────────

/// An RBSP bit reader (emulation-prevention bytes removed).
struct Bits {
    data: Vec<u8>,
    pos: usize,
}

impl Bits {
    fn new(nal_payload: &[u8]) -> Self {
        let mut data = Vec::with_capacity(nal_payload.len());
        let mut zeros = 0;
        for &b in nal_payload {
            if zeros >= 2 && b == 3 {
                zeros = 0;
                continue;
            }
            zeros = if b == 0 { zeros + 1 } else { 0 };
            data.push(b);
        }
        Self { data, pos: 0 }
    }

    fn u(&mut self, n: u32) -> Result<u64, VideoError> {
        let mut v = 0u64;
        for _ in 0..n {
            let byte = *self
                .data
                .get(self.pos / 8)
                .ok_or_else(|| err("parameter set ends early (truncated SPS)"))?;
            v = (v << 1) | ((byte >> (7 - self.pos % 8)) & 1) as u64;
            self.pos += 1;
        }
        Ok(v)
    }

    fn flag(&mut self) -> Result<bool, VideoError> {
        Ok(self.u(1)? == 1)
    }

    fn ue(&mut self) -> Result<u32, VideoError> {
        let mut zeros = 0;
        while !self.flag()? {
            zeros += 1;
            if zeros > 31 {
                return Err(err("malformed SPS: an Exp-Golomb code longer than 32 bits"));
            }
        }
        Ok(((1u64 << zeros) - 1 + self.u(zeros)?) as u32)
    }
}

/// What `avcC` needs from an H.264 SPS.
struct AvcSps {
    profile: u8,
    compat: u8,
    level: u8,
    chroma_format: u32,
    bit_depth_luma_minus8: u32,
    bit_depth_chroma_minus8: u32,
}

impl AvcSps {
    fn parse(sps: &[u8]) -> Result<Self, VideoError> {
        if sps.len() < 4 {
            return Err(err("H.264 SPS shorter than 4 bytes"));
        }
        let (profile, compat, level) = (sps[1], sps[2], sps[3]);
        let mut b = Bits::new(&sps[4..]);
        b.ue()?; // seq_parameter_set_id
        let (mut chroma_format, mut dl, mut dc) = (1, 0, 0);
        if matches!(
            profile,
            100 | 110 | 122 | 244 | 44 | 83 | 86 | 118 | 128 | 138 | 139 | 134 | 135
        ) {
            chroma_format = b.ue()?;
            if chroma_format == 3 {
                b.flag()?;
            }
            dl = b.ue()?;
            dc = b.ue()?;
            if chroma_format > 3 || dl > 6 || dc > 6 {
                return Err(err(
                    "malformed H.264 SPS: chroma format or bit depth out of range",
                ));
            }
        }
        Ok(Self {
            profile,
            compat,
            level,
            chroma_format,
            bit_depth_luma_minus8: dl,
            bit_depth_chroma_minus8: dc,
        })
    }
}

/// What `hvcC` (and the sample entry) needs from an HEVC SPS.
#[derive(Debug)]
struct HevcSps {
    max_sub_layers_minus1: u8,
    temporal_id_nesting: bool,
    profile_space: u8,
    tier: bool,
    profile_idc: u8,
    compat_flags: u32,
    /// 48 bits.
    constraint: u64,
    level_idc: u8,
    chroma_format: u32,
    bit_depth_luma_minus8: u32,
    bit_depth_chroma_minus8: u32,
    width: u32,
    height: u32,
}

impl HevcSps {
    fn parse(sps: &[u8]) -> Result<Self, VideoError> {
        if sps.len() < 3 || hevc_nal_type(sps) != HEVC_SPS {
            return Err(err("not an HEVC SPS (NAL type 33)"));
        }
        let mut b = Bits::new(&sps[2..]);
        b.u(4)?; // sps_video_parameter_set_id
        let max_sub_layers_minus1 = b.u(3)? as u8;
        let temporal_id_nesting = b.flag()?;
        let profile_space = b.u(2)? as u8;
        let tier = b.flag()?;
        let profile_idc = b.u(5)? as u8;
        let compat_flags = b.u(32)? as u32;
        let constraint = b.u(48)?;
        let level_idc = b.u(8)? as u8;
        let mut sub = Vec::new();
        for _ in 0..max_sub_layers_minus1 {
            sub.push((b.flag()?, b.flag()?));
        }
        if max_sub_layers_minus1 > 0 {
            for _ in max_sub_layers_minus1..8 {
                b.u(2)?;
            }
        }
        for (profile_present, level_present) in sub {
            if profile_present {
                b.u(44)?;
                b.u(44)?;
            }
            if level_present {
                b.u(8)?;
            }
        }
        b.ue()?; // sps_seq_parameter_set_id
        let chroma_format = b.ue()?;
        if chroma_format > 3 {
            return Err(err("malformed HEVC SPS: chroma_format_idc > 3"));
        }
        if chroma_format == 3 {
            b.flag()?;
        }
        let w = b.ue()?;
        let h = b.ue()?;
        let (mut l, mut r, mut t, mut bo) = (0, 0, 0, 0);
        if b.flag()? {
            l = b.ue()?;
            r = b.ue()?;
            t = b.ue()?;
            bo = b.ue()?;
        }
        let bit_depth_luma_minus8 = b.ue()?;
        let bit_depth_chroma_minus8 = b.ue()?;
        let sub_w = if matches!(chroma_format, 1 | 2) { 2 } else { 1 };
        let sub_h = if chroma_format == 1 { 2 } else { 1 };
        let crop_w = (l as u64 + r as u64) * sub_w;
        let crop_h = (t as u64 + bo as u64) * sub_h;
        if w == 0 || h == 0 || w > 65535 || h > 65535 || crop_w >= w as u64 || crop_h >= h as u64 {
            return Err(err(format!(
                "malformed HEVC SPS: picture {w}×{h} with cropping {crop_w}×{crop_h}"
            )));
        }
        if bit_depth_luma_minus8 > 8 || bit_depth_chroma_minus8 > 8 {
            return Err(err("malformed HEVC SPS: bit depth above 16"));
        }
        Ok(Self {
            max_sub_layers_minus1,
            temporal_id_nesting,
            profile_space,
            tier,
            profile_idc,
            compat_flags,
            constraint,
            level_idc,
            chroma_format,
            bit_depth_luma_minus8,
            bit_depth_chroma_minus8,
            width: (w as u64 - crop_w) as u32,
            height: (h as u64 - crop_h) as u32,
        })
    }
}

// ───────────────────────────── box writing ─────────────────────────────

fn bx(out: &mut Vec<u8>, kind: &[u8; 4], body: impl FnOnce(&mut Vec<u8>)) {
    let start = out.len();
    out.extend_from_slice(&[0; 4]);
    out.extend_from_slice(kind);
    body(out);
    let size = (out.len() - start) as u32;
    out[start..start + 4].copy_from_slice(&size.to_be_bytes());
}

fn full(
    out: &mut Vec<u8>,
    kind: &[u8; 4],
    version: u8,
    flags: u32,
    body: impl FnOnce(&mut Vec<u8>),
) {
    bx(out, kind, |o| {
        o.extend_from_slice(&((version as u32) << 24 | (flags & 0xff_ffff)).to_be_bytes());
        body(o);
    })
}

fn u16b(o: &mut Vec<u8>, v: u16) {
    o.extend_from_slice(&v.to_be_bytes());
}
fn u32b(o: &mut Vec<u8>, v: u32) {
    o.extend_from_slice(&v.to_be_bytes());
}

const MATRIX: [u32; 9] = [0x0001_0000, 0, 0, 0, 0x0001_0000, 0, 0, 0, 0x4000_0000];

fn avcc(sets: &ParamSets) -> Result<Vec<u8>, VideoError> {
    let s = AvcSps::parse(&sets.sps[0])?;
    let mut o = vec![
        1,
        s.profile,
        s.compat,
        s.level,
        0xff,
        0xe0 | sets.sps.len() as u8,
    ];
    for n in &sets.sps {
        u16b(&mut o, n.len() as u16);
        o.extend_from_slice(n);
    }
    o.push(sets.pps.len() as u8);
    for n in &sets.pps {
        u16b(&mut o, n.len() as u16);
        o.extend_from_slice(n);
    }
    if !matches!(s.profile, 66 | 77 | 88) {
        o.push(0xfc | s.chroma_format as u8);
        o.push(0xf8 | s.bit_depth_luma_minus8 as u8);
        o.push(0xf8 | s.bit_depth_chroma_minus8 as u8);
        o.push(0); // numOfSequenceParameterSetExt
    }
    Ok(o)
}

fn hvcc(sets: &ParamSets) -> Result<Vec<u8>, VideoError> {
    let s = HevcSps::parse(&sets.sps[0])?;
    let mut o = vec![
        1,
        (s.profile_space << 6) | ((s.tier as u8) << 5) | (s.profile_idc & 0x1f),
    ];
    u32b(&mut o, s.compat_flags);
    o.extend_from_slice(&s.constraint.to_be_bytes()[2..]);
    o.push(s.level_idc);
    u16b(&mut o, 0xf000); // min_spatial_segmentation_idc 0
    o.push(0xfc); // parallelismType 0 (unknown)
    o.push(0xfc | s.chroma_format as u8);
    o.push(0xf8 | s.bit_depth_luma_minus8 as u8);
    o.push(0xf8 | s.bit_depth_chroma_minus8 as u8);
    u16b(&mut o, 0); // avgFrameRate unknown
                     // constantFrameRate 0, numTemporalLayers, temporalIdNested, lengthSizeMinusOne 3.
    o.push(((s.max_sub_layers_minus1 + 1) << 3) | ((s.temporal_id_nesting as u8) << 2) | 3);
    o.push(3); // numOfArrays
    for (kind, list) in [
        (HEVC_VPS, &sets.vps),
        (HEVC_SPS, &sets.sps),
        (HEVC_PPS, &sets.pps),
    ] {
        o.push(0x80 | kind); // array_completeness 1: every parameter set is here (hvc1)
        u16b(&mut o, list.len() as u16);
        for n in list {
            u16b(&mut o, n.len() as u16);
            o.extend_from_slice(n);
        }
    }
    Ok(o)
}

fn visual_sample_entry(o: &mut Vec<u8>, t: &TrackConfig, config: &[u8]) {
    let (kind, ckind): (&[u8; 4], &[u8; 4]) = match t.codec {
        VideoCodec::H264 => (b"avc1", b"avcC"),
        VideoCodec::Hevc => (b"hvc1", b"hvcC"),
        VideoCodec::Av1 => (b"av01", b"av1C"),
    };
    bx(o, kind, |o| {
        o.extend_from_slice(&[0; 6]);
        u16b(o, 1); // data_reference_index
        o.extend_from_slice(&[0; 16]); // pre_defined, reserved
        u16b(o, t.width as u16);
        u16b(o, t.height as u16);
        u32b(o, 0x0048_0000);
        u32b(o, 0x0048_0000);
        u32b(o, 0);
        u16b(o, 1); // frame_count
        let mut name = [0u8; 32];
        let text = b"fringecast";
        name[0] = text.len() as u8;
        name[1..1 + text.len()].copy_from_slice(text);
        o.extend_from_slice(&name);
        u16b(o, 0x0018);
        u16b(o, 0xffff);
        bx(o, ckind, |o| o.extend_from_slice(config));
        bx(o, b"pasp", |o| {
            u32b(o, 1);
            u32b(o, 1);
        });
    });
}

fn meta_box(o: &mut Vec<u8>, key: &str, value: &str) {
    full(o, b"meta", 0, 0, |o| {
        full(o, b"hdlr", 0, 0, |o| {
            u32b(o, 0);
            o.extend_from_slice(b"mdta");
            o.extend_from_slice(&[0; 12]);
            o.push(0);
        });
        full(o, b"keys", 0, 0, |o| {
            u32b(o, 1);
            u32b(o, 8 + key.len() as u32);
            o.extend_from_slice(b"mdta");
            o.extend_from_slice(key.as_bytes());
        });
        bx(o, b"ilst", |o| {
            bx(o, &1u32.to_be_bytes(), |o| {
                bx(o, b"data", |o| {
                    u32b(o, 1); // well-known type 1: UTF-8
                    u32b(o, 0); // locale
                    o.extend_from_slice(value.as_bytes());
                })
            })
        });
    });
}

// ───────────────────────────── muxer ─────────────────────────────

/// How the muxer cuts fragments besides at every key frame.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MuxOptions {
    /// Also cut a fragment as soon as the pending samples span this many ticks (LL-HLS
    /// parts, e.g. 18 000 = 200 ms; or a recording's crash granularity). `None`: one fragment
    /// per GOP.
    pub part_ticks: Option<i64>,
    /// Start every fragment with an `styp` box (brands `msdh`, `msix`, `cmfs`), as for
    /// separate HLS/DASH segment files.
    pub styp: bool,
    /// Parts never span more than [`part_ticks`](Self::part_ticks) (LL-HLS `PART-TARGET`), and
    /// close when the next unit does not fit (or is a key frame) rather than as soon as they
    /// are full: a part comes out one frame later, but the last part of a GOP comes out with
    /// the key frame that ends it. When a gap in the decoding times (dropped frames) would
    /// stretch the part being built past the target, that part ends with a nominal last frame
    /// and the timeline has a hole. Without it the gap lengthens the last sample (a continuous
    /// timeline, as recordings want).
    pub bounded_parts: bool,
}

/// One media fragment: `[styp] moof mdat`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Fragment {
    /// The bytes, ready to append to the init segment (or to serve as an HLS part/segment).
    pub bytes: Vec<u8>,
    /// `mfhd` sequence number: 1, 2, 3 … in the order the muxer cut them.
    pub sequence: u32,
    /// Earliest presentation time in it ([`CLOCK_HZ`] ticks, the access units' `pts`).
    pub first_pts: i64,
    /// Decoding time of its first sample (the access unit's `dts`).
    pub first_dts: i64,
    /// Sum of its sample durations (ticks).
    pub duration: i64,
    /// It starts with a key frame (independent: decodable on its own after the init segment).
    pub key: bool,
    /// Samples (access units) in it.
    pub frames: usize,
}

impl Fragment {
    /// Duration in seconds.
    pub fn duration_seconds(&self) -> f64 {
        self.duration as f64 / CLOCK_HZ as f64
    }
}

#[derive(Debug)]
struct Pending {
    data: Vec<u8>,
    pts: i64,
    dts: i64,
    key: bool,
    /// A leading picture that may depend on the previous GOP (see [`LEADING_FLAGS`]).
    leading: bool,
}

/// Cuts access units into CMAF fragments, in memory (see the module docs).
///
/// Push access units in decoding order; a key frame closes the fragment being built (one
/// fragment per GOP), [`MuxOptions::part_ticks`] or [`cut_part`](Self::cut_part) cut parts
/// inside a GOP. Take finished fragments with [`fragment`](Self::fragment).
#[derive(Debug)]
pub struct Fmp4Muxer {
    track: TrackConfig,
    opts: MuxOptions,
    sets: ParamSets,
    config_record: Vec<u8>,
    pending: Vec<Pending>,
    ready: VecDeque<Fragment>,
    next_sequence: u32,
    shift: Option<i64>,
    last_dts: Option<i64>,
    /// pts of the current GOP's key frame, and whether it is an IDR picture.
    gop_start: Option<(i64, bool)>,
    /// AV1: the sequence has `reduced_still_picture_header`.
    av1_still: bool,
}

/// One access unit as a sample, and what it holds.
struct Scan {
    data: Vec<u8>,
    /// Slices (H.264/HEVC) or frame (header) OBUs (AV1).
    pictures: usize,
    /// It starts a GOP: an IDR picture or recovery point (H.264), an IRAP picture (HEVC), a
    /// key frame (AV1).
    irap: bool,
    idr: bool,
    /// HEVC RASL pictures (leading, may depend on the previous GOP).
    rasl: bool,
}

impl Fmp4Muxer {
    /// A muxer for `track`, one fragment per GOP. Errors: parameter sets missing or
    /// malformed, a picture size outside 1–65535.
    pub fn new(track: TrackConfig) -> Result<Self, VideoError> {
        Self::with_options(track, MuxOptions::default())
    }

    /// A muxer with [`MuxOptions`].
    pub fn with_options(track: TrackConfig, opts: MuxOptions) -> Result<Self, VideoError> {
        if track.width == 0 || track.height == 0 || track.width > 65535 || track.height > 65535 {
            return Err(VideoError::Mismatch {
                what: "fMP4 picture size",
                expected: "1 to 65535 pixels a side".into(),
                actual: format!("{}×{}", track.width, track.height),
            });
        }
        if track.frame_ticks <= 0 || opts.part_ticks.is_some_and(|t| t <= 0) {
            return Err(err("fMP4: frame and part durations must be positive"));
        }
        let (sets, config_record, av1_still) = match track.codec {
            VideoCodec::H264 => {
                let sets = ParamSets::split(track.codec, &track.parameter_sets)?;
                let c = avcc(&sets)?;
                (sets, c, false)
            }
            VideoCodec::Hevc => {
                let sets = ParamSets::split(track.codec, &track.parameter_sets)?;
                let c = hvcc(&sets)?;
                (sets, c, false)
            }
            VideoCodec::Av1 => {
                let c = obu::av1c(&track.parameter_sets)?;
                let (info, seq) = obu::parse_av1c(&c)?;
                if seq != track.parameter_sets {
                    return Err(err(
                        "AV1 track: the parameter sets must be one sequence header OBU alone",
                    ));
                }
                (ParamSets::default(), c, info.reduced_still_picture_header)
            }
        };
        Ok(Self {
            track,
            opts,
            sets,
            config_record,
            pending: Vec::new(),
            ready: VecDeque::new(),
            next_sequence: 1,
            shift: None,
            last_dts: None,
            gop_start: None,
            av1_still,
        })
    }

    /// The track.
    pub fn track(&self) -> &TrackConfig {
        &self.track
    }

    /// The init segment: `ftyp` + `moov` (with the header, when given, in `moov/meta`).
    pub fn init_segment(&self, header: Option<&RecordingHeader>) -> Vec<u8> {
        let t = &self.track;
        let mut o = Vec::with_capacity(1024);
        bx(&mut o, b"ftyp", |o| {
            o.extend_from_slice(b"iso6");
            u32b(o, 0);
            for b in [b"iso6", b"cmfc", b"iso5", b"mp41"] {
                o.extend_from_slice(b);
            }
            if t.codec == VideoCodec::Av1 {
                o.extend_from_slice(b"av01");
            }
        });
        bx(&mut o, b"moov", |o| {
            full(o, b"mvhd", 0, 0, |o| {
                u32b(o, 0);
                u32b(o, 0);
                u32b(o, CLOCK_HZ as u32);
                u32b(o, 0); // duration: unknown (fragmented)
                u32b(o, 0x0001_0000); // rate 1.0
                u16b(o, 0x0100); // volume 1.0
                o.extend_from_slice(&[0; 10]);
                MATRIX.iter().for_each(|&m| u32b(o, m));
                o.extend_from_slice(&[0; 24]);
                u32b(o, TRACK_ID + 1);
            });
            bx(o, b"trak", |o| {
                full(o, b"tkhd", 0, 3, |o| {
                    u32b(o, 0);
                    u32b(o, 0);
                    u32b(o, TRACK_ID);
                    u32b(o, 0);
                    u32b(o, 0); // duration
                    o.extend_from_slice(&[0; 8]);
                    u16b(o, 0); // layer
                    u16b(o, 0); // alternate_group
                    u16b(o, 0); // volume
                    u16b(o, 0);
                    MATRIX.iter().for_each(|&m| u32b(o, m));
                    u32b(o, t.width << 16);
                    u32b(o, t.height << 16);
                });
                bx(o, b"mdia", |o| {
                    full(o, b"mdhd", 0, 0, |o| {
                        u32b(o, 0);
                        u32b(o, 0);
                        u32b(o, CLOCK_HZ as u32);
                        u32b(o, 0);
                        u16b(o, 0x55c4); // "und"
                        u16b(o, 0);
                    });
                    full(o, b"hdlr", 0, 0, |o| {
                        u32b(o, 0);
                        o.extend_from_slice(b"vide");
                        o.extend_from_slice(&[0; 12]);
                        o.extend_from_slice(b"fringecast video\0");
                    });
                    bx(o, b"minf", |o| {
                        full(o, b"vmhd", 0, 1, |o| o.extend_from_slice(&[0; 8]));
                        bx(o, b"dinf", |o| {
                            full(o, b"dref", 0, 0, |o| {
                                u32b(o, 1);
                                full(o, b"url ", 0, 1, |_| {});
                            })
                        });
                        bx(o, b"stbl", |o| {
                            full(o, b"stsd", 0, 0, |o| {
                                u32b(o, 1);
                                visual_sample_entry(o, t, &self.config_record);
                            });
                            full(o, b"stts", 0, 0, |o| u32b(o, 0));
                            full(o, b"stsc", 0, 0, |o| u32b(o, 0));
                            full(o, b"stsz", 0, 0, |o| {
                                u32b(o, 0);
                                u32b(o, 0);
                            });
                            full(o, b"stco", 0, 0, |o| u32b(o, 0));
                        });
                    });
                });
            });
            bx(o, b"mvex", |o| {
                full(o, b"trex", 0, 0, |o| {
                    u32b(o, TRACK_ID);
                    u32b(o, 1); // default_sample_description_index
                    u32b(o, 0);
                    u32b(o, 0);
                    u32b(o, 0);
                })
            });
            if let Some(h) = header {
                meta_box(o, MP4_TAG, &h.to_json());
            }
        });
        o
    }

    /// Add one access unit (decoding order; Annex-B as [`AccessUnit`] describes, or HEVC
    /// Annex-B for an HEVC track). A key frame first closes the fragment being built.
    /// Errors: the first access unit is not a key frame, a key frame without an IDR/IRAP
    /// picture, no picture at all, decoding times not increasing, in-band parameter sets
    /// that differ from the track's.
    pub fn push(&mut self, au: &AccessUnit) -> Result<(), VideoError> {
        if self.shift.is_none() && !au.key {
            return Err(err("fMP4: the first access unit must be a key frame"));
        }
        if let Some(last) = self.last_dts {
            if au.dts <= last {
                return Err(err(format!(
                    "fMP4: decoding times must increase: dts {} after {last}",
                    au.dts
                )));
            }
        }
        let Scan {
            data,
            pictures,
            irap,
            idr,
            rasl,
        } = match self.track.codec {
            VideoCodec::Av1 => self.scan_av1(au)?,
            _ => self.scan_nals(au)?,
        };
        if pictures == 0 {
            return Err(err(format!(
                "fMP4: access unit at dts {} holds no {}",
                au.dts,
                if self.track.codec == VideoCodec::Av1 {
                    "frame (no frame or frame header OBU)"
                } else {
                    "slice"
                }
            )));
        }
        if au.key && !irap {
            return Err(err(format!(
                "fMP4: access unit at dts {} is flagged key but holds no IDR picture or \
                 recovery point (H.264), no IRAP picture (HEVC), no key frame (AV1)",
                au.dts
            )));
        }
        let shift = *self.shift.get_or_insert((au.pts - au.dts).max(0));
        if au.dts.checked_add(shift).is_none_or(|d| d < 0) {
            return Err(err(format!("fMP4: dts {} before the stream start", au.dts)));
        }
        if let Some(first) = self.pending.first().map(|p| p.dts).filter(|_| au.key) {
            // the GOP ends at the key frame's dts, unless a gap (dropped frames) would stretch
            // a bounded part past its target: then after a nominal last frame (a hole)
            let stretched = self.opts.bounded_parts
                && self
                    .opts
                    .part_ticks
                    .is_some_and(|part| au.dts - first > part);
            let f = self.close((!stretched).then_some(au.dts))?;
            self.ready.push_back(f);
        }
        if let (Some(part), true, Some(first)) = (
            self.opts.part_ticks,
            self.opts.bounded_parts,
            self.pending.first().map(|p| p.dts),
        ) {
            if au.dts + self.track.frame_ticks - first > part {
                // this unit does not fit: the part ends before it, at its own dts when that
                // keeps it within the target, else after a nominal last frame (a hole)
                let end = (au.dts - first <= part).then_some(au.dts);
                let f = self.close(end)?;
                self.ready.push_back(f);
            }
        }
        self.last_dts = Some(au.dts);
        if au.key {
            self.gop_start = Some((au.pts, idr));
        }
        // Pictures after a non-IDR key frame in decoding order but before it in presentation
        // order (H.264 open GOP), or RASL pictures (HEVC), may reference the previous GOP.
        let leading = !au.key
            && match self.track.codec {
                VideoCodec::H264 => self.gop_start.is_some_and(|(p, idr)| !idr && au.pts < p),
                VideoCodec::Hevc => rasl,
                VideoCodec::Av1 => false,
            };
        self.pending.push(Pending {
            data,
            pts: au.pts,
            dts: au.dts,
            key: au.key,
            leading,
        });
        // (bounded parts close only when the next unit does not fit, above: so the last part of
        // a GOP closes with it when the next key frame comes, and a player told to wait for
        // "the next part" is never pointed at one past the GOP's end)
        if let (Some(part), false) = (self.opts.part_ticks, self.opts.bounded_parts) {
            let first = self.pending[0].dts;
            if au.dts + self.track.frame_ticks - first >= part {
                let f = self.close(None)?;
                self.ready.push_back(f);
            }
        }
        Ok(())
    }

    /// The sample of an H.264/HEVC access unit: length-prefixed NAL units without access-unit
    /// delimiters and parameter sets (which must be the track's).
    fn scan_nals(&self, au: &AccessUnit) -> Result<Scan, VideoError> {
        let mut data = Vec::with_capacity(au.data.len() + 16);
        let (mut pictures, mut irap, mut idr, mut rasl) = (0, false, false, false);
        for n in nal::split_annexb(&au.data) {
            match self.track.codec {
                VideoCodec::H264 => idr |= nal::nal_type(n) == nal::NAL_IDR,
                VideoCodec::Hevc | VideoCodec::Av1 => {
                    let t = hevc_nal_type(n);
                    idr |= matches!(t, 19 | 20);
                    rasl |= matches!(t, 8 | 9);
                }
            }
            let (drop, is_vcl, is_irap) = match self.track.codec {
                VideoCodec::H264 => {
                    let t = nal::nal_type(n);
                    (
                        matches!(t, nal::NAL_AUD | nal::NAL_SPS | nal::NAL_PPS),
                        matches!(t, 1..=5),
                        t == nal::NAL_IDR || (t == nal::NAL_SEI && has_recovery_point(n)),
                    )
                }
                VideoCodec::Hevc | VideoCodec::Av1 => {
                    let t = hevc_nal_type(n);
                    (
                        matches!(t, HEVC_VPS..=HEVC_AUD),
                        t < 32,
                        (16..=23).contains(&t),
                    )
                }
            };
            if drop {
                let is_param = match self.track.codec {
                    VideoCodec::H264 => nal::nal_type(n) != nal::NAL_AUD,
                    VideoCodec::Hevc | VideoCodec::Av1 => hevc_nal_type(n) != HEVC_AUD,
                };
                if is_param && !self.sets.contains(n) {
                    return Err(VideoError::Mismatch {
                        what: "in-band parameter set",
                        expected: format!(
                            "one of the track's (the {} sample entry carries them out of band)",
                            self.track.codec.sample_entry()
                        ),
                        actual: format!("a different one ({} bytes)", n.len()),
                    });
                }
                continue;
            }
            pictures += is_vcl as usize;
            irap |= is_irap;
            u32b(&mut data, n.len() as u32);
            data.extend_from_slice(n);
        }
        Ok(Scan {
            data,
            pictures,
            irap,
            idr,
            rasl,
        })
    }

    /// The sample of an AV1 temporal unit (AV1-ISOBMFF 2.4): its OBUs without the temporal
    /// delimiter; a key frame keeps (or gets) the sequence header, which must be the track's.
    fn scan_av1(&self, au: &AccessUnit) -> Result<Scan, VideoError> {
        let seq = &self.track.parameter_sets;
        let mut data = Vec::with_capacity(au.data.len() + seq.len());
        let obus = obu::split(&au.data)
            .map_err(|e| err(format!("fMP4: access unit at dts {}: {e}", au.dts)))?;
        let has_seq = obus.iter().any(|o| o.kind == obu::OBU_SEQUENCE_HEADER);
        if au.key && !has_seq {
            data.extend_from_slice(seq);
        }
        let (mut pictures, mut irap) = (0, false);
        for o in &obus {
            match o.kind {
                obu::OBU_TEMPORAL_DELIMITER => continue,
                obu::OBU_SEQUENCE_HEADER if o.bytes != seq.as_slice() => {
                    return Err(VideoError::Mismatch {
                        what: "in-band AV1 sequence header",
                        expected: "the track's (the one in av1C)".into(),
                        actual: format!("a different one ({} bytes)", o.bytes.len()),
                    });
                }
                obu::OBU_FRAME | obu::OBU_FRAME_HEADER => {
                    if pictures == 0 {
                        irap = obu::is_key_frame(o.payload, self.av1_still);
                    }
                    pictures += 1;
                }
                _ => {}
            }
            data.extend_from_slice(o.bytes);
        }
        Ok(Scan {
            data,
            pictures,
            irap,
            idr: irap,
            rasl: false,
        })
    }

    /// The next finished fragment, if any.
    pub fn fragment(&mut self) -> Option<Fragment> {
        self.ready.pop_front()
    }

    /// Cut the pending samples into a fragment now (an LL-HLS part); `None` when there are
    /// none. Finished fragments not yet taken come first: take them with
    /// [`fragment`](Self::fragment) before.
    pub fn cut_part(&mut self) -> Result<Option<Fragment>, VideoError> {
        if self.pending.is_empty() {
            return Ok(None);
        }
        self.close(None).map(Some)
    }

    /// End of stream: every remaining fragment (finished ones, then the pending samples).
    pub fn finish(&mut self) -> Result<Vec<Fragment>, VideoError> {
        let mut out: Vec<Fragment> = self.ready.drain(..).collect();
        if let Some(f) = self.cut_part()? {
            out.push(f);
        }
        Ok(out)
    }

    fn close(&mut self, next_dts: Option<i64>) -> Result<Fragment, VideoError> {
        let samples = std::mem::take(&mut self.pending);
        let shift = self.shift.unwrap_or(0);
        let n = samples.len();
        let mut durations = Vec::with_capacity(n);
        for i in 0..n {
            let end = match samples.get(i + 1) {
                Some(s) => s.dts,
                None => next_dts.unwrap_or(samples[i].dts + self.track.frame_ticks),
            };
            let d = end - samples[i].dts;
            if d <= 0 || d > u32::MAX as i64 {
                return Err(err(format!("fMP4: sample duration {d} ticks out of range")));
            }
            durations.push(d as u32);
        }
        let mut ctos = Vec::with_capacity(n);
        for s in &samples {
            let c = s.pts - (s.dts + shift);
            if c < i32::MIN as i64 || c > i32::MAX as i64 {
                return Err(err(format!(
                    "fMP4: composition offset {c} ticks out of range"
                )));
            }
            ctos.push(c as i32);
        }
        let with_cto = ctos.iter().any(|&c| c != 0);
        let version = if ctos.iter().any(|&c| c < 0) { 1 } else { 0 };
        let sequence = self.next_sequence;
        self.next_sequence = self.next_sequence.wrapping_add(1).max(1);
        let payload: usize = samples.iter().map(|s| s.data.len()).sum();
        let mut o = Vec::with_capacity(payload + 64 + 16 * n);
        if self.opts.styp {
            bx(&mut o, b"styp", |o| {
                o.extend_from_slice(b"msdh");
                u32b(o, 0);
                for b in [b"msdh", b"msix", b"cmfs"] {
                    o.extend_from_slice(b);
                }
            });
        }
        let moof_start = o.len();
        let mut data_offset_at = 0;
        bx(&mut o, b"moof", |o| {
            full(o, b"mfhd", 0, 0, |o| u32b(o, sequence));
            bx(o, b"traf", |o| {
                full(o, b"tfhd", 0, 0x02_0000, |o| u32b(o, TRACK_ID));
                full(o, b"tfdt", 1, 0, |o| {
                    o.extend_from_slice(&((samples[0].dts + shift) as u64).to_be_bytes())
                });
                let flags = 0x001 | 0x100 | 0x200 | 0x400 | if with_cto { 0x800 } else { 0 };
                full(o, b"trun", version, flags, |o| {
                    u32b(o, n as u32);
                    data_offset_at = o.len();
                    u32b(o, 0); // data_offset, patched below
                    for (i, s) in samples.iter().enumerate() {
                        u32b(o, durations[i]);
                        u32b(o, s.data.len() as u32);
                        u32b(
                            o,
                            match (s.key, s.leading) {
                                (true, _) => SYNC_FLAGS,
                                (false, false) => NON_SYNC_FLAGS,
                                (false, true) => NON_SYNC_FLAGS | LEADING_FLAGS,
                            },
                        );
                        if with_cto {
                            u32b(o, ctos[i] as u32);
                        }
                    }
                });
            });
        });
        let moof_len = o.len() - moof_start;
        let mdat_header = if payload + 8 > u32::MAX as usize {
            16
        } else {
            8
        };
        let offset = (moof_len + mdat_header) as u32;
        o[data_offset_at..data_offset_at + 4].copy_from_slice(&offset.to_be_bytes());
        if mdat_header == 8 {
            u32b(&mut o, (payload + 8) as u32);
            o.extend_from_slice(b"mdat");
        } else {
            u32b(&mut o, 1);
            o.extend_from_slice(b"mdat");
            o.extend_from_slice(&((payload + 16) as u64).to_be_bytes());
        }
        for s in &samples {
            o.extend_from_slice(&s.data);
        }
        Ok(Fragment {
            bytes: o,
            sequence,
            first_pts: samples.iter().map(|s| s.pts).min().unwrap_or(0),
            first_dts: samples[0].dts,
            duration: durations.iter().map(|&d| d as i64).sum(),
            key: samples[0].key,
            frames: n,
        })
    }
}

// ───────────────────────────── box reading ─────────────────────────────

/// Size limits for reading fMP4 (checked before allocating).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Fmp4Limits {
    /// Largest init segment (`ftyp` + `moov`), bytes.
    pub max_init_bytes: u64,
    /// Largest fragment (`moof` + `mdat`), bytes.
    pub max_fragment_bytes: u64,
    /// Most samples in one fragment.
    pub max_samples: u32,
    /// Deepest box nesting.
    pub max_depth: usize,
    /// Limits of the recording header (JSON bytes, image pixels).
    pub header: Limits,
}

impl Default for Fmp4Limits {
    /// 4 MiB init, 256 MiB fragments, 100 000 samples, 16 levels, [`Limits::default`].
    fn default() -> Self {
        Self {
            max_init_bytes: 4 << 20,
            max_fragment_bytes: 256 << 20,
            max_samples: 100_000,
            max_depth: 16,
            header: Limits::default(),
        }
    }
}

/// One box inside a byte range.
#[derive(Clone, Copy, Debug)]
struct Bx<'a> {
    kind: [u8; 4],
    /// Offset of the box in the slice it was read from.
    at: usize,
    /// The whole box.
    whole: &'a [u8],
    /// Its payload (after the 8- or 16-byte header).
    body: &'a [u8],
}

fn kind_str(k: &[u8; 4]) -> String {
    k.iter()
        .map(|&c| {
            if c.is_ascii_graphic() || c == b' ' {
                c as char
            } else {
                '?'
            }
        })
        .collect()
}

/// The header of the box at `data[at..]`: (kind, header length, total size). `size == 0`
/// means "to the end of `data`". Errors say what is wrong; `Torn` when it runs past the end.
enum Head {
    Ok([u8; 4], usize, u64),
    Torn(String),
    Bad(String),
}

fn head(data: &[u8], at: usize, total_len: u64) -> Head {
    let rest = &data[at.min(data.len())..];
    if rest.len() < 8 {
        return Head::Torn(format!(
            "{} stray bytes where a box header should be",
            rest.len()
        ));
    }
    let kind = [rest[4], rest[5], rest[6], rest[7]];
    let k = kind_str(&kind);
    let size32 = u32::from_be_bytes([rest[0], rest[1], rest[2], rest[3]]);
    let (hl, size) = match size32 {
        0 => (8, total_len - at as u64),
        1 => {
            if rest.len() < 16 {
                return Head::Torn(format!("box {k:?}: truncated 64-bit size"));
            }
            let mut b = [0u8; 8];
            b.copy_from_slice(&rest[8..16]);
            (16, u64::from_be_bytes(b))
        }
        s => (8, s as u64),
    };
    if size < hl as u64 {
        return Head::Bad(format!(
            "box {k:?} at byte {at} declares {size} bytes, less than its {hl}-byte header"
        ));
    }
    let end = (at as u64).checked_add(size);
    if end.is_none_or(|e| e > total_len) {
        return Head::Torn(format!(
            "box {k:?} at byte {at} declares {size} bytes, only {} remain",
            total_len - at as u64
        ));
    }
    Head::Ok(kind, hl, size)
}

/// The boxes filling `data` exactly (any box running past the end is an error).
fn children(data: &[u8]) -> Result<Vec<Bx<'_>>, VideoError> {
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < data.len() {
        match head(data, at, data.len() as u64) {
            Head::Ok(kind, hl, size) => {
                let end = at + size as usize;
                out.push(Bx {
                    kind,
                    at,
                    whole: &data[at..end],
                    body: &data[at + hl..end],
                });
                at = end;
            }
            Head::Torn(m) | Head::Bad(m) => return Err(err(format!("malformed MP4: {m}"))),
        }
    }
    Ok(out)
}

const CONTAINERS: [&[u8; 4]; 13] = [
    b"moov", b"trak", b"mdia", b"minf", b"stbl", b"dinf", b"mvex", b"udta", b"edts", b"moof",
    b"traf", b"ilst", b"mfra",
];

/// Check every box of `data` recursively (sizes within their parents, nesting at most
/// `max_depth` deep) before anything is read from them.
fn check_tree(data: &[u8], depth: usize, max_depth: usize) -> Result<(), VideoError> {
    if depth > max_depth {
        return Err(err(format!(
            "malformed MP4: boxes nested more than {max_depth} deep"
        )));
    }
    for b in children(data)? {
        if CONTAINERS.contains(&&b.kind) {
            check_tree(b.body, depth + 1, max_depth)?;
        } else if &b.kind == b"meta" && b.body.len() >= 4 {
            check_tree(&b.body[4..], depth + 1, max_depth)?;
        }
    }
    Ok(())
}

fn find<'a>(data: &'a [u8], kind: &[u8; 4]) -> Result<Option<Bx<'a>>, VideoError> {
    Ok(children(data)?.into_iter().find(|b| &b.kind == kind))
}

fn need<'a>(data: &'a [u8], kind: &[u8; 4], within: &str) -> Result<Bx<'a>, VideoError> {
    find(data, kind)?.ok_or_else(|| {
        err(format!(
            "malformed MP4: no {:?} box in {within}",
            kind_str(kind)
        ))
    })
}

/// A big-endian reader over a box body.
struct Rd<'a> {
    d: &'a [u8],
    at: usize,
    what: &'static str,
}

impl<'a> Rd<'a> {
    fn new(d: &'a [u8], what: &'static str) -> Self {
        Self { d, at: 0, what }
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], VideoError> {
        let s = self
            .at
            .checked_add(n)
            .and_then(|e| self.d.get(self.at..e))
            .ok_or_else(|| {
                err(format!(
                    "malformed MP4: {} box is truncated ({} bytes, {} more needed at byte {})",
                    self.what,
                    self.d.len(),
                    n,
                    self.at
                ))
            })?;
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, VideoError> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, VideoError> {
        let b = self.take(2)?;
        Ok(u16::from_be_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Result<u32, VideoError> {
        let b = self.take(4)?;
        Ok(u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64, VideoError> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_be_bytes(a))
    }
    fn rest(&self) -> usize {
        self.d.len().saturating_sub(self.at)
    }
}

// ───────────────────────────── reader ─────────────────────────────

/// What a fragment held (besides its access units).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FragmentInfo {
    /// `mfhd` sequence number.
    pub sequence: u32,
    /// Samples of our track.
    pub frames: usize,
    /// It starts with a sync sample.
    pub key: bool,
    /// Bytes consumed (`[styp] moof mdat`, and any boxes skipped before them).
    pub bytes: usize,
}

#[derive(Clone, Copy, Debug, Default)]
struct Trex {
    duration: u32,
    size: u32,
    flags: u32,
}

/// Reads fMP4: the init segment once ([`parse`](Self::parse)), then fragments into Annex-B
/// access units ([`read_fragment`](Self::read_fragment)). Bounded by [`Fmp4Limits`]; any
/// input gives access units or an error, never a panic.
#[derive(Debug)]
pub struct Fmp4Reader {
    codec: VideoCodec,
    track_id: u32,
    timescale: u32,
    width: u32,
    height: u32,
    length_size: usize,
    /// Parameter sets, Annex-B (4-byte start codes).
    parameter_sets: Vec<u8>,
    header: Option<RecordingHeader>,
    trex: Trex,
    limits: Fmp4Limits,
}

impl Fmp4Reader {
    /// Parse an init segment (`ftyp` + `moov`, as [`Fmp4Muxer::init_segment`] writes or any
    /// fragmented MP4 with an H.264/HEVC video track). The recording header is read when
    /// present (a present but malformed header is an error).
    pub fn parse(init: &[u8], limits: &Fmp4Limits) -> Result<Self, VideoError> {
        if init.len() as u64 > limits.max_init_bytes {
            return Err(VideoError::TooLarge {
                what: "fMP4 init segment (bytes)",
                value: init.len() as u64,
                limit: limits.max_init_bytes,
            });
        }
        check_tree(init, 0, limits.max_depth)?;
        let top = children(init)?;
        if top.first().map(|b| &b.kind) != Some(b"ftyp") {
            return Err(err(
                "not an MP4 init segment: it does not start with an ftyp box",
            ));
        }
        let moov = top
            .iter()
            .find(|b| &b.kind == b"moov")
            .ok_or_else(|| err("not an MP4 init segment: no moov box"))?;
        if find(moov.body, b"mvex")?.is_none() {
            return Err(err(
                "not a fragmented MP4: the moov box has no mvex (movie extends) box",
            ));
        }
        let mut video = None;
        for trak in children(moov.body)?
            .into_iter()
            .filter(|b| &b.kind == b"trak")
        {
            let mdia = need(trak.body, b"mdia", "trak")?;
            let hdlr = need(mdia.body, b"hdlr", "mdia")?;
            let mut r = Rd::new(hdlr.body, "hdlr");
            r.take(8)?;
            if r.take(4)? == b"vide" {
                video = Some((trak, mdia));
                break;
            }
        }
        let (trak, mdia) = video.ok_or_else(|| err("the MP4 has no video track"))?;
        let tkhd = need(trak.body, b"tkhd", "trak")?;
        let mut r = Rd::new(tkhd.body, "tkhd");
        let v = r.u32()? >> 24;
        r.take(if v == 1 { 16 } else { 8 })?;
        let track_id = r.u32()?;
        let mdhd = need(mdia.body, b"mdhd", "mdia")?;
        let mut r = Rd::new(mdhd.body, "mdhd");
        let v = r.u32()? >> 24;
        r.take(if v == 1 { 16 } else { 8 })?;
        let timescale = r.u32()?;
        if timescale == 0 {
            return Err(err("malformed MP4: mdhd timescale 0"));
        }
        let minf = need(mdia.body, b"minf", "mdia")?;
        let stbl = need(minf.body, b"stbl", "minf")?;
        let stsd = need(stbl.body, b"stsd", "stbl")?;
        let mut r = Rd::new(stsd.body, "stsd");
        r.u32()?;
        if r.u32()? == 0 {
            return Err(err("malformed MP4: stsd has no sample entry"));
        }
        let entry = children(&stsd.body[8..])?
            .into_iter()
            .next()
            .ok_or_else(|| err("malformed MP4: stsd has no sample entry"))?;
        let codec = match &entry.kind {
            b"avc1" | b"avc3" => VideoCodec::H264,
            b"hvc1" | b"hev1" => VideoCodec::Hevc,
            b"av01" => VideoCodec::Av1,
            k => {
                return Err(err(format!(
                    "video sample entry {:?}, expected avc1, avc3, hvc1, hev1 or av01",
                    kind_str(k)
                )))
            }
        };
        let mut r = Rd::new(entry.body, "visual sample entry");
        r.take(24)?;
        let width = r.u16()? as u32;
        let height = r.u16()? as u32;
        r.take(50)?;
        let boxes = &entry.body[r.at..];
        let (length_size, parameter_sets) = match codec {
            VideoCodec::H264 => {
                let c = need(boxes, b"avcC", "avc1")?;
                let cfg = nal::parse_avcc(c.body)?;
                (cfg.length_size, cfg.parameter_sets)
            }
            VideoCodec::Hevc => parse_hvcc(need(boxes, b"hvcC", "hvc1")?.body)?,
            // (no length prefixes: OBUs carry their sizes)
            VideoCodec::Av1 => (4, obu::parse_av1c(need(boxes, b"av1C", "av01")?.body)?.1),
        };
        if length_size == 0 {
            return Err(err(
                "malformed MP4: the decoder configuration is Annex-B, expected a record",
            ));
        }
        let mvex = need(moov.body, b"mvex", "moov")?;
        let mut trex = Trex::default();
        for b in children(mvex.body)?
            .into_iter()
            .filter(|b| &b.kind == b"trex")
        {
            let mut r = Rd::new(b.body, "trex");
            r.u32()?;
            if r.u32()? == track_id {
                r.u32()?;
                trex = Trex {
                    duration: r.u32()?,
                    size: r.u32()?,
                    flags: r.u32()?,
                };
            }
        }
        let header = match read_meta_value(moov.body, MP4_TAG)? {
            Some(json) => Some(RecordingHeader::from_json(json, &limits.header)?),
            None => None,
        };
        Ok(Self {
            codec,
            track_id,
            timescale,
            width,
            height,
            length_size,
            parameter_sets,
            header,
            trex,
            limits: limits.clone(),
        })
    }

    /// The recording header, when the init segment has one.
    pub fn header(&self) -> Option<&RecordingHeader> {
        self.header.as_ref()
    }

    /// The codec.
    pub fn codec(&self) -> VideoCodec {
        self.codec
    }

    /// Picture size of the sample entry.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The parameter sets (Annex-B, 4-byte start codes), or AV1's sequence header OBU.
    pub fn parameter_sets(&self) -> &[u8] {
        &self.parameter_sets
    }

    /// Read one fragment at the start of `bytes` (`[styp] moof mdat`; `free`, `sidx`,
    /// `emsg`, `prft` boxes before the `moof` are skipped) into access units (appended to
    /// `out`, timestamps in [`CLOCK_HZ`] ticks). Errors: a box running past the end of
    /// `bytes` (truncated), malformed boxes, samples outside the `mdat`, limits exceeded.
    pub fn read_fragment(
        &self,
        bytes: &[u8],
        out: &mut Vec<AccessUnit>,
    ) -> Result<FragmentInfo, VideoError> {
        let mut at = 0;
        let moof = loop {
            match head(bytes, at, bytes.len() as u64) {
                Head::Ok(kind, hl, size) => {
                    let end = at + size as usize;
                    if &kind == b"moof" {
                        break Bx {
                            kind,
                            at,
                            whole: &bytes[at..end],
                            body: &bytes[at + hl..end],
                        };
                    }
                    if !matches!(
                        &kind,
                        b"styp" | b"free" | b"skip" | b"sidx" | b"emsg" | b"prft"
                    ) {
                        return Err(err(format!(
                            "fMP4 fragment: box {:?} where a moof was expected",
                            kind_str(&kind)
                        )));
                    }
                    at = end;
                }
                Head::Torn(m) => return Err(err(format!("truncated fMP4 fragment: {m}"))),
                Head::Bad(m) => return Err(err(format!("malformed fMP4 fragment: {m}"))),
            }
        };
        if moof.whole.len() as u64 > self.limits.max_fragment_bytes {
            return Err(VideoError::TooLarge {
                what: "fMP4 moof box (bytes)",
                value: moof.whole.len() as u64,
                limit: self.limits.max_fragment_bytes,
            });
        }
        let moof_end = moof.at + moof.whole.len();
        let mdat = match head(bytes, moof_end, bytes.len() as u64) {
            Head::Ok(kind, hl, size) if &kind == b"mdat" => {
                if size > self.limits.max_fragment_bytes {
                    return Err(VideoError::TooLarge {
                        what: "fMP4 mdat box (bytes)",
                        value: size,
                        limit: self.limits.max_fragment_bytes,
                    });
                }
                (moof_end + hl, moof_end + size as usize)
            }
            Head::Ok(kind, ..) => {
                return Err(err(format!(
                    "fMP4 fragment: box {:?} after the moof, expected mdat",
                    kind_str(&kind)
                )))
            }
            Head::Torn(m) => return Err(err(format!("truncated fMP4 fragment: mdat: {m}"))),
            Head::Bad(m) => return Err(err(format!("malformed fMP4 fragment: mdat: {m}"))),
        };
        check_tree(moof.body, 1, self.limits.max_depth)?;
        let mfhd = need(moof.body, b"mfhd", "moof")?;
        let mut r = Rd::new(mfhd.body, "mfhd");
        r.u32()?;
        let sequence = r.u32()?;
        let first_out = out.len();
        let mut frames = 0usize;
        let mut key = false;
        for traf in children(moof.body)?
            .into_iter()
            .filter(|b| &b.kind == b"traf")
        {
            let tfhd = need(traf.body, b"tfhd", "traf")?;
            let mut r = Rd::new(tfhd.body, "tfhd");
            let tf_flags = r.u32()? & 0xff_ffff;
            if r.u32()? != self.track_id {
                continue;
            }
            if tf_flags & 0x01 != 0 {
                return Err(err(
                    "fMP4 fragment: tfhd base_data_offset is not supported (expected \
                     default-base-is-moof)",
                ));
            }
            if tf_flags & 0x02 != 0 {
                r.u32()?;
            }
            let mut dflt = self.trex;
            if tf_flags & 0x08 != 0 {
                dflt.duration = r.u32()?;
            }
            if tf_flags & 0x10 != 0 {
                dflt.size = r.u32()?;
            }
            if tf_flags & 0x20 != 0 {
                dflt.flags = r.u32()?;
            }
            let tfdt = need(traf.body, b"tfdt", "traf")?;
            let mut r = Rd::new(tfdt.body, "tfdt");
            let mut decode = if r.u32()? >> 24 == 1 {
                r.u64()?
            } else {
                r.u32()? as u64
            };
            // The first trun's data starts at the moof (default-base-is-moof or none given),
            // later truns without an offset continue after the previous one's data.
            let mut data_at = moof.at as u64;
            for trun in children(traf.body)?
                .into_iter()
                .filter(|b| &b.kind == b"trun")
            {
                let mut r = Rd::new(trun.body, "trun");
                let vf = r.u32()?;
                let (version, flags) = (vf >> 24, vf & 0xff_ffff);
                let count = r.u32()?;
                let total = frames as u64 + count as u64;
                if total > self.limits.max_samples as u64 {
                    return Err(VideoError::TooLarge {
                        what: "samples in an fMP4 fragment",
                        value: total,
                        limit: self.limits.max_samples as u64,
                    });
                }
                if flags & 0x001 != 0 {
                    let off = r.u32()? as i32;
                    if off < 0 {
                        return Err(err("fMP4 fragment: negative trun data offset"));
                    }
                    data_at = moof.at as u64 + off as u64;
                }
                let first_flags = if flags & 0x004 != 0 {
                    Some(r.u32()?)
                } else {
                    None
                };
                let per = [0x100, 0x200, 0x400, 0x800]
                    .iter()
                    .filter(|&&f| flags & f != 0)
                    .count();
                if (count as u64) * (per as u64) * 4 > r.rest() as u64 {
                    return Err(err(format!(
                        "malformed fMP4: trun declares {count} samples, its box holds {} bytes",
                        trun.whole.len()
                    )));
                }
                for i in 0..count {
                    let duration = if flags & 0x100 != 0 {
                        r.u32()?
                    } else {
                        dflt.duration
                    };
                    let size = if flags & 0x200 != 0 {
                        r.u32()?
                    } else {
                        dflt.size
                    };
                    let sflags = if flags & 0x400 != 0 {
                        r.u32()?
                    } else if i == 0 {
                        first_flags.unwrap_or(dflt.flags)
                    } else {
                        dflt.flags
                    };
                    let cto = if flags & 0x800 != 0 {
                        let c = r.u32()?;
                        if version == 0 {
                            c as i64
                        } else {
                            c as i32 as i64
                        }
                    } else {
                        0
                    };
                    let start = data_at;
                    let end = start + size as u64;
                    if start < mdat.0 as u64 || end > mdat.1 as u64 {
                        return Err(err(format!(
                            "malformed fMP4: sample {} ({size} bytes at byte {start}) lies \
                             outside the mdat (bytes {}..{})",
                            frames, mdat.0, mdat.1
                        )));
                    }
                    let sample = &bytes[start as usize..end as usize];
                    let is_key = sflags & 0x0001_0000 == 0;
                    if frames == 0 {
                        key = is_key;
                    }
                    let dts = self.to_clock(decode);
                    let pts = self.to_clock_signed(decode, cto);
                    let mut data =
                        Vec::with_capacity(sample.len() + self.parameter_sets.len() + 32);
                    self.to_annexb(sample, is_key, &mut data).map_err(|e| {
                        err(format!("fMP4 fragment {sequence}, sample {frames}: {e}"))
                    })?;
                    out.push(AccessUnit {
                        data,
                        pts,
                        dts,
                        key: is_key,
                    });
                    frames += 1;
                    data_at = end;
                    decode = decode.saturating_add(duration as u64);
                }
            }
        }
        if frames == 0 {
            out.truncate(first_out);
        }
        Ok(FragmentInfo {
            sequence,
            frames,
            key,
            bytes: mdat.1,
        })
    }

    /// Read every fragment of `bytes` (fragments back to back, as a recording after its init
    /// segment, or an HLS segment of several parts).
    pub fn read_fragments(
        &self,
        bytes: &[u8],
        out: &mut Vec<AccessUnit>,
    ) -> Result<Vec<FragmentInfo>, VideoError> {
        let mut infos = Vec::new();
        let mut at = 0;
        while at < bytes.len() {
            let i = self.read_fragment(&bytes[at..], out)?;
            at += i.bytes;
            infos.push(i);
        }
        Ok(infos)
    }

    fn to_clock(&self, t: u64) -> i64 {
        if self.timescale == CLOCK_HZ as u32 {
            return t.min(i64::MAX as u64) as i64;
        }
        let v = t as i128 * CLOCK_HZ as i128 / self.timescale as i128;
        v.clamp(i64::MIN as i128, i64::MAX as i128) as i64
    }

    fn to_clock_signed(&self, decode: u64, cto: i64) -> i64 {
        let t = decode as i128 + cto as i128;
        let v = t * CLOCK_HZ as i128 / self.timescale as i128;
        v.clamp(i64::MIN as i128, i64::MAX as i128) as i64
    }

    fn to_annexb(&self, sample: &[u8], key: bool, out: &mut Vec<u8>) -> Result<(), VideoError> {
        match self.codec {
            VideoCodec::H264 => {
                let cfg = AvcConfig {
                    length_size: self.length_size,
                    parameter_sets: self.parameter_sets.clone(),
                };
                nal::avcc_to_annexb(sample, &cfg, key, out)
            }
            VideoCodec::Hevc => {
                out.clear();
                let nals = split_length_prefixed(sample, self.length_size)?;
                if key && !nals.iter().any(|n| hevc_nal_type(n) == HEVC_SPS) {
                    out.extend_from_slice(&self.parameter_sets);
                }
                for n in nals.iter().filter(|n| hevc_nal_type(n) != HEVC_AUD) {
                    out.extend_from_slice(&[0, 0, 0, 1]);
                    out.extend_from_slice(n);
                }
                Ok(())
            }
            VideoCodec::Av1 => {
                // a temporal unit again: its temporal delimiter first, then (key frames) the
                // sequence header when the sample lacks it
                out.clear();
                let obus = obu::split(sample)?;
                out.extend_from_slice(&obu::TEMPORAL_DELIMITER);
                if key && !obus.iter().any(|o| o.kind == obu::OBU_SEQUENCE_HEADER) {
                    out.extend_from_slice(&self.parameter_sets);
                }
                for o in obus
                    .iter()
                    .filter(|o| o.kind != obu::OBU_TEMPORAL_DELIMITER)
                {
                    out.extend_from_slice(o.bytes);
                }
                Ok(())
            }
        }
    }
}

fn split_length_prefixed(sample: &[u8], ls: usize) -> Result<Vec<&[u8]>, VideoError> {
    let mut nals = Vec::new();
    let mut at = 0;
    while at < sample.len() {
        let head = sample
            .get(at..at + ls)
            .ok_or_else(|| err(format!("truncated sample: a NAL length at byte {at}")))?;
        let len = head.iter().fold(0usize, |a, &b| (a << 8) | b as usize);
        at += ls;
        let unit = at
            .checked_add(len)
            .and_then(|e| sample.get(at..e))
            .ok_or_else(|| {
                err(format!(
                    "truncated sample: a {len}-byte NAL unit at byte {at}"
                ))
            })?;
        if !unit.is_empty() {
            nals.push(unit);
        }
        at += len;
    }
    Ok(nals)
}

fn parse_hvcc(d: &[u8]) -> Result<(usize, Vec<u8>), VideoError> {
    let mut r = Rd::new(d, "hvcC");
    if r.u8()? != 1 {
        return Err(err("malformed hvcC: configuration version ≠ 1"));
    }
    r.take(20)?;
    let length_size = (r.u8()? & 3) as usize + 1;
    if length_size == 3 {
        return Err(err("malformed hvcC: NAL length size 3"));
    }
    let arrays = r.u8()?;
    let mut ps = Vec::new();
    for _ in 0..arrays {
        let kind = r.u8()? & 0x3f;
        let n = r.u16()?;
        for _ in 0..n {
            let len = r.u16()? as usize;
            let unit = r.take(len)?;
            if matches!(kind, HEVC_VPS | HEVC_SPS | HEVC_PPS) {
                ps.extend_from_slice(&[0, 0, 0, 1]);
                ps.extend_from_slice(unit);
            }
        }
    }
    Ok((length_size, ps))
}

/// The value of metadata key `key` in a `meta` box (handler `mdta`, `keys` + `ilst`) among
/// the children of `moov` (or of `moov/udta`).
fn read_meta_value<'a>(moov: &'a [u8], key: &str) -> Result<Option<&'a [u8]>, VideoError> {
    let mut metas: Vec<&[u8]> = Vec::new();
    for b in children(moov)? {
        if &b.kind == b"meta" {
            metas.push(b.body);
        } else if &b.kind == b"udta" {
            for u in children(b.body)? {
                if &u.kind == b"meta" {
                    metas.push(u.body);
                }
            }
        }
    }
    for body in metas {
        let Some(inner) = body.get(4..) else { continue };
        let Some(keys) = find(inner, b"keys")? else {
            continue;
        };
        let Some(ilst) = find(inner, b"ilst")? else {
            continue;
        };
        let mut r = Rd::new(keys.body, "keys");
        r.u32()?;
        let count = r.u32()?;
        let mut index = None;
        for i in 1..=count {
            let size = r.u32()? as usize;
            let ns = r.take(4)?;
            let name = r.take(size.saturating_sub(8))?;
            if ns == b"mdta" && name == key.as_bytes() {
                index = Some(i);
                break;
            }
        }
        let Some(index) = index else { continue };
        for item in children(ilst.body)? {
            if item.kind == index.to_be_bytes() {
                let data = need(item.body, b"data", "ilst item")?;
                return Ok(Some(data.body.get(8..).ok_or_else(|| {
                    err("malformed MP4 metadata: data box shorter than 8 bytes")
                })?));
            }
        }
    }
    Ok(None)
}

// ───────────────────────────── files: reading and recovery ─────────────────────────────

/// Where a scan of a file stopped.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Stop {
    End,
    Tail(String),
}

/// Reads an fMP4 file (a recording) fragment by fragment as an [`AccessUnitSource`].
/// A torn tail (a fragment cut by a crash) ends the stream as if the file ended at the last
/// complete fragment; [`torn`](Self::torn) tells whether that happened.
#[derive(Debug)]
pub struct Fmp4File<R: Read + Seek = std::fs::File> {
    file: R,
    name: String,
    len: u64,
    at: u64,
    reader: Fmp4Reader,
    queue: VecDeque<AccessUnit>,
    fragments: usize,
    stop: Option<Stop>,
    buf: Vec<u8>,
}

impl Fmp4File<std::fs::File> {
    /// Open `path` and parse its init segment. Errors: unreadable, no complete init segment,
    /// not a fragmented MP4 with a video track, limits exceeded.
    pub fn open(path: &Path, limits: &Fmp4Limits) -> Result<Self, VideoError> {
        let name = path.display().to_string();
        let file =
            std::fs::File::open(path).map_err(|e| err(format!("cannot read {name}: {e}")))?;
        Self::from_reader(file, &name, limits)
    }
}

impl<R: Read + Seek> Fmp4File<R> {
    /// Read from any seekable source (`name` for messages), e.g. a `Cursor` over bytes.
    pub fn from_reader(mut file: R, name: &str, limits: &Fmp4Limits) -> Result<Self, VideoError> {
        let name = name.to_string();
        let io = |e: std::io::Error| err(format!("cannot read {name}: {e}"));
        let len = file.seek(SeekFrom::End(0)).map_err(io)?;
        // ftyp, then every box up to and including moov.
        let mut at = 0u64;
        let mut init_end = None;
        let mut first = true;
        while at < len {
            let (kind, size) = read_head(&mut file, at, len)
                .map_err(|m| err(format!("{name}: no complete init segment: {m}")))?;
            if first && &kind != b"ftyp" {
                return Err(err(format!(
                    "{name} is not an MP4 file: it does not start with an ftyp box"
                )));
            }
            first = false;
            at += size;
            if at > limits.max_init_bytes {
                return Err(VideoError::TooLarge {
                    what: "fMP4 init segment (bytes)",
                    value: at,
                    limit: limits.max_init_bytes,
                });
            }
            if &kind == b"moov" {
                init_end = Some(at);
                break;
            }
        }
        let init_end = init_end
            .ok_or_else(|| err(format!("{name}: no complete init segment (ftyp + moov)")))?;
        let mut init = vec![0u8; init_end as usize];
        file.seek(SeekFrom::Start(0)).map_err(io)?;
        file.read_exact(&mut init).map_err(io)?;
        let reader = Fmp4Reader::parse(&init, limits).map_err(|e| err(format!("{name}: {e}")))?;
        Ok(Self {
            file,
            name,
            len,
            at: init_end,
            reader,
            queue: VecDeque::new(),
            fragments: 0,
            stop: None,
            buf: Vec::new(),
        })
    }

    /// The reader (header, codec, parameter sets).
    pub fn reader(&self) -> &Fmp4Reader {
        &self.reader
    }

    /// The recording header, when present.
    pub fn header(&self) -> Option<&RecordingHeader> {
        self.reader.header()
    }

    /// Complete fragments read so far.
    pub fn fragments(&self) -> usize {
        self.fragments
    }

    /// End of the last complete fragment (bytes).
    pub fn good_bytes(&self) -> u64 {
        self.at
    }

    /// Why reading stopped before the end of the file (a torn or corrupt tail), once it has.
    pub fn torn(&self) -> Option<&str> {
        match &self.stop {
            Some(Stop::Tail(m)) => Some(m),
            _ => None,
        }
    }

    /// Read the next complete fragment; `false` at the end (or at a torn tail).
    fn next_fragment(&mut self) -> Result<bool, VideoError> {
        if self.stop.is_some() {
            return Ok(false);
        }
        let name = self.name.clone();
        let io = |e: std::io::Error| err(format!("cannot read {name}: {e}"));
        // Boxes up to the end of the next mdat that follows a moof.
        let mut start = self.at;
        let mut at = start;
        let mut seen_moof = false;
        loop {
            if at >= self.len {
                self.stop = Some(if at == start {
                    Stop::End
                } else {
                    Stop::Tail(format!(
                        "the file ends after a moof without its mdat at byte {start}"
                    ))
                });
                return Ok(false);
            }
            let (kind, size) = match read_head(&mut self.file, at, self.len) {
                Ok(h) => h,
                Err(m) => {
                    self.stop = Some(Stop::Tail(m));
                    return Ok(false);
                }
            };
            if &kind == b"mfra" && !seen_moof {
                // The random-access index at the end of a finished file.
                at += size;
                start = at;
                self.at = at;
                continue;
            }
            at += size;
            if at - start > self.reader.limits.max_fragment_bytes {
                return Err(VideoError::TooLarge {
                    what: "fMP4 fragment (bytes)",
                    value: at - start,
                    limit: self.reader.limits.max_fragment_bytes,
                });
            }
            if &kind == b"moof" {
                seen_moof = true;
            } else if &kind == b"mdat" && seen_moof {
                break;
            }
        }
        let n = (at - start) as usize;
        self.buf.clear();
        self.buf.resize(n, 0);
        self.file.seek(SeekFrom::Start(start)).map_err(io)?;
        self.file.read_exact(&mut self.buf).map_err(io)?;
        let mut aus = Vec::new();
        match self.reader.read_fragment(&self.buf, &mut aus) {
            Ok(_) => {
                self.at = at;
                self.fragments += 1;
                self.queue.extend(aus);
                Ok(true)
            }
            Err(e) => {
                self.stop = Some(Stop::Tail(format!("fragment at byte {start}: {e}")));
                Ok(false)
            }
        }
    }
}

/// (kind, size) of the box at `at`, or why there is no complete one.
fn read_head<R: Read + Seek>(file: &mut R, at: u64, len: u64) -> Result<([u8; 4], u64), String> {
    let mut h = [0u8; 16];
    let n = (len - at).min(16) as usize;
    file.seek(SeekFrom::Start(at))
        .and_then(|_| file.read_exact(&mut h[..n]))
        .map_err(|e| format!("read error at byte {at}: {e}"))?;
    if n < 8 {
        return Err(format!(
            "{n} stray bytes at byte {at} where a box header should be"
        ));
    }
    // `head` works on the 16 bytes as if they were at offset 0 of a `len - at` long range.
    match head(&h[..n], 0, len - at) {
        Head::Ok(kind, _, size) => Ok((kind, size)),
        Head::Torn(m) | Head::Bad(m) => Err(format!("at byte {at}: {m}")),
    }
}

impl<R: Read + Seek> AccessUnitSource for Fmp4File<R> {
    fn next_access_unit(&mut self) -> Result<Option<AccessUnit>, VideoError> {
        loop {
            if let Some(au) = self.queue.pop_front() {
                return Ok(Some(au));
            }
            if !self.next_fragment()? {
                return Ok(None);
            }
        }
    }
}

/// What [`recover`] found in a recording.
#[derive(Debug)]
pub struct Recovered {
    /// The recording header (from the init segment), when present.
    pub header: Option<RecordingHeader>,
    pub codec: VideoCodec,
    /// Every access unit of the complete fragments, in decoding order.
    pub access_units: Vec<AccessUnit>,
    /// Complete fragments.
    pub complete_fragments: usize,
    /// End of the last complete fragment: the file's good length.
    pub good_bytes: u64,
    /// Bytes after it (a torn or corrupt tail; 0 for a cleanly finished file).
    pub torn_tail_bytes: u64,
    /// Why the tail was not read, when there is one.
    pub tail: Option<String>,
}

/// Read a recording that may have been cut at any byte (a crash): every complete fragment
/// comes back; the torn tail is measured and explained. Errors only when there is no
/// complete, valid init segment (nothing is recoverable) or on read errors and limits.
pub fn recover(path: &Path, limits: &Fmp4Limits) -> Result<Recovered, VideoError> {
    recover_from(Fmp4File::open(path, limits)?)
}

/// [`recover`] from an opened [`Fmp4File`] (any seekable source).
pub fn recover_from<R: Read + Seek>(mut f: Fmp4File<R>) -> Result<Recovered, VideoError> {
    let mut access_units = Vec::new();
    while let Some(au) = f.next_access_unit()? {
        access_units.push(au);
    }
    Ok(Recovered {
        header: f.header().cloned(),
        codec: f.reader.codec(),
        access_units,
        complete_fragments: f.fragments,
        good_bytes: f.at,
        torn_tail_bytes: f.len - f.at,
        tail: f.torn().map(str::to_string),
    })
}

/// [`recover`], then cut the torn tail off the file (so that it ends at its last complete
/// fragment and new fragments could be appended).
pub fn repair(path: &Path, limits: &Fmp4Limits) -> Result<Recovered, VideoError> {
    let r = recover(path, limits)?;
    if r.torn_tail_bytes > 0 {
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .and_then(|f| f.set_len(r.good_bytes))
            .map_err(|e| err(format!("cannot truncate {}: {e}", path.display())));
        f?;
    }
    Ok(r)
}

// ───────────────────────────── recorder ─────────────────────────────

/// When a recording forces its data to the disk (`sync_data`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SyncRule {
    /// After every fragment written (with one fragment per GOP: at every key frame).
    EachFragment,
    /// After the fragment that brings the media written since the last sync to at least
    /// this many ticks (e.g. 90 000: about once a second).
    Interval(i64),
    /// Never (the OS writes back on its own; a process crash loses nothing written, a power
    /// loss may).
    Never,
}

/// Options of an [`Fmp4Recorder`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecorderOptions {
    pub sync: SyncRule,
    /// Cut fragments at least this often (ticks) besides at key frames: what a crash can lose
    /// at most. `None`: one fragment per GOP.
    pub fragment_ticks: Option<i64>,
}

impl Default for RecorderOptions {
    /// Sync after every fragment, one fragment per GOP.
    fn default() -> Self {
        Self {
            sync: SyncRule::EachFragment,
            fragment_ticks: None,
        }
    }
}

/// Where a recording goes: appended bytes, made durable, cut back after a failed write.
pub trait RecordSink: std::fmt::Debug {
    fn append(&mut self, bytes: &[u8]) -> std::io::Result<()>;
    fn sync(&mut self) -> std::io::Result<()>;
    /// Cut the data back to `len` bytes (the end of the last good fragment).
    fn truncate(&mut self, len: u64) -> std::io::Result<()>;
}

impl RecordSink for std::fs::File {
    fn append(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.write_all(bytes)
    }
    fn sync(&mut self) -> std::io::Result<()> {
        self.sync_data()
    }
    fn truncate(&mut self, len: u64) -> std::io::Result<()> {
        self.set_len(len)?;
        self.seek(SeekFrom::Start(len)).map(|_| ())
    }
}

/// What a recording holds.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordingStats {
    pub fragments: u64,
    pub frames: u64,
    /// Bytes of the file (init segment and complete fragments).
    pub bytes: u64,
}

/// A crash-safe recording: the init segment, then each fragment appended as soon as it is
/// complete, synced per [`SyncRule`]. The file is valid after every fragment: a crash
/// leaves the init segment and every fragment written before it (plus perhaps a torn
/// tail, which [`recover`] skips). A write error closes the recording at its last good
/// fragment (the partial write is cut off) and is returned; later pushes return an error
/// saying the recording is closed.
///
/// Dropping a recorder without [`finish`](Self::finish) leaves a valid file without the
/// fragment being built (as a crash would).
#[derive(Debug)]
pub struct Fmp4Recorder<S: RecordSink = std::fs::File> {
    sink: S,
    name: String,
    mux: Fmp4Muxer,
    opts: RecorderOptions,
    stats: RecordingStats,
    unsynced_ticks: i64,
    closed: Option<String>,
}

impl Fmp4Recorder<std::fs::File> {
    /// Create (or replace) `path` and write the init segment (synced).
    pub fn create(
        path: &Path,
        header: &RecordingHeader,
        track: TrackConfig,
        opts: RecorderOptions,
    ) -> Result<Self, VideoError> {
        let file = std::fs::File::create(path)
            .map_err(|e| err(format!("cannot create {}: {e}", path.display())))?;
        Self::with_sink(file, &path.display().to_string(), header, track, opts)
    }
}

impl<S: RecordSink> Fmp4Recorder<S> {
    /// A recording into any [`RecordSink`] (`name` for messages).
    pub fn with_sink(
        mut sink: S,
        name: &str,
        header: &RecordingHeader,
        track: TrackConfig,
        opts: RecorderOptions,
    ) -> Result<Self, VideoError> {
        let mux = Fmp4Muxer::with_options(
            track,
            MuxOptions {
                bounded_parts: false,
                part_ticks: opts.fragment_ticks,
                styp: false,
            },
        )?;
        let init = mux.init_segment(Some(header));
        sink.append(&init)
            .and_then(|_| sink.sync())
            .map_err(|e| err(format!("cannot write the init segment of {name}: {e}")))?;
        Ok(Self {
            sink,
            name: name.to_string(),
            mux,
            opts,
            stats: RecordingStats {
                bytes: init.len() as u64,
                ..Default::default()
            },
            unsynced_ticks: 0,
            closed: None,
        })
    }

    /// Add one access unit; fragments are written as they complete.
    pub fn push(&mut self, au: &AccessUnit) -> Result<(), VideoError> {
        self.check_open()?;
        self.mux.push(au)?;
        while let Some(f) = self.mux.fragment() {
            self.write(&f)?;
        }
        Ok(())
    }

    /// Write the last fragment and sync. The file is complete either way; an error here
    /// means the last fragment (or the final sync) failed.
    pub fn finish(mut self) -> Result<RecordingStats, VideoError> {
        self.check_open()?;
        for f in self.mux.finish()? {
            self.write(&f)?;
        }
        if self.opts.sync != SyncRule::Never {
            self.sink
                .sync()
                .map_err(|e| err(format!("cannot sync {}: {e}", self.name)))?;
        }
        Ok(self.stats.clone())
    }

    /// What is in the file so far.
    pub fn stats(&self) -> &RecordingStats {
        &self.stats
    }

    /// Why the recording was closed, if it was.
    pub fn closed(&self) -> Option<&str> {
        self.closed.as_deref()
    }

    /// The sink.
    pub fn sink(&self) -> &S {
        &self.sink
    }

    fn check_open(&self) -> Result<(), VideoError> {
        match &self.closed {
            Some(why) => Err(err(format!("recording {} is closed: {why}", self.name))),
            None => Ok(()),
        }
    }

    fn write(&mut self, f: &Fragment) -> Result<(), VideoError> {
        let failed = |this: &mut Self, what: &str, e: std::io::Error| {
            let cut = this.sink.truncate(this.stats.bytes);
            let why = format!(
                "{what} fragment {} failed ({e}); the file is closed at {} bytes after {} \
                 complete fragments ({} frames){}",
                f.sequence,
                this.stats.bytes,
                this.stats.fragments,
                this.stats.frames,
                match cut {
                    Ok(()) => String::new(),
                    Err(c) => format!(
                        ", but cutting off the partial write failed too ({c}): recover() skips it"
                    ),
                }
            );
            this.closed = Some(why.clone());
            err(format!("recording {}: {why}", this.name))
        };
        if let Err(e) = self.sink.append(&f.bytes) {
            return Err(failed(self, "writing", e));
        }
        self.unsynced_ticks += f.duration;
        let sync = match self.opts.sync {
            SyncRule::EachFragment => true,
            SyncRule::Interval(t) => self.unsynced_ticks >= t,
            SyncRule::Never => false,
        };
        if sync {
            if let Err(e) = self.sink.sync() {
                return Err(failed(self, "syncing", e));
            }
            self.unsynced_ticks = 0;
        }
        self.stats.bytes += f.bytes.len() as u64;
        self.stats.fragments += 1;
        self.stats.frames += f.frames as u64;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_sizes_that_overflow_or_undercut_are_errors() {
        // size 1 with a 64-bit size of u64::MAX
        let mut b = Vec::new();
        b.extend_from_slice(&1u32.to_be_bytes());
        b.extend_from_slice(b"moov");
        b.extend_from_slice(&u64::MAX.to_be_bytes());
        assert!(children(&b).unwrap_err().to_string().contains("declares"));
        // size 4 (< header)
        let b = [0, 0, 0, 4, b'f', b'r', b'e', b'e'];
        assert!(children(&b).unwrap_err().to_string().contains("less than"));
        // size 0: to the end
        let b = [0, 0, 0, 0, b'f', b'r', b'e', b'e', 1, 2];
        assert_eq!(children(&b).unwrap()[0].body, &[1, 2]);
    }

    #[test]
    fn exp_golomb_and_emulation_prevention() {
        // 0x00 0x00 0x03 0x01 → RBSP 00 00 01
        let mut b = Bits::new(&[0x00, 0x00, 0x03, 0x01]);
        assert_eq!(b.u(24).unwrap(), 1);
        // ue: 1 → 0, 010 → 1, 011 → 2, 00100 → 3
        let mut b = Bits::new(&[0b1010_0110, 0b0100_0000]);
        assert_eq!(
            [
                b.ue().unwrap(),
                b.ue().unwrap(),
                b.ue().unwrap(),
                b.ue().unwrap()
            ],
            [0, 1, 2, 3]
        );
        let mut b = Bits::new(&[0, 0, 0, 0, 0]);
        assert!(b.ue().is_err());
    }
}
