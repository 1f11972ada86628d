//! One set of sensing thresholds for every command that senses: the same capture (one
//! virtual-rig frame, 8-bit PNG: a 2-bit Gray code of 380-pixel cells, three-step phase shifts
//! at 380 and 36 pixels, white and black references — absolute for the correspondence
//! decoder, two periods for the frame codec)
//! gives the same valid-pixel count through `reconstruct`, `encode` and
//! `decode-correspondence` when their thresholds are equal; `reconstruct` and `encode` share
//! their defaults; and `--help` shows every default.

use std::path::Path;

use assert_cmd::Command;

use fringecast_core::{FringeAxis, GrayCodeGroup, PatternGroup, PatternSet, PhaseShiftGroup};
use fringecast_io::image::encode_png8;
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

mod common;
use common::fc;

fn set() -> PatternSet {
    PatternSet {
        projector_width: 1140,
        projector_height: 912,
        projector_pixels: Default::default(),
        groups: vec![
            PatternGroup::GrayCode(GrayCodeGroup::new(FringeAxis::X, 2, 380.0)),
            PatternGroup::PhaseShift(PhaseShiftGroup::new(FringeAxis::X, 380.0, 3)),
            PatternGroup::PhaseShift(PhaseShiftGroup::new(FringeAxis::X, 36.0, 3)),
            PatternGroup::White,
            PatternGroup::Black,
        ],
    }
}

/// A one-frame capture folder with `rig.json`.
fn capture(dir: &Path) {
    capture_described(dir, &set());
}

