//! The server answers on a free loopback port with live data.

use std::sync::Arc;

use fringecast_sim::SceneKind;
use fringecast_stream::{router, LiveConfig, LivePipeline};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

async fn get(addr: std::net::SocketAddr, path: &str) -> (String, Vec<u8>) {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n").as_bytes())
        .await
        .unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let split = buf.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    (
        String::from_utf8_lossy(&buf[..split]).into_owned(),
        buf[split + 4..].to_vec(),
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serves_health_stats_and_live_images() {
    let live = Arc::new(
        LivePipeline::start(LiveConfig {
            scene: SceneKind::Sphere,
            loop_frames: 2,
            fps: 30.0,
        })
        .unwrap(),
    );
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move { axum::serve(listener, router(live)).await.unwrap() });
    let (h, body) = get(addr, "/healthz").await;
    assert!(h.starts_with("HTTP/1.1 200"), "{h}");
    assert_eq!(body, b"ok\n");
    // wait for the pipeline to publish
    let mut frames = 0;
    for _ in 0..100 {
        let (_, body) = get(addr, "/stats").await;
        let v: serde_json::Value = serde_json::from_slice(&body).unwrap();
        frames = v["frames"].as_u64().unwrap();
        if frames > 3 && v["valid"].as_u64().unwrap() > 200_000 {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    assert!(frames > 3, "pipeline did not run");
    let (h, body) = get(addr, "/frame/texture.png").await;
    assert!(h.contains("image/png"), "{h}");
    assert_eq!(&body[1..4], b"PNG");
    let (h, _) = get(addr, "/nope").await;
    assert!(h.starts_with("HTTP/1.1 404"), "{h}");
}
