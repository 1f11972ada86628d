//! Ground-truth accuracy of absolute-coding sets (no geometric constraint) on the default
//! virtual rig (σ = 1 DN): Gray code + phase shifting and three-frequency hierarchical
//! unwrapping, through [`Sensor`] (which picks [`fringecast_geometry::AbsoluteReconstructor`]).
//!
//! The bounds are the foundation's (`tests/accuracy.rs`): with a finest period of 36 px and
//! three steps the noise-propagated RMS bound over these scenes is 0.03–0.15 mm; gross errors
//! (> 1 mm) below 10⁻⁴ of the compared pixels; coverage of lit, non-edge pixels ≥ 97 %.

use fringecast_core::{FringeAxis, GrayCodeGroup, PatternGroup, PatternSet, PhaseShiftGroup};
use fringecast_geometry::{Frame3d, Sensor, SensorConfig};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

fn ps(t: f64) -> PatternGroup {
    PatternGroup::PhaseShift(PhaseShiftGroup::new(FringeAxis::X, t, 3))
}

fn run(set: &PatternSet, scene: SceneKind) -> (f64, usize, usize, f64) {
    let rig = default_rig();
    let (w, h) = (640, 480);
    let r = Renderer::new(&rig, set, RenderOptions::default()).unwrap();
    let mut sensor = Sensor::new(&rig, set, w, h, None, SensorConfig::default()).unwrap();
    assert!(matches!(sensor, Sensor::Absolute(_)));
    let f = r.render(&scene.build(0.0), 0);
    let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
    let mut out = Frame3d::new(w, h);
    sensor.process(&imgs, &mut out).unwrap();
    let (mut se, mut compared, mut gross, mut eligible, mut got) = (0.0, 0, 0, 0usize, 0usize);
    for i in 0..w * h {
        let (x, y) = (i % w, i / w);
        if f.lit[i] != 255 || x < 3 || y < 3 || x + 3 >= w || y + 3 >= h {
            continue;
        }
        // skip depth edges (a 5×5 neighbourhood with a z step over 3 mm or no surface)
        let z = f.truth_xyz[3 * i + 2];
        let edge = (y - 2..=y + 2).any(|yy| {
            (x - 2..=x + 2).any(|xx| {
                let zn = f.truth_xyz[3 * (yy * w + xx) + 2];
                !zn.is_finite() || (zn - z).abs() > 3.0
            })
        });
        if edge {
            continue;
        }
        eligible += 1;
        let p = &out.xyz[3 * i..3 * i + 3];
        if !p[2].is_finite() {
            continue;
        }
        got += 1;
        let e2: f64 = (0..3)
            .map(|k| ((p[k] - f.truth_xyz[3 * i + k]) as f64).powi(2))
            .sum();
        if e2.sqrt() > 1.0 {
            gross += 1;
            continue;
        }
        se += e2;
        compared += 1;
    }
    (
        (se / compared as f64).sqrt(),
        gross,
        compared,
        got as f64 / eligible as f64,
    )
}

fn check(name: &str, set: &PatternSet) {
    for scene in [SceneKind::Sphere, SceneKind::Steps] {
        let (rms, gross, compared, coverage) = run(set, scene);
        eprintln!(
            "{name}, {}: RMS {rms:.4} mm, gross {gross} of {compared}, coverage {:.2} %",
            scene.name(),
            100.0 * coverage
        );
        assert!(
            rms < 0.15,
            "{name}: RMS {rms} mm above the foundation's bound"
        );
        assert!(
            (gross as f64) < 1e-4 * compared as f64,
            "{name}: {gross} gross errors in {compared}"
        );
        assert!(coverage >= 0.97, "{name}: coverage {coverage}");
    }
}

#[test]
fn gray_code_plus_phase_shift_reconstructs_within_the_bound() {
    let set = PatternSet {
        projector_width: 1140,
        projector_height: 912,
        groups: vec![
            PatternGroup::GrayCode(GrayCodeGroup::new(FringeAxis::X, 5, 36.0)),
            ps(36.0),
            PatternGroup::White,
            PatternGroup::Black,
        ],
    };
    check("Gray code (5 bits, 36 px) + 3-step T = 36", &set);
}

#[test]
fn three_frequency_reconstructs_within_the_bound() {
    let set = PatternSet {
        projector_width: 1140,
        projector_height: 912,
        groups: vec![ps(1200.0), ps(150.0), ps(36.0)],
    };
    check("three-frequency T = 1200, 150, 36", &set);
}
