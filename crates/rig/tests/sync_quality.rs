//! The quality metric on the virtual rig: good sequences against sequences with one image
//! showing another pattern, over scenes, noise, projector gamma and defocus.

mod sync_common;

use fringecast_core::{FringeAxis, PatternSet, Plane};
use fringecast_rig::sync::quality::{
    sequence_quality, Quality, QualityOptions, DEFAULT_QUALITY_LIMIT,
};
use fringecast_rig::FrameData;
use fringecast_sim::{render_frame, RenderOptions, SceneKind};
use sync_common::*;

fn render(set: &PatternSet, scene: SceneKind, o: RenderOptions) -> Vec<Plane<u8>> {
    render_frame(&rig(), set, o, &scene.build(0.0), 0)
        .unwrap()
        .images
}

fn q(set: &PatternSet, imgs: &[Plane<u8>]) -> Quality {
    let data: Vec<FrameData> = imgs.iter().cloned().map(FrameData::U8).collect();
    let r = sequence_quality(set, &data, &QualityOptions::default()).unwrap();
    assert!(r.valid_fraction > 0.2, "{r:?}");
    r
}

/// The largest good value and the smallest value with one image replaced by another pattern
/// of the same capture (every position, every substitute).
fn spread(set: &PatternSet, gammas: &[f64], metric: fn(&Quality) -> f64) -> (f64, f64) {
    let (mut good_max, mut bad_min) = (0.0f64, f64::INFINITY);
    for scene in [SceneKind::Sphere, SceneKind::Steps, SceneKind::Bust] {
        for (noise, gamma, blur) in [
            (1.0, 1.0, 0.0),
            (3.0, 1.0, 0.0),
            (1.0, 2.2, 0.0),
            (2.0, 1.0, 2.5),
            (3.0, 2.2, 2.5),
        ] {
            if !gammas.contains(&gamma) {
                continue;
            }
            let o = RenderOptions {
                noise,
                gamma,
                blur,
                ..Default::default()
            };
            let imgs = render(set, scene, o);
            let g = metric(&q(set, &imgs));
            good_max = good_max.max(g);
            let n = imgs.len();
            let mut bmin = f64::INFINITY;
            for i in 0..n {
                for j in 0..n {
                    if i == j {
                        continue;
                    }
                    let mut bad = imgs.clone();
                    bad[i] = imgs[j].clone();
                    let b = metric(&q(set, &bad));
                    bmin = bmin.min(b);
                    bad_min = bad_min.min(b);
                }
            }
            println!(
                "{scene:?} noise {noise} gamma {gamma} blur {blur}: good {g:.4} bad ≥ {bmin:.4}"
            );
        }
    }
    (good_max, bad_min)
}

#[test]
fn three_step_dc_consistency_separates_good_from_wrong_pattern_with_margin() {
    let (good, bad) = spread(&set(), &[1.0, 2.2], |q| q.value().unwrap());
    println!("3-step two-frequency: good ≤ {good:.4}, one wrong image ≥ {bad:.4}, limit {DEFAULT_QUALITY_LIMIT}");
    assert!(good * 3.0 < DEFAULT_QUALITY_LIMIT, "good {good}");
    assert!(bad > 2.0 * DEFAULT_QUALITY_LIMIT, "bad {bad}");
}

