//! A 16-bit capture folder with its manifest and calibration elsewhere streams: its frames
//! arrive as the same 3D as sensing the same captures locally with 16-bit thresholds.

use std::path::Path;

use fringecast_core::{FringeAxis, PatternSet};
use fringecast_io::{CaptureFolder, CaptureManifest};
use fringecast_stream::{Source, SourceSpec, Stream, StreamConfig};

fn write_png16(path: &Path, w: usize, h: usize, data: &[u16]) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut e = png::Encoder::new(f, w as u32, h as u32);
    e.set_color(png::ColorType::Grayscale);
    e.set_depth(png::BitDepth::Sixteen);
    let mut wr = e.write_header().unwrap();
    let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_be_bytes()).collect();
    wr.write_image_data(&bytes).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_16_bit_folder_with_its_own_manifest_and_calibration_streams() {
    let (w, h) = (320, 200);
    let rig = fringecast_sim::rig_with_camera(w, h);
    let patterns = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let r = fringecast_sim::render::Renderer::new(&rig, &patterns, Default::default()).unwrap();
    let images: Vec<Vec<u16>> = r
        .render(&fringecast_sim::SceneKind::Sphere.build(0.0), 0)
        .images
        .iter()
        .map(|p| {
            p.as_slice()
                .iter()
                .map(|&v| u16::from(v) * 257 + 100)
                .collect()
        })
        .collect();

    let root = std::env::temp_dir().join(format!("fc-folder16-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let dir = root.join("cap16");
    let mut m = CaptureManifest::new(w, h, None, 1, 30.0, patterns.clone());
    m.bit_depth = 16;
    let cap = CaptureFolder {
        root: dir.clone(),
        manifest: m.clone(),
    };
    for (k, img) in images.iter().enumerate() {
        write_png16(&cap.image_path(0, k), w, h, img);
    }
    // the manifest and the calibration live outside the folder
    let manifest = root.join("manifest.json");
    std::fs::write(&manifest, serde_json::to_vec_pretty(&m).unwrap()).unwrap();
    let calib = root.join("calib.json");
    fringecast_io::write_calibration(&calib, &rig).unwrap();

    // the folder alone: a path parses to a folder with its own files, which it lacks
    let spec = SourceSpec::parse(dir.to_str().unwrap(), 0).unwrap();
    assert_eq!(spec, SourceSpec::folder(&dir));
    let e = Stream::start(&spec, &StreamConfig::default()).unwrap_err();
    assert!(e.to_string().contains("capture.json"), "{e}");

    let spec = SourceSpec::Folder {
        dir: dir.clone(),
        calibration: Some(calib.clone()),
        manifest: Some(manifest.clone()),
    };
    assert_eq!(spec.id(), "cap16");
    // the in-memory 8-bit `Source` says where 16-bit captures go
    let e = Source::load(&spec).unwrap_err();
    assert!(e.to_string().contains("16-bit"), "{e}");
    let no_rig = SourceSpec::Folder {
        dir: dir.clone(),
        calibration: None,
        manifest: Some(manifest.clone()),
    };
    let e = Stream::start(&no_rig, &StreamConfig::default()).unwrap_err();
    assert!(e.to_string().contains("no rig.json"), "{e}");

    let cfg = StreamConfig {
        video: None,
        ..Default::default()
    };
    let stream = Stream::start(&spec, &cfg).unwrap();
    let (mut rx, _) = stream.hub.subscribe();
    let au = tokio::time::timeout(std::time::Duration::from_secs(60), rx.recv())
        .await
        .unwrap()
        .unwrap();
    drop(stream);
    let (_, got, _) = fringecast_codec::decode_frame_bytes(
        &au.data,
        Some(&rig),
        &fringecast_codec::Limits::default(),
    )
    .unwrap();

    // the same captures sensed here with 16-bit thresholds, frame-encoded, decoded
    let sensor = fringecast_geometry::SensorConfig {
        saturation: 65535.0,
        min_amplitude: fringecast_geometry::SensorConfig::default().min_amplitude * 257.0,
        ..Default::default()
    };
    let mut rec =
        fringecast_geometry::Reconstructor::new(&rig, &patterns, w, h, None, sensor).unwrap();
    let mut f = fringecast_geometry::Frame3d::new(w, h);
    let refs: Vec<&[u16]> = images.iter().map(Vec::as_slice).collect();
    rec.process(&refs, &mut f).unwrap();
    let ecfg = fringecast_codec::EncoderConfig::new(
        fringecast_codec::FrameLayout::LumaTiles,
        FringeAxis::X,
        36.0,
        380.0,
    );
    let (bytes, _) = fringecast_codec::encode_frame_bytes(
        &rig,
        &ecfg,
        &f,
        fringecast_codec::Container::parse("png").unwrap(),
        false,
    )
    .unwrap();
    let (_, local, _) =
        fringecast_codec::decode_frame_bytes(&bytes, Some(&rig), &Default::default()).unwrap();
    let _ = std::fs::remove_dir_all(&root);
    assert!(
        got.xyz
            .iter()
            .zip(&local.xyz)
            .all(|(a, b)| a.to_bits() == b.to_bits()),
        "the streamed frame differs from the local 16-bit sensing"
    );
    assert!(
        got.valid_count() > w * h / 2,
        "{} valid pixels",
        got.valid_count()
    );
}
