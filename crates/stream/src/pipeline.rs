//! One live stream, built from named stages on their own threads joined by bounded queues:
//!
//! * **capture** — takes frames from a [`CaptureSource`] (a replayed source paced at its frame
//!   rate, or a live rig that paces itself) and hands them on as [`Captured`]; when sensing
//!   falls behind it drops frames (counted) instead of queueing them;
//! * **sense** — absolute phase → 3D → frame encoding, handing on [`Sensed`];
//! * **video** — video encoding → publishing to the stream's [`Hub`].
//!
//! Sensing of one frame overlaps video encoding of the one before. A stage that fails (returns
//! an error, panics, or ends while the stream runs) marks the stream `down` with the stage and
//! the reason ([`crate::state`]); the stages after it end with it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use fringecast_codec::{
    EncodedImage, Encoder, EncoderConfig, FrameHeader, FrameLayout, TextureMode,
};
use fringecast_core::{FringeAxis, PatternSet};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_io::FrameSlices;

use crate::capture::{CaptureEvent, CaptureImages, CaptureSource, Pacer};
use crate::hub::{AccessUnit, HlsFormat, Hub, LowLatency, Part, Rendition, Segment};
use crate::protocol::{InitMessage, FLAG_CONFIG, FLAG_KEY, FLAG_PNG};
use crate::source::{Source, SourceSpec};
use crate::video::{H264Stage, HlsOptions, HlsOutput, PngStage, Unit, VideoStage};
use crate::StreamError;

/// Options of a stream.
#[derive(Clone, Debug)]
pub struct StreamConfig {
    pub layout: FrameLayout,
    /// HLS window (segments kept).
    pub hls_window: usize,
    /// `h264:…` video specification (the codec crate's `VideoSpec`), or `None` for the
    /// lossless PNG-per-frame fallback (no HLS).
    pub video: Option<String>,
    /// Also record the stream as a crash-safe fragmented MP4 carrying its parameters and
    /// calibration (H.264 only), written under this name (docs/recording.md).
    pub record: Option<std::path::PathBuf>,
    /// Tests: record into this sink instead of the file `record` (which then only names
    /// the recording in messages), e.g. one that fails after some bytes.
    pub record_sink: Option<RecordSinkSlot>,
    /// A live stream whose source delivers no frame for this long is `stalled` (the stream
    /// stays up and goes back to `live` with the next frame). `None`: 2 s or ten frame
    /// periods, whichever is longer.
    pub stall_after: Option<std::time::Duration>,
    /// Tests: called with each frame index before video encoding; `true` makes the encoder
    /// fail on that frame (the stream then restarts its encoder).
    pub encoder_fault: Option<FaultHook>,
    /// Units a low-latency client may fall behind before it loses some and is told how many
    /// ([`crate::hub::CLIENT_RING`] by default: 3 s at 30 Hz).
    pub client_ring: usize,
    /// HLS packaging and Low-Latency parts (`serve --hls-format`, `--ll-hls`).
    pub hls: HlsOptions,
    /// An adaptive HLS ladder (`serve --ladder`, `--rendition`): the stream's own video is
    /// the first rendition, named [`MAIN_RENDITION`]; these are the others, encoded from the
    /// same frame images (same layout, codec and pixel format; their own rate), listed with it
    /// by `/hls/{id}/master.m3u8`.
    pub renditions: Vec<RenditionSpec>,
}

/// One more rendition of a ladder: its name and video specification.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RenditionSpec {
    pub name: String,
    pub video: String,
}

impl RenditionSpec {
    /// `NAME=SPEC` (`serve --rendition`).
    pub fn parse(text: &str) -> Result<Self, StreamError> {
        let (name, video) = text.split_once('=').ok_or_else(|| {
            StreamError::Config(format!(
                "--rendition {text:?}: expected NAME=SPEC, e.g. cellular=h264:crf=26:pix=yuv420p"
            ))
        })?;
        let r = Self {
            name: name.to_string(),
            video: video.to_string(),
        };
        r.check_name()?;
        Ok(r)
    }

    fn check_name(&self) -> Result<(), StreamError> {
        if !crate::hub::Rendition::valid_name(&self.name) || self.name == MAIN_RENDITION {
            return Err(StreamError::Config(format!(
                "rendition name {:?}: expected 1 to 16 of a-z, 0-9, _ and -, other than {MAIN_RENDITION:?}",
                self.name
            )));
        }
        Ok(())
    }
}

/// The name of a stream's own video in its ladder (the first rendition).
pub const MAIN_RENDITION: &str = "main";

