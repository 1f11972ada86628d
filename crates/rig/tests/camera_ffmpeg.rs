//! FFmpeg input devices through libavdevice, against an X virtual framebuffer (`Xvfb`, Debian
//! package xvfb) painted with `xsetroot` (x11-xserver-utils) and read with x11grab.

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fringecast_rig::config::{CameraConfig, CameraKind};
use fringecast_rig::{Camera, CameraFrame, FfmpegCamera, FrameData, RigError, TriggerMode};
use fringecast_testkit::x11::{free_display, have, Xvfb};

fn skip_without_x() -> bool {
    for (cmd, package) in [("Xvfb", "xvfb"), ("xsetroot", "x11-xserver-utils")] {
        if !have(cmd) {
            eprintln!("skipping: {cmd} not found (install the Debian package {package})");
            return true;
        }
    }
    false
}

/// A 320×240 Xvfb on display `:n`, painted black once it answers (stopped on drop).
fn start_x(n: u32) -> Xvfb {
    let x = Xvfb::start_on(n, 320, 240);
    let started = Instant::now();
    while !paint(&x, "#000000") {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "Xvfb :{n} came up"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    x
}

/// Fill the root window with a colour; `false` while the server is not up.
fn paint(x: &Xvfb, colour: &str) -> bool {
    Command::new("xsetroot")
        .args(["-display", &x.display(), "-solid", colour])
        .stderr(Stdio::null())
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

fn config(url: &str, trigger: TriggerMode) -> CameraConfig {
    let mut options = BTreeMap::new();
    options.insert("video_size".to_string(), "320x240".to_string());
    options.insert("draw_mouse".to_string(), "0".to_string());
    CameraConfig {
        kind: CameraKind::Ffmpeg,
        id: None,
        format: Some("x11grab".into()),
        url: Some(url.to_string()),
        options,
        pixel_format: None,
        exposure_us: None,
        gain_db: None,
        roi: None,
        trigger,
        trigger_line: None,
        buffers: 8,
    }
}

fn grey(frame: &CameraFrame) -> Vec<u8> {
    match &frame.data {
        FrameData::U8(p) => {
            assert_eq!(p.size(), (320, 240));
            let mut v: Vec<u8> = p.as_slice().to_vec();
            v.sort_unstable();
            v.dedup();
            v
        }
        FrameData::U16(_) => panic!("FFmpeg devices give 8-bit grey"),
    }
}

#[test]
fn x11grab_frames_grey_values_timestamps_and_recovery() {
    if skip_without_x() {
        return;
    }
    let n = free_display(0);
    let mut x = start_x(n);
    assert!(paint(&x, "#404040"));
    let url = format!(":{n}.0+0,0");
    let mut cam = FfmpegCamera::open(&config(&url, TriggerMode::FreeRunning)).expect("open");
    assert_eq!(cam.size(), (320, 240));
    assert!(cam.name().contains(&url), "{}", cam.name());
    cam.start().expect("start");
    let mut stamps = Vec::new();
    let mut ids = Vec::new();
    for _ in 0..10 {
        let f = cam.next_frame(Duration::from_secs(5)).expect("frame");
        // swscale's RGB → GRAY8 is full-range BT.601 luma: #404040 is exactly 64.
        assert_eq!(grey(&f), vec![64], "a solid #404040 screen is grey 64");
        stamps.push(f.device_timestamp_ns);
        ids.push(f.frame_id);
    }
    for w in stamps.windows(2) {
        assert!(w[1] > w[0], "timestamps increase: {stamps:?}");
    }
    for w in ids.windows(2) {
        assert_eq!(w[1], w[0] + 1, "frame ids count: {ids:?}");
    }
    assert_eq!(
        cam.timestamps_are_wall_clock(),
        None,
        "decided only on a trigger"
    );
    assert!(cam.trigger().is_err(), "no trigger when free running");
    drop(cam);

    // Software trigger: the frame after the trigger shows what was painted before it.
    let mut cam = FfmpegCamera::open(&config(&url, TriggerMode::Software)).expect("open");
    cam.start().expect("start");
    for (colour, value) in [("#c0c0c0", 192u8), ("#ff0000", 76), ("#404040", 64)] {
        assert!(paint(&x, colour));
        cam.trigger().expect("trigger");
        let f = cam
            .next_frame(Duration::from_secs(5))
            .expect("frame after trigger");
        assert_eq!(grey(&f), vec![value], "{colour} after the trigger");
    }
    assert_eq!(
        cam.timestamps_are_wall_clock(),
        Some(true),
        "x11grab stamps frames with wall-clock time"
    );

    // The X server dies mid-stream: a clear error naming the device; then it comes back.
    x.kill();
    let err = cam
        .next_frame(Duration::from_secs(2))
        .expect_err("no frames from a dead server");
    eprintln!("after the X server died: {err}");
    assert!(
        matches!(
            err,
            RigError::Disconnected { .. } | RigError::Timeout { .. }
        ),
        "{err}"
    );
    assert!(err.to_string().contains(&url), "names the device: {err}");
    let away = cam.reopen().expect_err("no server to reopen");
    assert!(away.to_string().contains(&url), "{away}");
    let x2 = start_x(n);
    assert!(paint(&x2, "#c0c0c0"));
    cam.reopen().expect("reopen after the server is back");
    cam.trigger().expect("trigger");
    let f = cam
        .next_frame(Duration::from_secs(5))
        .expect("frame after reopen");
    assert_eq!(grey(&f), vec![192]);
    drop(cam);
    drop(x2);
}

#[test]
fn missing_device_unknown_format_and_options_are_clear_errors() {
    if skip_without_x() {
        return;
    }
    // No server on this display.
    let n = free_display(3) + 7;
    let url = format!(":{n}.0+0,0");
    let err =
        FfmpegCamera::open(&config(&url, TriggerMode::FreeRunning)).expect_err("no X server there");
    assert!(matches!(err, RigError::NotFound { .. }), "{err}");
    assert!(err.to_string().contains(&url), "names the url: {err}");

    let mut cfg = config(&url, TriggerMode::FreeRunning);
    cfg.format = Some("no_such_device_format".into());
    let err = FfmpegCamera::open(&cfg).expect_err("unknown format");
    assert!(
        matches!(err, RigError::Config(_)) && err.to_string().contains("no_such_device_format"),
        "{err}"
    );

    let mut cfg = config(&url, TriggerMode::Hardware);
    cfg.format = Some("x11grab".into());
    let err = FfmpegCamera::open(&cfg).expect_err("no hardware trigger");
    assert!(err.to_string().contains("hardware"), "{err}");

    // An option x11grab does not know, on a live server.
    let x = start_x(free_display(5));
    let url = format!(":{}.0+0,0", x.number());
    let mut cfg = config(&url, TriggerMode::FreeRunning);
    cfg.options.insert("no_such_option".into(), "1".into());
    let err = FfmpegCamera::open(&cfg).expect_err("unknown option");
    assert!(
        matches!(err, RigError::Config(_)) && err.to_string().contains("no_such_option"),
        "{err}"
    );
}
