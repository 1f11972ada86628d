//! Calibration of the default virtual rig from simulated board captures (σ = 1 DN), checked
//! against the true rig, and 3D reconstruction with the estimated calibration against the
//! reconstruction with the true one.

#![allow(clippy::needless_range_loop)]

use std::sync::OnceLock;
use std::time::Instant;

use fringecast_calib::{
    calibrate, BoardGeometry, CalibError, CalibrateOptions, CalibrationResult, View,
};
use fringecast_core::{Calibration, FringeAxis, PatternSet, Plane};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_sim::board::{
    calibration_patterns, calibration_poses, BoardCapture, BoardRenderer, BoardSpec,
};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, RenderOptions, SceneKind};

struct Captures {
    rig: Calibration,
    board: BoardGeometry,
    patterns: PatternSet,
    poses: Vec<BoardCapture>,
    names: Vec<String>,
}

fn captures() -> &'static Captures {
    static C: OnceLock<Captures> = OnceLock::new();
    C.get_or_init(|| {
        let t = Instant::now();
        let rig = default_rig();
        let spec = BoardSpec::default();
        let patterns = calibration_patterns(rig.projector.width, rig.projector.height);
        let r = BoardRenderer::new(&rig, spec, &patterns, RenderOptions::default()).unwrap();
        let poses: Vec<BoardCapture> = calibration_poses(&rig, &spec)
            .into_iter()
            .enumerate()
            .map(|(i, f)| r.render(f, i as u64))
            .collect();
        eprintln!(
            "rendered {} poses × {} images in {:.1} s",
            poses.len(),
            1 + patterns.image_count(),
            t.elapsed().as_secs_f64()
        );
        Captures {
            rig,
            board: BoardGeometry::Chessboard {
                inner_cols: spec.inner_cols,
                inner_rows: spec.inner_rows,
                square_mm: spec.square,
            },
            patterns,
            names: (0..poses.len()).map(|i| format!("pose_{i:02}")).collect(),
            poses,
        }
    })
}

fn views(c: &Captures) -> Vec<View<'_>> {
    c.poses
        .iter()
        .zip(&c.names)
        .map(|(p, n)| View {
            name: n,
            white: &p.white,
            fringes: &p.fringes,
        })
        .collect()
}

fn result() -> &'static CalibrationResult {
    static R: OnceLock<CalibrationResult> = OnceLock::new();
    R.get_or_init(|| {
        let c = captures();
        let t = Instant::now();
        let r = calibrate(
            &c.board,
            &c.patterns,
            &views(c),
            &CalibrateOptions::default(),
        )
        .unwrap();
        eprintln!("calibrated in {:.1} s", t.elapsed().as_secs_f64());
        r
    })
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn calibration_meets_the_accuracy_targets() {
    let c = captures();
    let r = result();
    let (est, truth) = (&r.calibration, &c.rig);
    let rep = &r.report;
    eprintln!(
        "RMS camera {:.4} px, projector {:.4} px, stereo {:.4} px over {} views",
        rep.camera_rms, rep.projector_rms, rep.stereo_rms, rep.used_views
    );
    for v in &rep.views {
        eprintln!(
            "  {}: camera {:?} projector {:?} stereo {:?} {:?}",
            v.name, v.camera_rms, v.projector_rms, v.stereo_rms, v.rejected
        );
    }
    eprintln!(
        "camera    est {:?}\n          true {:?}",
        est.camera, truth.camera
    );
    eprintln!(
        "projector est {:?}\n          true {:?}",
        est.projector, truth.projector
    );
    eprintln!(
        "t est {:?} true {:?}",
        est.extrinsics.translation, truth.extrinsics.translation
    );
    eprintln!(
        "depth range {:?}; std cam {:?} proj {:?}",
        est.depth_range, rep.camera_std, rep.projector_std
    );
    let (bl, blt) = (est.extrinsics.baseline(), truth.extrinsics.baseline());
    eprintln!(
        "focal err cam {:.4}% {:.4}%, proj {:.4}% {:.4}%; pp err cam ({:.3}, {:.3}) proj ({:.3}, {:.3}) px; baseline {:.3} vs {:.3} mm ({:.4}%)",
        100.0 * rel(est.camera.fx, truth.camera.fx),
        100.0 * rel(est.camera.fy, truth.camera.fy),
        100.0 * rel(est.projector.fx, truth.projector.fx),
        100.0 * rel(est.projector.fy, truth.projector.fy),
        est.camera.cx - truth.camera.cx,
        est.camera.cy - truth.camera.cy,
        est.projector.cx - truth.projector.cx,
        est.projector.cy - truth.projector.cy,
        bl,
        blt,
        100.0 * rel(bl, blt)
    );
    // findChessboardCornersSB misses one of the strongly tilted boards (pose_28 with this
    // seed): it is rejected as "board not found", as the pipeline must do
    assert!(
        rep.used_views + 1 >= c.poses.len(),
        "{} of {} simulated views usable",
        rep.used_views,
        c.poses.len()
    );
    for v in rep.views.iter().filter(|v| !v.used) {
        let why = v.rejected.as_deref().unwrap_or("");
        assert!(why.starts_with("board not found"), "{}: {why}", v.name);
    }
    assert!(rep.camera_rms < 0.05, "camera RMS {}", rep.camera_rms);
    assert!(
        rep.projector_rms < 0.1,
        "projector RMS {}",
        rep.projector_rms
    );
    for (e, t) in [(est.camera, truth.camera), (est.projector, truth.projector)] {
        assert!(
            rel(e.fx, t.fx) < 0.002 && rel(e.fy, t.fy) < 0.002,
            "focal {} {} vs {} {}",
            e.fx,
            e.fy,
            t.fx,
            t.fy
        );
        assert!(
            (e.cx - t.cx).abs() < 1.0 && (e.cy - t.cy).abs() < 1.0,
            "principal point {} {} vs {} {}",
            e.cx,
            e.cy,
            t.cx,
            t.cy
        );
    }
    assert!(rel(bl, blt) < 0.002, "baseline {bl} vs {blt}");
}

