//! H.264 NAL-unit helpers: Annex-B splitting, parameter sets, AVCC (MP4) → Annex-B.

use crate::error::VideoError;

/// NAL unit types used here.
pub const NAL_SLICE: u8 = 1;
pub const NAL_IDR: u8 = 5;
pub const NAL_SEI: u8 = 6;
pub const NAL_SPS: u8 = 7;
pub const NAL_PPS: u8 = 8;
pub const NAL_AUD: u8 = 9;

/// An access-unit delimiter NAL (primary_pic_type 7: any slice type), with its start code.
pub const AUD: [u8; 6] = [0, 0, 0, 1, 0x09, 0xf0];

/// The NAL units of an Annex-B byte stream (payloads without start codes; trailing zero bytes
/// of a unit, which belong to the next start code, are dropped).
pub fn split_annexb(data: &[u8]) -> Vec<&[u8]> {
    let mut starts = Vec::new(); // index of the first payload byte after each start code
    let mut i = 0;
    while i + 3 <= data.len() {
        if data[i] == 0 && data[i + 1] == 0 && data[i + 2] == 1 {
            starts.push(i + 3);
            i += 3;
        } else {
            i += 1;
        }
    }
    let mut out = Vec::with_capacity(starts.len());
    for (k, &s) in starts.iter().enumerate() {
        let mut e = if k + 1 < starts.len() {
            starts[k + 1] - 3
        } else {
            data.len()
        };
        while e > s && data[e - 1] == 0 {
            e -= 1;
        }
        if e > s {
            out.push(&data[s..e]);
        }
    }
    out
}

/// The type (low 5 bits of the first byte) of a NAL unit.
pub fn nal_type(nal: &[u8]) -> u8 {
    nal.first().map_or(0, |b| b & 0x1f)
}

/// The SPS and PPS units of an Annex-B stream, re-emitted with 4-byte start codes.
pub fn parameter_sets(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for n in split_annexb(data) {
        if matches!(nal_type(n), NAL_SPS | NAL_PPS) {
            out.extend_from_slice(&[0, 0, 0, 1]);
            out.extend_from_slice(n);
        }
    }
    out
}

/// Whether an Annex-B access unit holds an IDR slice.
pub fn has_idr(data: &[u8]) -> bool {
    split_annexb(data).iter().any(|n| nal_type(n) == NAL_IDR)
}

/// The `avcC` record of an MP4 track: NAL length size and the SPS/PPS as Annex-B.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AvcConfig {
    /// Bytes of each NAL length prefix in the samples (1, 2 or 4).
    pub length_size: usize,
    /// SPS and PPS with start codes.
    pub parameter_sets: Vec<u8>,
}

/// Parse an `AVCDecoderConfigurationRecord` (or accept Annex-B extradata as it is).
pub fn parse_avcc(extradata: &[u8]) -> Result<AvcConfig, VideoError> {
    let bad = |m: &str| VideoError::Video(format!("malformed avcC record: {m}"));
    if extradata.starts_with(&[0, 0, 1]) || extradata.starts_with(&[0, 0, 0, 1]) {
        return Ok(AvcConfig {
            length_size: 0,
            parameter_sets: parameter_sets(extradata),
        });
    }
    if extradata.len() < 7 || extradata[0] != 1 {
        return Err(bad("shorter than 7 bytes or version ≠ 1"));
    }
    let length_size = (extradata[4] & 3) as usize + 1;
    if length_size == 3 {
        return Err(bad("NAL length size 3"));
    }
    let mut ps = Vec::new();
    let mut at = 5;
    for mask in [0x1fu8, 0xff] {
        let count = *extradata.get(at).ok_or_else(|| bad("truncated"))? & mask;
        at += 1;
        for _ in 0..count {
            let len = u16::from_be_bytes([
                *extradata.get(at).ok_or_else(|| bad("truncated"))?,
                *extradata.get(at + 1).ok_or_else(|| bad("truncated"))?,
            ]) as usize;
            at += 2;
            let unit = extradata
                .get(at..at + len)
                .ok_or_else(|| bad("truncated parameter set"))?;
            ps.extend_from_slice(&[0, 0, 0, 1]);
            ps.extend_from_slice(unit);
            at += len;
        }
    }
    Ok(AvcConfig {
        length_size,
        parameter_sets: ps,
    })
}

