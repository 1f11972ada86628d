//! Per-stream delivery state: the broadcast ring of access units, the HLS window, the init
//! message and the counters.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use tokio::sync::broadcast;

/// One access unit on its way to clients.
#[derive(Clone, Debug)]
pub struct AccessUnit {
    pub index: u64,
    /// Capture time, µs since the Unix epoch.
    pub capture_us: u64,
    pub flags: u8,
    pub data: Vec<u8>,
}

/// One HLS media segment (MPEG-TS bytes).
#[derive(Clone, Debug)]
pub struct Segment {
    pub sequence: u64,
    pub duration: f64,
    pub bytes: Arc<Vec<u8>>,
}

/// A rolling window of segments.
#[derive(Debug, Default)]
pub struct HlsWindow {
    pub segments: VecDeque<Segment>,
}

/// Counters of one stream (exported by `/metrics`).
#[derive(Debug, Default)]
pub struct Metrics {
    pub frames_captured: AtomicU64,
    pub frames_sensed: AtomicU64,
    pub frames_encoded: AtomicU64,
    pub frames_dropped_capture: AtomicU64,
    pub units_dropped_clients: AtomicU64,
    pub clients_ws: AtomicU64,
    pub clients_lowlatency: AtomicU64,
    pub bytes_sent_ws: AtomicU64,
    pub bytes_sent_hls: AtomicU64,
    pub hls_requests: AtomicU64,
    /// Last per-stage latencies in µs: queue wait, sensing, frame encoding, video encoding.
    pub stage_us: [AtomicU64; 4],
    /// Last capture → published latency in µs.
    pub pipeline_us: AtomicU64,
    /// Times the video encoder failed and was restarted.
    pub encoder_restarts: AtomicU64,
    /// The stream's recording (`--record`), shared with its video stage.
    pub recording: Arc<RecordingStatus>,
}

/// The state of a stream's recording, for `/metrics`.
#[derive(Debug, Default)]
pub struct RecordingStatus {
    /// [`RecordingStatus::NAMES`] index: none, recording, closed (after a write error),
    /// finished.
    pub state: AtomicU64,
    /// Write errors (each one closes the recording at its last good fragment).
    pub errors: AtomicU64,
    /// Complete fragments and frames in the file.
    pub fragments: AtomicU64,
    pub frames: AtomicU64,
}

impl RecordingStatus {
    pub const NAMES: [&'static str; 4] = ["none", "recording", "closed", "finished"];
    pub const NONE: u64 = 0;
    pub const RECORDING: u64 = 1;
    pub const CLOSED: u64 = 2;
    pub const FINISHED: u64 = 3;

    /// The state's name.
    pub fn state_name(&self) -> &'static str {
        Self::NAMES
            .get(self.state.load(Ordering::Relaxed) as usize)
            .copied()
            .unwrap_or("none")
    }
}

/// Names of [`Metrics::stage_us`].
pub const STAGES: [&str; 4] = ["queue", "sensing", "frame_encoding", "video_encoding"];

/// The delivery side of one stream.
#[derive(Debug)]
pub struct Hub {
    pub id: String,
    /// The init message (JSON text).
    pub init: String,
    pub width: usize,
    pub height: usize,
    pub fps: f64,
    pub codec: String,
    pub layout: String,
    pub hls_enabled: bool,
    pub metrics: Metrics,
    /// Live, stalled or down (see [`crate::state`]).
    pub health: crate::state::Health,
    tx: broadcast::Sender<Arc<AccessUnit>>,
    config: Mutex<Option<Arc<AccessUnit>>>,
    hls: Mutex<HlsWindow>,
    hls_window: usize,
}

/// Units a client may fall behind before it loses some (the default of
/// `StreamConfig::client_ring`).
pub const CLIENT_RING: usize = 90;

impl Hub {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        id: String,
        init: String,
        width: usize,
        height: usize,
        fps: f64,
        codec: String,
        layout: String,
        hls_enabled: bool,
        hls_window: usize,
        client_ring: usize,
    ) -> Self {
        let (tx, _) = broadcast::channel(client_ring.clamp(2, 4096));
        Self {
            id,
            init,
            width,
            height,
            fps,
            codec,
            layout,
            hls_enabled,
            metrics: Metrics::default(),
            health: crate::state::Health::new(),
            tx,
            config: Mutex::new(None),
            hls: Mutex::new(HlsWindow::default()),
            hls_window: hls_window.max(2),
        }
    }

    /// Publish a unit to every low-latency subscriber (never blocks).
    pub fn publish(&self, au: AccessUnit) {
        let au = Arc::new(au);
        if au.flags & crate::protocol::FLAG_CONFIG != 0 {
            if let Ok(mut c) = self.config.lock() {
                *c = Some(au.clone());
            }
        }
        let _ = self.tx.send(au);
    }

    /// A new subscription and the last parameter-set unit, if any.
    pub fn subscribe(
        &self,
    ) -> (
        broadcast::Receiver<Arc<AccessUnit>>,
        Option<Arc<AccessUnit>>,
    ) {
        let cfg = self.config.lock().ok().and_then(|c| c.clone());
        (self.tx.subscribe(), cfg)
    }

    /// Add a finished segment; the oldest leaves the window.
    pub fn push_segment(&self, seg: Segment) {
        if let Ok(mut w) = self.hls.lock() {
            w.segments.push_back(seg);
            while w.segments.len() > self.hls_window {
                w.segments.pop_front();
            }
        }
    }

    /// The live playlist, or `None` before the first segment.
    pub fn playlist(&self) -> Option<String> {
        let w = self.hls.lock().ok()?;
        let first = w.segments.front()?;
        let target = w
            .segments
            .iter()
            .map(|s| s.duration)
            .fold(1.0f64, f64::max)
            .ceil() as u64;
        let mut s = format!(
            "#EXTM3U\n#EXT-X-VERSION:3\n#EXT-X-TARGETDURATION:{target}\n#EXT-X-MEDIA-SEQUENCE:{}\n",
            first.sequence
        );
        for seg in &w.segments {
            s.push_str(&format!(
                "#EXTINF:{:.3},\nseg_{}.ts\n",
                seg.duration, seg.sequence
            ));
        }
        Some(s)
    }

    /// Segment `sequence`, if still in the window.
    pub fn segment(&self, sequence: u64) -> Option<Arc<Vec<u8>>> {
        let w = self.hls.lock().ok()?;
        w.segments
            .iter()
            .find(|s| s.sequence == sequence)
            .map(|s| s.bytes.clone())
    }

    /// Counter helper.
    pub fn add(counter: &AtomicU64, v: u64) {
        counter.fetch_add(v, Ordering::Relaxed);
    }
}
