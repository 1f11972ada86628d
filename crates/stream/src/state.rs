//! The state of a stream as the server reports it (`/healthz`, `/streams`, `/metrics` and a
//! `state` message to WebSocket viewers):
//!
//! * `starting` — no frame captured yet;
//! * `live` — frames flow;
//! * `stalled` — the source reported that no frame comes (with its reason), or it delivered
//!   none for the stream's `stall_after` (checked by the stream's watchdog with
//!   [`Health::stall_if_silent`]: a source that blocks without saying why); the stream stays
//!   up and goes back to `live` with the next frame;
//! * `down` — a stage failed or ended (its thread is gone): the reason names the stage and
//!   the error. `down` is final, and the first failure is the one kept (the stages after a
//!   failed one end because it did, and say nothing).

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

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
    /// When the last frame came: µs after `epoch`, plus one (0: none yet).
    last_frame: AtomicU64,
    epoch: Instant,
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
            last_frame: AtomicU64::new(0),
            epoch: Instant::now(),
        }
    }

    fn since_epoch_us(&self) -> u64 {
        self.epoch.elapsed().as_micros() as u64 + 1
    }

    /// A frame came: remembered for [`Health::stall_if_silent`], and the stream is `live`
    /// (unless it is down).
    pub fn frame(&self) {
        self.last_frame
            .store(self.since_epoch_us(), Ordering::Relaxed);
        self.set_live();
    }

    /// A `live` stream whose last [`Health::frame`] is more than `after` ago becomes
    /// `stalled` ("no frame from the source for … s"); the next frame makes it `live` again.
    /// A stream that is starting (no frame yet), already stalled (the source's own reason is
    /// kept) or down is left as it is. Returns the reason when it stalled the stream.
    pub fn stall_if_silent(&self, after: Duration) -> Option<String> {
        let mut why = None;
        self.tx.send_if_modified(|s| {
            // (read under the state's lock: a frame that comes now either is seen here or
            // makes the stream live again right after)
            let last = self.last_frame.load(Ordering::Relaxed);
            if *s != StreamState::Live || last == 0 {
                return false;
            }
            let idle = Duration::from_micros(self.since_epoch_us().saturating_sub(last));
            if idle <= after {
                return false;
            }
            let reason = format!("no frame from the source for {:.1} s", idle.as_secs_f64());
            *s = StreamState::Stalled {
                reason: reason.clone(),
            };
            why = Some(reason);
            true
        });
        why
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

    #[test]
    fn a_silent_live_stream_stalls_and_the_next_frame_makes_it_live() {
        let h = Health::new();
        // no frame yet: starting, not stalled
        assert_eq!(h.stall_if_silent(Duration::ZERO), None);
        assert_eq!(h.get(), StreamState::Starting);
        h.frame();
        // within the allowance: still live
        assert_eq!(h.stall_if_silent(Duration::from_secs(3600)), None);
        assert_eq!(h.get(), StreamState::Live);
        std::thread::sleep(Duration::from_millis(2));
        let why = h.stall_if_silent(Duration::ZERO);
        assert!(
            why.as_deref()
                .is_some_and(|w| w.starts_with("no frame from the source for")),
            "{why:?}"
        );
        assert_eq!(h.get().name(), "stalled");
        // notified once, not again while stalled
        assert_eq!(h.stall_if_silent(Duration::ZERO), None);
        h.frame();
        assert_eq!(h.get(), StreamState::Live);
        // a stall the source reported keeps its reason
        h.set_stalled("the trigger cable is out");
        std::thread::sleep(Duration::from_millis(2));
        assert_eq!(h.stall_if_silent(Duration::ZERO), None);
        assert_eq!(h.get().reason(), Some("the trigger cable is out"));
        // down is final
        h.set_down("sense", "bad image");
        h.frame();
        assert_eq!(h.stall_if_silent(Duration::ZERO), None);
        assert!(h.get().is_down());
    }
}
