//! The embedded browser viewer: `GET /` serves the bundle's page (or the placeholder when the
//! Rust build ran without `web/dist`), `GET /app/…` its files with their content types and
//! without a token, unknown files are 404.

use std::net::SocketAddr;

use fringecast_sim::SceneKind;
use fringecast_stream::{router, web, ServerConfig, SourceSpec, Stream, StreamConfig};

async fn start(cfg: ServerConfig) -> (SocketAddr, Stream) {
    let spec = SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 1,
        camera: None,
    };
    let stream = Stream::start(&spec, &StreamConfig::default()).unwrap();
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

/// A GET with the response head lowercased (header names and values compared as such).
async fn get(addr: SocketAddr, path: &str) -> (String, Vec<u8>) {
    let (head, body) = fringecast_testkit::http::get(addr, path).await;
    (head.to_ascii_lowercase(), body)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn viewer_page_and_assets() {
    let (addr, _stream) = start(ServerConfig::default()).await;
    let (h, body) = get(addr, "/").await;
    assert!(h.starts_with("http/1.1 200"), "{h}");
    assert!(h.contains("content-type: text/html; charset=utf-8"), "{h}");
    let page = String::from_utf8(body).unwrap();
    match web::index() {
        Some(bundled) => {
            assert_eq!(page.as_bytes(), bundled);
            let files: Vec<_> = web::paths().filter(|p| p.starts_with("app/")).collect();
            assert!(files.iter().any(|p| p.ends_with(".js")), "{files:?}");
            for p in files {
                let (h, body) = get(addr, &format!("/{p}")).await;
                assert!(h.starts_with("http/1.1 200"), "{p}: {h}");
                assert!(
                    h.contains(&format!("content-type: {}", web::content_type(p))),
                    "{p}: {h}"
                );
                assert!(h.contains("immutable"), "{p}: {h}");
                assert_eq!(body, web::file(p).unwrap(), "{p}");
            }
        }
        None => assert!(page.contains("npm run build"), "placeholder page: {page}"),
    }
    for bad in ["/app/nope.js", "/app/"] {
        let (h, _) = get(addr, bad).await;
        assert!(h.starts_with("http/1.1 404"), "{bad}: {h}");
    }
    // traversal is refused by the guard before any route (tests/security.rs)
    let (h, _) = get(addr, "/app/../Cargo.toml").await;
    assert!(h.starts_with("http/1.1 400"), "/app/../Cargo.toml: {h}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn viewer_files_need_no_token_but_the_page_and_api_do() {
    let cfg = ServerConfig {
        token: Some("s3cret".into()),
        ..Default::default()
    };
    let (addr, _stream) = start(cfg).await;
    let (h, _) = get(addr, "/").await;
    assert!(h.starts_with("http/1.1 401"), "{h}");
    let (h, _) = get(addr, "/?token=s3cret").await;
    assert!(h.starts_with("http/1.1 200"), "{h}");
    let (h, _) = get(addr, "/streams").await;
    assert!(h.starts_with("http/1.1 401"), "{h}");
    if let Some(p) = web::paths().find(|p| p.starts_with("app/")) {
        let (h, _) = get(addr, &format!("/{p}")).await;
        assert!(h.starts_with("http/1.1 200"), "{p}: {h}");
    }
    let (h, _) = get(addr, "/app/nope.js").await;
    assert!(h.starts_with("http/1.1 404"), "{h}");
}
