//! End to end: `simulate --scene calibration` → `calibrate` → `reconstruct --calib`, and bad
//! calibration input that must fail with a clear message and write no calibration file.

mod common;
use common::fc;

use std::path::Path;

fn stderr_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn rig_json() -> serde_json::Value {
    serde_json::to_value(fringecast_sim::default_rig()).unwrap()
}

fn num(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64().unwrap_or_else(|| panic!("{path:?} missing"))
}

/// Simulate once for all the tests of this file (tests run in parallel threads).
fn capture() -> &'static Path {
    static DIR: std::sync::OnceLock<tempfile::TempDir> = std::sync::OnceLock::new();
    DIR.get_or_init(|| {
        let tmp = tempfile::tempdir().unwrap();
        fc().args(["simulate", "--scene", "calibration", "--out"])
            .arg(tmp.path().join("cal"))
            .assert()
            .success();
        tmp
    })
    .path()
}

#[test]
fn simulated_boards_calibrate_and_the_calibration_reconstructs() {
    let root = capture();
    let cal = root.join("cal");
    for f in [
        "rig.json",
        "calib_capture.json",
        "pose_00/img_00.png",
        "pose_29/img_24.png",
        "pose_03/truth_corners.json",
    ] {
        assert!(cal.join(f).is_file(), "{f} missing");
    }
    let out = root.join("calibration.json");
    let yaml = root.join("calibration.yml");
    let o = fc()
        .arg("calibrate")
        .arg(&cal)
        .arg("--out")
        .arg(&out)
        .arg("--yaml")
        .arg(&yaml)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr_of(&o));
    let log = stderr_of(&o);
    // one strongly tilted board may be missed by the detector (rejected, not fatal)
    assert!(
        log.contains("30 of 30 views used") || log.contains("29 of 30 views used"),
        "{log}"
    );
    let c: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let t = rig_json();
    for dev in ["camera", "projector"] {
        for k in ["fx", "fy"] {
            let (e, g) = (num(&c, &[dev, k]), num(&t, &[dev, k]));
            assert!((e - g).abs() / g < 0.002, "{dev} {k}: {e} vs {g}");
        }
        for k in ["cx", "cy"] {
            let (e, g) = (num(&c, &[dev, k]), num(&t, &[dev, k]));
            assert!((e - g).abs() < 1.0, "{dev} {k}: {e} vs {g}");
        }
    }
    assert!(num(&c, &["report", "camera_rms"]) < 0.05);
    assert!(num(&c, &["report", "projector_rms"]) < 0.1);
    assert_eq!(c["fringe"]["periods"], serde_json::json!([36.0, 380.0]));
    assert!(num(&c, &["depth_range", "z_min"]) > 400.0);
    // the YAML export holds the same calibration (to the last bit or two: serde_json's default
    // float parser is not always correctly rounded; the YAML round trip itself is exact, see the
    // calib crate's tests)
    let from_yaml =
        fringecast_calib::from_opencv_yaml(&std::fs::read_to_string(&yaml).unwrap()).unwrap();
    let from_json = fringecast_io::read_calibration(&out).unwrap();
    let a = serde_json::to_value(&from_yaml).unwrap();
    let b = serde_json::to_value(&from_json).unwrap();
    assert!(close(&a, &b), "{a}\n{b}");

    // reconstruct a scene with the estimated calibration, from JSON and from YAML
    let scene = root.join("steps");
    fc().args(["simulate", "--scene", "steps", "--out"])
        .arg(&scene)
        .assert()
        .success();
    for (name, calib) in [("rec_json", &out), ("rec_yaml", &yaml)] {
        let rec = root.join(name);
        let o = fc()
            .arg("reconstruct")
            .arg(&scene)
            .arg("--calib")
            .arg(calib)
            .arg("--out")
            .arg(&rec)
            .arg("--xyz")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr_of(&o));
        let (_, _, xyz) = fringecast_io::npy::read_xyz(&rec.join("frame_000000_xyz.npy")).unwrap();
        let (_, _, truth) =
            fringecast_io::npy::read_xyz(&scene.join("frame_000000/truth_xyz.npy")).unwrap();
        let (mut n, mut se) = (0usize, 0f64);
        for (r, t) in xyz.chunks_exact(3).zip(truth.chunks_exact(3)) {
            if r[2].is_finite() && t[2].is_finite() {
                let e: f64 = (0..3).map(|k| ((r[k] - t[k]) as f64).powi(2)).sum();
                if e < 1.0 {
                    se += e;
                    n += 1;
                }
            }
        }
        let rms = (se / n as f64).sqrt();
        assert!(n > 250_000, "{name}: {n} points");
        assert!(rms < 0.6, "{name}: RMS {rms} mm");
    }
}

