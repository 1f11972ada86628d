//! End-to-end tests of the `fringecast` binary: simulate → reconstruct against ground truth,
//! and bad input that must fail cleanly without leaving output behind.

mod common;
use common::fc;

use std::path::Path;

fn simulate(dir: &Path, scene: &str, extra: &[&str]) {
    fc().args(["simulate", "--scene", scene, "--out"])
        .arg(dir)
        .args(extra)
        .assert()
        .success();
}

/// Entries of `dir` (to prove nothing was left behind).
fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn read_npy(p: &Path) -> (usize, usize, Vec<f32>) {
    fringecast_io::npy::read_xyz(p).unwrap()
}

#[test]
fn simulate_then_reconstruct_matches_the_truth() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    simulate(&cap, "sphere", &["--frames", "2", "--seed", "7"]);
    for f in [
        "rig.json",
        "capture.json",
        "frame_000001/img_05.png",
        "frame_000000/truth_xyz.npy",
        "frame_000000/truth_texture.png",
        "frame_000000/truth_lit.png",
    ] {
        assert!(cap.join(f).is_file(), "{f} missing");
    }
    let out = tmp.path().join("rec");
    // the default thresholds (Thresholds::SENSING): the foundation's bounds (gross > 1 mm
    // below 10⁻⁴) hold without a per-test amplitude limit
    fc().args(["reconstruct"])
        .arg(&cap)
        .arg("--out")
        .arg(&out)
        .arg("--xyz")
        .assert()
        .success();
    for i in 0..2 {
        let (w, h, rec) = read_npy(&out.join(format!("frame_{i:06}_xyz.npy")));
        let (_, _, truth) = read_npy(&cap.join(format!("frame_{i:06}/truth_xyz.npy")));
        assert_eq!((w, h), (640, 480));
        let (mut n, mut se, mut gross) = (0usize, 0f64, 0usize);
        for (r, t) in rec.chunks_exact(3).zip(truth.chunks_exact(3)) {
            if r[2].is_finite() {
                let e: f64 = (0..3)
                    .map(|k| ((r[k] - t[k]) as f64).powi(2))
                    .sum::<f64>()
                    .sqrt();
                n += 1;
                se += e * e;
                gross += usize::from(e > 1.0);
            }
        }
        let rms = (se / n as f64).sqrt();
        assert!(n > 250_000, "only {n} valid points");
        assert!(rms < 0.15, "RMS {rms} mm");
        assert!(gross * 10_000 < n, "{gross} points off by more than 1 mm");
        // The PLY holds exactly the valid points.
        let bytes = std::fs::read(out.join(format!("frame_{i:06}.ply"))).unwrap();
        let (pts, _) = fringecast_io::ply::decode_ply(&bytes).unwrap();
        assert_eq!(pts.len(), n);
        assert!(out.join(format!("frame_{i:06}_texture.png")).is_file());
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    assert!(
        summary["depth_range_mm"]["z_max_guaranteed"]
            .as_f64()
            .unwrap()
            > 900.0
    );
    // Existing output is not overwritten without --force.
    fc().args(["reconstruct"])
        .arg(&cap)
        .arg("--out")
        .arg(&out)
        .assert()
        .failure()
        .stderr(predicates_str("--force"));
    fc().args(["reconstruct"])
        .arg(&cap)
        .arg("--out")
        .arg(&out)
        .arg("--force")
        .assert()
        .success();
}

fn predicates_str(s: &'static str) -> impl predicates_core::Predicate<[u8]> {
    StrContains(s)
}

struct StrContains(&'static str);
impl predicates_core::reflection::PredicateReflection for StrContains {}
impl std::fmt::Display for StrContains {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "contains {:?}", self.0)
    }
}
impl predicates_core::Predicate<[u8]> for StrContains {
    fn eval(&self, v: &[u8]) -> bool {
        String::from_utf8_lossy(v).contains(self.0)
    }
}

/// Runs `reconstruct` on a broken copy of a capture and checks the failure: non-zero exit, the
/// message names `needle`, and the output directory's parent holds nothing new.
fn fails_cleanly(cap: &Path, extra: &[&str], needle: &'static str) {
    let outs = tempfile::tempdir().unwrap();
    let out = outs.path().join("rec");
    fc().args(["reconstruct"])
        .arg(cap)
        .arg("--out")
        .arg(&out)
        .args(extra)
        .assert()
        .failure()
        .stderr(predicates_str(needle));
    assert!(
        entries(outs.path()).is_empty(),
        "left behind: {:?}",
        entries(outs.path())
    );
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let p = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &p);
        } else {
            std::fs::copy(e.path(), p).unwrap();
        }
    }
}

