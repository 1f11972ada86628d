//! The live server's glue shared by `serve`, `demo` and `soak` (built with the `video`
//! feature).

use std::sync::Arc;

use anyhow::Result;

use fringecast_codec::FrameLayout;
use fringecast_stream::{ServerConfig, SourceSpec, Stream, StreamConfig};

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// A source: sim:SCENE or sim:SCENE@WxH (the virtual rig: sphere, steps, bust; 640×480 unless
    /// a camera size is given), live:RIG.toml (the live rig a rig file names: docs/live-rig.md),
    /// a capture folder, or a
    /// recording (rec.mp4 from --record or `fringecast encode`, replayed as it is, looped);
    /// give it more than once for several streams.
    #[arg(long, default_values_t = vec!["sim:bust".to_string()])]
    pub source: Vec<String>,
    /// Address to serve on (loopback unless told otherwise).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: String,
    /// Frames the virtual rig pre-renders and loops.
    #[arg(long, default_value_t = 60)]
    pub loop_frames: usize,
    /// Frame layout of the encoded video (paper, luma_tiles, paper_mosaic, luma_tiles_dual).
    #[arg(long, default_value = "luma_tiles")]
    pub layout: String,
    /// Require this token on every endpoint (Authorization: Bearer TOKEN or ?token=TOKEN).
    #[arg(long)]
    pub token: Option<String>,
    /// Most WebSocket connections from one address.
    #[arg(long, default_value_t = 128)]
    pub max_clients_per_ip: usize,
    /// Video codec: an h264:… specification (see `fringecast encode --help`) or `png` (lossless
    /// frames, low-latency channel only).
    #[arg(long, default_value = fringecast_stream::pipeline::DEFAULT_VIDEO)]
    pub video: String,
    /// Allow WebSocket upgrades only from this Origin (`https://host[:port]`); repeatable.
    /// Without it, any origin may connect (the token, when set, still applies).
    #[arg(long = "allow-origin", value_name = "ORIGIN")]
    pub allow_origin: Vec<String>,
    /// Record the (first) stream to this MP4, finished on Ctrl-C/SIGTERM.
    #[arg(long)]
    pub record: Option<std::path::PathBuf>,
}

/// The stream options of `serve`, `demo` and `soak`.
pub fn stream_config(
    layout: FrameLayout,
    video: &str,
    record: Option<std::path::PathBuf>,
) -> StreamConfig {
    StreamConfig {
        layout,
        video: (video != "png").then(|| video.to_string()),
        record,
        ..Default::default()
    }
}

/// Serve the sources of `a` until stopped (`serve` and `demo`).
pub fn serve(a: ServeArgs) -> Result<()> {
    let layout = FrameLayout::parse(&a.layout)?;
    let mut streams = Vec::new();
    for s in &a.source {
        tracing::info!("loading source {s}…");
        let record = if streams.is_empty() {
            a.record.clone()
        } else {
            None
        };
        let cfg = stream_config(layout, &a.video, record);
        #[cfg(feature = "rig")]
        let st = match s.strip_prefix("live:") {
            Some(path) => live::start(std::path::Path::new(path), &cfg)?,
            None => Stream::start(&SourceSpec::parse(s, a.loop_frames)?, &cfg)?,
        };
        #[cfg(not(feature = "rig"))]
        let st = Stream::start(&SourceSpec::parse(s, a.loop_frames)?, &cfg)?;
        anyhow::ensure!(
            streams.iter().all(|o: &Stream| o.hub.id != st.hub.id),
            "two sources have the id {:?}",
            st.hub.id
        );
        streams.push(st);
    }
    let hubs: Vec<_> = streams.iter().map(|s| s.hub.clone()).collect();
    let cfg = ServerConfig {
        token: a.token.clone(),
        max_ws_per_ip: a.max_clients_per_ip,
        allowed_origins: a.allow_origin.clone(),
        ..Default::default()
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let token = a.token.clone();
    rt.block_on(fringecast_stream::serve(&a.listen, hubs, cfg, |addr| {
        let q = token
            .as_deref()
            .map(|t| format!("?token={t}"))
            .unwrap_or_default();
        println!(
            "fringecast: serving {} stream(s) at http://{addr}/{q} (Ctrl-C to stop)",
            a.source.len()
        );
    }))?;
    drop(Arc::new(streams));
    Ok(())
}

#[cfg(feature = "rig")]
/// A flag set on the first Ctrl-C (SIGINT) or SIGTERM, for commands that run until stopped.
pub fn stop_on_signal() -> Result<Arc<std::sync::atomic::AtomicBool>> {
    let flag = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let set = flag.clone();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            rt.block_on(async {
                let mut term =
                    match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    {
                        Ok(t) => t,
                        Err(_) => {
                            let _ = tokio::signal::ctrl_c().await;
                            return;
                        }
                    };
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {},
                    _ = term.recv() => {},
                }
            });
            set.store(true, std::sync::atomic::Ordering::Relaxed);
            tracing::info!("stopping…");
        })?;
    Ok(flag)
}

