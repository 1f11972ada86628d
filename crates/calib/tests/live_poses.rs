//! The live pose collector against the virtual rig: a board that slides into place, is held
//! still, and moves on, with traps (a pause too short, a board that moves during its
//! sequence, a pose shown twice, a stalled frame, no board at all). The collector must take
//! exactly the held poses, in order, never a moving board, and the calibration from them must
//! be close to the true rig.

use fringecast_calib::live::corner_rms;
use fringecast_calib::{
    calibrate, collect_poses, BoardGeometry, BoardSource, CalibError, CalibrateOptions,
    LiveOptions, LivePose, Progress, Sequence, View,
};
use fringecast_core::{Calibration, Plane};
use fringecast_sim::board::{
    board_to_camera, calibration_patterns, calibration_poses, white_pattern, BoardRenderer,
    BoardSpec,
};
use fringecast_sim::render::Renderer;
use fringecast_sim::scene::Frame;
use fringecast_sim::{default_rig, RenderOptions, Scene};

#[derive(Clone, Copy)]
enum Tick {
    Empty,
    Stall,
    Board(Frame),
}

/// The virtual rig's camera looking at a scripted board: one tick per white image, two per
/// sequence (the white image at the first tick, the fringes at the second).
struct ScriptedBoard {
    ticks: Vec<Tick>,
    t: usize,
    spec: BoardSpec,
    white: Renderer,
    board: BoardRenderer,
    sequences: usize,
}

impl ScriptedBoard {
    fn scene(&self, tick: Tick) -> Scene {
        match tick {
            Tick::Board(f) => Scene {
                surfaces: vec![Box::new(self.spec.surface(f))],
            },
            _ => Scene { surfaces: vec![] },
        }
    }
    fn tick(&mut self) -> Result<(usize, Tick), String> {
        let t = self.t;
        self.t += 1;
        self.ticks
            .get(t)
            .map(|k| (t, *k))
            .ok_or_else(|| format!("the script ended at tick {t}"))
    }
}

impl BoardSource for ScriptedBoard {
    fn white(&mut self) -> Result<Option<Plane<u8>>, String> {
        let (t, k) = self.tick()?;
        if let Tick::Stall = k {
            return Ok(None);
        }
        let mut r = self.white.render(&self.scene(k), t as u64);
        Ok(Some(r.images.swap_remove(0)))
    }

    fn sequence(&mut self) -> Result<Sequence, String> {
        self.sequences += 1;
        let (t0, k0) = self.tick()?;
        let (t1, k1) = self.tick()?;
        let Tick::Board(f1) = k1 else {
            return Err(format!("no board at tick {t1}"));
        };
        let white = self
            .white
            .render(&self.scene(k0), t0 as u64)
            .images
            .swap_remove(0);
        let fringes = self.board.render(f1, t1 as u64).fringes;
        Ok(Sequence::Images { white, fringes })
    }
}

fn shifted(f: Frame, dx: f64) -> Frame {
    Frame {
        rotation: f.rotation,
        origin: [f.origin[0] + dx, f.origin[1], f.origin[2]],
    }
}

/// `n` ticks sliding into `f` along x by 2 mm a tick (about 2.5 camera px at 700 mm).
fn slide_in(out: &mut Vec<Tick>, f: Frame, n: usize) {
    for k in (1..=n).rev() {
        out.push(Tick::Board(shifted(f, 2.0 * k as f64)));
    }
}

fn slide_out(out: &mut Vec<Tick>, f: Frame, n: usize) {
    for k in 1..=n {
        out.push(Tick::Board(shifted(f, -2.0 * k as f64)));
    }
}

fn held(out: &mut Vec<Tick>, f: Frame, n: usize) {
    out.extend(std::iter::repeat_n(Tick::Board(f), n));
}

fn true_corners(rig: &Calibration, spec: &BoardSpec, f: &Frame) -> Vec<[f64; 2]> {
    spec.corners()
        .into_iter()
        .map(|p| {
            let (u, v) = rig.camera.project(board_to_camera(f, p)).unwrap();
            [u, v]
        })
        .collect()
}

