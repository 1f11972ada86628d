//! What each fuzz target does with one input, and the properties it asserts (docs/fuzzing.md).
//!
//! One function per target of `fuzz/` (named as the target): the libFuzzer binary of
//! `fuzz/*/fuzz_targets/TARGET.rs` calls it on every generated input, and the replay test of
//! this crate (`tests/replay.rs`, run by `cargo test`) calls it on every committed input of
//! `fuzz/corpus/TARGET` and `fuzz/regressions/TARGET`. A property added here is therefore
//! checked by both. Each function must return for every input, never panic except on a broken
//! property (an `assert!` here), and says whether the input was *accepted*: parsed, read or
//! decoded, as the function's line says. The replay test counts accepted seeds (real files
//! must be accepted) and requires every crasher to be refused.
//!
//! The decoders run under the limits the program uses, or tighter ones where the fuzzer would
//! otherwise spend its time on large allocations.

use std::io::Cursor;
use std::path::{Component, Path};
use std::sync::OnceLock;

use fringecast_calib::import;
use fringecast_codec::{FrameHeader, Limits};
use fringecast_core::Calibration;
use fringecast_io::CaptureManifest;
use fringecast_rig::rigfile::RigFileSpec;
use fringecast_rig::RigFile;
use fringecast_stream::hub::{part_uri, segment_uri, HlsFile};
use fringecast_stream::protocol::{parse_au_header, ClientMessage};
use fringecast_stream::server::{bad_path, blocking_params, byte_range, valid_param};
use fringecast_video::fmp4::recover_from;
use fringecast_video::hls::{self, HlsEntry, HlsSource};
use fringecast_video::{
    nal, obu, AccessUnitSource, Fmp4File, Fmp4Limits, Fmp4Reader, Mp4Reader, RecordingHeader,
};

// ---- codec ----------------------------------------------------------------------------------

/// `codec_header`: the frame header / codec parameters JSON (`FrameHeader::from_json`); what is
/// accepted writes back and reads back. Accepted: it parsed.
pub fn codec_header(data: &[u8]) -> bool {
    let Ok(h) = FrameHeader::from_json(data, 64 << 10) else {
        return false;
    };
    let again = FrameHeader::from_json(&h.to_json(), 1 << 20);
    assert!(again.is_ok(), "{again:?}");
    true
}

/// The tight limits `codec_read` also reads under.
pub const TIGHT_LIMITS: Limits = Limits {
    max_pixels: 1 << 16,
    max_header_bytes: 4 << 10,
};

/// `codec_read`: PNG/JPEG frame bytes with their embedded header (`fringecast_codec::read`),
/// under the default limits and under [`TIGHT_LIMITS`], whose picture bound must hold.
/// Accepted: it decoded under the default limits.
pub fn codec_read(data: &[u8]) -> bool {
    let ok = fringecast_codec::read(data, &Limits::default()).is_ok();
    if let Ok((_, img)) = fringecast_codec::read(data, &TIGHT_LIMITS) {
        assert!((img.width as u64) * (img.height as u64) <= TIGHT_LIMITS.max_pixels);
    }
    ok
}

// ---- io -------------------------------------------------------------------------------------

/// `io_calibration`: calibration JSON (`rig.json`, `calibration.json`) parsed and validated as
/// `fringecast_io::read_calibration` does. Accepted: it parsed and is valid.
pub fn io_calibration(data: &[u8]) -> bool {
    serde_json::from_slice::<Calibration>(data).is_ok_and(|c| c.validate().is_ok())
}

/// `io_image`: captured images, PNG, BMP and TIFF bytes (`image::decode_any`), under a 4 Mi
/// sample limit. Accepted: it decoded.
pub fn io_image(data: &[u8]) -> bool {
    fringecast_io::image::decode_any(Path::new("fuzz.img"), data, 4 << 20).is_ok()
}

