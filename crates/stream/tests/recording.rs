//! `--record rec.mp4` and `--source rec.mp4`: a live stream's recording is finished when the
//! stream stops (never visible half-written), ffprobe reads it, it decodes to the same pictures
//! as the units the low-latency channel sent; replaying it re-sends its access units unchanged
//! (looped) with an init message built from its header; bad recordings are refused.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;

use fringecast_codec::{EncodedImage, Limits};
use fringecast_sim::SceneKind;
use fringecast_stream::protocol::{parse_au_header, InitMessage, FLAG_CONFIG, FLAG_KEY};
use fringecast_stream::{router, ServerConfig, SourceSpec, Stream, StreamConfig};
use fringecast_video::{AccessUnitSource, Fmp4Limits, H264Decoder, Mp4Reader, VideoReader};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("fc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

fn sphere() -> SourceSpec {
    SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 2,
        camera: None,
    }
}

fn serve(stream: &Stream) -> SocketAddr {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let addr = listener.local_addr().unwrap();
    let app = router(vec![stream.hub.clone()], ServerConfig::default());
    tokio::spawn(async move {
        let l = tokio::net::TcpListener::from_std(listener).unwrap();
        axum::serve(l, app.into_make_service_with_connect_info::<SocketAddr>())
            .await
            .unwrap()
    });
    addr
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn subscribe(addr: SocketAddr, id: &str) -> (Ws, InitMessage) {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/{id}"))
        .await
        .unwrap();
    let first = ws.next().await.unwrap().unwrap();
    let init: InitMessage = serde_json::from_str(first.to_text().unwrap()).unwrap();
    ws.send(Message::Text(
        r#"{"type":"subscribe","channel":"lowlatency"}"#.into(),
    ))
    .await
    .unwrap();
    (ws, init)
}

/// The next binary message: `(flags, index, payload)`.
async fn next_unit(ws: &mut Ws) -> (u8, u64, Vec<u8>) {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(20), ws.next())
            .await
            .expect("a unit within 20 s")
            .unwrap()
            .unwrap();
        if let Message::Binary(b) = m {
            let (flags, index, _) = parse_au_header(&b).unwrap();
            return (flags, index, b[24..].to_vec());
        }
    }
}

/// Decode Annex-B units (from a key frame on) to pictures keyed by timestamp.
fn decode_units(
    g: &fringecast_codec::LayoutGeometry,
    units: &[(i64, Vec<u8>)],
) -> BTreeMap<i64, Vec<u8>> {
    let mut dec = H264Decoder::new(g).unwrap();
    let mut out = BTreeMap::new();
    let mut img = EncodedImage::default();
    for (pts, data) in units {
        dec.send(data, *pts).unwrap();
        while let Some(p) = dec.receive(&mut img).unwrap() {
            out.insert(p, img.data.clone());
        }
    }
    dec.send_eof().unwrap();
    while let Some(p) = dec.receive(&mut img).unwrap() {
        out.insert(p, img.data.clone());
    }
    out
}