/// The adaptive HLS ladder of each codec name (`serve --codec NAME --ladder`; without
/// `--codec`, h264's): the one defaults table. Each is whole: its first rendition
/// ([`MAIN_RENDITION`]) becomes the stream's own video (the low-latency channel's), the others
/// are added beside it. The renditions of a ladder share their layout, fine factor, codec and
/// pixel format (one init message serves all; hls.js switches between them without a new one)
/// and differ only in the quantiser: a near-lossless one (`high`), the default, and one for
/// cellular rates. The H.264 ladder uses the dual-pair layout that the rates need, so its main
/// rendition is not `serve`'s default video. The rates and 3D errors are those `eval --ladder`
/// measures (BENCHMARKS.md, "Adaptive ladder").
pub const LADDERS: [(&str, [(&str, &str); 3]); 4] = [
    (
        "h264",
        [
            (MAIN_RENDITION, "h264:crf=30:pix=yuv420p:preset=ultrafast:zerolatency:tune=psnr:layout=luma_tiles_dual:fine=16"),
            ("high", "h264:crf=20:pix=yuv420p:preset=ultrafast:zerolatency:tune=psnr:layout=luma_tiles_dual:fine=16"),
            ("cellular", "h264:crf=38:pix=yuv420p:preset=ultrafast:zerolatency:tune=psnr:layout=luma_tiles_dual:fine=16"),
        ],
    ),
    (
        "hevc",
        [
            (MAIN_RENDITION, "hevc:crf=24:preset=ultrafast:zerolatency:layout=luma_tiles_dual:fine=16"),
            ("high", "hevc:crf=20:preset=ultrafast:zerolatency:layout=luma_tiles_dual:fine=16"),
            ("cellular", "hevc:crf=34:preset=ultrafast:zerolatency:layout=luma_tiles_dual:fine=16"),
        ],
    ),
    (
        "av1",
        [
            (MAIN_RENDITION, "av1:crf=34:preset=10:zerolatency:layout=luma_tiles_dual:fine=16"),
            ("high", "av1:crf=26:preset=10:zerolatency:layout=luma_tiles_dual:fine=16"),
            ("cellular", "av1:crf=44:preset=10:zerolatency:layout=luma_tiles_dual:fine=16"),
        ],
    ),
    (
        "av110",
        [
            (MAIN_RENDITION, "av110:crf=34:preset=10:zerolatency:layout=luma_tiles_dual:fine=16"),
            ("high", "av110:crf=26:preset=10:zerolatency:layout=luma_tiles_dual:fine=16"),
            ("cellular", "av110:crf=44:preset=10:zerolatency:layout=luma_tiles_dual:fine=16"),
        ],
    ),
];

/// A codec's ladder in [`LADDERS`]: the stream's own video (the first rendition's
/// specification) and the other renditions.
pub fn ladder(codec: &str) -> Result<(String, Vec<RenditionSpec>), StreamError> {
    let (_, rungs) = LADDERS.iter().find(|(n, _)| *n == codec).ok_or_else(|| {
        StreamError::Config(format!(
            "--ladder: no ladder for codec {codec:?}: expected one of {}",
            LADDERS
                .iter()
                .map(|(n, _)| *n)
                .collect::<Vec<_>>()
                .join(", ")
        ))
    })?;
    let others = rungs[1..]
        .iter()
        .map(|(name, video)| RenditionSpec {
            name: (*name).into(),
            video: (*video).into(),
        })
        .collect();
    Ok((rungs[0].1.to_string(), others))
}

/// A sink handed to the stream's recorder (taken once, by the first start).
#[derive(Clone, Default)]
pub struct RecordSinkSlot(pub Arc<std::sync::Mutex<Option<crate::video::BoxSink>>>);

impl RecordSinkSlot {
    pub fn new(sink: crate::video::BoxSink) -> Self {
        Self(Arc::new(std::sync::Mutex::new(Some(sink))))
    }
}

impl std::fmt::Debug for RecordSinkSlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("RecordSinkSlot")
    }
}

/// A test hook: `true` for the frame indices on which the video encoder is to fail.
#[derive(Clone)]
pub struct FaultHook(pub Arc<dyn Fn(u64) -> bool + Send + Sync>);

impl std::fmt::Debug for FaultHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FaultHook")
    }
}

/// Encoder failures in a row (each followed by a restart) after which the stream gives up
/// and goes `down`.
pub const MAX_ENCODER_RESTARTS_IN_A_ROW: u32 = 3;

/// The default live video: x264 CRF 12 at `ultrafast`, 4:2:0, no B-frames (zerolatency), 1 s
/// GOPs.
pub const DEFAULT_VIDEO: &str = "h264:crf=12:pix=yuv420p:preset=ultrafast:zerolatency";

/// The live video of each codec name (`serve --codec NAME`): the one defaults table. All are
/// low latency (no B-frames, no look-ahead), 1 s GOPs, 4:2:0 that browsers and phones decode;
/// the HEVC/AV1 rows use the dual-pair layout at the settings BENCHMARKS.md measured
/// ("Codecs").
pub const CODEC_PRESETS: [(&str, &str); 7] = [
    ("h264", DEFAULT_VIDEO),
    (
        "hevc",
        "hevc:crf=24:preset=ultrafast:zerolatency:layout=luma_tiles_dual:fine=16",
    ),
    (
        "hevc10",
        "hevc10:crf=24:preset=ultrafast:zerolatency:layout=luma_tiles_dual:fine=16",
    ),
    (
        "av1",
        "av1:crf=34:preset=10:zerolatency:layout=luma_tiles_dual:fine=16",
    ),
    (
        "av110",
        "av110:crf=34:preset=10:zerolatency:layout=luma_tiles_dual:fine=16",
    ),
    // 10 bits of phase: the 10-bit video carries 10-bit samples as they are
    (
        "hevc10s",
        "hevc10:crf=24:preset=ultrafast:zerolatency:layout=luma_tiles_dual:fine=16:pix=yuv420p10s",
    ),
    (
        "av110s",
        "av110:crf=34:preset=10:zerolatency:layout=luma_tiles_dual:fine=16:pix=yuv420p10s",
    ),
];

