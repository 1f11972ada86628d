//! PNG and JPEG round trips on the full-size rig with scenes at 620–900 mm.

use fringecast_codec::*;
use fringecast_core::{CfaPattern, FringeAxis};
use fringecast_geometry::Frame3d;
use fringecast_testkit::*;

struct Case {
    phase: Vec<f32>,
    tex: Vec<u8>,
}

fn scenes() -> Vec<(&'static str, Case)> {
    let c = rig();
    let (w, h) = (c.camera.width, c.camera.height);
    let tex = texture(w, h);
    let sphere = sphere_on_plane([20.0, -10.0, 700.0], 70.0, 850.0, 0.1, -0.08);
    let tilted = sphere_on_plane([0.0, 0.0, -1e6], 1.0, 750.0, -0.4, 0.25); // tilted plane only
    let near = sphere_on_plane([-40.0, 30.0, 690.0], 70.0, 640.0, 0.0, 0.0); // sphere at 620 mm
    [
        ("sphere_on_plane", sphere),
        ("tilted_plane", tilted),
        ("near_sphere", near),
    ]
    .into_iter()
    .map(|(n, s)| {
        let (phase, depth) = phase_map(&c, &s);
        let zs: Vec<f64> = depth.iter().copied().filter(|z| z.is_finite()).collect();
        let (lo, hi) = zs
            .iter()
            .fold((f64::MAX, f64::MIN), |a, &z| (a.0.min(z), a.1.max(z)));
        assert!(lo >= 615.0 && hi <= 905.0, "{n}: depths {lo}..{hi}");
        (
            n,
            Case {
                phase,
                tex: tex.clone(),
            },
        )
    })
    .collect()
}

fn cfg(layout: FrameLayout, texture: TextureMode) -> EncoderConfig {
    EncoderConfig {
        texture,
        ..EncoderConfig::new(layout, FringeAxis::X, T1, T2)
    }
}

#[test]
fn png_round_trip_is_within_the_quantisation_bound_with_no_order_errors() {
    let c = rig();
    let (w, h) = (c.camera.width, c.camera.height);
    let n = w * h;
    let bayer = TextureMode::Bayer {
        cfa: CfaPattern::Rggb,
    };
    for (name, case) in scenes() {
        for layout in FrameLayout::ALL {
            for tm in [TextureMode::Grey, bayer] {
                let enc = Encoder::new(&c, &cfg(layout, tm)).unwrap();
                let s = enc.params().scale;
                assert!((s - (T2 / T1 + 1.1)).abs() < 1e-12);
                let mut img = EncodedImage::default();
                let st = enc
                    .encode(&case.phase, Texture::Plane(&case.tex), &mut img)
                    .unwrap();
                let finite = case.phase.iter().filter(|p| p.is_finite()).count();
                assert_eq!(st.out_of_range, 0, "{name}");
                assert_eq!(st.valid, finite);
                let header = FrameHeader {
                    params: enc.params().clone(),
                    calibration: Some(c.clone()),
                };
                let bytes = write(&header, &img, Container::parse("png").unwrap()).unwrap();
                let (h2, img2) = read(&bytes, &Limits::default()).unwrap();
                assert_eq!(h2, header);
                assert_eq!(img2, img, "PNG is lossless");

                let mut dec = Decoder::new(&c, &h2.params).unwrap();
                let mut out = Frame3d::new(w, h);
                let ds = dec.decode(&img2, &mut out).unwrap();
                assert_eq!(ds.valid, finite);
                assert_eq!(ds.jump_fixed, 0);
                let eff = if layout == FrameLayout::LumaTilesDual {
                    s / enc.params().fine_factor
                } else {
                    s
                };
                let bound = (eff * QUANTISATION_BOUND + 1e-4) as f32;
                let mut worst = 0f32;
                let mut order_errors = 0;
                for i in 0..n {
                    let (a, b) = (case.phase[i], out.phase[i]);
                    assert_eq!(
                        a.is_finite(),
                        b.is_finite(),
                        "{name} {layout:?}: validity of pixel {i}"
                    );
                    if a.is_finite() {
                        let d = (a - b).abs();
                        worst = worst.max(d);
                        order_errors += usize::from(d > std::f32::consts::PI * s as f32);
                    }
                }
                assert_eq!(order_errors, 0);
                assert!(
                    worst <= bound,
                    "{name} {layout:?}: worst |ΔΦ| {worst} > bound {bound}"
                );
                // Texture: exact samples; grey → R = G = B, Bayer → demosaic of the same samples.
                let samples: Vec<u8> = dec.texture_samples().iter().map(|&v| v as u8).collect();
                assert_eq!(samples, case.tex);
                if tm == TextureMode::Grey {
                    assert!(out
                        .texture
                        .chunks_exact(3)
                        .zip(&case.tex)
                        .all(|(p, &t)| p == [t, t, t]));
                } else {
                    let raw: Vec<f32> = case.tex.iter().map(|&v| v as f32).collect();
                    let mut want = vec![0u8; 3 * n];
                    fringecast_phase::demosaic::demosaic_mhc(
                        &raw,
                        w,
                        h,
                        CfaPattern::Rggb,
                        1.0,
                        &mut want,
                    )
                    .unwrap();
                    assert_eq!(out.texture, want);
                }
                // 3D against the uncompressed reconstruction.
                let reference = xyz_of(&c, &case.phase);
                let e = compare(&reference, &out.xyz, w, h, 2).unwrap();
                assert_eq!(e.outliers, 0);
                assert_eq!(e.missing, 0);
                assert_eq!(e.extra, 0);
                let mm = if layout == FrameLayout::LumaTilesDual {
                    0.25
                } else {
                    1.0
                };
                assert!(
                    e.dist.mean < 0.3 * mm && e.max_dist < mm,
                    "{name} {layout:?}: {e:?}"
                );
                if tm == TextureMode::Grey {
                    eprintln!(
                        "PNG {name:16} {:12} {:>7} B  worst |ΔΦ| {worst:.4} rad (bound {bound:.4})  mean|Δz| {:.4} mm  mean dist {:.4} ± {:.4} mm  max {:.3}",
                        layout.name(),
                        bytes.len(),
                        e.abs_dz.mean,
                        e.dist.mean,
                        e.dist.std,
                        e.max_dist
                    );
                }
            }
        }
    }
}

