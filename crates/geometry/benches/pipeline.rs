//! Per-frame sensing path at 640×480 on the default virtual rig: each stage and the whole
//! path (six 8-bit images → absolute phase → XYZ + texture).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};

use fringecast_core::{CfaPattern, FringeAxis, PatternSet, PhaseShiftGroup};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig, TriangulationMaps};
use fringecast_phase::demosaic::demosaic_mhc;
use fringecast_phase::unwrap::{jump_fix, two_frequency, Direction, TwoFrequency};
use fringecast_phase::wrap::{wrap, ShiftTable, Wrapped};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

fn bench(c: &mut Criterion) {
    let rig = default_rig();
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let (w, h) = (640usize, 480usize);
    let n = w * h;
    let frame = Renderer::new(&rig, &set, RenderOptions::default())
        .expect("rig")
        .render(&SceneKind::Bust.build(0.0), 0);
    let imgs: Vec<&[u8]> = frame.images.iter().map(|p| p.as_slice()).collect();
    let mut g = c.benchmark_group("sensing_640x480");
    g.throughput(Throughput::Elements(1));

    let table = ShiftTable::new(&PhaseShiftGroup::new(FringeAxis::X, 36.0, 3)).expect("group");
    let (mut p, mut a, mut m) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    g.bench_function("wrapped_phase_one_group", |b| {
        b.iter(|| {
            wrap(
                &table,
                &imgs[..3],
                w,
                255.0,
                Wrapped {
                    phase: &mut p,
                    amplitude: &mut a,
                    mean: &mut m,
                },
            )
        })
    });

    let reference: Vec<f32> = p.iter().map(|v| v - 1.0).collect();
    let params = TwoFrequency::new(36.0, 380.0, Direction::Increasing).expect("periods");
    let mut abs = vec![0f32; n];
    g.bench_function("unwrap_two_frequency", |b| {
        b.iter(|| two_frequency(&params, &p, &p, &reference, &mut abs))
    });

    let mut fixed = vec![0f32; n];
    g.bench_function("jump_fix_3x3", |b| {
        b.iter(|| jump_fix(&abs, w, h, &mut fixed))
    });

    let maps = TriangulationMaps::new(&rig, FringeAxis::X).expect("maps");
    let phase: Vec<f32> = (0..n).map(|i| 60.0 + (i % w) as f32 * 0.2).collect();
    let mut xyz = vec![0f32; 3 * n];
    g.bench_function("phase_to_xyz", |b| {
        b.iter(|| maps.phase_to_xyz(&phase, 36.0 / std::f32::consts::TAU, &mut xyz))
    });

    let mut rgb = vec![0u8; 3 * n];
    g.bench_function("demosaic_mhc", |b| {
        b.iter(|| demosaic_mhc(&m, w, h, CfaPattern::Rggb, 1.0, &mut rgb))
    });

    let mut rec =
        Reconstructor::new(&rig, &set, w, h, None, SensorConfig::default()).expect("reconstructor");
    let mut out = Frame3d::new(w, h);
    g.bench_function("whole_path_six_images_to_xyz_texture", |b| {
        b.iter(|| rec.process(&imgs, &mut out))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
