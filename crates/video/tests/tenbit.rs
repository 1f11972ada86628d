//! The `…10s` pixel modes: 10-bit samples of a `sample_bits` 10 grey layout go into 10-bit
//! video as they are (no ×4) and come back as they are: lossless H.264 (`gray10s`) and HEVC
//! (`yuv420p10s`) are bit-exact, lossy AV1 / HEVC Main 10 decode the phase within the codec
//! bound with no fringe-order error, and mixing depths fails clearly.

mod common;
use fringecast_codec::*;
use fringecast_core::FringeAxis;
use fringecast_testkit::*;
use fringecast_video::*;

fn sequence(layout: FrameLayout, bits: u8, n: usize) -> (Encoder, Vec<EncodedImage>) {
    common::sequence_with(
        &EncoderConfig {
            sample_bits: bits,
            ..EncoderConfig::new(layout, FringeAxis::X, T1, T2)
        },
        n,
    )
}

fn encode_all(cfg: &VideoConfig, images: &[EncodedImage]) -> Vec<AccessUnit> {
    let mut enc = VideoEncoder::new(cfg).unwrap();
    let mut aus = Vec::new();
    for (i, img) in images.iter().enumerate() {
        enc.encode(img, cfg.pts_of(i as u64), &mut aus).unwrap();
    }
    enc.flush(&mut aus).unwrap();
    aus
}

fn decode_all(
    codec: Codec,
    g: &LayoutGeometry,
    bits: u8,
    aus: &[AccessUnit],
) -> Result<Vec<EncodedImage>, VideoError> {
    let mut dec = VideoDecoder::for_codec(codec, g)?;
    dec.set_sample_bits(bits)?;
    let mut out = Vec::new();
    let mut img = EncodedImage::default();
    for au in aus {
        dec.send(&au.data, au.pts)?;
        while dec.receive(&mut img)?.is_some() {
            out.push(img.clone());
        }
    }
    dec.send_eof()?;
    while dec.receive(&mut img)?.is_some() {
        out.push(img.clone());
    }
    Ok(out)
}

fn config(spec: &str, g: &LayoutGeometry) -> VideoConfig {
    let mut c = VideoSpec::parse(spec).unwrap().config(g, 30.0);
    c.keyint = 4;
    c
}

/// Mean and worst |ΔΦ| (rad) between the phase of the decoded and the original images.
fn phase_error(enc: &Encoder, a: &[EncodedImage], b: &[EncodedImage]) -> (f64, f32) {
    let calib = rig_scaled(4);
    let mut dec = Decoder::new(&calib, enc.params()).unwrap();
    let n = calib.camera.width * calib.camera.height;
    let (mut want, mut got) = (vec![0f32; n], vec![0f32; n]);
    let (mut both, mut worst, mut sum) = (0usize, 0f32, 0f64);
    assert_eq!(a.len(), b.len(), "every frame decodes");
    for (x, y) in a.iter().zip(b) {
        dec.decode_phase(x, &mut want).unwrap();
        dec.decode_phase(y, &mut got).unwrap();
        for (p, q) in want.iter().zip(&got) {
            if p.is_finite() && q.is_finite() {
                both += 1;
                worst = worst.max((p - q).abs());
                sum += (p - q).abs() as f64;
            }
        }
    }
    assert!(both > a.len() * n / 3, "{both} pixels in common");
    (sum / both as f64, worst)
}

#[test]
fn lossless_ten_bit_samples_are_bit_exact() {
    for (layout, spec) in [
        (
            FrameLayout::LumaTiles,
            "h264:lossless:pix=gray10s:preset=ultrafast",
        ),
        (
            FrameLayout::LumaTilesDual,
            "h264:lossless:pix=gray10s:preset=ultrafast",
        ),
        (
            FrameLayout::LumaTilesDual,
            "hevc10:lossless:pix=yuv420p10s:preset=ultrafast",
        ),
    ] {
        let (enc, images) = sequence(layout, 10, 6);
        let g = enc.geometry().clone();
        let cfg = config(spec, &g);
        assert_eq!(cfg.pixel.sample_bits(), 10);
        let aus = encode_all(&cfg, &images);
        let back = decode_all(cfg.codec, &g, 10, &aus).unwrap();
        assert_eq!(
            back, images,
            "{layout:?} {spec}: lossless must return the 10-bit samples"
        );
        assert!(back.iter().all(|b| b.bit_depth == 10 && b.data.is_empty()));
        // the samples use the 10-bit range (not 8-bit ×4)
        assert!(back[0].data16.iter().any(|v| v % 4 != 0));
    }
}

/// The stated bound of `tests/codecs.rs` (mean |ΔΦ| as a fraction of `s` at CRF 20/30).
const BOUND: f64 = 0.012;