fn ffprobe_frames(path: &Path) -> (String, usize, usize, usize) {
    let out = std::process::Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_frames"])
        .args([
            "-show_entries",
            "stream=codec_name,width,height,nb_read_frames",
            "-of",
            "json",
        ])
        .arg(path)
        .output()
        .expect("ffprobe is installed by scripts/install-deps.sh");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let s = &v["streams"][0];
    (
        s["codec_name"].as_str().unwrap_or("").to_string(),
        s["width"].as_u64().unwrap_or(0) as usize,
        s["height"].as_u64().unwrap_or(0) as usize,
        s["nb_read_frames"]
            .as_str()
            .and_then(|n| n.parse().ok())
            .unwrap_or(0),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn record_finishes_cleanly_decodes_to_the_sent_frames_and_replays_unchanged() {
    let dir = temp_dir("record");
    let rec = dir.join("rec.mp4");
    let stream = Stream::start(
        &sphere(),
        &StreamConfig {
            record: Some(rec.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    let addr = serve(&stream);
    let (mut ws, init) = subscribe(addr, "sphere").await;
    let g = init.encoding.layout.geometry(init.width, init.height);
    let vcfg: fringecast_video::VideoConfig =
        serde_json::from_value(init.codec["video"].clone()).unwrap();
    // parameter sets, then ~1.5 s of units from a key frame on
    // (the key frames repeat the parameter sets, so a decoder can start there)
    let (flags, _, _) = next_unit(&mut ws).await;
    assert!(flags & FLAG_CONFIG != 0);
    let mut units = Vec::new();
    while units.len() < 45 {
        let (flags, index, data) = next_unit(&mut ws).await;
        assert!(
            !units.is_empty() || flags & FLAG_KEY != 0,
            "key frame first"
        );
        units.push((vcfg.pts_of(index), data));
    }
    // while recording, the file is under its target name and readable up to its last
    // complete fragment (what a crash would leave)
    let live = fringecast_video::recover(&rec, &Fmp4Limits::default()).unwrap();
    assert!(live.header.is_some(), "the init segment carries the header");
    drop(ws);
    drop(stream); // programmatic shutdown: what SIGINT/SIGTERM do in `fringecast serve`
    assert_eq!(
        files_in(&dir),
        vec!["rec.mp4".to_string()],
        "no temporaries left"
    );

    // ffprobe reads it, at the layout's image size
    let r = Mp4Reader::open(&rec, &Limits::default()).unwrap();
    let whole = fringecast_video::recover(&rec, &Fmp4Limits::default()).unwrap();
    assert_eq!(
        whole.torn_tail_bytes, 0,
        "a finished recording has no torn tail"
    );
    let n = whole.access_units.len();
    // every frame sent to the client (the recording may also hold earlier ones)
    assert!(n >= units.len(), "{n} frames recorded");
    assert_eq!(r.header().frame.params, init.encoding);
    assert_eq!(
        r.header().frame.calibration.as_ref(),
        Some(&init.calibration)
    );
    assert_eq!(
        ffprobe_frames(&rec),
        ("h264".into(), g.image_width, g.image_height, n)
    );
    // it decodes to the same pictures as the units sent on the low-latency channel
    let mut reader = VideoReader::new(r, &g).unwrap();
    let mut recorded = BTreeMap::new();
    let mut img = EncodedImage::default();
    while let Some(pts) = reader.next_image(&mut img).unwrap() {
        recorded.insert(pts, img.data.clone());
    }
    assert_eq!(recorded.len(), n);
    let sent = decode_units(&g, &units);
    assert_eq!(sent.len(), 45);
    for (pts, pic) in &sent {
        let r = recorded
            .get(pts)
            .expect("every sent frame is in the recording");
        assert!(r == pic, "frame at pts {pts} differs from the recording");
    }

    // --source rec.mp4: the init message comes from the recording's header …
    let spec = SourceSpec::parse(rec.to_str().unwrap(), 0).unwrap();
    assert_eq!(spec, SourceSpec::Recording(rec.clone()));
    assert_eq!(spec.id(), "rec");
    let replay = Stream::start(&spec, &StreamConfig::default()).unwrap();
    let addr = serve(&replay);
    let (mut ws, rinit) = subscribe(addr, "rec").await;
    assert_eq!(rinit.encoding, init.encoding);
    assert_eq!(rinit.calibration, init.calibration);
    assert_eq!(
        (rinit.width, rinit.height, rinit.fps, rinit.bayer),
        (init.width, init.height, init.fps, init.bayer)
    );
    assert_eq!(rinit.codec, init.codec);
    assert_eq!(rinit.hls.as_deref(), Some("/hls/rec/index.m3u8"));
    // … and its access units are re-sent byte for byte, looped
    let mut file_units = Vec::new();
    let mut r = Mp4Reader::open(&rec, &Limits::default()).unwrap();
    while let Some(au) = r.next_access_unit().unwrap() {
        file_units.push(au);
    }
    let (flags, _, _) = next_unit(&mut ws).await;
    assert!(flags & FLAG_CONFIG != 0, "parameter sets first");
    let (flags, index, data) = next_unit(&mut ws).await;
    assert!(flags & FLAG_KEY != 0);
    let key_positions: Vec<usize> = (0..n).filter(|&k| file_units[k].key).collect();
    let mut pos = (index as usize) % n;
    assert!(key_positions.contains(&pos), "starts at a key frame");
    assert!(data == file_units[pos].data);
    let mut last = index;
    let mut wrapped = false;
    for _ in 0..n + 5 {
        let (flags, index, data) = next_unit(&mut ws).await;
        assert_eq!(index, last + 1, "no unit lost on an idle machine");
        last = index;
        pos = (pos + 1) % n;
        wrapped |= pos == 0;
        assert!(
            data == file_units[pos].data,
            "unit {index} differs from the file"
        );
        assert_eq!(flags & FLAG_KEY != 0, file_units[pos].key);
    }
    assert!(wrapped, "the replay loops");
    drop(ws);
    drop(replay);
    // a truncated recording is refused as a source
    let bytes = std::fs::read(&rec).unwrap();
    let cut = dir.join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let e = Stream::start(&SourceSpec::Recording(cut), &StreamConfig::default()).unwrap_err();
    assert!(e.to_string().contains("truncated"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_recordings_are_refused_and_unfinished_ones_stay_readable() {
    let dir = temp_dir("badrec");
    // not an MP4
    let junk = dir.join("junk.mp4");
    std::fs::write(&junk, b"not a video at all").unwrap();
    let e = Stream::start(&SourceSpec::Recording(junk), &StreamConfig::default()).unwrap_err();
    assert!(e.to_string().contains("not a readable video file"), "{e}");
    // --record to a folder that does not exist: refused, nothing created
    let e = Stream::start(
        &sphere(),
        &StreamConfig {
            record: Some(dir.join("no/such/dir/rec.mp4")),
            ..Default::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("cannot create"), "{e}");
    // a recording stopped without finishing (an error on the way, a crash) leaves a valid
    // file: the init segment and every complete fragment (none here: 5 frames < 1 s)
    {
        use fringecast_stream::video::{H264Stage, VideoStage};
        let src = fringecast_stream::Source::load(&sphere()).unwrap();
        let enc = fringecast_codec::Encoder::new(
            &src.calibration,
            &fringecast_codec::EncoderConfig::new(
                fringecast_codec::FrameLayout::LumaTiles,
                fringecast_core::FringeAxis::X,
                36.0,
                380.0,
            ),
        )
        .unwrap();
        let mut st = H264Stage::new(
            fringecast_stream::pipeline::DEFAULT_VIDEO,
            enc.geometry(),
            30.0,
            Default::default(),
        )
        .unwrap();
        st.record(
            &dir.join("half.mp4"),
            fringecast_codec::FrameHeader {
                params: enc.params().clone(),
                calibration: Some(src.calibration.clone()),
            },
        )
        .unwrap();
        let g = enc.geometry();
        let mut img = EncodedImage::default();
        img.reshape(g.image_width, g.image_height, g.channels);
        let mut units = Vec::new();
        for i in 0..5 {
            st.encode(&img, i, &mut units).unwrap();
        }
        // dropped without finish()
    }
    let half = fringecast_video::recover(&dir.join("half.mp4"), &Fmp4Limits::default()).unwrap();
    assert_eq!(
        (half.complete_fragments, half.torn_tail_bytes),
        (0, 0),
        "{:?}",
        half.tail
    );
    assert!(half.header.is_some());
    assert_eq!(
        files_in(&dir),
        vec!["half.mp4".to_string(), "junk.mp4".to_string()]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bayer_sources_send_the_raw_colour_samples_for_the_client_to_demosaic() {
    use fringecast_core::{CfaPattern, FringeAxis, PatternSet};
    let rig = fringecast_sim::default_rig();
    let patterns = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let opts = fringecast_sim::RenderOptions {
        bayer: Some(CfaPattern::Rggb),
        ..Default::default()
    };
    let r = fringecast_sim::render::Renderer::new(&rig, &patterns, opts).unwrap();
    let images = r.render(&SceneKind::Bust.build(0.0), 0).images;
    let src = || fringecast_stream::Source {
        calibration: rig.clone(),
        patterns: patterns.clone(),
        width: 640,
        height: 480,
        bayer: Some(CfaPattern::Rggb),
        fps: 30.0,
        frames: vec![std::sync::Arc::new(images.clone())],
    };
    let cfg = StreamConfig {
        video: None, // lossless PNG units: the samples arrive exactly
        ..Default::default()
    };
    let stream = Stream::start_with("bust".into(), src(), &cfg).unwrap();
    let addr = serve(&stream);
    let (mut ws, init) = subscribe(addr, "bust").await;
    assert_eq!(init.bayer, Some(CfaPattern::Rggb));
    assert_eq!(
        init.encoding.texture,
        fringecast_codec::TextureMode::Bayer {
            cfa: CfaPattern::Rggb
        }
    );
    let (_, _, png) = next_unit(&mut ws).await;
    let (_, got, _) =
        fringecast_codec::decode_frame_bytes(&png, Some(&init.calibration), &Limits::default())
            .unwrap();
    drop(ws);
    drop(stream);
    // the local reconstruction of the same capture (demosaiced from the raw mosaic)
    let s = src();
    let mut rec = fringecast_geometry::Reconstructor::new(
        &s.calibration,
        &s.patterns,
        640,
        480,
        s.bayer,
        Default::default(),
    )
    .unwrap();
    let mut local = fringecast_geometry::Frame3d::new(640, 480);
    let refs: Vec<&[u8]> = images.iter().map(|p| p.as_slice()).collect();
    rec.process(&refs, &mut local).unwrap();
    // each pixel's own CFA channel arrives exactly; the other two are re-interpolated by the
    // decoder's demosaic from the (rounded) samples
    let (mut own_diff, mut other, mut n_other, mut coloured) = (0usize, 0.0f64, 0usize, 0usize);
    for y in 2..478 {
        for x in 2..638 {
            let i = y * 640 + x;
            let ch = CfaPattern::Rggb.channel_at(x, y);
            if got.texture[3 * i + ch] != local.texture[3 * i + ch] {
                own_diff += 1;
            }
            for c in (0..3).filter(|&c| c != ch) {
                other += (got.texture[3 * i + c] as f64 - local.texture[3 * i + c] as f64).abs();
                n_other += 1;
            }
            if (got.texture[3 * i] as i32 - got.texture[3 * i + 2] as i32).abs() > 30 {
                coloured += 1;
            }
        }
    }
    assert_eq!(own_diff, 0, "CFA samples changed on the way");
    assert!(
        other / n_other as f64 <= 1.0,
        "mean |Δ| {}",
        other / n_other as f64
    );
    assert!(
        coloured > 10_000,
        "the texture is colour, not grey: {coloured} pixels"
    );
}

/// A recording sink in memory that fails every write once it holds `limit` bytes (a full
/// disk).
#[derive(Debug)]
struct FullDisk {
    bytes: std::sync::Arc<std::sync::Mutex<Vec<u8>>>,
    limit: usize,
}

impl fringecast_video::fmp4::RecordSink for FullDisk {
    fn append(&mut self, b: &[u8]) -> std::io::Result<()> {
        let mut v = self.bytes.lock().unwrap();
        if v.len() + b.len() > self.limit {
            // a partial write, as a full disk leaves it
            let room = self.limit - v.len();
            v.extend_from_slice(&b[..room]);
            return Err(std::io::Error::other("No space left on device"));
        }
        v.extend_from_slice(b);
        Ok(())
    }
    fn sync(&mut self) -> std::io::Result<()> {
        Ok(())
    }
    fn truncate(&mut self, len: u64) -> std::io::Result<()> {
        self.bytes.lock().unwrap().truncate(len as usize);
        Ok(())
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_write_error_closes_the_recording_at_its_last_good_fragment_and_the_stream_goes_on() {
    use std::sync::atomic::Ordering;
    let bytes = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    // room for the init segment and a few fragments
    let sink = FullDisk {
        bytes: bytes.clone(),
        limit: 2_000_000,
    };
    let stream = Stream::start(
        &sphere(),
        &StreamConfig {
            record: Some("full.mp4".into()),
            record_sink: Some(fringecast_stream::pipeline::RecordSinkSlot::new(Box::new(
                sink,
            ))),
            ..Default::default()
        },
    )
    .unwrap();
    let addr = serve(&stream);
    let (mut ws, _) = subscribe(addr, "sphere").await;
    let rec = stream.hub.metrics.recording.clone();
    // units flow until the "disk" is full …
    let mut got = 0u64;
    while rec.errors.load(Ordering::Relaxed) == 0 {
        next_unit(&mut ws).await;
        got += 1;
        assert!(got < 30 * 120, "the recording never filled its 2 MB");
    }
    assert_eq!(rec.state_name(), "closed");
    // … and on after it: the stream is not torn down
    let (_, first_after, _) = next_unit(&mut ws).await;
    for _ in 0..45 {
        next_unit(&mut ws).await;
    }
    let (_, last, _) = next_unit(&mut ws).await;
    assert!(last > first_after + 40);
    assert!(!stream.hub.health.get().is_down());
    assert_eq!(
        rec.errors.load(Ordering::Relaxed),
        1,
        "one error, then closed"
    );
    // /metrics says so
    let body = reqwest_metrics(addr).await;
    assert!(
        body.contains("fringecast_recording_errors_total{stream=\"sphere\"} 1"),
        "{body}"
    );
    assert!(
        body.contains("fringecast_recording_state{stream=\"sphere\",state=\"closed\"} 1"),
        "{body}"
    );
    // what was written is a valid recording of whole fragments, the partial write cut off
    let data = bytes.lock().unwrap().clone();
    let fragments = rec.fragments.load(Ordering::Relaxed);
    assert!(fragments >= 1, "some fragments fit");
    let f = fringecast_video::Fmp4File::from_reader(
        std::io::Cursor::new(data.clone()),
        "full.mp4",
        &Fmp4Limits::default(),
    )
    .unwrap();
    let r = fringecast_video::fmp4::recover_from(f).unwrap();
    assert_eq!(r.torn_tail_bytes, 0, "{:?}", r.tail);
    assert_eq!(r.complete_fragments as u64, fragments);
    assert_eq!(
        r.access_units.len() as u64,
        rec.frames.load(Ordering::Relaxed)
    );
    assert!(data.len() <= 2_000_000);
    drop(ws);
    drop(stream);
    // finishing a closed recording does not reopen or count it again
    assert_eq!(rec.errors.load(Ordering::Relaxed), 1);
}

async fn reqwest_metrics(addr: SocketAddr) -> String {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .await
        .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).await.unwrap();
    out
}
