//! The live rig closed loop with no optics (docs/live-rig.md): the projector window on an X
//! virtual framebuffer (Xvfb) and an x11grab "camera" looking at that same screen, so camera
//! pixel = projector pixel. `sync-test` measures the settle delay, `capture` writes pattern
//! sequences through the real window, camera and software sync, and `decode-correspondence`
//! must give the identity map on every frame written. An injected slip (a doubled frame, a
//! frame showing the previous pattern) must be detected, counted in sync.json and never
//! written. `serve --source live:rig.toml` must stream the loop.
//!
//! Skipped with a message when Xvfb is missing (scripts/install-deps.sh installs it).
//! `FRINGECAST_LIVE_FRAMES` sets the closed loop's sequence count (default 300).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use fringecast_testkit::x11::{have, Xvfb};

/// The projector (= screen = camera) size.
const W: usize = 256;
const H: usize = 192;

/// One closed loop at a time (each has its own X server, but they share the CPU).
static SERIAL: Mutex<()> = Mutex::new(());

/// A calibration whose projector is the screen (decode-correspondence needs none; the rig
/// file and the stream want one of the right projector size).
fn write_calibration(path: &Path) {
    let mut c = fringecast_sim::rig_with_camera(W, H);
    // the projector scaled as rig_with_camera scales the camera (same field, relative centre)
    let p = &mut c.projector;
    let (sx, sy) = (W as f64 / p.width as f64, H as f64 / p.height as f64);
    p.cx = (p.cx + 0.5) * sx - 0.5;
    p.cy = (p.cy + 0.5) * sy - 0.5;
    p.fx *= sx;
    p.fy *= sx;
    p.width = W;
    p.height = H;
    fringecast_io::write_calibration(path, &c).unwrap();
}

/// A rig file for the closed loop on display `:n`; `extra` is appended at the top level.
fn write_rig(dir: &Path, n: u32, settle_ms: f64, extra: &str) -> PathBuf {
    write_calibration(&dir.join("calibration.json"));
    let path = dir.join("rig.toml");
    let text = format!(
        r#"calibration = "calibration.json"
periods = [16.0, 256.0]
steps = 3
axis = "x"
{extra}

[projector]
kind = "window"
display = ":{n}"
# the camera sees the screen exactly: keep the brightest samples under its clipping level
levels = [8, 247]

[camera]
kind = "ffmpeg"
format = "x11grab"
url = ":{n}.0+0,0"
trigger = "software"
options = {{ video_size = "{W}x{H}", framerate = "120", draw_mouse = "0" }}

[sync]
mode = "software"
settle_ms = {settle_ms}
timeout_ms = 3000
"#
    );
    std::fs::write(&path, text).unwrap();
    path
}

fn fc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fringecast"))
}

fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// `sync-test` on the loop: its suggested settle delay (at least 10 ms, for a loaded machine).
fn measured_settle(dir: &Path, n: u32) -> f64 {
    let rig = write_rig(dir, n, 30.0, "");
    let json = dir.join("sync-test.json");
    let stdout = run_ok(
        fc().args(["sync-test", "--rounds", "4", "--hold-ms", "200", "--json"])
            .arg(&json)
            .arg("--rig")
            .arg(&rig),
    );
    assert!(stdout.contains("suggested [sync] settle_ms"), "{stdout}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let s = r["suggested_settle_ms"].as_f64().unwrap();
    assert!(s.is_finite() && s > 0.0, "{r}");
    eprintln!("sync-test: {stdout}");
    s.max(10.0) * 1.5
}

/// A float32 NPY (`H×W×2`, little-endian) as (shape, values).
fn read_npy_f32(path: &Path) -> (Vec<usize>, Vec<f32>) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..6], b"\x93NUMPY");
    let (hlen, start) = if b[6] == 1 {
        (u16::from_le_bytes([b[8], b[9]]) as usize, 10)
    } else {
        (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12)
    };
    let header = String::from_utf8_lossy(&b[start..start + hlen]).into_owned();
    assert!(header.contains("'<f4'"), "{header}");
    let shape: Vec<usize> = header
        .split("'shape': (")
        .nth(1)
        .and_then(|r| r.split(')').next())
        .unwrap()
        .split(',')
        .filter_map(|v| v.trim().parse().ok())
        .collect();
    let v = b[start + hlen..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    (shape, v)
}

