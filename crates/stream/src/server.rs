//! HTTP endpoints over a [`LivePipeline`].

use std::sync::atomic::Ordering;
use std::sync::Arc;

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};

use crate::live::LivePipeline;
use crate::StreamError;

const PAGE: &str = r#"<!doctype html>
<html><head><meta charset="utf-8"><title>fringecast</title>
<style>body{font:14px system-ui;background:#111;color:#ddd;margin:2em}img{width:480px;margin-right:1em}</style>
</head><body>
<h1>fringecast — live virtual rig</h1>
<p id="stats">…</p>
<img id="tex" alt="texture"><img id="dep" alt="depth">
<script>
async function tick(){
  try{
    const s = await (await fetch('/stats')).json();
    document.getElementById('stats').textContent =
      `frame ${s.frames} · ${s.valid} valid points · z ${s.z_min.toFixed(1)}–${s.z_max.toFixed(1)} mm · sensing ${s.process_ms.toFixed(1)} ms/frame`;
    const t = Date.now();
    document.getElementById('tex').src = '/frame/texture.png?' + t;
    document.getElementById('dep').src = '/frame/depth.png?' + t;
  }catch(e){ document.getElementById('stats').textContent = 'server gone: ' + e; }
}
setInterval(tick, 500); tick();
</script></body></html>"#;

/// The routes: `/`, `/healthz`, `/stats`, `/frame/texture.png`, `/frame/depth.png`.
pub fn router(live: Arc<LivePipeline>) -> Router {
    Router::new()
        .route("/", get(|| async { Html(PAGE) }))
        .route("/healthz", get(|| async { "ok\n" }))
        .route("/stats", get(stats))
        .route("/frame/texture.png", get(texture))
        .route("/frame/depth.png", get(depth))
        .with_state(live)
}

async fn stats(State(live): State<Arc<LivePipeline>>) -> Response {
    let s = match live.latest.read() {
        Ok(s) => s.clone(),
        Err(_) => return StatusCode::INTERNAL_SERVER_ERROR.into_response(),
    };
    Json(serde_json::json!({
        "frames": live.frames.load(Ordering::Relaxed),
        "snapshot_frame": s.frame,
        "width": s.width,
        "height": s.height,
        "valid": s.valid,
        "z_min": s.z_range.0,
        "z_max": s.z_range.1,
        "process_ms": s.process_ms,
    }))
    .into_response()
}

fn png(bytes: Vec<u8>) -> Response {
    if bytes.is_empty() {
        return (StatusCode::SERVICE_UNAVAILABLE, "no frame yet\n").into_response();
    }
    (
        [
            (header::CONTENT_TYPE, "image/png"),
            (header::CACHE_CONTROL, "no-store"),
        ],
        bytes,
    )
        .into_response()
}

async fn texture(State(live): State<Arc<LivePipeline>>) -> Response {
    png(live
        .latest
        .read()
        .map(|s| s.texture_png.clone())
        .unwrap_or_default())
}

async fn depth(State(live): State<Arc<LivePipeline>>) -> Response {
    png(live
        .latest
        .read()
        .map(|s| s.depth_png.clone())
        .unwrap_or_default())
}

/// Serve until SIGINT/SIGTERM. `on_ready` receives the bound address.
pub async fn serve(
    listen: &str,
    live: Arc<LivePipeline>,
    on_ready: impl FnOnce(std::net::SocketAddr),
) -> Result<(), StreamError> {
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .map_err(|source| StreamError::Listen {
            addr: listen.to_string(),
            source,
        })?;
    let addr = listener.local_addr().map_err(StreamError::Server)?;
    on_ready(addr);
    axum::serve(listener, router(live))
        .with_graceful_shutdown(shutdown_signal())
        .await
        .map_err(StreamError::Server)
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
    tracing::info!("shutting down");
}
