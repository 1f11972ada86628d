//! `fringecast bench`: the JSON report (every stage the issue names, consistent units, the
//! memory bound), `--only`, and bad options. Speed itself is not asserted (shared machines).

mod common;
use common::fc;

use serde_json::Value;

fn bench(args: &[&str]) -> Value {
    let out = fc()
        .args(["bench", "--size", "96x64", "--seconds", "0", "--json"])
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "bench failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("bench --json prints JSON")
}

fn names(r: &Value) -> Vec<String> {
    r["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["name"].as_str().unwrap().to_string())
        .collect()
}

#[test]
fn the_report_has_every_stage_in_consistent_units() {
    let r = bench(&["--threads", "2"]);
    assert_eq!(
        (r["width"].as_u64(), r["height"].as_u64()),
        (Some(96), Some(64))
    );
    assert_eq!(r["threads"].as_u64(), Some(2));
    assert_eq!(r["layout"], "luma_tiles");
    let names = names(&r);
    for want in [
        "wrapped phase",
        "unwrap, two-frequency",
        "jump fix",
        "phase → XYZ",
        "texture, grey → RGB",
        "texture, Bayer demosaic",
        "sensing path, scalar oracle",
        "sensing path, fused fast",
        "frame encoding, luma_tiles",
        "x264 encode",
        "H.264 decode",
        "frame decoding",
        "live path: 6 images",
        "live path, pipelined",
        "memcpy",
    ] {
        assert!(
            names.iter().any(|n| n.starts_with(want)),
            "no {want:?} stage in {names:?}"
        );
    }
    let px = 96.0 * 64.0;
    for s in r["stages"].as_array().unwrap() {
        let (ms, min) = (
            s["ms_per_frame"].as_f64().unwrap(),
            s["min_ms"].as_f64().unwrap(),
        );
        assert!(ms > 0.0 && ms.is_finite() && min > 0.0 && min <= ms, "{s}");
        let fps = s["frames_per_second"].as_f64().unwrap();
        assert!((fps * ms - 1e3).abs() < 1e-6 * 1e3, "{s}");
        let ns = s["ns_per_pixel"].as_f64().unwrap();
        assert!((ns - ms * 1e6 / px).abs() < 1e-9 * ns.max(1.0), "{s}");
    }
    // the memory bound: 6 B in and 19 B out per pixel, the ratio of the medians
    assert_eq!(r["path_bytes"].as_f64(), Some(25.0 * px));
    let stage = |prefix: &str| {
        r["stages"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"].as_str().unwrap().starts_with(prefix))
            .unwrap()["ms_per_frame"]
            .as_f64()
            .unwrap()
    };
    let ratio = r["fast_path_over_memcpy"].as_f64().unwrap();
    let want = stage("sensing path, fused fast") / stage("memcpy");
    assert!((ratio - want).abs() < 1e-9 * want, "{ratio} vs {want}");
    assert!(r["numpy_ms"].is_null());
}

#[test]
fn only_times_the_named_stages_plus_the_fast_path_and_the_memcpy() {
    let r = bench(&["--only", "unwrap,x264 encode"]);
    let names = names(&r);
    assert_eq!(names.len(), 4, "{names:?}");
    assert!(names[0].starts_with("unwrap"), "{names:?}");
    assert!(
        names[1].starts_with("sensing path, fused fast"),
        "{names:?}"
    );
    assert!(names[2].starts_with("x264 encode"), "{names:?}");
    assert!(names[3].starts_with("memcpy"), "{names:?}");
    assert!(r["fast_path_over_memcpy"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_options_fail_with_a_message() {
    for (args, needle) in [
        (vec!["--size", "96"], "expected WxH"),
        (vec!["--size", "axb"], "expected WxH"),
        (vec!["--size", "8x8"], "16 to 8192"),
        (vec!["--seconds=-1"], "--seconds"),
        (vec!["--seconds", "NaN"], "--seconds"),
        (vec!["--layout", "tiles"], "frame layout"),
        (vec!["--video", "h265"], "h264"),
        // 4:2:0 needs an even height; refused before any stage runs
        (vec!["--size", "96x63"], "even width and height"),
    ] {
        let out = fc().arg("bench").args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?} printed a report");
    }
}