/// Equal JSON trees, numbers to 1e-14 relative.
fn close(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value as V;
    match (a, b) {
        (V::Number(x), V::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            (x - y).abs() <= 1e-14 * x.abs().max(y.abs())
        }
        (V::Array(x), V::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(p, q)| close(p, q))
        }
        (V::Object(x), V::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| close(v, w)))
        }
        _ => a == b,
    }
}

fn copy_capture(from: &Path, to: &Path, keep: usize) {
    std::fs::create_dir(to).unwrap();
    std::fs::copy(from.join("rig.json"), to.join("rig.json")).unwrap();
    let mut m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(from.join("calib_capture.json")).unwrap()).unwrap();
    let poses: Vec<String> = m["poses"]
        .as_array()
        .unwrap()
        .iter()
        .take(keep)
        .map(|p| p.as_str().unwrap().to_string())
        .collect();
    m["poses"] = serde_json::json!(poses);
    std::fs::write(
        to.join("calib_capture.json"),
        serde_json::to_vec(&m).unwrap(),
    )
    .unwrap();
    for p in &poses {
        std::fs::create_dir(to.join(p)).unwrap();
        for e in std::fs::read_dir(from.join(p)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), to.join(p).join(e.file_name())).unwrap();
        }
    }
}

fn fails(dir: &Path, out: &Path, needle: &str) {
    let o = fc()
        .arg("calibrate")
        .arg(dir)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = stderr_of(&o);
    assert!(e.contains(needle), "expected {needle:?} in:\n{e}");
    assert!(!out.exists(), "a failed run wrote {}", out.display());
    let parent = out.parent().unwrap();
    let stray: Vec<_> = std::fs::read_dir(parent)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(stray.is_empty(), "left {stray:?}");
}

#[test]
fn bad_calibration_input_fails_clearly_without_output() {
    let root = capture();
    let cal = root.join("cal");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("calibration.json");

    // too few views
    let few = tmp.path().join("few");
    copy_capture(&cal, &few, 3);
    fails(
        &few,
        &out,
        "only 3 usable board view(s), expected at least 5",
    );

    // a board never found: every image blank (the board is looked for in the white image,
    // then in the mean of all captures of the pose)
    let blank = tmp.path().join("blank");
    copy_capture(&cal, &blank, 6);
    let black = fringecast_core::Plane::new(640, 480, 0u8);
    for i in 0..6 {
        for k in 0..25 {
            fringecast_io::image::write_grey8(
                &blank.join(format!("pose_{i:02}/img_{k:02}.png")),
                &black,
            )
            .unwrap();
        }
    }
    fails(&blank, &out, "was not found in any of the 6 view(s)");

    // inconsistent image sizes
    let sizes = tmp.path().join("sizes");
    copy_capture(&cal, &sizes, 6);
    let small = fringecast_core::Plane::new(320, 240, 0u8);
    fringecast_io::image::write_grey8(&sizes.join("pose_02/img_07.png"), &small).unwrap();
    fails(
        &sizes,
        &out,
        "img_07.png: image is 320×240 pixels, expected 640×480",
    );

    // not a calibration capture
    fails(tmp.path(), &out, "has no calib_capture.json");

    // an existing output is kept unless --force
    std::fs::write(&out, b"keep").unwrap();
    let o = fc()
        .arg("calibrate")
        .arg(&few)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr_of(&o).contains("already exists"));
    assert_eq!(std::fs::read(&out).unwrap(), b"keep");
}

