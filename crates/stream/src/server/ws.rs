//! `/ws/{id}`: the init message, then the low-latency channel on request (see
//! [`crate::protocol`]); a per-address connection limit.

use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, Path, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use tokio::sync::broadcast::error::RecvError;

use super::Shared;
use crate::hub::Hub;
use crate::protocol::{au_header, ClientMessage, ServerMessage, MAX_CLIENT_MESSAGE};
use crate::state::StreamState;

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

pub(super) async fn ws(
    State(st): State<Shared>,
    Path(id): Path<String>,
    ConnectInfo(addr): ConnectInfo<SocketAddr>,
    headers: HeaderMap,
    up: WebSocketUpgrade,
) -> Response {
    if !super::valid_param(&id) {
        return (StatusCode::BAD_REQUEST, "not a stream id\n").into_response();
    }
    if !st.cfg.allowed_origins.is_empty() {
        let origin = headers
            .get(axum::http::header::ORIGIN)
            .and_then(|v| v.to_str().ok())
            .map(|o| o.trim_end_matches('/'));
        let ok = origin.is_some_and(|o| {
            st.cfg
                .allowed_origins
                .iter()
                .any(|a| a.trim_end_matches('/').eq_ignore_ascii_case(o))
        });
        if !ok {
            return (
                StatusCode::FORBIDDEN,
                "this Origin may not open a WebSocket here (see --allow-origin)\n",
            )
                .into_response();
        }
    }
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
    // The viewer takes the stream to be live after the init message; it is told of stalls,
    // recoveries and failures, as they happen.
    let mut states = hub.health.watch();
    let mut shown = "live";
    let mut watching = true;
    let now = states.borrow_and_update().clone();
    if let Some(m) = state_message(&now, &mut shown) {
        if !send(&mut socket, Message::Text(m.to_json().into()), timeout).await {
            return;
        }
    }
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
                        let e = ServerMessage::Error { message: r#"expected {"type":"subscribe","channel":"lowlatency"} or {"type":"unsubscribe"}"#.into() };
                        if !send(&mut socket, Message::Text(e.to_json().into()), timeout).await { break; }
                    }
                },
                Some(Ok(Message::Ping(_))) | Some(Ok(Message::Pong(_))) => {}
                Some(Ok(Message::Binary(_))) => {
                    let e = ServerMessage::Error { message: "clients send text messages only".into() };
                    let _ = send(&mut socket, Message::Text(e.to_json().into()), timeout).await;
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
                    let m = ServerMessage::Dropped { frames: n };
                    if !send(&mut socket, Message::Text(m.to_json().into()), timeout).await { break; }
                }
                Err(RecvError::Closed) => break,
            },
            changed = async { if watching { states.changed().await } else { std::future::pending().await } } => {
                if changed.is_err() {
                    watching = false;
                    continue;
                }
                let now = states.borrow_and_update().clone();
                if let Some(m) = state_message(&now, &mut shown) {
                    if !send(&mut socket, Message::Text(m.to_json().into()), timeout).await { break; }
                }
            }
        }
    }
    if rx.is_some() {
        hub.metrics
            .clients_lowlatency
            .fetch_sub(1, Ordering::Relaxed);
    }
}

/// The `state` message for a viewer that was last shown `shown`, if it needs one: not for
/// `starting` (the init message says nothing else), nor for `live` when it already was.
fn state_message(now: &StreamState, shown: &mut &'static str) -> Option<ServerMessage> {
    if *now == StreamState::Starting || (*now == StreamState::Live && *shown == "live") {
        return None;
    }
    *shown = now.name();
    Some(ServerMessage::State {
        state: now.name().into(),
        reason: now.reason().map(str::to_string),
    })
}