/// `io_manifest`: a `capture.json` manifest (at most 1 MiB), parsed and validated as
/// `CaptureFolder::open` does, then the image paths of a frame formed. Accepted: valid.
pub fn io_manifest(data: &[u8]) -> bool {
    if data.len() > 1 << 20 {
        return false;
    }
    let Ok(m) = serde_json::from_slice::<CaptureManifest>(data) else {
        return false;
    };
    if m.validate().is_err() {
        return false;
    }
    let _ = m.images_per_frame();
    true
}

/// `io_npy`: `H×W×3` float32 NPY bytes (`npy::decode_xyz`, what `npy::read_xyz` reads a file
/// with); `3·W·H` values come back. Accepted: it decoded.
pub fn io_npy(data: &[u8]) -> bool {
    let Ok((w, h, v)) = fringecast_io::npy::decode_xyz(data) else {
        return false;
    };
    assert_eq!(v.len(), w * h * 3);
    true
}

/// `io_ply`: PLY point clouds (`ply::decode_ply`); colours, when there are any, match the
/// points one for one. Accepted: it decoded.
pub fn io_ply(data: &[u8]) -> bool {
    let Ok((xyz, rgb)) = fringecast_io::ply::decode_ply(data) else {
        return false;
    };
    assert!(rgb.is_empty() || rgb.len() == xyz.len());
    true
}

// ---- calib ----------------------------------------------------------------------------------

/// `calib_opencv_yaml`: OpenCV FileStorage calibrations (YAML/XML text read in memory by
/// OpenCV). Accepted: a calibration came back.
pub fn calib_opencv_yaml(data: &[u8]) -> bool {
    std::str::from_utf8(data).is_ok_and(|t| fringecast_calib::from_opencv_yaml(t).is_ok())
}

/// `calib_text_matrix`: plain text matrices (`import::parse_text_matrix`) and what is built
/// from them (intrinsics, poses, the decomposition of a 3×4 projection matrix); a matrix holds
/// `rows·cols` values. Accepted: a matrix parsed.
pub fn calib_text_matrix(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let Ok(m) = import::parse_text_matrix("fuzz", text) else {
        return false;
    };
    assert_eq!(m.data.len(), m.rows * m.cols);
    let _ = import::intrinsics("fuzz", &m, None, (640, 480));
    let _ = import::pose("fuzz", &m);
    let _ = import::rotation("fuzz", &m);
    let _ = import::translation("fuzz", &m);
    let _ = import::decompose_projection("fuzz", &m);
    true
}

// ---- rig ------------------------------------------------------------------------------------

/// The calibration every `rig_file` input names as `rig.json` (fuzz/rig/rig.json), written into
/// the folder [`rig_file`] reads from.
pub const RIG_JSON: &[u8] = include_bytes!("../../../fuzz/rig/rig.json");

/// `rig_file`: rig files (`--rig rig.toml`, docs/rig-file.md), TOML (first byte even) or JSON
/// (odd) into `RigFileSpec`, then `RigFile::from_spec`'s validation as `RigFile::load` does,
/// in `folder`, which holds [`RIG_JSON`] as `rig.json`. Paths that leave the folder are
/// skipped (the fuzzer would otherwise read any file of the machine). Accepted: a valid rig.
pub fn rig_file(data: &[u8], folder: &Path) -> bool {
    let Some((&kind, rest)) = data.split_first() else {
        return false;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return false;
    };
    let spec = if kind % 2 == 0 {
        toml::from_str::<RigFileSpec>(text).ok()
    } else {
        serde_json::from_str::<RigFileSpec>(text).ok()
    };
    let Some(spec) = spec else {
        return false;
    };
    let inside = |p: &Path| p.components().all(|c| matches!(c, Component::Normal(_)));
    if !inside(&spec.calibration) || !spec.patterns.as_deref().is_none_or(inside) {
        return false;
    }
    RigFile::from_spec(spec, &folder.join("rig.toml"), folder).is_ok()
}

// ---- stream ---------------------------------------------------------------------------------

