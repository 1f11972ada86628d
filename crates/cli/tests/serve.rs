//! `fringecast serve --record rec.mp4`: SIGINT and SIGTERM shut the server down cleanly and
//! finish the recording (readable by ffprobe, every frame decodable, no temporary left); the
//! recording then serves as `--source rec.mp4`.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Start `fringecast serve ARGS` on a free port; returns the child and the address it printed.
fn serve(args: &[&str]) -> (Child, String) {
    serve_logging(args, Stdio::null())
}

/// [`serve`], its log to `log`.
fn serve_logging(args: &[&str], log: Stdio) -> (Child, String) {
    fringecast_testkit::serve::spawn(
        Command::new(env!("CARGO_BIN_EXE_fringecast"))
            .arg("serve")
            .args(["--listen", "127.0.0.1:0"])
            .args(args)
            .stderr(log),
    )
}

fn signal(child: &Child, sig: &str) {
    let st = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
}

fn wait(child: &mut Child) -> std::process::ExitStatus {
    let t = Instant::now();
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if t.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("fringecast serve did not stop within 60 s of the signal");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn ffprobe_frames(path: &Path) -> usize {
    let out = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-count_frames"])
        .args(["-show_entries", "stream=nb_read_frames", "-of", "csv=p=0"])
        .arg(path)
        .output()
        .expect("ffprobe (scripts/install-deps.sh installs it)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().parse().unwrap()
}

#[test]
fn sigint_and_sigterm_finish_the_recording() {
    let tmp = tempfile::tempdir().unwrap();
    for sig in ["-INT", "-TERM"] {
        let rec = tmp.path().join(format!("rec{sig}.mp4"));
        let log_path = tmp.path().join(format!("serve{sig}.log"));
        let log = std::fs::File::create(&log_path).unwrap();
        let (mut child, addr) = serve_logging(
            &[
                "--source",
                "sim:sphere",
                "--loop-frames",
                "2",
                "--record",
                rec.to_str().unwrap(),
            ],
            log.into(),
        );
        // a WebSocket client stays connected through the shutdown
        let ws = std::net::TcpStream::connect(&addr).unwrap();
        std::thread::sleep(Duration::from_secs(2));
        signal(&child, sig);
        let st = wait(&mut child);
        drop(ws);
        assert!(st.success(), "{sig}: {st:?}");
        let names: Vec<String> = std::fs::read_dir(tmp.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(
            names
                .iter()
                .all(|n| !n.ends_with(".part") && !n.starts_with('.')),
            "temporary left: {names:?}"
        );
        let r = fringecast_video::Mp4Reader::open(&rec, &Default::default()).unwrap();
        // a finished fragmented MP4: every fragment complete
        let whole = fringecast_video::recover(&rec, &Default::default()).unwrap();
        assert_eq!(whole.torn_tail_bytes, 0, "{sig}: {:?}", whole.tail);
        let n = whole.access_units.len();
        assert!(n >= 1, "{sig}: no frames recorded");
        // finished, not merely cut at its last fragment as a kill leaves it: the fragment
        // being built when the signal came is in the file, and the log says so
        let log = std::fs::read_to_string(&log_path).unwrap();
        let line = log
            .lines()
            .find(|l| l.contains("finished:") && l.contains("recording"))
            .unwrap_or_else(|| {
                panic!("{sig}: the log does not say the recording finished:\n{log}")
            });
        assert!(
            line.contains(&format!("finished: {n} frames in")),
            "{sig}: {n} frames in the file, the log says: {line}"
        );
        assert!(r.header().frame.calibration.is_some());
        assert_eq!(ffprobe_frames(&rec), n, "{sig}");
        let g = r.header().geometry();
        let mut reader = fringecast_video::VideoReader::new(r, &g).unwrap();
        let mut img = fringecast_codec::EncodedImage::default();
        let mut decoded = 0;
        while reader.next_image(&mut img).unwrap().is_some() {
            decoded += 1;
        }
        assert_eq!(decoded, n, "{sig}: every recorded frame decodes");
    }
    // the recording is a source
    let rec = tmp.path().join("rec-INT.mp4");
    let (mut child, addr) = serve(&["--source", rec.to_str().unwrap()]);
    let mut s = std::net::TcpStream::connect(&addr).unwrap();
    use std::io::{Read, Write};
    s.write_all(b"GET /streams HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
        .unwrap();
    let mut body = String::new();
    s.read_to_string(&mut body).unwrap();
    assert!(body.contains("\"id\":\"rec-INT\""), "{body}");
    signal(&child, "-TERM");
    assert!(wait(&mut child).success());
}

#[test]
fn source_given_more_than_once_serves_several_streams() {
    let (mut child, addr) = serve(&[
        "--source",
        "sim:sphere",
        "--source",
        "sim:steps",
        "--loop-frames",
        "2",
        "--video",
        "png",
    ]);
    let body = fringecast_testkit::http::get_blocking(&addr, "/streams");
    assert!(body.starts_with("HTTP/1.1 200"), "{body}");
    let json = &body[body.find("\r\n\r\n").unwrap() + 4..];
    let v: serde_json::Value = serde_json::from_str(json).unwrap();
    let ids: Vec<&str> = v["streams"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, ["sphere", "steps"], "{json}");
    signal(&child, "-TERM");
    assert!(wait(&mut child).success());
    // two sources with one id are refused, with a message that says so
    let out = Command::new(env!("CARGO_BIN_EXE_fringecast"))
        .args(["serve", "--listen", "127.0.0.1:0", "--loop-frames", "2"])
        .args(["--source", "sim:sphere", "--source", "sim:sphere"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("two sources have the id"), "{err}");
}

#[test]
fn serve_ladder_flags_are_checked_before_any_source_loads() {
    for (args, want) in [
        (
            &["--ladder", "--video", "h264:crf=20:preset=ultrafast"][..],
            "--rendition NAME=SPEC",
        ),
        (
            &["--ladder", "--codec", "hevc10s"][..],
            "no ladder for codec",
        ),
        (&["--rendition", "cellular"][..], "expected NAME=SPEC"),
        (
            &["--rendition", "main=h264:crf=30"][..],
            "other than \"main\"",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_fringecast"))
            .args(["serve", "--listen", "127.0.0.1:0", "--loop-frames", "2"])
            .args(["--source", "sim:sphere"])
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} was accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
    }
}
