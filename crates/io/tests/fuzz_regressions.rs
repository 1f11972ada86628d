//! The fuzzers' inputs replayed in `cargo test` (docs/fuzzing.md): every file of the committed
//! corpora and crashers (`fuzz/corpus/TARGET`, `fuzz/regressions/TARGET`) through the same
//! decoder as the fuzz target, which must return (an error or a value), never panic.

use std::path::PathBuf;

use fringecast_core::Calibration;
use fringecast_io::CaptureManifest;

fn inputs(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    fringecast_testkit::fuzz::inputs(target)
}

#[test]
fn corpora_are_committed() {
    for t in [
        "io_manifest",
        "io_calibration",
        "io_npy",
        "io_ply",
        "io_image",
    ] {
        assert!(!inputs(t).is_empty(), "no corpus for {t}");
    }
}

#[test]
fn manifests() {
    for (_, b) in inputs("io_manifest") {
        if let Ok(m) = serde_json::from_slice::<CaptureManifest>(&b) {
            if m.validate().is_ok() {
                let _ = m.images_per_frame();
            }
        }
    }
}

#[test]
fn calibrations() {
    for (_, b) in inputs("io_calibration") {
        if let Ok(c) = serde_json::from_slice::<Calibration>(&b) {
            let _ = c.validate();
        }
    }
}

#[test]
fn npy_files() {
    for (p, b) in inputs("io_npy") {
        let r = fringecast_io::npy::decode_xyz(&b);
        if let Ok((w, h, v)) = &r {
            assert_eq!(v.len(), w * h * 3, "{}", p.display());
        }
        // the crashers are errors, and quick ones: a header nested so deep that npyz's parser
        // took 46 s is refused before npyz sees it (npy.rs's unit test checks the message)
        let known_bad = p.to_string_lossy().contains("/regressions/");
        assert!(
            !known_bad || r.is_err(),
            "{}: a known-bad input is read",
            p.display()
        );
    }
}

#[test]
fn ply_files() {
    for (p, b) in inputs("io_ply") {
        if let Ok((xyz, rgb)) = fringecast_io::ply::decode_ply(&b) {
            assert!(rgb.is_empty() || rgb.len() == xyz.len(), "{}", p.display());
        }
    }
}

#[test]
fn images() {
    for (p, b) in inputs("io_image") {
        let _ = fringecast_io::image::decode_any(&p, &b, 4 << 20);
    }
}