/// `stream_client`: what the server parses from clients: WebSocket text messages
/// (`ClientMessage`), binary access-unit headers, and the file names of `/app/FILE` requests.
/// Accepted: a client message parsed.
pub fn stream_client(data: &[u8]) -> bool {
    let _ = parse_au_header(data);
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let _ = fringecast_stream::web::file(&format!("app/{text}"));
    let _ = fringecast_stream::web::content_type(text);
    serde_json::from_str::<ClientMessage>(text).is_ok()
}

/// `stream_http`: what the server's own code parses from an HTTP request head (hyper parses the
/// rest): the path check before routing (`bad_path`), route parameters (`valid_param`), HLS file
/// names (`HlsFile::parse`; a parsed name's canonical spelling parses back to the same file),
/// the Low-Latency HLS query (`blocking_params`) and the `Range` header (`byte_range`, over a
/// length taken from the first 8 bytes; a range lies inside it). Accepted: an HLS file name.
pub fn stream_http(data: &[u8]) -> bool {
    let (len, rest) = match data.split_first_chunk::<8>() {
        Some((l, r)) => (u64::from_le_bytes(*l) >> (l[0] % 64), r),
        None => (0, data),
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return false;
    };
    let _ = bad_path(text);
    let _ = valid_param(text);
    let parsed = HlsFile::parse(text);
    if let Some(f) = parsed {
        let canonical = match f {
            HlsFile::Segment(n, format) => segment_uri(n, format),
            HlsFile::Part(n, k) => part_uri(n, k),
            HlsFile::Map(n) => format!("init_{n}.mp4"),
        };
        assert_eq!(HlsFile::parse(&canonical), Some(f), "{text:?}");
        assert!(text.len() >= canonical.len());
    }
    if let Ok(Some((_, part))) = blocking_params(Some(text)) {
        assert!(part.is_none() || text.contains("_HLS_part"));
    }
    if let Ok(Some((a, b))) = byte_range(Some(text), len) {
        assert!(a <= b && b < len, "range {a}-{b} of {len}");
    }
    parsed.is_some()
}

// ---- video ----------------------------------------------------------------------------------

/// `video_nal`: H.264 NAL parsing: Annex-B splitting, parameter sets, and (the first byte
/// giving where the record ends) an avcC record and the length-prefixed sample after it.
/// Accepted: the avcC record parsed.
pub fn video_nal(data: &[u8]) -> bool {
    for n in nal::split_annexb(data) {
        let _ = nal::nal_type(n);
    }
    let _ = nal::parameter_sets(data);
    let _ = nal::has_idr(data);
    let Some((&cut, rest)) = data.split_first() else {
        return false;
    };
    let (extradata, sample) = rest.split_at((cut as usize).min(rest.len()));
    let Ok(cfg) = nal::parse_avcc(extradata) else {
        return false;
    };
    let mut out = Vec::new();
    let _ = nal::avcc_to_annexb(sample, &cfg, true, &mut out);
    out.clear();
    let _ = nal::avcc_to_annexb(sample, &cfg, false, &mut out);
    true
}

/// `video_obu`: AV1 OBU parsing: splitting a temporal unit (the OBUs cover it exactly), the
/// sequence header's fields (`SequenceInfo::parse`, `codec_string`), and inserting a sequence
/// header before a key frame (`with_sequence_header`, also with the first byte's count of bytes
/// as the header). Accepted: a sequence header gave a codec string.
pub fn video_obu(data: &[u8]) -> bool {
    if let Ok(obus) = obu::split(data) {
        assert_eq!(
            obus.iter().map(|o| o.bytes.len()).sum::<usize>(),
            data.len()
        );
        for o in &obus {
            assert!(o.kind < 16 && o.payload.len() <= o.bytes.len());
            if o.kind == obu::OBU_SEQUENCE_HEADER {
                let _ = obu::SequenceInfo::parse(o.payload);
            }
        }
    }
    let accepted = obu::codec_string(data).is_ok();
    let _ = obu::SequenceInfo::parse(data);
    if let Ok(Some(seq)) = obu::sequence_header(data) {
        let mut out = Vec::new();
        if obu::with_sequence_header(data, seq, true, &mut out).is_ok() {
            assert!(out.len() >= data.len());
        }
    }
    if let Some(&first) = data.first() {
        let (seq, tu) = data.split_at((first as usize).min(data.len()));
        let mut out = Vec::new();
        if obu::with_sequence_header(tu, seq, true, &mut out).is_ok() {
            assert!(out.len() == tu.len() || out.len() == tu.len() + seq.len());
        }
    }
    accepted
}

