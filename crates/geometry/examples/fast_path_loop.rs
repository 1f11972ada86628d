//! Runs the fused fast path in a loop (for profilers): `cargo run --release --example
//! fast_path_loop -p fringecast-geometry -- [iterations]`.

use fringecast_core::{FringeAxis, PatternSet};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

fn main() {
    let iters: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(500);
    let rig = default_rig();
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let f = Renderer::new(&rig, &set, RenderOptions::default())
        .expect("rig")
        .render(&SceneKind::Bust.build(0.0), 0);
    let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
    let mut rec = Reconstructor::new(&rig, &set, 640, 480, None, SensorConfig::default())
        .expect("reconstructor");
    let mut out = Frame3d::new(640, 480);
    // the median and the minimum of per-frame times (the minimum is robust on a shared machine)
    let mut times: Vec<f64> = (0..iters)
        .map(|_| {
            let t = std::time::Instant::now();
            rec.process(&imgs, &mut out).expect("frame");
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    let (med, min) = (times[times.len() / 2], times[0]);
    println!(
        "median {med:.3} ms/frame ({:.0} frames/s), min {min:.3} ms ({:.0} frames/s)",
        1e3 / med,
        1e3 / min
    );
}
