//! The viewer, its assets, the stream list and the health check.

use axum::extract::{Path, State};
use axum::http::{header, StatusCode};
use axum::response::{Html, IntoResponse, Response};
use axum::Json;

use super::{AppState, Shared};
use crate::state::StreamState;

pub(super) async fn index(State(st): State<Shared>) -> Response {
    if let Some(page) = crate::web::index() {
        return (
            [
                (header::CONTENT_TYPE, crate::web::content_type("index.html")),
                (header::CACHE_CONTROL, "no-cache"),
            ],
            page,
        )
            .into_response();
    }
    placeholder(&st).into_response()
}

/// A viewer asset (`/app/app-HASH.js`, …) from the embedded bundle.
pub(super) async fn app_file(Path(file): Path<String>) -> Response {
    let path = format!("app/{file}");
    match crate::web::file(&path) {
        Some(bytes) => (
            [
                (header::CONTENT_TYPE, crate::web::content_type(&path)),
                (header::CACHE_CONTROL, "public, max-age=31536000, immutable"),
                (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            ],
            bytes,
        )
            .into_response(),
        None => (StatusCode::NOT_FOUND, "no such file\n").into_response(),
    }
}

/// The page served at `/` when the viewer bundle was not built in.
fn placeholder(st: &AppState) -> Html<String> {
    let mut rows = String::new();
    for h in &st.hubs {
        rows.push_str(&format!(
            "<li><b>{id}</b> ({state}) — {w}×{hh} at {fps} fps, {codec}, {layout} layout · <a href=\"/ws/{id}\">/ws/{id}</a>{hls}</li>",
            id = h.id,
            state = h.health.get().name(),
            w = h.width,
            hh = h.height,
            fps = h.fps,
            codec = h.codec,
            layout = h.layout,
            hls = if h.hls_enabled { format!(" · <a href=\"/hls/{}/index.m3u8\">HLS</a>", h.id) } else { String::new() },
        ));
    }
    Html(format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>fringecast</title></head>\
         <body style=\"font:14px system-ui;margin:2em\"><h1>fringecast</h1>\
         <p>Live 3D video streams. The browser viewer was not built into this binary: run \
         <code>npm ci &amp;&amp; npm run build</code> in <code>web/</code>, then rebuild fringecast.</p><ul>{rows}</ul>\
         <p><a href=\"/streams\">/streams</a> · <a href=\"/metrics\">/metrics</a></p></body></html>"
    ))
}

pub(super) async fn streams(State(st): State<Shared>) -> Json<serde_json::Value> {
    let list: Vec<_> = st
        .hubs
        .iter()
        .map(|h| {
            let state = h.health.get();
            serde_json::json!({
                "id": h.id, "width": h.width, "height": h.height, "fps": h.fps,
                "codec": h.codec, "layout": h.layout,
                "websocket": format!("/ws/{}", h.id),
                "hls": h.hls_enabled.then(|| format!("/hls/{}/index.m3u8", h.id)),
                "state": state.name(), "reason": state.reason(),
            })
        })
        .collect();
    Json(serde_json::json!({ "streams": list }))
}

/// `/healthz`: 200 `ok` while no stream is down; 503 naming each stream that is down and why.
pub(super) async fn healthz(State(st): State<Shared>) -> Response {
    let mut down = String::new();
    for h in &st.hubs {
        if let StreamState::Down { reason } = h.health.get() {
            down.push_str(&format!("stream {} is down: {reason}\n", h.id));
        }
    }
    if down.is_empty() {
        "ok\n".into_response()
    } else {
        (StatusCode::SERVICE_UNAVAILABLE, down).into_response()
    }
}
