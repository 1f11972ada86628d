//! Ground-truth accuracy of the whole sensing path on the default virtual rig (σ = 1 DN).
//!
//! The noise-propagated bound: for three-step phase shifting with independent noise σ per
//! image, the wrapped phase has standard deviation `σ_φ = √(2/3) · σ_eff / I''` (I'' the fringe
//! amplitude), where `σ_eff² = σ² + 1/12` adds 8-bit quantisation. The projector coordinate
//! error is `σ_c = σ_φ · T1 / 2π`, and the 3D error `σ_X = σ_c · |dX/dc|` with the rig's
//! per-pixel sensitivity. The bound reported is the RMS of `σ_X` over the compared pixels,
//! using the true (noise-free) amplitude measured from a noise-free render.

use fringecast_core::{FringeAxis, PatternSet};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

struct Score {
    rms: f64,
    bound: f64,
    gross: usize,
    compared: usize,
    coverage: f64,
}

/// The score of `scene` over `frames` with the sensing defaults, or with the amplitude limit
/// `min_amplitude` (DN) when given.
fn score(scene: SceneKind, frames: &[f64], fast: bool, min_amplitude: Option<f32>) -> Score {
    let rig = default_rig();
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let (w, h) = (640, 480);
    let noisy = Renderer::new(&rig, &set, RenderOptions::default()).unwrap();
    let clean = Renderer::new(
        &rig,
        &set,
        RenderOptions {
            noise: 0.0,
            ..Default::default()
        },
    )
    .unwrap();
    let base = SensorConfig::default();
    let min_amplitude = min_amplitude.unwrap_or(base.min_amplitude);
    let cfg = SensorConfig {
        fast,
        min_amplitude,
        ..base
    };
    let mut rec = Reconstructor::new(&rig, &set, w, h, None, cfg).unwrap();
    assert_eq!(rec.uses_fast_path(), fast);
    let mut rec_clean = Reconstructor::new(
        &rig,
        &set,
        w,
        h,
        None,
        SensorConfig {
            fast: false,
            min_amplitude,
            ..Default::default()
        },
    )
    .unwrap();
    let mut out = Frame3d::new(w, h);
    let mut out_clean = Frame3d::new(w, h);
    let (mut se, mut sb, mut gross, mut compared, mut eligible, mut got) =
        (0.0, 0.0, 0, 0, 0usize, 0usize);
    let sigma_eff = (1.0f64 + 1.0 / 12.0).sqrt();
    for (fi, &t) in frames.iter().enumerate() {
        let s = scene.build(t);
        let f = noisy.render(&s, fi as u64);
        let fc = clean.render(&s, fi as u64);
        let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
        rec.process(&imgs, &mut out).unwrap();
        let imgs_c: Vec<&[u8]> = fc.images.iter().map(|p| p.as_slice()).collect();
        rec_clean.process(&imgs_c, &mut out_clean).unwrap();
        let amp = rec_clean.high_amplitude();
        let edge = fringecast_testkit::near_depth_edge(&f.truth_xyz, w, h, 2);
        for i in 0..w * h {
            if f.lit[i] != 255 || edge[i] {
                continue;
            }
            eligible += 1;
            let p = &out.xyz[3 * i..3 * i + 3];
            if !p[2].is_finite() {
                continue;
            }
            got += 1;
            let t = &f.truth_xyz[3 * i..3 * i + 3];
            let e2: f64 = (0..3).map(|k| ((p[k] - t[k]) as f64).powi(2)).sum();
            if e2.sqrt() > 1.0 {
                gross += 1;
                continue;
            }
            let c = out.phase[i] as f64 * 36.0 / (2.0 * std::f64::consts::PI);
            let sens = rec.maps().sensitivity(i, c);
            let sigma_c = (2.0f64 / 3.0).sqrt() * sigma_eff / amp[i] as f64 * 36.0
                / (2.0 * std::f64::consts::PI);
            se += e2;
            sb += (sigma_c * sens).powi(2);
            compared += 1;
        }
    }
    Score {
        rms: (se / compared as f64).sqrt(),
        bound: (sb / compared as f64).sqrt(),
        gross,
        compared,
        coverage: got as f64 / eligible as f64,
    }
}

fn check(scene: SceneKind, frames: &[f64]) {
    for fast in [true, false] {
        check_one(scene, frames, fast);
    }
}

