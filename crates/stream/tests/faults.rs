//! Faults the live system survives (loopback only): a source that stops delivering frames for
//! 10 s (viewers are told `stalled`, then `live`; the stream is never down), a video encoder
//! that fails mid-stream (it restarts at the next frame, a key frame, and says so; another
//! stream is unaffected), and connection storms (1000 WebSocket connects/disconnects,
//! half-open and garbage-sending sockets, oversized client frames, readers that never read):
//! the process's file descriptors and memory come back to their starting level.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use futures_util::{SinkExt, StreamExt};

use fringecast_sim::SceneKind;
use fringecast_stream::pipeline::FaultHook;
use fringecast_stream::protocol::{parse_au_header, ServerMessage, FLAG_CONFIG, FLAG_KEY};
use fringecast_stream::{
    router, CaptureEvent, CaptureImages, CaptureSource, Hub, ServerConfig, Source, SourceInfo,
    SourceSpec, Stream, StreamConfig, StreamError,
};
use tokio_tungstenite::tungstenite::Message;

/// A live-like source (20 ms a frame) that blocks once for `pause_ms` when asked (a camera
/// that stops delivering without saying why).
struct Pausing {
    info: SourceInfo,
    frame: CaptureImages,
    index: u64,
    pause_ms: Arc<AtomicU64>,
}

impl CaptureSource for Pausing {
    fn info(&self) -> &SourceInfo {
        &self.info
    }
    fn next(&mut self, out: &mut CaptureImages) -> Result<CaptureEvent, StreamError> {
        std::thread::sleep(Duration::from_millis(20));
        let p = self.pause_ms.swap(0, Ordering::Relaxed);
        if p > 0 {
            std::thread::sleep(Duration::from_millis(p));
        }
        *out = self.frame.clone();
        self.index += 1;
        Ok(CaptureEvent::Frame {
            index: self.index - 1,
            captured_at: SystemTime::now(),
        })
    }
}

fn pausing() -> (Pausing, Arc<AtomicU64>) {
    let src = Source::load(&SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 1,
        camera: Some((320, 200)),
    })
    .unwrap();
    let pause = Arc::new(AtomicU64::new(0));
    (
        Pausing {
            info: src.info(),
            frame: CaptureImages::Planes(src.frames[0].clone()),
            index: 0,
            pause_ms: pause.clone(),
        },
        pause,
    )
}

