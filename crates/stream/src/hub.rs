//! Per-stream delivery state: the broadcast ring of access units, the HLS window, the init
//! message and the counters.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{SystemTime, UNIX_EPOCH};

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
    /// The segmenter's sequence (0, 1, 2 …); the hub lists it under
    /// [`Hub::sequence_base`] + this.
    pub sequence: u64,
    pub duration: f64,
    pub bytes: Arc<Vec<u8>>,
}

/// A segment in the window: the bytes, and when it was completed.
#[derive(Clone, Debug)]
pub struct LiveSegment {
    /// Media sequence number (unique across restarts, see [`Hub::sequence_base`]).
    pub sequence: u64,
    pub duration: f64,
    pub bytes: Arc<Vec<u8>>,
    /// When the hub received it (its `Last-Modified`).
    pub completed: SystemTime,
    /// Wall-clock time of its first frame: `completed` − its duration
    /// (`EXT-X-PROGRAM-DATE-TIME`), ms since the Unix epoch.
    pub start_ms: u64,
}

/// A rolling window of segments.
#[derive(Debug, Default)]
pub struct HlsWindow {
    pub segments: VecDeque<LiveSegment>,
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
    /// HLS requests by kind: playlist, segment, init message (`/streams/{id}/init.json`).
    pub hls_playlist_requests: AtomicU64,
    pub hls_segment_requests: AtomicU64,
    pub init_requests: AtomicU64,
    /// Segments that entered the HLS window.
    pub hls_segments: AtomicU64,
    /// The stream's HLS publishers (`--hls-dir`, `--hls-push`).
    pub publishers: Mutex<Vec<Arc<crate::publish::PublishStats>>>,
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
    /// Added to the segmenter's sequence numbers: ten times the Unix time (s) at which the hub
    /// was made, so that a restarted server never reuses a segment URI (segments are served
    /// `immutable`: a cache holding the last run's `seg_5.ts` must never be asked for a new
    /// one under that name). Unique as long as segments average more than 0.1 s.
    pub sequence_base: u64,
    /// When the hub was made (the init message's `Last-Modified`).
    pub started: SystemTime,
    segments_tx: broadcast::Sender<LiveSegment>,
}

/// Segments a publisher may have pending before it loses the oldest (see
/// [`Hub::subscribe_segments`]).
pub const SEGMENT_QUEUE: usize = 8;

/// A live media playlist of `segments` (oldest first; none: an empty playlist): version 3,
/// target duration the longest segment rounded up, `EXT-X-PROGRAM-DATE-TIME` on every
/// segment, segment URIs `seg_N.ts`.
pub fn render_playlist<'a>(segments: impl Iterator<Item = &'a LiveSegment> + Clone) -> String {
    let target = segments
        .clone()
        .map(|s| s.duration)
        .fold(1.0f64, f64::max)
        .ceil() as u64;
    let first = segments.clone().next().map_or(0, |s| s.sequence);
    let mut s = format!(
        "#EXTM3U\n#EXT-X-VERSION:3\n#EXT-X-TARGETDURATION:{target}\n#EXT-X-MEDIA-SEQUENCE:{first}\n#EXT-X-INDEPENDENT-SEGMENTS\n"
    );
    for seg in segments {
        s.push_str(&format!(
            "#EXT-X-PROGRAM-DATE-TIME:{}\n#EXTINF:{:.3},\n{}\n",
            rfc3339_ms(seg.start_ms),
            seg.duration,
            segment_uri(seg.sequence)
        ));
    }
    s
}