#[test]
fn lossy_ten_bit_samples_decode_within_the_codec_bound() {
    let (enc10, images10) = sequence(FrameLayout::LumaTiles, 10, 8);
    let (enc8, images8) = sequence(FrameLayout::LumaTiles, 8, 8);
    let g = enc10.geometry().clone();
    let s = enc10.params().scale as f32;
    for (ten, eight) in [
        ("av110:crf=30:pix=yuv420p10s", "av110:crf=30"),
        (
            "hevc10:crf=20:preset=ultrafast:pix=yuv420p10s",
            "hevc10:crf=20:preset=ultrafast",
        ),
    ] {
        let c10 = config(ten, &g);
        let aus = encode_all(&c10, &images10);
        let back = decode_all(c10.codec, &g, 10, &aus).unwrap();
        let (mean, worst) = phase_error(&enc10, &images10, &back);
        let bytes: usize = aus.iter().map(|a| a.data.len()).sum();
        let c8 = config(eight, &g);
        let aus8 = encode_all(&c8, &images8);
        let back8 = decode_all(c8.codec, &g, 8, &aus8).unwrap();
        let (mean8, _) = phase_error(&enc8, &images8, &back8);
        let bytes8: usize = aus8.iter().map(|a| a.data.len()).sum();
        eprintln!(
            "{ten}: {bytes} bytes, mean |ΔΦ| {mean:.4} rad, worst {worst:.3}; \
             {eight} (×4): {bytes8} bytes, mean {mean8:.4}"
        );
        assert!(
            worst < std::f32::consts::PI * s,
            "{ten}: worst |ΔΦ| {worst}"
        );
        assert!(mean < BOUND * s as f64, "{ten}: mean |ΔΦ| {mean}");
    }
}

#[test]
fn mixing_sample_depths_fails_clearly() {
    let (enc10, images10) = sequence(FrameLayout::LumaTiles, 10, 4);
    let (_, images8) = sequence(FrameLayout::LumaTiles, 8, 4);
    let g = enc10.geometry().clone();
    // 8-bit images into a 10-bit-sample mode, 10-bit ones into the ×4 mode
    for (spec, img) in [
        ("h264:lossless:pix=gray10s:preset=ultrafast", &images8[0]),
        ("h264:lossless:pix=gray10:preset=ultrafast", &images10[0]),
        ("h264:lossless:pix=gray:preset=ultrafast", &images10[0]),
    ] {
        let cfg = config(spec, &g);
        let mut enc = VideoEncoder::new(&cfg).unwrap();
        let e = enc.encode(img, 0, &mut Vec::new()).unwrap_err().to_string();
        assert!(e.contains("bit depth"), "{spec}: {e}");
    }
    // RGB layouts have no 10-bit samples
    let gp = FrameLayout::Paper.geometry(64, 48);
    for pix in ["gray10s", "yuv420p10s"] {
        let cfg = config(&format!("h264:crf=20:pix={pix}"), &gp);
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("RGB layout"), "{pix}: {e}");
        let mut dec = VideoDecoder::for_codec(Codec::H264, &gp).unwrap();
        assert!(dec.set_sample_bits(10).is_err());
    }
    // an 8-bit stream read as 10-bit samples is refused
    let c8 = config("h264:lossless:pix=gray:preset=ultrafast", &g);
    let aus8 = encode_all(&c8, &images8);
    let e = decode_all(Codec::H264, &g, 10, &aus8)
        .unwrap_err()
        .to_string();
    assert!(e.contains("10-bit"), "{e}");
    // a 10-bit-sample stream read by an 8-bit path gives 8-bit images, which the frame decoder
    // (whose header says 10 bits) refuses
    let c10 = config("h264:lossless:pix=gray10s:preset=ultrafast", &g);
    let aus10 = encode_all(&c10, &images10);
    let back = decode_all(Codec::H264, &g, 8, &aus10).unwrap();
    assert!(back.iter().all(|b| b.bit_depth == 8));
    let calib = rig_scaled(4);
    let mut dec = Decoder::new(&calib, enc10.params()).unwrap();
    let mut phase = vec![0f32; calib.camera.width * calib.camera.height];
    let e = dec
        .decode_phase(&back[0], &mut phase)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bit depth") && e.contains("10-bit"), "{e}");
    // parse: the new names
    assert_eq!(PixelMode::parse("gray10s").unwrap(), PixelMode::Gray10s);
    assert_eq!(PixelMode::parse("yuv420p10s").unwrap().sample_bits(), 10);
    assert_eq!(PixelMode::parse("yuv420p10").unwrap().sample_bits(), 8);
}