/// `video_hls`: HLS media playlists read by `decode` (`hls::parse_playlist`), at most 64
/// entries. Accepted: it parsed.
pub fn video_hls(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let Ok(entries) = hls::parse_playlist(text, 64) else {
        return false;
    };
    assert!(entries.len() <= 64);
    true
}

/// `video_hls_media`: HLS media playlists with their init segment (`hls::parse_media_playlist`:
/// MPEG-TS, or fMP4 after `EXT-X-MAP`, Low-Latency HLS tags skipped): 1 to 64 entries of finite
/// duration, and no URI that leaves the playlist's folder. Accepted: it parsed *with* a map.
pub fn video_hls_media(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let Ok(p) = hls::parse_media_playlist(text, 64) else {
        return false;
    };
    assert!(!p.entries.is_empty() && p.entries.len() <= 64);
    let local = |u: &str| !u.contains("://") && !u.starts_with('/');
    for e in &p.entries {
        assert!(e.duration.is_finite() && e.duration >= 0.0);
        assert!(local(&e.uri));
    }
    p.map.as_deref().is_some_and(|m| {
        assert!(local(m));
        true
    })
}

/// `video_sidecar`: the frame-header sidecar JSON next to HLS playlists
/// (`hls::find_frame_header`). Accepted: a header was found.
pub fn video_sidecar(data: &[u8]) -> bool {
    hls::find_frame_header(data, 64 << 10).is_ok()
}

/// `video_recording_header`: the recording header (`RecordingHeader::from_json`, the JSON in
/// the MP4 metadata and the fMP4 init segment). Accepted: it parsed.
pub fn video_recording_header(data: &[u8]) -> bool {
    RecordingHeader::from_json(data, &Limits::default()).is_ok()
}

/// `video_mp4`: MP4 recordings through FFmpeg's demuxer (`Mp4Reader::open`, then up to 64 access
/// units), written to `scratch` first since the reader opens paths. Accepted: it opened.
pub fn video_mp4(data: &[u8], scratch: &Path) -> bool {
    if std::fs::write(scratch, data).is_err() {
        return false;
    }
    let Ok(mut r) = Mp4Reader::open(scratch, &Limits::default()) else {
        return false;
    };
    for _ in 0..64 {
        if !matches!(r.next_access_unit(), Ok(Some(_))) {
            break;
        }
    }
    true
}

/// `video_ts`: an MPEG-TS segment read by `decode` from an HLS playlist (`HlsSource`, FFmpeg's
/// demuxer), written to `folder/seg_0.ts` first since the source opens files. Accepted: an
/// access unit came out.
pub fn video_ts(data: &[u8], folder: &Path) -> bool {
    if std::fs::write(folder.join("seg_0.ts"), data).is_err() {
        return false;
    }
    let entries = [HlsEntry {
        sequence: 0,
        uri: "seg_0.ts".into(),
        duration: 1.0,
    }];
    let mut src = HlsSource::new(folder, &entries);
    let mut units = 0;
    while units < 64 && matches!(src.next_access_unit(), Ok(Some(_))) {
        units += 1;
    }
    units > 0
}

/// The limits `video_fmp4` reads under: the defaults' shape, with fragments and init segments
/// small enough for the fuzzer.
pub fn fmp4_limits() -> Fmp4Limits {
    Fmp4Limits {
        max_init_bytes: 64 << 10,
        max_fragment_bytes: 1 << 20,
        max_samples: 4096,
        max_depth: 16,
        header: Limits::default(),
    }
}

