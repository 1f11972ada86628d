//! `fringecast encode / decode / eval` end to end, and bad input that leaves nothing behind.

mod common;
use common::fc;

#[test]
fn encode_decode_eval_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    fc().args([
        "simulate", "--scene", "sphere", "--frames", "1", "--seed", "5", "--out",
    ])
    .arg(&cap)
    .assert()
    .success();
    fc().arg("reconstruct")
        .arg(&cap)
        .arg("--out")
        .arg(tmp.path().join("rec"))
        .arg("--xyz")
        .assert()
        .success();
    for (codec, layout, tol) in [("png", "paper", 0.7f32), ("jpeg:95", "luma_tiles", 3.0)] {
        let enc = tmp.path().join(format!("enc_{layout}"));
        fc().arg("encode")
            .arg(&cap)
            .args(["--codec", codec, "--layout", layout, "--out"])
            .arg(&enc)
            .assert()
            .success();
        let ext = if codec == "png" { "png" } else { "jpg" };
        assert!(enc.join(format!("frame_000000.{ext}")).is_file());
        let dec = tmp.path().join(format!("dec_{layout}"));
        // The calibration travels in the frame: no --calib needed.
        fc().arg("decode")
            .arg(&enc)
            .arg("--out")
            .arg(&dec)
            .arg("--xyz")
            .assert()
            .success();
        let (w, h, got) = fringecast_io::npy::read_xyz(&dec.join("frame_000000_xyz.npy")).unwrap();
        let (_, _, want) =
            fringecast_io::npy::read_xyz(&tmp.path().join("rec/frame_000000_xyz.npy")).unwrap();
        assert_eq!(got.len(), 3 * w * h);
        let (mut n, mut worst) = (0, 0f32);
        for (a, b) in got.chunks_exact(3).zip(want.chunks_exact(3)) {
            if a[2].is_finite() && b[2].is_finite() {
                n += 1;
                worst = worst.max((a[2] - b[2]).abs());
            }
        }
        assert!(n > w * h / 4, "{n} common points");
        if codec == "png" {
            assert!(worst < tol, "{codec} {layout}: worst |Δz| {worst} mm");
        }
    }
    let report = tmp.path().join("eval.json");
    let out = fc()
        .arg("eval")
        .arg(&cap)
        .args(["--codec", "png", "--codec", "jpeg:90", "--json"])
        .arg(&report)
        .assert()
        .success();
    let stdout = String::from_utf8(out.get_output().stdout.clone()).unwrap();
    assert!(
        stdout.contains("jpeg:90") && stdout.contains(":1"),
        "{stdout}"
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(v["results"].as_array().unwrap().len(), 2);
    assert!(
        v["results"][0]["frames"][0]["rate"]["ratio"]
            .as_f64()
            .unwrap()
            > 50.0
    );
    // a ground truth of the wrong shape (the same values as W×H×3, so as many of them) is
    // refused, naming both shapes, rather than compared as it is
    let truth = cap.join("frame_000000/truth_xyz.npy");
    let (w, h, t) = fringecast_io::npy::read_xyz(&truth).unwrap();
    fringecast_io::npy::write_xyz(&truth, h, w, &t).unwrap();
    let r = fc()
        .arg("eval")
        .arg(&cap)
        .args(["--codec", "png"])
        .assert()
        .failure();
    let err = String::from_utf8(r.get_output().stderr.clone()).unwrap();
    assert!(
        err.contains(&format!(
            "ground truth of {w}×{h}×3, expected the camera's {h}×{w}×3"
        )),
        "{err}"
    );
}

#[test]
fn bad_frames_fail_without_output() {
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("frame_000000.png");
    std::fs::write(&bad, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let out = tmp.path().join("out");
    let r = fc()
        .arg("decode")
        .arg(&bad)
        .arg("--out")
        .arg(&out)
        .assert()
        .failure();
    let err = String::from_utf8(r.get_output().stderr.clone()).unwrap();
    assert!(err.contains("PNG"), "{err}");
    assert!(!out.exists());
    let cap = tmp.path().join("cap");
    fc().args(["simulate", "--scene", "sphere", "--frames", "1", "--out"])
        .arg(&cap)
        .assert()
        .success();
    let r = fc()
        .arg("encode")
        .arg(&cap)
        .args(["--codec", "gif", "--out"])
        .arg(&out)
        .assert()
        .failure();
    assert!(String::from_utf8(r.get_output().stderr.clone())
        .unwrap()
        .contains("unknown codec"));
    assert!(!out.exists());
}
