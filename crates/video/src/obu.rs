//! AV1 open bitstream units (OBUs) in the low-overhead format (every OBU with its size field),
//! as libsvtav1 writes them and WebCodecs and dav1d read them.

use crate::error::VideoError;

/// OBU type of a sequence header.
pub const OBU_SEQUENCE_HEADER: u8 = 1;
/// OBU type of a temporal delimiter.
pub const OBU_TEMPORAL_DELIMITER: u8 = 2;
/// OBU type of a frame header.
pub const OBU_FRAME_HEADER: u8 = 3;
/// OBU type of a frame (frame header and tile group).
pub const OBU_FRAME: u8 = 6;

/// The temporal delimiter OBU (type 2, with its size field: 0) that starts every temporal unit.
pub const TEMPORAL_DELIMITER: [u8; 2] = [0x12, 0x00];

/// One OBU of a temporal unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Obu<'a> {
    /// `obu_type` (4 bits).
    pub kind: u8,
    /// The whole OBU, header and size field included.
    pub bytes: &'a [u8],
    /// The payload (after the header, extension and size field).
    pub payload: &'a [u8],
}

fn leb128(data: &[u8], at: &mut usize) -> Result<u64, VideoError> {
    let mut v = 0u64;
    for i in 0..8 {
        let b = *data.get(*at).ok_or_else(|| {
            VideoError::Video("AV1: an OBU size field runs past the end of the data".into())
        })?;
        *at += 1;
        v |= u64::from(b & 0x7f) << (7 * i);
        if b & 0x80 == 0 {
            return Ok(v);
        }
    }
    Err(VideoError::Video(
        "AV1: an OBU size field longer than 8 bytes".into(),
    ))
}

/// Split a temporal unit (low-overhead format) into its OBUs. Errors: a forbidden bit set, an
/// OBU without its size field (except a last one, which runs to the end), sizes past the end.
pub fn split(data: &[u8]) -> Result<Vec<Obu<'_>>, VideoError> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < data.len() {
        let start = at;
        let h = data[at];
        at += 1;
        if h & 0x80 != 0 {
            return Err(VideoError::Video(format!(
                "AV1: the OBU at byte {start} has its forbidden bit set (not an AV1 OBU stream)"
            )));
        }
        let kind = (h >> 3) & 0x0f;
        if h & 0x04 != 0 {
            at += 1;
        }
        let size = if h & 0x02 != 0 {
            leb128(data, &mut at)? as usize
        } else {
            data.len().saturating_sub(at)
        };
        let end = at
            .checked_add(size)
            .filter(|&e| e <= data.len())
            .ok_or_else(|| {
                VideoError::Video(format!(
                    "AV1: the OBU at byte {start} claims {size} bytes, past the end ({})",
                    data.len()
                ))
            })?;
        out.push(Obu {
            kind,
            bytes: &data[start..end],
            payload: &data[at..end],
        });
        at = end;
    }
    Ok(out)
}

/// The sequence header OBU of a temporal unit, if it has one.
pub fn sequence_header(data: &[u8]) -> Result<Option<&[u8]>, VideoError> {
    Ok(split(data)?
        .into_iter()
        .find(|o| o.kind == OBU_SEQUENCE_HEADER)
        .map(|o| o.bytes))
}

/// A temporal unit into `out`: on key frames without their own sequence header,
/// `sequence_header` goes after the temporal delimiter (or first when there is none).
pub fn with_sequence_header(
    data: &[u8],
    sequence_header: &[u8],
    key: bool,
    out: &mut Vec<u8>,
) -> Result<(), VideoError> {
    out.clear();
    let obus = split(data)?;
    if !key || obus.iter().any(|o| o.kind == OBU_SEQUENCE_HEADER) {
        out.extend_from_slice(data);
        return Ok(());
    }
    let mut inserted = false;
    for o in &obus {
        if !inserted && o.kind != OBU_TEMPORAL_DELIMITER {
            out.extend_from_slice(sequence_header);
            inserted = true;
        }
        out.extend_from_slice(o.bytes);
    }
    Ok(())
}