/// The video specification of a codec name in [`CODEC_PRESETS`].
pub fn codec_preset(name: &str) -> Result<&'static str, StreamError> {
    CODEC_PRESETS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, v)| *v)
        .ok_or_else(|| {
            StreamError::Config(format!(
                "--codec {name:?}: expected one of {}",
                CODEC_PRESETS
                    .iter()
                    .map(|(n, _)| *n)
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })
}

impl Default for StreamConfig {
    fn default() -> Self {
        Self {
            layout: FrameLayout::LumaTiles,
            hls_window: 6,
            video: Some(DEFAULT_VIDEO.into()),
            record: None,
            record_sink: None,
            stall_after: None,
            encoder_fault: None,
            client_ring: crate::hub::CLIENT_RING,
            hls: HlsOptions::default(),
            renditions: Vec::new(),
        }
    }
}

/// A running stream; dropping it stops its threads.
#[derive(Debug)]
pub struct Stream {
    pub hub: Arc<Hub>,
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
}

fn now_us() -> u64 {
    micros_since_epoch(SystemTime::now())
}

fn micros_since_epoch(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// One 3D frame's captures, from the capture stage to the sense stage.
#[derive(Debug)]
pub struct Captured {
    pub index: u64,
    pub images: CaptureImages,
    /// When the capture stage received the frame (for the stage latencies).
    pub received: Instant,
    /// Capture time, µs since the Unix epoch (sent to clients).
    pub capture_us: u64,
}

/// One frame-encoded image, from the sense stage to the video stage.
#[derive(Debug)]
pub struct Sensed {
    pub index: u64,
    pub image: EncodedImage,
    pub received: Instant,
    pub capture_us: u64,
    /// When sensing started, when it ended and when frame encoding ended.
    pub sense_start: Instant,
    pub sensed: Instant,
    pub encoded: Instant,
}

/// Run `body` as stage `stage` of the stream on its own thread. An error, a panic, or
/// `Err(StreamError::SourceEnded)` while the stream is not stopping marks the stream down with
/// the stage and the reason; `Ok` means the stage ended because its neighbour did (which
/// records its own reason) or the stream stops.
pub(crate) fn spawn_stage(
    stage: &'static str,
    hub: &Arc<Hub>,
    stop: &Arc<AtomicBool>,
    body: impl FnOnce() -> Result<(), StreamError> + Send + 'static,
) -> Result<std::thread::JoinHandle<()>, StreamError> {
    struct OnPanic<'a>(&'a Hub, &'static str);
    impl Drop for OnPanic<'_> {
        fn drop(&mut self) {
            if std::thread::panicking() {
                tracing::error!("stream {}: the {} stage panicked", self.0.id, self.1);
                self.0.health.set_down(self.1, "the stage panicked");
            }
        }
    }
    let (hub, stop) = (hub.clone(), stop.clone());
    std::thread::Builder::new()
        .name(format!("{stage}-{}", hub.id))
        .spawn(move || {
            let _guard = OnPanic(&hub, stage);
            if let Err(e) = body() {
                tracing::error!("stream {}: the {stage} stage failed: {e}", hub.id);
                if !stop.load(Ordering::Relaxed) {
                    hub.health.set_down(stage, &e.to_string());
                }
            }
        })
        .map_err(StreamError::Server)
}

impl Stream {
    /// Load the source and start the pipeline.
    pub fn start(spec: &SourceSpec, cfg: &StreamConfig) -> Result<Self, StreamError> {
        if let SourceSpec::Recording(path) = spec {
            if cfg.record.is_some() {
                return Err(StreamError::Config(
                    "--record needs a live source (sim:SCENE or a capture folder), not a \
                     recording"
                        .into(),
                ));
            }
            let rec = crate::replay::Recording::open(path)?;
            return Self::start_replay(spec.id(), rec, cfg);
        }
        let src = crate::source::open(spec)?;
        Self::start_source(spec.id(), src, cfg)
    }

    /// Start the pipeline on a loaded source (looped at its frame rate).
    pub fn start_with(id: String, src: Source, cfg: &StreamConfig) -> Result<Self, StreamError> {
        Self::start_source(id, Box::new(src.into_capture()?), cfg)
    }

    /// Start the pipeline on any capture source.
    pub fn start_source(
        id: String,
        src: Box<dyn CaptureSource>,
        cfg: &StreamConfig,
    ) -> Result<Self, StreamError> {
        let info = src.info().clone();
        let stall_after = cfg.stall_after.unwrap_or_else(|| {
            std::time::Duration::from_secs_f64((10.0 / info.fps.max(0.1)).max(2.0))
        });
        let (axis, t1, t2) = two_frequency_periods(&info.patterns)?;
        let mut sensor_cfg = SensorConfig::default();
        if info.bit_depth > 8 {
            sensor_cfg.saturation = 65535.0;
            sensor_cfg.min_amplitude *= 257.0;
        }
        let rec = Reconstructor::new(
            &info.calibration,
            &info.patterns,
            info.width,
            info.height,
            info.bayer,
            sensor_cfg,
        )?;
        // The texture: grey for grey sensors; for Bayer sensors the raw colour-filter samples
        // (the Malvar–He–Cutler demosaic keeps each pixel's own channel), which the client
        // demosaics with the layout named in `encoding.texture` and the init message's `bayer`.
        // (a video specification's layout= and fine= override the stream's layout)
        let spec = cfg
            .video
            .as_deref()
            .map(fringecast_video::VideoSpec::parse)
            .transpose()?;
        let layout = spec.as_ref().and_then(|s| s.layout).unwrap_or(cfg.layout);
        let mut ecfg = EncoderConfig::new(layout, axis, t1, t2);
        let default_fine = ecfg.fine_factor;
        if let Some(k) = spec.as_ref().and_then(|s| s.fine_factor) {
            ecfg.fine_factor = k;
        }
        // (pix=gray10s / yuv420p10s: the frame codec writes 10-bit samples)
        if let Some(p) = spec.as_ref().and_then(|s| s.pixel) {
            ecfg.sample_bits = p.sample_bits();
        }
        if let Some(cfa) = info.bayer {
            ecfg.texture = TextureMode::Bayer { cfa };
        }
        let encoder = Encoder::new(&info.calibration, &ecfg)?;
        let header = FrameHeader {
            params: encoder.params().clone(),
            calibration: None,
        };
        let mut main_video: Option<fringecast_video::VideoConfig> = None;
        let mut video: Box<dyn VideoStage> = match &cfg.video {
            None => {
                if cfg.record.is_some() {
                    return Err(StreamError::Config(
                        "--record needs a video codec (h264 or hevc)".into(),
                    ));
                }
                Box::new(PngStage::new(header))
            }
            Some(spec) => {
                let mut st = H264Stage::new(spec, encoder.geometry(), info.fps, cfg.hls)?;
                if let Some(path) = &cfg.record {
                    let h = FrameHeader {
                        params: encoder.params().clone(),
                        calibration: Some(info.calibration.clone()),
                    };
                    let injected = cfg
                        .record_sink
                        .as_ref()
                        .and_then(|slot| slot.0.lock().ok().and_then(|mut g| g.take()));
                    match injected {
                        Some(sink) => st.record_to(sink, &path.display().to_string(), h)?,
                        None => st.record(path, h)?,
                    }
                }
                main_video = Some(st.config().clone());
                Box::new(st)
            }
        };
        let hls_format = video.hls_format();
        let low_latency = video
            .hls_part_target()
            .map(|part_target| LowLatency { part_target });
        let renditions = ladder_stages(
            cfg,
            (default_fine, ecfg.fine_factor),
            layout,
            main_video.as_ref(),
            hls_format,
            &encoder,
            info.fps,
        )?;
        let mut init = InitMessage::new(
            &id,
            encoder.params().clone(),
            info.calibration.clone(),
            info.fps,
            video.describe(),
            hls_format,
            low_latency,
        );
        let main_rendition = main_video.as_ref().map(|v| Rendition {
            name: MAIN_RENDITION.into(),
            codecs: init.codec["codec_string"].as_str().unwrap_or("").into(),
            video_width: v.width,
            video_height: v.height,
        });
        if !renditions.is_empty() {
            init.hls = Some(format!("/hls/{id}/master.m3u8"));
            let mut rows = vec![serde_json::json!({
                "name": MAIN_RENDITION,
                "playlist": format!("/hls/{id}/index.m3u8"),
                "codec": init.codec,
            })];
            for (st, r) in &renditions {
                rows.push(serde_json::json!({
                    "name": r.name,
                    "playlist": format!("/hls/{id}/{}/index.m3u8", r.name),
                    "codec": st.describe(),
                }));
            }
            init.ladder = Some(rows);
        }
        let init_text = init
            .to_json()
            .map_err(|e| StreamError::Config(e.to_string()))?;
        let codec_name = init.codec["name"].as_str().unwrap_or("unknown").to_string();
        let new_hub = |ring: usize| {
            let mut h = Hub::new(
                id.clone(),
                init_text.clone(),
                info.width,
                info.height,
                info.fps,
                codec_name.clone(),
                layout.name().into(),
                hls_format,
                cfg.hls_window,
                ring,
            );
            h.low_latency = low_latency;
            h
        };
        let mut hub = new_hub(cfg.client_ring);
        if let Some(r) = video.recording() {
            hub.metrics.recording = r;
        }
        let mut ladder = Vec::new();
        for (mut st, r) in renditions {
            let mut h = new_hub(2);
            // the same media sequence numbers: aligned segments under the same names
            h.sequence_base = hub.sequence_base;
            h.rendition = Some(Rendition {
                name: r.name.clone(),
                codecs: st.describe()["codec_string"].as_str().unwrap_or("").into(),
                video_width: main_video.as_ref().map_or(0, |v| v.width),
                video_height: main_video.as_ref().map_or(0, |v| v.height),
            });
            let h = Arc::new(h);
            publish_hls(&h, st.take_hls());
            ladder.push((st, h));
        }
        if !ladder.is_empty() {
            hub.rendition = main_rendition;
            hub.renditions = ladder.iter().map(|(_, h)| h.clone()).collect();
        }
        let hub = Arc::new(hub);
        // the init segment before any segment
        publish_hls(&hub, video.take_hls());
        if let Some(ps) = video.parameter_sets() {
            hub.publish(AccessUnit {
                index: 0,
                capture_us: now_us(),
                flags: FLAG_CONFIG,
                data: ps,
            });
        }
        let stop = Arc::new(AtomicBool::new(false));
        // capture → sense: two frames queued; their buffers come back for reuse
        let (to_sense, from_capture) = sync_channel::<Captured>(2);
        let (back_to_capture, returned) = sync_channel::<CaptureImages>(4);
        // Sensing + frame encoding on one thread, video encoding + publishing on another,
        // joined by a one-slot queue: frame n+1 is sensed while frame n is in x264, so the
        // stream keeps up when the stages together take longer than a frame period (as long as
        // each one alone does not). The encoded images go round a pool of three buffers:
        // nothing is allocated per frame.
        let (to_video, from_sense) = sync_channel::<Sensed>(1);
        let (to_pool, pool) = sync_channel::<EncodedImage>(3);
        for _ in 0..3 {
            let _ = to_pool.try_send(EncodedImage::default());
        }
        let capture = {
            let (hub, stop) = (hub.clone(), stop.clone());
            spawn_stage("capture", &hub.clone(), &stop.clone(), move || {
                capture_stage(src, &hub, &stop, &to_sense, &returned)
            })?
        };
        let sense = {
            let hub = hub.clone();
            let (w, h) = (info.width, info.height);
            spawn_stage("sense", &hub.clone(), &stop, move || {
                let mut stage = SenseStage {
                    rec,
                    encoder,
                    frame: Frame3d::new(w, h),
                };
                stage.run(&hub, &from_capture, &back_to_capture, &pool, &to_video)
            })?
        };
        let video_thread = {
            let hub = hub.clone();
            let fault = cfg.encoder_fault.clone();
            spawn_stage("video", &hub.clone(), &stop, move || {
                video_stage(video, ladder, &hub, &from_sense, &to_pool, fault)
            })?
        };
        let watchdog = {
            let (hub, stop) = (hub.clone(), stop.clone());
            spawn_stage("watchdog", &hub.clone(), &stop.clone(), move || {
                stall_watchdog(&hub, &stop, stall_after);
                Ok(())
            })?
        };
        tracing::info!(
            "stream {} started ({}×{} at {} fps, {} layout)",
            hub.id,
            hub.width,
            hub.height,
            hub.fps,
            hub.layout
        );
        Ok(Self {
            hub,
            stop,
            threads: vec![capture, sense, video_thread, watchdog],
        })
    }
}

/// The capture stage: frames from the source to the sense stage until the stream stops.
fn capture_stage(
    mut src: Box<dyn CaptureSource>,
    hub: &Hub,
    stop: &AtomicBool,
    to_sense: &SyncSender<Captured>,
    returned: &Receiver<CaptureImages>,
) -> Result<(), StreamError> {
    let mut spare: Option<CaptureImages> = None;
    while !stop.load(Ordering::Relaxed) {
        let mut images = spare
            .take()
            .or_else(|| returned.try_recv().ok())
            .unwrap_or_default();
        match src.next(&mut images)? {
            CaptureEvent::Frame { index, captured_at } => {
                hub.health.frame();
                Hub::add(&hub.metrics.frames_captured, 1);
                let c = Captured {
                    index,
                    images,
                    received: Instant::now(),
                    capture_us: micros_since_epoch(captured_at),
                };
                match to_sense.try_send(c) {
                    Ok(()) => {}
                    Err(TrySendError::Full(c)) => {
                        Hub::add(&hub.metrics.frames_dropped_capture, 1);
                        spare = Some(c.images);
                    }
                    Err(TrySendError::Disconnected(_)) => return Ok(()),
                }
            }
            CaptureEvent::Stalled { reason } => {
                hub.health.set_stalled(&reason);
                spare = Some(images);
            }
            CaptureEvent::End => return Err(StreamError::SourceEnded),
        }
    }
    Ok(())
}

/// The sense stage's state: the sensor, the frame encoder and the 3D frame they share.
struct SenseStage {
    rec: Reconstructor,
    encoder: Encoder,
    frame: Frame3d,
}

impl SenseStage {
    fn run(
        &mut self,
        hub: &Hub,
        from_capture: &Receiver<Captured>,
        back_to_capture: &SyncSender<CaptureImages>,
        pool: &Receiver<EncodedImage>,
        to_video: &SyncSender<Sensed>,
    ) -> Result<(), StreamError> {
        while let Ok(c) = from_capture.recv() {
            let sense_start = Instant::now();
            match c.images.slices() {
                FrameSlices::U8(v) => self.rec.process(&v, &mut self.frame)?,
                FrameSlices::U16(v) => self.rec.process(&v, &mut self.frame)?,
            };
            let _ = back_to_capture.try_send(c.images);
            let sensed = Instant::now();
            Hub::add(&hub.metrics.frames_sensed, 1);
            // (the video stage gives every buffer back; it is gone only when it ended)
            let Ok(mut image) = pool.recv() else {
                return Ok(());
            };
            self.encoder.encode_frame(&self.frame, &mut image)?;
            let s = Sensed {
                index: c.index,
                image,
                received: c.received,
                capture_us: c.capture_us,
                sense_start,
                sensed,
                encoded: Instant::now(),
            };
            if to_video.send(s).is_err() {
                return Ok(());
            }
        }
        Ok(())
    }
}

/// Marks a live stream `stalled` when its source has delivered no frame for `after` (a
/// source that blocks without saying why, see [`crate::state::Health::stall_if_silent`]); the
/// capture stage makes it `live` again with the next frame.
fn stall_watchdog(hub: &Hub, stop: &AtomicBool, after: std::time::Duration) {
    let tick = (after / 4).clamp(
        std::time::Duration::from_millis(10),
        std::time::Duration::from_millis(250),
    );
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(tick);
        if let Some(why) = hub.health.stall_if_silent(after) {
            tracing::warn!("stream {}: stalled: {why}", hub.id);
        }
    }
}

