//! The fuzzers' inputs replayed in `cargo test` (docs/fuzzing.md): every file of the committed
//! corpora and crashers (`fuzz/corpus/TARGET`, `fuzz/regressions/TARGET`) through the same
//! decoder as the fuzz target, which must return (an error or a value), never panic.

use fringecast_codec::{read, FrameHeader, Limits};

fn inputs(target: &str) -> Vec<Vec<u8>> {
    fringecast_testkit::fuzz::corpus_bytes(target)
}

#[test]
fn frames_under_default_and_tight_limits() {
    let frames = inputs("codec_read");
    assert!(!frames.is_empty());
    let tight = Limits {
        max_pixels: 1 << 16,
        max_header_bytes: 4 << 10,
    };
    let mut decoded = 0;
    for b in &frames {
        decoded += usize::from(read(b, &Limits::default()).is_ok());
        if let Ok((_, img)) = read(b, &tight) {
            assert!((img.width as u64) * (img.height as u64) <= tight.max_pixels);
        }
    }
    // the seeds include real frames, which decode
    assert!(decoded > 0);
}

#[test]
fn headers_read_back() {
    let headers = inputs("codec_header");
    assert!(!headers.is_empty());
    for b in &headers {
        if let Ok(h) = FrameHeader::from_json(b, 64 << 10) {
            FrameHeader::from_json(&h.to_json(), 1 << 20).unwrap();
        }
    }
}
