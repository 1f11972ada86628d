//! Property tests on a reduced rig (64×48 camera, same geometry).

use std::f32::consts::PI;
use std::sync::{Mutex, OnceLock};

use fringecast_codec::layout::EncodeIsa;
use fringecast_codec::*;
use fringecast_core::{Calibration, FringeAxis};
use fringecast_phase::unwrap::{two_frequency_scalar, Direction, TwoFrequency};
use fringecast_testkit::*;
use proptest::prelude::*;

struct Rig {
    calib: Calibration,
    /// Φmin of T1 and of T2.
    pmin_h: Vec<f32>,
    pmin_l: Vec<f32>,
    sign: f32,
    coders: Vec<(Encoder, Mutex<Decoder>)>,
}

fn rig_state() -> &'static Rig {
    static R: OnceLock<Rig> = OnceLock::new();
    R.get_or_init(|| {
        let calib = rig_scaled(10);
        let (pmin_h, inc) = phi_min(&calib, T1);
        let (pmin_l, _) = phi_min(&calib, T2);
        let coders = FrameLayout::ALL
            .into_iter()
            .map(|l| {
                // Random maps are not smooth: no median jump fix.
                let cfg = EncoderConfig {
                    jump_fix: false,
                    ..EncoderConfig::new(l, FringeAxis::X, T1, T2)
                };
                let e = Encoder::new(&calib, &cfg).unwrap();
                let d = Decoder::new(&calib, e.params()).unwrap();
                (e, Mutex::new(d))
            })
            .collect();
        Rig {
            calib,
            pmin_h,
            pmin_l,
            sign: if inc { 1.0 } else { -1.0 },
            coders,
        }
    })
}

fn round_trip(layout: usize, phase: &[f32], container: Container) -> (EncodeStats, Vec<f32>) {
    let r = rig_state();
    let (enc, dec) = &r.coders[layout];
    let n = phase.len();
    let mut img = EncodedImage::default();
    let st = enc
        .encode(phase, Texture::Plane(&vec![77; n]), &mut img)
        .unwrap();
    let header = FrameHeader {
        params: enc.params().clone(),
        calibration: None,
    };
    let bytes = write(&header, &img, container).unwrap();
    let (_, img2) = read(&bytes, &Limits::default()).unwrap();
    let mut out = vec![0f32; n];
    dec.lock().unwrap().decode_phase(&img2, &mut out).unwrap();
    (st, out)
}

/// The quantisation bound on Φ of a layout: `s·B`, or `(s/k)·B` with a fine pair.
/// The fast encoder's image against the oracle's: every sample within 1 DN, and at most one
/// in 500 different at all (only samples on a rounding boundary may differ).
fn within_one_dn(oracle: &[u8], fast: &[u8]) -> Result<(), String> {
    if oracle.len() != fast.len() {
        return Err(format!("{} vs {} samples", oracle.len(), fast.len()));
    }
    let diffs: Vec<i32> = oracle
        .iter()
        .zip(fast)
        .map(|(&a, &b)| a as i32 - b as i32)
        .filter(|d| *d != 0)
        .collect();
    if !diffs.iter().all(|d| d.abs() <= 1) {
        return Err(format!(
            "differs by more than 1 DN: {:?}",
            &diffs[..diffs.len().min(8)]
        ));
    }
    if diffs.len() * 500 > oracle.len() {
        return Err(format!(
            "{} of {} samples differ",
            diffs.len(),
            oracle.len()
        ));
    }
    Ok(())
}

fn bound_of(layout: usize) -> f32 {
    let p = rig_state().coders[layout].0.params();
    let eff = if p.layout == FrameLayout::LumaTilesDual {
        p.scale / p.fine_factor
    } else {
        p.scale
    };
    (eff * QUANTISATION_BOUND) as f32 + 1e-4
}