/// A plain capture folder (`capture.json`, one frame per board pose) with Gray code + phase
/// shifting along both axes, white and black references, in 16-bit TIFF: `calibrate --board`
/// recovers the rig; without `--board`, or with a set that has only one axis, it fails
/// clearly.
#[test]
fn a_capture_json_folder_of_gray_code_boards_in_16_bit_tiff_calibrates() {
    use fringecast_core::{FringeAxis, GrayCodeGroup, PatternGroup, PatternSet, PhaseShiftGroup};
    use fringecast_sim::board::{calibration_poses, BoardRenderer, BoardSpec};
    let tmp = tempfile::tempdir().unwrap();
    let rig = fringecast_sim::default_rig();
    let spec = BoardSpec::default();
    let mut groups = Vec::new();
    for axis in [FringeAxis::X, FringeAxis::Y] {
        groups.push(PatternGroup::GrayCode(GrayCodeGroup::new(axis, 5, 36.0)));
        groups.push(PatternGroup::PhaseShift(PhaseShiftGroup::new(
            axis, 36.0, 4,
        )));
    }
    groups.push(PatternGroup::White);
    groups.push(PatternGroup::Black);
    let set = PatternSet {
        projector_width: rig.projector.width,
        projector_height: rig.projector.height,
        projector_pixels: Default::default(),
        groups,
    };
    let renderer =
        BoardRenderer::new(&rig, spec, &set, fringecast_sim::RenderOptions::default()).unwrap();
    let poses: Vec<_> = calibration_poses(&rig, &spec)
        .into_iter()
        .step_by(3)
        .collect();
    let dir = tmp.path().join("boards");
    for (i, frame) in poses.iter().enumerate() {
        let cap = renderer.render(*frame, i as u64);
        let pdir = dir.join(format!("pose_{i:02}"));
        std::fs::create_dir_all(&pdir).unwrap();
        for (k, img) in cap.fringes.iter().enumerate() {
            let wide: Vec<u16> = img.as_slice().iter().map(|&v| v as u16 * 257).collect();
            let bytes =
                fringecast_io::image::encode_tiff_grey16(img.width(), img.height(), &wide).unwrap();
            std::fs::write(pdir.join(format!("shot_{k:02}.tiff")), bytes).unwrap();
        }
    }
    let manifest = |set: &PatternSet| {
        serde_json::json!({
            "format": "fringecast-capture", "version": 1,
            "width": 640, "height": 480, "bit_depth": 16, "bayer": null,
            "frames": poses.len(), "frame_rate": 1.0,
            "frame_dir": "pose_{frame:02}", "image_name": "shot_{index:02}.tiff",
            "patterns": serde_json::to_value(set).unwrap(),
        })
    };
    std::fs::write(
        dir.join("capture.json"),
        serde_json::to_string_pretty(&manifest(&set)).unwrap(),
    )
    .unwrap();

    // without --board: a clear error, nothing written
    let out = tmp.path().join("calibration.json");
    fails(&dir, &out, "pass --board COLSxROWS:SQUARE_MM");
    let o = fc()
        .arg("calibrate")
        .arg(&dir)
        .args(["--board", "21x15"])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(stderr_of(&o).contains("expected COLSxROWS:SQUARE_MM"));

    let o = fc()
        .arg("calibrate")
        .arg(&dir)
        .args(["--board", "21x15:10", "--min-views", "5"])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let log = stderr_of(&o);
    assert!(o.status.success(), "{log}");
    assert!(
        log.contains(&format!("{} of {} views used", poses.len(), poses.len()))
            || log.contains(&format!(
                "{} of {} views used",
                poses.len() - 1,
                poses.len()
            )),
        "{log}"
    );
    let c: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let t = rig_json();
    eprintln!(
        "capture.json boards: camera RMS {:.4} px, projector RMS {:.4} px",
        num(&c, &["report", "camera_rms"]),
        num(&c, &["report", "projector_rms"])
    );
    for dev in ["camera", "projector"] {
        for k in ["fx", "fy"] {
            let (e, g) = (num(&c, &[dev, k]), num(&t, &[dev, k]));
            eprintln!("{dev} {k}: {e:.3} vs {g:.3}");
            assert!((e - g).abs() / g < 0.002, "{dev} {k}: {e} vs {g}");
        }
        for k in ["cx", "cy"] {
            let (e, g) = (num(&c, &[dev, k]), num(&t, &[dev, k]));
            eprintln!("{dev} {k}: {e:.3} vs {g:.3}");
            assert!((e - g).abs() < 1.0, "{dev} {k}: {e} vs {g}");
        }
    }
    assert!(num(&c, &["report", "camera_rms"]) < 0.05);
    assert!(num(&c, &["report", "projector_rms"]) < 0.1);

    // a set with the x axis only cannot calibrate the projector: refused before reading
    let mut x_only = set.clone();
    x_only.groups.drain(2..4);
    let one = tmp.path().join("x_only");
    std::fs::create_dir_all(&one).unwrap();
    std::fs::write(
        one.join("capture.json"),
        serde_json::to_string_pretty(&manifest(&x_only)).unwrap(),
    )
    .unwrap();
    let out2 = tmp.path().join("c2.json");
    let o = fc()
        .arg("calibrate")
        .arg(&one)
        .args(["--board", "21x15:10"])
        .arg("--out")
        .arg(&out2)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = stderr_of(&o);
    assert!(e.contains("no horizontal (y) fringe or code groups"), "{e}");
    assert!(!out2.exists());
}