/// The video stage: video encoding, then publishing units and HLS segments; with a ladder,
/// each other rendition's encoding of the same image into its own hub (HLS only). An encoder
/// error restarts every encoder of the stream (the stream goes on from the next frame, a key
/// frame in every rendition, so their segments stay aligned);
/// [`MAX_ENCODER_RESTARTS_IN_A_ROW`] failures in a row end the stage.
fn video_stage(
    mut video: Box<dyn VideoStage>,
    mut ladder: Vec<(Box<dyn VideoStage>, Arc<Hub>)>,
    hub: &Hub,
    from_sense: &Receiver<Sensed>,
    to_pool: &SyncSender<EncodedImage>,
    fault: Option<FaultHook>,
) -> Result<(), StreamError> {
    let mut in_a_row = 0u32;
    let mut units: Vec<Unit> = Vec::new();
    let m = &hub.metrics;
    let png = video.is_png();
    while let Ok(s) = from_sense.recv() {
        let tv = Instant::now();
        units.clear();
        // the stream's own video here, the other renditions of the same image each on its
        // own thread alongside
        let image = &s.image;
        let (r, failed) = std::thread::scope(|sc| {
            let runs: Vec<_> = ladder
                .iter_mut()
                .map(|(st, h)| {
                    let name = h.rendition.as_ref().map_or("", |x| x.name.as_str());
                    let run = sc.spawn(|| {
                        let mut scratch = Vec::new();
                        st.encode(image, s.index, &mut scratch)
                    });
                    (name, run)
                })
                .collect();
            let r = if fault.as_ref().is_some_and(|f| (f.0)(s.index)) {
                Err(StreamError::Config(format!(
                    "the video encoder failed on frame {} (injected fault)",
                    s.index
                )))
            } else {
                video.encode(image, s.index, &mut units)
            };
            let mut failed = None;
            for (name, run) in runs {
                let e = match run.join() {
                    Ok(Ok(())) => continue,
                    Ok(Err(e)) => e.to_string(),
                    Err(_) => "its encoder panicked".into(),
                };
                failed.get_or_insert(format!("rendition {name}: {e}"));
            }
            (r, failed)
        });
        let r = match (r, failed) {
            (Ok(()), Some(e)) => Err(StreamError::Config(e)),
            (r, _) => r,
        };
        let _ = to_pool.send(s.image);
        if let Err(e) = r {
            in_a_row += 1;
            if in_a_row > MAX_ENCODER_RESTARTS_IN_A_ROW {
                return Err(e);
            }
            units.clear();
            video.restart()?;
            publish_hls(hub, video.take_hls());
            for (st, h) in &mut ladder {
                st.restart()?;
                publish_hls(h, st.take_hls());
            }
            Hub::add(&m.encoder_restarts, 1);
            tracing::warn!(
                "stream {}: {e}; the encoder restarted, the video goes on from the next frame \
                 (a key frame)",
                hub.id
            );
            if let Some(ps) = video.parameter_sets() {
                hub.publish(AccessUnit {
                    index: s.index,
                    capture_us: s.capture_us,
                    flags: FLAG_CONFIG,
                    data: ps,
                });
            }
            continue;
        }
        in_a_row = 0;
        let t3 = Instant::now();
        Hub::add(&m.frames_encoded, 1);
        publish_hls(hub, video.take_hls());
        for (st, h) in &mut ladder {
            Hub::add(&h.metrics.frames_encoded, 1);
            publish_hls(h, st.take_hls());
        }
        for u in units.drain(..) {
            let flags = (if u.key { FLAG_KEY } else { 0 })
                | (if u.config { FLAG_CONFIG } else { 0 })
                | (if png { FLAG_PNG } else { 0 });
            hub.publish(AccessUnit {
                index: s.index,
                capture_us: s.capture_us,
                flags,
                data: u.data,
            });
        }
        let us = |a: Instant, b: Instant| b.duration_since(a).as_micros() as u64;
        m.stage_us[0].store(us(s.received, s.sense_start), Ordering::Relaxed);
        m.stage_us[1].store(us(s.sense_start, s.sensed), Ordering::Relaxed);
        m.stage_us[2].store(us(s.sensed, s.encoded), Ordering::Relaxed);
        // (the encoders' own time, not the wait for the previous frame to leave them)
        m.stage_us[3].store(us(tv, t3), Ordering::Relaxed);
        m.pipeline_us
            .store(us(s.received, Instant::now()), Ordering::Relaxed);
    }
    for (st, _) in &mut ladder {
        st.finish()?;
    }
    video.finish()
}