#[test]
fn collects_held_poses_only_and_they_calibrate_the_rig() {
    let rig = default_rig();
    let spec = BoardSpec::default();
    let patterns = calibration_patterns(rig.projector.width, rig.projector.height);
    let opts = RenderOptions::default();
    let all = calibration_poses(&rig, &spec);
    let wanted: Vec<Frame> = [0, 3, 7, 11, 14, 18, 22, 26]
        .iter()
        .map(|&i| all[i])
        .collect();
    let (pause, moving) = (all[5], all[9]);
    let live = LiveOptions {
        poses: wanted.len(),
        still_frames: 3,
        still_rms_px: 0.5,
        // poses 3 and 7 of the virtual rig are 16.4 px apart (RMS): both wanted
        min_change_px: 10.0,
        max_frames: None,
    };
    let k = live.still_frames;
    let mut ticks = vec![Tick::Empty, Tick::Empty, Tick::Stall];
    for (i, &f) in wanted.iter().enumerate() {
        slide_in(&mut ticks, f, 4);
        // K white images, the sequence (2 ticks), the image after it, and some slack
        held(&mut ticks, f, k + 2 + 1 + 2);
        slide_out(&mut ticks, f, 3);
        match i {
            1 => {
                // a pause one image too short
                slide_in(&mut ticks, pause, 3);
                held(&mut ticks, pause, k - 1);
                slide_out(&mut ticks, pause, 4);
            }
            3 => {
                // held just long enough to start the sequence, moved during it
                slide_in(&mut ticks, moving, 3);
                held(&mut ticks, moving, k + 1);
                slide_out(&mut ticks, moving, 4);
            }
            5 => {
                // the first pose again: refused as too similar, however long it is held
                slide_in(&mut ticks, wanted[0], 3);
                held(&mut ticks, wanted[0], 3 * k);
                slide_out(&mut ticks, wanted[0], 3);
                ticks.push(Tick::Stall);
                ticks.push(Tick::Empty);
            }
            _ => {}
        }
    }
    let mut src = ScriptedBoard {
        ticks,
        t: 0,
        spec,
        white: Renderer::new(
            &rig,
            &white_pattern(rig.projector.width, rig.projector.height),
            opts.clone(),
        )
        .unwrap(),
        board: BoardRenderer::new(&rig, spec, &patterns, opts).unwrap(),
        sequences: 0,
    };
    let board = BoardGeometry::Chessboard {
        inner_cols: spec.inner_cols,
        inner_rows: spec.inner_rows,
        square_mm: spec.square,
    };
    let mut poses: Vec<LivePose> = Vec::new();
    let mut events: Vec<Progress> = Vec::new();
    let frames = collect_poses(
        &mut src,
        &board,
        &live,
        &mut |i, p| {
            assert_eq!(i, poses.len());
            poses.push(p);
            Ok(())
        },
        &mut |p| events.push(p.clone()),
    );
    let frames = match frames {
        Ok(f) => f,
        Err(e) => {
            for ev in &events {
                if !matches!(ev, Progress::Holding { .. } | Progress::Searching { .. }) {
                    eprintln!("{ev}");
                }
            }
            panic!("{e}: {} poses taken", poses.len());
        }
    };
    eprintln!(
        "{frames} white images, {} sequences, {} ticks",
        src.sequences, src.t
    );
    for e in &events {
        if !matches!(e, Progress::Holding { .. } | Progress::Searching { .. }) {
            eprintln!("{e}");
        }
    }
    assert_eq!(poses.len(), wanted.len());
    // every taken pose is a held pose, in order (never the short pause nor the moving board)
    for (i, (p, f)) in poses.iter().zip(&wanted).enumerate() {
        let d = corner_rms(&p.corners, &true_corners(&rig, &spec, f));
        eprintln!("pose {i}: {d:.3} px from the truth");
        assert!(d < 0.5, "pose {i}: corners {d} px RMS from the held pose");
        assert_eq!(p.fringes.len(), patterns.image_count());
    }
    let moved = events
        .iter()
        .filter(|e| matches!(e, Progress::Moved { .. }))
        .count();
    assert_eq!(moved, 1, "the board moved during one sequence");
    assert!(events
        .iter()
        .any(|e| matches!(e, Progress::TooSimilar { like: 1, .. })));
    assert!(events.contains(&Progress::Taken { pose: 8, of: 8 }));
    // sequences: one per taken pose and one for the board that moved (a too-similar or a
    // too-short pause starts none)
    assert_eq!(src.sequences, wanted.len() + 1);

    let names: Vec<String> = (0..poses.len()).map(|i| format!("pose_{i:02}")).collect();
    let views: Vec<View<'_>> = poses
        .iter()
        .zip(&names)
        .map(|(p, n)| View {
            name: n,
            white: &p.white,
            fringes: &p.fringes,
        })
        .collect();
    let r = calibrate(&board, &patterns, &views, &CalibrateOptions::default()).unwrap();
    let (est, truth) = (&r.calibration, &rig);
    eprintln!(
        "{} views; RMS camera {:.4} projector {:.4}\nest {:?} {:?}\ntrue {:?} {:?}",
        r.report.used_views,
        r.report.camera_rms,
        r.report.projector_rms,
        est.camera,
        est.projector,
        truth.camera,
        truth.projector
    );
    for (e, t) in [
        (&est.camera, &truth.camera),
        (&est.projector, &truth.projector),
    ] {
        // 8 poses instead of the 30 of `fringecast calibrate`'s test: the focal length bound is
        // the same, the principal point's is 2 px instead of 1
        assert!(
            (e.fx - t.fx).abs() / t.fx < 0.002,
            "fx {} vs {}",
            e.fx,
            t.fx
        );
        assert!(
            (e.fy - t.fy).abs() / t.fy < 0.002,
            "fy {} vs {}",
            e.fy,
            t.fy
        );
        assert!((e.cx - t.cx).abs() < 2.0, "cx {} vs {}", e.cx, t.cx);
        assert!((e.cy - t.cy).abs() < 2.0, "cy {} vs {}", e.cy, t.cy);
    }
    assert!(r.report.camera_rms < 0.05);
    assert!(r.report.projector_rms < 0.1);
}

