//! Malformed capture manifests get errors that say exactly what is wrong.

use fringecast_core::FringeAxis;
use fringecast_io::{CaptureFolder, CaptureManifest};

fn manifest(groups: &str, extra: &str) -> String {
    format!(
        r#"{{"format": "fringecast-capture", "version": 1, "width": 64, "height": 48,
        "bit_depth": 8, "bayer": null, "frames": 1, "frame_rate": 1.0, "frame_dir": ".",
        "patterns": {{"projector_width": 1920, "projector_height": 1080, "groups": [{groups}]}}
        {extra}}}"#
    )
}

fn error_of(text: &str) -> String {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("capture.json"), text).unwrap();
    CaptureFolder::open(tmp.path()).unwrap_err().to_string()
}

const GOOD: &str = r#"{"kind": "phase_shift", "axis": "x", "period": 100, "steps": 3},
    {"kind": "gray_code", "axis": "x", "bits": 5, "cell_width": 100, "inverse": "interleaved"},
    {"kind": "white"}, {"kind": "black"}"#;

#[test]
fn a_good_manifest_opens() {
    let text = manifest(GOOD, r#", "images_per_frame": 15"#);
    let m: CaptureManifest = serde_json::from_str(&text).unwrap();
    m.validate().unwrap();
    assert_eq!(m.images_per_frame(), 3 + 10 + 2);
}

#[test]
fn unknown_group_kinds_are_named() {
    let e = error_of(&manifest(
        r#"{"kind": "grey_code", "axis": "x", "bits": 5, "cell_width": 100}"#,
        "",
    ));
    assert!(e.contains("grey_code") && e.contains("gray_code"), "{e}");
    assert!(e.contains("capture.json"), "{e}");
}

#[test]
fn image_counts_that_do_not_add_up_are_explained() {
    let e = error_of(&manifest(GOOD, r#", "images_per_frame": 12"#));
    assert!(
        e.contains("images_per_frame is 12, but the pattern groups add up to 15 images")
            && e.contains("phase_shift 3 + gray_code 10 + white 1 + black 1"),
        "{e}"
    );
    let e = error_of(&manifest(GOOD, r#", "images": ["a.png", "b.png"]"#));
    assert!(
        e.contains("images lists 2 files") && e.contains("15 images"),
        "{e}"
    );
}

#[test]
fn sets_that_cannot_be_unwrapped_say_why() {
    // a Gray-code cell that does not fit the period
    let e = error_of(&manifest(
        r#"{"kind": "phase_shift", "axis": "x", "period": 60, "steps": 3},
        {"kind": "gray_code", "axis": "x", "bits": 5, "cell_width": 100, "inverse": "interleaved"}"#,
        "",
    ));
    assert!(e.contains("cell is 100 px") && e.contains("60"), "{e}");
    // a code too short for the projector
    let e = error_of(&manifest(
        r#"{"kind": "phase_shift", "axis": "x", "period": 100, "steps": 3},
        {"kind": "gray_code", "axis": "x", "bits": 4, "cell_width": 100, "inverse": "interleaved"}"#,
        "",
    ));
    assert!(e.contains("1600 px") && e.contains("1920"), "{e}");
    // three periods whose coarsest does not cover the projector: the plan says so
    let text = manifest(
        r#"{"kind": "phase_shift", "axis": "x", "period": 100, "steps": 3},
        {"kind": "phase_shift", "axis": "x", "period": 66, "steps": 3},
        {"kind": "phase_shift", "axis": "x", "period": 30, "steps": 3}"#,
        "",
    );
    let m: CaptureManifest = serde_json::from_str(&text).unwrap();
    let e = m
        .patterns
        .absolute_plan(FringeAxis::X)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("coarsest x period is 100") && e.contains("1920"),
        "{e}"
    );
}