fn serve(hubs: Vec<Arc<Hub>>, cfg: ServerConfig) -> SocketAddr {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let addr = listener.local_addr().unwrap();
    let app = router(hubs, cfg);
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

/// The next `state` message (skipping anything else), up to a minute (a bound on a hang).
async fn next_state(ws: &mut Ws) -> (String, Option<String>) {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(60), ws.next())
            .await
            .expect("no state message within a minute")
            .unwrap()
            .unwrap();
        if let Message::Text(t) = m {
            if let Ok(ServerMessage::State { state, reason }) = serde_json::from_str(&t) {
                return (state, reason);
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_source_silent_for_10_s_is_stalled_never_down_and_recovers() {
    let (src, pause) = pausing();
    let cfg = StreamConfig {
        video: None,
        stall_after: Some(Duration::from_secs(1)),
        ..Default::default()
    };
    let s = Stream::start_source("cam".into(), Box::new(src), &cfg).unwrap();
    let hub = s.hub.clone();
    let addr = serve(vec![hub.clone()], ServerConfig::default());
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/cam"))
        .await
        .unwrap();
    let _init = ws.next().await.unwrap().unwrap();
    // live first
    let deadline = Instant::now() + Duration::from_secs(60);
    while hub.health.get().name() != "live" {
        assert!(Instant::now() < deadline);
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // the camera goes silent for 10 s (it says nothing: no Stalled event)
    pause.store(10_000, Ordering::Relaxed);
    let (state, reason) = next_state(&mut ws).await;
    assert_eq!(state, "stalled");
    let reason = reason.unwrap();
    assert!(reason.contains("no frame from the source"), "{reason}");
    assert!(!hub.health.get().is_down());
    // … then delivers again: live, and frames flow
    let (state, _) = next_state(&mut ws).await;
    assert_eq!(state, "live");
    let before = hub.metrics.frames_encoded.load(Ordering::Relaxed);
    let deadline = Instant::now() + Duration::from_secs(60);
    while hub.metrics.frames_encoded.load(Ordering::Relaxed) < before + 10 {
        assert!(Instant::now() < deadline, "no frames after the stall");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(hub.health.get().name(), "live");
    drop(ws);
    drop(s);
}

/// The next binary unit `(flags, index)`, up to a minute.
async fn next_unit(ws: &mut Ws) -> (u8, u64) {
    loop {
        let m = tokio::time::timeout(Duration::from_secs(60), ws.next())
            .await
            .expect("a unit within a minute")
            .unwrap()
            .unwrap();
        if let Message::Binary(b) = m {
            let (flags, index, _) = parse_au_header(&b).unwrap();
            return (flags, index);
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_encoder_that_fails_restarts_at_the_next_key_frame_and_other_streams_go_on() {
    let armed = Arc::new(AtomicBool::new(false));
    let failed_at = Arc::new(AtomicU64::new(u64::MAX));
    let hook = {
        let (armed, failed_at) = (armed.clone(), failed_at.clone());
        FaultHook(Arc::new(move |i| {
            let fire = armed.swap(false, Ordering::Relaxed);
            if fire {
                failed_at.store(i, Ordering::Relaxed);
            }
            fire
        }))
    };
    let (a_src, _) = pausing();
    // stream a also records: the recording goes on across the restart
    let rec_path = std::env::temp_dir().join(format!("faults-restart-{}.mp4", std::process::id()));
    let a = Stream::start_source(
        "a".into(),
        Box::new(a_src),
        &StreamConfig {
            encoder_fault: Some(hook),
            record: Some(rec_path.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    let (b_src, _) = pausing();
    let b = Stream::start_source("b".into(), Box::new(b_src), &StreamConfig::default()).unwrap();
    let addr = serve(vec![a.hub.clone(), b.hub.clone()], ServerConfig::default());
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/a"))
        .await
        .unwrap();
    ws.send(Message::Text(
        r#"{"type":"subscribe","channel":"lowlatency"}"#.into(),
    ))
    .await
    .unwrap();
    // a few units (GOPs of 1 s: not all key frames), then the fault
    for _ in 0..5 {
        next_unit(&mut ws).await;
    }
    let b_before = b.hub.metrics.frames_encoded.load(Ordering::Relaxed);
    armed.store(true, Ordering::Relaxed);
    // fresh parameter sets, then the next frame is a key frame
    let mut saw_config = false;
    let after = loop {
        let (flags, index) = next_unit(&mut ws).await;
        let f = failed_at.load(Ordering::Relaxed);
        if f != u64::MAX && index > f {
            break flags;
        }
        if f != u64::MAX && flags & FLAG_CONFIG != 0 && index >= f {
            saw_config = true;
        }
    };
    assert!(saw_config, "new parameter sets before the restarted video");
    assert!(
        after & FLAG_KEY != 0,
        "the first frame after the fault is a key frame"
    );
    assert_eq!(a.hub.metrics.encoder_restarts.load(Ordering::Relaxed), 1);
    // and it goes on
    let mut last = 0;
    for _ in 0..40 {
        last = next_unit(&mut ws).await.1;
    }
    assert!(last > failed_at.load(Ordering::Relaxed) + 30);
    assert!(!a.hub.health.get().is_down(), "{:?}", a.hub.health.get());
    // the other stream did not notice
    assert_eq!(b.hub.metrics.encoder_restarts.load(Ordering::Relaxed), 0);
    assert!(b.hub.metrics.frames_encoded.load(Ordering::Relaxed) > b_before);
    assert!(!b.hub.health.get().is_down());
    let body = http_get(addr, "/metrics").await;
    assert!(
        body.contains("fringecast_encoder_restarts_total{stream=\"a\"} 1"),
        "{body}"
    );
    assert!(body.contains("fringecast_encoder_restarts_total{stream=\"b\"} 0"));
    drop(ws);
    // the recording spans the restart: finished (not closed), and every frame in it decodes,
    // those of the fresh encoder included
    let rec = a.hub.metrics.recording.clone();
    let encoded = a.hub.metrics.frames_encoded.load(Ordering::Relaxed);
    drop(a);
    assert_eq!(rec.state_name(), "finished");
    assert_eq!(rec.errors.load(Ordering::Relaxed), 0);
    let f = fringecast_video::Fmp4File::open(&rec_path, &Default::default()).unwrap();
    let g = f.header().unwrap().geometry();
    let mut reader = fringecast_video::VideoReader::new(f, &g).unwrap();
    let mut img = fringecast_codec::EncodedImage::default();
    let mut decoded = 0u64;
    while reader.next_image(&mut img).unwrap().is_some() {
        decoded += 1;
    }
    let _ = std::fs::remove_file(&rec_path);
    assert_eq!(decoded, rec.frames.load(Ordering::Relaxed));
    // (every frame encoded, the 40 after the fault included, is in the recording)
    assert!(
        decoded >= encoded,
        "{decoded} frames decoded, {encoded} encoded"
    );
}

async fn http_get(addr: SocketAddr, path: &str) -> String {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes())
        .await
        .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).await.unwrap();
    out
}

fn open_fds() -> usize {
    std::fs::read_dir("/proc/self/fd").unwrap().count()
}

fn rss_bytes() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap();
    let pages: u64 = statm.split_whitespace().nth(1).unwrap().parse().unwrap();
    pages * 4096
}

/// Wait (up to a minute) until `f` holds.
async fn eventually(what: &str, f: impl Fn() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while !f() {
        assert!(Instant::now() < deadline, "{what}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn connection_storms_leave_descriptors_and_memory_where_they_were() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let (src, _) = pausing();
    let s = Stream::start_source(
        "cam".into(),
        Box::new(src),
        &StreamConfig {
            video: None,
            ..Default::default()
        },
    )
    .unwrap();
    let hub = s.hub.clone();
    let addr = serve(
        vec![hub.clone()],
        ServerConfig {
            requests_per_second: 1e6,
            burst: 1e6,
            max_ws_per_ip: 4096,
            send_timeout: Duration::from_secs(1),
            send_buffer: Some(64 << 10),
            ..Default::default()
        },
    );
    let url = format!("ws://{addr}/ws/cam");
    let clients = || hub.metrics.clients_ws.load(Ordering::Relaxed);
    // warm up (the runtime's and the allocator's first growth is not a leak)
    for _ in 0..50 {
        let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        ws.close(None).await.unwrap();
    }
    eventually("warm-up clients gone", || clients() == 0).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (fd0, rss0) = (open_fds(), rss_bytes());

    // 1000 connects and disconnects, half of them without a close handshake
    for i in 0..1000 {
        let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        if i % 2 == 0 {
            ws.close(None).await.unwrap();
        }
    }
    // half-open: TCP only, half a request line, a request that never ends its headers
    let mut half = Vec::new();
    for i in 0..60 {
        let mut t = tokio::net::TcpStream::connect(addr).await.unwrap();
        match i % 3 {
            0 => {}
            1 => t.write_all(b"GET /ws/ca").await.unwrap(),
            _ => t
                .write_all(b"GET /ws/cam HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\n")
                .await
                .unwrap(),
        }
        half.push(t);
    }
    // garbage instead of HTTP, garbage frames after the upgrade, oversized messages
    for _ in 0..50 {
        let mut t = tokio::net::TcpStream::connect(addr).await.unwrap();
        t.write_all(&[0xffu8; 3000]).await.unwrap();
        let mut buf = Vec::new();
        let _ = tokio::time::timeout(Duration::from_secs(10), t.read_to_end(&mut buf)).await;
    }
    for _ in 0..50 {
        // a hand-made upgrade, then an unmasked frame with a reserved opcode
        let mut tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
        tcp.write_all(
            b"GET /ws/cam HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
              Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
        )
        .await
        .unwrap();
        let mut head = Vec::new();
        let mut byte = [0u8; 1];
        while !head.ends_with(b"\r\n\r\n") {
            tcp.read_exact(&mut byte).await.unwrap();
            head.push(byte[0]);
        }
        assert!(
            head.starts_with(b"HTTP/1.1 101"),
            "{}",
            String::from_utf8_lossy(&head)
        );
        tcp.write_all(&[0x83, 0x05, 1, 2, 3, 4, 5]).await.unwrap();
        let mut buf = vec![0; 1 << 16];
        let _ = tokio::time::timeout(Duration::from_secs(10), tcp.read(&mut buf)).await;
    }
    for _ in 0..20 {
        let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        let big = "x".repeat(fringecast_stream::protocol::MAX_CLIENT_MESSAGE * 16);
        let _ = ws.send(Message::Text(big.into())).await;
        // the server ends the session
        let closed = tokio::time::timeout(Duration::from_secs(30), async {
            while let Some(Ok(_)) = ws.next().await {}
        })
        .await;
        assert!(closed.is_ok(), "an oversized message ends the session");
    }
    // readers that subscribe and never read: the server drops them (send timeout), even
    // though their sockets stay open
    let mut slow = Vec::new();
    for _ in 0..20 {
        let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
        ws.send(Message::Text(
            r#"{"type":"subscribe","channel":"lowlatency"}"#.into(),
        ))
        .await
        .unwrap();
        slow.push(ws);
    }
    eventually("the server drops readers that never read", || {
        clients() == 0
    })
    .await;
    assert!(!hub.health.get().is_down());
    drop(slow);
    drop(half);
    eventually("every session gone", || clients() == 0).await;
    // the descriptors come back (the server closes its ends once the peers are gone)
    let deadline = Instant::now() + Duration::from_secs(60);
    while open_fds() > fd0 + 4 {
        assert!(
            Instant::now() < deadline,
            "{} descriptors open, {fd0} at the start",
            open_fds()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let (fd1, rss1) = (open_fds(), rss_bytes());
    eprintln!(
        "storm: fds {fd0} → {fd1}, RSS {:.1} → {:.1} MiB",
        rss0 as f64 / 1048576.0,
        rss1 as f64 / 1048576.0
    );
    assert!(
        rss1 < rss0 + (64 << 20),
        "RSS grew from {rss0} to {rss1} bytes"
    );
    // the stream served on throughout
    let (mut ws, _) = tokio_tungstenite::connect_async(&url).await.unwrap();
    ws.send(Message::Text(
        r#"{"type":"subscribe","channel":"lowlatency"}"#.into(),
    ))
    .await
    .unwrap();
    loop {
        if let Message::Binary(_) = ws.next().await.unwrap().unwrap() {
            break;
        }
    }
    drop(ws);
    drop(s);
}
