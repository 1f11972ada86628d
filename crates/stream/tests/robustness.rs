//! The issue's robustness list, one test each, on a free loopback port: several streams in one
//! server, paths that try to escape, the per-address request-rate limit, client message sizes
//! and kinds, and disconnects at every point of a connection (raw TCP, half a request, half a
//! WebSocket handshake, before the init message, right after subscribing, mid-stream, in the
//! middle of a segment download) — after which the server still serves, every per-address slot
//! and client gauge is back to zero, and the pipeline kept running.

use std::net::SocketAddr;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

use fringecast_sim::SceneKind;
use fringecast_stream::protocol::{InitMessage, MAX_CLIENT_MESSAGE};
use fringecast_stream::{serve_on, Hub, ServerConfig, SourceSpec, Stream, StreamConfig};
use fringecast_testkit::http::get;

const SUBSCRIBE: &str = r#"{"type":"subscribe","channel":"lowlatency"}"#;

fn sim(scene: SceneKind) -> SourceSpec {
    SourceSpec::Sim {
        scene,
        loop_frames: 2,
        camera: None,
    }
}

fn png() -> StreamConfig {
    StreamConfig {
        video: None,
        ..Default::default()
    }
}

async fn serve(streams: &[&Stream], cfg: ServerConfig) -> SocketAddr {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let hubs = streams.iter().map(|s| s.hub.clone()).collect();
    tokio::spawn(serve_on(listener, hubs, cfg, std::future::pending()));
    addr
}

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn connect(addr: SocketAddr, id: &str) -> (Ws, InitMessage) {
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/{id}"))
        .await
        .unwrap();
    let first = ws.next().await.unwrap().unwrap();
    (ws, serde_json::from_str(first.to_text().unwrap()).unwrap())
}

/// The next message that is not a ping or pong, within 20 s.
async fn next_message(ws: &mut Ws) -> Option<Message> {
    loop {
        match tokio::time::timeout(Duration::from_secs(20), ws.next())
            .await
            .expect("a message within 20 s")
        {
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => continue,
            Some(Ok(m)) => return Some(m),
            _ => return None,
        }
    }
}

async fn next_binary(ws: &mut Ws) -> Vec<u8> {
    loop {
        match next_message(ws).await.expect("the connection stays open") {
            Message::Binary(b) => return b.to_vec(),
            _ => continue,
        }
    }
}

