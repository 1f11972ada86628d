//! The projector window under Xvfb: when fringecast says pattern k is presented, a screenshot
//! of the X screen shows pattern k pixel for pixel (also through a gamma table, and for the
//! white and black stills); a monitor of another size is refused with both sizes.
//!
//! winit opens the window system once per process, so every case runs in one test, on one
//! Xvfb, in sequence. Without Xvfb (Debian package `xvfb`) the test says so and passes.

use std::path::Path;
use std::time::{Duration, Instant};

use fringecast_core::{FringeAxis, PatternSet, Plane};
use fringecast_rig::config::{MonitorChoice, ProjectorKind};
use fringecast_rig::projector::shutdown_window_system;
use fringecast_rig::{Projector, ProjectorConfig, RigError, Still, WindowProjector};
use fringecast_testkit::x11::Xvfb;
use x11rb::connection::Connection;
use x11rb::protocol::xproto::{ConnectionExt as _, ImageFormat, ImageOrder};
use x11rb::rust_connection::RustConnection;

/// The Xvfb of this test (testkit), whose drop first shuts the projector's window thread
/// down, then stops the server.
struct Screen {
    display: String,
    _x: Xvfb,
}

impl Screen {
    fn start(width: usize, height: usize) -> Option<Screen> {
        let x = Xvfb::start(width, height, 0)?;
        Some(Screen {
            display: x.display(),
            _x: x,
        })
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        shutdown_window_system();
    }
}

/// The X screen as R, G, B per pixel (row-major), read with GetImage on the root window.
fn screenshot(conn: &RustConnection, root: u32, w: usize, h: usize) -> Vec<[u8; 3]> {
    let setup = conn.setup();
    assert_eq!(setup.image_byte_order, ImageOrder::LSB_FIRST);
    let fmt = setup.pixmap_formats.iter().find(|f| f.depth == 24).unwrap();
    assert_eq!(
        fmt.bits_per_pixel, 32,
        "expected 32 bits per pixel at depth 24"
    );
    let img = conn
        .get_image(ImageFormat::Z_PIXMAP, root, 0, 0, w as u16, h as u16, !0)
        .unwrap()
        .reply()
        .unwrap();
    assert_eq!(img.depth, 24);
    assert_eq!(img.data.len(), w * h * 4);
    img.data
        .chunks_exact(4)
        .map(|px| [px[2], px[1], px[0]])
        .collect()
}

/// Assert the screen shows `want` (grey levels) exactly: R = G = B = want at every pixel.
fn assert_screen(shot: &[[u8; 3]], want: &Plane<u8>, what: &str) {
    assert_eq!(shot.len(), want.len());
    let w = want.width();
    let bad: Vec<usize> = shot
        .iter()
        .zip(want.as_slice())
        .enumerate()
        .filter(|(_, (s, &v))| **s != [v, v, v])
        .map(|(i, _)| i)
        .collect();
    if let Some(&i) = bad.first() {
        panic!(
            "{what}: {} of {} pixels differ; first at ({}, {}): screen {:?}, expected {}",
            bad.len(),
            shot.len(),
            i % w,
            i / w,
            shot[i],
            want.as_slice()[i]
        );
    }
}