/// The other renditions' video stages of `cfg`'s ladder, checked against the stream's own
/// video: each must carry the same frames the same way (layout, fine factor, codec, pixel
/// format, picture size, key-frame interval, HLS packaging), so one init message serves all
/// and their segments align; only the rate may differ.
fn ladder_stages(
    cfg: &StreamConfig,
    (default_fine, fine): (f64, f64),
    layout: FrameLayout,
    main: Option<&fringecast_video::VideoConfig>,
    hls_format: Option<HlsFormat>,
    encoder: &Encoder,
    fps: f64,
) -> Result<Vec<(Box<dyn VideoStage>, RenditionSpec)>, StreamError> {
    if cfg.renditions.is_empty() {
        return Ok(Vec::new());
    }
    let (Some(main), Some(_)) = (main, hls_format) else {
        return Err(StreamError::Config(
            "an HLS ladder (--ladder, --rendition) needs a video codec that HLS carries, not png"
                .into(),
        ));
    };
    let mut out: Vec<(Box<dyn VideoStage>, RenditionSpec)> = Vec::new();
    for r in &cfg.renditions {
        r.check_name()?;
        if out.iter().any(|(_, o)| o.name == r.name) {
            return Err(StreamError::Config(format!(
                "two renditions are named {:?}",
                r.name
            )));
        }
        let differs = |what: &str, theirs: String, ours: String| {
            StreamError::Config(format!(
                "rendition {}: its {what} ({theirs}) differs from the stream's video ({ours}); \
                 every rendition of a ladder carries the same frames, only at another rate",
                r.name
            ))
        };
        let spec = fringecast_video::VideoSpec::parse(&r.video)?;
        let their_layout = spec.layout.unwrap_or(cfg.layout);
        if their_layout != layout {
            return Err(differs(
                "layout",
                their_layout.name().into(),
                layout.name().into(),
            ));
        }
        let their_fine = spec.fine_factor.unwrap_or(default_fine);
        if their_fine != fine {
            return Err(differs(
                "fine factor",
                their_fine.to_string(),
                fine.to_string(),
            ));
        }
        let st = H264Stage::new(&r.video, encoder.geometry(), fps, cfg.hls)?;
        let c = st.config();
        if c.codec != main.codec {
            return Err(differs(
                "codec",
                c.codec.name().into(),
                main.codec.name().into(),
            ));
        }
        if c.pixel != main.pixel {
            return Err(differs(
                "pixel format",
                format!("{:?}", c.pixel),
                format!("{:?}", main.pixel),
            ));
        }
        if c.keyint != main.keyint {
            return Err(differs(
                "key-frame interval",
                c.keyint.to_string(),
                main.keyint.to_string(),
            ));
        }
        if st.hls_format() != hls_format {
            return Err(differs(
                "HLS packaging",
                format!("{:?}", st.hls_format()),
                format!("{hls_format:?}"),
            ));
        }
        out.push((Box::new(st), r.clone()));
    }
    Ok(out)
}

