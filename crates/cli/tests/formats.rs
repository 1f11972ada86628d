//! Image input of capture folders, end to end through `fringecast reconstruct --manifest`: one
//! virtual-rig frame (Gray code + phase shift, white and black references) written as 8-bit
//! grey PNG, RGB PNG (converted by luma), 24-bit BMP whose green channel holds the capture
//! (`"color": "green"`, red and blue carrying other data), 16-bit grey PNG and 16-bit grey
//! TIFF (`sample · 257`). Every form must give the 8-bit PNG's 3D (the 8-bit colour forms
//! bit for bit; the 16-bit ones to float rounding), and the 8-bit result must meet the
//! ground-truth bound.

use std::path::Path;

mod common;
use fringecast_core::{FringeAxis, GrayCodeGroup, PatternGroup, PatternSet, PhaseShiftGroup};
use fringecast_io::image::{encode_bmp24, encode_png8, encode_png_grey16, encode_tiff_grey16};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

fn set() -> PatternSet {
    PatternSet {
        projector_width: 1140,
        projector_height: 912,
        projector_pixels: Default::default(),
        groups: vec![
            PatternGroup::GrayCode(GrayCodeGroup::new(FringeAxis::X, 5, 36.0)),
            PatternGroup::PhaseShift(PhaseShiftGroup::new(FringeAxis::X, 36.0, 3)),
            PatternGroup::White,
            PatternGroup::Black,
        ],
    }
}

fn write_capture(dir: &Path, bit_depth: u8, color: &str, ext: &str, files: Vec<Vec<u8>>) {
    std::fs::create_dir_all(dir).unwrap();
    for (k, bytes) in files.iter().enumerate() {
        std::fs::write(dir.join(format!("img_{k:02}.{ext}")), bytes).unwrap();
    }
    let m = serde_json::json!({
        "format": "fringecast-capture", "version": 1,
        "width": 640, "height": 480, "bit_depth": bit_depth, "bayer": null, "color": color,
        "frames": 1, "frame_rate": 1.0, "frame_dir": ".",
        "image_name": format!("img_{{index:02}}.{ext}"),
        "patterns": serde_json::to_value(set()).unwrap(),
    });
    std::fs::write(
        dir.join("capture.json"),
        serde_json::to_string_pretty(&m).unwrap(),
    )
    .unwrap();
}

fn reconstruct(dir: &Path, calib: &Path, out: &Path) -> Vec<f32> {
    let o = common::fc()
        .arg("reconstruct")
        .arg(dir)
        .arg("--calib")
        .arg(calib)
        .arg("--out")
        .arg(out)
        .arg("--xyz")
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}: {}",
        dir.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    let (w, h, xyz) = fringecast_io::npy::read_xyz(&out.join("frame_000000_xyz.npy")).unwrap();
    assert_eq!((w, h), (640, 480));
    xyz
}

#[test]
fn png_bmp_tiff_8_and_16_bit_grey_and_rgb_captures_reconstruct_alike() {
    let tmp = tempfile::tempdir().unwrap();
    let rig = default_rig();
    let calib = tmp.path().join("rig.json");
    fringecast_io::write_calibration(&calib, &rig).unwrap();
    let r = Renderer::new(&rig, &set(), RenderOptions::default()).unwrap();
    let f = r.render(&SceneKind::Sphere.build(0.0), 0);
    let (w, h) = (640, 480);
    let grey: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();

    let png8 = tmp.path().join("png8");
    write_capture(
        &png8,
        8,
        "luma",
        "png",
        grey.iter()
            .map(|g| encode_png8(w, h, 1, g, true).unwrap())
            .collect(),
    );
    let rgb_png = tmp.path().join("rgb_png");
    write_capture(
        &rgb_png,
        8,
        "luma",
        "png",
        grey.iter()
            .map(|g| {
                let rgb: Vec<u8> = g.iter().flat_map(|&v| [v, v, v]).collect();
                encode_png8(w, h, 3, &rgb, true).unwrap()
            })
            .collect(),
    );
    let bmp_green = tmp.path().join("bmp_green");
    write_capture(
        &bmp_green,
        8,
        "green",
        "bmp",
        grey.iter()
            .map(|g| {
                // red and blue hold something else entirely: only green may be read
                let rgb: Vec<u8> = g
                    .iter()
                    .enumerate()
                    .flat_map(|(i, &v)| [(i % 251) as u8, v, 255 - v])
                    .collect();
                encode_bmp24(w, h, &rgb)
            })
            .collect(),
    );
    let wide = |g: &&[u8]| g.iter().map(|&v| v as u16 * 257).collect::<Vec<u16>>();
    let png16 = tmp.path().join("png16");
    write_capture(
        &png16,
        16,
        "luma",
        "png",
        grey.iter()
            .map(|g| encode_png_grey16(w, h, &wide(g)).unwrap())
            .collect(),
    );
    let tif16 = tmp.path().join("tif16");
    write_capture(
        &tif16,
        16,
        "luma",
        "tif",
        grey.iter()
            .map(|g| encode_tiff_grey16(w, h, &wide(g)).unwrap())
            .collect(),
    );

    let base = reconstruct(&png8, &calib, &tmp.path().join("out_png8"));
    // the 8-bit result against the ground truth (the foundation's bound)
    let (mut se, mut n, mut valid) = (0.0f64, 0usize, 0usize);
    for i in 0..w * h {
        let t = &f.truth_xyz[3 * i..3 * i + 3];
        let p = &base[3 * i..3 * i + 3];
        if p[2].is_finite() {
            valid += 1;
        }
        if f.lit[i] == 255 && p[2].is_finite() && t[2].is_finite() {
            let e2: f64 = (0..3).map(|k| ((p[k] - t[k]) as f64).powi(2)).sum();
            if e2.sqrt() < 1.0 {
                se += e2;
                n += 1;
            }
        }
    }
    let rms = (se / n as f64).sqrt();
    eprintln!("8-bit PNG: {valid} valid pixels, RMS {rms:.4} mm over {n}");
    assert!(valid > 100_000, "{valid} valid pixels");
    assert!(rms < 0.15, "RMS {rms} mm");

    for (dir, exact) in [
        (&rgb_png, true),
        (&bmp_green, true),
        (&png16, false),
        (&tif16, false),
    ] {
        let name = dir.file_name().unwrap().to_string_lossy().into_owned();
        let xyz = reconstruct(dir, &calib, &tmp.path().join(format!("out_{name}")));
        let (mut differ, mut max_dz) = (0usize, 0f32);
        for i in 0..w * h {
            let (a, b) = (base[3 * i + 2], xyz[3 * i + 2]);
            match (a.is_finite(), b.is_finite()) {
                (true, true) => max_dz = max_dz.max((a - b).abs()),
                (false, false) => {}
                _ => differ += 1,
            }
        }
        eprintln!("{name}: {differ} pixels valid in one only, max |Δz| {max_dz:.2e} mm");
        if exact {
            assert_eq!(differ, 0, "{name}");
            assert_eq!(max_dz, 0.0, "{name}");
        } else {
            assert!(differ <= 50, "{name}: {differ} pixels differ in validity");
            assert!(max_dz < 1e-3, "{name}: max |Δz| {max_dz} mm");
        }
    }
}
