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

/// One HLS media segment (MPEG-TS, or fMP4 `moof mdat` … after the stream's init segment).
#[derive(Clone, Debug)]
pub struct Segment {
    /// The segmenter's sequence (0, 1, 2 …); the hub lists it under
    /// [`Hub::sequence_base`] + this.
    pub sequence: u64,
    pub duration: f64,
    pub bytes: Arc<Vec<u8>>,
}

/// One part of an fMP4 media segment (Low-Latency HLS `EXT-X-PART`).
#[derive(Clone, Debug)]
pub struct Part {
    /// The segmenter's sequence of its segment (see [`Segment::sequence`]).
    pub segment: u64,
    /// Its index in the segment (0, 1, 2 …).
    pub index: u32,
    pub duration: f64,
    /// It starts with a key frame.
    pub independent: bool,
    pub bytes: Arc<Vec<u8>>,
}

/// A part in the window, under its segment's media sequence number.
#[derive(Clone, Debug)]
pub struct LivePart {
    pub sequence: u64,
    pub index: u32,
    pub duration: f64,
    pub independent: bool,
    pub bytes: Arc<Vec<u8>>,
}

/// How HLS segments are packaged.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HlsFormat {
    /// MPEG-TS segments (`seg_N.ts`; H.264 only).
    Ts,
    /// CMAF: fragmented-MP4 segments (`seg_N.m4s`) after an init segment (`EXT-X-MAP`),
    /// with optional Low-Latency HLS parts (`part_N_K.m4s`).
    Fmp4,
}

impl HlsFormat {
    /// The name on the command line and in the init message: `ts` or `fmp4`.
    pub fn name(self) -> &'static str {
        match self {
            HlsFormat::Ts => "ts",
            HlsFormat::Fmp4 => "fmp4",
        }
    }

    /// A format by [`name`](Self::name).
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "ts" => Some(HlsFormat::Ts),
            "fmp4" => Some(HlsFormat::Fmp4),
            _ => None,
        }
    }
}

/// An fMP4 init segment (`EXT-X-MAP`): its URI, unique across restarts like the segments'.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HlsMap {
    pub uri: String,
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
    /// The init segment it follows (fMP4; `None`: MPEG-TS).
    pub map: Option<Arc<HlsMap>>,
    /// Init segment changes before it (`EXT-X-DISCONTINUITY-SEQUENCE`).
    pub discontinuity: u64,
}

impl LiveSegment {
    /// Its URI: `seg_N.ts` or `seg_N.m4s`.
    pub fn uri(&self) -> String {
        let format = if self.map.is_some() {
            HlsFormat::Fmp4
        } else {
            HlsFormat::Ts
        };
        segment_uri(self.sequence, format)
    }
}

/// A rolling window of segments, the parts of the last few and of the one being built, and
/// the init segment in force.
#[derive(Debug, Default)]
pub struct HlsWindow {
    pub segments: VecDeque<LiveSegment>,
    pub parts: VecDeque<LivePart>,
    pub map: Option<Arc<HlsMap>>,
    /// Init segment changes so far.
    pub discontinuity: u64,
}

/// Segments, besides the one being built, whose parts a Low-Latency playlist lists (and the
/// hub keeps): the last three, over three target durations as RFC 8216bis asks.
pub const PART_SEGMENTS: u64 = 3;

/// The Low-Latency HLS state of a playlist.
#[derive(Clone, Copy, Debug)]
pub struct LowLatency {
    /// `PART-TARGET` (s).
    pub part_target: f64,
}

impl HlsWindow {
    /// The media sequence number of the last complete segment.
    pub fn last_complete(&self) -> Option<u64> {
        self.segments.back().map(|s| s.sequence)
    }

    /// The next part to come: (media sequence, index): the one after the last part of the
    /// segment being built, or the first of the segment after the last complete one.
    pub fn next_part(&self) -> Option<(u64, u32)> {
        let open = self.last_complete()? + 1;
        let k = self
            .parts
            .iter()
            .filter(|p| p.sequence == open)
            .map(|p| p.index + 1)
            .max()
            .unwrap_or(0);
        Some((open, k))
    }

