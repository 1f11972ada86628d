//! The HTTP API (specified in `docs/streaming.md`):
//!
//! * `GET /` — the browser viewer (`web/`, embedded at build time, see [`crate::web`]), or a
//!   placeholder page listing the streams when the Rust build ran without the web bundle;
//! * `GET /app/{file}` — the viewer's content-hashed scripts and styles (no token needed: they
//!   are the same public code for everyone and carry no stream data);
//! * `GET /streams` — JSON list of streams;
//! * `GET /ws/{id}` — WebSocket: init message, then the low-latency channel on request;
//! * `GET /hls/{id}/index.m3u8`, `GET /hls/{id}/seg_N.ts` — live HLS (H.264 streams only);
//! * `GET /healthz`, `GET /metrics` (Prometheus text).
//!
//! Limits: WebSocket connections per IP, requests per second per IP (token bucket), client
//! message size; an optional token required on every endpoint (`Authorization: Bearer T` or
//! `?token=T`). Nothing is served from the file system, so no path can escape.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Path, Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use tokio::sync::broadcast::error::RecvError;

use crate::hub::{Hub, STAGES};
use crate::protocol::{au_header, ClientMessage, MAX_CLIENT_MESSAGE};
use crate::StreamError;

/// Server limits and options.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    pub token: Option<String>,
    pub max_ws_per_ip: usize,
    pub requests_per_second: f64,
    pub burst: f64,
    /// A client whose socket accepts nothing for this long is disconnected.
    pub send_timeout: Duration,
    /// The kernel send buffer (`SO_SNDBUF`, bytes) of every accepted connection; `None`: the
    /// kernel's autotuning (up to `net.ipv4.tcp_wmem`'s maximum, 4 MiB on Linux). A smaller
    /// buffer bounds the kernel memory a stalled client holds and makes it lose (and be told
    /// about) units sooner.
    pub send_buffer: Option<usize>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            token: None,
            max_ws_per_ip: 128,
            requests_per_second: 500.0,
            burst: 1000.0,
            send_timeout: Duration::from_secs(10),
            send_buffer: None,
        }
    }
}

#[derive(Debug)]
struct AppState {
    hubs: Vec<Arc<Hub>>,
    cfg: ServerConfig,
    ws_per_ip: Mutex<HashMap<IpAddr, usize>>,
    buckets: Mutex<HashMap<IpAddr, (f64, Instant)>>,
}

type Shared = Arc<AppState>;

impl AppState {
    fn hub(&self, id: &str) -> Option<Arc<Hub>> {
        self.hubs.iter().find(|h| h.id == id).cloned()
    }
}

/// The router over a set of streams.
pub fn router(hubs: Vec<Arc<Hub>>, cfg: ServerConfig) -> Router {
    let state = Arc::new(AppState {
        hubs,
        cfg,
        ws_per_ip: Mutex::new(HashMap::new()),
        buckets: Mutex::new(HashMap::new()),
    });
    Router::new()
        .route("/", get(index))
        .route("/app/{*file}", get(app_file))
        .route("/healthz", get(|| async { "ok\n" }))
        .route("/metrics", get(metrics))
        .route("/streams", get(streams))
        .route("/ws/{id}", get(ws))
        .route("/hls/{id}/{file}", get(hls))
        .layer(middleware::from_fn_with_state(state.clone(), guard))
        .with_state(state)
}

