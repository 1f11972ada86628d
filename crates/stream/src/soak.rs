//! A load/soak run: start the stream and the server in this process, connect N low-latency
//! WebSocket clients, M HLS clients (each polls the live playlist like a player and downloads
//! every new segment) and some stalled WebSocket clients (subscribe, never read), run for a
//! while, and report frames delivered, latency from capture to the client, losses, memory
//! (resident set, sampled every second) and CPU (this process: pipeline, server and clients
//! together). Churning clients connect, read a little and leave (half of them without a
//! close handshake) over and over. Loopback only.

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
    /// HLS clients.
    pub hls_clients: usize,
    /// Churning WebSocket clients: each connects, subscribes, reads for 0.2–2 s, leaves (half
    /// of the time without a close handshake) and comes back, for the whole run.
    pub churn: usize,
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
    /// Units missing from the healthy (reading) clients: for each client, the units that any
    /// client received between the first and the last unit this one received, less those it
    /// received (frames the pipeline itself dropped are not counted: no client has them).
    pub units_lost_healthy: u64,
    /// WebSocket clients that were disconnected or failed before the end.
    pub clients_failed: usize,
    pub churn_clients: usize,
    /// Connections the churning clients made, and those that failed (connect, subscribe, or no
    /// unit within 5 s).
    pub churn_connects: u64,
    pub churn_failures: u64,
    pub hls_clients: usize,
    pub hls_segments_total: u64,
    pub hls_segments_per_client_per_minute: f64,
    pub hls_bytes_total: u64,
    /// Segments that had left the window before an HLS client asked for them, and other
    /// failed requests (429, 5xx after the first segment, I/O errors).
    pub hls_errors: u64,
    /// Media sequences an HLS client was behind the live edge at the end (mean).
    pub hls_lag_segments: f64,
    /// Capture → published on the low-latency channel (the pipeline's own latency, sampled
    /// every 100 ms from the stream's metrics).
    pub publish_latency_ms_p50: f64,
    pub publish_latency_ms_p95: f64,
    /// Mean per-stage times over the same samples: queue wait, sensing, frame encoding, video
    /// encoding (ms).
    pub stage_ms_mean: [f64; 4],
    /// Capture → received by a low-latency client.
    pub latency_ms_p50: f64,
    pub latency_ms_p95: f64,
    pub latency_ms_max: f64,
    pub rss_mib_start: f64,
    /// Resident memory 60 s into the run (or at its middle, for shorter runs): after the
    /// windows and queues have filled, the baseline that "flat" compares with.
    pub rss_mib_warm: f64,
    pub rss_mib_end: f64,
    pub rss_mib_max: f64,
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