    /// Whether the window holds what a blocking playlist request waits for
    /// (`_HLS_msn=msn`, `_HLS_part=part`): part `part` of segment `msn` (or a later one), or
    /// without `part` the complete segment `msn`.
    pub fn holds(&self, msn: u64, part: Option<u32>) -> bool {
        let Some(last) = self.last_complete() else {
            return false;
        };
        match part {
            None => msn <= last,
            Some(p) if msn <= last => {
                // a part index past a complete segment's last part asks for part 0 of the
                // next segment (RFC 8216bis 6.2.5.2)
                let parts = self.parts.iter().filter(|q| q.sequence == msn).count() as u32;
                parts == 0 || p < parts || self.holds(msn + 1, Some(0))
            }
            Some(p) => self
                .next_part()
                .is_some_and(|(m, k)| m > msn || (m == msn && k > p)),
        }
    }

    /// Part `index` of segment `sequence`, if in the window.
    pub fn part(&self, sequence: u64, index: u32) -> Option<LivePart> {
        self.parts
            .iter()
            .find(|p| p.sequence == sequence && p.index == index)
            .cloned()
    }
}

/// One rendition of an adaptive HLS ladder (`serve --ladder`, `--rendition`): a complete 3D
/// stream at its own rate, listed by the master playlist (docs/streaming.md, "Adaptive ladder").
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rendition {
    /// Its name (`[a-z0-9_-]`, 1–16 characters): the folder of its playlist,
    /// `/hls/{id}/{name}/index.m3u8`, except for the stream's own first rendition, whose
    /// playlist is `/hls/{id}/index.m3u8`.
    pub name: String,
    /// RFC 6381 codec string (`CODECS`).
    pub codecs: String,
    /// The video's picture size (`RESOLUTION`; the layout's image, not the camera's).
    pub video_width: usize,
    pub video_height: usize,
}

impl Rendition {
    /// Whether `name` can name a rendition: 1–16 of `a-z`, `0-9`, `_`, `-` (so never a file
    /// name of the stream's HLS folder, which all have a dot).
    pub fn valid_name(name: &str) -> bool {
        (1..=16).contains(&name.len())
            && name
                .bytes()
                .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
    }
}

/// The bit rates of the segments in a window: (peak, average) bits per second (`BANDWIDTH`,
/// `AVERAGE-BANDWIDTH`): the largest segment rate and all bytes over all durations.
pub fn window_bandwidth<'a>(segments: impl Iterator<Item = &'a LiveSegment>) -> Option<(u64, u64)> {
    let (mut peak, mut bits, mut secs) = (0f64, 0f64, 0f64);
    for s in segments.filter(|s| s.duration > 0.0) {
        let b = s.bytes.len() as f64 * 8.0;
        peak = peak.max(b / s.duration);
        bits += b;
        secs += s.duration;
    }
    (secs > 0.0).then(|| (peak.ceil() as u64, (bits / secs).ceil() as u64))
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
    /// Low-Latency HLS parts that entered the window, part requests, and blocking playlist
    /// or part requests that waited.
    pub hls_parts: AtomicU64,
    pub hls_part_requests: AtomicU64,
    pub hls_blocking_requests: AtomicU64,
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
    /// How HLS segments are packaged (`None`: no HLS).
    pub hls_format: Option<HlsFormat>,
    /// Low-Latency HLS parts (fMP4 only), when on.
    pub low_latency: Option<LowLatency>,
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
    /// Bumped at every new part, segment or init segment: blocking playlist and part requests
    /// wait on it.
    progress: tokio::sync::watch::Sender<u64>,
    /// This hub's rendition, when the stream has a ladder.
    pub rendition: Option<Rendition>,
    /// The stream's other renditions (HLS only, same frames, same sequence numbers), when it
    /// has a ladder; this hub is the first.
    pub renditions: Vec<Arc<Hub>>,
}

/// Segments a publisher may have pending before it loses the oldest (see
/// [`Hub::subscribe_segments`]).
pub const SEGMENT_QUEUE: usize = 8;

