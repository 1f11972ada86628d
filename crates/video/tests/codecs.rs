//! HEVC (libx265, Main and Main 10) and AV1 (libsvtav1, 8 and 10 bits) beside H.264: lossy
//! round trips decode the phase within each codec's stated bound with no fringe-order error,
//! every key frame carries its codec's parameters (a stream decodes from any key frame),
//! codec strings follow the parameters, HEVC lossless is bit-exact, HEVC records into fMP4,
//! and bad specifications fail clearly.

mod common;
use fringecast_codec::*;
use fringecast_testkit::*;
use fringecast_video::fmp4::*;
use fringecast_video::*;

use common::sequence;

fn encode_all(cfg: &VideoConfig, images: &[EncodedImage]) -> (VideoEncoder, Vec<AccessUnit>) {
    let mut enc = VideoEncoder::new(cfg).unwrap();
    let mut aus = Vec::new();
    for (i, img) in images.iter().enumerate() {
        enc.encode(img, cfg.pts_of(i as u64), &mut aus).unwrap();
    }
    enc.flush(&mut aus).unwrap();
    (enc, aus)
}

fn decode_all(codec: Codec, g: &LayoutGeometry, aus: &[AccessUnit]) -> Vec<(i64, EncodedImage)> {
    let mut dec = VideoDecoder::for_codec(codec, g).unwrap();
    let mut out = Vec::new();
    let mut img = EncodedImage::default();
    for au in aus {
        dec.send(&au.data, au.pts).unwrap();
        while let Some(pts) = dec.receive(&mut img).unwrap() {
            out.push((pts, img.clone()));
        }
    }
    dec.send_eof().unwrap();
    while let Some(pts) = dec.receive(&mut img).unwrap() {
        out.push((pts, img.clone()));
    }
    out
}

fn config(spec: &str, g: &LayoutGeometry) -> VideoConfig {
    let mut c = VideoSpec::parse(spec).unwrap().config(g, 30.0);
    c.keyint = 4;
    c
}

