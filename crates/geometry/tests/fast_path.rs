//! The fused fast path against the scalar oracle, pixel by pixel, on virtual-rig frames
//! (monochrome and Bayer, with and without the jump fix and erosion), with each kernel set:
//! the best the CPU has (AVX-512F where present), AVX2 + FMA, and the portable code.

use fringecast_core::{CfaPattern, FringeAxis, PatternSet};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

fn compare(scene: SceneKind, t: f64, bayer: Option<CfaPattern>, cfg: SensorConfig, noise: f64) {
    compare_at(default_rig(), scene, t, bayer, cfg, noise);
}

fn compare_at(
    rig: fringecast_core::Calibration,
    scene: SceneKind,
    t: f64,
    bayer: Option<CfaPattern>,
    cfg: SensorConfig,
    noise: f64,
) {
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let (w, h) = (rig.camera.width, rig.camera.height);
    let f = Renderer::new(
        &rig,
        &set,
        RenderOptions {
            bayer,
            noise,
            ..Default::default()
        },
    )
    .unwrap()
    .render(&scene.build(t), 3);
    let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
    let mut fast = Reconstructor::new(
        &rig,
        &set,
        w,
        h,
        bayer,
        SensorConfig {
            fast: true,
            ..cfg.clone()
        },
    )
    .unwrap();
    let mut slow = Reconstructor::new(
        &rig,
        &set,
        w,
        h,
        bayer,
        SensorConfig {
            fast: false,
            ..cfg.clone()
        },
    )
    .unwrap();
    assert!(fast.uses_fast_path() && !slow.uses_fast_path());
    let (mut a, mut b) = (Frame3d::new(w, h), Frame3d::new(w, h));
    let sa = fast.process(&imgs, &mut a).unwrap();
    let sb = slow.process(&imgs, &mut b).unwrap();
    check(scene, bayer, "simd", (&a, &sa), (&b, &sb));
    // AVX2 + FMA only (what CPUs without AVX-512F run; the same as above on those)
    let mut avx2 = Reconstructor::new(
        &rig,
        &set,
        w,
        h,
        bayer,
        SensorConfig {
            fast: true,
            avx512: false,
            ..cfg.clone()
        },
    )
    .unwrap();
    let mut a2 = Frame3d::new(w, h);
    let s2 = avx2.process(&imgs, &mut a2).unwrap();
    check(scene, bayer, "avx2", (&a2, &s2), (&b, &sb));
    // the AVX-512F kernels do the AVX2 kernels' arithmetic sixteen lanes at a time: the same
    // bits (equal on CPUs without AVX-512F, where both run AVX2)
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert!(
        bits(&a.phase) == bits(&a2.phase),
        "AVX-512 and AVX2 phase differ"
    );
    assert!(bits(&a.xyz) == bits(&a2.xyz), "AVX-512 and AVX2 XYZ differ");
    assert!(a.texture == a2.texture, "AVX-512 and AVX2 texture differ");
    // the portable kernels of the fast path (what CPUs without AVX2 + FMA run)
    let mut portable = Reconstructor::new(
        &rig,
        &set,
        w,
        h,
        bayer,
        SensorConfig {
            fast: true,
            simd: false,
            ..cfg
        },
    )
    .unwrap();
    let sc = portable.process(&imgs, &mut a).unwrap();
    check(scene, bayer, "portable", (&a, &sc), (&b, &sb));
}

fn check(
    scene: SceneKind,
    bayer: Option<CfaPattern>,
    kernels: &str,
    (a, sa): (&Frame3d, &fringecast_geometry::FrameStats),
    (b, sb): (&Frame3d, &fringecast_geometry::FrameStats),
) {
    let n = a.width * a.height;
    let (mut mask_diff, mut phase_diff, mut worst_xyz, mut tex_diff) = (0usize, 0usize, 0f32, 0i32);
    for i in 0..n {
        let (pa, pb) = (a.phase[i], b.phase[i]);
        if pa.is_finite() != pb.is_finite() {
            mask_diff += 1;
            continue;
        }
        if pa.is_finite() {
            if (pa - pb).abs() > 1e-3 {
                phase_diff += 1;
                continue;
            }
            for k in 0..3 {
                worst_xyz = worst_xyz.max((a.xyz[3 * i + k] - b.xyz[3 * i + k]).abs());
            }
        }
    }
    for (x, y) in a.texture.iter().zip(&b.texture) {
        tex_diff = tex_diff.max((*x as i32 - *y as i32).abs());
    }
    eprintln!("{scene:?} bayer {bayer:?} ({kernels}): mask diff {mask_diff}, phase diff {phase_diff}, worst xyz {worst_xyz} mm, texture {tex_diff}, stats {sa:?} vs {sb:?}");
    // Threshold tests in squared form and the fast atan2 may flip pixels that sit exactly on a
    // threshold or rounding boundary: allow a handful in 307,200.
    assert!(mask_diff <= 10, "{mask_diff} pixels differ in validity");
    assert!(
        phase_diff <= 10,
        "{phase_diff} pixels differ in phase by more than 1e-3 rad"
    );
    assert!(worst_xyz < 2e-3, "XYZ differs by {worst_xyz} mm");
    assert!(tex_diff <= 1, "texture differs by {tex_diff}");
    assert!(sa.valid.abs_diff(sb.valid) <= 10);
}

