//! `/metrics`: the streams' counters and gauges in the Prometheus text format.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use axum::extract::State;
use axum::http::header;
use axum::response::{IntoResponse, Response};

use super::Shared;
use crate::hub::{Hub, STAGES};
use crate::state::StreamState;

pub(super) async fn metrics(State(st): State<Shared>) -> Response {
    let mut s = String::new();
    let mut metric = |name: &str, kind: &str, help: &str, values: Vec<(String, u64)>| {
        s.push_str(&format!("# HELP {name} {help}\n# TYPE {name} {kind}\n"));
        for (labels, v) in values {
            s.push_str(&format!("{name}{{{labels}}} {v}\n"));
        }
    };
    let per = |f: &dyn Fn(&Hub) -> u64| {
        st.hubs
            .iter()
            .map(|h| (format!("stream=\"{}\"", h.id), f(h)))
            .collect::<Vec<_>>()
    };
    let ld = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    metric(
        "fringecast_frames_captured_total",
        "counter",
        "3D frames taken from the source",
        per(&|h| ld(&h.metrics.frames_captured)),
    );
    metric(
        "fringecast_frames_sensed_total",
        "counter",
        "3D frames reconstructed",
        per(&|h| ld(&h.metrics.frames_sensed)),
    );
    metric(
        "fringecast_frames_encoded_total",
        "counter",
        "3D frames encoded",
        per(&|h| ld(&h.metrics.frames_encoded)),
    );
    metric(
        "fringecast_frames_dropped_total",
        "counter",
        "frames dropped because processing fell behind",
        per(&|h| ld(&h.metrics.frames_dropped_capture)),
    );
    metric(
        "fringecast_client_units_dropped_total",
        "counter",
        "access units lagging clients lost",
        per(&|h| ld(&h.metrics.units_dropped_clients)),
    );
    metric(
        "fringecast_clients",
        "gauge",
        "open WebSocket clients",
        per(&|h| ld(&h.metrics.clients_ws)),
    );
    metric(
        "fringecast_lowlatency_clients",
        "gauge",
        "low-latency subscribers",
        per(&|h| ld(&h.metrics.clients_lowlatency)),
    );
    metric(
        "fringecast_bytes_sent_total",
        "counter",
        "bytes sent over WebSocket and HLS",
        st.hubs
            .iter()
            .flat_map(|h| {
                [
                    (
                        format!("stream=\"{}\",channel=\"websocket\"", h.id),
                        ld(&h.metrics.bytes_sent_ws),
                    ),
                    (
                        format!("stream=\"{}\",channel=\"hls\"", h.id),
                        ld(&h.metrics.bytes_sent_hls),
                    ),
                ]
            })
            .collect(),
    );
    metric(
        "fringecast_hls_requests_total",
        "counter",
        "HLS and init requests reaching this server, by kind (behind a cache: its misses)",
        st.hubs
            .iter()
            .flat_map(|h| {
                [
                    ("playlist", ld(&h.metrics.hls_playlist_requests)),
                    ("segment", ld(&h.metrics.hls_segment_requests)),
                    ("part", ld(&h.metrics.hls_part_requests)),
                    ("init", ld(&h.metrics.init_requests)),
                ]
                .map(|(kind, v)| (format!("stream=\"{}\",kind=\"{kind}\"", h.id), v))
            })
            .collect(),
    );
    metric(
        "fringecast_hls_segments_total",
        "counter",
        "segments that entered the live HLS window",
        per(&|h| ld(&h.metrics.hls_segments)),
    );
    metric(
        "fringecast_hls_parts_total",
        "counter",
        "Low-Latency HLS parts that entered the live window",
        per(&|h| ld(&h.metrics.hls_parts)),
    );
    metric(
        "fringecast_hls_blocking_requests_total",
        "counter",
        "blocking playlist reloads and preload-hinted part requests that waited for their part",
        per(&|h| ld(&h.metrics.hls_blocking_requests)),
    );
    // the renditions of ladders (the stream's own first: the series above count it alone)
    let renditions: Vec<(String, &Hub)> = st
        .hubs
        .iter()
        .filter(|h| !h.renditions.is_empty())
        .flat_map(|h| {
            std::iter::once(h.as_ref())
                .chain(h.renditions.iter().map(|r| r.as_ref()))
                .map(move |r| {
                    let name = r.rendition.as_ref().map_or("", |x| x.name.as_str());
                    (format!("stream=\"{}\",rendition=\"{name}\"", h.id), r)
                })
        })
        .collect();
    let per_rendition = |f: &dyn Fn(&Hub) -> u64| {
        renditions
            .iter()
            .map(|(l, r)| (l.clone(), f(r)))
            .collect::<Vec<_>>()
    };
    metric(
        "fringecast_hls_rendition_bitrate_bps",
        "gauge",
        "bit rate of a ladder rendition's segments in the live window (AVERAGE-BANDWIDTH)",
        per_rendition(&|r| r.bandwidth().map_or(0, |b| b.1)),
    );
    metric(
        "fringecast_hls_rendition_requests_total",
        "counter",
        "HLS requests for a ladder rendition's playlist, segments and parts",
        per_rendition(&|r| ld(&r.metrics.hls_requests)),
    );
    metric(
        "fringecast_hls_rendition_bytes_sent_total",
        "counter",
        "HLS bytes sent of a ladder rendition",
        per_rendition(&|r| ld(&r.metrics.bytes_sent_hls)),
    );
    let publishers: Vec<(String, Arc<crate::publish::PublishStats>)> = st
        .hubs
        .iter()
        .flat_map(|h| {
            let v = h
                .metrics
                .publishers
                .lock()
                .map(|v| v.clone())
                .unwrap_or_default();
            v.into_iter()
                .enumerate()
                .map(|(i, p)| (format!("stream=\"{}\",target=\"{}{i}\"", h.id, p.kind), p))
                .collect::<Vec<_>>()
        })
        .collect();
    type Counter = fn(&crate::publish::PublishStats) -> &AtomicU64;
    let publish: [(&str, &str, Counter); 6] = [
        (
            "files",
            "files written or uploaded by HLS publishers",
            |p| &p.files,
        ),
        ("segments", "segments published", |p| &p.segments),
        ("removed", "old segments removed from the target", |p| {
            &p.removed
        }),
        ("retries", "publishing attempts retried", |p| &p.retries),
        (
            "errors",
            "publishing operations failed after every retry",
            |p| &p.errors,
        ),
        (
            "dropped",
            "segments dropped because the publisher fell behind (oldest first)",
            |p| &p.dropped,
        ),
    ];
    for (name, help, f) in publish {
        metric(
            &format!("fringecast_publish_{name}_total"),
            "counter",
            help,
            publishers
                .iter()
                .map(|(l, p)| (l.clone(), ld(f(p))))
                .collect(),
        );
    }
    metric(
        "fringecast_stage_latency_microseconds",
        "gauge",
        "last frame's time per pipeline stage",
        st.hubs
            .iter()
            .flat_map(|h| {
                STAGES
                    .iter()
                    .enumerate()
                    .map(|(i, name)| {
                        (
                            format!("stream=\"{}\",stage=\"{name}\"", h.id),
                            ld(&h.metrics.stage_us[i]),
                        )
                    })
                    .collect::<Vec<_>>()
            })
            .collect(),
    );
    metric(
        "fringecast_pipeline_latency_microseconds",
        "gauge",
        "last frame's capture to publish time",
        per(&|h| ld(&h.metrics.pipeline_us)),
    );
    metric(
        "fringecast_stream_state",
        "gauge",
        "1 for the stream's state (starting, live, stalled, down), 0 for the others",
        st.hubs
            .iter()
            .flat_map(|h| {
                let now = h.health.get();
                StreamState::NAMES.iter().map(move |name| {
                    (
                        format!("stream=\"{}\",state=\"{name}\"", h.id),
                        u64::from(now.name() == *name),
                    )
                })
            })
            .collect(),
    );
    metric(
        "fringecast_encoder_restarts_total",
        "counter",
        "video encoder failures, each followed by a fresh encoder",
        per(&|h| ld(&h.metrics.encoder_restarts)),
    );
    metric(
        "fringecast_recording_errors_total",
        "counter",
        "recording write errors (each closes the recording at its last good fragment)",
        per(&|h| ld(&h.metrics.recording.errors)),
    );
    metric(
        "fringecast_recording_fragments_total",
        "counter",
        "complete fragments written to the recording",
        per(&|h| ld(&h.metrics.recording.fragments)),
    );
    metric(
        "fringecast_recording_state",
        "gauge",
        "1 for the recording's state (none, recording, closed, finished), 0 for the others",
        st.hubs
            .iter()
            .flat_map(|h| {
                let now = h.metrics.recording.state_name();
                crate::hub::RecordingStatus::NAMES.iter().map(move |name| {
                    (
                        format!("stream=\"{}\",state=\"{name}\"", h.id),
                        u64::from(now == *name),
                    )
                })
            })
            .collect(),
    );
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], s).into_response()
}