/// Into the hub's HLS window, in order: parts, the segments they complete, a new init
/// segment.
fn publish_hls(hub: &Hub, out: HlsOutput) {
    let parts = out
        .parts
        .into_iter()
        .map(|p| Part {
            segment: p.segment,
            index: p.index,
            duration: p.duration(),
            independent: p.independent,
            bytes: Arc::new(p.data),
        })
        .collect();
    hub.push_hls(parts, segments_of(out.segments));
    if let Some((bytes, first)) = out.map {
        hub.set_map(bytes, first);
    }
}

fn segments_of(segments: Vec<fringecast_video::MediaSegment>) -> Vec<Segment> {
    segments
        .into_iter()
        .map(|s| Segment {
            sequence: s.sequence,
            duration: s.duration(),
            bytes: Arc::new(s.data),
        })
        .collect()
}

fn publish_segments(hub: &Hub, segments: Vec<fringecast_video::MediaSegment>) {
    hub.push_hls(Vec::new(), segments_of(segments));
}

impl Stream {
    /// Replay a recording: one stage (`replay`) reads its access units and publishes them
    /// unchanged at the recording's frame rate, looped (see [`crate::replay`]). The layout and
    /// video options of `cfg` do not apply (the recording's own are used); its HLS window does.
    pub fn start_replay(
        id: String,
        rec: crate::replay::Recording,
        cfg: &StreamConfig,
    ) -> Result<Self, StreamError> {
        let params = rec.header.frame.params.clone();
        let vcfg = rec.header.video.clone();
        let codec =
            crate::video::describe_codec(&vcfg, &crate::video::codec_string(&rec.parameter_sets));
        let init = InitMessage::new(
            &id,
            params.clone(),
            rec.calibration.clone(),
            vcfg.fps,
            codec,
            Some(HlsFormat::Ts),
            None,
        );
        let init_text = init
            .to_json()
            .map_err(|e| StreamError::Config(e.to_string()))?;
        let hub = Arc::new(Hub::new(
            id,
            init_text,
            params.width,
            params.height,
            vcfg.fps,
            "h264".into(),
            params.layout.name().into(),
            Some(HlsFormat::Ts),
            cfg.hls_window,
            cfg.client_ring,
        ));
        hub.publish(AccessUnit {
            index: 0,
            capture_us: now_us(),
            flags: FLAG_CONFIG,
            data: rec.parameter_sets.clone(),
        });
        let stop = Arc::new(AtomicBool::new(false));
        let shown = rec.path.display().to_string();
        let replay = {
            let (hub, stop) = (hub.clone(), stop.clone());
            spawn_stage("replay", &hub.clone(), &stop.clone(), move || {
                replay_stage(&rec, vcfg, &hub, &stop)
            })?
        };
        tracing::info!(
            "stream {} started: replaying {} ({}×{} at {} fps, {} layout)",
            hub.id,
            shown,
            hub.width,
            hub.height,
            hub.fps,
            hub.layout
        );
        Ok(Self {
            hub,
            stop,
            threads: vec![replay],
        })
    }
}