/// A source without a board: the collector gives up after `max_frames` with a message.
struct NoBoard(Renderer, usize);

impl BoardSource for NoBoard {
    fn white(&mut self) -> Result<Option<Plane<u8>>, String> {
        self.1 += 1;
        Ok(Some(
            self.0
                .render(&Scene { surfaces: vec![] }, self.1 as u64)
                .images
                .swap_remove(0),
        ))
    }
    fn sequence(&mut self) -> Result<Sequence, String> {
        Err("no sequence expected".into())
    }
}

#[test]
fn gives_up_without_a_board_and_refuses_bad_options() {
    let rig = default_rig();
    let spec = BoardSpec::default();
    let board = BoardGeometry::Chessboard {
        inner_cols: spec.inner_cols,
        inner_rows: spec.inner_rows,
        square_mm: spec.square,
    };
    let r = Renderer::new(
        &rig,
        &white_pattern(rig.projector.width, rig.projector.height),
        RenderOptions::default(),
    )
    .unwrap();
    let mut src = NoBoard(r, 0);
    let opts = LiveOptions {
        poses: 2,
        max_frames: Some(4),
        ..Default::default()
    };
    let mut searching = 0;
    let e = collect_poses(
        &mut src,
        &board,
        &opts,
        &mut |_, _| panic!("no pose expected"),
        &mut |p| {
            assert!(matches!(p, Progress::Searching { pose: 1, of: 2 }), "{p:?}");
            searching += 1;
        },
    )
    .unwrap_err();
    assert_eq!(searching, 4);
    assert_eq!(src.1, 4);
    let msg = e.to_string();
    assert!(
        msg.contains("0 of 2 poses taken in 4 images") && msg.contains("21×15 board"),
        "{msg}"
    );
    for bad in [
        LiveOptions {
            still_frames: 1,
            ..Default::default()
        },
        LiveOptions {
            poses: 0,
            ..Default::default()
        },
        LiveOptions {
            still_rms_px: f64::NAN,
            ..Default::default()
        },
    ] {
        let e = collect_poses(&mut src, &board, &bad, &mut |_, _| Ok(()), &mut |_| {}).unwrap_err();
        assert!(matches!(e, CalibError::Option { .. }), "{e}");
    }
}
