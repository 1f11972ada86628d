//! `fringecast encode --codec h264:…`, `decode rec.mp4 | index.m3u8` and `eval` with H.264,
//! end to end on a short simulated sequence; bad recordings fail and leave nothing behind.

mod common;
use common::fc;

use std::path::Path;

fn ffmpeg(args: &[&str]) {
    let st = std::process::Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y"])
        .args(args)
        .status()
        .expect("the ffmpeg command line tool (scripts/install-deps.sh installs it)");
    assert!(st.success(), "ffmpeg {args:?}");
}

fn xyz(dir: &Path, i: usize) -> Vec<f32> {
    fringecast_io::npy::read_xyz(&dir.join(format!("frame_{i:06}_xyz.npy")))
        .unwrap()
        .2
}

fn same_bits(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

#[test]
fn h264_encode_decode_hls_and_eval() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let cap = t.join("cap");
    let frames = 6;
    fc().args([
        "simulate",
        "--scene",
        "bust",
        "--frames",
        &frames.to_string(),
        "--out",
    ])
    .arg(&cap)
    .assert()
    .success();
    // The same encoded images as PNG stills and as lossless H.264 (+ HLS).
    fc().arg("encode")
        .arg(&cap)
        .args(["--codec", "png", "--layout", "luma_tiles", "--out"])
        .arg(t.join("png"))
        .assert()
        .success();
    fc().arg("encode")
        .arg(&cap)
        .args([
            "--codec",
            "h264:lossless:keyint=4:preset=ultrafast",
            "--layout",
            "luma_tiles",
            "--hls",
            "--out",
        ])
        .arg(t.join("vid"))
        .assert()
        .success();
    let hls = t.join("vid/hls");
    let playlist = std::fs::read_to_string(hls.join("index.m3u8")).unwrap();
    assert_eq!(playlist.matches("#EXTINF").count(), 2, "{playlist}");
    assert!(hls.join("seg_000000.ts").is_file() && hls.join("init.json").is_file());
    for (name, input) in [
        ("d_png", t.join("png")),
        ("d_mp4", t.join("vid/rec.mp4")),
        ("d_hls", hls.join("index.m3u8")),
    ] {
        fc().arg("decode")
            .arg(&input)
            .arg("--out")
            .arg(t.join(name))
            .arg("--xyz")
            .assert()
            .success();
    }
    for i in 0..frames {
        let png = xyz(&t.join("d_png"), i);
        assert!(png.iter().filter(|v| v.is_finite()).count() > 100_000);
        assert!(same_bits(&png, &xyz(&t.join("d_mp4"), i)), "mp4 frame {i}");
        assert!(same_bits(&png, &xyz(&t.join("d_hls"), i)), "hls frame {i}");
    }
    assert!(t.join("d_mp4/frame_000000.ply").is_file());
    assert!(t.join("d_mp4/frame_000000_texture.png").is_file());

    // HLS written by FFmpeg's own muxer from our recording, parameters in a sidecar.
    let ff = t.join("ffhls");
    std::fs::create_dir(&ff).unwrap();
    let rec = t.join("vid/rec.mp4").display().to_string();
    let idx = ff.join("index.m3u8").display().to_string();
    ffmpeg(&[
        "-i",
        &rec,
        "-c",
        "copy",
        "-f",
        "hls",
        "-hls_time",
        "1",
        "-hls_playlist_type",
        "vod",
        &idx,
    ]);
    // Without parameters: a clear error, nothing written.
    let out = fc()
        .arg("decode")
        .arg(ff.join("index.m3u8"))
        .arg("--out")
        .arg(t.join("d_ff0"))
        .assert()
        .failure();
    let err = String::from_utf8_lossy(&out.get_output().stderr).into_owned();
    assert!(
        err.contains("--params") && err.contains("init.json"),
        "{err}"
    );
    assert!(!t.join("d_ff0").exists());
    fc().arg("decode")
        .arg(ff.join("index.m3u8"))
        .arg("--params")
        .arg(hls.join("init.json"))
        .arg("--out")
        .arg(t.join("d_ff"))
        .arg("--xyz")
        .assert()
        .success();
    for i in 0..frames {
        assert!(
            same_bits(&xyz(&t.join("d_png"), i), &xyz(&t.join("d_ff"), i)),
            "ffmpeg hls frame {i}"
        );
    }

    // eval: stills and video side by side.
    let report = t.join("eval.json");
    let out = fc()
        .arg("eval")
        .arg(&cap)
        .args([
            "--layout",
            "luma_tiles",
            "--codec",
            "png",
            "--codec",
            "h264:lossless:preset=ultrafast",
            "--codec",
            "h264:crf=12:layout=paper_mosaic",
            "--codec",
            "h264:crf=16:layout=luma_tiles_dual:fine=8:pix=gray10",
            "--json",
        ])
        .arg(&report)
        .assert()
        .success();
    let stdout = String::from_utf8(out.get_output().stdout.clone()).unwrap();
    assert!(
        stdout.contains("h264:crf=12:layout=paper_mosaic") && stdout.contains("Mbps"),
        "{stdout}"
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let r = v["results"].as_array().unwrap();
    assert_eq!(r.len(), 4);
    // Lossless H.264 decodes exactly what PNG does.
    assert_eq!(r[0]["mean_3d_mm"], r[1]["mean_3d_mm"]);
    assert!(
        r[1]["bytes_per_frame"].as_f64().unwrap() < r[0]["bytes_per_frame"].as_f64().unwrap() * 2.0
    );
    for x in r {
        let m = x["mean_3d_mm"].as_f64().unwrap();
        assert!(m.is_finite() && m < 1.0, "{}: {m}", x["codec"]);
        assert!(
            x["missing_percent"].as_f64().unwrap() < 1.0,
            "{}",
            x["codec"]
        );
        assert_eq!(x["frames"].as_array().unwrap().len(), frames);
    }
    assert_eq!(r[3]["params"]["fine_factor"].as_f64(), Some(8.0));
}

#[test]
fn bad_recordings_fail_and_leave_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let bad = |input: &Path, needle: &str| {
        let out_dir = t.join("out");
        let out = fc()
            .arg("decode")
            .arg(input)
            .arg("--out")
            .arg(&out_dir)
            .assert()
            .failure();
        let err = String::from_utf8_lossy(&out.get_output().stderr).into_owned();
        assert!(err.contains(needle), "{}: {err}", input.display());
        assert!(!out_dir.exists());
    };
    let plain = t.join("plain.mp4");
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc2=s=64x48:d=0.2",
        "-c:v",
        "libx264",
        &plain.display().to_string(),
    ]);
    bad(&plain, "no fringecast codec parameters");
    let other = t.join("mpeg4.mp4");
    ffmpeg(&[
        "-f",
        "lavfi",
        "-i",
        "testsrc2=s=64x48:d=0.2",
        "-c:v",
        "mpeg4",
        &other.display().to_string(),
    ]);
    bad(&other, "expected H.264");
    let bytes = std::fs::read(&plain).unwrap();
    let cut = t.join("cut.mp4");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    bad(&cut, "truncated");
    let junk = t.join("junk.mp4");
    std::fs::write(&junk, b"not a video").unwrap();
    bad(&junk, "not a readable video");
}
