//! The HTTP API (specified in `docs/streaming.md`):
//!
//! * `GET /` — the browser viewer (`web/`, embedded at build time, see [`crate::web`]), or a
//!   placeholder page listing the streams when the Rust build ran without the web bundle;
//! * `GET /app/{file}` — the viewer's content-hashed scripts and styles (no token needed: they
//!   are the same public code for everyone and carry no stream data);
//! * `GET /streams` — JSON list of streams;
//! * `GET /ws/{id}` — WebSocket: init message, then the low-latency channel on request;
//! * `GET /streams/{id}/init.json` — the init message over HTTP (for HLS-only clients);
//! * `GET /hls/{id}/index.m3u8`, `GET /hls/{id}/seg_N.ts` — live HLS (H.264 streams only),
//!   served as a cacheable origin (`hls`: cache headers, validators, ranges, CORS);
//! * `GET /healthz` (503 naming each stream that is down, see [`crate::state`]), `GET /metrics`
//!   (Prometheus text).
//!
//! By concern: `guard` (token, request rate), `routes` (viewer, stream list, health),
//! `metrics`, `hls`, `ws` (WebSocket sessions), [`tls`] (HTTPS and WSS when
//! [`ServerConfig::tls`] is set: docs/tls.md).
//!
//! Limits: WebSocket connections per IP, requests per second per IP (token bucket), client
//! message size; an optional token required on every endpoint (`Authorization: Bearer T` or
//! `?token=T`). Nothing is served from the file system, so no path can escape.

mod guard;
pub use guard::{bad_path, valid_param, MAX_PARAM, MAX_PATH};
mod hls;
// (pure parsers of request heads, public for the fuzz target and tests)
pub use hls::{blocking_params, byte_range};
mod metrics;
mod routes;
pub mod tls;
mod ws;
pub use tls::{self_signed_names, TlsIdentity};

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::middleware;
use axum::routing::get;
use axum::Router;

use crate::hub::Hub;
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
    /// When not empty, a WebSocket upgrade must carry an `Origin` header equal to one of
    /// these (`scheme://host[:port]`, compared without case); others get 403.
    pub allowed_origins: Vec<String>,
    /// Serve HTTPS and WSS with this certificate and key instead of plain HTTP and WS.
    pub tls: Option<TlsIdentity>,
}

impl ServerConfig {
    /// `https` with TLS, else `http`.
    pub fn scheme(&self) -> &'static str {
        if self.tls.is_some() {
            "https"
        } else {
            "http"
        }
    }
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
            allowed_origins: Vec::new(),
            tls: None,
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
        .route("/", get(routes::index))
        .route("/app/{*file}", get(routes::app_file))
        .route("/healthz", get(routes::healthz))
        .route("/metrics", get(metrics::metrics))
        .route("/streams", get(routes::streams))
        .route("/ws/{id}", get(ws::ws))
        .route(
            "/streams/{id}/init.json",
            get(hls::init_json).options(hls::preflight),
        )
        .route("/hls/{id}/{file}", get(hls::hls).options(hls::preflight))
        .route(
            "/hls/{id}/{rendition}/{file}",
            get(hls::hls_rendition).options(hls::preflight),
        )
        .layer(middleware::from_fn_with_state(state.clone(), guard::guard))
        .with_state(state)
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
    if let Some(id) = cfg.tls.clone() {
        // The TLS listener sets the send buffer itself; the no-op tap gives axum the peer
        // address (`ConnectInfo<SocketAddr>`) of a listener of its own kind.
        let tls = tls::TlsListener::new(listener, &id, send_buffer)
            .map_err(StreamError::Server)?
            .tap_io(|_| {});
        return axum::serve(
            tls,
            router(hubs, cfg).into_make_service_with_connect_info::<SocketAddr>(),
        )
        .with_graceful_shutdown(shutdown)
        .await
        .map_err(StreamError::Server);
    }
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