/// Solve the small dense system `a x = b` (Gaussian elimination with partial pivoting).
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, p);
        b.swap(c, p);
        for r in c + 1..n {
            let f = a[r][c] / a[c][c];
            for k in c..n {
                a[r][k] -= f * a[c][k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        x[r] = (b[r] - (r + 1..n).map(|k| a[r][k] * x[k]).sum::<f64>()) / a[r][r];
    }
    x
}

/// The rigid motion (small rotation vector ω, translation τ) that best maps `from` onto `to`
/// in least squares: `to ≈ from + ω × from + τ` (two Gauss–Newton passes of the linearised
/// problem are exact to far below a micrometre for the sub-milliradian rotations here).
fn register(from: &[[f64; 3]], to: &[[f64; 3]]) -> impl Fn([f64; 3]) -> [f64; 3] {
    let apply = |w: [f64; 3], t: [f64; 3], p: [f64; 3]| {
        [
            p[0] + w[1] * p[2] - w[2] * p[1] + t[0],
            p[1] + w[2] * p[0] - w[0] * p[2] + t[1],
            p[2] + w[0] * p[1] - w[1] * p[0] + t[2],
        ]
    };
    let (mut w, mut t) = ([0.0; 3], [0.0; 3]);
    for _ in 0..2 {
        let mut a = vec![vec![0.0; 6]; 6];
        let mut b = vec![0.0; 6];
        for (p, q) in from.iter().zip(to) {
            let m = apply(w, t, *p);
            let r = [q[0] - m[0], q[1] - m[1], q[2] - m[2]];
            // d(ω × p)/dω = −[p]×
            let j = [
                [0.0, m[2], -m[1], 1.0, 0.0, 0.0],
                [-m[2], 0.0, m[0], 0.0, 1.0, 0.0],
                [m[1], -m[0], 0.0, 0.0, 0.0, 1.0],
            ];
            for row in 0..3 {
                for i in 0..6 {
                    b[i] += j[row][i] * r[row];
                    for k in 0..6 {
                        a[i][k] += j[row][i] * j[row][k];
                    }
                }
            }
        }
        let x = solve(a, b);
        for k in 0..3 {
            w[k] += x[k];
            t[k] += x[k + 3];
        }
    }
    eprintln!(
        "registration of the estimated camera frame: rotation {:.2e} rad, translation {:?} mm",
        (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt(),
        t
    );
    move |p| apply(w, t, p)
}

/// Reconstruct `sphere`, `steps` and `bust` with the true and the estimated calibration.
///
/// Two figures per scene: the RMS error against the truth in the *true* camera frame, and
/// after one rigid registration of the estimated camera frame onto the true one (fitted over
/// the three scenes together). The estimated camera frame is only as well oriented as the
/// principal point is known: `Δc / f` radians, 2·10⁻⁴ for 0.3 px, which moves points at
/// 750 mm by 0.15 mm — more than the noise of the whole measurement (≈ 0.08 mm). The
/// registered figure measures what the calibration gets wrong in shape (scale, distortion,
/// triangulation geometry); the raw one also includes that frame orientation.
#[test]
fn reconstruction_with_the_estimated_calibration_is_nearly_as_accurate() {
    let c = captures();
    let est = &result().calibration;
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    let (w, h) = (c.rig.camera.width, c.rig.camera.height);
    let renderer = Renderer::new(&c.rig, &set, RenderOptions::default()).unwrap();
    let mut rec_true =
        Reconstructor::new(&c.rig, &set, w, h, None, SensorConfig::default()).unwrap();
    let mut rec_est = Reconstructor::new(est, &set, w, h, None, SensorConfig::default()).unwrap();
    let (mut a, mut b) = (Frame3d::new(w, h), Frame3d::new(w, h));
    // per scene: (truth, true-calibration point, estimated-calibration point)
    let mut scenes: Vec<(SceneKind, Vec<[[f64; 3]; 3]>)> = Vec::new();
    for scene in [SceneKind::Sphere, SceneKind::Steps, SceneKind::Bust] {
        let f = renderer.render(&scene.build(0.0), 7);
        let imgs: Vec<&[u8]> = f.images.iter().map(Plane::as_slice).collect();
        rec_true.process(&imgs, &mut a).unwrap();
        rec_est.process(&imgs, &mut b).unwrap();
        let edge = fringecast_testkit::near_depth_edge(&f.truth_xyz, w, h, 2);
        let mut pts = Vec::new();
        for i in 0..w * h {
            if f.lit[i] != 255
                || edge[i]
                || !a.xyz[3 * i + 2].is_finite()
                || !b.xyz[3 * i + 2].is_finite()
            {
                continue;
            }
            let g = |x: &[f32]| [x[3 * i] as f64, x[3 * i + 1] as f64, x[3 * i + 2] as f64];
            pts.push([g(&f.truth_xyz), g(&a.xyz), g(&b.xyz)]);
        }
        assert!(pts.len() > 50_000, "{}: {}", scene.name(), pts.len());
        scenes.push((scene, pts));
    }
    let from: Vec<[f64; 3]> = scenes
        .iter()
        .flat_map(|s| s.1.iter().step_by(7).map(|p| p[2]))
        .collect();
    let to: Vec<[f64; 3]> = scenes
        .iter()
        .flat_map(|s| s.1.iter().step_by(7).map(|p| p[0]))
        .collect();
    let align = register(&from, &to);
    let d2 = |p: [f64; 3], q: [f64; 3]| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>();
    for (scene, pts) in &scenes {
        let n = pts.len() as f64;
        let rms = |f: &dyn Fn(&[[f64; 3]; 3]) -> f64| (pts.iter().map(f).sum::<f64>() / n).sqrt();
        let r_true = rms(&|p| d2(p[1], p[0]));
        let r_est = rms(&|p| d2(p[2], p[0]));
        let r_reg = rms(&|p| d2(align(p[2]), p[0]));
        eprintln!(
            "{}: RMS 3D error, true calibration {r_true:.4} mm; estimated {r_est:.4} mm (ratio {:.2}) in the true camera frame, \
             {r_reg:.4} mm (ratio {:.2}) after registering the frame; {} pixels",
            scene.name(),
            r_est / r_true,
            r_reg / r_true,
            pts.len()
        );
        assert!(
            r_reg <= 1.5 * r_true,
            "{}: registered {r_reg} vs {r_true}",
            scene.name()
        );
        assert!(
            r_est <= 1.5 * r_true,
            "{}: in the true camera frame {r_est} vs {r_true}",
            scene.name()
        );
    }
}

#[test]
fn too_few_usable_views_is_an_error_that_names_the_rejected_views() {
    let c = captures();
    let mut vs = views(c);
    vs.truncate(4);
    // a view with a blank white image and flat fringes: board not found
    let blank = Plane::new(c.rig.camera.width, c.rig.camera.height, 0u8);
    let flat: Vec<Plane<u8>> = (0..c.patterns.image_count())
        .map(|_| Plane::new(c.rig.camera.width, c.rig.camera.height, 120u8))
        .collect();
    vs[3].white = &blank;
    vs[3].fringes = &flat;
    let e = calibrate(&c.board, &c.patterns, &vs, &CalibrateOptions::default()).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(
            e,
            CalibError::TooFewViews {
                usable: 3,
                required: 5,
                ..
            }
        ),
        "{msg}"
    );
    assert!(msg.contains("pose_03: board not found"), "{msg}");
}

#[test]
fn phase_invalid_at_the_features_rejects_the_view() {
    let c = captures();
    let mut vs = views(c);
    vs.truncate(6);
    // flat fringe images: no modulation anywhere
    let flat: Vec<Plane<u8>> = (0..c.patterns.image_count())
        .map(|_| Plane::new(c.rig.camera.width, c.rig.camera.height, 120u8))
        .collect();
    vs[2].fringes = &flat;
    let r = calibrate(&c.board, &c.patterns, &vs, &CalibrateOptions::default()).unwrap();
    assert_eq!(r.report.used_views, 5);
    let why = r.report.views[2].rejected.as_deref().unwrap_or("");
    assert!(!r.report.views[2].used);
    assert!(
        why.starts_with("phase invalid at 315 of 315 features: feature 0 at ("),
        "{why}"
    );
    assert!(why.contains("valid phase pixels around it"), "{why}");
    // with one more view required, the rejection makes it fail, naming the view and the reason
    let opts = CalibrateOptions {
        min_views: 6,
        ..Default::default()
    };
    let e = calibrate(&c.board, &c.patterns, &vs, &opts)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains(
            "only 5 usable board view(s), expected at least 6; rejected: pose_02: phase invalid"
        ),
        "{e}"
    );
}