/// The fraction of camera pixels whose decoded projector x is within 0.5 px of their own x,
/// with a note of how the others fail (not decoded; off by how much, where).
fn identity_fraction(npy: &Path) -> (f64, String) {
    let (shape, xy) = read_npy_f32(npy);
    assert_eq!(shape, vec![H, W, 2], "{}", npy.display());
    let (mut ok, mut nan, mut off) = (0usize, std::collections::BTreeSet::new(), Vec::new());
    for v in 0..H {
        for u in 0..W {
            let x = xy[2 * (v * W + u)];
            if x.is_nan() {
                nan.insert(u);
            } else if (x - u as f32).abs() <= 0.5 {
                ok += 1;
            } else {
                off.push((u, v, x - u as f32));
            }
        }
    }
    let cols: std::collections::BTreeSet<usize> = off.iter().map(|o| o.0).collect();
    let note = format!(
        "{} not decoded (columns {:?}), {} off (first {:?}; columns {:?})",
        W * H - ok - off.len(),
        nan.iter().take(40).collect::<Vec<_>>(),
        off.len(),
        off.iter().take(5).collect::<Vec<_>>(),
        cols.iter().take(40).collect::<Vec<_>>()
    );
    (ok as f64 / (W * H) as f64, note)
}

fn sync_json(capture: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(capture.join("sync.json")).unwrap()).unwrap()
}

/// Capture `frames` sequences, decode them, and check every frame against the identity map.
fn capture_and_check(dir: &Path, rig: &Path, frames: usize) -> serde_json::Value {
    let cap = dir.join("cap");
    let t = Instant::now();
    let stdout = run_ok(
        fc().args(["capture", "--frames", &frames.to_string(), "--rig"])
            .arg(rig)
            .arg("--out")
            .arg(&cap),
    );
    eprintln!(
        "capture of {frames} in {:.1} s: {stdout}",
        t.elapsed().as_secs_f64()
    );
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(cap.join("capture.json")).unwrap()).unwrap();
    assert_eq!(m["frames"], frames);
    assert_eq!(
        (m["width"].as_u64(), m["height"].as_u64()),
        (Some(W as u64), Some(H as u64))
    );
    assert_eq!(m["bit_depth"], 8);
    assert!(m["frame_rate"].as_f64().unwrap() > 0.0);
    assert!(cap.join("rig.json").is_file());
    let corr = dir.join("corr");
    run_ok(
        fc().arg("decode-correspondence")
            .arg(&cap)
            .arg("--out")
            .arg(&corr),
    );
    let mut worst = 1.0f64;
    for i in 0..frames {
        let (f, note) = identity_fraction(&corr.join(format!("frame_{i:06}_correspondence.npy")));
        assert!(
            f >= 0.99,
            "frame {i}: {:.2} % of pixels within 0.5 px of identity, expected ≥ 99 % \
             (an undetected slip or a bad decode): {note}",
            100.0 * f
        );
        worst = worst.min(f);
    }
    eprintln!("worst frame: {:.3} % within 0.5 px", 100.0 * worst);
    let s = sync_json(&cap);
    let good: Vec<_> = s["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["outcome"] == "good")
        .collect();
    assert_eq!(good.len(), frames, "{s}");
    for (i, e) in good.iter().enumerate() {
        assert_eq!(e["frame"], i);
    }
    assert_eq!(s["stats"]["good"], frames as u64);
    s
}

