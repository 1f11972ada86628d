//! 10-bit samples (`sample_bits` 10, grey layouts): the round trip returns the phase within the
//! 10-bit quantisation bound (four times tighter than the 8-bit one, and the 8-bit round trip of
//! the same scene exceeds it), the fast kernels match the scalar oracle, 8-bit headers stay as
//! they were, and mismatched or out-of-range input fails clearly.

use fringecast_codec::layout::{decode_image, decode_rows, encode_rows, encode_rows_isa};
use fringecast_codec::layout::{DecodeKernel, EncodeIsa, EncodeKernel};
use fringecast_codec::*;
use fringecast_core::FringeAxis;
use fringecast_geometry::Frame3d;
use fringecast_testkit::*;

fn cfg(layout: FrameLayout, bits: u8) -> EncoderConfig {
    EncoderConfig {
        sample_bits: bits,
        ..EncoderConfig::new(layout, FringeAxis::X, T1, T2)
    }
}

/// Worst |ΔΦ| over the valid pixels of an encode → decode round trip (no video).
fn worst_error(layout: FrameLayout, bits: u8) -> (f32, f64) {
    let c = rig();
    let (w, h) = (c.camera.width, c.camera.height);
    let tex = texture(w, h);
    let scene = sphere_on_plane([20.0, -10.0, 700.0], 70.0, 850.0, 0.1, -0.08);
    let (phase, _) = phase_map(&c, &scene);
    let enc = Encoder::new(&c, &cfg(layout, bits)).unwrap();
    let mut img = EncodedImage::default();
    let st = enc.encode(&phase, Texture::Plane(&tex), &mut img).unwrap();
    assert_eq!(img.bit_depth, bits);
    assert_eq!(img.samples(), enc.geometry().image_bytes());
    if bits == 10 {
        assert!(img.data.is_empty());
        assert!(img.data16.iter().all(|&v| v <= 1023));
    }
    let finite = phase.iter().filter(|p| p.is_finite()).count();
    assert_eq!(st.valid, finite);
    let mut dec = Decoder::new(&c, enc.params()).unwrap();
    let mut out = Frame3d::new(w, h);
    let ds = dec.decode(&img, &mut out).unwrap();
    assert_eq!(ds.valid, finite);
    // Texture: the 8-bit samples come back exactly (stored ×4 in 10 bits).
    let samples: Vec<u8> = dec.texture_samples().iter().map(|&v| v as u8).collect();
    assert_eq!(samples, tex);
    let p = enc.params();
    let eff = if layout == FrameLayout::LumaTilesDual {
        p.scale / p.fine_factor
    } else {
        p.scale
    };
    let mut worst = 0f32;
    for (a, b) in phase.iter().zip(&out.phase) {
        assert_eq!(a.is_finite(), b.is_finite());
        if a.is_finite() {
            worst = worst.max((a - b).abs());
        }
    }
    (worst, eff)
}

#[test]
fn ten_bit_round_trip_is_within_the_ten_bit_bound_and_tighter_than_eight_bits() {
    assert_eq!(quantisation_bound(10), QUANTISATION_BOUND_10);
    assert_eq!(quantisation_bound(8), QUANTISATION_BOUND);
    for layout in [FrameLayout::LumaTiles, FrameLayout::LumaTilesDual] {
        let (w10, eff) = worst_error(layout, 10);
        let (w8, _) = worst_error(layout, 8);
        let b10 = (eff * QUANTISATION_BOUND_10 + 1e-4) as f32;
        let b8 = (eff * QUANTISATION_BOUND + 1e-4) as f32;
        assert!(w10 <= b10, "{layout:?}: 10-bit worst {w10} > bound {b10}");
        assert!(w8 <= b8, "{layout:?}: 8-bit worst {w8} > bound {b8}");
        // the 10-bit samples really are finer: the 8-bit round trip exceeds the 10-bit bound
        assert!(
            w8 > b10,
            "{layout:?}: 8-bit worst {w8} within the 10-bit bound {b10}"
        );
        assert!(w10 < 0.5 * w8, "{layout:?}: 10-bit {w10} vs 8-bit {w8}");
    }
}

