//! H.264 video of encoded frames: lossless is bit-exact (hash test), key frames at a fixed
//! interval, zerolatency gives one access unit per frame, lossy luma layouts decode without
//! fringe-order errors, MP4 recordings and MPEG-TS/HLS segments round-trip, bad input fails
//! clearly.

mod common;
use std::path::Path;

use fringecast_codec::*;
use fringecast_testkit::*;
use fringecast_video::hls::{find_frame_header, parse_playlist, segment_name, HlsSource};
use fringecast_video::nal::{nal_type, split_annexb, NAL_AUD, NAL_IDR, NAL_PPS, NAL_SPS};
use fringecast_video::*;

use common::sequence;

fn fnv(images: &[EncodedImage]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for img in images {
        for &b in &img.data {
            h ^= b as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

fn encode_all(cfg: &VideoConfig, images: &[EncodedImage]) -> (H264Encoder, Vec<AccessUnit>) {
    let mut enc = H264Encoder::new(cfg).unwrap();
    let mut aus = Vec::new();
    for (i, img) in images.iter().enumerate() {
        enc.encode(img, cfg.pts_of(i as u64), &mut aus).unwrap();
    }
    enc.flush(&mut aus).unwrap();
    (enc, aus)
}

fn decode_all(geometry: &LayoutGeometry, aus: &[AccessUnit]) -> Vec<(i64, EncodedImage)> {
    let mut dec = H264Decoder::new(geometry).unwrap();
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

#[test]
fn lossless_is_bit_exact_for_every_layout_and_pixel_mode() {
    let cases = [
        (FrameLayout::Paper, PixelMode::Gbr),
        (FrameLayout::PaperMosaic, PixelMode::Gbr),
        (FrameLayout::LumaTiles, PixelMode::Yuv420p),
        (FrameLayout::LumaTiles, PixelMode::Gray),
        (FrameLayout::LumaTilesDual, PixelMode::Gray10),
        (FrameLayout::LumaTilesDual, PixelMode::Yuv420p10),
    ];
    for (layout, pixel) in cases {
        let (enc, images) = sequence(layout, 8);
        let g = enc.geometry().clone();
        let mut cfg = VideoConfig::for_layout(&g, 30.0, VideoMode::Lossless);
        cfg.pixel = pixel;
        cfg.keyint = 4;
        cfg.preset = "ultrafast".into();
        let (_, aus) = encode_all(&cfg, &images);
        assert_eq!(aus.len(), images.len());
        // Key frames exactly every 4 frames, each with AUD, SPS, PPS before its IDR slice.
        let mut by_pts: Vec<&AccessUnit> = aus.iter().collect();
        by_pts.sort_by_key(|a| a.pts);
        for (i, au) in by_pts.iter().enumerate() {
            assert_eq!(au.key, i % 4 == 0, "{layout:?} {pixel:?} frame {i}");
            let types: Vec<u8> = split_annexb(&au.data).iter().map(|n| nal_type(n)).collect();
            assert_eq!(types[0], NAL_AUD);
            if au.key {
                let idr = types.iter().position(|&t| t == NAL_IDR).unwrap();
                assert!(types[..idr].contains(&NAL_SPS) && types[..idr].contains(&NAL_PPS));
            }
        }
        let back = decode_all(&g, &aus);
        assert_eq!(back.len(), images.len());
        let pts: Vec<i64> = back.iter().map(|b| b.0).collect();
        assert_eq!(pts, (0..8).map(|i| cfg.pts_of(i)).collect::<Vec<_>>());
        let decoded: Vec<EncodedImage> = back.into_iter().map(|b| b.1).collect();
        assert_eq!(
            fnv(&decoded),
            fnv(&images),
            "{layout:?} {pixel:?}: lossless H.264 must return the encoded images exactly"
        );
        assert_eq!(decoded, images);
    }
}

#[test]
fn zerolatency_gives_one_access_unit_per_frame() {
    let (enc, images) = sequence(FrameLayout::LumaTiles, 6);
    let g = enc.geometry().clone();
    let mut cfg = VideoConfig::for_layout(&g, 30.0, VideoMode::Crf(18));
    cfg.zerolatency = true;
    cfg.keyint = 3;
    cfg.threads = 2; // sliced threads: several slices per picture
    let mut venc = H264Encoder::new(&cfg).unwrap();
    let mut dec = H264Decoder::with_options(g.image_width, g.image_height, 1, true).unwrap();
    let mut img = EncodedImage::default();
    let mut all = Vec::new();
    for (i, im) in images.iter().enumerate() {
        let mut out = Vec::new();
        venc.encode(im, cfg.pts_of(i as u64), &mut out).unwrap();
        assert_eq!(out.len(), 1, "frame {i}");
        assert_eq!(out[0].pts, out[0].dts);
        assert_eq!(out[0].key, i % 3 == 0);
        if i == 0 {
            assert!(out[0]
                .data
                .windows(venc.extradata().len())
                .any(|w| w == venc.extradata()));
        }
        let slices = split_annexb(&out[0].data)
            .iter()
            .filter(|n| matches!(nal_type(n), 1 | NAL_IDR))
            .count();
        assert!(slices >= 2, "frame {i}: {slices} slice(s)");
        dec.send(&out[0].data, out[0].pts).unwrap();
        assert_eq!(
            dec.receive(&mut img).unwrap(),
            Some(out[0].pts),
            "frame {i}"
        );
        all.extend(out);
    }
    let mut rest = Vec::new();
    venc.flush(&mut rest).unwrap();
    assert!(rest.is_empty());
    // The frame-threaded decoder accepts multi-slice pictures too.
    assert_eq!(decode_all(&g, &all).len(), images.len());
}

#[test]
fn lossy_luma_layouts_decode_without_fringe_order_errors() {
    let calib = rig_scaled(4);
    for (layout, pixel) in [
        (FrameLayout::LumaTiles, PixelMode::Yuv420p),
        (FrameLayout::LumaTilesDual, PixelMode::Gray10),
        (FrameLayout::PaperMosaic, PixelMode::Yuv420p),
    ] {
        let (enc, images) = sequence(layout, 6);
        let g = enc.geometry().clone();
        let mut cfg = VideoConfig::for_layout(&g, 30.0, VideoMode::Crf(16));
        cfg.pixel = pixel;
        let (_, aus) = encode_all(&cfg, &images);
        let back = decode_all(&g, &aus);
        let mut dec = Decoder::new(&calib, enc.params()).unwrap();
        let n = calib.camera.width * calib.camera.height;
        let (mut want, mut got) = (vec![0f32; n], vec![0f32; n]);
        let s = enc.params().scale as f32;
        for ((_, b), a) in back.iter().zip(&images) {
            dec.decode_phase(a, &mut want).unwrap();
            dec.decode_phase(b, &mut got).unwrap();
            let (mut both, mut worst, mut sum) = (0, 0f32, 0f64);
            for (x, y) in want.iter().zip(&got) {
                if x.is_finite() && y.is_finite() {
                    both += 1;
                    worst = worst.max((x - y).abs());
                    sum += (x - y).abs() as f64;
                }
            }
            let mean = sum / both as f64;
            eprintln!("{layout:?} {pixel:?}: {both} px, mean |ΔΦ| {mean:.4} rad, worst {worst:.3}");
            assert!(both > n / 3, "{layout:?}: {both} pixels in common");
            // A fringe-order error is a step of 2π·s (≈ 73 rad) in Φ: none may occur.
            assert!(
                worst < std::f32::consts::PI * s,
                "{layout:?} {pixel:?}: worst |ΔΦ| {worst} rad"
            );
            // Codec noise: 4:2:0 chroma makes paper_mosaic far noisier than the luma layouts.
            let limit = if layout == FrameLayout::PaperMosaic {
                0.05
            } else {
                0.012
            } * s as f64;
            assert!(mean < limit, "{layout:?} {pixel:?}: mean |ΔΦ| {mean} rad");
        }
    }
}

fn write_mp4(path: &Path, layout: FrameLayout, n: usize) -> (Vec<EncodedImage>, RecordingHeader) {
    let calib = rig_scaled(4);
    let (enc, images) = sequence(layout, n);
    let g = enc.geometry().clone();
    let mut cfg = VideoConfig::for_layout(&g, 30.0, VideoMode::Lossless);
    cfg.keyint = 5;
    cfg.preset = "ultrafast".into();
    let mut venc = H264Encoder::new(&cfg).unwrap();
    let header = RecordingHeader::new(
        FrameHeader {
            params: enc.params().clone(),
            calibration: Some(calib),
        },
        cfg.clone(),
    );
    let mut w = Mp4Writer::create(path, &venc, &header).unwrap();
    let mut aus = Vec::new();
    for (i, img) in images.iter().enumerate() {
        venc.encode(img, cfg.pts_of(i as u64), &mut aus).unwrap();
    }
    venc.flush(&mut aus).unwrap();
    for au in &aus {
        w.write(au).unwrap();
    }
    w.finish().unwrap();
    (images, header)
}

fn read_all<S: AccessUnitSource>(
    source: S,
    g: &LayoutGeometry,
) -> Result<Vec<EncodedImage>, VideoError> {
    let mut r = VideoReader::new(source, g)?;
    let mut out = Vec::new();
    let mut img = EncodedImage::default();
    while r.next_image(&mut img)?.is_some() {
        out.push(img.clone());
    }
    Ok(out)
}

#[test]
fn mp4_recordings_carry_their_parameters_and_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("rec.mp4");
    let (images, header) = write_mp4(&path, FrameLayout::Paper, 12);
    let reader = Mp4Reader::open(&path, &Limits::default()).unwrap();
    assert_eq!(reader.header(), &header);
    assert_eq!(reader.frames(), Some(12));
    let g = reader.header().geometry();
    let back = read_all(reader, &g).unwrap();
    assert_eq!(back, images);
    // The frames decode to 3D with nothing but the file.
    let h = &header.frame;
    let mut dec = Decoder::new(h.calibration.as_ref().unwrap(), &h.params).unwrap();
    let mut f = fringecast_geometry::Frame3d::new(h.params.width, h.params.height);
    let st = dec.decode(&back[0], &mut f).unwrap();
    assert!(st.with_xyz > 1000);
}

#[test]
fn ts_segments_form_a_readable_hls_stream() {
    let (enc, images) = sequence(FrameLayout::LumaTiles, 10);
    let g = enc.geometry().clone();
    let mut cfg = VideoConfig::for_layout(&g, 30.0, VideoMode::Lossless);
    cfg.keyint = 4;
    cfg.preset = "ultrafast".into();
    let (_, aus) = encode_all(&cfg, &images);
    let tmp = tempfile::tempdir().unwrap();
    let mut seg = TsSegmenter::new(30.0);
    let mut pl = HlsPlaylist::new(0, 4.0 / 30.0);
    let mut segments = Vec::new();
    for au in &aus {
        segments.extend(seg.push(au).unwrap());
    }
    segments.extend(seg.finish());
    assert_eq!(
        segments.iter().map(|s| s.frames).collect::<Vec<_>>(),
        [4, 4, 2]
    );
    for s in &segments {
        let name = segment_name(s.sequence);
        std::fs::write(tmp.path().join(&name), &s.data).unwrap();
        pl.push(s.sequence, &name, s.duration());
    }
    pl.end();
    let text = pl.render();
    assert!(text.contains("#EXT-X-ENDLIST") && text.contains("#EXT-X-PLAYLIST-TYPE:VOD"));
    let entries = parse_playlist(&text, 100).unwrap();
    assert_eq!(entries.len(), 3);
    let back = read_all(HlsSource::new(tmp.path(), &entries), &g).unwrap();
    assert_eq!(back, images, "lossless through MPEG-TS segments");
    // Sidecar: a recording header, or any JSON holding params (+ calibration).
    let header = RecordingHeader::new(
        FrameHeader {
            params: enc.params().clone(),
            calibration: Some(rig_scaled(4)),
        },
        cfg,
    );
    let h = find_frame_header(header.to_json().as_bytes(), 1 << 20).unwrap();
    assert_eq!(h, header.frame);
    let init =
        serde_json::json!({ "type": "init", "codec": { "params": enc.params() }, "fps": 30 });
    let h = find_frame_header(init.to_string().as_bytes(), 1 << 20).unwrap();
    assert_eq!(&h.params, enc.params());
    assert!(h.calibration.is_none());
    // The server's WebSocket init message: `encoding` and `calibration` side by side.
    let init = serde_json::json!({ "type": "init", "encoding": enc.params(),
                                   "calibration": rig_scaled(4), "fps": 30 });
    let h = find_frame_header(init.to_string().as_bytes(), 1 << 20).unwrap();
    assert_eq!(h, header.frame);
    assert!(find_frame_header(b"{\"a\": 1}", 1 << 20).is_err());
}

fn ffmpeg(args: &[&str]) {
    let st = std::process::Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y"])
        .args(args)
        .status()
        .expect("the ffmpeg command line tool (scripts/install-deps.sh installs it)");
    assert!(st.success(), "ffmpeg {args:?}");
}

#[test]
fn bad_recordings_fail_clearly() {
    let tmp = tempfile::tempdir().unwrap();
    let good = tmp.path().join("good.mp4");
    write_mp4(&good, FrameLayout::LumaTiles, 10);
    let bytes = std::fs::read(&good).unwrap();
    let limits = Limits::default();
    let open_and_read = |p: &Path| -> Result<usize, VideoError> {
        let r = Mp4Reader::open(p, &limits)?;
        let g = r.header().geometry();
        read_all(r, &g).map(|v| v.len())
    };
    assert_eq!(open_and_read(&good).unwrap(), 10);
    let msg = |r: Result<usize, VideoError>| r.expect_err("must fail").to_string();

    // Truncated: at several points (inside the index, inside the media data).
    for cut in [bytes.len() / 50, bytes.len() / 2, bytes.len() - 100] {
        let p = tmp.path().join(format!("cut_{cut}.mp4"));
        std::fs::write(&p, &bytes[..cut]).unwrap();
        let m = msg(open_and_read(&p));
        assert!(
            m.contains("truncated") || m.contains("not a readable") || m.contains("corrupt"),
            "cut at {cut}: {m}"
        );
    }
    // Corrupt media data (the index and header intact).
    let mut bad = bytes.clone();
    let n = bad.len();
    for b in &mut bad[n - n / 3..n - n / 4] {
        *b ^= 0x5a;
    }
    let p = tmp.path().join("corrupt.mp4");
    std::fs::write(&p, &bad).unwrap();
    let m = msg(open_and_read(&p));
    assert!(m.contains("corrupt") || m.contains("failed"), "{m}");
    // Not a video at all.
    let p = tmp.path().join("text.mp4");
    std::fs::write(&p, b"hello, this is not an MP4 file at all").unwrap();
    assert!(msg(open_and_read(&p)).contains("not a readable video"));
    // Another codec.
    let p = tmp.path().join("mpeg4.mp4");
    let p4 = p.display().to_string();
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc2=s=64x48:d=0.2",
        "-c:v",
        "mpeg4",
        &p4,
    ]);
    let m = msg(open_and_read(&p));
    assert!(m.contains("expected H.264"), "{m}");
    // H.264 without our parameters.
    let p = tmp.path().join("plain.mp4");
    let ps = p.display().to_string();
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc2=s=64x48:d=0.2",
        "-c:v",
        "libx264",
        &ps,
    ]);
    let m = msg(open_and_read(&p));
    assert!(m.contains("no fringecast codec parameters"), "{m}");
}