/// `--source live:RIG`: a live rig as a stream source.
#[cfg(feature = "rig")]
pub mod live {
    use std::path::Path;
    use std::time::{Duration, Instant, SystemTime};

    use anyhow::{Context, Result};

    use fringecast_rig::{FrameData, LiveRig, RigFile, SequenceOutcome};
    use fringecast_stream::capture::{CaptureEvent, CaptureImages, CaptureSource, SourceInfo};
    use fringecast_stream::{Stream, StreamConfig, StreamError};

    /// The longest a `next` call keeps retrying dropped sequences before it reports a stall
    /// (the capture stage wants an answer about once a second).
    const MAX_BUSY: Duration = Duration::from_secs(1);

    /// A [`LiveRig`] behind the stream's [`CaptureSource`]: good sequences become frames,
    /// dropped ones are counted and skipped, a camera stall becomes
    /// [`CaptureEvent::Stalled`] with the camera's error (the next calls reopen it).
    pub struct LiveSource {
        rig: LiveRig,
        info: SourceInfo,
        images: Vec<FrameData>,
        index: u64,
        /// Sequences dropped since the stream started.
        pub dropped: u64,
    }

    impl LiveSource {
        pub fn open(path: &Path) -> Result<Self> {
            let file = RigFile::load(path)?;
            let rig =
                LiveRig::open(&file).with_context(|| format!("opening {}", path.display()))?;
            let (width, height) = rig.camera.size();
            let bit_depth = match file.camera.pixel_format.as_deref() {
                None => 8,
                Some(f) if f.ends_with('8') => 8,
                Some(_) => 16,
            };
            // a nominal rate until frames flow: settle + one refresh per image
            let per_image =
                file.sync.settle_ms / 1e3 + rig.projector.refresh_period().as_secs_f64();
            let fps = 1.0 / (per_image * file.patterns.image_count().max(1) as f64).max(1e-3);
            let info = SourceInfo {
                calibration: file.calibration.clone(),
                patterns: file.patterns.clone(),
                width,
                height,
                bayer: None,
                fps,
                bit_depth,
            };
            Ok(Self {
                rig,
                info,
                images: Vec::new(),
                index: 0,
                dropped: 0,
            })
        }

        fn fill(&mut self, out: &mut CaptureImages) {
            let depth = match self.images.first() {
                Some(FrameData::U16(_)) => 16,
                _ => 8,
            };
            match out.buffers_mut(depth) {
                fringecast_io::FrameBuffers::U8(b) => {
                    b.resize(self.images.len(), Vec::new());
                    for (dst, src) in b.iter_mut().zip(&self.images) {
                        if let FrameData::U8(p) = src {
                            dst.clear();
                            dst.extend_from_slice(p.as_slice());
                        }
                    }
                }
                fringecast_io::FrameBuffers::U16(b) => {
                    b.resize(self.images.len(), Vec::new());
                    for (dst, src) in b.iter_mut().zip(&self.images) {
                        if let FrameData::U16(p) = src {
                            dst.clear();
                            dst.extend_from_slice(p.as_slice());
                        }
                    }
                }
            }
        }
    }

    impl CaptureSource for LiveSource {
        fn info(&self) -> &SourceInfo {
            &self.info
        }

        fn next(&mut self, out: &mut CaptureImages) -> Result<CaptureEvent, StreamError> {
            let start = Instant::now();
            loop {
                let outcome = self
                    .rig
                    .next_sequence(&mut self.images)
                    .map_err(|e| StreamError::Config(format!("live rig: {e}")))?;
                match outcome {
                    SequenceOutcome::Good(_) => {
                        self.fill(out);
                        let index = self.index;
                        self.index += 1;
                        return Ok(CaptureEvent::Frame {
                            index,
                            captured_at: SystemTime::now(),
                        });
                    }
                    SequenceOutcome::Dropped(rep, why) => {
                        self.dropped += 1;
                        tracing::debug!("live rig: sequence {} dropped: {why}", rep.sequence);
                        if start.elapsed() >= MAX_BUSY {
                            return Ok(CaptureEvent::Stalled {
                                reason: format!("every sequence for a second was dropped: {why}"),
                            });
                        }
                    }
                    SequenceOutcome::Stalled(e) => {
                        return Ok(CaptureEvent::Stalled {
                            reason: e.to_string(),
                        })
                    }
                }
            }
        }
    }

    /// Start a stream over the live rig of `path`, named after the rig file (`live-NAME`).
    pub fn start(path: &Path, cfg: &StreamConfig) -> Result<Stream> {
        let src = LiveSource::open(path)?;
        let name = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("rig")
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' {
                    c
                } else {
                    '_'
                }
            })
            .collect::<String>();
        Ok(Stream::start_source(
            format!("live-{name}"),
            Box::new(src),
            cfg,
        )?)
    }
}