/// The URI (file name) of segment `sequence`: `seg_N.ts`.
pub fn segment_uri(sequence: u64) -> String {
    format!("seg_{sequence}.ts")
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
            started: SystemTime::now(),
            segments_tx: broadcast::channel(SEGMENT_QUEUE).0,
            sequence_base: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_secs() * 10),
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
        let completed = SystemTime::now();
        let done_ms = completed
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64);
        let live = LiveSegment {
            sequence: self.sequence_base + seg.sequence,
            duration: seg.duration,
            start_ms: done_ms.saturating_sub((seg.duration.max(0.0) * 1e3) as u64),
            bytes: seg.bytes,
            completed,
        };
        let _ = self.segments_tx.send(live.clone());
        if let Ok(mut w) = self.hls.lock() {
            w.segments.push_back(live);
            while w.segments.len() > self.hls_window {
                w.segments.pop_front();
            }
        }
        Self::add(&self.metrics.hls_segments, 1);
    }

    /// The live playlist, or `None` before the first segment.
    pub fn playlist(&self) -> Option<String> {
        self.playlist_and_time().map(|p| p.0)
    }

    /// The live playlist and the time its last segment completed (its `Last-Modified`).
    pub fn playlist_and_time(&self) -> Option<(String, SystemTime)> {
        let w = self.hls.lock().ok()?;
        let last = w.segments.back()?;
        Some((render_playlist(w.segments.iter()), last.completed))
    }

    /// Segments as they enter the window (for publishers: `--hls-dir`, `--hls-push`). The
    /// channel is bounded ([`SEGMENT_QUEUE`]) and never blocks the stream: a receiver that
    /// falls behind loses the oldest segments it has not taken (`Lagged`).
    pub fn subscribe_segments(&self) -> broadcast::Receiver<LiveSegment> {
        self.segments_tx.subscribe()
    }

    /// Segment `sequence` (a media sequence number as the playlist lists it), if still in the
    /// window.
    pub fn segment(&self, sequence: u64) -> Option<Arc<Vec<u8>>> {
        self.live_segment(sequence).map(|s| s.bytes)
    }

    /// Segment `sequence` with its times, if still in the window.
    pub fn live_segment(&self, sequence: u64) -> Option<LiveSegment> {
        let w = self.hls.lock().ok()?;
        w.segments.iter().find(|s| s.sequence == sequence).cloned()
    }

    /// Counter helper.
    pub fn add(counter: &AtomicU64, v: u64) {
        counter.fetch_add(v, Ordering::Relaxed);
    }
}

/// Year, month, day of `days` since 1970-01-01.
fn civil(days: i64) -> (i64, i64, i64) {
    // civil-from-days (Howard Hinnant's algorithm)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

/// `ms` since the Unix epoch as RFC 3339 UTC with milliseconds (`2026-12-24T13:22:49.123Z`).
pub fn rfc3339_ms(ms: u64) -> String {
    let secs = ms / 1000;
    let rem = secs % 86_400;
    let (y, m, d) = civil((secs / 86_400) as i64);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:03}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60,
        ms % 1000
    )
}

/// An HTTP date (RFC 9110 IMF-fixdate: `Thu, 24 Dec 2026 13:22:49 GMT`).
pub fn http_date(t: SystemTime) -> String {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (y, m, d) = civil(days);
    const WD: [&str; 7] = ["Thu", "Fri", "Sat", "Sun", "Mon", "Tue", "Wed"];
    const MON: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    format!(
        "{}, {d:02} {} {y:04} {:02}:{:02}:{:02} GMT",
        WD[days.rem_euclid(7) as usize],
        MON[(m - 1).clamp(0, 11) as usize],
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn http_dates_match_known_instants() {
        let t = |s| UNIX_EPOCH + std::time::Duration::from_secs(s);
        assert_eq!(http_date(t(0)), "Thu, 01 Jan 1970 00:00:00 GMT");
        // RFC 9110's own example
        assert_eq!(http_date(t(784_111_777)), "Sun, 06 Nov 1994 08:49:37 GMT");
    }

    #[test]
    fn rfc3339_dates_match_known_instants() {
        assert_eq!(rfc3339_ms(0), "1970-01-01T00:00:00.000Z");
        // 2000-02-29 (a leap day in a century leap year) 12:34:56.789
        assert_eq!(rfc3339_ms(951_827_696_789), "2000-02-29T12:34:56.789Z");
        assert_eq!(rfc3339_ms(1_798_118_569_001), "2026-12-24T13:22:49.001Z");
    }
}