#[test]
fn configurations_are_checked() {
    let g = FrameLayout::Paper.geometry(160, 120);
    let mut c = VideoConfig::for_layout(&g, 30.0, VideoMode::Lossless);
    assert_eq!(c.pixel, PixelMode::Gbr);
    assert_eq!(c.gop(), 30);
    c.pixel = PixelMode::Yuv420p;
    assert!(
        H264Encoder::new(&c).is_err(),
        "lossless RGB through a matrix"
    );
    c.pixel = PixelMode::Gray;
    assert!(c.validate().is_err());
    let gl = FrameLayout::LumaTiles.geometry(160, 120);
    let mut c = VideoConfig::for_layout(&gl, 30.0, VideoMode::Crf(12));
    c.pixel = PixelMode::Gbr;
    assert!(c.validate().is_err());
    let s =
        VideoSpec::parse("h264:crf=12:pix=gray10:preset=slow:keyint=15:x264=aq-mode=0:psy-rd=0,0")
            .unwrap();
    assert_eq!(s.mode, VideoMode::Crf(12));
    assert_eq!(s.pixel, Some(PixelMode::Gray10));
    assert_eq!(s.x264_params, "aq-mode=0:psy-rd=0,0");
    assert_eq!(s.config(&gl, 30.0).keyint, 15);
    for bad in [
        "h264",
        "h264:crf=60",
        "h264:crf=x",
        "h264:lossless:pix=rgb",
        "h264:foo",
    ] {
        assert!(VideoSpec::parse(bad).is_err(), "{bad}");
    }
}

#[test]
fn b_frames_across_several_gops_decode_in_order() {
    let (enc, images) = sequence(FrameLayout::LumaTilesDual, 14);
    let g = enc.geometry().clone();
    let mut cfg = VideoConfig::for_layout(&g, 30.0, VideoMode::Crf(20));
    cfg.keyint = 4;
    cfg.pixel = PixelMode::Gray10;
    let (_, aus) = encode_all(&cfg, &images);
    assert!(
        aus.iter().any(|a| a.dts != a.pts),
        "B-frames expected with preset medium"
    );
    let back = decode_all(&g, &aus);
    let pts: Vec<i64> = back.iter().map(|b| b.0).collect();
    assert_eq!(pts, (0..14).map(|i| cfg.pts_of(i)).collect::<Vec<_>>());
}
