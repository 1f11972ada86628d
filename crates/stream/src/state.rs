//! The state of a stream as the server reports it (`/healthz`, `/streams`, `/metrics` and a
//! `state` message to WebSocket viewers):
//!
//! * `starting` — no frame captured yet;
//! * `live` — frames flow;
//! * `stalled` — the source reported that no frame comes (with its reason); the stream stays
//!   up and goes back to `live` with the next frame;
//! * `down` — a stage failed or ended (its thread is gone): the reason names the stage and
//!   the error. `down` is final, and the first failure is the one kept (the stages after a
//!   failed one end because it did, and say nothing).

use serde::Serialize;
use tokio::sync::watch;

/// One stream's state.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
#[serde(tag = "state", rename_all = "lowercase")]
pub enum StreamState {
    Starting,
    Live,
    Stalled { reason: String },
    Down { reason: String },
}

impl StreamState {
    /// Every state's name, in the order `/metrics` lists them.
    pub const NAMES: [&'static str; 4] = ["starting", "live", "stalled", "down"];

    /// `starting`, `live`, `stalled` or `down`.
    pub fn name(&self) -> &'static str {
        match self {
            StreamState::Starting => "starting",
            StreamState::Live => "live",
            StreamState::Stalled { .. } => "stalled",
            StreamState::Down { .. } => "down",
        }
    }

    /// Why the stream is stalled or down.
    pub fn reason(&self) -> Option<&str> {
        match self {
            StreamState::Stalled { reason } | StreamState::Down { reason } => Some(reason),
            _ => None,
        }
    }

    /// Whether the stream is down.
    pub fn is_down(&self) -> bool {
        matches!(self, StreamState::Down { .. })
    }
}

/// The shared, watchable state of one stream (held by its [`crate::Hub`]).
#[derive(Debug)]
pub struct Health {
    tx: watch::Sender<StreamState>,
}

impl Default for Health {
    fn default() -> Self {
        Self::new()
    }
}

impl Health {
    /// A stream that has not captured yet.
    pub fn new() -> Self {
        Self {
            tx: watch::Sender::new(StreamState::Starting),
        }
    }

    /// The state now.
    pub fn get(&self) -> StreamState {
        self.tx.borrow().clone()
    }

    /// A receiver that sees every change.
    pub fn watch(&self) -> watch::Receiver<StreamState> {
        self.tx.subscribe()
    }

    /// Frames flow (unless the stream is down).
    pub fn set_live(&self) {
        self.tx.send_if_modified(|s| {
            let change = matches!(s, StreamState::Starting | StreamState::Stalled { .. });
            if change {
                *s = StreamState::Live;
            }
            change
        });
    }

    /// The source says no frame comes, and why (unless the stream is down).
    pub fn set_stalled(&self, reason: &str) {
        self.tx.send_if_modified(|s| {
            let change = match s {
                StreamState::Down { .. } => false,
                StreamState::Stalled { reason: r } => r != reason,
                _ => true,
            };
            if change {
                tracing::warn!("stream stalled: {reason}");
                *s = StreamState::Stalled {
                    reason: reason.to_string(),
                };
            }
            change
        });
    }

    /// Stage `stage` failed (or ended) with `reason`. The first failure is kept.
    pub fn set_down(&self, stage: &str, reason: &str) {
        self.tx.send_if_modified(|s| {
            if s.is_down() {
                return false;
            }
            *s = StreamState::Down {
                reason: format!("{stage} stage: {reason}"),
            };
            true
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stalls_recover_and_the_first_failure_is_final() {
        let h = Health::new();
        let mut rx = h.watch();
        assert_eq!(h.get(), StreamState::Starting);
        h.set_live();
        assert_eq!(h.get().name(), "live");
        h.set_stalled("no trigger");
        assert_eq!(h.get().reason(), Some("no trigger"));
        assert!(rx.has_changed().unwrap_or(false));
        rx.mark_unchanged();
        h.set_stalled("no trigger");
        assert!(
            !rx.has_changed().unwrap_or(true),
            "same stall notified twice"
        );
        h.set_live();
        assert_eq!(h.get(), StreamState::Live);
        h.set_down("sense", "bad image");
        h.set_down("video", "the stage ended");
        h.set_live();
        h.set_stalled("again");
        assert_eq!(
            h.get(),
            StreamState::Down {
                reason: "sense stage: bad image".into()
            }
        );
        let v = serde_json::to_value(h.get()).unwrap_or_default();
        assert_eq!(v["state"], "down");
    }
}