/// AV1's codec string (`av01.P.LLT.DD`, as WebCodecs and MP4 `CODECS` take it) from a
/// sequence header OBU: profile, the first operating point's level and tier, bit depth.
pub fn codec_string(sequence_header_obu: &[u8]) -> Result<String, VideoError> {
    let obus = split(sequence_header_obu)?;
    let o = obus
        .iter()
        .find(|o| o.kind == OBU_SEQUENCE_HEADER)
        .ok_or_else(|| VideoError::Video("AV1: no sequence header OBU".into()))?;
    let info = SequenceInfo::parse(o.payload)?;
    Ok(format!(
        "av01.{}.{:02}{}.{:02}",
        info.profile,
        info.level,
        if info.tier { 'H' } else { 'M' },
        info.bit_depth
    ))
}

/// What a sequence header says about the stream (the fields codec strings and `av1C` need).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SequenceInfo {
    pub profile: u8,
    /// `seq_level_idx` of operating point 0.
    pub level: u8,
    /// `seq_tier` of operating point 0 (high tier).
    pub tier: bool,
    pub bit_depth: u8,
    pub monochrome: bool,
    pub subsampling_x: bool,
    pub subsampling_y: bool,
    pub chroma_sample_position: u8,
    /// `reduced_still_picture_header` (a still picture: frame headers start elsewhere).
    pub reduced_still_picture_header: bool,
    /// `max_frame_width_minus_1 + 1`, `max_frame_height_minus_1 + 1`.
    pub max_width: u32,
    pub max_height: u32,
}

/// The sequence header OBU of `obus` (one or more OBUs) and what it says.
fn find_sequence_header(obus: &[u8]) -> Result<(Obu<'_>, SequenceInfo), VideoError> {
    let o = split(obus)?
        .into_iter()
        .find(|o| o.kind == OBU_SEQUENCE_HEADER)
        .ok_or_else(|| VideoError::Video("AV1: no sequence header OBU (type 1)".into()))?;
    Ok((o, SequenceInfo::parse(o.payload)?))
}

/// The `AV1CodecConfigurationRecord` (the `av1C` box's body, AV1-ISOBMFF 2.3) of a sequence
/// header OBU: marker 1 and version 1, `seq_profile`, `seq_level_idx_0`, `seq_tier_0`,
/// `high_bitdepth`, `twelve_bit`, `monochrome`, `chroma_subsampling_x/y`,
/// `chroma_sample_position`, no initial presentation delay, then the OBU itself as
/// `configOBUs`.
pub fn av1c(sequence_header_obu: &[u8]) -> Result<Vec<u8>, VideoError> {
    let (o, i) = find_sequence_header(sequence_header_obu)?;
    let mut out = vec![
        0x81,
        (i.profile << 5) | (i.level & 0x1f),
        ((i.tier as u8) << 7)
            | (((i.bit_depth > 8) as u8) << 6)
            | (((i.bit_depth == 12) as u8) << 5)
            | ((i.monochrome as u8) << 4)
            | ((i.subsampling_x as u8) << 3)
            | ((i.subsampling_y as u8) << 2)
            | (i.chroma_sample_position & 3),
        0,
    ];
    out.extend_from_slice(o.bytes);
    Ok(out)
}