#[test]
fn a_board_never_found_and_inconsistent_sizes_are_errors() {
    let c = captures();
    let blank = Plane::new(c.rig.camera.width, c.rig.camera.height, 30u8);
    let blanks = vec![blank.clone(); c.patterns.image_count()];
    let mut vs = views(c);
    vs.truncate(6);
    for v in vs.iter_mut() {
        v.white = &blank;
        v.fringes = &blanks;
    }
    let e = calibrate(&c.board, &c.patterns, &vs, &CalibrateOptions::default()).unwrap_err();
    assert!(
        matches!(e, CalibError::BoardNeverFound { views: 6, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("21×15"), "{e}");

    let small = Plane::new(320, 240, 0u8);
    let mut vs = views(c);
    vs[4].white = &small;
    let e = calibrate(&c.board, &c.patterns, &vs, &CalibrateOptions::default()).unwrap_err();
    assert!(
        e.to_string()
            .contains("pose_04, image 0: size 320×240, expected 640×480"),
        "{e}"
    );

    let mut vs = views(c);
    vs[1].fringes = &c.poses[1].fringes[..10];
    let e = calibrate(&c.board, &c.patterns, &vs, &CalibrateOptions::default()).unwrap_err();
    assert!(
        e.to_string()
            .contains("has 10 fringe image(s), expected 24"),
        "{e}"
    );

    // patterns without a single-period group cannot give absolute phase
    let mut p = c.patterns.clone();
    p.groups.remove(0);
    let e = calibrate(&c.board, &p, &views(c), &CalibrateOptions::default()).unwrap_err();
    assert!(
        e.to_string().contains("the fringe order is ambiguous"),
        "{e}"
    );
}

#[test]
fn corner_detection_is_sub_pixel_accurate() {
    let c = captures();
    let (mut s, mut n) = (0.0, 0);
    for p in c.poses.iter().take(5) {
        let mean = fringecast_calib::detect::mean_image(&p.white, &p.fringes);
        let got = fringecast_calib::detect::detect(
            &p.white,
            Some(&mean),
            &c.board,
            CalibrateOptions::default().corners,
        )
        .unwrap()
        .unwrap();
        for g in &got {
            let d = p
                .camera_corners
                .iter()
                .map(|t| (t[0] - g[0]).powi(2) + (t[1] - g[1]).powi(2))
                .fold(f64::INFINITY, f64::min);
            s += d;
            n += 1;
        }
    }
    let rms = (s / n as f64).sqrt();
    eprintln!("corner detection RMS error vs truth: {rms:.4} px");
    assert!(rms < 0.05, "{rms}");
}