/// Mean and worst |ΔΦ| (rad) between the phase of the decoded and the original images.
fn phase_error(enc: &Encoder, a: &[EncodedImage], b: &[(i64, EncodedImage)]) -> (f64, f32) {
    let calib = rig_scaled(4);
    let mut dec = Decoder::new(&calib, enc.params()).unwrap();
    let n = calib.camera.width * calib.camera.height;
    let (mut want, mut got) = (vec![0f32; n], vec![0f32; n]);
    let (mut both, mut worst, mut sum) = (0usize, 0f32, 0f64);
    assert_eq!(a.len(), b.len(), "every frame decodes");
    for (x, (_, y)) in a.iter().zip(b) {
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

/// The stated bounds (docs/streaming.md, "Codecs"): mean |ΔΦ| at CRF 20 (H.264/HEVC) or 30
/// (AV1) on `luma_tiles`, as a fraction of the scale `s`; never a fringe-order error.
const BOUND: f64 = 0.012;

#[test]
fn every_codec_round_trips_the_phase_within_its_bound() {
    let (enc, images) = sequence(FrameLayout::LumaTiles, 8);
    let g = enc.geometry().clone();
    let s = enc.params().scale as f32;
    let mut means = std::collections::HashMap::new();
    for spec in [
        "h264:crf=20:preset=ultrafast",
        "hevc:crf=20:preset=ultrafast",
        "hevc10:crf=20:preset=ultrafast",
        "av1:crf=30",
        "av110:crf=30",
        "av1:crf=30:zerolatency",
        "hevc:crf=20:preset=ultrafast:zerolatency",
    ] {
        let cfg = config(spec, &g);
        let (_, aus) = encode_all(&cfg, &images);
        assert_eq!(aus.len(), images.len(), "{spec}: one access unit per frame");
        let keys: Vec<bool> = aus.iter().map(|a| a.key).collect();
        assert!(
            keys[0] && keys[4],
            "{spec}: key frames every 4 frames: {keys:?}"
        );
        let back = decode_all(cfg.codec, &g, &aus);
        for (i, (pts, _)) in back.iter().enumerate() {
            assert_eq!(*pts, cfg.pts_of(i as u64), "{spec}: presentation order");
        }
        let (mean, worst) = phase_error(&enc, &images, &back);
        let bytes: usize = aus.iter().map(|a| a.data.len()).sum();
        eprintln!("{spec}: {bytes} bytes, mean |ΔΦ| {mean:.4} rad, worst {worst:.3}");
        assert!(
            worst < std::f32::consts::PI * s,
            "{spec}: worst |ΔΦ| {worst}"
        );
        assert!(mean < BOUND * s as f64, "{spec}: mean |ΔΦ| {mean}");
        means.insert(spec, mean);
    }
    // (the 10-bit forms carry 8-bit samples ×4: at the same CRF no worse than 8-bit)
    assert!(means["hevc10:crf=20:preset=ultrafast"] <= means["hevc:crf=20:preset=ultrafast"] * 1.1);
    assert!(means["av110:crf=30"] <= means["av1:crf=30"] * 1.1);
}

#[test]
fn key_frames_carry_the_parameters_and_streams_decode_from_any_key_frame() {
    let (enc, images) = sequence(FrameLayout::LumaTiles, 8);
    let g = enc.geometry().clone();
    for spec in ["hevc:crf=24:preset=ultrafast", "av110:crf=35:zerolatency"] {
        let cfg = config(spec, &g);
        let (venc, aus) = encode_all(&cfg, &images);
        // from the second GOP on, alone
        let tail: Vec<AccessUnit> = aus[4..].to_vec();
        assert!(tail[0].key);
        let back = decode_all(cfg.codec, &g, &tail);
        assert_eq!(back.len(), 4, "{spec}: the second GOP decodes alone");
        match cfg.codec {
            Codec::Hevc => {
                for au in aus.iter().filter(|a| a.key) {
                    let types: Vec<u8> = nal::split_annexb(&au.data)
                        .iter()
                        .map(|n| (n[0] >> 1) & 0x3f)
                        .collect();
                    assert_eq!(types[0], 35, "{spec}: an AUD first: {types:?}");
                    assert_eq!(
                        &types[1..4],
                        &[32, 33, 34],
                        "{spec}: VPS, SPS, PPS: {types:?}"
                    );
                }
                let track = TrackConfig::of_encoder(&venc).unwrap();
                let cs = track.codec_string().unwrap();
                assert!(cs.starts_with("hvc1.1."), "{spec}: {cs}");
            }
            Codec::Av1 => {
                for au in aus.iter().filter(|a| a.key) {
                    let kinds: Vec<u8> = obu::split(&au.data)
                        .unwrap()
                        .iter()
                        .map(|o| o.kind)
                        .collect();
                    assert!(
                        kinds.contains(&obu::OBU_SEQUENCE_HEADER),
                        "{spec}: {kinds:?}"
                    );
                }
                let cs = obu::codec_string(venc.extradata()).unwrap();
                assert!(
                    cs.starts_with("av01.0.") && cs.ends_with(".10"),
                    "{spec}: {cs}"
                );
                let track = TrackConfig::of_encoder(&venc).unwrap();
                assert_eq!(track.codec, VideoCodec::Av1);
                assert_eq!(track.codec_string().unwrap(), cs);
            }
            Codec::H264 => unreachable!(),
        }
    }
    // Main 10: profile 2 in the codec string
    let (venc, _) = encode_all(&config("hevc10:crf=24:preset=ultrafast", &g), &images);
    let cs = TrackConfig::of_encoder(&venc)
        .unwrap()
        .codec_string()
        .unwrap();
    assert!(cs.starts_with("hvc1.2."), "{cs}");
    let (venc, _) = encode_all(&config("av1:crf=35", &g), &images);
    let cs = obu::codec_string(venc.extradata()).unwrap();
    assert!(cs.starts_with("av01.0.") && cs.ends_with(".08"), "{cs}");
}

#[test]
fn hevc_lossless_is_bit_exact_and_records_into_fmp4() {
    let (enc, images) = sequence(FrameLayout::LumaTiles, 6);
    let g = enc.geometry().clone();
    let cfg = config("hevc:lossless:preset=ultrafast", &g);
    let (venc, aus) = encode_all(&cfg, &images);
    let back = decode_all(Codec::Hevc, &g, &aus);
    assert_eq!(back.len(), images.len());
    for (i, ((_, b), a)) in back.iter().zip(&images).enumerate() {
        assert!(a.data == b.data, "frame {i} differs after HEVC lossless");
    }
    // into fMP4 and back: the same access units' pictures
    let track = TrackConfig::of_encoder(&venc).unwrap();
    let mut m = Fmp4Muxer::new(track).unwrap();
    let init = m.init_segment(None);
    let mut file = init.clone();
    for au in &aus {
        m.push(au).unwrap();
        while let Some(f) = m.fragment() {
            file.extend_from_slice(&f.bytes);
        }
    }
    for f in m.finish().unwrap() {
        file.extend_from_slice(&f.bytes);
    }
    let r = Fmp4Reader::parse(&init, &Fmp4Limits::default()).unwrap();
    assert_eq!(r.codec(), fringecast_video::fmp4::VideoCodec::Hevc);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("hevc.mp4");
    std::fs::write(&path, &file).unwrap();
    // ffmpeg reads it back to the same pictures (the recording is a standard hvc1 fMP4)
    let out = dir.path().join("y.gray");
    let st = std::process::Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(&path)
        .args(["-f", "rawvideo", "-pix_fmt", "gray"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success());
    let raw = std::fs::read(&out).unwrap();
    let plane = g.image_width * g.image_height;
    assert_eq!(raw.len(), plane * images.len());
    for (i, a) in images.iter().enumerate() {
        assert!(raw[i * plane..(i + 1) * plane] == a.data[..], "frame {i}");
    }
}

#[test]
fn bad_specifications_fail_clearly() {
    let (enc, _) = sequence(FrameLayout::LumaTiles, 1);
    let g = enc.geometry().clone();
    for (spec, want) in [
        ("vp9:crf=20", "unknown codec"),
        ("av1:crf=64", "CRF must be 0–63"),
        ("hevc:crf=52", "CRF must be 0–51"),
        ("av1", "give lossless or crf=N"),
    ] {
        let e = VideoSpec::parse(spec).unwrap_err().to_string();
        assert!(e.contains(want), "{spec}: {e}");
    }
    for (spec, want) in [
        ("av1:lossless", "no lossless"),
        ("hevc:crf=20:pix=gray", "yuv420p or yuv420p10"),
        ("av1:crf=20:preset=fast", "SVT-AV1 preset"),
    ] {
        let cfg = VideoSpec::parse(spec).unwrap().config(&g, 30.0);
        let e = VideoEncoder::new(&cfg).unwrap_err().to_string();
        assert!(e.contains(want), "{spec}: {e}");
    }
    // the x265=/svtav1= tail reaches the encoder (a bad one fails opening it, named)
    let cfg = VideoSpec::parse("hevc:crf=20:x265=no-such-option=1")
        .unwrap()
        .config(&g, 30.0);
    assert_eq!(cfg.x264_params, "no-such-option=1");
    // an AV1 encoder that encoded nothing flushes and drops without hanging (libsvtav1 does
    // when it ends a stream of no frames)
    let av1 = VideoSpec::parse("av1:crf=40").unwrap().config(&g, 30.0);
    let mut e = VideoEncoder::new(&av1).unwrap();
    let mut none = Vec::new();
    e.flush(&mut none).unwrap();
    assert!(none.is_empty());
    drop(e);
    drop(VideoEncoder::new(&av1).unwrap());
    // AV1 is refused in an MPEG-TS segmenter's codecs; its config names the codec
    assert!(!Codec::Av1.in_ts() && !Codec::Hevc.in_ts() && Codec::H264.in_ts());
    let j = serde_json::to_value(&cfg).unwrap();
    assert_eq!(j["codec"], "hevc");
    let old: VideoConfig = serde_json::from_value({
        let mut j = j.clone();
        j.as_object_mut().unwrap().remove("codec");
        j
    })
    .unwrap();
    assert_eq!(
        old.codec,
        Codec::H264,
        "recordings without a codec field are H.264"
    );
}