/// `calibrate --live` on the emulated rig, whose scene holds no board: it gives up after
/// `--max-frames` white images with the count, and writes no calibration. The collector itself
/// (held poses only, never a moving board, the calibration from them) is tested against the
/// virtual rig in the calib crate (`crates/calib/tests/live_poses.rs`).
#[test]
fn live_calibration_without_a_board_gives_up_with_a_message() {
    let tmp = tempfile::tempdir().unwrap();
    fringecast_io::write_calibration(&tmp.path().join("rig.json"), &fringecast_sim::default_rig())
        .unwrap();
    let rig = tmp.path().join("rig.toml");
    std::fs::write(
        &rig,
        r#"calibration = "rig.json"

[projector]
kind = "emulated"

[camera]
kind = "emulated"
trigger = "software"

[sync]
mode = "software"
settle_ms = 20

[emulated]
scene = "sphere"
"#,
    )
    .unwrap();
    let out = tmp.path().join("calibration.json");
    let keep = tmp.path().join("poses");
    let o = fc()
        .args(["calibrate", "--live", "--rig"])
        .arg(&rig)
        .args(["--board", "21x15:10", "--poses", "3", "--max-frames", "4"])
        .arg("--keep")
        .arg(&keep)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = stderr_of(&o);
    assert!(e.contains("0 of 3 poses taken in 4 images"), "{e}");
    assert!(!out.exists(), "a failed run wrote {}", out.display());
    assert!(!keep.join("calib_capture.json").exists());
    // --live needs --rig and --board; a folder and --live exclude each other
    for (args, needle) in [
        (vec!["--live", "--board", "21x15:10"], "--rig"),
        (vec!["--live", "--rig", "r.toml"], "--board"),
        (
            vec!["dir", "--live", "--rig", "r.toml", "--board", "21x15:10"],
            "cannot be used with",
        ),
    ] {
        let o = fc().arg("calibrate").args(&args).output().unwrap();
        assert!(!o.status.success(), "{args:?}");
        let e = stderr_of(&o);
        assert!(e.contains(needle), "{args:?}: expected {needle:?} in\n{e}");
    }
}
