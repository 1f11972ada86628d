//! Who gets in: the token compare (exact; never in the logs or in HLS URLs), the WebSocket
//! `Origin` allow-list, and path parameters (bounded, no traversal).

use std::net::SocketAddr;

use axum::body::Body;
use axum::http::{header, Request, StatusCode};
use axum::Router;
use tower::ServiceExt;

use fringecast_sim::SceneKind;
use fringecast_stream::{router, ServerConfig, SourceSpec, Stream, StreamConfig};

fn sphere(video: Option<String>) -> Stream {
    let spec = SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 1,
        camera: Some((320, 200)),
    };
    Stream::start(
        &spec,
        &StreamConfig {
            video,
            ..Default::default()
        },
    )
    .unwrap()
}

async fn get(app: &Router, path: &str) -> (StatusCode, String) {
    let res = app
        .clone()
        .oneshot(Request::get(path).body(Body::empty()).unwrap())
        .await
        .unwrap();
    let status = res.status();
    let body = axum::body::to_bytes(res.into_body(), 1 << 24)
        .await
        .unwrap();
    (status, String::from_utf8_lossy(&body).into_owned())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn path_parameters_are_bounded_and_traversal_is_refused() {
    let s = sphere(None);
    let app = router(vec![s.hub.clone()], ServerConfig::default());
    let long = "a".repeat(fringecast_stream::server::MAX_PARAM + 1);
    let longest = "a".repeat(fringecast_stream::server::MAX_PATH + 1);
    for path in [
        "/hls/../streams".to_string(),
        "/hls/sphere/..%2F..%2Fetc%2Fpasswd".to_string(),
        "/hls/%2e%2e/index.m3u8".to_string(),
        "/app/..%5c..%5cetc".to_string(),
        "/ws/sphere%00".to_string(),
        format!("/hls/{long}/index.m3u8"),
        format!("/hls/sphere/{long}"),
        format!("/ws/{long}"),
        format!("/hls/sphere/{longest}"),
        "/hls/sph%20ere/index.m3u8".to_string(),
    ] {
        let (status, body) = get(&app, &path).await;
        assert_eq!(status, StatusCode::BAD_REQUEST, "{path}: {body}");
    }
    // valid names still route (a PNG stream has no HLS: 404 with its reason)
    let (status, body) = get(&app, "/hls/sphere/index.m3u8").await;
    assert_eq!(status, StatusCode::NOT_FOUND, "{body}");
    assert!(body.contains("HLS"), "{body}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_query_string_token_is_not_echoed_into_hls_urls() {
    let s = sphere(Some(fringecast_stream::pipeline::DEFAULT_VIDEO.into()));
    let app = router(
        vec![s.hub.clone()],
        ServerConfig {
            token: Some("s3cret-T0KEN".into()),
            ..Default::default()
        },
    );
    // wait for the first segment (1 s GOPs)
    let mut playlist = String::new();
    for _ in 0..600 {
        let (status, body) = get(&app, "/hls/sphere/index.m3u8?token=s3cret-T0KEN").await;
        if status == StatusCode::OK {
            playlist = body;
            break;
        }
        assert_eq!(status, StatusCode::SERVICE_UNAVAILABLE, "{body}");
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    assert!(playlist.contains("seg_"), "{playlist}");
    assert!(
        !playlist.contains("s3cret"),
        "the token leaks into {playlist}"
    );
    assert!(!playlist.contains("token"), "{playlist}");
    // the stream list names its URLs without the token either
    let (status, body) = get(&app, "/streams?token=s3cret-T0KEN").await;
    assert_eq!(status, StatusCode::OK);
    assert!(!body.contains("s3cret"), "{body}");
    // and a wrong token of the same length is refused
    let (status, _) = get(&app, "/streams?token=s3cret-T0KEn").await;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
}

fn serve(app: Router) -> SocketAddr {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    listener.set_nonblocking(true).unwrap();
    let addr = listener.local_addr().unwrap();
    tokio::spawn(async move {
        let l = tokio::net::TcpListener::from_std(listener).unwrap();
        axum::serve(l, app.into_make_service_with_connect_info::<SocketAddr>())
            .await
            .unwrap()
    });
    addr
}

async fn upgrade(addr: SocketAddr, origin: Option<&str>) -> Result<(), u16> {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let mut req = format!("ws://{addr}/ws/sphere")
        .into_client_request()
        .unwrap();
    if let Some(o) = origin {
        req.headers_mut().insert(header::ORIGIN, o.parse().unwrap());
    }
    match tokio_tungstenite::connect_async(req).await {
        Ok(_) => Ok(()),
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => Err(r.status().as_u16()),
        Err(e) => panic!("{e}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_upgrades_check_origin_against_the_allow_list() {
    let s = sphere(None);
    // no list: any origin (or none)
    let open = serve(router(vec![s.hub.clone()], ServerConfig::default()));
    assert_eq!(upgrade(open, Some("https://evil.example")).await, Ok(()));
    assert_eq!(upgrade(open, None).await, Ok(()));
    // a list: only those
    let app = router(
        vec![s.hub.clone()],
        ServerConfig {
            allowed_origins: vec![
                "https://viewer.example".into(),
                "http://127.0.0.1:8080".into(),
            ],
            ..Default::default()
        },
    );
    let addr = serve(app);
    assert_eq!(upgrade(addr, Some("https://viewer.example")).await, Ok(()));
    assert_eq!(upgrade(addr, Some("HTTPS://Viewer.Example/")).await, Ok(()));
    assert_eq!(upgrade(addr, Some("http://127.0.0.1:8080")).await, Ok(()));
    assert_eq!(upgrade(addr, Some("https://evil.example")).await, Err(403));
    assert_eq!(
        upgrade(addr, Some("https://viewer.example.evil.example")).await,
        Err(403)
    );
    assert_eq!(upgrade(addr, Some("null")).await, Err(403));
    assert_eq!(upgrade(addr, None).await, Err(403), "no Origin at all");
}

/// Every log line of this test binary, at every level.
fn captured_log() -> &'static std::sync::Mutex<Vec<u8>> {
    static LOG: std::sync::OnceLock<&'static std::sync::Mutex<Vec<u8>>> =
        std::sync::OnceLock::new();
    LOG.get_or_init(|| {
        let log: &'static std::sync::Mutex<Vec<u8>> =
            Box::leak(Box::new(std::sync::Mutex::new(Vec::new())));
        let _ = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::new("trace"))
            .with_ansi(false)
            .with_writer(move || Capture(log))
            .try_init();
        log
    })
}

struct Capture(&'static std::sync::Mutex<Vec<u8>>);

impl std::io::Write for Capture {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_token_is_never_logged() {
    let log = captured_log();
    let secret = "n0t-in-the-L0G";
    let s = sphere(None);
    let addr = serve(router(
        vec![s.hub.clone()],
        ServerConfig {
            token: Some(secret.into()),
            ..Default::default()
        },
    ));
    let http = |req: String| async move {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let mut c = tokio::net::TcpStream::connect(addr).await.unwrap();
        c.write_all(req.as_bytes()).await.unwrap();
        let mut out = String::new();
        c.read_to_string(&mut out).await.unwrap();
        out
    };
    let head = |path: &str, extra: &str| {
        format!("GET {path} HTTP/1.1\r\nHost: x\r\n{extra}Connection: close\r\n\r\n")
    };
    // right and wrong tokens, in the query and in the header, on every kind of route
    let ok = http(head(&format!("/streams?token={secret}"), "")).await;
    assert!(ok.starts_with("HTTP/1.1 200"), "{ok}");
    let ok = http(head(
        "/metrics",
        &format!("Authorization: Bearer {secret}\r\n"),
    ))
    .await;
    assert!(ok.starts_with("HTTP/1.1 200"), "{ok}");
    let wrong = format!("{secret}x");
    for path in [
        format!("/streams?token={wrong}"),
        format!("/hls/sphere/index.m3u8?token={wrong}"),
        format!("/ws/sphere?token={wrong}"),
        format!("/hls/../x?token={secret}"),
        format!("/ws/{}?token={secret}", "a".repeat(100)),
    ] {
        let r = http(head(&path, "")).await;
        assert!(r.starts_with("HTTP/1.1 4"), "{path}: {r}");
        assert!(
            !r.contains(secret),
            "the reply to {path} echoes the token: {r}"
        );
    }
    let r = http(head(
        "/streams",
        &format!("Authorization: Bearer {wrong}\r\n"),
    ))
    .await;
    assert!(r.starts_with("HTTP/1.1 401"), "{r}");
    // a viewer that connects with the token and gets its init message
    let (mut ws, _) =
        tokio_tungstenite::connect_async(format!("ws://{addr}/ws/sphere?token={secret}"))
            .await
            .unwrap();
    use futures_util::StreamExt;
    let first = ws.next().await.unwrap().unwrap();
    assert!(first.is_text(), "{first:?}");
    drop(ws);
    drop(s);
    let text = String::from_utf8_lossy(&log.lock().unwrap()).into_owned();
    assert!(
        text.contains("stream sphere started"),
        "the log was not captured: {text}"
    );
    assert!(!text.contains(secret), "the token is in the log:\n{text}");
}
