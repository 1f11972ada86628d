//! Truncated, corrupt and foreign input, and mismatched calibrations: clear errors.

use fringecast_codec::*;
use fringecast_core::FringeAxis;
use fringecast_testkit::*;

fn frame(
    container: &str,
    embed: bool,
) -> (
    fringecast_core::Calibration,
    Vec<u8>,
    FrameHeader,
    EncodedImage,
) {
    let c = rig_scaled(10);
    let n = c.camera.width * c.camera.height;
    let (pmin, inc) = phi_min(&c, T1);
    let phase: Vec<f32> = pmin
        .iter()
        .map(|&p| if inc { p + 20.0 } else { p - 20.0 })
        .collect();
    let enc = Encoder::new(
        &c,
        &EncoderConfig::new(FrameLayout::Paper, FringeAxis::X, T1, T2),
    )
    .unwrap();
    let mut img = EncodedImage::default();
    enc.encode(&phase, Texture::Plane(&vec![50; n]), &mut img)
        .unwrap();
    let header = FrameHeader {
        params: enc.params().clone(),
        calibration: embed.then(|| c.clone()),
    };
    let bytes = write(&header, &img, Container::parse(container).unwrap()).unwrap();
    (c, bytes, header, img)
}

fn plain_png(w: u32, h: u32, text: Option<&str>) -> Vec<u8> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    if let Some(t) = text {
        enc.add_itxt_chunk("fringecast".into(), t.into()).unwrap();
    }
    let mut wr = enc.write_header().unwrap();
    wr.write_image_data(&vec![7u8; (w * h * 3) as usize])
        .unwrap();
    wr.finish().unwrap();
    out
}

#[test]
fn truncated_files_are_errors_at_every_length() {
    for spec in ["png", "jpeg:90"] {
        let (_, bytes, _, _) = frame(spec, true);
        for len in (0..bytes.len())
            .step_by(7)
            .chain([bytes.len() - 1, bytes.len() - 2])
        {
            let e = read(&bytes[..len], &Limits::default());
            assert!(e.is_err(), "{spec}: {len} of {} bytes decoded", bytes.len());
        }
    }
    let (_, bytes, _, _) = frame("png", false);
    let e = read(&bytes[..bytes.len() - 12], &Limits::default()).unwrap_err(); // IEND gone
    assert!(matches!(e, CodecError::Png(_)), "{e}");
    let (_, bytes, _, _) = frame("jpeg:90", false);
    let e = read(&bytes[..bytes.len() - 100], &Limits::default()).unwrap_err();
    assert!(matches!(e, CodecError::Checksum { .. }), "{e}");
    assert!(e.to_string().contains("truncated or corrupted"));
}

#[test]
fn corrupt_data_is_detected() {
    let (_, bytes, _, _) = frame("png", false);
    let mut bad = bytes.clone();
    let n = bad.len();
    bad[n - 40] ^= 0x10; // inside IDAT
    let e = read(&bad, &Limits::default()).unwrap_err();
    assert!(matches!(e, CodecError::Png(_)), "{e}");
    let (_, bytes, _, _) = frame("jpeg:90", false);
    let mut bad = bytes.clone();
    let n = bad.len();
    bad[n - 50] ^= 0x01; // entropy-coded data
    let e = read(&bad, &Limits::default()).unwrap_err();
    assert!(
        matches!(
            e,
            CodecError::Checksum {
                container: "JPEG",
                ..
            }
        ),
        "{e}"
    );
    let e = read(b"GIF89a....", &Limits::default()).unwrap_err();
    assert!(matches!(e, CodecError::UnknownContainer { .. }), "{e}");
    assert!(e.to_string().contains("expected a PNG or JPEG"));
}

