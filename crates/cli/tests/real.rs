//! Real captures made by other tools, read from `shared/data/real/` (skipped, with a message,
//! when the data folder is absent).
//!
//! `kamino410-object1`: 32 8-bit PNGs, 1936×1216, from kamino410/phase-shifting (x and y
//! fringes at T = 200/3 and 100 px, OpenCV Gray code on 100 px cells with inverses, white,
//! black), decoded with the manifest `tests/data/kamino410-object1.capture.json`.

use std::path::{Path, PathBuf};

mod common;

fn data_dir(name: &str) -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real");
    let alt = Path::new("/work/shared/data/real");
    [root.join(name), alt.join(name)]
        .into_iter()
        .find(|p| p.join("pat00.png").is_file())
}

/// `H×W×C` little-endian float32 NPY.
fn read_npy(p: &Path) -> (usize, usize, usize, Vec<f32>) {
    let b = std::fs::read(p).unwrap();
    assert_eq!(&b[..6], b"\x93NUMPY");
    let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
    let header = std::str::from_utf8(&b[10..10 + hl]).unwrap();
    assert!(header.contains("'<f4'"), "{header}");
    let shape = header.split("'shape': (").nth(1).unwrap();
    let shape: Vec<usize> = shape
        .split(')')
        .next()
        .unwrap()
        .split(',')
        .filter_map(|s| s.trim().parse().ok())
        .collect();
    let data: Vec<f32> = b[10 + hl..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    assert_eq!(data.len(), shape.iter().product::<usize>());
    (shape[0], shape[1], shape[2], data)
}

#[test]
fn kamino410_object1_decodes_smooth_monotonic_projector_coordinates() {
    let Some(dir) = data_dir("kamino410-object1") else {
        eprintln!(
            "SKIPPED: shared/data/real/kamino410-object1 is absent (a real capture from \
             kamino410/phase-shifting); nothing to decode"
        );
        return;
    };
    let manifest =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/kamino410-object1.capture.json");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let assert = common::fc()
        .args(["decode-correspondence"])
        .arg(&dir)
        .arg("--manifest")
        .arg(&manifest)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let log = String::from_utf8_lossy(&assert.get_output().stderr).into_owned();
    assert!(log.contains("% of camera pixels decoded"), "{log}");
    for f in [
        "frame_000000_correspondence.npy",
        "frame_000000_correspondence.png",
        "frame_000000_mod256.png",
        "summary.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).unwrap()).unwrap();
    let coverage = summary["frames"][0]["coverage"].as_f64().unwrap();
    let (h, w, c, xy) = read_npy(&out.join("frame_000000_correspondence.npy"));
    assert_eq!((h, w, c), (1216, 1936, 2));
    let at = |u: usize, v: usize| (xy[2 * (v * w + u)], xy[2 * (v * w + u) + 1]);

    // The object (the tool's vizualized.png and color.png): camera columns 680–1040, rows
    // 400–920; and the lit screen around it.
    let (mut n, mut decoded) = (0usize, 0usize);
    let (mut pairs_x, mut mono_x, mut pairs_y, mut mono_y) = (0usize, 0usize, 0usize, 0usize);
    for v in 400..920 {
        for u in 680..1040 {
            n += 1;
            let (x, y) = at(u, v);
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            decoded += 1;
            assert!((-1.0..1921.0).contains(&x), "x {x} at ({u}, {v})");
            assert!((-1.0..1081.0).contains(&y), "y {y} at ({u}, {v})");
            // one camera pixel is 0.5 to 1.5 projector pixels here: over a baseline of 8 camera
            // pixels the coordinate must grow, by less than 24 (no fringe-order jumps of 66 or
            // 100 px, no reversal)
            let (xr, _) = at(u + 8, v);
            if xr.is_finite() {
                pairs_x += 1;
                mono_x += usize::from(xr - x > 0.0 && xr - x < 24.0);
            }
            let (_, yd) = at(u, v + 8);
            if yd.is_finite() {
                pairs_y += 1;
                mono_y += usize::from(yd - y > 0.0 && yd - y < 24.0);
            }
        }
    }
    let obj = decoded as f64 / n as f64;
    let (fx, fy) = (
        mono_x as f64 / pairs_x as f64,
        mono_y as f64 / pairs_y as f64,
    );
    eprintln!(
        "kamino410-object1: coverage {:.1} % of the image, {:.1} % of the object; x smooth and \
         increasing over 8 px for {:.2} % of the object's pixels, y for {:.2} %",
        100.0 * coverage,
        100.0 * obj,
        100.0 * fx,
        100.0 * fy
    );
    assert!(coverage > 0.3, "coverage {coverage}");
    assert!(obj > 0.6, "object coverage {obj}");
    assert!(fx > 0.97 && fy > 0.97, "monotonic fractions {fx} {fy}");
}
