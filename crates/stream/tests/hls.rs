//! Live HLS on a free loopback port: the frames decoded from the segments rebuild the same 3D
//! as encoding and decoding the same captures locally (matched by timestamp → frame index);
//! 50 WebSocket and 50 HLS clients get their data while one WebSocket client reads nothing,
//! the pipeline keeps pace, and the stalled client is told how many frames it lost.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;

use fringecast_codec::{EncodedImage, Encoder, EncoderConfig, FrameLayout};
use fringecast_core::FringeAxis;
use fringecast_geometry::{Frame3d, Reconstructor};
use fringecast_sim::SceneKind;
use fringecast_stream::protocol::{parse_au_header, InitMessage};
use fringecast_stream::{
    serve_on, HlsFormat, HlsOptions, ServerConfig, Source, SourceSpec, Stream, StreamConfig,
};
use fringecast_testkit::http::get;
use fringecast_video::hls::{parse_media_playlist, parse_playlist, HlsSource, TS_OFFSET};
use fringecast_video::{Codec, Fmp4Limits, Fmp4Reader, VideoCodec, VideoReader, CLOCK_HZ};

const SUBSCRIBE: &str = r#"{"type":"subscribe","channel":"lowlatency"}"#;

fn sphere() -> SourceSpec {
    SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 2,
        camera: None,
    }
}

async fn start(video: &str, cfg: ServerConfig) -> (SocketAddr, Stream) {
    start_hls(video, HlsOptions::default(), cfg).await
}

async fn start_hls(video: &str, hls: HlsOptions, cfg: ServerConfig) -> (SocketAddr, Stream) {
    let stream = Stream::start(
        &sphere(),
        &StreamConfig {
            video: Some(video.into()),
            // a short ring, so that the stalled client overruns it well within the server's
            // 10 s send timeout even on a slow (shared, debug-build) machine
            client_ring: 16,
            hls,
            ..Default::default()
        },
    )
    .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let hubs = vec![stream.hub.clone()];
    tokio::spawn(serve_on(listener, hubs, cfg, std::future::pending()));
    (addr, stream)
}

