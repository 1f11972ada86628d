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
        projector_pixels: Default::default(),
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
        projector_pixels: Default::default(),
        groups: vec![ps(1200.0), ps(150.0), ps(36.0)],
    };
    check("three-frequency T = 1200, 150, 36", &set);
}

// ---- issue 20: new kinds, robust orders, axis choice ----

use fringecast_core::{Calibration, TemporalUnwrap, ThresholdSource};
use fringecast_phase::correspondence::ManifestCheck;
use fringecast_sim::vertical_baseline_rig;

/// `run` with a rig, render options and sensor options of one's own; also returns the
/// sensor's axis and its frame stats.
fn run_on(
    rig: &Calibration,
    set: &PatternSet,
    scene: SceneKind,
    opts: RenderOptions,
    cfg: SensorConfig,
) -> (
    (f64, usize, usize, f64),
    FringeAxis,
    fringecast_geometry::FrameStats,
) {
    let (w, h) = (640, 480);
    let r = Renderer::new(rig, set, opts).unwrap();
    let mut sensor = Sensor::new(rig, set, w, h, None, cfg).unwrap();
    let f = r.render(&scene.build(0.0), 0);
    let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
    let mut out = Frame3d::new(w, h);
    let stats = sensor.process(&imgs, &mut out).unwrap();
    assert_eq!(
        stats.valid,
        out.valid_count(),
        "valid counts triangulated points"
    );
    let (mut se, mut compared, mut gross, mut eligible, mut got) = (0.0, 0, 0, 0usize, 0usize);
    for i in 0..w * h {
        let (x, y) = (i % w, i / w);
        if f.lit[i] != 255 || x < 3 || y < 3 || x + 3 >= w || y + 3 >= h {
            continue;
        }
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
        (
            (se / compared as f64).sqrt(),
            gross,
            compared,
            got as f64 / eligible as f64,
        ),
        sensor.axis(),
        stats,
    )
}