/// The replay stage: the recording's access units, re-stamped on the replay's own timeline,
/// published and segmented at the recording's frame rate, looped, until the stream stops.
fn replay_stage(
    rec: &crate::replay::Recording,
    vcfg: fringecast_video::VideoConfig,
    hub: &Hub,
    stop: &AtomicBool,
) -> Result<(), StreamError> {
    use fringecast_video::AccessUnitSource;
    let m = &hub.metrics;
    let mut seg = fringecast_video::TsSegmenter::new(vcfg.fps);
    let mut pacer = Pacer::new(vcfg.fps);
    let mut i = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let mut reader = rec.reader()?;
        let mut in_pass = 0u64;
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            let Some(au) = reader.next_access_unit()? else {
                break;
            };
            pacer.wait();
            in_pass += 1;
            let t0 = Instant::now();
            Hub::add(&m.frames_captured, 1);
            let dts = vcfg.pts_of(i);
            let au = fringecast_video::AccessUnit {
                pts: dts + (au.pts - au.dts).max(0),
                dts,
                key: au.key,
                data: au.data,
            };
            if let Some(s) = seg.push(&au)? {
                publish_segments(hub, vec![s]);
            }
            hub.publish(AccessUnit {
                index: i,
                capture_us: now_us(),
                flags: if au.key { FLAG_KEY } else { 0 },
                data: au.data,
            });
            hub.health.set_live();
            Hub::add(&m.frames_encoded, 1);
            m.pipeline_us
                .store(t0.elapsed().as_micros() as u64, Ordering::Relaxed);
            i += 1;
        }
        if in_pass == 0 {
            return Err(StreamError::Config(format!(
                "{}: the recording has no frames",
                rec.path.display()
            )));
        }
    }
    Ok(())
}

fn two_frequency_periods(patterns: &PatternSet) -> Result<(FringeAxis, f64, f64), StreamError> {
    let ps: Vec<_> = patterns
        .groups
        .iter()
        .filter_map(|g| g.as_phase_shift().map(|p| (p.axis, p.period)))
        .collect();
    if ps.len() != 2 {
        return Err(StreamError::Config(
            "live streaming needs the two-frequency pattern set".into(),
        ));
    }
    let (a, b) = (ps[0], ps[1]);
    Ok((a.0, a.1.min(b.1), a.1.max(b.1)))
}

impl Drop for Stream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        tracing::info!("stream {} stopped", self.hub.id);
    }
}
