//! The live pipeline: a looped virtual-rig sequence reconstructed at its frame rate on its own
//! thread, publishing the latest frame.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use fringecast_core::{FringeAxis, PatternSet, Plane};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

use crate::StreamError;

/// What to run.
#[derive(Clone, Debug)]
pub struct LiveConfig {
    pub scene: SceneKind,
    /// Frames in the pre-rendered loop.
    pub loop_frames: usize,
    pub fps: f64,
}

impl Default for LiveConfig {
    fn default() -> Self {
        Self {
            scene: SceneKind::Bust,
            loop_frames: 30,
            fps: 30.0,
        }
    }
}

/// The latest published frame.
#[derive(Clone, Debug, Default)]
pub struct Snapshot {
    pub frame: u64,
    pub width: usize,
    pub height: usize,
    pub texture_png: Vec<u8>,
    pub depth_png: Vec<u8>,
    pub valid: usize,
    pub z_range: (f32, f32),
    pub process_ms: f64,
}

/// A running pipeline.
#[derive(Debug)]
pub struct LivePipeline {
    pub latest: Arc<RwLock<Snapshot>>,
    pub frames: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// Colour-code depth (near = warm) into RGB8, black where invalid.
pub fn depth_colormap(xyz: &[f32], out: &mut Vec<u8>) -> (f32, f32) {
    let zs = xyz.chunks_exact(3).map(|p| p[2]).filter(|z| z.is_finite());
    let (lo, hi) = zs.fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), z| {
        (a.min(z), b.max(z))
    });
    out.clear();
    for p in xyz.chunks_exact(3) {
        if p[2].is_finite() && hi > lo {
            let t = ((p[2] - lo) / (hi - lo)).clamp(0.0, 1.0);
            let r = (255.0 * (1.0 - t)) as u8;
            let g = (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8;
            let b = (255.0 * t) as u8;
            out.extend_from_slice(&[r, g, b]);
        } else {
            out.extend_from_slice(&[0, 0, 0]);
        }
    }
    (lo, hi)
}

impl LivePipeline {
    /// Pre-render the loop (this takes a few seconds) and start the pipeline thread.
    pub fn start(cfg: LiveConfig) -> Result<Self, StreamError> {
        if cfg.loop_frames == 0 || !(cfg.fps > 0.0 && cfg.fps <= 1000.0) {
            return Err(StreamError::Config(format!(
                "loop of {} frames at {} fps: expected at least one frame and 0–1000 fps",
                cfg.loop_frames, cfg.fps
            )));
        }
        let rig = default_rig();
        let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
        let renderer = Renderer::new(&rig, &set, RenderOptions::default())?;
        let (w, h) = (rig.camera.width, rig.camera.height);
        let captures: Vec<Vec<Plane<u8>>> = (0..cfg.loop_frames)
            .map(|i| {
                renderer
                    .render(&cfg.scene.build(i as f64 / cfg.fps), i as u64)
                    .images
            })
            .collect();
        let mut rec = Reconstructor::new(&rig, &set, w, h, None, SensorConfig::default())?;
        let latest = Arc::new(RwLock::new(Snapshot::default()));
        let frames = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (l2, f2, s2) = (latest.clone(), frames.clone(), stop.clone());
        let period = Duration::from_secs_f64(1.0 / cfg.fps);
        let thread = std::thread::Builder::new()
            .name("fringecast-live".into())
            .spawn(move || {
                let mut out = Frame3d::new(w, h);
                let mut depth = Vec::new();
                let mut next = Instant::now();
                let mut i = 0u64;
                while !s2.load(Ordering::Relaxed) {
                    let t0 = Instant::now();
                    let imgs: Vec<&[u8]> = captures[(i as usize) % captures.len()]
                        .iter()
                        .map(|p| p.as_slice())
                        .collect();
                    let stats = match rec.process(&imgs, &mut out) {
                        Ok(s) => s,
                        Err(e) => {
                            tracing::error!("live pipeline stopped: {e}");
                            return;
                        }
                    };
                    let process_ms = t0.elapsed().as_secs_f64() * 1e3;
                    let z_range = depth_colormap(&out.xyz, &mut depth);
                    // Images for the page at a few Hz only: PNG encoding is not the pipeline's job.
                    if i % 10 == 0 {
                        let tex = fringecast_io::image::encode_png8(w, h, 3, &out.texture, true)
                            .unwrap_or_default();
                        let dep = fringecast_io::image::encode_png8(w, h, 3, &depth, true)
                            .unwrap_or_default();
                        if let Ok(mut s) = l2.write() {
                            *s = Snapshot {
                                frame: i,
                                width: w,
                                height: h,
                                texture_png: tex,
                                depth_png: dep,
                                valid: stats.valid,
                                z_range,
                                process_ms,
                            };
                        }
                    }
                    f2.store(i + 1, Ordering::Relaxed);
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
        Ok(Self {
            latest,
            frames,
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for LivePipeline {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
