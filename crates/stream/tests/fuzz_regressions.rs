//! The fuzzers' inputs replayed in `cargo test` (docs/fuzzing.md): every file of the committed
//! corpora and crashers (`fuzz/corpus/TARGET`, `fuzz/regressions/TARGET`) through the same
//! calls as the fuzz target (fuzz/stream/fuzz_targets), which must return, never panic, and
//! keep the properties the target asserts.

use fringecast_stream::hub::{part_uri, segment_uri, HlsFile};
use fringecast_stream::protocol::{parse_au_header, ClientMessage};
use fringecast_stream::server::{bad_path, blocking_params, byte_range, valid_param};

fn inputs(target: &str) -> Vec<Vec<u8>> {
    fringecast_testkit::fuzz::corpus_bytes(target)
}

#[test]
fn client_messages() {
    let mut messages = 0;
    for data in inputs("stream_client") {
        let _ = parse_au_header(&data);
        if let Ok(text) = std::str::from_utf8(&data) {
            messages += usize::from(serde_json::from_str::<ClientMessage>(text).is_ok());
            let _ = fringecast_stream::web::file(&format!("app/{text}"));
            let _ = fringecast_stream::web::content_type(text);
        }
    }
    assert!(messages > 0);
    assert!(serde_json::from_str::<ClientMessage>(r#"{"type":"subscribe""#).is_err());
}

/// What `stream_http` does with one input; whether `HlsFile::parse` took it.
fn request_head(data: &[u8]) -> bool {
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

#[test]
fn request_heads() {
    let names = inputs("stream_http")
        .iter()
        .filter(|d| request_head(d))
        .count();
    // the seeds include every kind of HLS file name
    assert!(names >= 4);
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
