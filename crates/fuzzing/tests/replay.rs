//! The fuzzers' committed inputs replayed in `cargo test` (docs/fuzzing.md): every file of
//! `fuzz/corpus/TARGET` and `fuzz/regressions/TARGET` goes through the target's own function
//! (`fringecast_fuzzing::TARGET`, what the libFuzzer binary runs), without instrumentation. It
//! must return and keep the properties the function asserts; the real files among the seeds
//! must be accepted, and every crasher a fuzzer found must now be refused.

use std::path::{Path, PathBuf};

use fringecast_fuzzing as f;
use fringecast_testkit::fuzz::{corpus, dir as fuzz_dir};

/// Replays `target`'s committed inputs through `check`: how many were accepted. Every input
/// under `fuzz/regressions/` (a crasher) must be refused.
fn replay(target: &str, mut check: impl FnMut(&[u8]) -> bool) -> usize {
    let mut accepted = 0;
    for (p, data) in corpus(target) {
        let ok = check(&data);
        assert!(
            !(ok && is_crasher(&p)),
            "{}: a crasher the fuzzer found is accepted",
            p.display()
        );
        accepted += usize::from(ok);
    }
    accepted
}

fn is_crasher(p: &Path) -> bool {
    p.components().any(|c| c.as_os_str() == "regressions")
}

fn crashers(target: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(fuzz_dir().join("regressions").join(target))
        .map(|rd| {
            rd.map(|e| e.expect("a readable fuzz folder").path())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn every_target_has_a_committed_corpus_and_a_function() {
    // the targets of fuzz/*/Cargo.toml, each replayed below
    let mut targets = Vec::new();
    for crate_dir in ["codec", "io", "calib", "rig", "stream", "video"] {
        let toml = std::fs::read_to_string(fuzz_dir().join(crate_dir).join("Cargo.toml")).unwrap();
        for line in toml.lines() {
            if let Some(name) = line
                .strip_prefix("name = \"")
                .and_then(|l| l.strip_suffix('"'))
            {
                if !name.starts_with("fringecast") {
                    targets.push(name.to_string());
                }
            }
        }
    }
    let replayed = include_str!("replay.rs");
    assert_eq!(targets.len(), 22, "{targets:?}");
    for t in &targets {
        assert!(!corpus(t).is_empty(), "no corpus for {t}");
        let body = std::fs::read_to_string(
            fuzz_dir()
                .join(t.split('_').next().unwrap())
                .join(format!("fuzz_targets/{t}.rs")),
        )
        .unwrap();
        assert!(
            body.contains(&format!("fringecast_fuzzing::{t}(")),
            "fuzz target {t} does not call fringecast_fuzzing::{t}"
        );
        assert!(
            replayed.contains(&format!("replay(\"{t}\"")),
            "{t} is not replayed"
        );
    }
}

#[test]
fn codec() {
    // the seeds include real frames and headers, which decode
    assert!(replay("codec_read", f::codec_read) > 0);
    assert!(replay("codec_header", f::codec_header) > 0);
}

#[test]
fn io() {
    assert!(replay("io_calibration", f::io_calibration) > 0);
    assert!(replay("io_image", f::io_image) > 0);
    assert!(replay("io_manifest", f::io_manifest) > 0);
    assert!(replay("io_npy", f::io_npy) > 0);
    assert!(replay("io_ply", f::io_ply) > 0);
    // npyz's exponential header parse (46 s on 200 bytes) is refused before npyz sees it
    assert!(!crashers("io_npy").is_empty());
}

#[test]
fn calib() {
    assert!(replay("calib_text_matrix", f::calib_text_matrix) > 0);
    assert!(fringecast_calib::import::parse_text_matrix("fuzz", "1 2 3\n4 5\n").is_err());
    // the seeds include OpenCV's own stereo calibration files, YAML and XML
    assert!(replay("calib_opencv_yaml", f::calib_opencv_yaml) > 0);
    // the inputs on which OpenCV 4.6's reader looped forever or crashed are refused before
    // OpenCV sees them, with that reason
    let hangs = crashers("calib_opencv_yaml");
    assert!(hangs.len() >= 10);
    for p in hangs {
        let text = std::fs::read_to_string(&p).unwrap();
        let err = fringecast_calib::from_opencv_yaml(&text)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("(OpenCV FileStorage"),
            "{}: {err}",
            p.display()
        );
    }
    assert!(fringecast_calib::from_opencv_yaml("%YAML:1.0\n---\nK1: [1, 2\n").is_err());
}

#[test]
fn rig() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("rig.json"), f::RIG_JSON).unwrap();
    // the seeds include the emulated rig of the tests, which is valid
    assert!(replay("rig_file", |b| f::rig_file(b, d.path())) > 0);
    // and a rig file whose calibration is missing is refused
    let missing = b"\0calibration = \"none.json\"\n[projector]\nkind = \"emulated\"\n[camera]\n\
        kind = \"emulated\"\n[sync]\nmode = \"software\"\n";
    assert!(!f::rig_file(missing, d.path()));
}