/// Convert one MP4 sample (length-prefixed NAL units) into an Annex-B access unit: an AUD,
/// then (on key frames, when the sample lacks them) the parameter sets, then the sample's NAL
/// units except AUDs.
pub fn avcc_to_annexb(
    sample: &[u8],
    cfg: &AvcConfig,
    key: bool,
    out: &mut Vec<u8>,
) -> Result<(), VideoError> {
    out.clear();
    out.extend_from_slice(&AUD);
    if cfg.length_size == 0 {
        // Already Annex-B.
        let nals = split_annexb(sample);
        push_units(&nals, cfg, key, out);
        return Ok(());
    }
    let mut nals = Vec::new();
    let mut at = 0;
    while at < sample.len() {
        let ls = cfg.length_size;
        let head = sample.get(at..at + ls).ok_or_else(|| {
            VideoError::Video(format!(
                "truncated MP4 sample: a NAL length field at byte {at} of {}",
                sample.len()
            ))
        })?;
        let len = head.iter().fold(0usize, |a, &b| (a << 8) | b as usize);
        at += ls;
        let unit = sample.get(at..at + len).ok_or_else(|| {
            VideoError::Video(format!(
                "truncated MP4 sample: a {len}-byte NAL unit at byte {at} of {}",
                sample.len()
            ))
        })?;
        if !unit.is_empty() {
            nals.push(unit);
        }
        at += len;
    }
    push_units(&nals, cfg, key, out);
    Ok(())
}

fn push_units(nals: &[&[u8]], cfg: &AvcConfig, key: bool, out: &mut Vec<u8>) {
    let has_ps = nals.iter().any(|n| nal_type(n) == NAL_SPS);
    if key && !has_ps {
        out.extend_from_slice(&cfg.parameter_sets);
    }
    for n in nals.iter().filter(|n| nal_type(n) != NAL_AUD) {
        out.extend_from_slice(&[0, 0, 0, 1]);
        out.extend_from_slice(n);
    }
}

/// The type (bits 1–6 of the first byte) of an HEVC NAL unit.
fn hevc_type(nal: &[u8]) -> u8 {
    nal.first().map_or(0, |b| (b >> 1) & 0x3f)
}

/// The VPS, SPS and PPS units (types 32–34) of an Annex-B HEVC stream, re-emitted with
/// 4-byte start codes (x265's global header also holds an SEI, left out).
pub fn hevc_parameter_sets(data: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for n in split_annexb(data) {
        if (32..=34).contains(&hevc_type(n)) {
            out.extend_from_slice(&[0, 0, 0, 1]);
            out.extend_from_slice(n);
        }
    }
    out
}

/// An HEVC access-unit delimiter (type 35, `pic_type` 2: I, P or B slices), with its start code.
pub const HEVC_AUD: [u8; 7] = [0, 0, 0, 1, 0x46, 0x01, 0x50];

/// An HEVC access unit (Annex-B) into `out` with 4-byte start codes: an AUD first (its own,
/// or [`HEVC_AUD`]), then on key frames `parameter_sets` unless the unit has its own SPS, then
/// the other NAL units in order.
pub fn hevc_with_parameter_sets(data: &[u8], parameter_sets: &[u8], key: bool, out: &mut Vec<u8>) {
    out.clear();
    let nals = split_annexb(data);
    let has_sps = nals.iter().any(|n| hevc_type(n) == 33);
    let mut rest = nals.as_slice();
    if let Some((first, tail)) = nals.split_first() {
        if hevc_type(first) == 35 {
            out.extend_from_slice(&[0, 0, 0, 1]);
            out.extend_from_slice(first);
            rest = tail;
        }
    }
    if out.is_empty() {
        out.extend_from_slice(&HEVC_AUD);
    }
    if key && !has_sps {
        out.extend_from_slice(parameter_sets);
    }
    for n in rest {
        out.extend_from_slice(&[0, 0, 0, 1]);
        out.extend_from_slice(n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_and_parameter_sets() {
        let s = [
            0, 0, 0, 1, 0x67, 1, 2, 0, 0, 1, 0x68, 3, 0, 0, 0, 1, 0x65, 9, 9, 0,
        ];
        let n = split_annexb(&s);
        assert_eq!(n, vec![&[0x67, 1, 2][..], &[0x68, 3], &[0x65, 9, 9]]);
        assert_eq!(
            parameter_sets(&s),
            vec![0, 0, 0, 1, 0x67, 1, 2, 0, 0, 0, 1, 0x68, 3]
        );
        assert!(has_idr(&s));
    }

    #[test]
    fn avcc_round_trip() {
        let avcc = [1, 0x64, 0, 0x1e, 0xff, 0xe1, 0, 2, 0x67, 7, 1, 0, 1, 0x68];
        let cfg = parse_avcc(&avcc).expect("valid");
        assert_eq!(cfg.length_size, 4);
        let sample = [0, 0, 0, 2, 0x65, 5, 0, 0, 0, 1, 0x06];
        let mut out = Vec::new();
        avcc_to_annexb(&sample, &cfg, true, &mut out).expect("valid");
        let n = split_annexb(&out);
        assert_eq!(
            n.iter().map(|n| nal_type(n)).collect::<Vec<_>>(),
            [9, 7, 8, 5, 6]
        );
        assert!(avcc_to_annexb(&sample[..5], &cfg, true, &mut out).is_err());
        assert!(parse_avcc(&avcc[..9]).is_err());
    }
}
