//! Routing on the `Router` itself, without a socket: the stream list, health, metrics, HLS
//! refusals, unknown paths and the token guard. Sockets and WebSocket sessions:
//! `tests/server.rs`, `tests/robustness.rs`, `tests/health.rs`.

use axum::body::Body;
use axum::http::{header, Request, StatusCode};
use axum::Router;
use tower::ServiceExt;

use fringecast_sim::SceneKind;
use fringecast_stream::{router, ServerConfig, SourceSpec, Stream, StreamConfig};

fn sphere() -> Stream {
    let spec = SourceSpec::Sim {
        scene: SceneKind::Sphere,
        loop_frames: 1,
        camera: Some((320, 200)),
    };
    let cfg = StreamConfig {
        video: None,
        ..Default::default()
    };
    Stream::start(&spec, &cfg).unwrap()
}

async fn call(app: &Router, req: Request<Body>) -> (StatusCode, String, String) {
    let res = app.clone().oneshot(req).await.unwrap();
    let status = res.status();
    let ctype = res
        .headers()
        .get(header::CONTENT_TYPE)
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    let body = axum::body::to_bytes(res.into_body(), 1 << 24)
        .await
        .unwrap();
    (status, ctype, String::from_utf8_lossy(&body).into_owned())
}

async fn get(app: &Router, path: &str) -> (StatusCode, String, String) {
    call(app, Request::get(path).body(Body::empty()).unwrap()).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn streams_health_metrics_and_unknown_paths() {
    let s = sphere();
    let app = router(vec![s.hub.clone()], ServerConfig::default());
    let (status, ctype, body) = get(&app, "/streams").await;
    assert_eq!(status, StatusCode::OK);
    assert!(ctype.starts_with("application/json"), "{ctype}");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    let st = &v["streams"][0];
    assert_eq!(st["id"], "sphere");
    assert_eq!(
        (st["width"].as_u64(), st["height"].as_u64()),
        (Some(320), Some(200))
    );
    assert_eq!(st["websocket"], "/ws/sphere");
    assert_eq!(
        st["hls"],
        serde_json::Value::Null,
        "a PNG stream has no HLS"
    );
    assert!(
        ["starting", "live"].contains(&st["state"].as_str().unwrap()),
        "{st}"
    );

    let (status, _, body) = get(&app, "/healthz").await;
    assert_eq!((status, body.as_str()), (StatusCode::OK, "ok\n"));

    let (status, ctype, body) = get(&app, "/metrics").await;
    assert_eq!(status, StatusCode::OK);
    assert!(ctype.starts_with("text/plain"), "{ctype}");
    for name in [
        "fringecast_frames_captured_total{stream=\"sphere\"}",
        "fringecast_stage_latency_microseconds{stream=\"sphere\",stage=\"sensing\"}",
        "# TYPE fringecast_stream_state gauge",
    ] {
        assert!(body.contains(name), "{name} missing: {body}");
    }
    // exactly one state is 1
    let ones = body
        .lines()
        .filter(|l| l.starts_with("fringecast_stream_state{") && l.ends_with(" 1"))
        .count();
    assert_eq!(ones, 1, "{body}");

    // HLS of a PNG stream, unknown streams and paths, path tricks
    let (status, _, body) = get(&app, "/hls/sphere/index.m3u8").await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    assert!(body.contains("HLS"), "{body}");
    let (status, _, _) = get(&app, "/hls/nope/index.m3u8").await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    let (status, _, _) = get(&app, "/nope").await;
    assert_eq!(status, StatusCode::NOT_FOUND);
    // traversal is refused by the guard before any route (tests/security.rs)
    let (status, _, _) = get(&app, "/hls/sphere/../../etc/passwd").await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    let (status, _, _) = get(&app, "/app/../../etc/passwd").await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    // `/` is the viewer or the placeholder naming the stream
    let (status, ctype, body) = get(&app, "/").await;
    assert_eq!(status, StatusCode::OK);
    assert!(ctype.starts_with("text/html"), "{ctype}");
    if fringecast_stream::web::index().is_none() {
        assert!(body.contains("sphere"), "{body}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_token_guards_every_route_but_the_viewer_assets() {
    let s = sphere();
    let cfg = ServerConfig {
        token: Some("s3cret".into()),
        ..Default::default()
    };
    let app = router(vec![s.hub.clone()], cfg);
    for path in [
        "/streams",
        "/healthz",
        "/metrics",
        "/",
        "/hls/sphere/index.m3u8",
    ] {
        let (status, _, body) = get(&app, path).await;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{path}");
        assert!(body.contains("Bearer"), "{body}");
    }
    let with = |auth: &str| {
        Request::get("/streams")
            .header(header::AUTHORIZATION, auth)
            .body(Body::empty())
            .unwrap()
    };
    assert_eq!(
        call(&app, with("Bearer wrong")).await.0,
        StatusCode::UNAUTHORIZED
    );
    assert_eq!(call(&app, with("s3cret")).await.0, StatusCode::UNAUTHORIZED);
    assert_eq!(call(&app, with("Bearer s3cret")).await.0, StatusCode::OK);
    assert_eq!(get(&app, "/streams?token=s3cret").await.0, StatusCode::OK);
    assert_eq!(
        get(&app, "/streams?a=1&token=s3cret").await.0,
        StatusCode::OK
    );
    assert_eq!(
        get(&app, "/streams?token=s3cre").await.0,
        StatusCode::UNAUTHORIZED
    );
    // viewer assets are public (a missing one is a 404, not a 401)
    assert_eq!(get(&app, "/app/nope.js").await.0, StatusCode::NOT_FOUND);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_over_the_rate_are_refused_with_retry_after() {
    let s = sphere();
    let cfg = ServerConfig {
        requests_per_second: 0.01,
        burst: 2.0,
        ..Default::default()
    };
    let app = router(vec![s.hub.clone()], cfg);
    for _ in 0..2 {
        assert_eq!(get(&app, "/healthz").await.0, StatusCode::OK);
    }
    let res = app
        .clone()
        .oneshot(Request::get("/streams").body(Body::empty()).unwrap())
        .await
        .unwrap();
    assert_eq!(res.status(), StatusCode::TOO_MANY_REQUESTS);
    assert_eq!(res.headers()[header::RETRY_AFTER], "1");
}