#[test]
fn stream() {
    use fringecast_stream::hub::HlsFile;
    use fringecast_stream::protocol::ClientMessage;
    use fringecast_stream::server::{bad_path, blocking_params};
    assert!(replay("stream_client", f::stream_client) > 0);
    assert!(serde_json::from_str::<ClientMessage>(r#"{"type":"subscribe""#).is_err());
    // the seeds include every kind of HLS file name
    assert!(replay("stream_http", f::stream_http) >= 4);
    for bad in [
        "seg_+1.ts",
        "seg_1.mp4",
        "part_1.m4s",
        "part_1_4294967296.m4s",
        "init_.mp4",
    ] {
        assert_eq!(HlsFile::parse(bad), None, "{bad}");
    }
    assert!(blocking_params(Some("_HLS_part=1")).is_err());
    assert!(bad_path("/hls/a/%2e%2e/x").is_some());
}

#[test]
fn video_parsers() {
    assert!(replay("video_nal", f::video_nal) > 0);
    // SVT-AV1's key frames carry a sequence header; the forbidden bit is refused
    assert!(replay("video_obu", f::video_obu) > 0);
    assert!(fringecast_video::obu::split(&[0x80, 0]).is_err());
    assert!(replay("video_hls", f::video_hls) > 0);
    // the seeds include fMP4 playlists (FFmpeg's, Low-Latency HLS), which parse with their
    // map; one whose map leaves the folder is refused
    assert!(replay("video_hls_media", f::video_hls_media) > 0);
    let bad = "#EXTM3U\n#EXT-X-MAP:URI=\"../init.mp4\"\n#EXTINF:1,\nseg_0.m4s\n";
    assert!(fringecast_video::hls::parse_media_playlist(bad, 64).is_err());
    assert!(replay("video_sidecar", f::video_sidecar) > 0);
    assert!(replay("video_recording_header", f::video_recording_header) > 0);
}

#[test]
fn video_containers() {
    // the seeds include real recordings (ours and FFmpeg's), which give their frames
    let mut frames = 0;
    replay("video_fmp4", |b| {
        let n = f::video_fmp4(b);
        frames += n.unwrap_or(0);
        n.is_some()
    });
    assert!(frames > 0);
    // a recording cut inside its init segment is refused
    let rec = f::FRAGMENT_INITS[0];
    assert!(fringecast_video::Fmp4Reader::parse(&rec[..rec.len() - 1], &f::fmp4_limits()).is_err());
    assert!(f::video_fmp4(&rec[..rec.len() - 1]).is_none());
    assert!(replay("video_fmp4_fragment", f::video_fmp4_fragment) > 0);
    // through FFmpeg's demuxers, from files
    let d = tempfile::tempdir().unwrap();
    let mp4 = d.path().join("fuzz.mp4");
    assert!(replay("video_mp4", |b| f::video_mp4(b, &mp4)) > 0);
    // the 2 KB file whose `keys` table declared 2^25 entries (FFmpeg allocated and zeroed
    // 256 MiB for it) is refused by the box walk, before FFmpeg sees it (for a box that
    // overruns the one holding it: FFmpeg clips such boxes and reads on; the `keys` count
    // alone is `a_table_whose_count_its_box_cannot_hold_…` in crates/video/src/mp4.rs)
    let big_tables = crashers("video_mp4");
    assert!(!big_tables.is_empty());
    for p in big_tables {
        let err = fringecast_video::mp4::Mp4Reader::open(&p, &Default::default()).unwrap_err();
        assert!(
            err.to_string().contains("is truncated or corrupt: box"),
            "{}: {err}",
            p.display()
        );
    }
    assert!(replay("video_ts", |b| f::video_ts(b, d.path())) > 0);
}