#[test]
fn closed_loop_gives_the_identity_map_with_no_undetected_slip() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(x) = Xvfb::start(W, H, 0) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let settle = measured_settle(tmp.path(), x.number());
    let frames = std::env::var("FRINGECAST_LIVE_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300usize);
    let rig = write_rig(tmp.path(), x.number(), settle, "");
    let s = capture_and_check(tmp.path(), &rig, frames);
    let st = &s["stats"];
    eprintln!("settle {settle:.1} ms, stats {st}");
    // every dropped sequence is in sync.json with its reason, and the counters add up
    let dropped = s["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["outcome"] == "dropped")
        .count() as u64;
    assert_eq!(
        dropped,
        st["dropped_slip"].as_u64().unwrap() + st["dropped_quality"].as_u64().unwrap(),
        "{st}"
    );
}

#[test]
fn an_injected_slip_is_detected_counted_and_not_written() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(x) = Xvfb::start(W, H, 1) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let settle = measured_settle(tmp.path(), x.number());
    // a doubled frame in sequence 2 (frame ids repeat) and, in sequence 5, a frame showing the
    // previous pattern with a fresh id and timestamp (only the image check can see it)
    let rig = write_rig(
        tmp.path(),
        x.number(),
        settle,
        "inject = [{ at = 14, fault = \"double\" }, { at = 33, fault = \"previous_pattern\" }]",
    );
    let s = capture_and_check(tmp.path(), &rig, 10);
    let st = &s["stats"];
    let slips = st["dropped_slip"].as_u64().unwrap();
    let quality = st["dropped_quality"].as_u64().unwrap();
    assert!(
        slips + quality >= 2,
        "two injected faults, expected at least two dropped sequences: {st}"
    );
    assert!(
        quality >= 1,
        "the previous-pattern frame fails the image check: {st}"
    );
    // the doubled frame is caught by the frame-id check itself (a slip), not only by the
    // image check behind it
    assert!(slips >= 1, "the doubled frame is a slip: {st}");
    let seq2 = s["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| e["outcome"] == "dropped" && e["sequence"] == 2)
        .map(|e| e["reason"].as_str().unwrap_or("").to_string())
        .unwrap_or_default();
    assert!(seq2.contains("repeated"), "sequence 2: {seq2:?}");
    let reasons: Vec<_> = s["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["outcome"] == "dropped")
        .map(|e| e["reason"].as_str().unwrap().to_string())
        .collect();
    assert!(reasons.len() >= 2, "{reasons:?}");
    // the two faulted sequences are among the dropped ones (sequence numbers count attempts)
    let dropped_seqs: Vec<u64> = s["sequences"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["outcome"] == "dropped")
        .filter_map(|e| e["sequence"].as_u64())
        .collect();
    eprintln!("dropped sequences {dropped_seqs:?}: {reasons:?}");
    assert!(
        dropped_seqs.contains(&2) && dropped_seqs.contains(&5),
        "faults in sequences 2 and 5, dropped {dropped_seqs:?}: {reasons:?}"
    );
}

fn http_get(addr: &str, path: &str) -> String {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    out
}

fn metric(text: &str, name: &str) -> f64 {
    text.lines()
        .filter(|l| l.starts_with(name))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum()
}

/// A `fringecast serve` process, killed on drop (also when a test panics).
struct Server(Child);

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `serve --video png --source live:RIG` on a free loopback port: the process and its address.
fn serve_live(rig: &Path) -> (Server, String) {
    let (child, addr) = fringecast_testkit::serve::spawn(
        fc().args([
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--video",
            "png",
            "--source",
        ])
        .arg(format!("live:{}", rig.display()))
        .stderr(Stdio::null()),
    );
    (Server(child), addr)
}

#[test]
fn serve_streams_the_live_rig() {
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let Some(x) = Xvfb::start(W, H, 2) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let rig = write_rig(tmp.path(), x.number(), 40.0, "");
    let (server, addr) = serve_live(&rig);
    let t = Instant::now();
    let mut captured = 0.0;
    while t.elapsed() < Duration::from_secs(60) {
        captured = metric(
            &http_get(&addr, "/metrics"),
            "fringecast_frames_captured_total",
        );
        if captured >= 3.0 {
            break;
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    let streams = http_get(&addr, "/streams");
    drop(server);
    assert!(
        captured >= 3.0,
        "live frames captured: {captured}; /streams: {streams}"
    );
    assert!(streams.contains("\"live-rig\""), "{streams}");
    assert!(streams.contains("\"live\""), "{streams}");
}

/// `serve --source live:` with a GenICam camera (the Aravis fake GigE Vision camera on
/// loopback) behind the projector window. The fake camera shows its own test image, not the
/// patterns, so every sequence fails the image check and the stream reports that reason: it
/// proves frames arrive and are checked. The camera process is then killed mid-stream → the
/// server keeps running and the stream's reason becomes the camera's error, naming it; the
/// camera is started again → the stream reconnects by itself and its frames are checked again.
#[test]
fn serve_survives_a_lost_genicam_camera_and_reconnects_when_it_returns() {
    const FAKE: &str = "arv-fake-gv-camera-0.8";
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    if !have(FAKE) {
        eprintln!("skipping: {FAKE} not found (install the Debian package aravis-tools)");
        return;
    }
    let Some(x) = Xvfb::start(W, H, 3) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    write_calibration(&tmp.path().join("calibration.json"));
    let serial = format!("FC{}", std::process::id() % 100_000);
    let rig = tmp.path().join("rig.toml");
    std::fs::write(
        &rig,
        format!(
            r#"calibration = "calibration.json"
periods = [16.0, 256.0]

[projector]
kind = "window"
display = ":{n}"

[camera]
kind = "aravis"
id = "Aravis-Fake-{serial}"
pixel_format = "Mono8"
roi = [0, 0, {W}, {H}]
trigger = "software"

[sync]
mode = "software"
settle_ms = 5
timeout_ms = 1000
quality_limit = 10
"#,
            n = x.number()
        ),
    )
    .unwrap();
    /// The fake camera process, killed on drop.
    struct Fake(Option<Child>);
    impl Fake {
        fn start(serial: &str) -> Fake {
            Fake(Some(
                Command::new(FAKE)
                    .args(["-i", "127.0.0.1", "-s", serial])
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap(),
            ))
        }
        fn kill(&mut self) {
            if let Some(mut c) = self.0.take() {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
    }
    impl Drop for Fake {
        fn drop(&mut self) {
            self.kill();
        }
    }
    let mut fake = Fake::start(&serial);
    std::thread::sleep(Duration::from_millis(500));

    let (server, addr) = serve_live(&rig);
    let wait_for = |what: &str, ok: &dyn Fn() -> bool| {
        let t = Instant::now();
        while !ok() {
            assert!(
                t.elapsed() < Duration::from_secs(90),
                "{what} within 90 s; /streams: {}",
                http_get(&addr, "/streams")
            );
            std::thread::sleep(Duration::from_millis(300));
        }
    };
    let reason = || {
        let body = http_get(&addr, "/streams");
        body.split("\"reason\":\"")
            .nth(1)
            .and_then(|r| r.split('"').next())
            .unwrap_or("")
            .to_string()
    };
    let checked = |r: &str| r.contains("modulated");
    wait_for("frames from the camera reaching the image check", &|| {
        checked(&reason())
    });

    // the camera goes away: the server stays up, the stream names the camera's error
    fake.kill();
    wait_for("the camera's error as the stall reason", &|| {
        let r = reason();
        !r.is_empty() && !checked(&r)
    });
    let lost = reason();
    eprintln!("camera lost: {lost}");
    assert!(
        lost.contains(&serial),
        "the reason names the camera: {lost}"
    );

    // the camera comes back: the stream reconnects and checks its frames again
    let _fake = Fake::start(&serial);
    wait_for("frames again after the camera returned", &|| {
        checked(&reason())
    });
    let health = http_get(&addr, "/healthz");
    eprintln!("after the camera returned: {} / {health}", reason());
    drop(server);
}