fn peer(req: &Request) -> IpAddr {
    req.extensions()
        .get::<ConnectInfo<SocketAddr>>()
        .map(|c| c.0.ip())
        .unwrap_or(IpAddr::from([127, 0, 0, 1]))
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Token check and per-IP request rate limit.
async fn guard(State(st): State<Shared>, req: Request, next: Next) -> Response {
    let public = req.uri().path().starts_with("/app/");
    if let (Some(tok), false) = (&st.cfg.token, public) {
        let from_header = req
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "))
            .map(str::to_string);
        let from_query = req.uri().query().and_then(|q| {
            q.split('&')
                .find_map(|kv| kv.strip_prefix("token="))
                .map(str::to_string)
        });
        let ok = [from_header, from_query]
            .into_iter()
            .flatten()
            .any(|t| constant_time_eq(t.as_bytes(), tok.as_bytes()));
        if !ok {
            return (
                StatusCode::UNAUTHORIZED,
                "a token is required: Authorization: Bearer TOKEN or ?token=TOKEN\n",
            )
                .into_response();
        }
    }
    let ip = peer(&req);
    let allowed = match st.buckets.lock() {
        Ok(mut b) => take_token(
            &mut b,
            ip,
            Instant::now(),
            st.cfg.requests_per_second,
            st.cfg.burst,
        ),
        Err(_) => true,
    };
    if !allowed {
        return (
            StatusCode::TOO_MANY_REQUESTS,
            [(header::RETRY_AFTER, "1")],
            "too many requests\n",
        )
            .into_response();
    }
    next.run(req).await
}

/// Addresses whose request buckets are tracked before idle ones are forgotten.
const MAX_TRACKED_ADDRESSES: usize = 4096;

/// One request from `ip` against its token bucket (`burst` tokens, refilled at `rate` per
/// second): true when allowed. The map stays bounded: past [`MAX_TRACKED_ADDRESSES`] the
/// buckets that have refilled are dropped (a full bucket is the same as none), and if every
/// bucket is still refilling, the older half goes (those addresses get a fresh burst).
fn take_token(
    buckets: &mut HashMap<IpAddr, (f64, Instant)>,
    ip: IpAddr,
    now: Instant,
    rate: f64,
    burst: f64,
) -> bool {
    if buckets.len() >= MAX_TRACKED_ADDRESSES && !buckets.contains_key(&ip) {
        buckets.retain(|_, (tokens, t)| {
            *tokens + now.saturating_duration_since(*t).as_secs_f64() * rate < burst
        });
        if buckets.len() >= MAX_TRACKED_ADDRESSES {
            let mut times: Vec<Instant> = buckets.values().map(|v| v.1).collect();
            let mid = times.len() / 2;
            let (_, median, _) = times.select_nth_unstable(mid);
            let median = *median;
            buckets.retain(|_, v| v.1 > median);
        }
    }
    let e = buckets.entry(ip).or_insert((burst, now));
    e.0 = (e.0 + now.saturating_duration_since(e.1).as_secs_f64() * rate).min(burst);
    e.1 = now;
    if e.0 >= 1.0 {
        e.0 -= 1.0;
        true
    } else {
        false
    }
}

async fn index(State(st): State<Shared>) -> Response {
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
async fn app_file(Path(file): Path<String>) -> Response {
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
            "<li><b>{id}</b> — {w}×{hh} at {fps} fps, {codec}, {layout} layout · <a href=\"/ws/{id}\">/ws/{id}</a>{hls}</li>",
            id = h.id,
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

async fn streams(State(st): State<Shared>) -> Json<serde_json::Value> {
    let list: Vec<_> = st
        .hubs
        .iter()
        .map(|h| {
            serde_json::json!({
                "id": h.id, "width": h.width, "height": h.height, "fps": h.fps,
                "codec": h.codec, "layout": h.layout,
                "websocket": format!("/ws/{}", h.id),
                "hls": h.hls_enabled.then(|| format!("/hls/{}/index.m3u8", h.id)),
            })
        })
        .collect();
    Json(serde_json::json!({ "streams": list }))
}

async fn metrics(State(st): State<Shared>) -> Response {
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
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], s).into_response()
}

async fn hls(State(st): State<Shared>, Path((id, file)): Path<(String, String)>) -> Response {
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

/// Releases a per-IP WebSocket slot.
struct Slot {
    st: Shared,
    ip: IpAddr,
}

impl Drop for Slot {
    fn drop(&mut self) {
        if let Ok(mut m) = self.st.ws_per_ip.lock() {
            if let Some(n) = m.get_mut(&self.ip) {
                *n = n.saturating_sub(1);
                if *n == 0 {
                    m.remove(&self.ip);
                }
            }
        }
    }
}

async fn ws(
    State(st): State<Shared>,
    Path(id): Path<String>,
    ConnectInfo(addr): ConnectInfo<SocketAddr>,
    _headers: HeaderMap,
    up: WebSocketUpgrade,
) -> Response {
    let Some(hub) = st.hub(&id) else {
        return (StatusCode::NOT_FOUND, "no such stream\n").into_response();
    };
    let ip = addr.ip();
    {
        let Ok(mut m) = st.ws_per_ip.lock() else {
            return StatusCode::INTERNAL_SERVER_ERROR.into_response();
        };
        let n = m.entry(ip).or_insert(0);
        if *n >= st.cfg.max_ws_per_ip {
            return (
                StatusCode::TOO_MANY_REQUESTS,
                "too many WebSocket connections from this address\n",
            )
                .into_response();
        }
        *n += 1;
    }
    let slot = Slot { st: st.clone(), ip };
    let timeout = st.cfg.send_timeout;
    up.max_message_size(MAX_CLIENT_MESSAGE)
        .max_frame_size(MAX_CLIENT_MESSAGE)
        .on_upgrade(move |socket| async move {
            tracing::info!("client {addr} connected to stream {}", hub.id);
            Hub::add(&hub.metrics.clients_ws, 1);
            session(socket, &hub, timeout).await;
            hub.metrics.clients_ws.fetch_sub(1, Ordering::Relaxed);
            drop(slot);
            tracing::info!("client {addr} left stream {}", hub.id);
        })
}

async fn send(socket: &mut WebSocket, msg: Message, timeout: Duration) -> bool {
    matches!(
        tokio::time::timeout(timeout, socket.send(msg)).await,
        Ok(Ok(()))
    )
}

async fn session(mut socket: WebSocket, hub: &Hub, timeout: Duration) {
    if !send(&mut socket, Message::Text(hub.init.clone().into()), timeout).await {
        return;
    }
    Hub::add(&hub.metrics.bytes_sent_ws, hub.init.len() as u64);
    let mut rx: Option<tokio::sync::broadcast::Receiver<Arc<crate::hub::AccessUnit>>> = None;
    let mut want_key = true;
    loop {
        tokio::select! {
            msg = socket.recv() => match msg {
                Some(Ok(Message::Text(t))) => match serde_json::from_str::<ClientMessage>(&t) {
                    Ok(ClientMessage::Subscribe { channel }) if channel == "lowlatency" => {
                        if rx.is_none() {
                            let (r, cfg) = hub.subscribe();
                            rx = Some(r);
                            want_key = true;
                            Hub::add(&hub.metrics.clients_lowlatency, 1);
                            if let Some(c) = cfg {
                                let mut b = au_header(c.flags, c.index, c.capture_us).to_vec();
                                b.extend_from_slice(&c.data);
                                if !send(&mut socket, Message::Binary(b.into()), timeout).await { break; }
                            }
                        }
                    }
                    Ok(ClientMessage::Unsubscribe) => {
                        if rx.take().is_some() {
                            hub.metrics.clients_lowlatency.fetch_sub(1, Ordering::Relaxed);
                        }
                    }
                    _ => {
                        let e = serde_json::json!({"type": "error", "message": "expected {\"type\":\"subscribe\",\"channel\":\"lowlatency\"} or {\"type\":\"unsubscribe\"}"});
                        if !send(&mut socket, Message::Text(e.to_string().into()), timeout).await { break; }
                    }
                },
                Some(Ok(Message::Ping(_))) | Some(Ok(Message::Pong(_))) => {}
                Some(Ok(Message::Binary(_))) => {
                    let e = serde_json::json!({"type": "error", "message": "clients send text messages only"});
                    let _ = send(&mut socket, Message::Text(e.to_string().into()), timeout).await;
                    break;
                }
                _ => break,
            },
            au = async { match rx.as_mut() { Some(r) => r.recv().await, None => std::future::pending().await } } => match au {
                Ok(au) => {
                    if want_key && au.flags & crate::protocol::FLAG_KEY == 0 {
                        continue;
                    }
                    want_key = false;
                    let mut b = au_header(au.flags, au.index, au.capture_us).to_vec();
                    b.extend_from_slice(&au.data);
                    let n = b.len() as u64;
                    if !send(&mut socket, Message::Binary(b.into()), timeout).await { break; }
                    Hub::add(&hub.metrics.bytes_sent_ws, n);
                }
                Err(RecvError::Lagged(n)) => {
                    Hub::add(&hub.metrics.units_dropped_clients, n);
                    want_key = true;
                    let m = serde_json::json!({"type": "dropped", "frames": n});
                    if !send(&mut socket, Message::Text(m.to_string().into()), timeout).await { break; }
                }
                Err(RecvError::Closed) => break,
            },
        }
    }
    if rx.is_some() {
        hub.metrics
            .clients_lowlatency
            .fetch_sub(1, Ordering::Relaxed);
    }
}

/// Serve until SIGINT/SIGTERM. `on_ready` receives the bound address.
pub async fn serve(
    listen: &str,
    hubs: Vec<Arc<Hub>>,
    cfg: ServerConfig,
    on_ready: impl FnOnce(SocketAddr),
) -> Result<(), StreamError> {
    let listener = tokio::net::TcpListener::bind(listen)
        .await
        .map_err(|source| StreamError::Listen {
            addr: listen.to_string(),
            source,
        })?;
    let addr = listener.local_addr().map_err(StreamError::Server)?;
    on_ready(addr);
    serve_on(listener, hubs, cfg, shutdown_signal()).await
}

/// Serve on a bound listener until `shutdown` completes (then stop accepting, and finish
/// open HTTP requests; upgraded WebSocket sessions end when the streams stop).
pub async fn serve_on(
    listener: tokio::net::TcpListener,
    hubs: Vec<Arc<Hub>>,
    cfg: ServerConfig,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<(), StreamError> {
    use axum::serve::ListenerExt;
    let send_buffer = cfg.send_buffer;
    let listener = listener.tap_io(move |tcp| {
        if let Some(n) = send_buffer {
            if let Err(e) = socket2::SockRef::from(&*tcp).set_send_buffer_size(n) {
                tracing::warn!("cannot set the send buffer of a connection: {e}");
            }
        }
    });
    axum::serve(
        listener,
        router(hubs, cfg).into_make_service_with_connect_info::<SocketAddr>(),
    )
    .with_graceful_shutdown(shutdown)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_buckets_limit_each_address_and_stay_bounded() {
        let mut b = HashMap::new();
        let t0 = Instant::now();
        let a = IpAddr::from([10, 0, 0, 1]);
        // a burst of 3, then refused until a token refills (1 per second)
        for _ in 0..3 {
            assert!(take_token(&mut b, a, t0, 1.0, 3.0));
        }
        assert!(!take_token(&mut b, a, t0, 1.0, 3.0));
        assert!(take_token(
            &mut b,
            a,
            t0 + Duration::from_millis(1000),
            1.0,
            3.0
        ));
        // another address has its own bucket
        assert!(take_token(
            &mut b,
            IpAddr::from([10, 0, 0, 2]),
            t0,
            1.0,
            3.0
        ));
        // many addresses, all still refilling: the map never grows past the bound
        let mut now = t0;
        for i in 0..3 * MAX_TRACKED_ADDRESSES as u32 {
            now += Duration::from_micros(10);
            let ip = IpAddr::from((0x0b00_0000u32 + i).to_be_bytes());
            assert!(
                take_token(&mut b, ip, now, 1.0, 3.0),
                "a new address gets its burst"
            );
            assert!(b.len() <= MAX_TRACKED_ADDRESSES, "{} buckets", b.len());
        }
        // buckets that have refilled are forgotten first (they are the same as new ones)
        let mut i = 0u32;
        while b.len() < MAX_TRACKED_ADDRESSES {
            i += 1;
            take_token(
                &mut b,
                IpAddr::from((0x0c00_0000u32 + i).to_be_bytes()),
                now,
                1.0,
                3.0,
            );
        }
        let later = now + Duration::from_secs(10);
        assert!(take_token(
            &mut b,
            IpAddr::from([13, 0, 0, 1]),
            later,
            1.0,
            3.0
        ));
        assert!(
            b.len() == 1,
            "{} buckets after every old one refilled",
            b.len()
        );
    }
}