/// What an `av1C` record holds: its fields (as a [`SequenceInfo`] read from the
/// `configOBUs`' sequence header, checked against the fixed fields) and that sequence header
/// OBU. Errors: a wrong marker/version, a record shorter than 4 bytes, no sequence header in
/// `configOBUs`, fixed fields that disagree with it.
pub fn parse_av1c(record: &[u8]) -> Result<(SequenceInfo, Vec<u8>), VideoError> {
    let bad = |m: String| VideoError::Video(format!("malformed av1C: {m}"));
    if record.len() < 4 {
        return Err(bad(format!(
            "{} bytes, expected at least 4 and a sequence header OBU",
            record.len()
        )));
    }
    if record[0] != 0x81 {
        return Err(bad(format!(
            "marker/version byte {:#04x}, expected 0x81 (marker 1, version 1)",
            record[0]
        )));
    }
    let (o, i) = find_sequence_header(&record[4..]).map_err(|e| bad(e.to_string()))?;
    let want = av1c(o.bytes)?;
    if want[1..3] != record[1..3] {
        return Err(bad(format!(
            "profile/level/tier/bit depth/chroma bytes {:02x}{:02x} disagree with its sequence \
             header ({:02x}{:02x})",
            record[1], record[2], want[1], want[2]
        )));
    }
    Ok((i, o.bytes.to_vec()))
}

/// Whether the frame (header) OBU payload starts a key frame (`frame_type` KEY_FRAME, not a
/// `show_existing_frame`), given the sequence's `reduced_still_picture_header`.
pub fn is_key_frame(frame_header_payload: &[u8], reduced_still_picture_header: bool) -> bool {
    if reduced_still_picture_header {
        return true;
    }
    // show_existing_frame f(1) = 0, frame_type f(2) = 0 (KEY_FRAME)
    frame_header_payload.first().is_some_and(|b| b & 0xe0 == 0)
}

struct Bits<'a> {
    data: &'a [u8],
    at: usize,
}

impl Bits<'_> {
    fn bit(&mut self) -> Result<bool, VideoError> {
        let b = self
            .data
            .get(self.at / 8)
            .ok_or_else(|| VideoError::Video("AV1: the sequence header ends early".into()))?;
        let v = (b >> (7 - self.at % 8)) & 1 == 1;
        self.at += 1;
        Ok(v)
    }
    fn bits(&mut self, n: u32) -> Result<u32, VideoError> {
        let mut v = 0;
        for _ in 0..n {
            v = (v << 1) | self.bit()? as u32;
        }
        Ok(v)
    }
    fn uvlc(&mut self) -> Result<u32, VideoError> {
        let mut zeros = 0;
        while !self.bit()? {
            zeros += 1;
            if zeros >= 32 {
                return Err(VideoError::Video("AV1: a uvlc longer than 32 bits".into()));
            }
        }
        Ok(self.bits(zeros)? + ((1u64 << zeros) - 1) as u32)
    }
}