/// `video_fmp4`: fragmented MP4 recordings read by our own reader: the init segment
/// (`Fmp4Reader::parse`, `Fmp4File::from_reader`), its fragments (`read_fragments`, which
/// account for every byte after the init segment), and `recover_from` (the torn-file path of
/// `fringecast recover`: good and torn bytes add up to the file). Accepted: `Some(access units
/// recovered)` when the init segment was read.
pub fn video_fmp4(data: &[u8]) -> Option<usize> {
    let limits = fmp4_limits();
    let _ = Fmp4Reader::parse(data, &limits);
    let file = Fmp4File::from_reader(Cursor::new(data), "fuzz.mp4", &limits).ok()?;
    let init_end = file.good_bytes() as usize;
    assert!(init_end <= data.len());
    let mut out = Vec::new();
    if let Ok(infos) = file.reader().read_fragments(&data[init_end..], &mut out) {
        assert_eq!(
            infos.iter().map(|i| i.bytes).sum::<usize>(),
            data.len() - init_end
        );
        assert!(infos
            .iter()
            .all(|i| i.frames <= limits.max_samples as usize));
    }
    let r = recover_from(file).ok()?;
    assert_eq!(r.good_bytes + r.torn_tail_bytes, data.len() as u64);
    assert!(r.good_bytes as usize >= init_end);
    Some(r.access_units.len())
}

/// The four fixed, valid init segments `video_fmp4_fragment` reads fragments after (ours and
/// FFmpeg's, H.264 and HEVC: fuzz/video/inits/).
pub const FRAGMENT_INITS: [&[u8]; 4] = [
    include_bytes!("../../../fuzz/video/inits/rec_h264.mp4"),
    include_bytes!("../../../fuzz/video/inits/rec_hevc.mp4"),
    include_bytes!("../../../fuzz/video/inits/ffmpeg_h264.mp4"),
    include_bytes!("../../../fuzz/video/inits/ffmpeg_hevc.mp4"),
];

fn fragment_readers() -> &'static [Fmp4Reader] {
    static R: OnceLock<Vec<Fmp4Reader>> = OnceLock::new();
    R.get_or_init(|| {
        let limits = Fmp4Limits {
            max_fragment_bytes: 1 << 20,
            max_samples: 4096,
            ..Fmp4Limits::default()
        };
        FRAGMENT_INITS
            .iter()
            .map(|i| Fmp4Reader::parse(i, &limits).expect("a valid committed init segment"))
            .collect()
    })
}

/// `video_fmp4_fragment`: fMP4 fragments (`[styp] moof mdat`, back to back: recordings after
/// their init segment, fMP4 HLS segments, LL-HLS parts) through `Fmp4Reader::read_fragment(s)`
/// after one of [`FRAGMENT_INITS`] picked by the first byte, so that mutations reach the
/// fragment parser. A fragment read whole and then cut by its last byte is an error; fragments
/// read back to back account for every byte. Accepted: one fragment was read.
pub fn video_fmp4_fragment(data: &[u8]) -> bool {
    let Some((&pick, bytes)) = data.split_first() else {
        return false;
    };
    let readers = fragment_readers();
    let reader = &readers[pick as usize % readers.len()];
    let mut out = Vec::new();
    let mut accepted = false;
    if let Ok(info) = reader.read_fragment(bytes, &mut out) {
        assert!(info.bytes <= bytes.len());
        assert_eq!(info.frames, out.len());
        if info.bytes == bytes.len() {
            assert!(reader
                .read_fragment(&bytes[..bytes.len() - 1], &mut Vec::new())
                .is_err());
        }
        accepted = true;
    }
    out.clear();
    if let Ok(infos) = reader.read_fragments(bytes, &mut out) {
        assert_eq!(infos.iter().map(|i| i.bytes).sum::<usize>(), bytes.len());
    }
    accepted
}