/// The playlist once it lists at least `n` segments.
async fn playlist(addr: SocketAddr, url: &str, n: usize) -> String {
    for _ in 0..300 {
        let (h, body) = get(addr, url).await;
        if h.starts_with("HTTP/1.1 200") {
            let p = String::from_utf8(body).unwrap();
            if p.matches("#EXTINF").count() >= n {
                return p;
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    panic!("no playlist with {n} segments in 60 s");
}

async fn init_of(addr: SocketAddr) -> InitMessage {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/sphere"))
        .await
        .unwrap();
    let first = ws.next().await.unwrap().unwrap();
    serde_json::from_str(first.to_text().unwrap()).unwrap()
}

/// The sphere's two captures, sensed and frame-encoded here as the server does (luma tiles).
fn local_pictures(init: &InitMessage) -> Vec<EncodedImage> {
    let src = Source::load(&sphere()).unwrap();
    let mut rec = Reconstructor::new(
        &src.calibration,
        &src.patterns,
        640,
        480,
        None,
        Default::default(),
    )
    .unwrap();
    let enc = Encoder::new(
        &src.calibration,
        &EncoderConfig::new(FrameLayout::LumaTiles, FringeAxis::X, 36.0, 380.0),
    )
    .unwrap();
    assert_eq!(enc.params(), &init.encoding);
    let mut local_img = Vec::new();
    for f in &src.frames {
        let refs: Vec<&[u8]> = f.iter().map(|p| p.as_slice()).collect();
        let mut frame = Frame3d::new(640, 480);
        rec.process(&refs, &mut frame).unwrap();
        let mut e = EncodedImage::default();
        enc.encode_frame(&frame, &mut e).unwrap();
        local_img.push(e);
    }
    local_img
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hls_segments_rebuild_the_same_3d_as_a_local_decode() {
    // lossless luma: the HLS pictures must be exactly the frames encoded locally
    let (addr, stream) = start(
        "h264:lossless:pix=gray:preset=ultrafast:zerolatency",
        ServerConfig::default(),
    )
    .await;
    let init = init_of(addr).await;
    let url = init.hls.clone().unwrap();
    let text = playlist(addr, &url, 2).await;
    let dir = std::env::temp_dir().join(format!("fc-hls3d-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let entries = parse_playlist(&text, 100).unwrap();
    let mut fetched = Vec::new();
    for e in &entries {
        let (h, bytes) = get(addr, &format!("/hls/sphere/{}", e.uri)).await;
        if !h.starts_with("HTTP/1.1 200") {
            continue; // left the window meanwhile
        }
        assert!(h.contains("video/mp2t"), "{h}");
        std::fs::write(dir.join(&e.uri), bytes).unwrap();
        fetched.push(e.clone());
    }
    drop(stream);
    assert!(fetched.len() >= 2, "{text}");
    let g = init.encoding.layout.geometry(init.width, init.height);
    let mut reader = VideoReader::new(HlsSource::new(&dir, &fetched), &g).unwrap();
    let mut pictures = BTreeMap::new();
    let mut img = EncodedImage::default();
    while let Some(pts) = reader.next_image(&mut img).unwrap() {
        let index = ((pts - TS_OFFSET) as f64 * init.fps / CLOCK_HZ as f64).round() as u64;
        pictures.insert(index, img.data.clone());
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(pictures.len() >= 40, "{} pictures", pictures.len());

    // the same captures, sensed and frame-encoded here, then decoded with the init message
    let local_img = local_pictures(&init);
    let mut dec = fringecast_codec::Decoder::new(&init.calibration, &init.encoding).unwrap();
    let (mut a, mut b) = (Frame3d::new(640, 480), Frame3d::new(640, 480));
    let mut checked_3d = [false; 2];
    for (index, pic) in &pictures {
        let k = (*index % 2) as usize;
        assert!(
            *pic == local_img[k].data,
            "HLS picture of frame {index} differs from the local encoding of capture {k}"
        );
        if !checked_3d[k] {
            let hls = EncodedImage {
                data: pic.clone(),
                ..local_img[k].clone()
            };
            dec.decode(&hls, &mut a).unwrap();
            dec.decode(&local_img[k], &mut b).unwrap();
            assert!(a
                .xyz
                .iter()
                .zip(&b.xyz)
                .all(|(p, q)| p.to_bits() == q.to_bits()));
            assert!(a.valid_count() > 250_000);
            checked_3d[k] = true;
        }
    }
    assert_eq!(checked_3d, [true, true]);
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A WebSocket client whose socket has a tiny receive buffer, so that not reading stalls the
/// server's sends quickly.
async fn stalled_client(addr: SocketAddr) -> Ws {
    let sock = tokio::net::TcpSocket::new_v4().unwrap();
    sock.set_recv_buffer_size(4096).unwrap();
    let tcp = sock.connect(addr).await.unwrap();
    let (mut ws, _) = tokio_tungstenite::client_async(
        format!("ws://{addr}/ws/sphere"),
        tokio_tungstenite::MaybeTlsStream::Plain(tcp),
    )
    .await
    .unwrap();
    ws.next().await.unwrap().unwrap(); // init
    ws.send(Message::Text(SUBSCRIBE.into())).await.unwrap();
    ws
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn fifty_websocket_and_fifty_hls_clients_and_a_stalled_one() {
    let (addr, stream) = start(
        fringecast_stream::pipeline::DEFAULT_VIDEO,
        ServerConfig {
            requests_per_second: 5000.0,
            burst: 5000.0,
            // a stalled client's socket fills after 64 KiB instead of the kernel's up to 4 MiB
            send_buffer: Some(64 * 1024),
            ..Default::default()
        },
    )
    .await;
    let hub = stream.hub.clone();
    let url = init_of(addr).await.hls.unwrap();
    playlist(addr, &url, 1).await;
    let encoded = || hub.metrics.frames_encoded.load(Ordering::Relaxed);
    // the pipeline's own rate on this machine without clients (it is shared and the tests
    // are a debug build, so 30 Hz is not a given), over 2 s
    let (b0, tb) = (encoded(), Instant::now());
    tokio::time::sleep(Duration::from_secs(2)).await;
    let baseline = ((encoded() - b0) as f64 / tb.elapsed().as_secs_f64()).min(30.0);
    let mut stalled = stalled_client(addr).await;
    let (s0, t_stall) = (encoded(), Instant::now());
    let e0 = encoded();
    let t0 = Instant::now();
    let mut ws_tasks = Vec::new();
    for _ in 0..50 {
        ws_tasks.push(tokio::spawn(async move {
            let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/sphere"))
                .await
                .unwrap();
            ws.send(Message::Text(SUBSCRIBE.into())).await.unwrap();
            let mut got = 0;
            while got < 30 {
                let m = tokio::time::timeout(Duration::from_secs(30), ws.next())
                    .await
                    .expect("a unit within 30 s")
                    .unwrap()
                    .unwrap();
                if let Message::Binary(b) = m {
                    assert!(parse_au_header(&b).is_some());
                    got += 1;
                }
            }
            got
        }));
    }
    let mut hls_tasks = Vec::new();
    for _ in 0..50 {
        let url = url.clone();
        hls_tasks.push(tokio::spawn(async move {
            // poll the live playlist like a player; fetch two distinct segments
            let mut seen = std::collections::BTreeSet::new();
            for _ in 0..200 {
                let (h, body) = get(addr, &url).await;
                if h.starts_with("HTTP/1.1 200") {
                    let entries = parse_playlist(&String::from_utf8(body).unwrap(), 100).unwrap();
                    if let Some(e) = entries.last().filter(|e| !seen.contains(&e.sequence)) {
                        let (h, bytes) = get(addr, &format!("/hls/sphere/{}", e.uri)).await;
                        if h.starts_with("HTTP/1.1 200") {
                            assert!(h.contains("video/mp2t"), "{h}");
                            assert!(!bytes.is_empty() && bytes.len() % 188 == 0);
                            assert!(bytes.chunks(188).all(|p| p[0] == 0x47));
                            seen.insert(e.sequence);
                        }
                    }
                }
                if seen.len() >= 2 {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(250)).await;
            }
            seen.len()
        }));
    }
    for t in ws_tasks {
        assert_eq!(t.await.unwrap(), 30);
    }
    for t in hls_tasks {
        assert_eq!(t.await.unwrap(), 2, "an HLS client got two segments");
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let n = encoded() - e0;
    // loose: with 100 clients and a stalled one the pipeline kept at least half of its own
    // pace (which is the 30 Hz clock on an idle machine)
    assert!(
        n as f64 >= 0.5 * baseline * elapsed,
        "{n} frames encoded in {elapsed:.1} s; {baseline:.1} frames/s without clients"
    );
    // keep the stalled client stalled until its ring (16 units) has surely overrun, but
    // read again before the server's 10 s send timeout would disconnect it
    while encoded() < s0 + 40 && t_stall.elapsed() < Duration::from_secs(8) {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    // now it reads: after what the socket buffers held, it is told how many it lost
    let mut lost = None;
    let mut units = 0;
    let deadline = Instant::now() + Duration::from_secs(30);
    while lost.is_none() && Instant::now() < deadline {
        match tokio::time::timeout(Duration::from_secs(10), stalled.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => {
                let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                if v["type"] == "dropped" {
                    lost = v["frames"].as_u64();
                }
            }
            Ok(Some(Ok(Message::Binary(_)))) => units += 1,
            Ok(Some(Ok(_))) => {}
            other => panic!("stalled client: {other:?} after {units} units"),
        }
    }
    let lost = lost.expect("the stalled client is told it lost frames");
    assert!(lost > 0);
    assert!(hub.metrics.units_dropped_clients.load(Ordering::Relaxed) >= lost);
    eprintln!("stalled client: {units} units buffered, then told {lost} lost");
    drop(stalled);
    drop(stream);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn soak_run_reports_what_its_clients_got() {
    // a smoke test of the load command's machinery (its figures are in the README)
    let stream = Stream::start(
        &sphere(),
        &StreamConfig {
            video: Some(fringecast_stream::pipeline::DEFAULT_VIDEO.into()),
            ..Default::default()
        },
    )
    .unwrap();
    // the HLS clients start at the live edge: let there be one
    for _ in 0..600 {
        if stream.hub.playlist().is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let r = fringecast_stream::soak::run(
        stream.hub.clone(),
        fringecast_stream::soak::SoakConfig {
            clients: 2,
            stalled: 1,
            hls_clients: 2,
            churn: 2,
            duration: Duration::from_secs(4),
        },
    )
    .await
    .unwrap();
    assert!(r.frames_captured > 0 && r.units_received_total > 0, "{r:?}");
    assert_eq!(r.clients_failed, 0, "{r:?}");
    assert!(
        r.latency_ms_p50.is_finite() && r.latency_ms_p50 >= 0.0,
        "{r:?}"
    );
    assert!(r.rss_mib_max >= r.rss_mib_start.min(r.rss_mib_end), "{r:?}");
    assert!(r.hls_segments_total >= 1 && r.hls_bytes_total > 0, "{r:?}");
    // two churning clients reading 0.2–2 s each in 4 s: at least two connections each, each
    // of which received a unit
    assert!(r.churn_connects >= 4, "{r:?}");
    assert_eq!(r.churn_failures, 0, "{r:?}");
    // two healthy readers on loopback get every unit the other one got
    assert_eq!(r.units_lost_healthy, 0, "{r:?}");
}

/// `ATTR=value` of an HLS tag line (quotes removed).
fn attr<'a>(line: &'a str, name: &str) -> Option<&'a str> {
    let at = line.find(&format!("{name}="))? + name.len() + 1;
    let rest = &line[at..];
    Some(match rest.strip_prefix('"') {
        Some(q) => q.split('"').next().unwrap_or(""),
        None => rest.split(',').next().unwrap_or(""),
    })
}

/// Fetch the segments a playlist lists (those still there), its init segment, into `dir`.
async fn fetch_fmp4(
    addr: SocketAddr,
    text: &str,
    dir: &std::path::Path,
) -> fringecast_video::hls::MediaPlaylist {
    fetch_fmp4_from(addr, "/hls/sphere", text, dir).await
}

/// [`fetch_fmp4`] for the playlist of the folder `base`.
async fn fetch_fmp4_from(
    addr: SocketAddr,
    base: &str,
    text: &str,
    dir: &std::path::Path,
) -> fringecast_video::hls::MediaPlaylist {
    let mut p = parse_media_playlist(text, 100).unwrap();
    let map = p.map.clone().expect("an EXT-X-MAP");
    let (h, init) = get(addr, &format!("{base}/{map}")).await;
    assert!(
        h.starts_with("HTTP/1.1 200") && h.contains("video/mp4"),
        "{h}"
    );
    assert!(h.contains("immutable"), "{h}");
    std::fs::write(dir.join(&map), init).unwrap();
    let mut kept = Vec::new();
    for e in &p.entries {
        let (h, bytes) = get(addr, &format!("{base}/{}", e.uri)).await;
        if h.starts_with("HTTP/1.1 200") {
            assert!(h.contains("video/mp4"), "{h}");
            std::fs::write(dir.join(&e.uri), bytes).unwrap();
            kept.push(e.clone());
        }
    }
    p.entries = kept;
    p
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ll_hls_fmp4_parts_block_and_rebuild_the_same_pictures() {
    let (addr, stream) = start_hls(
        "h264:lossless:pix=gray:preset=ultrafast:zerolatency",
        HlsOptions {
            format: Some(HlsFormat::Fmp4),
            part_target: Some(0.2),
        },
        ServerConfig::default(),
    )
    .await;
    let init = init_of(addr).await;
    assert_eq!(init.hls_format, Some(HlsFormat::Fmp4));
    assert_eq!(init.ll_hls.as_ref().unwrap()["part_target"], 0.2);
    let url = init.hls.clone().unwrap();
    let text = playlist(addr, &url, 3).await;
    for tag in [
        "#EXT-X-VERSION:9\n",
        "#EXT-X-SERVER-CONTROL:CAN-BLOCK-RELOAD=YES,PART-HOLD-BACK=0.600\n",
        "#EXT-X-PART-INF:PART-TARGET=0.200\n",
        "#EXT-X-MAP:URI=\"init_",
        "#EXT-X-PRELOAD-HINT:TYPE=PART,URI=\"part_",
    ] {
        assert!(text.contains(tag), "{tag:?} missing:\n{text}");
    }
    // parts: at most the target long, the first of each segment independent, and a
    // segment's parts are its bytes
    let mut parts: Vec<(String, f64, bool)> = Vec::new();
    let mut complete: Option<(String, Vec<(String, f64, bool)>)> = None;
    for l in text.lines() {
        if l.starts_with("#EXT-X-PART:") {
            let d: f64 = attr(l, "DURATION").unwrap().parse().unwrap();
            assert!(d > 0.0 && d <= 0.2 + 1e-6, "{l}");
            parts.push((
                attr(l, "URI").unwrap().into(),
                d,
                l.contains("INDEPENDENT=YES"),
            ));
        } else if !l.starts_with('#') && !parts.is_empty() {
            complete = Some((l.to_string(), std::mem::take(&mut parts)));
        }
    }
    let (seg_uri, seg_parts) = complete.expect("a complete segment listed with its parts");
    assert!(
        seg_parts[0].2 && seg_parts[1..].iter().all(|p| !p.2),
        "{seg_parts:?}"
    );
    let (h, seg) = get(addr, &format!("/hls/sphere/{seg_uri}")).await;
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
    let mut cat = Vec::new();
    for (u, _, _) in &seg_parts {
        let (h, b) = get(addr, &format!("/hls/sphere/{u}")).await;
        assert!(
            h.starts_with("HTTP/1.1 200") && h.contains("immutable"),
            "{h}"
        );
        cat.extend(b);
    }
    assert!(cat == seg, "{seg_uri} is not its parts concatenated");

    // blocking reload: from a fresh playlist, ask for the first part of the segment after
    // the one being built (about a second away) and, at the same time, for the hinted part:
    // the playlist answer lists the part asked for, the part answer is the hinted part's bytes
    let (_, fresh) = get(addr, &url).await;
    let fresh = String::from_utf8(fresh).unwrap();
    let hint = fresh
        .lines()
        .find(|l| l.starts_with("#EXT-X-PRELOAD-HINT"))
        .and_then(|l| attr(l, "URI"))
        .unwrap()
        .to_string();
    let (msn, _) = hint
        .strip_prefix("part_")
        .and_then(|h| h.strip_suffix(".m4s"))
        .and_then(|h| h.split_once('_'))
        .map(|(a, b)| (a.parse::<u64>().unwrap(), b.parse::<u32>().unwrap()))
        .unwrap();
    let blocked = format!("{url}?_HLS_msn={}&_HLS_part=0", msn + 1);
    let hinted = format!("/hls/sphere/{hint}");
    let (pl, part) = tokio::join!(get(addr, &blocked), get(addr, &hinted));
    assert!(pl.0.starts_with("HTTP/1.1 200"), "{}", pl.0);
    let pl_text = String::from_utf8(pl.1).unwrap();
    // a blocking reload's answer is cacheable for six target durations (a unique URL)
    let target: u64 = pl_text
        .lines()
        .find_map(|l| l.strip_prefix("#EXT-X-TARGETDURATION:"))
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        pl.0.contains(&format!("max-age={}\r", 6 * target)),
        "{}",
        pl.0
    );
    let want = format!("URI=\"part_{}_0.m4s\"", msn + 1);
    assert!(pl_text.contains(&want), "{want} not in\n{pl_text}");
    assert!(
        pl_text.contains(&format!("URI=\"{hint}\"")),
        "{hint} not in\n{pl_text}"
    );
    assert!(
        part.0.starts_with("HTTP/1.1 200") && !part.1.is_empty(),
        "{}",
        part.0
    );
    // refused at once: too far ahead, a part without a sequence number, a name not served
    let last = parse_playlist(&pl_text, 100)
        .unwrap()
        .last()
        .unwrap()
        .sequence;
    for (q, status) in [
        (format!("{url}?_HLS_msn={}", last + 3), "400"),
        (format!("{url}?_HLS_part=1"), "400"),
        (format!("{url}?_HLS_msn=x"), "400"),
        ("/hls/sphere/seg_1.ts".to_string(), "404"),
        (format!("/hls/sphere/part_{}_0.m4s", last + 5), "404"),
        ("/hls/sphere/init_1.mp4".to_string(), "404"),
    ] {
        let (h, _) = get(addr, &q).await;
        assert!(h.starts_with(&format!("HTTP/1.1 {status}")), "{q}: {h}");
    }

    // the segments, read after their init segment, are exactly the frames encoded here
    let dir = tempfile::tempdir().unwrap();
    let text = playlist(addr, &url, 3).await;
    let p = fetch_fmp4(addr, &text, dir.path()).await;
    drop(stream);
    assert!(p.entries.len() >= 2, "{text}");
    let g = init.encoding.layout.geometry(init.width, init.height);
    let src = HlsSource::with_map(dir.path(), &p, &Fmp4Limits::default()).unwrap();
    assert_eq!(src.codec(), Codec::H264);
    let mut reader = VideoReader::new(src, &g).unwrap();
    let local = local_pictures(&init);
    let (mut img, mut n) = (EncodedImage::default(), 0);
    while let Some(pts) = reader.next_image(&mut img).unwrap() {
        // fMP4 keeps the access units' own times: index · 90 kHz / fps
        let index = (pts as f64 * init.fps / CLOCK_HZ as f64).round() as u64;
        assert!(
            img.data == local[(index % 2) as usize].data,
            "fMP4 HLS picture of frame {index} differs from the local encoding"
        );
        n += 1;
    }
    assert!(n >= 40, "{n} pictures");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hevc_streams_carry_fmp4_hls_with_an_hvc1_track() {
    let (addr, stream) = start(
        "hevc:crf=24:preset=ultrafast:zerolatency",
        ServerConfig::default(),
    )
    .await;
    let init = init_of(addr).await;
    assert_eq!(init.hls_format, Some(HlsFormat::Fmp4));
    assert!(init.ll_hls.is_none());
    let url = init.hls.clone().unwrap();
    let text = playlist(addr, &url, 2).await;
    assert!(
        text.contains("#EXT-X-VERSION:7\n") && !text.contains("#EXT-X-PART"),
        "{text}"
    );
    let dir = tempfile::tempdir().unwrap();
    let p = fetch_fmp4(addr, &text, dir.path()).await;
    drop(stream);
    let map = std::fs::read(dir.path().join(p.map.as_ref().unwrap())).unwrap();
    let r = Fmp4Reader::parse(&map, &Fmp4Limits::default()).unwrap();
    let g = init.encoding.layout.geometry(init.width, init.height);
    assert_eq!(
        (r.codec(), r.size()),
        (
            VideoCodec::Hevc,
            (g.image_width as u32, g.image_height as u32)
        )
    );
    let src = HlsSource::with_map(dir.path(), &p, &Fmp4Limits::default()).unwrap();
    assert_eq!(src.codec(), Codec::Hevc);
    let mut reader = VideoReader::with_codec(src, &g, Codec::Hevc).unwrap();
    let mut img = EncodedImage::default();
    let mut n = 0;
    while reader.next_image(&mut img).unwrap().is_some() {
        n += 1;
    }
    assert!(n >= 20, "{n} HEVC pictures");
    // HEVC in MPEG-TS, or LL-HLS parts in MPEG-TS, are refused with what to do instead
    for (video, hls, want) in [
        (
            "hevc:crf=24:preset=ultrafast:zerolatency",
            HlsOptions {
                format: Some(HlsFormat::Ts),
                part_target: None,
            },
            "--hls-format fmp4",
        ),
        (
            "h264:crf=20:preset=ultrafast:zerolatency",
            HlsOptions {
                format: Some(HlsFormat::Ts),
                part_target: Some(0.2),
            },
            "need fMP4 segments",
        ),
    ] {
        let cfg = StreamConfig {
            video: Some(video.into()),
            hls,
            ..Default::default()
        };
        let Err(e) = Stream::start(&sphere(), &cfg) else {
            panic!("{video} with {hls:?} was not refused");
        };
        let e = e.to_string();
        assert!(e.contains(want), "{e}");
    }
}

/// Mean distance (mm) between the points of two frames that both hold, and how many.
fn mean_3d_error(a: &Frame3d, b: &Frame3d) -> (f64, usize) {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (p, q) in a.xyz.chunks_exact(3).zip(b.xyz.chunks_exact(3)) {
        if p.iter().chain(q).all(|v| v.is_finite()) {
            let d2: f32 = p.iter().zip(q).map(|(x, y)| (x - y) * (x - y)).sum();
            sum += f64::from(d2.sqrt());
            n += 1;
        }
    }
    (sum / n.max(1) as f64, n)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ladder_lists_aligned_renditions_that_each_rebuild_the_3d() {
    use fringecast_stream::pipeline::RenditionSpec;
    let main = "h264:lossless:pix=gray:preset=ultrafast:zerolatency";
    let rung = |name: &str, crf: u32| RenditionSpec {
        name: name.into(),
        video: format!("h264:crf={crf}:pix=gray:preset=ultrafast:zerolatency"),
    };
    let stream = Stream::start(
        &sphere(),
        &StreamConfig {
            video: Some(main.into()),
            hls: HlsOptions {
                format: Some(HlsFormat::Fmp4),
                part_target: None,
            },
            renditions: vec![rung("fine", 10), rung("coarse", 34)],
            ..Default::default()
        },
    )
    .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(serve_on(
        listener,
        vec![stream.hub.clone()],
        ServerConfig::default(),
        std::future::pending(),
    ));
    let init = init_of(addr).await;
    assert_eq!(init.hls.as_deref(), Some("/hls/sphere/master.m3u8"));
    let ladder = init
        .ladder
        .clone()
        .expect("the init message lists the ladder");
    let names: Vec<_> = ladder.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["main", "fine", "coarse"]);
    assert_eq!(ladder[2]["playlist"], "/hls/sphere/coarse/index.m3u8");

    // every rendition's playlist has segments; then the master lists all three
    let mut texts = Vec::new();
    for base in ["/hls/sphere", "/hls/sphere/fine", "/hls/sphere/coarse"] {
        texts.push((base, playlist(addr, &format!("{base}/index.m3u8"), 3).await));
    }
    let (h, master) = get(addr, "/hls/sphere/master.m3u8").await;
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
    assert!(h.contains("application/vnd.apple.mpegurl"), "{h}");
    assert!(h.contains("max-age="), "{h}");
    let master = String::from_utf8(master).unwrap();
    let g = init.encoding.layout.geometry(init.width, init.height);
    let rows: Vec<(&str, &str)> = master
        .lines()
        .zip(master.lines().skip(1))
        .filter(|(l, _)| l.starts_with("#EXT-X-STREAM-INF:"))
        .collect();
    assert_eq!(
        rows.iter().map(|r| r.1).collect::<Vec<_>>(),
        ["index.m3u8", "fine/index.m3u8", "coarse/index.m3u8"],
        "{master}"
    );
    let mut rates = Vec::new();
    for ((inf, _), r) in rows.iter().zip(&ladder) {
        // (each its own profile: the lossless one is High 4:4:4)
        let codec = r["codec"]["codec_string"].as_str().unwrap();
        assert_eq!(attr(inf, "CODECS"), Some(codec), "{inf}");
        assert_eq!(attr(inf, "NAME"), r["name"].as_str(), "{inf}");
        assert_eq!(
            attr(inf, "RESOLUTION"),
            Some(format!("{}x{}", g.image_width, g.image_height).as_str()),
            "{inf}"
        );
        let peak: u64 = attr(inf, "BANDWIDTH").unwrap().parse().unwrap();
        let avg: u64 = attr(inf, "AVERAGE-BANDWIDTH").unwrap().parse().unwrap();
        assert!(avg > 0 && avg <= peak, "{inf}");
        rates.push(avg);
    }
    // lossless > CRF 10 > CRF 34
    assert!(
        rates[0] > rates[1] && rates[1] > rates[2],
        "{rates:?}\n{master}"
    );

    // the renditions' segments align: the same media sequence numbers with the same durations
    let lists: Vec<_> = texts
        .iter()
        .map(|(_, t)| parse_media_playlist(t, 100).unwrap())
        .collect();
    let common: Vec<u64> = lists[0]
        .entries
        .iter()
        .map(|e| e.sequence)
        .filter(|q| {
            lists[1..]
                .iter()
                .all(|l| l.entries.iter().any(|e| e.sequence == *q))
        })
        .collect();
    assert!(!common.is_empty(), "no segment in all three playlists");
    for q in &common {
        let d: Vec<f64> = lists
            .iter()
            .map(|l| {
                l.entries
                    .iter()
                    .find(|e| e.sequence == *q)
                    .unwrap()
                    .duration
            })
            .collect();
        assert!(
            d.iter().all(|x| (x - d[0]).abs() < 1e-3),
            "segment {q}: durations {d:?}"
        );
    }

    // each rendition's segments rebuild the sphere with the one init message: the main one
    // exactly the local encoding, the others within their rate's error, coarser for less
    let local = local_pictures(&init);
    let mut dec = fringecast_codec::Decoder::new(&init.calibration, &init.encoding).unwrap();
    let (mut a, mut b) = (Frame3d::new(640, 480), Frame3d::new(640, 480));
    // (all fetched first: decoding takes longer than the window keeps a segment)
    let mut fetched = Vec::new();
    for (base, _) in &texts {
        let text = playlist(addr, &format!("{base}/index.m3u8"), 3).await;
        let dir = tempfile::tempdir().unwrap();
        let p = fetch_fmp4_from(addr, base, &text, dir.path()).await;
        fetched.push((*base, dir, p));
    }
    let mut errors = Vec::new();
    for (base, dir, p) in &fetched {
        let src = HlsSource::with_map(dir.path(), p, &Fmp4Limits::default()).unwrap();
        let mut reader = VideoReader::new(src, &g).unwrap();
        let (mut img, mut worst, mut n) = (EncodedImage::default(), 0.0f64, 0);
        while let Some(pts) = reader.next_image(&mut img).unwrap() {
            let index = (pts as f64 * init.fps / CLOCK_HZ as f64).round() as u64;
            let want = &local[(index % 2) as usize];
            dec.decode(&img, &mut a).unwrap();
            dec.decode(want, &mut b).unwrap();
            let (e, pts_both) = mean_3d_error(&a, &b);
            assert!(
                pts_both > 200_000,
                "{base}: frame {index} keeps {pts_both} points"
            );
            if *base == "/hls/sphere" {
                assert!(
                    img.data == want.data,
                    "{base}: frame {index} is not lossless"
                );
            }
            worst = worst.max(e);
            n += 1;
        }
        assert!(n >= 40, "{base}: {n} pictures");
        errors.push(worst);
    }
    // a soak's HLS clients read every rendition in turn (three clients: one each)
    let requests = |h: &fringecast_stream::Hub| h.metrics.hls_requests.load(Ordering::Relaxed);
    let hubs: Vec<_> = std::iter::once(stream.hub.clone())
        .chain(stream.hub.renditions.iter().cloned())
        .collect();
    let before: Vec<u64> = hubs.iter().map(|h| requests(h)).collect();
    let r = fringecast_stream::soak::run(
        stream.hub.clone(),
        fringecast_stream::soak::SoakConfig {
            clients: 0,
            stalled: 0,
            hls_clients: 3,
            churn: 0,
            duration: Duration::from_secs(3),
        },
    )
    .await
    .unwrap();
    assert!(r.hls_segments_total >= 1, "{r:?}");
    for (h, b) in hubs.iter().zip(before) {
        assert!(
            requests(h) > b,
            "rendition {:?}: no soak request",
            h.rendition.as_ref().map(|r| &r.name)
        );
    }
    drop(stream);
    assert_eq!(errors[0], 0.0);
    assert!(
        errors[1] > 0.0 && errors[1] < errors[2] && errors[2] < 1.0,
        "worst mean 3D errors (mm) of main, fine, coarse: {errors:?}"
    );

    // what is not served: no such rendition, a bad name, a master without a ladder
    for (q, status) in [
        ("/hls/sphere/nope/index.m3u8", "404"),
        ("/hls/sphere/Fine/index.m3u8", "400"),
        ("/hls/nope/fine/index.m3u8", "404"),
    ] {
        let (h, _) = get(addr, q).await;
        assert!(h.starts_with(&format!("HTTP/1.1 {status}")), "{q}: {h}");
    }
}

#[test]
fn a_ladder_whose_renditions_differ_in_what_they_carry_is_refused() {
    use fringecast_stream::pipeline::RenditionSpec;
    let main = "h264:crf=20:pix=gray:preset=ultrafast:zerolatency";
    for (name, video, want) in [
        (
            "tiles",
            "h264:crf=30:pix=gray:preset=ultrafast:zerolatency:layout=paper",
            "layout",
        ),
        (
            "colour",
            "h264:crf=30:pix=yuv420p:preset=ultrafast:zerolatency",
            "pixel format",
        ),
        ("other", "hevc:crf=30:preset=ultrafast:zerolatency", "codec"),
        (
            "gop",
            "h264:crf=30:pix=gray:preset=ultrafast:zerolatency:keyint=60",
            "key-frame interval",
        ),
        ("main", main, "other than"),
        ("Bad", main, "expected 1 to 16"),
    ] {
        let cfg = StreamConfig {
            video: Some(main.into()),
            renditions: vec![RenditionSpec {
                name: name.into(),
                video: video.into(),
            }],
            ..Default::default()
        };
        let Err(e) = Stream::start(&sphere(), &cfg) else {
            panic!("rendition {name} ({video}) was not refused");
        };
        let e = e.to_string();
        assert!(e.contains(want), "{name}: {e}");
    }
    // no ladder for frames sent as PNG; NAME=SPEC syntax
    let cfg = StreamConfig {
        video: None,
        renditions: vec![RenditionSpec::parse("cellular=h264:crf=30").unwrap()],
        ..Default::default()
    };
    let e = Stream::start(&sphere(), &cfg).err().unwrap().to_string();
    assert!(e.contains("not png"), "{e}");
    let e = RenditionSpec::parse("cellular").unwrap_err().to_string();
    assert!(e.contains("NAME=SPEC"), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn av1_streams_carry_fmp4_hls_and_ll_hls_parts_with_an_av01_track() {
    let (addr, stream) = start_hls(
        "av1:crf=35:zerolatency",
        HlsOptions {
            format: None,
            part_target: Some(0.2),
        },
        ServerConfig::default(),
    )
    .await;
    let init = init_of(addr).await;
    assert_eq!(init.hls_format, Some(HlsFormat::Fmp4));
    assert_eq!(init.ll_hls.as_ref().unwrap()["part_target"], 0.2);
    let codec_string = init.codec["codec_string"].as_str().unwrap().to_string();
    assert!(
        codec_string.starts_with("av01.0.") && codec_string.ends_with(".08"),
        "{codec_string}"
    );
    let url = init.hls.clone().unwrap();
    let text = playlist(addr, &url, 2).await;
    assert!(
        text.contains("#EXT-X-PART-INF:PART-TARGET=0.200\n") && text.contains("INDEPENDENT=YES"),
        "{text}"
    );
    let dir = tempfile::tempdir().unwrap();
    let p = fetch_fmp4(addr, &text, dir.path()).await;
    drop(stream);
    let map = std::fs::read(dir.path().join(p.map.as_ref().unwrap())).unwrap();
    let r = Fmp4Reader::parse(&map, &Fmp4Limits::default()).unwrap();
    let g = init.encoding.layout.geometry(init.width, init.height);
    assert_eq!(
        (r.codec(), r.size()),
        (
            VideoCodec::Av1,
            (g.image_width as u32, g.image_height as u32)
        )
    );
    // the init segment's av1C gives the init message's codec string
    assert_eq!(
        fringecast_video::obu::codec_string(r.parameter_sets()).unwrap(),
        codec_string
    );
    let src = HlsSource::with_map(dir.path(), &p, &Fmp4Limits::default()).unwrap();
    assert_eq!(src.codec(), Codec::Av1);
    let mut reader = VideoReader::with_codec(src, &g, Codec::Av1).unwrap();
    let local = local_pictures(&init);
    let (mut img, mut n) = (EncodedImage::default(), 0);
    while let Some(pts) = reader.next_image(&mut img).unwrap() {
        // lossy: each picture is close to its own capture's local encoding, not the other's
        let index = (pts as f64 * init.fps / CLOCK_HZ as f64).round() as u64;
        let diff = |a: &[u8]| {
            a.iter()
                .zip(&img.data)
                .map(|(&x, &y)| (x as i32 - y as i32).unsigned_abs() as f64)
                .sum::<f64>()
                / a.len() as f64
        };
        let (own, other) = (
            diff(&local[(index % 2) as usize].data),
            diff(&local[(index % 2 + 1) as usize % 2].data),
        );
        assert!(
            own < 4.0 && own <= other,
            "AV1 HLS picture of frame {index}: mean |Δ| {own:.2} from its capture, {other:.2} \
             from the other"
        );
        n += 1;
    }
    assert!(n >= 20, "{n} AV1 pictures");
    // AV1 in MPEG-TS is refused with what to do instead
    let cfg = StreamConfig {
        video: Some("av1:crf=35:zerolatency".into()),
        hls: HlsOptions {
            format: Some(HlsFormat::Ts),
            part_target: None,
        },
        ..Default::default()
    };
    let Err(e) = Stream::start(&sphere(), &cfg) else {
        panic!("AV1 in MPEG-TS HLS was not refused");
    };
    let e = e.to_string();
    assert!(e.contains("av1") && e.contains("--hls-format fmp4"), "{e}");
}