/// One plain HTTP/1.1 GET (`Connection: close`): status and body.
async fn http_get(addr: SocketAddr, path: &str) -> std::io::Result<(u16, Vec<u8>)> {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await?;
    s.write_all(
        format!("GET {path} HTTP/1.1\r\nHost: soak\r\nConnection: close\r\n\r\n").as_bytes(),
    )
    .await?;
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await?;
    let split = buf
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .ok_or_else(|| std::io::Error::other("no HTTP header"))?;
    let status = std::str::from_utf8(&buf[..split])
        .ok()
        .and_then(|h| h.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or(0);
    Ok((status, buf[split + 4..].to_vec()))
}

/// The HLS folders (`/hls/{id}/`, then `/hls/{id}/{name}/` of each other ladder rendition)
/// that a soak's HLS clients read in turn, so that with a ladder every rendition has readers.
fn hls_prefixes(hub: &Hub) -> Vec<String> {
    std::iter::once(format!("/hls/{}/", hub.id))
        .chain(
            hub.renditions
                .iter()
                .filter_map(|r| r.rendition.as_ref())
                .map(|r| format!("/hls/{}/{}/", hub.id, r.name)),
        )
        .collect()
}

/// What one HLS client of the playlist at `prefix` (a path ending in `/`, holding
/// `index.m3u8`) on `addr` did: segments, bytes, errors, segments behind the live edge at the
/// end.
async fn hls_client_at(
    addr: SocketAddr,
    prefix: String,
    deadline: Instant,
) -> (u64, u64, u64, u64) {
    let list = format!("{prefix}index.m3u8");
    let (mut segs, mut bytes, mut errors) = (0u64, 0u64, 0u64);
    let mut next: Option<u64> = None; // next media sequence to fetch
    let mut live_edge = 0u64;
    while Instant::now() < deadline {
        match http_get(addr, &list).await {
            Ok((200, body)) => {
                let text = String::from_utf8_lossy(&body);
                if let Ok(entries) = fringecast_video::hls::parse_playlist(&text, 1000) {
                    if let Some(last) = entries.last() {
                        live_edge = last.sequence;
                    }
                    for e in &entries {
                        // a player starts near the live edge
                        let want = *next.get_or_insert(live_edge);
                        if e.sequence < want {
                            continue;
                        }
                        match http_get(addr, &format!("{prefix}{}", e.uri)).await {
                            Ok((200, b)) => {
                                segs += 1;
                                bytes += b.len() as u64;
                            }
                            _ => errors += 1,
                        }
                        next = Some(e.sequence + 1);
                    }
                }
            }
            Ok((503, _)) => {} // no segment yet
            _ => errors += 1,
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let behind = next.map_or(0, |n| (live_edge + 1).saturating_sub(n));
    (segs, bytes, errors, behind)
}

/// Capture → client latencies in 50 µs bins up to 20 s (the last bin holds the rest), so a
/// long soak's measuring takes the same memory at the end as at the start; one for all
/// clients.
#[derive(Debug)]
struct LatencyHistogram {
    bins: Vec<AtomicU64>,
    max_us: AtomicU64,
}

impl LatencyHistogram {
    const BIN_US: u64 = 50;
    const BINS: usize = 400_000;

    fn new() -> Self {
        Self {
            bins: (0..Self::BINS).map(|_| AtomicU64::new(0)).collect(),
            max_us: AtomicU64::new(0),
        }
    }

    fn add(&self, us: u64) {
        let k = ((us / Self::BIN_US) as usize).min(Self::BINS - 1);
        self.bins[k].fetch_add(1, Ordering::Relaxed);
        self.max_us.fetch_max(us, Ordering::Relaxed);
    }

    /// The `p` quantile in ms (the middle of its bin; `p` = 1: the largest value); NaN when
    /// empty.
    fn quantile_ms(&self, p: f64) -> f64 {
        let bins: Vec<u64> = self
            .bins
            .iter()
            .map(|b| b.load(Ordering::Relaxed))
            .collect();
        let max_us = self.max_us.load(Ordering::Relaxed);
        let n: u64 = bins.iter().sum();
        if n == 0 {
            return f64::NAN;
        }
        if p >= 1.0 {
            return max_us as f64 / 1e3;
        }
        let rank = ((n - 1) as f64 * p) as u64;
        let mut seen = 0;
        for (k, &c) in bins.iter().enumerate() {
            seen += c;
            if seen > rank {
                return (k as u64 * Self::BIN_US + Self::BIN_US / 2) as f64 / 1e3;
            }
        }
        max_us as f64 / 1e3
    }
}

/// The unit indices any healthy client received, as a bit set from a base index.
#[derive(Debug, Default)]
struct Seen {
    base: Option<u64>,
    bits: Vec<u64>,
}

impl Seen {
    fn insert(&mut self, index: u64) {
        // a little below the first index seen, for clients a few units behind the first one
        let base = *self.base.get_or_insert(index.saturating_sub(10_000));
        let Some(k) = index.checked_sub(base) else {
            return;
        };
        let (w, b) = ((k / 64) as usize, k % 64);
        if w >= self.bits.len() {
            self.bits.resize(w + 1, 0);
        }
        self.bits[w] |= 1 << b;
    }

    /// Indices in `first..=last` that are in the set.
    fn count(&self, first: u64, last: u64) -> u64 {
        let Some(base) = self.base else { return 0 };
        (first.max(base)..=last)
            .filter(|&i| {
                let k = i - base;
                self.bits
                    .get((k / 64) as usize)
                    .is_some_and(|w| w & (1 << (k % 64)) != 0)
            })
            .count() as u64
    }
}

/// A churning client: connect, subscribe, read for a while, leave, again until `deadline`.
/// Returns (connections, failures).
async fn churn_client(url: String, seed: u64, deadline: Instant) -> (u64, u64) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand::rngs::SmallRng::seed_from_u64(seed);
    let subscribe = r#"{"type":"subscribe","channel":"lowlatency"}"#;
    let (mut connects, mut failures) = (0u64, 0u64);
    while Instant::now() < deadline {
        connects += 1;
        let stay = Duration::from_millis(rng.random_range(200..2000));
        let Ok((mut ws, _)) = tokio_tungstenite::connect_async(&url).await else {
            failures += 1;
            tokio::time::sleep(Duration::from_millis(200)).await;
            continue;
        };
        if ws.send(Message::Text(subscribe.into())).await.is_err() {
            failures += 1;
            continue;
        }
        let until = Instant::now() + stay;
        let mut got = false;
        loop {
            let wait = if got {
                until.saturating_duration_since(Instant::now())
            } else {
                Duration::from_secs(5)
            };
            match tokio::time::timeout(wait, ws.next()).await {
                Ok(Some(Ok(Message::Binary(_)))) => got = true,
                Ok(Some(Ok(_))) => {}
                Err(_) => break,
                _ => break,
            }
            if got && Instant::now() >= until {
                break;
            }
        }
        if !got {
            failures += 1;
        }
        if rng.random_bool(0.5) {
            let _ = ws.close(None).await;
        } // else: drop the socket without a close handshake
        drop(ws);
        tokio::time::sleep(Duration::from_millis(rng.random_range(50..500))).await;
    }
    (connects, failures)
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
            max_ws_per_ip: cfg.clients + cfg.stalled + cfg.churn * 2 + 8,
            // every client is on 127.0.0.1: the per-address request limit would throttle the
            // HLS clients together
            requests_per_second: 1e6,
            burst: 1e6,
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
    let rss_max = Arc::new(AtomicU64::new(0));
    let rss_warm = Arc::new(AtomicU64::new(0));
    let warm_at = (cfg.duration.as_secs_f64() / 2.0).min(60.0);
    let samples = Arc::new(std::sync::Mutex::new(Vec::<[u64; 5]>::new()));
    let sampler = {
        let (rss_max, rss_warm, samples, hub) = (
            rss_max.clone(),
            rss_warm.clone(),
            samples.clone(),
            hub.clone(),
        );
        let warm_tick = (warm_at * 10.0) as u64;
        tokio::spawn(async move {
            for k in 0u64.. {
                if k % 10 == 0 {
                    rss_max.fetch_max((rss_mib() * 1024.0) as u64, Ordering::Relaxed);
                }
                if k == warm_tick {
                    rss_warm.store((rss_mib() * 1024.0) as u64, Ordering::Relaxed);
                }
                let m = &hub.metrics;
                let ld = |a: &AtomicU64| a.load(Ordering::Relaxed);
                if let Ok(mut v) = samples.lock() {
                    v.push([
                        ld(&m.pipeline_us),
                        ld(&m.stage_us[0]),
                        ld(&m.stage_us[1]),
                        ld(&m.stage_us[2]),
                        ld(&m.stage_us[3]),
                    ]);
                }
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
    };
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
    let prefixes = hls_prefixes(&hub);
    let hls_tasks: Vec<_> = (0..cfg.hls_clients)
        .map(|k| {
            let prefix = prefixes[k % prefixes.len()].clone();
            tokio::spawn(hls_client_at(addr, prefix, deadline))
        })
        .collect();
    let churn_tasks: Vec<_> = (0..cfg.churn)
        .map(|k| tokio::spawn(churn_client(url.clone(), k as u64 + 1, deadline)))
        .collect();
    let failed = Arc::new(AtomicU64::new(0));
    let seen = Arc::new(std::sync::Mutex::new(Seen::default()));
    let lat = Arc::new(LatencyHistogram::new());
    let mut tasks = Vec::new();
    for _ in 0..cfg.clients {
        let failed = failed.clone();
        let (url, received, dropped, seen, lat) = (
            url.clone(),
            received.clone(),
            dropped.clone(),
            seen.clone(),
            lat.clone(),
        );
        tasks.push(tokio::spawn(async move {
            // first and last unit index received, units received
            let mut span: Option<(u64, u64, u64)> = None;
            let Ok((mut ws, _)) = tokio_tungstenite::connect_async(&url).await else {
                failed.fetch_add(1, Ordering::Relaxed);
                return None;
            };
            if ws.send(Message::Text(subscribe.into())).await.is_err() {
                failed.fetch_add(1, Ordering::Relaxed);
                return None;
            }
            while Instant::now() < deadline {
                let left = deadline.saturating_duration_since(Instant::now());
                match tokio::time::timeout(left, ws.next()).await {
                    Ok(Some(Ok(Message::Binary(b)))) => {
                        if let Some((flags, index, cap)) = parse_au_header(&b) {
                            received.fetch_add(1, Ordering::Relaxed);
                            lat.add(now_us().saturating_sub(cap));
                            // The parameter sets sent on subscribing carry the index of the
                            // key frame they came with, before the units a new subscriber
                            // skips until its first key frame: not a frame of the span.
                            if flags & crate::protocol::FLAG_CONFIG != 0 {
                                continue;
                            }
                            let (first, _, n) = span.unwrap_or((index, index, 0));
                            span = Some((first, index, n + 1));
                            if let Ok(mut s) = seen.lock() {
                                s.insert(index);
                            }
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
                    Err(_) => break, // the deadline
                    _ => {
                        failed.fetch_add(1, Ordering::Relaxed);
                        break;
                    }
                }
            }
            span
        }));
    }
    let mut spans = Vec::new();
    for t in tasks {
        if let Ok(span) = t.await {
            spans.extend(span);
        }
    }
    let lost = match seen.lock() {
        Ok(s) => spans
            .iter()
            .map(|&(first, last, n)| s.count(first, last).saturating_sub(n))
            .sum(),
        Err(_) => 0,
    };
    let (mut hls_segs, mut hls_bytes, mut hls_err, mut hls_behind) = (0, 0, 0, 0);
    for t in hls_tasks {
        if let Ok((s, b, e, l)) = t.await {
            hls_segs += s;
            hls_bytes += b;
            hls_err += e;
            hls_behind += l;
        }
    }
    let (mut churn_connects, mut churn_failures) = (0, 0);
    for t in churn_tasks {
        if let Ok((c, f)) = t.await {
            churn_connects += c;
            churn_failures += f;
        }
    }
    drop(stalled);
    server.abort();
    sampler.abort();
    let q = |p: f64| lat.quantile_ms(p);
    let samples = samples.lock().map(|v| v.clone()).unwrap_or_default();
    let mut publish: Vec<f64> = samples.iter().map(|s| s[0] as f64 / 1e3).collect();
    publish.sort_by(f64::total_cmp);
    let pq = |p: f64| {
        if publish.is_empty() {
            f64::NAN
        } else {
            publish[((publish.len() - 1) as f64 * p) as usize]
        }
    };
    let mut stage_ms_mean = [0.0; 4];
    for (k, m) in stage_ms_mean.iter_mut().enumerate() {
        *m = samples.iter().map(|s| s[k + 1] as f64 / 1e3).sum::<f64>()
            / samples.len().max(1) as f64;
    }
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
        units_lost_healthy: lost,
        clients_failed: failed.load(Ordering::Relaxed) as usize,
        churn_clients: cfg.churn,
        churn_connects,
        churn_failures,
        hls_clients: cfg.hls_clients,
        hls_segments_total: hls_segs,
        hls_segments_per_client_per_minute: hls_segs as f64
            / cfg.hls_clients.max(1) as f64
            / (secs / 60.0),
        hls_bytes_total: hls_bytes,
        hls_errors: hls_err,
        hls_lag_segments: hls_behind as f64 / cfg.hls_clients.max(1) as f64,
        publish_latency_ms_p50: pq(0.5),
        publish_latency_ms_p95: pq(0.95),
        stage_ms_mean,
        latency_ms_p50: q(0.5),
        latency_ms_p95: q(0.95),
        latency_ms_max: q(1.0),
        rss_mib_start: rss0,
        rss_mib_warm: rss_warm.load(Ordering::Relaxed) as f64 / 1024.0,
        rss_mib_end: rss_mib(),
        rss_mib_max: (rss_max.load(Ordering::Relaxed) as f64 / 1024.0).max(rss_mib()),
        cpu_seconds: cpu,
        cpu_cores_used: cpu / secs,
    })
}

/// What the HLS clients of [`run_hls_at`] did.
#[derive(Clone, Debug, Serialize)]
pub struct HlsLoadReport {
    pub base: String,
    pub hls_clients: usize,
    pub seconds: f64,
    pub hls_segments_total: u64,
    pub hls_segments_per_client_per_minute: f64,
    pub hls_bytes_total: u64,
    /// Failed requests (see [`SoakReport::hls_errors`]).
    pub hls_errors: u64,
    /// Media sequences a client was behind the live edge at the end: mean and most.
    pub hls_lag_segments: f64,
    pub hls_lag_segments_max: u64,
    /// This process (the clients only).
    pub cpu_seconds: f64,
    pub rss_mib_max: f64,
}

/// `http://host:port/path/` → the socket address and the path (ending in `/`).
pub fn parse_base(base: &str) -> Result<(SocketAddr, String), StreamError> {
    use std::net::ToSocketAddrs;
    let bad = || {
        StreamError::Config(format!(
            "--hls-base {base:?}: expected http://HOST:PORT/PATH/ (the folder of index.m3u8)"
        ))
    };
    let rest = base.strip_prefix("http://").ok_or_else(bad)?;
    let (authority, path) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    let addr = authority
        .to_socket_addrs()
        .map_err(|_| bad())?
        .next()
        .ok_or_else(bad)?;
    let mut path = if path.is_empty() {
        "/".to_string()
    } else {
        path.to_string()
    };
    if let Some(dir) = path.strip_suffix("index.m3u8") {
        path = dir.to_string();
    }
    if !path.ends_with('/') {
        path.push('/');
    }
    Ok((addr, path))
}

/// `clients` HLS clients (as in [`run`]) polling the playlist at `base` (any server: fringecast,
/// a cache in front of it, a published `--hls-dir`) for `duration`.
pub async fn run_hls_at(
    base: &str,
    clients: usize,
    duration: Duration,
) -> Result<HlsLoadReport, StreamError> {
    let (addr, prefix) = parse_base(base)?;
    let cpu0 = cpu_seconds();
    let deadline = Instant::now() + duration;
    let rss_max = Arc::new(AtomicU64::new(0));
    let sampler = {
        let rss_max = rss_max.clone();
        tokio::spawn(async move {
            loop {
                rss_max.fetch_max((rss_mib() * 1024.0) as u64, Ordering::Relaxed);
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        })
    };
    let mut tasks = Vec::new();
    for i in 0..clients {
        tasks.push(tokio::spawn(hls_client_at(addr, prefix.clone(), deadline)));
        if i % 20 == 19 {
            // spread the clients' polls over the 0.5 s period
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }
    let (mut segs, mut bytes, mut errors, mut behind, mut most) = (0, 0, 0, 0, 0);
    for t in tasks {
        if let Ok((s, b, e, l)) = t.await {
            segs += s;
            bytes += b;
            errors += e;
            behind += l;
            most = most.max(l);
        }
    }
    sampler.abort();
    let secs = duration.as_secs_f64();
    Ok(HlsLoadReport {
        base: base.to_string(),
        hls_clients: clients,
        seconds: secs,
        hls_segments_total: segs,
        hls_segments_per_client_per_minute: segs as f64 / clients.max(1) as f64 / (secs / 60.0),
        hls_bytes_total: bytes,
        hls_errors: errors,
        hls_lag_segments: behind as f64 / clients.max(1) as f64,
        hls_lag_segments_max: most,
        cpu_seconds: cpu_seconds() - cpu0,
        rss_mib_max: (rss_max.load(Ordering::Relaxed) as f64 / 1024.0).max(rss_mib()),
    })
}

#[cfg(test)]
mod tests {
    use super::{LatencyHistogram, Seen};

    #[test]
    fn latency_quantiles_from_the_histogram() {
        let h = LatencyHistogram::new();
        assert!(h.quantile_ms(0.5).is_nan());
        for us in [1_000u64, 2_000, 3_000, 4_000, 100_000] {
            h.add(us);
        }
        h.add(60_000_000); // past the last bin: counted there, and the maximum
        assert_eq!(h.quantile_ms(0.0), 1.025);
        assert_eq!(h.quantile_ms(0.5), 3.025);
        assert_eq!(h.quantile_ms(0.8), 100.025);
        assert_eq!(h.quantile_ms(1.0), 60_000.0);
    }

    #[test]
    fn seen_counts_what_any_client_received_in_a_span() {
        let mut s = Seen::default();
        assert_eq!(s.count(0, 100), 0);
        for i in [20_000u64, 20_001, 20_003, 20_064, 20_200] {
            s.insert(i);
        }
        s.insert(19_990); // a client a few units behind the first one
        s.insert(3); // far below the base: ignored, not a panic
        assert_eq!(s.count(20_000, 20_003), 3);
        assert_eq!(s.count(19_990, 20_064), 5);
        assert_eq!(s.count(20_065, 20_199), 0);
        assert_eq!(s.count(0, 30_000), 6);
        // a client that got 20_000..=20_003 except 20_001 missed one unit
        assert_eq!(s.count(20_000, 20_003) - 2, 1);
    }
}