/// Pixels at both ends of the capture's range (just inside `Φmin − π` and
/// `Φmin + 2π·T2/T1 + π`) decode to the right fringe order.
#[test]
fn both_ends_of_the_capture_range_decode() {
    let c = rig();
    let (w, h) = (c.camera.width, c.camera.height);
    let (pmin, inc) = phi_min(&c, T1);
    let sign = if inc { 1.0f32 } else { -1.0 };
    let r = (T2 / T1) as f32;
    let pi = std::f32::consts::PI;
    for edge in [-pi + 1e-3, 2.0 * pi * r + pi - 1e-3, 0.0, 2.0 * pi * r] {
        let phase: Vec<f32> = pmin.iter().map(|&p| p + sign * edge).collect();
        let enc = Encoder::new(&c, &cfg(FrameLayout::Paper, TextureMode::Grey)).unwrap();
        let mut img = EncodedImage::default();
        let st = enc
            .encode(&phase, Texture::Plane(&vec![0; w * h]), &mut img)
            .unwrap();
        assert_eq!((st.valid, st.out_of_range), (w * h, 0), "edge {edge}");
        let mut dec = Decoder::new(&c, enc.params()).unwrap();
        let mut out = vec![0f32; w * h];
        dec.decode_phase(&img, &mut out).unwrap();
        let bound = (enc.params().scale * QUANTISATION_BOUND + 1e-4) as f32;
        let worst = phase
            .iter()
            .zip(&out)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(worst <= bound, "edge {edge}: {worst}");
    }
    // Beyond the decodable range the encoder drops pixels instead of writing a wrong order.
    let phase: Vec<f32> = pmin.iter().map(|&p| p - sign * 1.2 * pi).collect();
    let enc = Encoder::new(&c, &cfg(FrameLayout::Paper, TextureMode::Grey)).unwrap();
    let mut img = EncodedImage::default();
    let st = enc
        .encode(&phase, Texture::Plane(&vec![0; w * h]), &mut img)
        .unwrap();
    assert_eq!((st.valid, st.out_of_range), (0, w * h));
}

