//! One live stream: a capture thread paced at the source's frame rate, a processing thread
//! (sensing → frame encoding) and a video thread (video encoding → publishing), joined by
//! bounded queues, so that sensing of one frame overlaps video encoding of the one before. When
//! processing falls behind, the capture thread drops frames (counted) instead of queueing them.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{sync_channel, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use fringecast_codec::{
    EncodedImage, Encoder, EncoderConfig, FrameHeader, FrameLayout, TextureMode,
};
use fringecast_core::Plane;
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};

use crate::hub::{AccessUnit, Hub};
use crate::protocol::{InitMessage, FLAG_CONFIG, FLAG_KEY, FLAG_PNG, PROTOCOL_VERSION};
use crate::source::{Source, SourceSpec};
use crate::video::{H264Stage, PngStage, Unit, VideoStage};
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
    /// Also record the stream as an MP4 carrying its parameters and calibration (H.264 only).
    pub record: Option<std::path::PathBuf>,
    /// Units a low-latency client may fall behind before it loses some and is told how many
    /// ([`crate::hub::CLIENT_RING`] by default: 3 s at 30 Hz).
    pub client_ring: usize,
}

/// The default live video: x264 CRF 12 at `ultrafast`, 4:2:0, no B-frames (zerolatency), 1 s
/// GOPs.
pub const DEFAULT_VIDEO: &str = "h264:crf=12:pix=yuv420p:preset=ultrafast:zerolatency";