#[test]
fn four_step_sets_add_the_least_squares_residual() {
    let set = PatternSet {
        projector_width: 1140,
        projector_height: 912,
        projector_pixels: Default::default(),
        groups: vec![
            fringecast_core::PatternGroup::PhaseShift(fringecast_core::PhaseShiftGroup::new(
                FringeAxis::X,
                36.0,
                4,
            )),
            fringecast_core::PatternGroup::PhaseShift(fringecast_core::PhaseShiftGroup::new(
                FringeAxis::X,
                380.0,
                4,
            )),
        ],
    };
    let imgs = render(&set, SceneKind::Sphere, RenderOptions::default());
    let data: Vec<FrameData> = imgs.iter().cloned().map(FrameData::U8).collect();
    let r = sequence_quality(&set, &data, &QualityOptions::default()).unwrap();
    assert!(
        r.ls_residual.unwrap() < 0.05 && r.dc_mismatch.unwrap() < 0.05,
        "{r:?}"
    );
    let (good, bad) = spread(&set, &[1.0, 2.2], |q| q.value().unwrap());
    println!("4-step two-frequency, dc mismatch: good ≤ {good:.4}, one wrong image ≥ {bad:.4}");
    assert!(good * 3.0 < DEFAULT_QUALITY_LIMIT, "good {good}");
    assert!(bad > 2.0 * DEFAULT_QUALITY_LIMIT, "bad {bad}");
    // the residual separates them too with a linear projector, not with γ = 2.2 (see the docs)
    let (good, bad) = spread(&set, &[1.0], |q| q.ls_residual.unwrap());
    println!(
        "4-step two-frequency, ls residual (γ = 1): good ≤ {good:.4}, one wrong image ≥ {bad:.4}"
    );
    assert!(good * 3.0 < DEFAULT_QUALITY_LIMIT, "good {good}");
    assert!(bad > 2.0 * DEFAULT_QUALITY_LIMIT, "bad {bad}");
    // a single four-step group (one period over the projector) has only the residual, and
    // it still sees a swapped image
    let one = PatternSet {
        groups: vec![fringecast_core::PatternGroup::PhaseShift(
            fringecast_core::PhaseShiftGroup::new(FringeAxis::X, 1200.0, 4),
        )],
        ..set.clone()
    };
    let imgs = render(&one, SceneKind::Bust, RenderOptions::default());
    let mut data: Vec<FrameData> = imgs.iter().cloned().map(FrameData::U8).collect();
    let r = sequence_quality(&one, &data, &QualityOptions::default()).unwrap();
    assert!(
        r.dc_mismatch.is_none() && r.value().unwrap() < 0.05,
        "{r:?}"
    );
    data[1] = data[0].clone();
    let r = sequence_quality(&one, &data, &QualityOptions::default()).unwrap();
    assert!(r.value().unwrap() > 2.0 * DEFAULT_QUALITY_LIMIT, "{r:?}");
}

#[test]
fn nothing_modulated_fails_and_a_single_three_step_group_is_not_checked() {
    let s = set();
    let dark: Vec<FrameData> = (0..6)
        .map(|_| FrameData::U8(Plane::new(160, 120, 9u8)))
        .collect();
    let r = sequence_quality(&s, &dark, &QualityOptions::default()).unwrap();
    let e = r.check(&QualityOptions::default()).unwrap_err();
    assert!(e.contains("modulated"), "{e}");
    let one = PatternSet {
        groups: vec![s.groups[0].clone()],
        ..s.clone()
    };
    let r = sequence_quality(&one, &dark[..3], &QualityOptions::default()).unwrap();
    assert_eq!(r.value(), None);
    assert!(r.check(&QualityOptions::default()).is_ok());
    // wrong counts and mixed sample types are errors, not verdicts
    let e = sequence_quality(&s, &dark[..5], &QualityOptions::default()).unwrap_err();
    assert!(
        e.to_string().contains("5 images for a pattern set of 6"),
        "{e}"
    );
    let mut mixed = dark.clone();
    mixed[2] = FrameData::U16(Plane::new(160, 120, 9u16));
    let e = sequence_quality(&s, &mixed, &QualityOptions::default()).unwrap_err();
    assert!(e.to_string().contains("mix 8-bit and 16-bit"), "{e}");
}

#[test]
fn sixteen_bit_frames_are_checked_at_their_full_scale() {
    let s = set();
    let imgs = render(&s, SceneKind::Sphere, RenderOptions::default());
    // Mono12: 8-bit values × 16
    let data: Vec<FrameData> = imgs
        .iter()
        .map(|p| FrameData::U16(p.map(|v| u16::from(v) * 16)))
        .collect();
    let o = QualityOptions {
        full_scale_u16: 4095.0,
        ..Default::default()
    };
    let r = sequence_quality(&s, &data, &o).unwrap();
    assert!(r.value().unwrap() < 0.05 && r.valid_fraction > 0.2, "{r:?}");
    let mut bad = data.clone();
    bad[4] = data[3].clone();
    let r = sequence_quality(&s, &bad, &o).unwrap();
    assert!(r.check(&o).is_err(), "{r:?}");
}