#[test]
fn jpeg_decodes_with_bounded_error() {
    let c = rig();
    let (w, h) = (c.camera.width, c.camera.height);
    let (_, case) = scenes().into_iter().next().unwrap();
    let reference = xyz_of(&c, &case.phase);
    let obj = {
        let mut f = Frame3d::new(w, h);
        f.phase.copy_from_slice(&case.phase);
        f.xyz.copy_from_slice(&reference);
        obj_bytes(&f, None).unwrap().0.len()
    };
    // (layout, container, max mean 3D error mm, max outlier fraction, max texture MAE)
    // Measured (sphere on plane, busy texture): paper q100 0.44 mm / 9 % outliers, q95 0.59 /
    // 17 %, q90 4:2:0 1.6 / 57 %; luma_tiles q100 0.20 / 0.3 %, q95 0.25 / 1.4 %, q85 0.35 /
    // 2.7 %; paper_mosaic q95 0.47 / 10 %, q90 4:2:0 0.99 / 30 %; luma_tiles_dual q100 0.056 /
    // 0 %, q95 0.070 / 0.03 %, q85 0.156 / 0.5 %.
    let cases = [
        (FrameLayout::Paper, "jpeg:100", 0.6, 0.15, 2.0),
        (FrameLayout::Paper, "jpeg:95", 0.8, 0.25, 4.0),
        (FrameLayout::Paper, "jpeg:90:420", 3.0, 0.7, 12.0),
        (FrameLayout::LumaTiles, "jpeg:100", 0.3, 0.01, 1.0),
        (FrameLayout::LumaTiles, "jpeg:95", 0.35, 0.03, 2.0),
        (FrameLayout::LumaTiles, "jpeg:85", 0.5, 0.05, 3.0),
        (FrameLayout::PaperMosaic, "jpeg:95", 0.65, 0.15, 2.0),
        (FrameLayout::PaperMosaic, "jpeg:90:420", 1.5, 0.4, 3.0),
        (FrameLayout::LumaTilesDual, "jpeg:100", 0.1, 0.001, 1.0),
        (FrameLayout::LumaTilesDual, "jpeg:95", 0.12, 0.002, 2.0),
        (FrameLayout::LumaTilesDual, "jpeg:85", 0.25, 0.01, 3.0),
    ];
    for (layout, spec, max_mean, max_out, max_tex) in cases {
        let enc = Encoder::new(&c, &cfg(layout, TextureMode::Grey)).unwrap();
        let mut img = EncodedImage::default();
        enc.encode(&case.phase, Texture::Plane(&case.tex), &mut img)
            .unwrap();
        let header = FrameHeader {
            params: enc.params().clone(),
            calibration: None,
        };
        let bytes = write(&header, &img, Container::parse(spec).unwrap()).unwrap();
        let (hdr, frame, st) = decode_frame_bytes(&bytes, Some(&c), &Limits::default()).unwrap();
        assert_eq!(hdr.params, *enc.params());
        let e = compare(&reference, &frame.xyz, w, h, 2).unwrap();
        let tex_err = frame
            .texture
            .chunks_exact(3)
            .zip(&case.tex)
            .map(|(p, &t)| (p[0] as f64 - t as f64).abs())
            .sum::<f64>()
            / (w * h) as f64;
        eprintln!(
            "{:12} {spec:12} {:>7} B ratio {:6.1}:1  valid {}  jump-fixed {}  mean|Δz| {:.3}±{:.3} mm  mean dist {:.3}±{:.3} mm  outliers {} missing {} extra {}  texture MAE {tex_err:.2} DN",
            layout.name(),
            bytes.len(),
            obj as f64 / bytes.len() as f64,
            st.valid,
            st.jump_fixed,
            e.abs_dz.mean,
            e.abs_dz.std,
            e.dist.mean,
            e.dist.std,
            e.outliers,
            e.missing,
            e.extra
        );
        assert!(e.dist.mean < max_mean, "{layout:?} {spec}: {e:?}");
        assert!(
            (e.outliers as f64) < max_out * e.compared as f64,
            "{layout:?} {spec}: {e:?}"
        );
        assert!(
            (e.missing as f64) < 0.01 * e.eroded_valid as f64,
            "{layout:?} {spec}: {e:?}"
        );
        assert!(
            tex_err < max_tex,
            "{layout:?} {spec}: texture MAE {tex_err}"
        );
    }
}

#[test]
fn frame_api_and_embedded_calibration() {
    let c = rig();
    let (w, h) = (c.camera.width, c.camera.height);
    let (_, case) = scenes().into_iter().nth(1).unwrap();
    let mut frame = Frame3d::new(w, h);
    frame.phase.copy_from_slice(&case.phase);
    frame.xyz = xyz_of(&c, &case.phase);
    for (i, t) in case.tex.iter().enumerate() {
        frame.texture[3 * i..3 * i + 3].copy_from_slice(&[*t, *t, *t]);
    }
    let cfg = cfg(FrameLayout::LumaTiles, TextureMode::Grey);
    let (bytes, st) =
        encode_frame_bytes(&c, &cfg, &frame, Container::parse("png").unwrap(), true).unwrap();
    assert_eq!(st.valid, frame.valid_count());
    let (hdr, out, _) = decode_frame_bytes(&bytes, None, &Limits::default()).unwrap();
    assert_eq!(hdr.calibration.as_ref(), Some(&c));
    assert_eq!(out.texture, frame.texture);
    let e = compare(&frame.xyz, &out.xyz, w, h, 2).unwrap();
    assert_eq!(e.outliers, 0);
    // A second decode into the same frame reuses it.
    let (hdr, img) = read(&bytes, &Limits::default()).unwrap();
    let mut dec = Decoder::new(&c, &hdr.params).unwrap();
    let mut again = out.clone();
    dec.decode(&img, &mut again).unwrap();
    assert_eq!(again.texture, out.texture);
    assert!(again
        .xyz
        .iter()
        .zip(&out.xyz)
        .all(|(a, b)| a.to_bits() == b.to_bits()));
}