#[test]
fn fast_path_matches_the_oracle_with_ragged_rows_and_strips() {
    // 8-pixel SIMD steps leave a tail of 3 pixels per row; 401 rows leave a short last strip
    compare_at(
        fringecast_sim::rig_with_camera(635, 401),
        SceneKind::Bust,
        0.2,
        None,
        SensorConfig::default(),
        1.0,
    );
}

#[test]
fn fast_path_matches_the_oracle_mono() {
    compare(SceneKind::Bust, 0.3, None, SensorConfig::default(), 1.0);
    compare(SceneKind::Steps, 0.0, None, SensorConfig::default(), 1.0);
}

#[test]
fn fast_path_matches_the_oracle_bayer_and_options() {
    compare(
        SceneKind::Sphere,
        0.5,
        Some(CfaPattern::Grbg),
        SensorConfig::default(),
        1.0,
    );
    compare(
        SceneKind::Bust,
        0.0,
        None,
        SensorConfig {
            erode: 0,
            jump_fix: false,
            ..Default::default()
        },
        2.0,
    );
    compare(
        SceneKind::Sphere,
        0.0,
        None,
        SensorConfig {
            erode: 2,
            min_modulation: 0.3,
            ..Default::default()
        },
        4.0,
    );
}

#[test]
fn process_into_caller_buffers_is_bit_identical_and_writes_every_element() {
    // caller-owned buffers full of values no pipeline writes, a size whose last strip is short:
    // process_into gives process's frame bit for bit, and the mask is "z finite", on the fused
    // fast path and the scalar one; buffers of the wrong size are refused
    let rig = fringecast_sim::rig_with_camera(635, 401);
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let (w, h) = (rig.camera.width, rig.camera.height);
    let f = Renderer::new(&rig, &set, RenderOptions::default())
        .unwrap()
        .render(&SceneKind::Bust.build(0.1), 2);
    let imgs: Vec<&[u8]> = f.images.iter().map(|p| p.as_slice()).collect();
    for fast in [true, false] {
        let cfg = SensorConfig {
            fast,
            ..SensorConfig::default()
        };
        let mut rec = Reconstructor::new(&rig, &set, w, h, None, cfg).unwrap();
        assert_eq!(rec.uses_fast_path(), fast);
        let mut want = Frame3d::new(w, h);
        let ws = rec.process(&imgs, &mut want).unwrap();
        let n = w * h;
        let (mut phase, mut xyz, mut texture) =
            (vec![7.0f32; n], vec![-7.0f32; 3 * n], vec![9u8; 3 * n]);
        let mut mask = vec![true; n];
        let gs = rec
            .process_into(
                &imgs,
                fringecast_geometry::Frame3dMut {
                    width: w,
                    height: h,
                    phase: &mut phase,
                    xyz: &mut xyz,
                    texture: &mut texture,
                    mask: Some(&mut mask),
                },
            )
            .unwrap();
        assert_eq!(gs, ws);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&phase), bits(&want.phase), "fast {fast}");
        assert_eq!(bits(&xyz), bits(&want.xyz), "fast {fast}");
        assert_eq!(texture, want.texture, "fast {fast}");
        let z_finite: Vec<bool> = want.xyz.chunks_exact(3).map(|p| p[2].is_finite()).collect();
        assert_eq!(mask, z_finite, "fast {fast}");
        assert_eq!(mask.iter().filter(|&&m| m).count(), ws.valid);
        assert!(ws.valid > 50_000 && ws.valid < n);
        let mut short = vec![false; n - 1];
        let err = rec
            .process_into(
                &imgs,
                fringecast_geometry::Frame3dMut {
                    width: w,
                    height: h,
                    phase: &mut phase,
                    xyz: &mut xyz,
                    texture: &mut texture,
                    mask: Some(&mut short),
                },
            )
            .unwrap_err();
        assert!(err.to_string().contains("output mask"), "{err}");
        let err = rec
            .process_into(
                &imgs,
                fringecast_geometry::Frame3dMut {
                    width: w,
                    height: h,
                    phase: &mut phase[1..],
                    xyz: &mut xyz,
                    texture: &mut texture,
                    mask: None,
                },
            )
            .unwrap_err();
        assert!(err.to_string().contains("output frame"), "{err}");
    }
}
