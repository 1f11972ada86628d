//! The fuzzers' inputs replayed in `cargo test` (docs/fuzzing.md): every file of the committed
//! corpora and crashers (`fuzz/corpus/TARGET`, `fuzz/regressions/TARGET`) through the same
//! calls as the fuzz target (fuzz/video/fuzz_targets), which must return (an error or a
//! value), never panic, and keep the properties the target asserts.

use std::io::Cursor;

use fringecast_codec::Limits;
use fringecast_video::fmp4::recover_from;
use fringecast_video::hls::{self, HlsEntry, HlsSource};
use fringecast_video::{
    nal, obu, AccessUnitSource, Fmp4File, Fmp4Limits, Fmp4Reader, Mp4Reader, RecordingHeader,
};

use fringecast_testkit::fuzz::{corpus, dir as fuzz_dir};

#[test]
fn nal_units() {
    for (_, data) in corpus("video_nal") {
        for n in nal::split_annexb(&data) {
            let _ = nal::nal_type(n);
        }
        let _ = nal::parameter_sets(&data);
        let _ = nal::has_idr(&data);
        if let Some((&cut, rest)) = data.split_first() {
            let cut = (cut as usize).min(rest.len());
            let (extradata, sample) = rest.split_at(cut);
            if let Ok(cfg) = nal::parse_avcc(extradata) {
                let mut out = Vec::new();
                let _ = nal::avcc_to_annexb(sample, &cfg, true, &mut out);
                out.clear();
                let _ = nal::avcc_to_annexb(sample, &cfg, false, &mut out);
            }
        }
    }
}

#[test]
fn playlists() {
    for (p, data) in corpus("video_hls") {
        if let Ok(text) = std::str::from_utf8(&data) {
            if let Ok(entries) = hls::parse_playlist(text, 64) {
                assert!(entries.len() <= 64, "{}", p.display());
            }
        }
    }
}

#[test]
fn media_playlists() {
    let mut with_map = 0;
    for (p, data) in corpus("video_hls_media") {
        let Ok(text) = std::str::from_utf8(&data) else {
            continue;
        };
        if let Ok(pl) = hls::parse_media_playlist(text, 64) {
            assert!(
                !pl.entries.is_empty() && pl.entries.len() <= 64,
                "{}",
                p.display()
            );
            for e in &pl.entries {
                assert!(
                    e.duration.is_finite() && e.duration >= 0.0,
                    "{}",
                    p.display()
                );
                assert!(!e.uri.contains("://") && !e.uri.starts_with('/'));
            }
            if let Some(m) = &pl.map {
                assert!(!m.contains("://") && !m.starts_with('/'));
                with_map += 1;
            }
        }
    }
    // the seeds include fMP4 playlists (FFmpeg's, Low-Latency HLS), which parse with their map
    assert!(with_map > 0);
    // and a known-bad one is refused
    let bad = "#EXTM3U\n#EXT-X-MAP:URI=\"../init.mp4\"\n#EXTINF:1,\nseg_0.m4s\n";
    assert!(hls::parse_media_playlist(bad, 64).is_err());
}

#[test]
fn sidecars() {
    for (_, data) in corpus("video_sidecar") {
        let _ = hls::find_frame_header(&data, 64 << 10);
    }
}

#[test]
fn recording_headers() {
    for (_, data) in corpus("video_recording_header") {
        let _ = RecordingHeader::from_json(&data, &Limits::default());
    }
}

#[test]
fn mp4_recordings_through_ffmpeg() {
    for (p, _) in corpus("video_mp4") {
        if let Ok(mut r) = Mp4Reader::open(&p, &Limits::default()) {
            for _ in 0..64 {
                match r.next_access_unit() {
                    Ok(Some(_)) => {}
                    _ => break,
                }
            }
        }
    }
}

#[test]
fn ts_segments_through_ffmpeg() {
    let tmp = tempfile::tempdir().unwrap();
    let entries = [HlsEntry {
        sequence: 0,
        uri: "seg_0.ts".into(),
        duration: 1.0,
    }];
    for (_, data) in corpus("video_ts") {
        std::fs::write(tmp.path().join("seg_0.ts"), &data).unwrap();
        let mut src = HlsSource::new(tmp.path(), &entries);
        for _ in 0..64 {
            match src.next_access_unit() {
                Ok(Some(_)) => {}
                _ => break,
            }
        }
    }
}