/// A one-frame capture folder of [`set`] whose manifest says `described`.
fn capture_described(dir: &Path, described: &PatternSet) {
    let rig = default_rig();
    std::fs::create_dir_all(dir).unwrap();
    fringecast_io::write_calibration(&dir.join("rig.json"), &rig).unwrap();
    let r = Renderer::new(&rig, &set(), RenderOptions::default()).unwrap();
    let f = r.render(&SceneKind::Sphere.build(0.0), 0);
    for (k, p) in f.images.iter().enumerate() {
        let bytes = encode_png8(p.width(), p.height(), 1, p.as_slice(), true).unwrap();
        std::fs::write(dir.join(format!("img_{k:02}.png")), bytes).unwrap();
    }
    let m = serde_json::json!({
        "format": "fringecast-capture", "version": 1,
        "width": rig.camera.width, "height": rig.camera.height, "bit_depth": 8, "bayer": null,
        "frames": 1, "frame_rate": 1.0, "frame_dir": ".",
        "patterns": serde_json::to_value(described).unwrap(),
    });
    std::fs::write(
        dir.join("capture.json"),
        serde_json::to_string_pretty(&m).unwrap(),
    )
    .unwrap();
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

fn run(cmd: &mut Command) {
    let o = cmd.output().unwrap();
    assert!(
        o.status.success(),
        "{:?}: {}",
        cmd,
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Valid pixels of `reconstruct` with `args`.
fn reconstruct(cap: &Path, out: &Path, args: &[&str]) -> usize {
    run(fc()
        .arg("reconstruct")
        .arg(cap)
        .arg("--out")
        .arg(out)
        .args(args));
    json(&out.join("summary.json"))["per_frame"][0]["valid"]
        .as_u64()
        .unwrap() as usize
}

/// Pixels with a finite phase in `encode --codec png` with `args`: encoded as valid, plus
/// those outside the decodable range (dropped by the encoder, counted apart).
fn encode(cap: &Path, out: &Path, args: &[&str]) -> usize {
    run(fc()
        .arg("encode")
        .arg(cap)
        .args(["--codec", "png", "--out"])
        .arg(out)
        .args(args));
    let f = &json(&out.join("codec.json"))["frames"][0];
    (f["valid"].as_u64().unwrap() + f["out_of_range"].as_u64().unwrap()) as usize
}

/// Pixels `decode-correspondence` decodes along x with `args`.
fn correspondence(cap: &Path, out: &Path, args: &[&str]) -> usize {
    run(fc()
        .arg("decode-correspondence")
        .arg(cap)
        .arg("--out")
        .arg(out)
        .args(args));
    json(&out.join("summary.json"))["frames"][0]["x"]["decoded"]
        .as_u64()
        .unwrap() as usize
}

#[test]
fn equal_thresholds_give_equal_valid_pixels_through_every_sensing_command() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    capture(&cap);
    let o = |n: &str| tmp.path().join(n);
    let pixels = 640 * 480;

    // thresholds between the two presets, given to all three (no mask erosion in the 3D path,
    // which the correspondence decoder does not have)
    let t = [
        "--min-amplitude",
        "10",
        "--min-modulation",
        "0.1",
        "--min-contrast",
        "10",
        "--min-code-contrast",
        "3",
    ];
    let mut t3 = t.to_vec();
    t3.extend(["--erode", "0"]);
    let r = reconstruct(&cap, &o("r"), &t3);
    let e = encode(&cap, &o("e"), &t3);
    let c = correspondence(&cap, &o("c"), &t);
    eprintln!(
        "equal thresholds: reconstruct {r}, encode {e}, decode-correspondence {c} of {pixels}"
    );
    assert!(r > pixels / 5 && r < pixels, "{r} valid pixels");
    assert_eq!(r, e, "reconstruct and encode");
    assert_eq!(r, c, "reconstruct and decode-correspondence");

    // a higher amplitude threshold removes pixels in all three alike
    let mut hi = t.to_vec();
    hi[1] = "60";
    let mut hi3 = hi.to_vec();
    hi3.extend(["--erode", "0"]);
    let r_hi = reconstruct(&cap, &o("r_hi"), &hi3);
    let e_hi = encode(&cap, &o("e_hi"), &hi3);
    let c_hi = correspondence(&cap, &o("c_hi"), &hi);
    eprintln!("min amplitude 60: reconstruct {r_hi}, encode {e_hi}, decode-correspondence {c_hi}");
    assert!(r_hi < r, "{r_hi} not below {r}");
    assert_eq!((r_hi, e_hi), (c_hi, c_hi));

    // reconstruct and encode share their defaults (erosion included)
    let r_def = reconstruct(&cap, &o("r_def"), &[]);
    let e_def = encode(&cap, &o("e_def"), &[]);
    assert_eq!(r_def, e_def, "default thresholds of reconstruct and encode");
    // and the sensing defaults are the table's: passing them explicitly changes nothing
    let r_explicit = reconstruct(
        &cap,
        &o("r_explicit"),
        &[
            "--min-amplitude",
            "13",
            "--min-modulation",
            "0.15",
            "--min-contrast",
            "10",
            "--min-code-contrast",
            "3",
            "--erode",
            "1",
        ],
    );
    assert_eq!(r_def, r_explicit);
}

#[test]
fn help_shows_every_sensing_default() {
    for (cmd, amplitude, modulation) in [
        ("reconstruct", "13", "0.15"),
        ("encode", "13", "0.15"),
        ("eval", "13", "0.15"),
        ("decode-correspondence", "5", "0.05"),
    ] {
        let o = fc().args([cmd, "--help"]).output().unwrap();
        assert!(o.status.success(), "{cmd} --help");
        let help = String::from_utf8_lossy(&o.stdout).into_owned();
        let default_of = |flag: &str| -> String {
            let at = help
                .find(flag)
                .unwrap_or_else(|| panic!("{cmd} --help has no {flag}:\n{help}"));
            let rest = &help[at..];
            let d = rest
                .find("[default: ")
                .unwrap_or_else(|| panic!("{cmd} {flag} shows no default:\n{help}"));
            let v = &rest[d + 10..];
            v[..v.find(']').unwrap()].to_string()
        };
        assert_eq!(default_of("--min-amplitude"), amplitude, "{cmd}");
        assert_eq!(default_of("--min-modulation"), modulation, "{cmd}");
        assert_eq!(default_of("--min-contrast"), "10", "{cmd}");
        assert_eq!(default_of("--min-code-contrast"), "3", "{cmd}");
        if cmd != "decode-correspondence" {
            assert_eq!(default_of("--erode"), "1", "{cmd}");
        }
    }
}

/// The outcome of `reconstruct` with `args`: the summary's first frame, or the error.
fn reconstruct_frame(cap: &Path, out: &Path, args: &[&str]) -> Result<serde_json::Value, String> {
    let o = fc()
        .arg("reconstruct")
        .arg(cap)
        .arg("--out")
        .arg(out)
        .args(args)
        .output()
        .unwrap();
    if !o.status.success() {
        return Err(String::from_utf8_lossy(&o.stderr).into_owned());
    }
    let s = json(&out.join("summary.json"));
    assert_eq!(s["triangulation_axis"], "x", "{s}");
    Ok(s["per_frame"][0].clone())
}

/// `--saturation`, `--axis`, `--phase-correction` and `--manifest-check` reach the decoder,
/// and the summary counts 3D points (`valid`) apart from decoded pixels.
#[test]
fn absolute_decoder_options_and_triangulated_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let tmp = Box::leak(Box::new(tmp));
    eprintln!("KEEP {}", tmp.path().display());
    let cap = tmp.path().join("cap");
    capture(&cap);
    let o = |n: &str| tmp.path().join(n);

    let f = reconstruct_frame(&cap, &o("def"), &[]).unwrap();
    let (valid, decoded) = (f["valid"].as_u64().unwrap(), f["decoded"].as_u64().unwrap());
    assert!(valid > 10_000 && valid <= decoded, "{f}");
    assert_eq!(f["out_of_range"].as_u64().unwrap(), decoded - valid, "{f}");
    assert_eq!(f["saturated"], 0, "{f}");
    assert_eq!(f["warnings"].as_array().unwrap().len(), 0, "{f}");
    // the same PLY holds exactly `valid` points
    let ply = std::fs::read(o("def").join("frame_000000.ply")).unwrap();
    let head = String::from_utf8_lossy(&ply[..ply.len().min(400)]).into_owned();
    assert!(
        head.contains(&format!("element vertex {valid}\n")),
        "{valid} valid, PLY header:\n{head}"
    );

    // a clipping level below the bright fringes: pixels are counted as saturated, not as
    // decoded (three steps cannot drop a sample)
    let f = reconstruct_frame(&cap, &o("sat"), &["--saturation", "120"]).unwrap();
    let sat = f["saturated"].as_u64().unwrap();
    assert!(sat > 1000, "{f}");
    assert!(f["valid"].as_u64().unwrap() < valid, "{f}");
    let e = reconstruct_frame(&cap, &o("sat_bad"), &["--saturation", "300"]).unwrap_err();
    assert!(e.contains("--saturation 300") && e.contains("255"), "{e}");
    // the same option in decode-correspondence
    run(fc()
        .arg("decode-correspondence")
        .arg(&cap)
        .arg("--out")
        .arg(o("c_sat"))
        .args(["--saturation", "120"]));
    let c = json(&o("c_sat").join("summary.json"));
    assert_eq!(
        c["frames"][0]["x"]["removed"]["saturated"]
            .as_u64()
            .unwrap(),
        sat,
        "{c}"
    );

    // the set codes x only: asking for y is refused, x is what auto picks
    let e = reconstruct_frame(&cap, &o("axis_y"), &["--axis", "y"]).unwrap_err();
    assert!(e.contains("does not encode"), "{e}");
    let f = reconstruct_frame(&cap, &o("axis_x"), &["--axis", "x"]).unwrap();
    assert_eq!(f["valid"].as_u64().unwrap(), valid);

    // the self-calibrated phase correction runs and keeps the surface
    let f = reconstruct_frame(&cap, &o("pc"), &["--phase-correction", "self"]).unwrap();
    let v = f["valid"].as_u64().unwrap();
    assert!(v > valid * 9 / 10, "{v} of {valid}");

    // a shifted Gray code described without its offset... here the reverse: a plain code
    // described as shifted by half a cell. `fail` refuses it naming the field, `warn` decodes
    // and records the warning, `off` says nothing.
    let mut shifted = set();
    if let PatternGroup::GrayCode(g) = &mut shifted.groups[0] {
        g.offset = -190.0;
    }
    let wrong = tmp.path().join("wrong");
    capture_described(&wrong, &shifted);
    let e = reconstruct_frame(&wrong, &o("w_fail"), &["--manifest-check", "fail"]).unwrap_err();
    assert!(e.contains("`offset`"), "{e}");
    let f = reconstruct_frame(&wrong, &o("w_warn"), &["--manifest-check", "warn"]).unwrap();
    let w = f["warnings"].as_array().unwrap();
    assert!(
        !w.is_empty() && w[0].as_str().unwrap().contains("`offset`"),
        "{f}"
    );
    let f = reconstruct_frame(&wrong, &o("w_off"), &["--manifest-check", "off"]).unwrap();
    assert_eq!(f["warnings"].as_array().unwrap().len(), 0, "{f}");
    // the default warns or fails, never silently decodes
    match reconstruct_frame(&wrong, &o("w_auto"), &[]) {
        Err(e) => assert!(e.contains("`offset`"), "{e}"),
        Ok(f) => assert!(!f["warnings"].as_array().unwrap().is_empty(), "{f}"),
    }
}

/// A calibrated phase table through the CLI: `decode-correspondence --phase-correction self
/// --write-phase-table FILE` writes it, `reconstruct --phase-correction FILE` and a manifest's
/// `phase_correction` read it (the same points either way), and a bad table is refused with
/// the rule it breaks.
#[test]
fn phase_tables_are_written_and_read_and_bad_ones_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let cap = tmp.path().join("cap");
    capture(&cap);
    let lut = tmp.path().join("board.lut");
    run(fc()
        .arg("decode-correspondence")
        .arg(&cap)
        .arg("--out")
        .arg(tmp.path().join("corr"))
        .args(["--phase-correction", "self", "--write-phase-table"])
        .arg(&lut));
    let text = std::fs::read_to_string(&lut).unwrap();
    assert!(text.starts_with("fringecast-phase-lut 1\n"), "{text:.80}");
    fringecast_phase::compensate::PhaseLut::parse(&text).unwrap();
    let lut_arg = lut.to_str().unwrap();
    let by_flag = reconstruct(
        &cap,
        &tmp.path().join("r_flag"),
        &["--phase-correction", lut_arg],
    );
    assert!(by_flag > 10_000, "{by_flag}");
    // the same table named by the manifest, relative to the capture folder
    std::fs::copy(&lut, cap.join("board.lut")).unwrap();
    let mut m = json(&cap.join("capture.json"));
    m["phase_correction"] = "board.lut".into();
    std::fs::write(cap.join("capture.json"), serde_json::to_vec(&m).unwrap()).unwrap();
    let by_manifest = reconstruct(&cap, &tmp.path().join("r_manifest"), &[]);
    assert_eq!(by_manifest, by_flag);
    // the flag overrides the manifest
    let none = reconstruct(
        &cap,
        &tmp.path().join("r_none"),
        &["--phase-correction", "none"],
    );
    assert!(none > 10_000);
    // bad tables
    for (name, body, want) in [
        (
            "short.lut",
            "fringecast-phase-lut 1\nbins 16\n0 1 2\n",
            "expected bins + 1",
        ),
        ("pgm.lut", "P5 16 16 255\n", "first line"),
        (
            "nan.lut",
            "fringecast-phase-lut 1\nbins 16\nNaN 1 1 1 1 1 1 1 1 1 1 1 1 1 1 1 7\n",
            "finite",
        ),
    ] {
        let p = tmp.path().join(name);
        std::fs::write(&p, body).unwrap();
        let e = reconstruct_frame(
            &cap,
            &tmp.path().join(format!("bad_{name}")),
            &["--phase-correction", p.to_str().unwrap()],
        )
        .unwrap_err();
        assert!(
            e.contains(want) && e.contains("phase-lut.md"),
            "{name}: {e}"
        );
    }
    let e = reconstruct_frame(
        &cap,
        &tmp.path().join("missing"),
        &["--phase-correction", "no-such.lut"],
    )
    .unwrap_err();
    assert!(e.contains("no-such.lut"), "{e}");
}