fn check_one(scene: SceneKind, frames: &[f64], fast: bool) {
    let s = score(scene, frames, fast, None);
    eprintln!(
        "{} ({}): RMS {:.4} mm, bound {:.4} mm, ratio {:.3}, gross {} of {} ({:.5} %), coverage {:.3} %",
        scene.name(),
        if fast { "fast path" } else { "scalar oracle" },
        s.rms,
        s.bound,
        s.rms / s.bound,
        s.gross,
        s.compared,
        100.0 * s.gross as f64 / s.compared as f64,
        100.0 * s.coverage
    );
    assert!(
        s.rms <= 1.2 * s.bound,
        "RMS {} above 1.2 × bound {}",
        s.rms,
        s.bound
    );
    // The RMS bound is pulled up by dark and grazing pixels; a white surface facing the rig at
    // 700 mm has a bound of about 0.053 mm.
    assert!(
        s.bound > 0.03 && s.bound < 0.15,
        "bound {} far from the expected 0.05–0.1 mm",
        s.bound
    );
    assert!(
        (s.gross as f64) < 1e-4 * s.compared as f64,
        "{} gross errors in {}",
        s.gross,
        s.compared
    );
    assert!(s.coverage >= 0.97, "coverage {}", s.coverage);
}

#[test]
fn sphere_meets_the_noise_bound() {
    check(SceneKind::Sphere, &[0.0, 0.7]);
}

#[test]
fn steps_meet_the_noise_bound() {
    check(SceneKind::Steps, &[0.0]);
}

#[test]
fn bust_meets_the_noise_bound() {
    check(SceneKind::Bust, &[0.0, 0.9]);
}

/// The sample noise σ (DN) estimated from a capture's unlit pixels: there the three-step
/// amplitude `B = √(3(I₁−I₃)² + (2I₂−I₁−I₃)²) / 3` of the first group is noise only, Rayleigh
/// with scale `√(2/3) σ`, whose median is `√(2 ln 2) · √(2/3) σ = 0.961 σ`.
fn sigma_from_unlit(scene: SceneKind) -> f64 {
    let rig = default_rig();
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let r = Renderer::new(&rig, &set, RenderOptions::default()).unwrap();
    let f = r.render(&scene.build(0.0), 0);
    let [a, b, c] = [0, 1, 2].map(|k| f.images[k].as_slice());
    let mut amps: Vec<f64> = (0..a.len())
        .filter(|&i| f.lit[i] != 255)
        .map(|i| {
            let (i1, i2, i3) = (a[i] as f64, b[i] as f64, c[i] as f64);
            (3.0 * (i1 - i3).powi(2) + (2.0 * i2 - i1 - i3).powi(2)).sqrt() / 3.0
        })
        .collect();
    amps.sort_by(f64::total_cmp);
    eprintln!(
        "{}: {} pixels the projector does not light",
        scene.name(),
        amps.len()
    );
    amps.get(amps.len() / 2).map_or(f64::NAN, |m| m / 0.961)
}

/// The measurement behind the sensing default (BENCHMARKS.md, "Sensing defaults"): valid and
/// gross-error fractions at amplitude limits of 8, 10, 12, 13, 14 and 15 DN and the unlit pixels' noise.
/// `cargo test --workspace --locked --test accuracy -- --ignored --nocapture`
#[test]
#[ignore = "a measurement, not a check"]
fn amplitude_limit_sweep() {
    for scene in [SceneKind::Sphere, SceneKind::Steps, SceneKind::Bust] {
        eprintln!(
            "{}: σ from the unlit pixels {:.3} DN",
            scene.name(),
            sigma_from_unlit(scene)
        );
    }
    let scenes: [(SceneKind, &[f64]); 3] = [
        (SceneKind::Sphere, &[0.0, 0.7]),
        (SceneKind::Steps, &[0.0]),
        (SceneKind::Bust, &[0.0, 0.9]),
    ];
    for limit in [8.0f32, 10.0, 12.0, 13.0, 14.0, 15.0] {
        for (scene, frames) in scenes {
            let s = score(scene, frames, true, Some(limit));
            eprintln!(
                "| {limit} DN | {} | {:.3} % | {} of {} = {:.2e} | {:.4} | {:.4} | {:.3} |",
                scene.name(),
                100.0 * s.coverage,
                s.gross,
                s.compared,
                s.gross as f64 / s.compared as f64,
                s.rms,
                s.bound,
                s.rms / s.bound
            );
        }
    }
}