#[test]
fn missing_and_foreign_parameters() {
    let e = read(&plain_png(8, 8, None), &Limits::default()).unwrap_err();
    assert!(
        matches!(
            e,
            CodecError::MissingParams {
                container: "PNG",
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("not a fringecast frame"));
    // A JPEG without our segment.
    let mut body = Vec::new();
    jpeg_encoder::Encoder::new(&mut body, 90)
        .encode(&[9u8; 8 * 8 * 3], 8, 8, jpeg_encoder::ColorType::Rgb)
        .unwrap();
    let e = read(&body, &Limits::default()).unwrap_err();
    assert!(
        matches!(
            e,
            CodecError::MissingParams {
                container: "JPEG",
                ..
            }
        ),
        "{e}"
    );
    for text in [
        "hello",
        r#"{"params":{"format":"someone-else"}}"#,
        r#"{"other":1}"#,
    ] {
        let e = read(&plain_png(8, 8, Some(text)), &Limits::default()).unwrap_err();
        assert!(matches!(e, CodecError::ForeignParams(_)), "{text}: {e}");
    }
    // Our format, another version; and a valid header whose layout does not match the image.
    let (_, _, header, _) = frame("png", false);
    let mut v2 = serde_json::to_value(&header).unwrap();
    v2["params"]["version"] = 2.into();
    let e = read(
        &plain_png(64, 48, Some(&v2.to_string())),
        &Limits::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("version 2, expected 1"), "{e}");
    let e = read(
        &plain_png(60, 48, Some(&String::from_utf8(header.to_json()).unwrap())),
        &Limits::default(),
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            CodecError::Mismatch {
                what: "stored image",
                ..
            }
        ),
        "{e}"
    );
    // Out-of-range parameter values are named.
    let mut bad = serde_json::to_value(&header).unwrap();
    bad["params"]["scale"] = (-3.0).into();
    let e = read(
        &plain_png(64, 48, Some(&bad.to_string())),
        &Limits::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("scale s"), "{e}");
    // An embedded calibration that is not the one the parameters name.
    let (c, _, header, _) = frame("png", false);
    let mut other = c.clone();
    other.camera.fx += 1.0;
    let forged = FrameHeader {
        params: header.params.clone(),
        calibration: Some(other),
    };
    let e = read(
        &plain_png(64, 48, Some(&String::from_utf8(forged.to_json()).unwrap())),
        &Limits::default(),
    )
    .unwrap_err();
    assert!(matches!(e, CodecError::ForeignParams(_)), "{e}");
}

#[test]
fn limits_refuse_before_allocating() {
    let (_, bytes, _, _) = frame("png", false);
    let tight = Limits {
        max_pixels: 1000,
        ..Limits::default()
    };
    let e = read(&bytes, &tight).unwrap_err();
    assert!(
        matches!(
            e,
            CodecError::TooLarge {
                what: "image pixels",
                value: 3072,
                limit: 1000
            }
        ),
        "{e}"
    );
    let (_, bytes, _, _) = frame("jpeg:90", false);
    let e = read(&bytes, &tight).unwrap_err();
    assert!(matches!(e, CodecError::TooLarge { .. }), "{e}");
    let small_header = Limits {
        max_header_bytes: 100,
        ..Limits::default()
    };
    let (_, bytes, _, _) = frame("png", true);
    let e = read(&bytes, &small_header).unwrap_err();
    assert!(
        matches!(
            e,
            CodecError::TooLarge {
                what: "codec parameter block (bytes)",
                ..
            }
        ),
        "{e}"
    );
    // A PNG header claiming a huge image is refused at the header.
    let mut huge = plain_png(8, 8, None);
    huge[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    huge[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    let crc = crc32fast::hash(&huge[12..29]);
    huge[29..33].copy_from_slice(&crc.to_be_bytes());
    let e = read(&huge, &Limits::default()).unwrap_err();
    assert!(matches!(e, CodecError::TooLarge { .. }), "{e}");
}

#[test]
fn mismatched_calibrations_are_refused() {
    let (c, bytes, header, img) = frame("png", false);
    let e = decode_frame_bytes(&bytes, None, &Limits::default()).unwrap_err();
    assert!(matches!(e, CodecError::NoCalibration), "{e}");
    let mut other = c.clone();
    other.extrinsics.translation[0] += 0.5;
    let e = decode_frame_bytes(&bytes, Some(&other), &Limits::default()).unwrap_err();
    assert!(matches!(e, CodecError::CalibrationMismatch { .. }), "{e}");
    assert!(e.to_string().contains(&header.params.calibration));
    let wrong_size = rig_scaled(8);
    let e = Decoder::new(&wrong_size, &header.params).unwrap_err();
    assert!(
        matches!(
            e,
            CodecError::Mismatch {
                what: "calibration camera size",
                ..
            }
        ),
        "{e}"
    );
    // The depth range is not part of the fingerprint (z_min travels in the parameters).
    let mut dr = c.clone();
    dr.depth_range = None;
    assert!(decode_frame_bytes(&bytes, Some(&dr), &Limits::default()).is_ok());
    // Images that do not fit the decoder.
    let mut dec = Decoder::new(&c, &header.params).unwrap();
    let mut out = fringecast_geometry::Frame3d::new(64, 48);
    let mut bad = img.clone();
    bad.data.pop();
    assert!(matches!(
        dec.decode(&bad, &mut out).unwrap_err(),
        CodecError::Mismatch { .. }
    ));
    let grey = EncodedImage {
        width: 64,
        height: 48,
        channels: 1,
        data: vec![0; 64 * 48],
        ..EncodedImage::default()
    };
    assert!(dec.decode(&grey, &mut out).is_err());
}

#[test]
fn encoder_input_is_checked() {
    let c = rig_scaled(10);
    let mut cfg = EncoderConfig::new(FrameLayout::Paper, FringeAxis::X, T1, T2);
    let enc = Encoder::new(&c, &cfg).unwrap();
    let mut img = EncodedImage::default();
    assert!(enc
        .encode(&[0.0; 10], Texture::Plane(&[0; 10]), &mut img)
        .is_err());
    assert!(enc
        .encode(
            &vec![0.0; 64 * 48],
            Texture::Rgb(&vec![0; 64 * 48]),
            &mut img
        )
        .is_err());
    cfg.scale = Some(-1.0);
    assert!(Encoder::new(&c, &cfg)
        .unwrap_err()
        .to_string()
        .contains("scale s"));
    cfg.scale = None;
    cfg.t2 = None;
    assert!(Encoder::new(&c, &cfg).is_err());
    let mut nodepth = c.clone();
    nodepth.depth_range = None;
    let e = Encoder::new(
        &nodepth,
        &EncoderConfig::new(FrameLayout::Paper, FringeAxis::X, T1, T2),
    )
    .unwrap_err();
    assert!(e.to_string().contains("z_min"), "{e}");
    assert!(
        Container::parse("jpeg:0").is_err()
            && Container::parse("jpeg:101").is_err()
            && Container::parse("gif").is_err()
    );
    assert_eq!(
        Container::parse("jpeg:85:420").unwrap(),
        Container::Jpeg {
            quality: 85,
            subsampling: ChromaSubsampling::S420
        }
    );
}
