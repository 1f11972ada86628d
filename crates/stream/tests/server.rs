//! The server on a free loopback port: stream list, init message, the low-latency channel
//! (whose frames decode to the same 3D as a local decode), tokens, limits and unknown paths.
//! Many clients at once with a stalled one: `tests/hls.rs`.

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;

use fringecast_sim::SceneKind;
use fringecast_stream::protocol::{parse_au_header, InitMessage, FLAG_KEY, FLAG_PNG};
use fringecast_stream::{router, ServerConfig, SourceSpec, Stream, StreamConfig};

async fn start(cfg: ServerConfig) -> (SocketAddr, Stream) {
    start_with(
        cfg,
        StreamConfig {
            video: None,
            ..Default::default()
        },
    )
    .await
}

async fn start_with(cfg: ServerConfig, scfg: StreamConfig) -> (SocketAddr, Stream) {
    let spec = SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 2,
        camera: None,
    };
    let stream = Stream::start(&spec, &scfg).unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let app = router(vec![stream.hub.clone()], cfg);
    tokio::spawn(async move {
        axum::serve(
            listener,
            app.into_make_service_with_connect_info::<SocketAddr>(),
        )
        .await
        .unwrap()
    });
    (addr, stream)
}

async fn get(addr: SocketAddr, path: &str, auth: Option<&str>) -> (String, Vec<u8>) {
    let a = auth.map(|t| format!("Authorization: Bearer {t}"));
    let headers: Vec<&str> = a.iter().map(String::as_str).collect();
    fringecast_testkit::http::get_with(addr, path, &headers).await
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(addr: SocketAddr, id: &str) -> (Ws, InitMessage) {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/{id}"))
        .await
        .unwrap();
    let first = ws.next().await.unwrap().unwrap();
    let init: InitMessage = serde_json::from_str(first.to_text().unwrap()).unwrap();
    (ws, init)
}

async fn next_binary(ws: &mut Ws) -> Vec<u8> {
    loop {
        match tokio::time::timeout(Duration::from_secs(20), ws.next())
            .await
            .unwrap()
            .unwrap()
            .unwrap()
        {
            Message::Binary(b) => return b.to_vec(),
            _ => continue,
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn init_message_and_lowlatency_frames_rebuild_3d() {
    let (addr, stream) = start(ServerConfig::default()).await;
    let (h, body) = get(addr, "/streams", None).await;
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["streams"][0]["id"], "sphere");
    assert_eq!(v["streams"][0]["websocket"], "/ws/sphere");

    let (mut ws, init) = connect(addr, "sphere").await;
    assert_eq!(init.kind, "init");
    assert_eq!(init.protocol, 1);
    assert_eq!((init.width, init.height), (640, 480));
    assert_eq!(init.fps, 30.0);
    assert!(init.encoding.z_min > 0.0 && init.encoding.scale > 10.0);
    init.calibration.validate().unwrap();

    ws.send(Message::Text(
        r#"{"type":"subscribe","channel":"lowlatency"}"#.into(),
    ))
    .await
    .unwrap();
    let b = next_binary(&mut ws).await;
    let (flags, index, cap_us) = parse_au_header(&b).unwrap();
    assert!(flags & FLAG_KEY != 0 && flags & FLAG_PNG != 0);
    assert!(cap_us > 1_600_000_000_000_000);
    // The frame decodes with the init message's calibration alone …
    let (_, decoded, _) = fringecast_codec::decode_frame_bytes(
        &b[24..],
        Some(&init.calibration),
        &fringecast_codec::Limits::default(),
    )
    .unwrap();
    // … to the same 3D as encoding and decoding the same capture locally.
    let src = fringecast_stream::Source::load(&SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 2,
        camera: None,
    })
    .unwrap();
    let imgs: Vec<&[u8]> = src.frames[(index % 2) as usize]
        .iter()
        .map(|p| p.as_slice())
        .collect();
    let mut rec = fringecast_geometry::Reconstructor::new(
        &src.calibration,
        &src.patterns,
        640,
        480,
        None,
        Default::default(),
    )
    .unwrap();
    let mut f = fringecast_geometry::Frame3d::new(640, 480);
    rec.process(&imgs, &mut f).unwrap();
    let cfg = fringecast_codec::EncoderConfig::new(
        fringecast_codec::FrameLayout::LumaTiles,
        fringecast_core::FringeAxis::X,
        36.0,
        380.0,
    );
    let (bytes, _) = fringecast_codec::encode_frame_bytes(
        &src.calibration,
        &cfg,
        &f,
        fringecast_codec::Container::parse("png").unwrap(),
        false,
    )
    .unwrap();
    let (_, local, _) =
        fringecast_codec::decode_frame_bytes(&bytes, Some(&src.calibration), &Default::default())
            .unwrap();
    let same = decoded
        .xyz
        .iter()
        .zip(&local.xyz)
        .all(|(a, b)| a.to_bits() == b.to_bits());
    assert!(same, "stream frame differs from the local decode");
    assert!(decoded.valid_count() > 250_000);

    // a bad client message gets an error, not a crash
    ws.send(Message::Text("hello".into())).await.unwrap();
    loop {
        let m = ws.next().await.unwrap().unwrap();
        if let Message::Text(t) = m {
            assert!(t.contains("error"), "{t}");
            break;
        }
    }
    // metrics and health
    let (_, body) = get(addr, "/metrics", None).await;
    let text = String::from_utf8(body).unwrap();
    assert!(
        text.contains("fringecast_frames_captured_total{stream=\"sphere\"}"),
        "{text}"
    );
    assert!(
        text.contains("fringecast_stage_latency_microseconds{stream=\"sphere\",stage=\"sensing\"}")
    );
    let (h, _) = get(addr, "/healthz", None).await;
    assert!(h.starts_with("HTTP/1.1 200"));
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{addr}/ws/nope"))
            .await
            .is_err()
    );
    let (h, _) = get(addr, "/nope", None).await;
    assert!(h.starts_with("HTTP/1.1 404"), "{h}");
    // traversal is refused by the guard before any route (tests/security.rs)
    let (h, _) = get(addr, "/hls/sphere/../../etc/passwd", None).await;
    assert!(h.starts_with("HTTP/1.1 400"), "{h}");
    drop(stream);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn token_and_connection_limits() {
    let cfg = ServerConfig {
        token: Some("s3cret".into()),
        max_ws_per_ip: 2,
        ..Default::default()
    };
    let (addr, _stream) = start(cfg).await;
    let (h, _) = get(addr, "/streams", None).await;
    assert!(h.starts_with("HTTP/1.1 401"), "{h}");
    let (h, _) = get(addr, "/streams", Some("wrong")).await;
    assert!(h.starts_with("HTTP/1.1 401"), "{h}");
    let (h, _) = get(addr, "/streams", Some("s3cret")).await;
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
    let (h, _) = get(addr, "/streams?token=s3cret", None).await;
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
    let url = format!("ws://{addr}/ws/sphere?token=s3cret");
    let a = tokio_tungstenite::connect_async(&url).await.unwrap();
    let b = tokio_tungstenite::connect_async(&url).await.unwrap();
    assert!(
        tokio_tungstenite::connect_async(&url).await.is_err(),
        "third connection from one address accepted"
    );
    drop((a, b));
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(
        tokio_tungstenite::connect_async(&url).await.is_ok(),
        "slot not released on disconnect"
    );
    let _ = Arc::new(());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn h264_stream_serves_a_live_hls_playlist_that_ffprobe_reads() {
    let (addr, stream) = start_with(ServerConfig::default(), StreamConfig::default()).await;
    let (mut ws, init) = connect(addr, "sphere").await;
    assert_eq!(init.codec["name"], "h264");
    assert!(init.codec["codec_string"]
        .as_str()
        .unwrap()
        .starts_with("avc1."));
    let hls = init.hls.clone().unwrap();
    // low-latency: parameter sets, then a key frame
    ws.send(Message::Text(
        r#"{"type":"subscribe","channel":"lowlatency"}"#.into(),
    ))
    .await
    .unwrap();
    let first = next_binary(&mut ws).await;
    let (flags, _, _) = parse_au_header(&first).unwrap();
    assert!(
        flags & fringecast_stream::protocol::FLAG_CONFIG != 0,
        "parameter sets first"
    );
    let key = next_binary(&mut ws).await;
    assert!(
        parse_au_header(&key).unwrap().0 & FLAG_KEY != 0,
        "then a key frame"
    );
    // HLS: wait for two 1-second segments
    let mut playlist = String::new();
    for _ in 0..150 {
        let (h, body) = get(addr, &hls, None).await;
        if h.starts_with("HTTP/1.1 200") {
            assert!(h.contains("application/vnd.apple.mpegurl"), "{h}");
            playlist = String::from_utf8(body).unwrap();
            if playlist.matches("#EXTINF").count() >= 2 {
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(
        playlist.starts_with("#EXTM3U") && playlist.contains("#EXT-X-MEDIA-SEQUENCE"),
        "{playlist}"
    );
    let seg = playlist
        .lines()
        .find(|l| l.ends_with(".ts"))
        .unwrap()
        .to_string();
    let (h, bytes) = get(addr, &format!("/hls/sphere/{seg}"), None).await;
    assert!(h.contains("video/mp2t"), "{h}");
    assert_eq!(bytes.len() % 188, 0);
    let dir = std::env::temp_dir().join(format!("fc-hls-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("seg.ts");
    std::fs::write(&path, &bytes).unwrap();
    let out = std::process::Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-count_frames",
            "-show_entries",
        ])
        .args([
            "stream=codec_name,width,height,nb_read_frames",
            "-of",
            "json",
        ])
        .arg(&path)
        .output()
        .expect("ffprobe is installed by scripts/install-deps.sh");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let st = &v["streams"][0];
    let g = init.encoding.layout.geometry(640, 480);
    assert_eq!(st["codec_name"], "h264", "{v}");
    assert_eq!(st["width"].as_u64().unwrap() as usize, g.image_width, "{v}");
    assert_eq!(
        st["height"].as_u64().unwrap() as usize,
        g.image_height,
        "{v}"
    );
    let frames: usize = st["nb_read_frames"]
        .as_str()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    assert!(frames >= 25, "a 1-second segment at 30 Hz: {v}");
    let _ = std::fs::remove_dir_all(&dir);
    drop(stream);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hevc_and_av1_streams_send_decodable_units_on_the_lowlatency_channel_and_hevc_fmp4_hls() {
    for (spec, name, prefix) in [
        (
            "hevc10:crf=24:preset=ultrafast:zerolatency",
            "hevc",
            "hvc1.2.",
        ),
        ("av110:crf=36:zerolatency", "av1", "av01.0."),
        ("av110:crf=36:zerolatency:pix=yuv420p10s", "av1", "av01.0."),
        (
            "av1:crf=36:zerolatency:layout=luma_tiles_dual",
            "av1",
            "av01.0.",
        ),
    ] {
        let (addr, stream) = start_with(
            ServerConfig::default(),
            StreamConfig {
                video: Some(spec.into()),
                ..Default::default()
            },
        )
        .await;
        let (mut ws, init) = connect(addr, "sphere").await;
        assert_eq!(init.codec["name"], name, "{spec}");
        let cs = init.codec["codec_string"].as_str().unwrap().to_string();
        let bits = if spec.contains("10:") { 10 } else { 8 };
        assert!(cs.starts_with(prefix), "{spec}: {cs}");
        assert!(
            cs.ends_with(&format!(".{bits:02}")) || name == "hevc",
            "{spec}: {cs}"
        );
        assert_eq!(init.codec["bit_depth"], bits, "{spec}");
        // 10 bits of phase: the init message and the frame header say so
        let sample_bits = if spec.contains("pix=yuv420p10s") {
            10
        } else {
            8
        };
        assert_eq!(init.codec["sample_bits"], sample_bits, "{spec}");
        assert_eq!(init.encoding.sample_bits, sample_bits, "{spec}");
        // HLS: HEVC (hvc1) and AV1 (av01) in fMP4 segments, never MPEG-TS
        assert_eq!(
            (init.hls.as_deref(), init.hls_format),
            (
                Some("/hls/sphere/index.m3u8"),
                Some(fringecast_stream::HlsFormat::Fmp4)
            ),
            "{spec}"
        );
        // a spec's layout= is the stream's
        let layout = if spec.contains("layout=luma_tiles_dual") {
            "luma_tiles_dual"
        } else {
            "luma_tiles"
        };
        assert_eq!(init.encoding.layout.name(), layout, "{spec}");
        ws.send(Message::Text(
            r#"{"type":"subscribe","channel":"lowlatency"}"#.into(),
        ))
        .await
        .unwrap();
        // from the first key frame: the units decode with FFmpeg's decoder of that codec
        let g = init
            .encoding
            .layout
            .geometry(init.encoding.width, init.encoding.height);
        let codec = fringecast_video::VideoSpec::parse(spec).unwrap().codec;
        let mut dec = fringecast_video::VideoDecoder::for_codec(codec, &g).unwrap();
        dec.set_sample_bits(init.encoding.sample_bits).unwrap();
        let (mut got, mut sent, mut started) = (0, 0, false);
        let mut img = fringecast_codec::EncodedImage::default();
        while sent < 6 {
            let b = next_binary(&mut ws).await;
            let (flags, index, _) = parse_au_header(&b).unwrap();
            assert_eq!(flags & FLAG_PNG, 0, "{spec}: video units are not PNG");
            if flags & fringecast_stream::protocol::FLAG_CONFIG != 0 {
                assert_ne!(name, "av1", "AV1 sends no parameter-set unit");
                continue;
            }
            started |= flags & FLAG_KEY != 0;
            if !started {
                continue;
            }
            dec.send(&b[24..], index as i64).unwrap();
            sent += 1;
            while dec.receive(&mut img).unwrap().is_some() {
                got += 1;
                assert_eq!((img.width, img.height), (g.image_width, g.image_height));
                assert_eq!(img.bit_depth, init.encoding.sample_bits, "{spec}");
            }
        }
        dec.send_eof().unwrap();
        while dec.receive(&mut img).unwrap().is_some() {
            got += 1;
        }
        assert_eq!(got, sent, "{spec}: every unit decodes to a picture");
        drop(stream);
    }
}

#[test]
fn every_codec_preset_opens_its_encoder() {
    use fringecast_stream::pipeline::{codec_preset, CODEC_PRESETS};
    let g = fringecast_codec::FrameLayout::LumaTilesDual.geometry(128, 96);
    for (name, spec) in CODEC_PRESETS {
        assert_eq!(codec_preset(name).unwrap(), spec);
        let vs = fringecast_video::VideoSpec::parse(spec).unwrap();
        assert_eq!(
            vs.codec.name(),
            name.trim_end_matches('s').trim_end_matches("10"),
            "{spec}"
        );
        assert_eq!(
            vs.pixel.map_or(8, |p| p.sample_bits()),
            if name.ends_with('s') { 10 } else { 8 },
            "{spec}"
        );
        let cfg = vs.config(&g, 30.0);
        fringecast_video::VideoEncoder::new(&cfg).unwrap();
    }
    let e = codec_preset("vp9").unwrap_err().to_string();
    assert!(
        e.contains("h264, hevc, hevc10, av1, av110, hevc10s, av110s"),
        "{e}"
    );
}