fn wrap(x: f32) -> f32 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Random (unsmooth) phase maps anywhere inside the decodable range, with random invalid
    /// pixels: every valid pixel decodes within the quantisation bound, invalid stay invalid.
    #[test]
    fn random_maps_inside_the_range_round_trip(
        layout in 0usize..4,
        seed in proptest::collection::vec((0.0f32..1.0, 0u8..10), 64 * 48),
    ) {
        let r = rig_state();
        let s = r.coders[layout].0.params().scale as f32;
        let margin = r.coders[layout].0.params().margin_periods as f32;
        // Stay 0.03 periods clear of the edges (the encoder's guard is 0.021).
        let (lo, hi) = (-margin + 0.03, s - margin - 0.03);
        let phase: Vec<f32> = seed.iter().zip(&r.pmin_h).map(|(&(u, inv), &p)| {
            if inv == 0 { f32::NAN } else { p + r.sign * 2.0 * PI * (lo + u * (hi - lo)) }
        }).collect();
        let (st, out) = round_trip(layout, &phase, Container::parse("png").unwrap());
        prop_assert_eq!(st.out_of_range, 0);
        let bound = bound_of(layout);
        for (a, b) in phase.iter().zip(&out) {
            prop_assert_eq!(a.is_finite(), b.is_finite());
            if a.is_finite() {
                prop_assert!((a - b).abs() <= bound, "{} vs {} (bound {})", a, b, bound);
            }
        }
    }

    /// Simulated captures (noisy wrapped phases of both frequencies, unwrapped by the enhanced
    /// two-frequency method against Φmin of T2): every pixel the capture unwrapped correctly
    /// is decodable, and decodes within the quantisation bound.
    #[test]
    fn every_correctly_captured_pixel_is_decodable(
        layout in 0usize..4,
        seed in proptest::collection::vec((-1.6f32..1.6, 0.0f32..1.0, -1.0f32..1.0, -0.15f32..0.15), 64 * 48),
    ) {
        let r = rig_state();
        let ratio = (T2 / T1) as f32;
        let dir = if r.sign > 0.0 { Direction::Increasing } else { Direction::Decreasing };
        let tf = TwoFrequency::new(T1, T2, dir).unwrap();
        // True phase anywhere from 0.8 periods before Φmin to 0.8 periods after the capture
        // range; low-frequency noise up to 0.33 rad (beyond the 0.298 rad tolerance).
        let mut truth = vec![0f32; seed.len()];
        let mut phi_h = vec![0f32; seed.len()];
        let mut phi_l = vec![0f32; seed.len()];
        for (i, &(a, u, nl, nh)) in seed.iter().enumerate() {
            let x = if a < -1.0 { (a + 1.0) / 0.6 * 0.8 * 2.0 * PI }            // before Φmin
                    else if a > 1.0 { 2.0 * PI * ratio + (a - 1.0) / 0.6 * 0.8 * 2.0 * PI } // after
                    else { u * 2.0 * PI * ratio };
            let t = r.pmin_h[i] + r.sign * x;
            truth[i] = t + nh;
            phi_h[i] = wrap(t + nh);
            phi_l[i] = wrap(t / ratio + nl * 0.33);
        }
        let mut captured = vec![0f32; seed.len()];
        two_frequency_scalar(&tf, &phi_h, &phi_l, &r.pmin_l, &mut captured);
        let correct: Vec<bool> = captured.iter().zip(&truth).map(|(c, t)| (c - t).abs() < 1e-2).collect();
        let (_, out) = round_trip(layout, &captured, Container::parse("png").unwrap());
        let bound = bound_of(layout);
        let mut n_correct = 0;
        for i in 0..seed.len() {
            if correct[i] {
                n_correct += 1;
                prop_assert!(out[i].is_finite(), "pixel {} unwrapped correctly by the capture but not decodable", i);
                prop_assert!((out[i] - captured[i]).abs() <= bound);
            } else if out[i].is_finite() {
                // A wrongly captured pixel is either dropped or decodes to what was encoded.
                prop_assert!((out[i] - captured[i]).abs() <= bound);
            }
        }
        prop_assert!(n_correct > seed.len() / 2);
    }

    /// The parallel fast encoder agrees with the scalar oracle to 1 DN (its sin/cos is within
    /// 4e-7, so only samples on a rounding boundary may differ) and the parallel decoder
    /// agrees with the scalar one bit for bit.
    #[test]
    fn parallel_kernels_equal_scalar(layout in 0usize..4, seed in proptest::collection::vec(0.0f32..1.0, 64 * 48)) {
        let r = rig_state();
        let enc = &r.coders[layout].0;
        let g = enc.geometry().clone();
        let phase: Vec<f32> = seed.iter().zip(&r.pmin_h).map(|(&u, &p)| if u < 0.1 { f32::NAN } else { p + r.sign * 60.0 * u }).collect();
        let tex: Vec<u8> = seed.iter().map(|&u| (u * 255.0) as u8).collect();
        let mut par = EncodedImage::default();
        enc.encode(&phase, Texture::Plane(&tex), &mut par).unwrap();
        // Scalar: one call over the whole image.
        let (reference, direction) = {
            let d = r.coders[layout].1.lock().unwrap();
            (d.reference().to_vec(), d.direction())
        };
        let k = fringecast_codec::layout::EncodeKernel {
            geometry: &g, inv_scale: (1.0 / enc.params().scale) as f32, reference: &reference, direction,
            drop_out_of_range: true, guard: EDGE_GUARD, sentinel: 128, texture_mode: TextureMode::Grey, fine_factor: 4.0,
        };
        let mut scalar = vec![0u8; g.image_bytes()];
        fringecast_codec::layout::encode_rows(&k, &phase, Texture::Plane(&tex), 0, &mut scalar);
        let check = |oracle: &[u8], fast: &[u8], what: &str| within_one_dn(oracle, fast).map_err(|e| TestCaseError::fail(format!("{what}: {e}")));
        check(&scalar, &par.data, "plane texture")?;
        // every compiled form this CPU runs (AVX-512, AVX2, portable), each against the oracle
        for isa in [EncodeIsa::Avx512, EncodeIsa::Avx2, EncodeIsa::Portable] {
            let mut one = vec![0u8; g.image_bytes()];
            let Some(st) = fringecast_codec::layout::encode_rows_isa(isa, &k, &phase, Texture::Plane(&tex), 0, &mut one) else {
                prop_assert!(!isa.supported());
                continue;
            };
            let st_oracle = fringecast_codec::layout::encode_rows(&k, &phase, Texture::Plane(&tex), 0, &mut vec![0u8; g.image_bytes()]);
            prop_assert_eq!(st, st_oracle, "{:?} counts", isa);
            check(&scalar, &one, &format!("{isa:?}"))?;
        }
        // RGB texture (stored as its luma), and f32 texture (rounded and clamped; NaN and
        // out-of-range values included)
        let rgb: Vec<u8> = seed.iter().flat_map(|&u| [(u * 255.0) as u8, (u * 200.0) as u8, (u * 90.0) as u8]).collect();
        let texf: Vec<f32> = seed.iter().map(|&u| if u < 0.02 { f32::NAN } else { u * 300.0 - 20.0 }).collect();
        for (texture, what) in [(Texture::Rgb(&rgb), "RGB texture"), (Texture::PlaneF32(&texf), "f32 texture")] {
            let mut fast = EncodedImage::default();
            enc.encode(&phase, texture, &mut fast).unwrap();
            let mut oracle = vec![0u8; g.image_bytes()];
            fringecast_codec::layout::encode_rows(&k, &phase, texture, 0, &mut oracle);
            check(&oracle, &fast.data, what)?;
        }
        let dk = fringecast_codec::layout::DecodeKernel { geometry: &g, reference: &reference, direction, min_radius_sq: 63.75 * 63.75 };
        let n = g.width * g.height;
        let (mut p1, mut f1, mut t1) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
        let (mut p2, mut f2, mut t2) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
        fringecast_codec::layout::decode_rows(&dk, &par.data, 0, &mut p1, &mut f1, &mut t1);
        fringecast_codec::layout::decode_image(&dk, &par.data, &mut p2, &mut f2, &mut t2);
        prop_assert!(p1.iter().zip(&p2).all(|(a, b)| a.to_bits() == b.to_bits()));
        prop_assert!(f1.iter().zip(&f2).all(|(a, b)| a.to_bits() == b.to_bits()));
        prop_assert!(t1.iter().zip(&t2).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    /// Any truncation or single-byte corruption of a PNG or JPEG frame is an error or decodes
    /// to exactly the original image (never a panic, never a different image).
    #[test]
    fn damaged_files_fail_cleanly(jpeg in proptest::bool::ANY, cut in 0.0f64..1.0, flip in 0.0f64..1.0, bit in 0u8..8, truncate in proptest::bool::ANY) {
        let r = rig_state();
        let enc = &r.coders[0].0;
        let n = 64 * 48;
        let phase: Vec<f32> = r.pmin_h.iter().map(|&p| p + r.sign * 20.0).collect();
        let mut img = EncodedImage::default();
        enc.encode(&phase, Texture::Plane(&vec![90; n]), &mut img).unwrap();
        let header = FrameHeader { params: enc.params().clone(), calibration: Some(r.calib.clone()) };
        let container = if jpeg { Container::parse("jpeg:90").unwrap() } else { Container::parse("png").unwrap() };
        let bytes = write(&header, &img, container).unwrap();
        let (_, good) = read(&bytes, &Limits::default()).unwrap();
        let mut bad = bytes.clone();
        if truncate {
            bad.truncate(((bytes.len() as f64) * cut) as usize);
        } else {
            let i = ((bytes.len() as f64) * flip) as usize % bytes.len();
            bad[i] ^= 1 << bit;
        }
        if let Ok((h, got)) = read(&bad, &Limits::default()) {
            prop_assert_eq!(h, header);
            prop_assert_eq!(got, good);
        }
    }
}