fn config(display: &str, gamma: Option<f64>, hold: u32) -> ProjectorConfig {
    ProjectorConfig {
        kind: ProjectorKind::Window,
        display: Some(display.to_string()),
        monitor: None,
        refreshes_per_pattern: hold,
        gamma,
        levels: [0, 255],
    }
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

#[test]
fn window_projector_under_xvfb() {
    let (w, h) = (320, 240);
    let Some(x) = Screen::start(w, h) else {
        return;
    };
    let (conn, screen) = x11rb::connect(Some(&x.display)).unwrap();
    let root = conn.setup().roots[screen].root;

    // --- a display with no X server is refused before winit opens the window system (which
    // it can do once per process): the opens below, on the Xvfb, still work
    let none = (1900..2000)
        .find(|n| !Path::new(&format!("/tmp/.X11-unix/X{n}")).exists())
        .unwrap();
    let small = PatternSet::two_frequency(w, h, FringeAxis::X, 36.0, 380.0);
    let e = WindowProjector::open(&config(&format!(":{none}"), None, 1), &small).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, RigError::Display(_)), "{msg}");
    assert!(
        msg.contains(&format!("cannot connect to X display :{none}")),
        "{msg}"
    );

    // --- a monitor whose size is not the projector's is refused, with both sizes
    let big = PatternSet::two_frequency(400, 300, FringeAxis::X, 36.0, 380.0);
    let e = WindowProjector::open(&config(&x.display, None, 1), &big).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, RigError::Display(_)), "{msg}");
    assert!(msg.contains("320×240") && msg.contains("400×300"), "{msg}");

    // --- a monitor that is not there is named, with the ones there are
    let set = PatternSet::two_frequency(w, h, FringeAxis::X, 36.0, 380.0);
    let mut cfg = config(&x.display, None, 1);
    cfg.monitor = Some(MonitorChoice::Index(3));
    let e = WindowProjector::open(&cfg, &set).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, RigError::NotFound { .. }), "{msg}");
    assert!(
        msg.contains("monitor 3") && msg.contains("320×240 at +0+0"),
        "{msg}"
    );

    // --- every pattern of a two-frequency three-step set, pixel for pixel
    let imgs = fringecast_phase::pattern::render_set(&set).unwrap();
    let mut cfg = config(&x.display, None, 1);
    cfg.monitor = Some(MonitorChoice::Index(0));
    let mut p = WindowProjector::open(&cfg, &set).unwrap();
    assert_eq!(p.size(), (w, h));
    assert_eq!(p.pattern_count(), 6);
    let period = p.refresh_period();
    eprintln!("{p:?}");
    assert_screen(
        &screenshot(&conn, root, w, h),
        &Plane::new(w, h, 0),
        "after open (black)",
    );
    let mut last: Option<fringecast_rig::Presented> = None;
    let mut latencies = Vec::new();
    // in order, then out of order (so a projector a step behind would fail)
    for k in [0, 1, 2, 3, 4, 5, 4, 1, 5, 0] {
        // wait past the hold, so that show() measures only the present
        std::thread::sleep(period + Duration::from_millis(2));
        let t0 = Instant::now();
        let pr = p.show(Still::Pattern(k)).unwrap();
        latencies.push(pr.at.duration_since(t0));
        assert_eq!(pr.pattern, Some(k));
        assert!(
            !pr.from_vsync,
            "X11 through softbuffer has no vsync feedback"
        );
        if let Some(prev) = last {
            assert!(
                pr.at > prev.at && pr.present_id > prev.present_id,
                "{prev:?} {pr:?}"
            );
        }
        last = Some(pr);
        assert_screen(
            &screenshot(&conn, root, w, h),
            &imgs[k],
            &format!("pattern {k}"),
        );
    }

    // --- stills, and a pattern that is not in the set
    let pr = p.show(Still::White).unwrap();
    assert_eq!(pr.pattern, None);
    assert_screen(
        &screenshot(&conn, root, w, h),
        &Plane::new(w, h, 255),
        "white",
    );
    p.show(Still::Black).unwrap();
    assert_screen(
        &screenshot(&conn, root, w, h),
        &Plane::new(w, h, 0),
        "black",
    );
    let e = p.show(Still::Pattern(6)).unwrap_err().to_string();
    assert!(e.contains("pattern 6") && e.contains("6 patterns"), "{e}");
    assert_screen(
        &screenshot(&conn, root, w, h),
        &Plane::new(w, h, 0),
        "black kept after a refused show",
    );
    drop(p);

    // --- a second window in the same process: horizontal fringes, gamma 2.2 pre-compensated
    // into the output range [12, 230], two refreshes per pattern
    let gamma = 2.2;
    let (lo, hi) = (12.0, 230.0);
    let set_y = PatternSet::two_frequency(w, h, FringeAxis::Y, 24.0, 300.0);
    let imgs_y = fringecast_phase::pattern::render_set(&set_y).unwrap();
    let mut cfg = config(&x.display, Some(gamma), 2);
    cfg.levels = [lo as u8, hi as u8];
    let mut p = WindowProjector::open(&cfg, &set_y).unwrap();
    let lut: Vec<u8> = (0..=255u32)
        .map(|v| (lo + (hi - lo) * (v as f64 / 255.0).powf(1.0 / gamma)).round() as u8)
        .collect();
    let mut last: Option<fringecast_rig::Presented> = None;
    let mut intervals = Vec::new();
    let mut differs_from_plain = 0;
    for (k, img) in imgs_y.iter().enumerate() {
        let pr = p.show(Still::Pattern(k)).unwrap();
        if let Some(prev) = last {
            // held for at least two refresh periods, counted as two refreshes
            let dt = pr.at.duration_since(prev.at);
            intervals.push(dt);
            assert!(dt >= period * 2, "{dt:?} < 2 × {period:?}");
            assert!(pr.present_id >= prev.present_id + 2, "{prev:?} {pr:?}");
        }
        last = Some(pr);
        let want = img.map(|v| lut[usize::from(v)]);
        let shot = screenshot(&conn, root, w, h);
        assert_screen(&shot, &want, &format!("pattern {k}, gamma {gamma}"));
        differs_from_plain += shot
            .iter()
            .zip(img.as_slice())
            .filter(|(s, &v)| s[0] != v)
            .count();
    }
    assert!(differs_from_plain > 0, "gamma changed nothing");
    p.show(Still::White).unwrap();
    assert_screen(
        &screenshot(&conn, root, w, h),
        &Plane::new(w, h, hi as u8),
        "white, gamma and levels",
    );
    drop(p);

    let mean = |v: &[Duration]| v.iter().map(|d| ms(*d)).sum::<f64>() / v.len() as f64;
    let max = |v: &[Duration]| v.iter().map(|d| ms(*d)).fold(0.0, f64::max);
    eprintln!(
        "refresh period {:.3} ms; show() to presented ({w}×{h}, no hold): mean {:.3} ms, max \
         {:.3} ms; present-to-present at 2 refreshes per pattern: mean {:.3} ms, max {:.3} ms",
        ms(period),
        mean(&latencies),
        max(&latencies),
        mean(&intervals),
        max(&intervals)
    );
    drop(x);
}