/// A live media playlist of `segments` (oldest first; none: an empty playlist): target
/// duration the longest segment rounded up, `EXT-X-PROGRAM-DATE-TIME` on every segment,
/// segment URIs `seg_N.ts` (version 3) or, after their init segment (`EXT-X-MAP`, version 7),
/// `seg_N.m4s`; a change of init segment is an `EXT-X-DISCONTINUITY`.
pub fn render_playlist<'a>(segments: impl Iterator<Item = &'a LiveSegment> + Clone) -> String {
    render(segments, None)
}

/// The playlist of a window: [`render_playlist`], and with `ll` the Low-Latency HLS tags
/// (version 9): `EXT-X-SERVER-CONTROL` (blocking reload, `PART-HOLD-BACK` three part
/// targets), `EXT-X-PART-INF`, the parts of the last [`PART_SEGMENTS`] segments and of the
/// one being built, and an `EXT-X-PRELOAD-HINT` for the next part.
pub fn render_window(w: &HlsWindow, ll: Option<LowLatency>) -> String {
    render(w.segments.iter(), ll.map(|l| (l, w)))
}

fn render<'a>(
    segments: impl Iterator<Item = &'a LiveSegment> + Clone,
    ll: Option<(LowLatency, &HlsWindow)>,
) -> String {
    let target = segments
        .clone()
        .map(|s| s.duration)
        .fold(1.0f64, f64::max)
        .ceil() as u64;
    let first = segments.clone().next();
    let fmp4 = first.is_some_and(|s| s.map.is_some());
    let version = match (ll.is_some(), fmp4) {
        (true, _) => 9,
        (false, true) => 7,
        (false, false) => 3,
    };
    let mut s = format!("#EXTM3U\n#EXT-X-VERSION:{version}\n#EXT-X-TARGETDURATION:{target}\n");
    if let Some((l, _)) = ll {
        s.push_str(&format!(
            "#EXT-X-SERVER-CONTROL:CAN-BLOCK-RELOAD=YES,PART-HOLD-BACK={:.3}\n\
             #EXT-X-PART-INF:PART-TARGET={:.3}\n",
            3.0 * l.part_target,
            l.part_target
        ));
    }
    s.push_str(&format!(
        "#EXT-X-MEDIA-SEQUENCE:{}\n",
        first.map_or(0, |f| f.sequence)
    ));
    if let Some(d) = first.map(|f| f.discontinuity).filter(|&d| d > 0) {
        s.push_str(&format!("#EXT-X-DISCONTINUITY-SEQUENCE:{d}\n"));
    }
    s.push_str("#EXT-X-INDEPENDENT-SEGMENTS\n");
    let parts_from = ll
        .and_then(|(_, w)| w.last_complete())
        .map_or(u64::MAX, |l| l.saturating_sub(PART_SEGMENTS - 1));
    let write_parts = |s: &mut String, seq: u64| {
        if let Some((_, w)) = ll {
            for p in w.parts.iter().filter(|p| p.sequence == seq) {
                s.push_str(&format!(
                    "#EXT-X-PART:DURATION={:.5},URI=\"{}\"{}\n",
                    p.duration,
                    part_uri(p.sequence, p.index),
                    if p.independent {
                        ",INDEPENDENT=YES"
                    } else {
                        ""
                    }
                ));
            }
        }
    };
    let mut map: Option<&HlsMap> = None;
    for seg in segments {
        if let Some(m) = seg.map.as_deref() {
            if map.is_some_and(|old| old != m) {
                s.push_str("#EXT-X-DISCONTINUITY\n");
            }
            if map != Some(m) {
                s.push_str(&format!("#EXT-X-MAP:URI=\"{}\"\n", m.uri));
            }
            map = Some(m);
        }
        s.push_str(&format!(
            "#EXT-X-PROGRAM-DATE-TIME:{}\n",
            rfc3339_ms(seg.start_ms)
        ));
        if seg.sequence >= parts_from {
            write_parts(&mut s, seg.sequence);
        }
        s.push_str(&format!("#EXTINF:{:.3},\n{}\n", seg.duration, seg.uri()));
    }
    if let Some((_, w)) = ll {
        if let Some((open, k)) = w.next_part() {
            if let Some(m) = w
                .map
                .as_deref()
                .filter(|m| map.is_some_and(|old| old != *m))
            {
                s.push_str(&format!(
                    "#EXT-X-DISCONTINUITY\n#EXT-X-MAP:URI=\"{}\"\n",
                    m.uri
                ));
            }
            write_parts(&mut s, open);
            s.push_str(&format!(
                "#EXT-X-PRELOAD-HINT:TYPE=PART,URI=\"{}\"\n",
                part_uri(open, k)
            ));
        }
    }
    s
}