fn fmp4_limits() -> Fmp4Limits {
    Fmp4Limits {
        max_init_bytes: 64 << 10,
        max_fragment_bytes: 1 << 20,
        max_samples: 4096,
        max_depth: 16,
        header: Limits::default(),
    }
}

/// What `video_fmp4` does with one input; `Some(access units recovered)` when the init
/// segment was read.
fn fmp4_file(data: &[u8]) -> Option<usize> {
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

#[test]
fn fmp4_recordings() {
    let mut frames = 0;
    for (p, data) in corpus("video_fmp4") {
        if let Some(n) = fmp4_file(&data) {
            frames += n;
        } else {
            eprintln!("no init segment: {}", p.display());
        }
    }
    // the seeds include real recordings (ours and FFmpeg's), which give their frames
    assert!(frames > 0);
    // a recording cut inside its init segment is refused
    let rec = std::fs::read(fuzz_dir().join("video/inits/rec_h264.mp4")).unwrap();
    assert!(Fmp4Reader::parse(&rec[..rec.len() - 1], &fmp4_limits()).is_err());
    assert!(fmp4_file(&rec[..rec.len() - 1]).is_none());
}

#[test]
fn fmp4_fragments() {
    let readers: Vec<Fmp4Reader> = ["rec_h264", "rec_hevc", "ffmpeg_h264", "ffmpeg_hevc"]
        .iter()
        .map(|n| {
            let init = std::fs::read(fuzz_dir().join(format!("video/inits/{n}.mp4"))).unwrap();
            Fmp4Reader::parse(
                &init,
                &Fmp4Limits {
                    max_fragment_bytes: 1 << 20,
                    max_samples: 4096,
                    ..Fmp4Limits::default()
                },
            )
            .unwrap()
        })
        .collect();
    let mut read = 0;
    for (p, data) in corpus("video_fmp4_fragment") {
        let Some((&pick, bytes)) = data.split_first() else {
            continue;
        };
        let reader = &readers[pick as usize % readers.len()];
        let mut out = Vec::new();
        if let Ok(info) = reader.read_fragment(bytes, &mut out) {
            assert!(info.bytes <= bytes.len(), "{}", p.display());
            assert_eq!(info.frames, out.len(), "{}", p.display());
            read += 1;
            // a fragment that ends with its mdat, cut by one byte, is an error
            if info.bytes == bytes.len() {
                assert!(reader
                    .read_fragment(&bytes[..bytes.len() - 1], &mut Vec::new())
                    .is_err());
            }
        }
        out.clear();
        if let Ok(infos) = reader.read_fragments(bytes, &mut out) {
            assert_eq!(infos.iter().map(|i| i.bytes).sum::<usize>(), bytes.len());
        }
    }
    assert!(read > 0);
}

#[test]
fn av1_obus() {
    let mut sequence_headers = 0;
    for (p, data) in corpus("video_obu") {
        if let Ok(obus) = obu::split(&data) {
            assert_eq!(
                obus.iter().map(|o| o.bytes.len()).sum::<usize>(),
                data.len(),
                "{}",
                p.display()
            );
            for o in &obus {
                assert!(o.kind < 16 && o.payload.len() <= o.bytes.len());
                if o.kind == obu::OBU_SEQUENCE_HEADER {
                    let _ = obu::SequenceInfo::parse(o.payload);
                }
            }
        }
        if obu::codec_string(&data).is_ok() {
            sequence_headers += 1;
        }
        let _ = obu::SequenceInfo::parse(&data);
        if let Ok(Some(seq)) = obu::sequence_header(&data) {
            let mut out = Vec::new();
            if obu::with_sequence_header(&data, seq, true, &mut out).is_ok() {
                assert!(out.len() >= data.len());
            }
        }
        if let Some(&first) = data.first() {
            let cut = (first as usize).min(data.len());
            let (seq, tu) = data.split_at(cut);
            let mut out = Vec::new();
            if obu::with_sequence_header(tu, seq, true, &mut out).is_ok() {
                assert!(out.len() == tu.len() || out.len() == tu.len() + seq.len());
            }
        }
    }
    // SVT-AV1's key frames carry a sequence header
    assert!(sequence_headers > 0);
    // the forbidden bit is refused
    assert!(obu::split(&[0x80, 0]).is_err());
}