impl SequenceInfo {
    /// Parse a sequence header OBU's payload (AV1 spec 5.5).
    pub fn parse(payload: &[u8]) -> Result<Self, VideoError> {
        let mut r = Bits {
            data: payload,
            at: 0,
        };
        let profile = r.bits(3)? as u8;
        let _still = r.bit()?;
        let reduced = r.bit()?;
        let (level, tier);
        let mut decoder_model_info = false;
        let mut buffer_delay_len = 0;
        if reduced {
            level = r.bits(5)? as u8;
            tier = false;
        } else {
            let timing_info = r.bit()?;
            if timing_info {
                r.bits(32)?;
                r.bits(32)?;
                if r.bit()? {
                    r.uvlc()?;
                }
                decoder_model_info = r.bit()?;
                if decoder_model_info {
                    buffer_delay_len = r.bits(5)? + 1;
                    r.bits(32)?;
                    r.bits(5)?;
                    r.bits(5)?;
                }
            }
            let initial_display_delay = r.bit()?;
            let count = r.bits(5)? + 1;
            let (mut l0, mut t0) = (0u8, false);
            for i in 0..count {
                r.bits(12)?;
                let l = r.bits(5)? as u8;
                let t = if l > 7 { r.bit()? } else { false };
                if decoder_model_info && r.bit()? {
                    r.bits(buffer_delay_len)?;
                    r.bits(buffer_delay_len)?;
                    r.bit()?;
                }
                if initial_display_delay && r.bit()? {
                    r.bits(4)?;
                }
                if i == 0 {
                    (l0, t0) = (l, t);
                }
            }
            level = l0;
            tier = t0;
        }
        let fw = r.bits(4)? + 1;
        let fh = r.bits(4)? + 1;
        let max_width = r.bits(fw)? + 1;
        let max_height = r.bits(fh)? + 1;
        let frame_id = if reduced { false } else { r.bit()? };
        if frame_id {
            r.bits(4)?;
            r.bits(3)?;
        }
        r.bit()?; // use_128x128_superblock
        r.bit()?; // enable_filter_intra
        r.bit()?; // enable_intra_edge_filter
        let mut order_hint = false;
        if !reduced {
            r.bit()?; // interintra compound
            r.bit()?; // masked compound
            r.bit()?; // warped motion
            r.bit()?; // dual filter
            order_hint = r.bit()?;
            if order_hint {
                r.bit()?; // jnt_comp
                r.bit()?; // ref_frame_mvs
            }
            let choose_sct = r.bit()?;
            let force_sct = if choose_sct { 2 } else { r.bits(1)? };
            if force_sct > 0 {
                let choose_imv = r.bit()?;
                if !choose_imv {
                    r.bit()?;
                }
            }
            if order_hint {
                r.bits(3)?;
            }
        }
        r.bit()?; // enable_superres
        r.bit()?; // enable_cdef
        r.bit()?; // enable_restoration
                  // color_config
        let high = r.bit()?;
        let bit_depth = if profile == 2 && high {
            if r.bit()? {
                12
            } else {
                10
            }
        } else if high {
            10
        } else {
            8
        };
        let monochrome = if profile == 1 { false } else { r.bit()? };
        let described = r.bit()?;
        let (mut cp, mut tc, mut mc) = (2, 2, 2);
        if described {
            cp = r.bits(8)?;
            tc = r.bits(8)?;
            mc = r.bits(8)?;
        }
        let (mut sx, mut sy, mut csp) = (true, true, 0u8);
        if monochrome {
            r.bit()?;
        } else if cp == 1 && tc == 13 && mc == 0 {
            sx = false;
            sy = false;
        } else {
            r.bit()?; // color_range
            match profile {
                0 => {}
                1 => {
                    sx = false;
                    sy = false;
                }
                _ => {
                    if bit_depth == 12 {
                        sx = r.bit()?;
                        sy = if sx { r.bit()? } else { false };
                    } else {
                        sx = true;
                        sy = false;
                    }
                }
            }
            if sx && sy {
                csp = r.bits(2)? as u8;
            }
        }
        let _ = order_hint;
        Ok(Self {
            profile,
            level,
            tier,
            bit_depth,
            monochrome,
            subsampling_x: sx,
            subsampling_y: sy,
            chroma_sample_position: csp,
            reduced_still_picture_header: reduced,
            max_width,
            max_height,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_past_the_end_and_forbidden_bits_are_refused() {
        // a sequence-header OBU (type 1, has_size) that claims 5 bytes but has 2
        let e = split(&[0x0a, 0x05, 0x00, 0x00]).unwrap_err().to_string();
        assert!(e.contains("past the end"), "{e}");
        let e = split(&[0x80]).unwrap_err().to_string();
        assert!(e.contains("forbidden"), "{e}");
    }

    #[test]
    fn the_sequence_header_goes_after_the_temporal_delimiter_of_a_key_frame() {
        let td = [0x12, 0x00];
        let sh = [0x0a, 0x01, 0xaa];
        let frame = [0x32, 0x02, 0x01, 0x02];
        let tu: Vec<u8> = [&td[..], &frame[..]].concat();
        let mut out = Vec::new();
        with_sequence_header(&tu, &sh, true, &mut out).unwrap();
        assert_eq!(out, [&td[..], &sh[..], &frame[..]].concat());
        with_sequence_header(&tu, &sh, false, &mut out).unwrap();
        assert_eq!(out, tu);
        let kinds: Vec<u8> = split(&[&td[..], &sh[..], &frame[..]].concat())
            .unwrap()
            .iter()
            .map(|o| o.kind)
            .collect();
        assert_eq!(kinds, [2, 1, 6]);
    }
}