fn check_on(name: &str, rig: &Calibration, set: &PatternSet, opts: RenderOptions) {
    for scene in [SceneKind::Sphere, SceneKind::Steps] {
        let ((rms, gross, compared, coverage), axis, st) =
            run_on(rig, set, scene, opts.clone(), SensorConfig::default());
        eprintln!(
            "{name}, {}: RMS {rms:.4} mm, gross {gross} of {compared}, coverage {:.2} %, axis \
             {axis:?}, {st:?}",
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

fn gc(bits: usize, cell: f64) -> GrayCodeGroup {
    GrayCodeGroup::new(FringeAxis::X, bits, cell)
}

fn with_refs(mut groups: Vec<PatternGroup>) -> PatternSet {
    groups.push(PatternGroup::White);
    groups.push(PatternGroup::Black);
    PatternSet {
        projector_width: 1140,
        projector_height: 912,
        projector_pixels: Default::default(),
        groups,
    }
}

#[test]
fn shifted_and_complementary_gray_codes_reconstruct_within_the_bound() {
    let shifted = with_refs(vec![
        PatternGroup::GrayCode(GrayCodeGroup {
            offset: -18.0,
            ..gc(6, 36.0)
        }),
        ps(36.0),
    ]);
    check_on(
        "shifted Gray code (6 bits, offset −18) + 3-step T = 36",
        &default_rig(),
        &shifted,
        RenderOptions::default(),
    );
    let complementary = with_refs(vec![PatternGroup::GrayCode(gc(7, 18.0)), ps(36.0)]);
    check_on(
        "complementary Gray code (7 bits of 18 px) + 3-step T = 36",
        &default_rig(),
        &complementary,
        RenderOptions::default(),
    );
}

#[test]
fn gray_thresholds_from_the_phase_reconstruct_within_the_bound() {
    for from in [ThresholdSource::PhaseMean, ThresholdSource::PhaseEnvelope] {
        let set = PatternSet {
            projector_width: 1140,
            projector_height: 912,
            projector_pixels: Default::default(),
            groups: vec![
                PatternGroup::GrayCode(GrayCodeGroup {
                    inverse: fringecast_core::InverseLayout::None,
                    threshold_from: from,
                    ..gc(5, 36.0)
                }),
                ps(36.0),
            ],
        };
        check_on(
            &format!("Gray code thresholded by {from:?}"),
            &default_rig(),
            &set,
            RenderOptions::default(),
        );
    }
}

#[test]
fn heterodyne_and_number_theoretic_reconstruct_within_the_bound() {
    // fringe counts 32, 28, 25 across the 1140 px: beats 4 and 3, then 1
    let het = PatternSet {
        projector_width: 1140,
        projector_height: 912,
        projector_pixels: Default::default(),
        groups: vec![ps(1140.0 / 32.0), ps(1140.0 / 28.0), ps(1140.0 / 25.0)],
    };
    check("three-frequency heterodyne (counts 32, 28, 25)", &het);
    let mut g = PhaseShiftGroup::new(FringeAxis::X, 1140.0 / 32.0, 3);
    g.unwrap = Some(TemporalUnwrap::NumberTheoretic);
    let nt = PatternSet {
        projector_width: 1140,
        projector_height: 912,
        projector_pixels: Default::default(),
        groups: vec![
            PatternGroup::PhaseShift(g),
            ps(1140.0 / 27.0),
            ps(1140.0 / 23.0),
        ],
    };
    check("number-theoretic (counts 32, 27, 23)", &nt);
}

/// Real captures' code bits are read with unequal bright/dark margins (a dim bright level
/// against the white/black midpoint) and blur: plain inside-the-cell orders give whole-period
/// errors next to the code edges; the spatial order check removes them.
#[test]
fn unequal_code_margins_with_blur_give_no_period_errors() {
    let set = with_refs(vec![
        PatternGroup::GrayCode(GrayCodeGroup {
            inverse: fringecast_core::InverseLayout::None,
            ..gc(5, 36.0)
        }),
        ps(36.0),
    ]);
    let opts = RenderOptions {
        blur: 2.5,
        code_levels: (0.0, 0.7),
        ..RenderOptions::default()
    };
    // whole-period errors: decoded projector x more than T/2 from the truth
    let period_errors = |scene: SceneKind, spatial_order: bool| {
        let rig = default_rig();
        let (w, h) = (640, 480);
        let r = Renderer::new(&rig, &set, opts.clone()).unwrap();
        let f = r.render(&scene.build(0.0), 0);
        let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
        let dc = fringecast_phase::correspondence::DecodeConfig {
            spatial_order,
            manifest_check: ManifestCheck::Warn,
            ..Default::default()
        };
        let mut d = fringecast_phase::correspondence::Decoder::new(&set, w, h, dc).unwrap();
        let mut c = fringecast_phase::correspondence::Correspondence::default();
        d.decode(&imgs, &mut c).unwrap();
        let x = c.x.unwrap();
        let (mut errors, mut inner, mut n) = (0, 0, 0);
        #[allow(clippy::needless_range_loop)] // lit, x and the truth read at i
        for i in 0..w * h {
            if f.lit[i] != 255 || !x[i].is_finite() {
                continue;
            }
            let p = rig.extrinsics.apply([
                f.truth_xyz[3 * i] as f64,
                f.truth_xyz[3 * i + 1] as f64,
                f.truth_xyz[3 * i + 2] as f64,
            ]);
            let Some((u, _)) = rig.projector.project(p) else {
                continue;
            };
            n += 1;
            if (x[i] as f64 - u).abs() > 18.0 {
                errors += 1;
                let (px, py) = (i % w, i / w);
                let z = f.truth_xyz[3 * i + 2];
                let edge = px < 3
                    || py < 3
                    || px + 3 >= w
                    || py + 3 >= h
                    || (py - 2..=py + 2).any(|yy| {
                        (px - 2..=px + 2).any(|xx| {
                            let zn = f.truth_xyz[3 * (yy * w + xx) + 2];
                            !zn.is_finite() || (zn - z).abs() > 3.0
                        })
                    });
                if !edge {
                    inner += 1;
                }
            }
        }
        (errors, inner, n, c.stats[0])
    };
    for scene in [SceneKind::Sphere, SceneKind::Steps] {
        let (off, off_inner, n_off, _) = period_errors(scene, false);
        let (on, on_inner, n_on, st) = period_errors(scene, true);
        eprintln!(
            "unequal margins + blur, {}: whole-period errors {off} of {n_off} ({off_inner} away \
             from depth edges) without the spatial order check, {on} of {n_on} ({on_inner}) \
             with it ({st:?})",
            scene.name()
        );
        assert!(off_inner > 20, "the failure is reproduced ({off_inner})");
        // away from depth edges (mixed pixels at silhouettes are the erosion's business)
        assert_eq!(on_inner, 0, "whole-period errors remain");
        let ((rms, gross, compared, coverage), _, _) = run_on(
            &default_rig(),
            &set,
            scene,
            opts.clone(),
            SensorConfig::default(),
        );
        eprintln!(
            "unequal margins + blur, {}: RMS {rms:.4} mm, gross {gross} of {compared}, \
             coverage {:.2} %",
            scene.name(),
            100.0 * coverage
        );
        assert!(rms < 0.15, "RMS {rms}");
        assert!(
            (gross as f64) < 1e-4 * compared as f64,
            "{gross} gross errors"
        );
        assert!(coverage >= 0.97, "coverage {coverage}");
    }
}

#[test]
fn a_vertical_baseline_rig_triangulates_with_y() {
    let rig = vertical_baseline_rig();
    let set = PatternSet {
        projector_width: 1140,
        projector_height: 912,
        projector_pixels: Default::default(),
        groups: vec![
            PatternGroup::GrayCode(gc(5, 36.0)),
            ps(36.0),
            PatternGroup::GrayCode(GrayCodeGroup::new(FringeAxis::Y, 5, 36.0)),
            PatternGroup::PhaseShift(PhaseShiftGroup::new(FringeAxis::Y, 36.0, 3)),
            PatternGroup::White,
            PatternGroup::Black,
        ],
    };
    let s = fringecast_geometry::axis_sensitivity(&rig);
    eprintln!("vertical baseline: {s:?} projector px per mm (x, y)");
    assert!(s[1] > 10.0 * s[0], "{s:?}");
    check_on(
        "vertical baseline, both axes coded",
        &rig,
        &set,
        RenderOptions::default(),
    );
    // forcing x on this rig: far worse
    let ((rms, _, _, _), axis, _) = run_on(
        &rig,
        &set,
        SceneKind::Sphere,
        RenderOptions::default(),
        SensorConfig {
            axis: Some(FringeAxis::X),
            ..SensorConfig::default()
        },
    );
    eprintln!("vertical baseline forced to x: RMS {rms:.3} mm");
    assert_eq!(axis, FringeAxis::X);
    assert!(
        rms >= 0.15 || rms.is_nan(),
        "x on a vertical baseline should not meet the bound: {rms}"
    );
    // the default rig keeps x
    let s = fringecast_geometry::axis_sensitivity(&default_rig());
    assert!(s[0] > 10.0 * s[1], "{s:?}");
}

/// Projector gamma 2.2 without pre-compensation (and square-wave fringes, defocused): the
/// self-calibrated phase-error table removes most of the periodic ripple.
#[test]
fn phase_error_compensation_removes_the_gamma_ripple() {
    use fringecast_phase::compensate::Compensation;
    let set = with_refs(vec![PatternGroup::GrayCode(gc(5, 36.0)), ps(36.0)]);
    let (noise_rms, ..) = run_on(
        &default_rig(),
        &set,
        SceneKind::Sphere,
        RenderOptions::default(),
        SensorConfig::default(),
    )
    .0;
    for (what, opts) in [
        (
            "gamma 2.2",
            RenderOptions {
                gamma: 2.2,
                ..RenderOptions::default()
            },
        ),
        (
            "square fringes, blur 2 px",
            RenderOptions {
                square_fringes: true,
                blur: 2.0,
                ..RenderOptions::default()
            },
        ),
    ] {
        let rms = |c: Compensation| {
            run_on(
                &default_rig(),
                &set,
                SceneKind::Sphere,
                opts.clone(),
                SensorConfig {
                    compensation: c,
                    ..SensorConfig::default()
                },
            )
            .0
             .0
        };
        let before = rms(Compensation::None);
        let after = rms(Compensation::SelfCalibrated);
        eprintln!(
            "{what}: RMS {before:.4} mm uncompensated, {after:.4} mm compensated (noise alone \
             {noise_rms:.4} mm)"
        );
        // the criterion is on gamma 2.2; the defocused square waves are reported
        if what.starts_with("gamma") {
            assert!(
                after - noise_rms <= (before - noise_rms) / 4.0,
                "{what}: {before} → {after} (noise {noise_rms})"
            );
        }
    }
}

// ---- issue 20, round two: N-ary codes, diamond pixels, calibrated phase tables, defaults ----

/// N-ary (multi-level) Gray codes on the virtual rig: 3 levels with cell = period, 4 levels
/// with cell = T/2 (complementary-like), and 3 levels read against `I′ ± I″` (no references).
#[test]
fn nary_gray_codes_reconstruct_within_the_bound() {
    let nary = |levels, digits, cell| GrayCodeGroup::nary(FringeAxis::X, levels, digits, cell);
    check_on(
        "3-level Gray code (4 digits of 36 px) + 3-step T = 36",
        &default_rig(),
        &with_refs(vec![PatternGroup::GrayCode(nary(3, 4, 36.0)), ps(36.0)]),
        RenderOptions::default(),
    );
    check_on(
        "4-level Gray code (3 digits of 18 px) + 3-step T = 36",
        &default_rig(),
        &with_refs(vec![PatternGroup::GrayCode(nary(4, 3, 18.0)), ps(36.0)]),
        RenderOptions::default(),
    );
    let envelope = PatternSet {
        projector_width: 1140,
        projector_height: 912,
        projector_pixels: Default::default(),
        groups: vec![
            PatternGroup::GrayCode(GrayCodeGroup {
                threshold_from: ThresholdSource::PhaseEnvelope,
                ..nary(3, 4, 36.0)
            }),
            ps(36.0),
        ],
    };
    check_on(
        "3-level Gray code thresholded by I′ ± I″",
        &default_rig(),
        &envelope,
        RenderOptions::default(),
    );
}

/// A 912 × 1140 diamond-pixel projector (LightCrafter 4500 class) with both axes coded in its
/// native addressing.
fn diamond_set(pixels: fringecast_core::PixelGeometry) -> PatternSet {
    PatternSet {
        projector_width: 912,
        projector_height: 1140,
        projector_pixels: pixels,
        groups: vec![
            PatternGroup::GrayCode(gc(5, 36.0)),
            ps(36.0),
            PatternGroup::GrayCode(GrayCodeGroup::new(FringeAxis::Y, 5, 36.0)),
            PatternGroup::PhaseShift(PhaseShiftGroup::new(FringeAxis::Y, 36.0, 3)),
            PatternGroup::White,
            PatternGroup::Black,
        ],
    }
}

/// Described as diamond, a diamond-pixel projector reconstructs within the bounds, on a
/// horizontal baseline (x) and a vertical one (y: the half rows), and with the paper's
/// two-frequency set.
#[test]
fn a_diamond_pixel_projector_reconstructs_within_the_bound_when_described() {
    use fringecast_core::PixelGeometry;
    use fringecast_sim::diamond_rig;
    // the default projector's focal length per column (2100 px), so that a projector pixel of
    // coordinate noise is as many millimetres as on the default rig and the foundation's
    // bounds apply unchanged (`diamond_rig`'s 1680 px gives 1.25× the mm per pixel: RMS
    // 0.101 mm on the sphere, and low-amplitude limb pixels above 1 mm at 2·10⁻⁴)
    let rig_for = |vertical| {
        let mut r = diamond_rig(vertical);
        r.projector.fx = 2100.0;
        r.projector.fy = 2100.0;
        r
    };
    for (vertical, want) in [(false, FringeAxis::X), (true, FringeAxis::Y)] {
        let rig = rig_for(vertical);
        let set = diamond_set(PixelGeometry::Diamond);
        for scene in [SceneKind::Sphere, SceneKind::Steps] {
            let ((rms, gross, compared, coverage), axis, st) = run_on(
                &rig,
                &set,
                scene,
                RenderOptions::default(),
                SensorConfig::default(),
            );
            eprintln!(
                "diamond, vertical baseline {vertical}, {}: RMS {rms:.4} mm, gross {gross} of \
                 {compared}, coverage {:.2} %, axis {axis:?}, {st:?}",
                scene.name(),
                100.0 * coverage
            );
            assert_eq!(axis, want);
            assert!(rms < 0.15, "RMS {rms} mm above the foundation's bound");
            assert!(
                (gross as f64) < 1e-4 * compared as f64,
                "{gross} gross errors"
            );
            assert!(coverage >= 0.97, "coverage {coverage}");
            assert_eq!(st.out_of_range, 0, "{st:?}");
        }
    }
    // the paper's two-frequency set along the 912 columns (geometric unwrapping)
    let mut paper = PatternSet::two_frequency(912, 1140, FringeAxis::X, 36.0, 380.0);
    paper.projector_pixels = PixelGeometry::Diamond;
    let ((rms, gross, compared, coverage), _, _) = run_on(
        &rig_for(false),
        &paper,
        SceneKind::Sphere,
        RenderOptions::default(),
        SensorConfig::default(),
    );
    eprintln!(
        "diamond, two-frequency 36/380: RMS {rms:.4} mm, gross {gross} of {compared}, coverage \
         {:.2} %",
        100.0 * coverage
    );
    assert!(rms < 0.15 && (gross as f64) < 1e-4 * compared as f64 && coverage >= 0.97);
}

/// The same diamond capture described as square: with the calibration's square frame the
/// sizes disagree and the message names `projector_pixels`; with the calibration's size
/// edited to the native grid (what made real captures give depths of metres) the depths fall
/// far outside the calibrated range and are masked, counted and warned about.
#[test]
fn a_diamond_pixel_projector_described_as_square_is_flagged() {
    use fringecast_core::PixelGeometry;
    use fringecast_sim::diamond_rig;
    let rig = diamond_rig(true);
    let shown = diamond_set(PixelGeometry::Diamond);
    let square = diamond_set(PixelGeometry::Square);
    let e = Sensor::new(&rig, &square, 640, 480, None, SensorConfig::default()).unwrap_err();
    eprintln!("{e}");
    assert!(e.to_string().contains("projector_pixels"), "{e}");
    let mut plain = rig.clone();
    plain.projector_pixels = PixelGeometry::Square;
    let e = Sensor::new(&plain, &square, 640, 480, None, SensorConfig::default()).unwrap_err();
    assert!(
        e.to_string().contains("diamond"),
        "the size hint names it: {e}"
    );
    // the native grid written into the calibration, intrinsics left in the square frame
    let mut native = plain.clone();
    native.projector.height = 1140;
    let (w, h) = (640, 480);
    let r = Renderer::new(&rig, &shown, RenderOptions::default()).unwrap();
    let f = r.render(&SceneKind::Sphere.build(0.0), 0);
    let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
    let mut sensor = Sensor::new(&native, &square, w, h, None, SensorConfig::default()).unwrap();
    let mut out = Frame3d::new(w, h);
    let st = sensor.process(&imgs, &mut out).unwrap();
    let warnings: Vec<String> = sensor.warnings().iter().map(|w| w.to_string()).collect();
    eprintln!("described as square: {st:?}\n{warnings:?}");
    assert!(st.out_of_range * 10 > st.decoded * 3, "{st:?}");
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("pixel geometry") && w.contains("diamond")),
        "{warnings:?}"
    );
    // whatever stays valid is counted as such, and nothing far outside the range is reported
    assert_eq!(st.valid, out.valid_count());
    let d = native.depth_range.unwrap();
    for p in out.xyz.chunks_exact(3).filter(|p| p[2].is_finite()) {
        assert!(
            (p[2] as f64) > d.z_min - 0.05 * (d.z_max - d.z_min)
                && (p[2] as f64) < d.z_max + 0.05 * (d.z_max - d.z_min),
            "{p:?} reported valid outside the calibrated range"
        );
    }
}

/// A calibrated phase table: built once from a flat board with projector gamma 2.2 (the
/// decoder's self-calibrated table of that frame), written in the text form of
/// docs/phase-lut.md and read back, then applied to the sphere (gamma 2.2, and defocused
/// square-wave fringes with their own board table).
#[test]
fn a_calibrated_phase_table_from_a_flat_board_removes_the_ripple() {
    use fringecast_phase::compensate::{Compensation, PhaseLut};
    use fringecast_phase::correspondence::{Correspondence, DecodeConfig, Decoder};
    use fringecast_sim::scene::{Frame, Plane, Scene};
    use std::sync::Arc;
    let set = with_refs(vec![PatternGroup::GrayCode(gc(5, 36.0)), ps(36.0)]);
    let board = Scene {
        surfaces: vec![Box::new(Plane {
            frame: Frame::new([0.0, 0.0, 760.0], [0.12, -0.08, 0.0]),
            half_size: None,
            albedo: Arc::new(|_, _| [0.8, 0.8, 0.8]),
        })],
    };
    let (noise_rms, ..) = run_on(
        &default_rig(),
        &set,
        SceneKind::Sphere,
        RenderOptions::default(),
        SensorConfig::default(),
    )
    .0;
    for (what, opts) in [
        (
            "gamma 2.2",
            RenderOptions {
                gamma: 2.2,
                ..RenderOptions::default()
            },
        ),
        (
            "square fringes, blur 2 px",
            RenderOptions {
                square_fringes: true,
                blur: 2.0,
                ..RenderOptions::default()
            },
        ),
    ] {
        // the board capture → the table (a different noise seed from the sphere's)
        let rig = default_rig();
        let r = Renderer::new(
            &rig,
            &set,
            RenderOptions {
                seed: 7,
                ..opts.clone()
            },
        )
        .unwrap();
        let f = r.render(&board, 0);
        let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
        let mut d = Decoder::new(
            &set,
            640,
            480,
            DecodeConfig {
                compensation: Compensation::SelfCalibrated,
                ..DecodeConfig::default()
            },
        )
        .unwrap();
        let mut c = Correspondence::default();
        d.decode(&imgs, &mut c).unwrap();
        let lut = c.phase_luts[0]
            .clone()
            .expect("the board spans many fringes");
        let text = lut.to_text();
        let lut = PhaseLut::parse(&text).unwrap();
        let rms = |c: Compensation| {
            run_on(
                &rig,
                &set,
                SceneKind::Sphere,
                opts.clone(),
                SensorConfig {
                    compensation: c,
                    ..SensorConfig::default()
                },
            )
            .0
             .0
        };
        let before = rms(Compensation::None);
        let selfc = rms(Compensation::SelfCalibrated);
        let after = rms(Compensation::Lut(lut.clone()));
        eprintln!(
            "{what}: sphere RMS {before:.4} mm uncompensated, {selfc:.4} mm self-calibrated, \
             {after:.4} mm with the board's table ({} bins, largest correction {:.4} rad, {} \
             bytes of text); noise alone {noise_rms:.4} mm",
            lut.table().len() - 1,
            lut.max_correction(),
            text.len()
        );
        assert!(
            after - noise_rms <= (before - noise_rms) / 4.0,
            "{what}: {before} → {after} (noise {noise_rms})"
        );
    }
}

/// The sensing defaults on a dim but good surface: projector gain 48 (fringe amplitude
/// `I''` about 19 DN on a surface facing it, a fifth of the rig's usual), sensor noise
/// σ = 1 DN. The default limit (13 DN) keeps 85 % of the sphere and 96 % of the steps, with no point on a pixel the projector does
/// not light and none more than 10 mm off; a 25 DN limit drops most of it (the test fails if
/// the default grows to reject dim surfaces).
#[test]
fn the_sensing_defaults_keep_a_dim_surface() {
    use fringecast_phase::Thresholds;
    let set = with_refs(vec![PatternGroup::GrayCode(gc(5, 36.0)), ps(36.0)]);
    let rig = default_rig();
    let dim = RenderOptions {
        gain: 48.0,
        ..RenderOptions::default()
    };
    let strict = Thresholds {
        min_amplitude: 25.0,
        ..Thresholds::SENSING
    };
    let (w, h) = (640, 480);
    let r = Renderer::new(&rig, &set, dim).unwrap();
    let mut results = Vec::new();
    for (name, t) in [("25 DN", strict), ("default", Thresholds::SENSING)] {
        let mut kept = [0usize; 2];
        let mut lit = [0usize; 2];
        let mut unlit_points = 0;
        let mut far = 0;
        for (k, scene) in [SceneKind::Sphere, SceneKind::Steps]
            .into_iter()
            .enumerate()
        {
            let f = r.render(&scene.build(0.0), 0);
            let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
            let mut sensor =
                Sensor::new(&rig, &set, w, h, None, SensorConfig::for_capture(t, 8)).unwrap();
            let mut out = Frame3d::new(w, h);
            sensor.process(&imgs, &mut out).unwrap();
            for i in 0..w * h {
                let p = &out.xyz[3 * i..3 * i + 3];
                if f.lit[i] != 255 {
                    unlit_points += usize::from(p[2].is_finite());
                    continue;
                }
                lit[k] += 1;
                if p[2].is_finite() {
                    kept[k] += 1;
                    let e: f32 = (0..3)
                        .map(|j| (p[j] - f.truth_xyz[3 * i + j]).powi(2))
                        .sum::<f32>()
                        .sqrt();
                    far += usize::from(e > 10.0);
                }
            }
        }
        let share = [
            kept[0] as f64 / lit[0] as f64,
            kept[1] as f64 / lit[1] as f64,
        ];
        eprintln!(
            "dim surface (gain 48: I'' ≈ 19 DN, σ = 1 DN), {name} thresholds: kept {:.1} % \
             (sphere), {:.1} % (steps) of the lit pixels; {unlit_points} points on unlit \
             pixels; {far} points more than 10 mm off",
            100.0 * share[0],
            100.0 * share[1]
        );
        assert_eq!(unlit_points, 0, "{name}: noise became points");
        assert_eq!(far, 0, "{name}: whole-period errors");
        results.push(share);
    }
    assert!(
        results[0][0] < 0.5,
        "a 25 DN limit drops the dim surface: {results:?}"
    );
    assert!(
        results[1][0] > 0.8 && results[1][1] > 0.9,
        "the default keeps it: {:?}",
        results[1]
    );
}

/// The sensing defaults admit no noise: the projector off (ambient light only) and
/// sensor noise σ = 3 DN, three times the rig's. The amplitude limit alone (erosion and the
/// jump fix off) must leave no valid pixel, on the two-frequency and the Gray-code sets, on
/// the fast path and the scalar oracle. At 8 DN the same capture gives points (a three-step
/// amplitude of pure noise passes 8 DN with probability `exp(−0.75 · 8²/σ²)` = 0.5 % per
/// group), so the test fails if the default falls back there.
#[test]
fn the_sensing_defaults_admit_no_noise() {
    use fringecast_phase::Thresholds;
    let rig = default_rig();
    let (w, h) = (640, 480);
    let dark = RenderOptions {
        // (the renderer takes a positive gain: 10⁻⁶ DN is no light at 8 bits)
        gain: 1e-6,
        noise: 3.0,
        ..RenderOptions::default()
    };
    let low = Thresholds {
        min_amplitude: 8.0,
        ..Thresholds::SENSING
    };
    let sets = [
        (
            "two-frequency",
            PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0),
        ),
        (
            "Gray code + 3-step, no references",
            PatternSet {
                projector_width: 1140,
                projector_height: 912,
                projector_pixels: Default::default(),
                groups: vec![PatternGroup::GrayCode(gc(5, 36.0)), ps(36.0)],
            },
        ),
    ];
    let mut low_points = 0;
    for (set_name, set) in &sets {
        let r = Renderer::new(&rig, set, dark.clone()).unwrap();
        for scene in [SceneKind::Sphere, SceneKind::Bust] {
            let f = r.render(&scene.build(0.0), 0);
            let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
            for (name, t) in [("default", Thresholds::SENSING), ("8 DN", low)] {
                for fast in [true, false] {
                    let cfg = SensorConfig {
                        erode: 0,
                        jump_fix: false,
                        fast,
                        ..SensorConfig::for_capture(t, 8)
                    };
                    let mut sensor = Sensor::new(&rig, set, w, h, None, cfg).unwrap();
                    let mut out = Frame3d::new(w, h);
                    sensor.process(&imgs, &mut out).unwrap();
                    let points = out.xyz.chunks_exact(3).filter(|p| p[2].is_finite()).count();
                    eprintln!(
                        "projector off, σ = 3 DN, {set_name}, {}, fast {fast}, {name}: {points} \
                         points",
                        scene.name()
                    );
                    if name == "default" {
                        assert_eq!(
                            points,
                            0,
                            "{set_name}, {}: noise became points",
                            scene.name()
                        );
                    } else {
                        low_points += points;
                    }
                }
            }
        }
    }
    assert!(
        low_points > 0,
        "at 8 DN this noise passes: the test can fail"
    );
}
