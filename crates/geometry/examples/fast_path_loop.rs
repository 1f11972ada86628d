//! A plain loop of the fused fast path on one virtual-rig frame (640×480, the `bust` scene,
//! two-frequency fringes), for profilers: `RAYON_NUM_THREADS=1 cargo run --release -p
//! fringecast-geometry --example fast_path_loop -- 3000` then `perf record` the binary. Prints
//! the median, 10th percentile and fastest time per frame. A second argument `WxH` changes the
//! camera size (same field of view across the width).

use std::time::Instant;

use fringecast_core::{FringeAxis, PatternSet};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_sim::render::Renderer;
use fringecast_sim::{rig_with_camera, RenderOptions, SceneKind};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let iters: usize = match std::env::args().nth(1) {
        Some(a) => a
            .parse()
            .map_err(|_| format!("{a:?}: expected an iteration count"))?,
        None => 1000,
    };
    let (w, h) = match std::env::args().nth(2) {
        Some(a) => a
            .split_once('x')
            .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
            .filter(|&(w, h): &(usize, usize)| w >= 16 && h >= 16)
            .ok_or_else(|| format!("{a:?}: expected a camera size WxH, at least 16x16"))?,
        None => (640, 480),
    };
    let rig = rig_with_camera(w, h);
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let frame =
        Renderer::new(&rig, &set, RenderOptions::default())?.render(&SceneKind::Bust.build(0.0), 0);
    let imgs: Vec<&[u8]> = frame.images.iter().map(|p| p.as_slice()).collect();
    // FAST_PATH_KERNELS=avx2 (or portable) picks the slower kernel sets, for comparison
    let cfg = match std::env::var("FAST_PATH_KERNELS").as_deref() {
        Ok("avx2") => SensorConfig {
            avx512: false,
            ..SensorConfig::default()
        },
        Ok("portable") => SensorConfig {
            simd: false,
            ..SensorConfig::default()
        },
        _ => SensorConfig::default(),
    };
    let mut rec = Reconstructor::new(&rig, &set, w, h, None, cfg)?;
    let mut out = Frame3d::new(w, h);
    let mut t = Vec::with_capacity(iters.max(1));
    for _ in 0..iters.max(1) {
        let s = Instant::now();
        rec.process(&imgs, &mut out)?;
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(f64::total_cmp);
    println!(
        "{} frames of {w}×{h}: median {:.3} ms, p10 {:.3} ms, fastest {:.3} ms",
        t.len(),
        t[t.len() / 2],
        t[t.len() / 10],
        t[0]
    );
    Ok(())
}