#[test]
fn bad_input_fails_with_a_clear_message_and_no_output() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("good");
    simulate(&good, "steps", &["--frames", "2", "--noise", "0.5"]);
    let case = |name: &str, f: &dyn Fn(&Path)| {
        let c = tmp.path().join(name);
        copy_dir(&good, &c);
        f(&c);
        c
    };
    // a missing image (of the second frame: found before any output is written)
    let c = case("missing", &|c| {
        std::fs::remove_file(c.join("frame_000001/img_03.png")).unwrap()
    });
    fails_cleanly(&c, &[], "frame_000001/img_03.png");
    // an unreadable image
    let c = case("corrupt", &|c| {
        std::fs::write(c.join("frame_000001/img_02.png"), b"\x89PNG garbage").unwrap()
    });
    fails_cleanly(&c, &[], "img_02.png");
    // an image of the wrong size
    let c = case("size", &|c| {
        let img = fringecast_core::Plane::new(320, 240, 7u8);
        fringecast_io::image::write_grey8(&c.join("frame_000001/img_00.png"), &img).unwrap();
    });
    fails_cleanly(&c, &[], "expected 640×480");
    // a manifest that promises more frames than there are
    let c = case("count", &|c| {
        let p = c.join("capture.json");
        let s = std::fs::read_to_string(&p)
            .unwrap()
            .replace("\"frames\": 2", "\"frames\": 3");
        std::fs::write(p, s).unwrap();
    });
    fails_cleanly(&c, &[], "frame_000002");
    // a manifest with an impossible field
    let c = case("manifest", &|c| {
        let p = c.join("capture.json");
        let s = std::fs::read_to_string(&p)
            .unwrap()
            .replace("\"bit_depth\": 8", "\"bit_depth\": 12");
        std::fs::write(p, s).unwrap();
    });
    fails_cleanly(&c, &[], "bit_depth");
    // a calibration with impossible values
    let c = case("calib", &|c| {
        let p = c.join("rig.json");
        let s =
            std::fs::read_to_string(&p)
                .unwrap()
                .replacen("\"fx\": 1500.0", "\"fx\": -1500.0", 1);
        std::fs::write(p, s).unwrap();
    });
    fails_cleanly(&c, &[], "camera focal length fx");
    // a calibration for another camera
    let c = case("othercam", &|c| {
        let p = c.join("rig.json");
        let s =
            std::fs::read_to_string(&p)
                .unwrap()
                .replacen("\"width\": 640", "\"width\": 1280", 1);
        std::fs::write(p, s).unwrap();
    });
    fails_cleanly(&c, &[], "640×480");
    // no calibration at all
    let c = case("nocalib", &|c| {
        std::fs::remove_file(c.join("rig.json")).unwrap()
    });
    fails_cleanly(&c, &[], "--calib");
    // not a capture folder
    fails_cleanly(tmp.path(), &[], "capture.json");
}

#[test]
fn patterns_writes_projector_images_in_capture_order() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pat");
    fc().args(["patterns", "--out"])
        .arg(&out)
        .assert()
        .success();
    for k in 0..6 {
        let (w, h, _) =
            fringecast_io::image::read_rgb8(&out.join(format!("pat_{k:02}.png"))).unwrap();
        assert_eq!((w, h), (1140, 912));
    }
    let set: fringecast_core::PatternSet =
        serde_json::from_slice(&std::fs::read(out.join("patterns.json")).unwrap()).unwrap();
    assert_eq!(set.image_count(), 6);
    fc().args(["patterns", "--axis", "z", "--out"])
        .arg(tmp.path().join("bad"))
        .assert()
        .failure();
}

#[test]
fn simulate_rejects_unknown_scenes_and_options() {
    let tmp = tempfile::tempdir().unwrap();
    fc().args(["simulate", "--scene", "teapot", "--out"])
        .arg(tmp.path().join("x"))
        .assert()
        .failure()
        .stderr(predicates_str("sphere, steps, bust"));
    fc().args(["simulate", "--scene", "sphere", "--bayer", "rgbx", "--out"])
        .arg(tmp.path().join("x"))
        .assert()
        .failure()
        .stderr(predicates_str("rggb"));
    fc().args(["simulate", "--scene", "sphere", "--gamma", "0", "--out"])
        .arg(tmp.path().join("x"))
        .assert()
        .failure()
        .stderr(predicates_str("gamma"));
    assert!(entries(tmp.path()).is_empty());
}

/// A log written to a pipe (not a terminal) carries no colour codes, even at trace level.
#[test]
fn logs_to_a_pipe_have_no_colour_codes() {
    let tmp = tempfile::tempdir().unwrap();
    let out = fc()
        .args(["-vv", "simulate", "--scene", "sphere", "--out"])
        .arg(tmp.path().join("cap"))
        .env_remove("NO_COLOR")
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    assert!(out.status.success());
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(
        log.contains("DEBUG") || log.contains("INFO"),
        "no log at all: {log}"
    );
    assert!(
        !log.contains('\u{1b}'),
        "escape codes in a piped log: {:?}",
        log.lines().next()
    );
}
