//! A load/soak run: start the streams and the server in this process, connect N low-latency
//! WebSocket clients (and optionally HLS pollers), run for a while, and report frames delivered,
//! latency from capture, losses, memory and CPU. Loopback only.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use futures_util::{SinkExt, StreamExt};
use serde::Serialize;
use tokio_tungstenite::tungstenite::Message;

use crate::hub::Hub;
use crate::protocol::parse_au_header;
use crate::server::{router, ServerConfig};
use crate::StreamError;

/// What to run.
#[derive(Clone, Debug)]
pub struct SoakConfig {
    pub clients: usize,
    /// Extra clients that subscribe and never read.
    pub stalled: usize,
    pub duration: Duration,
}

/// The outcome.
#[derive(Clone, Debug, Serialize)]
pub struct SoakReport {
    pub clients: usize,
    pub stalled: usize,
    pub seconds: f64,
    pub frames_captured: u64,
    pub frames_encoded: u64,
    pub frames_dropped_pipeline: u64,
    pub units_received_total: u64,
    pub units_per_client_per_second: f64,
    pub units_dropped_reported: u64,
    pub latency_ms_p50: f64,
    pub latency_ms_p95: f64,
    pub latency_ms_max: f64,
    pub rss_mib_start: f64,
    pub rss_mib_end: f64,
    pub cpu_seconds: f64,
    pub cpu_cores_used: f64,
}

fn rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

fn cpu_seconds() -> f64 {
    // utime + stime from /proc/self/stat, in clock ticks (100 Hz on Linux)
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let rest = &s[s.rfind(')')? + 2..];
            let f: Vec<&str> = rest.split_whitespace().collect();
            Some((f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?) / 100.0)
        })
        .unwrap_or(0.0)
}

fn now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Run the soak against `hub` (already started) on a free loopback port.
pub async fn run(hub: Arc<Hub>, cfg: SoakConfig) -> Result<SoakReport, StreamError> {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .map_err(StreamError::Server)?;
    let addr: SocketAddr = listener.local_addr().map_err(StreamError::Server)?;
    let app = router(
        vec![hub.clone()],
        ServerConfig {
            max_ws_per_ip: cfg.clients + cfg.stalled + 8,
            ..Default::default()
        },
    );
    let server = tokio::spawn(async move {
        axum::serve(
            listener,
            app.into_make_service_with_connect_info::<SocketAddr>(),
        )
        .await
    });
    let url = format!("ws://{addr}/ws/{}", hub.id);
    let received = Arc::new(AtomicU64::new(0));
    let dropped = Arc::new(AtomicU64::new(0));
    let (rss0, cpu0) = (rss_mib(), cpu_seconds());
    let (cap0, enc0, drop0) = (
        hub.metrics.frames_captured.load(Ordering::Relaxed),
        hub.metrics.frames_encoded.load(Ordering::Relaxed),
        hub.metrics.frames_dropped_capture.load(Ordering::Relaxed),
    );
    let deadline = Instant::now() + cfg.duration;
    let subscribe = r#"{"type":"subscribe","channel":"lowlatency"}"#;
    let mut stalled = Vec::new();
    for _ in 0..cfg.stalled {
        if let Ok((mut ws, _)) = tokio_tungstenite::connect_async(&url).await {
            let _ = ws.send(Message::Text(subscribe.into())).await;
            stalled.push(ws); // never read
        }
    }
    let mut tasks = Vec::new();
    for _ in 0..cfg.clients {
        let (url, received, dropped) = (url.clone(), received.clone(), dropped.clone());
        tasks.push(tokio::spawn(async move {
            let mut lat = Vec::new();
            let Ok((mut ws, _)) = tokio_tungstenite::connect_async(&url).await else {
                return lat;
            };
            if ws.send(Message::Text(subscribe.into())).await.is_err() {
                return lat;
            }
            while Instant::now() < deadline {
                let left = deadline.saturating_duration_since(Instant::now());
                match tokio::time::timeout(left, ws.next()).await {
                    Ok(Some(Ok(Message::Binary(b)))) => {
                        if let Some((_, _, cap)) = parse_au_header(&b) {
                            received.fetch_add(1, Ordering::Relaxed);
                            lat.push(now_us().saturating_sub(cap) as f64 / 1e3);
                        }
                    }
                    Ok(Some(Ok(Message::Text(t)))) => {
                        if let Ok(v) = serde_json::from_str::<serde_json::Value>(&t) {
                            if v["type"] == "dropped" {
                                dropped.fetch_add(
                                    v["frames"].as_u64().unwrap_or(0),
                                    Ordering::Relaxed,
                                );
                            }
                        }
                    }
                    Ok(Some(Ok(_))) => {}
                    _ => break,
                }
            }
            lat
        }));
    }
    let mut lat: Vec<f64> = Vec::new();
    for t in tasks {
        if let Ok(l) = t.await {
            lat.extend(l);
        }
    }
    drop(stalled);
    server.abort();
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| {
        if lat.is_empty() {
            f64::NAN
        } else {
            lat[((lat.len() - 1) as f64 * p) as usize]
        }
    };
    let secs = cfg.duration.as_secs_f64();
    let cpu = cpu_seconds() - cpu0;
    let total = received.load(Ordering::Relaxed);
    Ok(SoakReport {
        clients: cfg.clients,
        stalled: cfg.stalled,
        seconds: secs,
        frames_captured: hub.metrics.frames_captured.load(Ordering::Relaxed) - cap0,
        frames_encoded: hub.metrics.frames_encoded.load(Ordering::Relaxed) - enc0,
        frames_dropped_pipeline: hub.metrics.frames_dropped_capture.load(Ordering::Relaxed) - drop0,
        units_received_total: total,
        units_per_client_per_second: total as f64 / cfg.clients.max(1) as f64 / secs,
        units_dropped_reported: dropped.load(Ordering::Relaxed),
        latency_ms_p50: q(0.5),
        latency_ms_p95: q(0.95),
        latency_ms_max: q(1.0),
        rss_mib_start: rss0,
        rss_mib_end: rss_mib(),
        cpu_seconds: cpu,
        cpu_cores_used: cpu / secs,
    })
}
