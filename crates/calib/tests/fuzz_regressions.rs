//! The fuzzers' inputs replayed in `cargo test` (docs/fuzzing.md): every file of the committed
//! corpora and crashers (`fuzz/corpus/TARGET`, `fuzz/regressions/TARGET`) through the same
//! calls as the fuzz target (fuzz/calib/fuzz_targets), which must return, never panic.

use std::path::Path;

use fringecast_calib::import;

fn inputs(target: &str) -> Vec<String> {
    fringecast_testkit::fuzz::corpus_texts(target)
}

#[test]
fn text_matrices() {
    let mut parsed = 0;
    for text in inputs("calib_text_matrix") {
        let Ok(m) = import::parse_text_matrix("fuzz", &text) else {
            continue;
        };
        parsed += 1;
        assert_eq!(m.data.len(), m.rows * m.cols);
        let _ = import::intrinsics("fuzz", &m, None, (640, 480));
        let _ = import::pose("fuzz", &m);
        let _ = import::rotation("fuzz", &m);
        let _ = import::translation("fuzz", &m);
        let _ = import::decompose_projection("fuzz", &m);
    }
    assert!(parsed > 0);
    assert!(import::parse_text_matrix("fuzz", "1 2 3\n4 5\n").is_err());
}

#[test]
fn opencv_files() {
    let mut read = 0;
    for text in inputs("calib_opencv_yaml") {
        read += usize::from(fringecast_calib::from_opencv_yaml(&text).is_ok());
    }
    // the seeds include OpenCV's own stereo calibration files, YAML and XML
    assert!(read > 0);
    // the inputs on which OpenCV 4.6's reader looped forever or crashed are refused (before
    // OpenCV sees them)
    let dir =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/regressions/calib_opencv_yaml");
    let mut hangs = 0;
    for e in std::fs::read_dir(dir).unwrap() {
        let text = std::fs::read_to_string(e.unwrap().path()).unwrap();
        let err = fringecast_calib::from_opencv_yaml(&text)
            .unwrap_err()
            .to_string();
        assert!(err.contains("(OpenCV FileStorage"), "{err}");
        hangs += 1;
    }
    assert!(hangs >= 4);
    assert!(fringecast_calib::from_opencv_yaml("%YAML:1.0\n---\nK1: [1, 2\n").is_err());
}
