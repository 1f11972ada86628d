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

#[test]
fn frames_are_read_into_reused_buffers_of_the_capture_bit_depth() {
    use fringecast_io::image::{encode_png8, encode_png_grey16};
    use fringecast_io::FrameBuffers;
    let tmp = tempfile::tempdir().unwrap();
    let set = r#"{"kind": "phase_shift", "axis": "x", "period": 1920, "steps": 3}"#;
    let text = manifest(set, "").replace(r#""bit_depth": 8"#, r#""bit_depth": 16"#);
    std::fs::write(tmp.path().join("capture.json"), &text).unwrap();
    for k in 0..3u16 {
        let px: Vec<u16> = (0..64 * 48).map(|i| 1000 * k + i as u16).collect();
        let png = encode_png_grey16(64, 48, &px).unwrap();
        std::fs::write(tmp.path().join(format!("img_{k:02}.png")), png).unwrap();
    }
    let cap = CaptureFolder::open_any(tmp.path(), None).unwrap();
    let mut bufs = cap.frame_buffers();
    assert_eq!(bufs.bit_depth(), 16);
    cap.read_frame(0, &mut bufs).unwrap();
    let FrameBuffers::U16(b) = &bufs else {
        panic!("16-bit capture read as {bufs:?}")
    };
    assert_eq!(b.len(), 3);
    assert_eq!((b[2][0], b[2][5]), (2000, 2005));
    // an 8-bit image in a 16-bit capture is refused, naming both depths
    let png = encode_png8(64, 48, 1, &[7u8; 64 * 48], false).unwrap();
    std::fs::write(tmp.path().join("img_01.png"), png).unwrap();
    let e = cap.read_frame(0, &mut bufs).unwrap_err().to_string();
    assert!(
        e.contains("8-bit image") && e.contains("bit_depth 16"),
        "{e}"
    );
}

#[test]
fn images_may_be_relative_paths_from_the_frame_folder() {
    let list: Vec<String> = (0..13)
        .map(|k| format!("\"img_{k:02}.png\""))
        .chain([
            "\"../refs/white.png\"".into(),
            "\"../refs/black.png\"".into(),
        ])
        .collect();
    let text = format!(
        r#"{{"format": "fringecast-capture", "version": 1, "width": 64, "height": 48,
        "bit_depth": 8, "bayer": null, "frames": 2, "frame_rate": 1.0,
        "patterns": {{"projector_width": 1920, "projector_height": 1080, "groups": [{GOOD}]}},
        "images": [{}]}}"#,
        list.join(", ")
    );
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("capture.json"), &text).unwrap();
    let c = CaptureFolder::open(tmp.path()).unwrap();
    // every frame shares the one reference image, one level up from the frame folders
    for i in 0..2 {
        let p = c.image_path(i, 13);
        assert_eq!(
            p,
            tmp.path()
                .join(format!("frame_{i:06}"))
                .join("../refs/white.png")
        );
    }
    assert_eq!(
        c.image_path(1, 0),
        tmp.path().join("frame_000001/img_00.png")
    );
    // absolute paths and folders are refused, saying what is accepted
    for bad in ["/etc/white.png", "refs/", ""] {
        let t = text.replace("../refs/black.png", bad);
        let e = error_of(&t);
        assert!(
            e.contains("relative") && e.contains("absolute"),
            "{bad}: {e}"
        );
    }
}
