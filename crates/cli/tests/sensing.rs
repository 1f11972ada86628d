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
        "patterns": serde_json::to_value(set()).unwrap(),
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
            "15",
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
        ("reconstruct", "15", "0.15"),
        ("encode", "15", "0.15"),
        ("eval", "15", "0.15"),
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