impl Default for StreamConfig {
    fn default() -> Self {
        Self {
            layout: FrameLayout::LumaTiles,
            hls_window: 6,
            video: Some(DEFAULT_VIDEO.into()),
            record: None,
            client_ring: crate::hub::CLIENT_RING,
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
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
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
        let src = Source::load(spec)?;
        Self::start_with(spec.id(), src, cfg)
    }

    /// Start the pipeline on a loaded source.
    pub fn start_with(id: String, src: Source, cfg: &StreamConfig) -> Result<Self, StreamError> {
        let (axis, t1, t2) = two_frequency_periods(&src)?;
        let mut rec = Reconstructor::new(
            &src.calibration,
            &src.patterns,
            src.width,
            src.height,
            src.bayer,
            SensorConfig::default(),
        )?;
        // The texture: grey for grey sensors; for Bayer sensors the raw colour-filter samples
        // (the Malvar–He–Cutler demosaic keeps each pixel's own channel), which the client
        // demosaics with the layout named in `encoding.texture` and the init message's `bayer`.
        let mut ecfg = EncoderConfig::new(cfg.layout, axis, t1, t2);
        if let Some(cfa) = src.bayer {
            ecfg.texture = TextureMode::Bayer { cfa };
        }
        let encoder = Encoder::new(&src.calibration, &ecfg)?;
        let header = FrameHeader {
            params: encoder.params().clone(),
            calibration: None,
        };
        let mut video: Box<dyn VideoStage> = match &cfg.video {
            None => {
                if cfg.record.is_some() {
                    return Err(StreamError::Config(
                        "--record needs an h264 video codec".into(),
                    ));
                }
                Box::new(PngStage::new(header))
            }
            Some(spec) => {
                let mut st = H264Stage::new(spec, encoder.geometry(), src.fps)?;
                if let Some(path) = &cfg.record {
                    let h = FrameHeader {
                        params: encoder.params().clone(),
                        calibration: Some(src.calibration.clone()),
                    };
                    st.record(path, h)?;
                }
                Box::new(st)
            }
        };
        let hls_enabled = video.is_h264();
        let init = InitMessage {
            kind: "init".into(),
            protocol: PROTOCOL_VERSION,
            stream: id.clone(),
            width: src.width,
            height: src.height,
            bayer: src.bayer,
            fps: src.fps,
            codec: video.describe(),
            encoding: encoder.params().clone(),
            calibration: src.calibration.clone(),
            hls: hls_enabled.then(|| format!("/hls/{id}/index.m3u8")),
            lowlatency: serde_json::json!({ "subscribe": { "type": "subscribe", "channel": "lowlatency" }, "header_bytes": crate::protocol::AU_HEADER }),
        };
        let init_text =
            serde_json::to_string(&init).map_err(|e| StreamError::Config(e.to_string()))?;
        let codec_name = init.codec["name"].as_str().unwrap_or("unknown").to_string();
        let hub = Arc::new(Hub::new(
            id,
            init_text,
            src.width,
            src.height,
            src.fps,
            codec_name,
            cfg.layout.name().into(),
            hls_enabled,
            cfg.hls_window,
            cfg.client_ring,
        ));
        if let Some(ps) = video.parameter_sets() {
            hub.publish(AccessUnit {
                index: 0,
                capture_us: now_us(),
                flags: FLAG_CONFIG,
                data: ps,
            });
        }
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = sync_channel::<(u64, Arc<Vec<Plane<u8>>>, Instant, u64)>(2);

        let (hub_c, stop_c) = (hub.clone(), stop.clone());
        let frames = src.frames.clone();
        let period = Duration::from_secs_f64(1.0 / src.fps);
        let capture = std::thread::Builder::new()
            .name(format!("capture-{}", hub.id))
            .spawn(move || {
                let mut next = Instant::now();
                let mut i = 0u64;
                while !stop_c.load(Ordering::Relaxed) {
                    let f = frames[(i as usize) % frames.len()].clone();
                    Hub::add(&hub_c.metrics.frames_captured, 1);
                    match tx.try_send((i, f, Instant::now(), now_us())) {
                        Ok(()) => {}
                        Err(TrySendError::Full(_)) => {
                            Hub::add(&hub_c.metrics.frames_dropped_capture, 1)
                        }
                        Err(TrySendError::Disconnected(_)) => return,
                    }
                    i += 1;
                    next += period;
                    let now = Instant::now();
                    if next > now {
                        std::thread::sleep(next - now);
                    } else {
                        next = now;
                    }
                }
            })
            .map_err(StreamError::Server)?;

        // Sensing + frame encoding on one thread, video encoding + publishing on another,
        // joined by a one-slot queue: frame n+1 is sensed while frame n is in x264, so the
        // stream keeps up when the stages together take longer than a frame period (as long as
        // each one alone does not). The encoded images go round a pool of three buffers:
        // nothing is allocated per frame.
        type Sensed = (u64, EncodedImage, Instant, u64, [Instant; 3]);
        let (to_video, from_sense) = sync_channel::<Sensed>(1);
        let (to_pool, pool) = sync_channel::<EncodedImage>(3);
        for _ in 0..3 {
            let _ = to_pool.try_send(EncodedImage::default());
        }
        let hub_p = hub.clone();
        let process = std::thread::Builder::new()
            .name(format!("process-{}", hub.id))
            .spawn(move || {
                let (w, h) = (src.width, src.height);
                let mut frame = Frame3d::new(w, h);
                let m = &hub_p.metrics;
                while let Ok((index, imgs, t_cap, cap_us)) = rx.recv() {
                    let t0 = Instant::now();
                    let refs: Vec<&[u8]> = imgs.iter().map(|p| p.as_slice()).collect();
                    if let Err(e) = rec.process(&refs, &mut frame) {
                        tracing::error!("stream {}: sensing failed: {e}", hub_p.id);
                        return;
                    }
                    let t1 = Instant::now();
                    Hub::add(&m.frames_sensed, 1);
                    // (the video thread gives every buffer back; it is gone only on error)
                    let Ok(mut img) = pool.recv() else { return };
                    if let Err(e) = encoder.encode_frame(&frame, &mut img) {
                        tracing::error!("stream {}: frame encoding failed: {e}", hub_p.id);
                        return;
                    }
                    let t2 = Instant::now();
                    if to_video
                        .send((index, img, t_cap, cap_us, [t0, t1, t2]))
                        .is_err()
                    {
                        return;
                    }
                }
            })
            .map_err(StreamError::Server)?;

        let hub_v = hub.clone();
        let video_thread = std::thread::Builder::new()
            .name(format!("video-{}", hub.id))
            .spawn(move || {
                let mut units: Vec<Unit> = Vec::new();
                let m = &hub_v.metrics;
                while let Ok((index, img, t_cap, cap_us, [t0, t1, t2])) = from_sense.recv() {
                    let tv = Instant::now();
                    units.clear();
                    let r = video.encode(&img, index, &mut units);
                    let _ = to_pool.send(img);
                    if let Err(e) = r {
                        tracing::error!("stream {}: video encoding failed: {e}", hub_v.id);
                        return;
                    }
                    let t3 = Instant::now();
                    Hub::add(&m.frames_encoded, 1);
                    let png = !video.is_h264();
                    for s in video.take_segments() {
                        hub_v.push_segment(crate::hub::Segment {
                            sequence: s.sequence,
                            duration: s.duration(),
                            bytes: Arc::new(s.data),
                        });
                    }
                    for u in units.drain(..) {
                        let flags = (if u.key { FLAG_KEY } else { 0 })
                            | (if u.config { FLAG_CONFIG } else { 0 })
                            | (if png { FLAG_PNG } else { 0 });
                        hub_v.publish(AccessUnit {
                            index,
                            capture_us: cap_us,
                            flags,
                            data: u.data,
                        });
                    }
                    let us = |a: Instant, b: Instant| b.duration_since(a).as_micros() as u64;
                    m.stage_us[0].store(us(t_cap, t0), Ordering::Relaxed);
                    m.stage_us[1].store(us(t0, t1), Ordering::Relaxed);
                    m.stage_us[2].store(us(t1, t2), Ordering::Relaxed);
                    // (x264's own time, not the wait for the previous frame to leave it)
                    m.stage_us[3].store(us(tv, t3), Ordering::Relaxed);
                    m.pipeline_us
                        .store(us(t_cap, Instant::now()), Ordering::Relaxed);
                }
                if let Err(e) = video.finish() {
                    tracing::error!("stream {}: finishing the video failed: {e}", hub_v.id);
                }
            })
            .map_err(StreamError::Server)?;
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
            threads: vec![capture, process, video_thread],
        })
    }
}