/// The URI (file name) of segment `sequence`: `seg_N.ts` or `seg_N.m4s`.
pub fn segment_uri(sequence: u64, format: HlsFormat) -> String {
    match format {
        HlsFormat::Ts => format!("seg_{sequence}.ts"),
        HlsFormat::Fmp4 => format!("seg_{sequence}.m4s"),
    }
}

/// The URI of part `index` of segment `sequence`: `part_N_K.m4s`.
pub fn part_uri(sequence: u64, index: u32) -> String {
    format!("part_{sequence}_{index}.m4s")
}

/// A segment, part or init-segment file name parsed back.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HlsFile {
    Segment(u64, HlsFormat),
    Part(u64, u32),
    Map(u64),
}

impl HlsFile {
    /// `seg_N.ts`, `seg_N.m4s`, `part_N_K.m4s`, `init_N.mp4`; anything else: `None`.
    pub fn parse(name: &str) -> Option<Self> {
        let num = |t: &str| t.parse::<u64>().ok().filter(|_| !t.starts_with('+'));
        if let Some(n) = name.strip_prefix("seg_") {
            if let Some(n) = n.strip_suffix(".ts") {
                return num(n).map(|n| HlsFile::Segment(n, HlsFormat::Ts));
            }
            return num(n.strip_suffix(".m4s")?).map(|n| HlsFile::Segment(n, HlsFormat::Fmp4));
        }
        if let Some(n) = name.strip_prefix("part_") {
            let (a, b) = n.strip_suffix(".m4s")?.split_once('_')?;
            let k = num(b).and_then(|k| u32::try_from(k).ok())?;
            return num(a).map(|a| HlsFile::Part(a, k));
        }
        num(name.strip_prefix("init_")?.strip_suffix(".mp4")?).map(HlsFile::Map)
    }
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
        hls: Option<HlsFormat>,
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
            hls_enabled: hls.is_some(),
            hls_format: hls,
            low_latency: None,
            metrics: Metrics::default(),
            health: crate::state::Health::new(),
            tx,
            config: Mutex::new(None),
            hls: Mutex::new(HlsWindow::default()),
            hls_window: hls_window.max(2),
            started: SystemTime::now(),
            segments_tx: broadcast::channel(SEGMENT_QUEUE).0,
            progress: tokio::sync::watch::channel(0).0,
            sequence_base: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_secs() * 10),
            rendition: None,
            renditions: Vec::new(),
        }
    }

    /// The rendition named `name` among this stream's other renditions.
    pub fn rendition_hub(&self, name: &str) -> Option<Arc<Hub>> {
        self.renditions
            .iter()
            .find(|r| r.rendition.as_ref().is_some_and(|x| x.name == name))
            .cloned()
    }

    /// The target duration (s) of the live playlist: the longest segment in the window
    /// rounded up, at least 1; `None` before the first segment.
    pub fn target_duration(&self) -> Option<u64> {
        let w = self.hls.lock().ok()?;
        w.segments.back()?;
        Some(
            w.segments
                .iter()
                .map(|s| s.duration)
                .fold(1.0f64, f64::max)
                .ceil() as u64,
        )
    }

    /// The bit rates of the segments in the window: see [`window_bandwidth`].
    pub fn bandwidth(&self) -> Option<(u64, u64)> {
        window_bandwidth(self.hls.lock().ok()?.segments.iter())
    }

    /// The master playlist of a stream with a ladder: one `EXT-X-STREAM-INF` per rendition,
    /// this hub's first (`index.m3u8`), then the others (`NAME/index.m3u8`), with
    /// `BANDWIDTH` and `AVERAGE-BANDWIDTH` measured from each one's window; `None` without a
    /// ladder or until every rendition has a segment.
    pub fn master_playlist(&self) -> Option<String> {
        let r = self.rendition.as_ref()?;
        let mut rows = vec![(r, self.bandwidth()?, "index.m3u8".to_string())];
        for h in &self.renditions {
            let r = h.rendition.as_ref()?;
            rows.push((r, h.bandwidth()?, format!("{}/index.m3u8", r.name)));
        }
        let version = match (self.low_latency.is_some(), self.hls_format) {
            (true, _) => 9,
            (false, Some(HlsFormat::Fmp4)) => 7,
            _ => 3,
        };
        let mut s = format!("#EXTM3U\n#EXT-X-VERSION:{version}\n#EXT-X-INDEPENDENT-SEGMENTS\n");
        for (r, (peak, avg), uri) in rows {
            s.push_str(&format!(
                "#EXT-X-STREAM-INF:BANDWIDTH={peak},AVERAGE-BANDWIDTH={avg},CODECS=\"{}\",\
                 RESOLUTION={}x{},FRAME-RATE={:.3},NAME=\"{}\",STABLE-VARIANT-ID=\"{}\"\n{uri}\n",
                r.codecs, r.video_width, r.video_height, self.fps, r.name, r.name
            ));
        }
        Some(s)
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

    /// Make `bytes` the init segment (`EXT-X-MAP`) of the fMP4 segments pushed from now on,
    /// named after the first of them (`init_N.mp4`, unique across restarts like them); a
    /// change after the first is an `EXT-X-DISCONTINUITY` in the playlist.
    pub fn set_map(&self, bytes: Vec<u8>, first_segment: u64) {
        let map = Arc::new(HlsMap {
            uri: format!("init_{}.mp4", self.sequence_base + first_segment),
            bytes: Arc::new(bytes),
        });
        if let Ok(mut w) = self.hls.lock() {
            if w.map.as_ref().is_some_and(|m| m.bytes != map.bytes) {
                w.discontinuity += 1;
            }
            w.map = Some(map);
        }
        self.progress.send_modify(|v| *v += 1);
    }

    /// The init segment `init_N.mp4` if it is the one in force or one a listed segment
    /// follows.
    pub fn map(&self, n: u64) -> Option<Arc<HlsMap>> {
        let uri = format!("init_{n}.mp4");
        let w = self.hls.lock().ok()?;
        w.map
            .iter()
            .chain(w.segments.iter().filter_map(|s| s.map.as_ref()))
            .find(|m| m.uri == uri)
            .cloned()
    }

    /// Add a part of the segment being built (Low-Latency HLS).
    pub fn push_part(&self, p: Part) {
        self.push_hls(vec![p], Vec::new());
    }

    /// Add a finished segment; the oldest leaves the window (with its parts).
    pub fn push_segment(&self, seg: Segment) {
        self.push_hls(Vec::new(), vec![seg]);
    }

    /// Add parts, then the segments they complete, in one step: no playlist sees the last
    /// part of a segment without the segment (its preload hint would name a part past the
    /// segment's end, which never comes).
    pub fn push_hls(&self, parts: Vec<Part>, segments: Vec<Segment>) {
        let (n_parts, n_segments) = (parts.len() as u64, segments.len() as u64);
        if n_parts + n_segments == 0 {
            return;
        }
        let mut live = Vec::with_capacity(segments.len());
        if let Ok(mut w) = self.hls.lock() {
            for p in parts {
                w.parts.push_back(LivePart {
                    sequence: self.sequence_base + p.segment,
                    index: p.index,
                    duration: p.duration,
                    independent: p.independent,
                    bytes: p.bytes,
                });
            }
            for seg in segments {
                live.push(self.add_segment(&mut w, seg));
            }
        }
        for l in live {
            let _ = self.segments_tx.send(l);
        }
        Hub::add(&self.metrics.hls_parts, n_parts);
        Hub::add(&self.metrics.hls_segments, n_segments);
        self.progress.send_modify(|v| *v += 1);
    }

    /// A finished segment into the window `w` (the oldest leaves, with its parts).
    fn add_segment(&self, w: &mut HlsWindow, seg: Segment) -> LiveSegment {
        let completed = SystemTime::now();
        let done_ms = completed
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64);
        let fmp4 = self.hls_format == Some(HlsFormat::Fmp4);
        let live = LiveSegment {
            sequence: self.sequence_base + seg.sequence,
            duration: seg.duration,
            start_ms: done_ms.saturating_sub((seg.duration.max(0.0) * 1e3) as u64),
            bytes: seg.bytes,
            completed,
            map: if fmp4 { w.map.clone() } else { None },
            discontinuity: w.discontinuity,
        };
        w.segments.push_back(live.clone());
        while w.segments.len() > self.hls_window {
            w.segments.pop_front();
        }
        let keep_from = w
            .last_complete()
            .map_or(0, |l| l.saturating_sub(PART_SEGMENTS));
        while w.parts.front().is_some_and(|p| p.sequence < keep_from) {
            w.parts.pop_front();
        }
        live
    }

    /// The live playlist, or `None` before the first segment.
    pub fn playlist(&self) -> Option<String> {
        self.playlist_and_time().map(|p| p.0)
    }

    /// The live playlist (with its Low-Latency tags when on) and the time its last segment
    /// completed (its `Last-Modified`).
    pub fn playlist_and_time(&self) -> Option<(String, SystemTime)> {
        let w = self.hls.lock().ok()?;
        let last = w.segments.back()?;
        Some((render_window(&w, self.low_latency), last.completed))
    }

    /// Whether the window holds part `part` of segment `msn` (or, without `part`, the
    /// complete segment): see [`HlsWindow::holds`].
    pub fn holds(&self, msn: u64, part: Option<u32>) -> bool {
        self.hls.lock().is_ok_and(|w| w.holds(msn, part))
    }

    /// The next part to come (media sequence, index), once a segment is complete.
    pub fn next_part(&self) -> Option<(u64, u32)> {
        self.hls.lock().ok()?.next_part()
    }

    /// Wait until `ready()` holds or `timeout` passes (blocking playlist reloads and preload
    /// hints); true when it holds.
    pub async fn wait_until(
        &self,
        timeout: std::time::Duration,
        ready: impl Fn(&Hub) -> bool,
    ) -> bool {
        let mut rx = self.progress.subscribe();
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if ready(self) {
                return true;
            }
            match tokio::time::timeout_at(deadline, rx.changed()).await {
                Ok(Ok(())) => continue,
                _ => return ready(self),
            }
        }
    }

    /// Part `index` of segment `sequence`, if in the window.
    pub fn live_part(&self, sequence: u64, index: u32) -> Option<LivePart> {
        self.hls.lock().ok()?.part(sequence, index)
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
    fn a_part_index_past_a_segments_end_waits_for_the_next_segments_first_part() {
        let hub = Hub::new(
            "s".into(),
            "{}".into(),
            4,
            4,
            30.0,
            "h264".into(),
            "luma_tiles".into(),
            Some(HlsFormat::Fmp4),
            6,
            4,
        );
        let part = |segment, index| Part {
            segment,
            index,
            duration: 0.2,
            independent: index == 0,
            bytes: Arc::new(vec![1]),
        };
        let seg = |sequence| Segment {
            sequence,
            duration: 1.0,
            bytes: Arc::new(vec![2]),
        };
        // segment 0 with its five parts, in one step: the hint is part 0 of segment 1
        hub.push_hls((0..5).map(|k| part(0, k)).collect(), vec![seg(0)]);
        let b = hub.sequence_base;
        assert_eq!(hub.next_part(), Some((b + 1, 0)));
        assert!(hub.holds(b, Some(4)));
        // part 5 of segment 0 does not exist: it is part 0 of segment 1, not there yet
        assert!(!hub.holds(b, Some(5)));
        assert!(!hub.holds(b + 1, Some(0)));
        hub.push_hls(vec![part(1, 0)], Vec::new());
        assert!(hub.holds(b, Some(5)) && hub.holds(b + 1, Some(0)));
        assert!(!hub.holds(b + 1, Some(1)) && !hub.holds(b + 1, None));
        assert_eq!(hub.metrics.hls_parts.load(Ordering::Relaxed), 6);
        assert_eq!(hub.metrics.hls_segments.load(Ordering::Relaxed), 1);
    }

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