/// `simulate --patterns FILE` renders any kind: an N-ary (3-level) Gray code set, and a
/// diamond-pixel set on the diamond-pixel rig; both reconstruct without warnings.
#[test]
fn simulate_renders_nary_and_diamond_pattern_sets() {
    let tmp = tempfile::tempdir().unwrap();
    let nary = serde_json::json!({
        "projector_width": 1140, "projector_height": 912, "groups": [
            {"kind": "gray_code", "axis": "x", "levels": 3, "bits": 4, "cell_width": 36},
            {"kind": "phase_shift", "axis": "x", "period": 36, "steps": 3},
            {"kind": "white"}, {"kind": "black"}]
    });
    let diamond = serde_json::json!({
        "projector_width": 912, "projector_height": 1140, "projector_pixels": "diamond",
        "groups": [
            {"kind": "gray_code", "axis": "x", "bits": 5, "cell_width": 36,
             "inverse": "interleaved"},
            {"kind": "phase_shift", "axis": "x", "period": 36, "steps": 3},
            {"kind": "white"}, {"kind": "black"}]
    });
    for (name, set) in [("nary", nary), ("diamond", diamond)] {
        let p = tmp.path().join(format!("{name}.json"));
        std::fs::write(&p, serde_json::to_vec(&set).unwrap()).unwrap();
        let cap = tmp.path().join(format!("cap_{name}"));
        run(fc()
            .args(["simulate", "--scene", "sphere", "--patterns"])
            .arg(&p)
            .arg("--out")
            .arg(&cap));
        let m = json(&cap.join("capture.json"));
        let kept: PatternSet = serde_json::from_value(m["patterns"].clone()).unwrap();
        let given: PatternSet = serde_json::from_value(set.clone()).unwrap();
        assert_eq!(kept, given, "{name}: the manifest keeps the set");
        let out = tmp.path().join(format!("rec_{name}"));
        let valid = reconstruct(&cap, &out, &[]);
        let s = json(&out.join("summary.json"));
        eprintln!("{name}: {valid} points, {}", s["per_frame"][0]);
        assert!(valid > 150_000, "{name}: {valid}");
        assert_eq!(
            s["per_frame"][0]["warnings"].as_array().map(Vec::len),
            Some(0)
        );
        assert_eq!(s["per_frame"][0]["out_of_range"], 0);
    }
    // a set for neither rig
    let p = tmp.path().join("odd.json");
    std::fs::write(
        &p,
        r#"{"projector_width": 800, "projector_height": 600, "groups": [
            {"kind": "phase_shift", "axis": "x", "period": 800, "steps": 3}]}"#,
    )
    .unwrap();
    let o = fc()
        .args(["simulate", "--scene", "sphere", "--patterns"])
        .arg(&p)
        .arg("--out")
        .arg(tmp.path().join("odd"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("1140×912"));
}