impl Stream {
    /// Replay a recording: one thread reads its access units and publishes them unchanged at
    /// the recording's frame rate, looped (see [`crate::replay`]). The layout and video
    /// options of `cfg` do not apply (the recording's own are used); its HLS window does.
    pub fn start_replay(
        id: String,
        rec: crate::replay::Recording,
        cfg: &StreamConfig,
    ) -> Result<Self, StreamError> {
        let params = rec.header.frame.params.clone();
        let vcfg = rec.header.video.clone();
        let bayer = match params.texture {
            TextureMode::Bayer { cfa } => Some(cfa),
            _ => None,
        };
        let codec = serde_json::json!({
            "name": "h264",
            "codec_string": crate::video::codec_string(&rec.parameter_sets),
            "video": vcfg,
        });
        let init = InitMessage {
            kind: "init".into(),
            protocol: PROTOCOL_VERSION,
            stream: id.clone(),
            width: params.width,
            height: params.height,
            bayer,
            fps: vcfg.fps,
            codec,
            encoding: params.clone(),
            calibration: rec.calibration.clone(),
            hls: Some(format!("/hls/{id}/index.m3u8")),
            lowlatency: serde_json::json!({ "subscribe": { "type": "subscribe", "channel": "lowlatency" }, "header_bytes": crate::protocol::AU_HEADER }),
        };
        let init_text =
            serde_json::to_string(&init).map_err(|e| StreamError::Config(e.to_string()))?;
        let hub = Arc::new(Hub::new(
            id,
            init_text,
            params.width,
            params.height,
            vcfg.fps,
            "h264".into(),
            params.layout.name().into(),
            true,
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
        let (hub_r, stop_r) = (hub.clone(), stop.clone());
        let period = Duration::from_secs_f64(1.0 / vcfg.fps);
        let shown = rec.path.display().to_string();
        let replay = std::thread::Builder::new()
            .name(format!("replay-{}", hub.id))
            .spawn(move || {
                let m = &hub_r.metrics;
                let mut seg = fringecast_video::TsSegmenter::new(vcfg.fps);
                let mut next = Instant::now();
                let mut i = 0u64;
                'outer: while !stop_r.load(Ordering::Relaxed) {
                    let mut reader = match rec.reader() {
                        Ok(r) => r,
                        Err(e) => {
                            tracing::error!(
                                "stream {}: cannot reopen the recording: {e}",
                                hub_r.id
                            );
                            break;
                        }
                    };
                    let mut in_pass = 0u64;
                    loop {
                        if stop_r.load(Ordering::Relaxed) {
                            break 'outer;
                        }
                        let au =
                            match fringecast_video::AccessUnitSource::next_access_unit(&mut reader)
                            {
                                Ok(Some(au)) => au,
                                Ok(None) => break,
                                Err(e) => {
                                    tracing::error!(
                                        "stream {}: reading the recording: {e}",
                                        hub_r.id
                                    );
                                    break 'outer;
                                }
                            };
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
                        match seg.push(&au) {
                            Ok(Some(s)) => hub_r.push_segment(crate::hub::Segment {
                                sequence: s.sequence,
                                duration: s.duration(),
                                bytes: Arc::new(s.data),
                            }),
                            Ok(None) => {}
                            Err(e) => {
                                tracing::error!("stream {}: segmenting: {e}", hub_r.id);
                                break 'outer;
                            }
                        }
                        hub_r.publish(AccessUnit {
                            index: i,
                            capture_us: now_us(),
                            flags: if au.key { FLAG_KEY } else { 0 },
                            data: au.data,
                        });
                        Hub::add(&m.frames_encoded, 1);
                        m.pipeline_us
                            .store(t0.elapsed().as_micros() as u64, Ordering::Relaxed);
                        i += 1;
                        next += period;
                        let now = Instant::now();
                        if next > now {
                            std::thread::sleep(next - now);
                        } else {
                            next = now;
                        }
                    }
                    if in_pass == 0 {
                        tracing::error!("stream {}: the recording has no frames", hub_r.id);
                        break;
                    }
                }
            })
            .map_err(StreamError::Server)?;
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

fn two_frequency_periods(
    src: &Source,
) -> Result<(fringecast_core::FringeAxis, f64, f64), StreamError> {
    let ps: Vec<_> = src
        .patterns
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