#[test]
fn ten_bit_fast_kernels_match_the_scalar_oracle() {
    let c = rig_scaled(4);
    let (w, h) = (c.camera.width, c.camera.height);
    let tex = texture(w, h);
    let scene = sphere_on_plane([-10.0, 5.0, 720.0], 50.0, 800.0, 0.05, 0.02);
    let (mut phase, _) = phase_map(&c, &scene);
    for (i, p) in phase.iter_mut().enumerate() {
        if i % 37 == 0 {
            *p = f32::NAN;
        }
    }
    for layout in [FrameLayout::LumaTiles, FrameLayout::LumaTilesDual] {
        let enc = Encoder::new(&c, &cfg(layout, 10)).unwrap();
        let dec = Decoder::new(&c, enc.params()).unwrap();
        let g = enc.geometry().clone();
        let k = EncodeKernel {
            geometry: &g,
            inv_scale: (1.0 / enc.params().scale) as f32,
            reference: dec.reference(),
            direction: dec.direction(),
            drop_out_of_range: true,
            guard: EDGE_GUARD,
            sentinel: 128,
            texture_mode: TextureMode::Grey,
            fine_factor: enc.params().fine_factor as f32,
        };
        let mut oracle = vec![0u16; g.image_bytes()];
        let st = encode_rows(&k, &phase, Texture::Plane(&tex), 0, &mut oracle);
        assert!(oracle.iter().all(|&v| v <= 1023));
        // sentinel and texture are the 8-bit values ×4
        assert!(oracle.contains(&512));
        let mut whole = EncodedImage::default();
        enc.encode(&phase, Texture::Plane(&tex), &mut whole)
            .unwrap();
        let mut forms = vec![("encode_image".to_string(), whole.data16.clone(), None)];
        for isa in [EncodeIsa::Avx512, EncodeIsa::Avx2, EncodeIsa::Portable] {
            let mut one = vec![0u16; g.image_bytes()];
            match encode_rows_isa(isa, &k, &phase, Texture::Plane(&tex), 0, &mut one) {
                Some(s) => forms.push((format!("{isa:?}"), one, Some(s))),
                None => assert!(!isa.supported()),
            }
        }
        for (what, fast, s) in forms {
            if let Some(s) = s {
                assert_eq!(s, st, "{layout:?} {what}: counts");
            }
            let mut differ = 0;
            for (a, b) in oracle.iter().zip(&fast) {
                assert!(a.abs_diff(*b) <= 1, "{layout:?} {what}: {a} vs {b}");
                differ += usize::from(a != b);
            }
            assert!(
                differ * 1000 < oracle.len(),
                "{layout:?} {what}: {differ} samples differ"
            );
        }
        // decode: the parallel strips equal one scalar pass, bit for bit
        let dk = DecodeKernel {
            geometry: &g,
            reference: dec.reference(),
            direction: dec.direction(),
            min_radius_sq: 63.75 * 63.75,
        };
        let n = w * h;
        let (mut p1, mut f1, mut t1) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
        let (mut p2, mut f2, mut t2) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
        let v1 = decode_rows(&dk, &oracle, 0, &mut p1, &mut f1, &mut t1);
        let v2 = decode_image(&dk, &oracle, &mut p2, &mut f2, &mut t2);
        assert_eq!(v1, v2);
        assert_eq!(v1, st.valid);
        for (a, b) in p1
            .iter()
            .zip(&p2)
            .chain(f1.iter().zip(&f2))
            .chain(t1.iter().zip(&t2))
        {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        // texture back in 8-bit DN
        assert!(t1.iter().zip(&tex).all(|(&a, &b)| a == b as f32));
    }
}

#[test]
fn eight_bit_headers_do_not_change_and_ten_bit_ones_say_so() {
    let c = rig_scaled(4);
    let e8 = Encoder::new(&c, &cfg(FrameLayout::LumaTilesDual, 8)).unwrap();
    let json8 = String::from_utf8(
        FrameHeader {
            params: e8.params().clone(),
            calibration: None,
        }
        .to_json(),
    )
    .unwrap();
    assert!(!json8.contains("sample_bits"), "{json8}");
    let e10 = Encoder::new(&c, &cfg(FrameLayout::LumaTilesDual, 10)).unwrap();
    let h10 = FrameHeader {
        params: e10.params().clone(),
        calibration: None,
    };
    let json10 = String::from_utf8(h10.to_json()).unwrap();
    assert!(json10.contains("\"sample_bits\":10"), "{json10}");
    let back = FrameHeader::from_json(json10.as_bytes(), 1 << 20).unwrap();
    assert_eq!(back.params.sample_bits, 10);
}

#[test]
fn mismatched_depths_and_out_of_range_samples_fail_clearly() {
    let c = rig_scaled(4);
    let (w, h) = (c.camera.width, c.camera.height);
    let tex = texture(w, h);
    let (phase, _) = phase_map(
        &c,
        &sphere_on_plane([0.0, 0.0, 720.0], 50.0, 800.0, 0.0, 0.0),
    );
    // 10 bits need a grey layout; other depths are refused
    for (layout, bits) in [
        (FrameLayout::Paper, 10),
        (FrameLayout::PaperMosaic, 10),
        (FrameLayout::LumaTiles, 12),
        (FrameLayout::LumaTiles, 16),
    ] {
        let e = Encoder::new(&c, &cfg(layout, bits))
            .unwrap_err()
            .to_string();
        assert!(e.contains("sample_bits"), "{e}");
    }
    let e8 = Encoder::new(&c, &cfg(FrameLayout::LumaTiles, 8)).unwrap();
    let e10 = Encoder::new(&c, &cfg(FrameLayout::LumaTiles, 10)).unwrap();
    let (mut i8_, mut i10) = (EncodedImage::default(), EncodedImage::default());
    e8.encode(&phase, Texture::Plane(&tex), &mut i8_).unwrap();
    e10.encode(&phase, Texture::Plane(&tex), &mut i10).unwrap();
    let mut out = Frame3d::new(w, h);
    let mut d8 = Decoder::new(&c, e8.params()).unwrap();
    let mut d10 = Decoder::new(&c, e10.params()).unwrap();
    // a 10-bit image through the 8-bit path, and the other way round
    let e = d8.decode(&i10, &mut out).unwrap_err().to_string();
    assert!(e.contains("bit depth") && e.contains("8-bit"), "{e}");
    let e = d10.decode(&i8_, &mut out).unwrap_err().to_string();
    assert!(e.contains("bit depth") && e.contains("10-bit"), "{e}");
    // a sample above 1023
    let mut bad = i10.clone();
    bad.data16[7] = 1024;
    let e = d10.decode(&bad, &mut out).unwrap_err().to_string();
    assert!(e.contains("0 to 1023") && e.contains("1024"), "{e}");
    // wrong sample count
    let mut short = i10.clone();
    short.data16.pop();
    assert!(d10.decode(&short, &mut out).is_err());
    d10.decode(&i10, &mut out).unwrap();
    // PNG holds 10-bit samples as 16-bit grey (exact round trip); JPEG refuses them; depth
    // mismatches between header and image are errors, and so are samples above 1023
    let h10 = FrameHeader {
        params: e10.params().clone(),
        calibration: None,
    };
    let png = Container::parse("png").unwrap();
    let bytes = write(&h10, &i10, png).unwrap();
    let (hb, ib) = read(&bytes, &Limits::default()).unwrap();
    assert_eq!(hb, h10);
    assert_eq!(ib, i10);
    let e = write(&h10, &i10, Container::parse("jpeg:90").unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("sample bits") && e.contains("JPEG"), "{e}");
    let h8 = FrameHeader {
        params: e8.params().clone(),
        calibration: None,
    };
    let e = write(&h8, &i10, png).unwrap_err().to_string();
    assert!(e.contains("bit depth"), "{e}");
    let e = write(&h10, &i8_, png).unwrap_err().to_string();
    assert!(e.contains("bit depth"), "{e}");
    let mut bad = i10.clone();
    bad.data16[3] = 2000;
    bad.data16[4] = 65535;
    // (the writer stores what it is given; the reader refuses it)
    let badpng = write(&h10, &bad, png).unwrap();
    let e = read(&badpng, &Limits::default()).unwrap_err().to_string();
    assert!(e.contains("0 to 1023") && e.contains("2000"), "{e}");
}
