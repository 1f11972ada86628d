//! A plain loop of the fused fast path on one virtual-rig frame (640×480, the `bust` scene,
//! two-frequency fringes), for profilers: `RAYON_NUM_THREADS=1 cargo run --release -p
//! fringecast-geometry --example fast_path_loop -- 3000` then `perf record` the binary. Prints
//! the median, 10th percentile and fastest time per frame.

use std::time::Instant;

use fringecast_core::{FringeAxis, PatternSet};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let iters: usize = match std::env::args().nth(1) {
        Some(a) => a
            .parse()
            .map_err(|_| format!("{a:?}: expected an iteration count"))?,
        None => 1000,
    };
    let rig = default_rig();
    let (w, h) = (rig.camera.width, rig.camera.height);
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let frame =
        Renderer::new(&rig, &set, RenderOptions::default())?.render(&SceneKind::Bust.build(0.0), 0);
    let imgs: Vec<&[u8]> = frame.images.iter().map(|p| p.as_slice()).collect();
    let mut rec = Reconstructor::new(&rig, &set, w, h, None, SensorConfig::default())?;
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