/// Wait (up to 20 s) until the hub's client gauges are back to zero.
async fn gauges_back_to_zero(hub: &Hub) {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let ws = hub.metrics.clients_ws.load(Ordering::Relaxed);
        let ll = hub.metrics.clients_lowlatency.load(Ordering::Relaxed);
        if ws == 0 && ll == 0 {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "{ws} WebSocket / {ll} low-latency clients still counted"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn several_streams_in_one_server() {
    let a = Stream::start(&sim(SceneKind::Sphere), &png()).unwrap();
    let b = Stream::start(&sim(SceneKind::Steps), &png()).unwrap();
    let addr = serve(&[&a, &b], ServerConfig::default()).await;
    let (h, body) = get(addr, "/streams").await;
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
    assert!(h.contains("application/json"), "{h}");
    let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
    let ids: Vec<_> = v["streams"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(ids, ["sphere", "steps"]);
    for id in ["sphere", "steps"] {
        let (mut ws, init) = connect(addr, id).await;
        assert_eq!(init.stream, id);
        ws.send(Message::Text(SUBSCRIBE.into())).await.unwrap();
        let unit = next_binary(&mut ws).await;
        assert!(unit.len() > 24, "{id}: a unit with a payload");
    }
    let (_, body) = get(addr, "/metrics").await;
    let text = String::from_utf8(body).unwrap();
    for id in ["sphere", "steps"] {
        assert!(
            text.contains(&format!(
                "fringecast_frames_encoded_total{{stream=\"{id}\"}}"
            )),
            "{text}"
        );
    }
    // the two pipelines run independently
    for s in [&a, &b] {
        assert!(s.hub.metrics.frames_encoded.load(Ordering::Relaxed) > 0);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn paths_cannot_escape() {
    let s = Stream::start(&sim(SceneKind::Sphere), &png()).unwrap();
    let addr = serve(&[&s], ServerConfig::default()).await;
    for bad in [
        "/../Cargo.toml",
        "/app/../Cargo.toml",
        "/app/../../../../../etc/passwd",
        "/app/..%2F..%2F..%2Fetc%2Fpasswd",
        "/app/%2e%2e/%2e%2e/Cargo.toml",
        "/app/%2e%2e%2fCargo.toml",
        "/app//etc/passwd",
        "/app/..\\..\\Cargo.toml",
        "/app/%5c..%5cCargo.toml",
        "/app/index.html%00.js",
        "/hls/sphere/../../etc/passwd",
        "/hls/sphere/..%2F..%2Fetc%2Fpasswd",
        "/hls/..%2f..%2fetc/passwd",
        "/hls/sphere/seg_..%2F1.ts",
        "/hls/sphere/seg_-1.ts",
        "/hls/sphere/seg_99999999999999999999999.ts",
        "/ws/..%2Fstreams",
        "//etc/passwd",
        "/%2e%2e/%2e%2e/etc/passwd",
    ] {
        let (h, body) = get(addr, bad).await;
        let status: u16 = h.split_whitespace().nth(1).unwrap().parse().unwrap();
        assert!(
            (400..500).contains(&status),
            "{bad}: expected a 4xx, got {h}"
        );
        let text = String::from_utf8_lossy(&body);
        assert!(
            !text.contains("root:") && !text.contains("[package]") && !text.contains("[workspace]"),
            "{bad}: {text}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_rate_is_limited_per_address() {
    let s = Stream::start(&sim(SceneKind::Sphere), &png()).unwrap();
    // a burst of 3, refilled at one request per 100 s: the 4th request is over the limit
    // however slowly this machine runs
    let cfg = ServerConfig {
        requests_per_second: 0.01,
        burst: 3.0,
        ..Default::default()
    };
    let addr = serve(&[&s], cfg).await;
    for _ in 0..3 {
        let (h, _) = get(addr, "/healthz").await;
        assert!(h.starts_with("HTTP/1.1 200"), "{h}");
    }
    for path in [
        "/healthz",
        "/streams",
        "/ws/sphere",
        "/hls/sphere/index.m3u8",
    ] {
        let (h, _) = get(addr, path).await;
        assert!(h.starts_with("HTTP/1.1 429"), "{path}: {h}");
        assert!(h.to_ascii_lowercase().contains("retry-after: 1"), "{h}");
    }
    // WebSocket upgrades count as requests too
    assert!(
        tokio_tungstenite::connect_async(format!("ws://{addr}/ws/sphere"))
            .await
            .is_err()
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn client_messages_are_bounded_and_checked() {
    let s = Stream::start(&sim(SceneKind::Sphere), &png()).unwrap();
    let addr = serve(&[&s], ServerConfig::default()).await;

    // a well-formed but unknown message: an error saying what was expected, and the
    // connection stays usable
    let (mut ws, _) = connect(addr, "sphere").await;
    ws.send(Message::Text(
        r#"{"type":"subscribe","channel":"nope"}"#.into(),
    ))
    .await
    .unwrap();
    match next_message(&mut ws).await {
        Some(Message::Text(t)) => {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            assert_eq!(v["type"], "error");
            assert!(v["message"].as_str().unwrap().contains("expected"), "{t}");
        }
        other => panic!("expected an error message, got {other:?}"),
    }
    // a message at the size limit is still read (and answered with an error) …
    let at_limit = "x".repeat(MAX_CLIENT_MESSAGE);
    ws.send(Message::Text(at_limit.into())).await.unwrap();
    assert!(matches!(
        next_message(&mut ws).await,
        Some(Message::Text(_))
    ));
    ws.send(Message::Text(SUBSCRIBE.into())).await.unwrap();
    next_binary(&mut ws).await;
    drop(ws);

    // … one byte over it ends the connection
    let (mut ws, _) = connect(addr, "sphere").await;
    let _ = ws
        .send(Message::Text("x".repeat(MAX_CLIENT_MESSAGE + 1).into()))
        .await;
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        match tokio::time::timeout(Duration::from_secs(20), ws.next()).await {
            Ok(Some(Ok(Message::Close(_)))) | Ok(None) | Ok(Some(Err(_))) => break,
            Ok(Some(Ok(_))) => assert!(Instant::now() < deadline, "still open"),
            Err(_) => panic!("an oversized message did not end the connection"),
        }
    }

    // binary messages from a client: an error, then the server closes
    let (mut ws, _) = connect(addr, "sphere").await;
    ws.send(Message::Binary(vec![0u8; 16].into()))
        .await
        .unwrap();
    match next_message(&mut ws).await {
        Some(Message::Text(t)) => assert!(t.contains("text messages only"), "{t}"),
        other => panic!("expected an error message, got {other:?}"),
    }
    loop {
        match tokio::time::timeout(Duration::from_secs(20), ws.next()).await {
            Ok(Some(Ok(Message::Close(_)))) | Ok(None) | Ok(Some(Err(_))) => break,
            Ok(Some(Ok(_))) => {}
            Err(_) => panic!("the server kept a binary-sending client"),
        }
    }

    // an oversized HTTP request head is refused, not buffered
    let mut tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let huge = format!(
        "GET /streams HTTP/1.1\r\nHost: x\r\nX-Big: {}\r\n\r\n",
        "y".repeat(1 << 20)
    );
    let _ = tcp.write_all(huge.as_bytes()).await;
    let mut buf = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(20), tcp.read_to_end(&mut buf)).await;
    let head = String::from_utf8_lossy(&buf);
    assert!(
        buf.is_empty() || head.starts_with("HTTP/1.1 431") || head.starts_with("HTTP/1.1 400"),
        "{head}"
    );

    gauges_back_to_zero(&s.hub).await;
    // and the server still serves
    let (h, _) = get(addr, "/healthz").await;
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn disconnects_at_any_point_are_harmless() {
    let s = Stream::start(
        &sim(SceneKind::Sphere),
        &StreamConfig {
            video: Some(fringecast_stream::pipeline::DEFAULT_VIDEO.into()),
            ..Default::default()
        },
    )
    .unwrap();
    let hub = s.hub.clone();
    // three WebSocket slots per address: every disconnect below must give its slot back, or
    // the later connections are refused
    let addr = serve(
        &[&s],
        ServerConfig {
            max_ws_per_ip: 3,
            ..Default::default()
        },
    )
    .await;
    let upgrade = "GET /ws/sphere HTTP/1.1\r\nHost: x\r\nConnection: Upgrade\r\n\
                   Upgrade: websocket\r\nSec-WebSocket-Version: 13\r\n\
                   Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\r\n";
    for round in 0..3 {
        // TCP connect and close without a byte
        drop(tokio::net::TcpStream::connect(addr).await.unwrap());
        // half a request line, then close
        let mut t = tokio::net::TcpStream::connect(addr).await.unwrap();
        t.write_all(b"GET /stre").await.unwrap();
        drop(t);
        // half a WebSocket handshake
        let mut t = tokio::net::TcpStream::connect(addr).await.unwrap();
        t.write_all(&upgrade.as_bytes()[..upgrade.len() / 2])
            .await
            .unwrap();
        drop(t);
        // a whole handshake, closed before reading the 101 answer
        let mut t = tokio::net::TcpStream::connect(addr).await.unwrap();
        t.write_all(upgrade.as_bytes()).await.unwrap();
        drop(t);
        // upgraded, closed before the init message is read
        let (ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws/sphere"))
            .await
            .unwrap();
        drop(ws);
        // subscribed, closed at once (the TCP connection just goes)
        let (mut ws, _) = connect(addr, "sphere").await;
        ws.send(Message::Text(SUBSCRIBE.into())).await.unwrap();
        drop(ws);
        // mid-stream, with a proper close handshake
        let (mut ws, _) = connect(addr, "sphere").await;
        ws.send(Message::Text(SUBSCRIBE.into())).await.unwrap();
        next_binary(&mut ws).await;
        next_binary(&mut ws).await;
        ws.close(None).await.unwrap();
        // unsubscribed, then closed
        let (mut ws, _) = connect(addr, "sphere").await;
        ws.send(Message::Text(SUBSCRIBE.into())).await.unwrap();
        next_binary(&mut ws).await;
        ws.send(Message::Text(r#"{"type":"unsubscribe"}"#.into()))
            .await
            .unwrap();
        drop(ws);
        // a segment download cut off after its first bytes
        if let Some(seq) = wait_for_segment(&hub).await {
            let mut t = tokio::net::TcpStream::connect(addr).await.unwrap();
            t.write_all(
                format!("GET /hls/sphere/seg_{seq}.ts HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes(),
            )
            .await
            .unwrap();
            let mut few = [0u8; 64];
            let _ = t.read(&mut few).await.unwrap();
            drop(t);
        }
        gauges_back_to_zero(&hub).await;
        eprintln!("round {round}: every disconnect was harmless");
    }
    // all three slots are free again and the pipeline is still running
    let before = hub.metrics.frames_encoded.load(Ordering::Relaxed);
    let mut clients = Vec::new();
    for _ in 0..3 {
        let (mut ws, init) = connect(addr, "sphere").await;
        assert_eq!(init.kind, "init");
        ws.send(Message::Text(SUBSCRIBE.into())).await.unwrap();
        next_binary(&mut ws).await;
        clients.push(ws);
    }
    for ws in &mut clients {
        next_binary(ws).await;
    }
    assert!(hub.metrics.frames_encoded.load(Ordering::Relaxed) > before);
    let (h, _) = get(addr, "/healthz").await;
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
}

/// The newest segment's sequence number, once there is one (up to 60 s).
async fn wait_for_segment(hub: &Hub) -> Option<u64> {
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline {
        if let Some(p) = hub.playlist() {
            let entries = fringecast_video::hls::parse_playlist(&p, 100).ok()?;
            return entries.last().map(|e| e.sequence);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    None
}
