//! Live HLS: the playlist and the segments of an H.264 stream's window.

use axum::extract::{Path, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};

use super::Shared;
use crate::hub::Hub;

pub(super) async fn hls(
    State(st): State<Shared>,
    Path((id, file)): Path<(String, String)>,
) -> Response {
    if !super::valid_param(&id) || !super::valid_param(&file) {
        return (StatusCode::BAD_REQUEST, "not a stream id or segment name\n").into_response();
    }
    let Some(hub) = st.hub(&id) else {
        return (StatusCode::NOT_FOUND, "no such stream\n").into_response();
    };
    if !hub.hls_enabled {
        return (
            StatusCode::NOT_FOUND,
            "this stream's codec cannot be carried by HLS\n",
        )
            .into_response();
    }
    Hub::add(&hub.metrics.hls_requests, 1);
    if file == "index.m3u8" {
        return match hub.playlist() {
            Some(p) => {
                Hub::add(&hub.metrics.bytes_sent_hls, p.len() as u64);
                (
                    [
                        (header::CONTENT_TYPE, "application/vnd.apple.mpegurl"),
                        (header::CACHE_CONTROL, "no-cache"),
                    ],
                    p,
                )
                    .into_response()
            }
            None => (
                StatusCode::SERVICE_UNAVAILABLE,
                [(header::RETRY_AFTER, "1")],
                "no segment yet\n",
            )
                .into_response(),
        };
    }
    let seq = file
        .strip_prefix("seg_")
        .and_then(|f| f.strip_suffix(".ts"))
        .and_then(|n| n.parse::<u64>().ok());
    match seq.and_then(|s| hub.segment(s)) {
        Some(bytes) => {
            Hub::add(&hub.metrics.bytes_sent_hls, bytes.len() as u64);
            (
                [
                    (header::CONTENT_TYPE, "video/mp2t"),
                    (header::CACHE_CONTROL, "max-age=60"),
                ],
                bytes.as_ref().clone(),
            )
                .into_response()
        }
        None => (
            StatusCode::NOT_FOUND,
            "no such segment (it may have left the window)\n",
        )
            .into_response(),
    }
}
