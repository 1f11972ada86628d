//! The real capture `shared/data/real/kamino410-object1` (kamino410/phase-shifting: x and y
//! fringes at T = 200/3 and 100 px, OpenCV Gray code on 100 px cells with inverses), read with
//! the manifest of `crates/cli/tests/data` and decoded by `fringecast-phase` directly: the
//! consistency checks must not call a right manifest wrong (no warning), the spatial order
//! check must leave the coordinates smooth and increasing, and the same capture described with
//! a wrong Gray-code offset must fail naming `offset`. Skipped, with a message, when the data
//! folder is absent.

use std::path::{Path, PathBuf};

use fringecast_io::{CaptureFolder, FrameSlices};
use fringecast_phase::correspondence::{Correspondence, DecodeConfig, Decoder, ManifestCheck};
use fringecast_phase::PhaseError;

fn data_dir() -> Option<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real");
    [
        root.join("kamino410-object1"),
        PathBuf::from("/work/shared/data/real/kamino410-object1"),
    ]
    .into_iter()
    .find(|p| p.join("pat00.png").is_file())
}

#[test]
fn kamino410_decodes_without_warnings_and_a_wrong_offset_is_named() {
    let Some(dir) = data_dir() else {
        eprintln!("SKIPPED: shared/data/real/kamino410-object1 is absent");
        return;
    };
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../cli/tests/data/kamino410-object1.capture.json");
    let cap = CaptureFolder::open_with(&dir, &manifest).unwrap();
    let m = cap.manifest.clone();
    let mut bufs = cap.frame_buffers();
    cap.read_frame(0, &mut bufs).unwrap();
    let FrameSlices::U8(imgs) = bufs.as_slices() else {
        panic!("8-bit capture expected")
    };
    let cfg = DecodeConfig {
        manifest_check: ManifestCheck::Warn,
        ..DecodeConfig::default()
    };
    let mut d = Decoder::new(&m.patterns, m.width, m.height, cfg).unwrap();
    let mut out = Correspondence::default();
    d.decode(&imgs, &mut out).unwrap();
    eprintln!("x: {:?}\ny: {:?}", out.stats[0], out.stats[1]);
    assert!(out.warnings.is_empty(), "{:?}", out.warnings);
    let (w, x, y) = (m.width, out.x.as_ref().unwrap(), out.y.as_ref().unwrap());
    // the object (camera columns 680–1040, rows 400–920): smooth, increasing coordinates
    let (mut pairs, mut mono) = ([0usize; 2], [0usize; 2]);
    for v in 400..920 {
        for u in 680..1040 {
            let i = v * w + u;
            if !(x[i].is_finite() && y[i].is_finite()) {
                continue;
            }
            for (k, (a, b)) in [(x[i], x[i + 8]), (y[i], y[i + 8 * w])]
                .into_iter()
                .enumerate()
            {
                if b.is_finite() {
                    pairs[k] += 1;
                    mono[k] += usize::from(b - a > 0.0 && b - a < 24.0);
                }
            }
        }
    }
    let f = [
        mono[0] as f64 / pairs[0] as f64,
        mono[1] as f64 / pairs[1] as f64,
    ];
    eprintln!(
        "smooth and increasing over 8 px: x {:.4}, y {:.4}",
        f[0], f[1]
    );
    assert!(f[0] > 0.97 && f[1] > 0.97, "{f:?}");
    // the same capture with a Gray-code offset it does not have
    let mut wrong = m.patterns.clone();
    for g in &mut wrong.groups {
        if let fringecast_core::PatternGroup::GrayCode(c) = g {
            c.offset = -50.0;
        }
    }
    let mut d = Decoder::new(&wrong, m.width, m.height, DecodeConfig::default()).unwrap();
    match d.decode(&imgs, &mut out) {
        Err(PhaseError::Manifest(msg)) => {
            eprintln!("{msg}");
            assert!(msg.contains("`offset`"), "{msg}");
        }
        other => panic!("a wrong offset was not named: {other:?}"),
    }
}

/// The sensing defaults on the real capture: the 13 DN amplitude limit (it was 15) keeps more
/// of the real surface, and what it adds is as smooth as the rest (it admits no noise). The
/// roughness measure: decoded pixels whose `x` differs from the median of its 3×3 decoded
/// neighbours by more than 2 projector pixels.
#[test]
fn kamino410_sensing_defaults_keep_more_surface_without_noise() {
    use fringecast_phase::Thresholds;
    let Some(dir) = data_dir() else {
        eprintln!("SKIPPED: shared/data/real/kamino410-object1 is absent");
        return;
    };
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../cli/tests/data/kamino410-object1.capture.json");
    let cap = CaptureFolder::open_with(&dir, &manifest).unwrap();
    let m = cap.manifest.clone();
    let mut bufs = cap.frame_buffers();
    cap.read_frame(0, &mut bufs).unwrap();
    let FrameSlices::U8(imgs) = bufs.as_slices() else {
        panic!("8-bit capture expected")
    };
    let (w, h) = (m.width, m.height);
    let old = Thresholds {
        min_amplitude: 15.0,
        ..Thresholds::SENSING
    };
    let mut rows = Vec::new();
    for (name, t) in [
        ("old sensing (15 DN, 0.15)", old),
        ("sensing default", Thresholds::SENSING),
        ("correspondence (5 DN, 0.05)", Thresholds::CORRESPONDENCE),
    ] {
        let cfg = DecodeConfig {
            manifest_check: ManifestCheck::Warn,
            ..DecodeConfig::with_thresholds(t, 8)
        };
        let mut d = Decoder::new(&m.patterns, w, h, cfg).unwrap();
        let mut out = Correspondence::default();
        d.decode(&imgs, &mut out).unwrap();
        let x = out.x.as_ref().unwrap();
        let (mut decoded, mut rough) = (0usize, 0usize);
        let mut nb = Vec::with_capacity(9);
        for v in 1..h - 1 {
            for u in 1..w - 1 {
                let i = v * w + u;
                if !x[i].is_finite() {
                    continue;
                }
                decoded += 1;
                nb.clear();
                for dv in [-1isize, 0, 1] {
                    for du in [-1isize, 0, 1] {
                        let j = (i as isize + dv * w as isize + du) as usize;
                        if x[j].is_finite() {
                            nb.push(x[j]);
                        }
                    }
                }
                nb.sort_by(f32::total_cmp);
                rough += usize::from((x[i] - nb[nb.len() / 2]).abs() > 2.0);
            }
        }
        let r = rough as f64 / decoded as f64;
        eprintln!(
            "{name}: {decoded} pixels decoded along x ({:.2} % of the image), {:.4} % rough",
            100.0 * decoded as f64 / (w * h) as f64,
            100.0 * r
        );
        rows.push((decoded, r));
    }
    let (old, new, corr) = (rows[0], rows[1], rows[2]);
    assert!(
        new.0 > old.0,
        "the default keeps more of the surface: {rows:?}"
    );
    // what it adds is not noise: no rougher than the old limit's result (to 0.05 points)
    assert!(new.1 <= old.1 + 5e-4, "{rows:?}");
    assert!(new.0 <= corr.0, "{rows:?}");
}

/// The measurement behind the sensing default (BENCHMARKS.md, "Sensing defaults"): at amplitude
/// limits of 8, 10, 12, 13, 14 and 15 DN, the decoded fraction along x, the rough fraction (as above)
/// and the disagreement with the capture's own reference, the tool's `vizualized.png`
/// (B = its projector x mod 256 where R = 128), by more than 3 projector pixels; and the
/// capture's sample noise from the pixels that carry no fringe (white − black < 10 DN: there
/// the first group's three-step amplitude is noise only, Rayleigh with median 0.961 σ).
/// `cargo test --workspace --locked --test real_decode -- --ignored --nocapture`
#[test]
#[ignore = "a measurement, not a check"]
fn kamino410_amplitude_limit_sweep() {
    use fringecast_phase::Thresholds;
    let Some(dir) = data_dir() else {
        eprintln!("SKIPPED: shared/data/real/kamino410-object1 is absent");
        return;
    };
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../cli/tests/data/kamino410-object1.capture.json");
    let cap = CaptureFolder::open_with(&dir, &manifest).unwrap();
    let m = cap.manifest.clone();
    let mut bufs = cap.frame_buffers();
    cap.read_frame(0, &mut bufs).unwrap();
    let FrameSlices::U8(imgs) = bufs.as_slices() else {
        panic!("8-bit capture expected")
    };
    let (w, h) = (m.width, m.height);
    let viz_path = dir.join("vizualized.png");
    let viz = fringecast_io::image::decode_png(
        &viz_path,
        &std::fs::read(&viz_path).unwrap(),
        fringecast_io::limits::MAX_IMAGE_BYTES,
    )
    .unwrap();
    assert_eq!((viz.width, viz.height, viz.bit_depth), (w, h, 8));
    let ch = viz.channels;
    // noise from the pixels without projector light
    let (white, black) = (imgs[30], imgs[31]);
    let mut amps: Vec<f64> = (0..w * h)
        .filter(|&i| (white[i] as f64 - black[i] as f64) < 10.0)
        .map(|i| {
            let (i1, i2, i3) = (imgs[0][i] as f64, imgs[1][i] as f64, imgs[2][i] as f64);
            (3.0 * (i1 - i3).powi(2) + (2.0 * i2 - i1 - i3).powi(2)).sqrt() / 3.0
        })
        .collect();
    amps.sort_by(f64::total_cmp);
    let sigma = amps[amps.len() / 2] / 0.961;
    eprintln!(
        "{} pixels carry no fringe; their amplitude: median {:.3} DN, 99.9th percentile {:.3} DN \
         → σ {sigma:.3} DN",
        amps.len(),
        amps[amps.len() / 2],
        amps[amps.len() * 999 / 1000]
    );
    // the same, on the unlit pixels that are not black (mean ≥ 8 DN): clipping at 0 DN
    // hides the noise of the black ones
    let mut lifted: Vec<f64> = (0..w * h)
        .filter(|&i| {
            let mean = (imgs[0][i] as f64 + imgs[1][i] as f64 + imgs[2][i] as f64) / 3.0;
            (white[i] as f64 - black[i] as f64) < 10.0 && mean >= 8.0
        })
        .map(|i| {
            let (i1, i2, i3) = (imgs[0][i] as f64, imgs[1][i] as f64, imgs[2][i] as f64);
            (3.0 * (i1 - i3).powi(2) + (2.0 * i2 - i1 - i3).powi(2)).sqrt() / 3.0
        })
        .collect();
    lifted.sort_by(f64::total_cmp);
    if let Some(med) = lifted.get(lifted.len() / 2) {
        eprintln!(
            "{} of them have a mean ≥ 8 DN: amplitude median {med:.3} DN → σ {:.3} DN",
            lifted.len(),
            med / 0.961
        );
    }
    for limit in [8.0f32, 10.0, 12.0, 13.0, 14.0, 15.0] {
        let t = Thresholds {
            min_amplitude: limit,
            ..Thresholds::SENSING
        };
        let cfg = DecodeConfig {
            manifest_check: ManifestCheck::Warn,
            ..DecodeConfig::with_thresholds(t, 8)
        };
        let mut d = Decoder::new(&m.patterns, w, h, cfg).unwrap();
        let mut out = Correspondence::default();
        d.decode(&imgs, &mut out).unwrap();
        let x = out.x.as_ref().unwrap();
        let (mut decoded, mut rough, mut both, mut off) = (0usize, 0usize, 0usize, 0usize);
        let mut nb = Vec::with_capacity(9);
        for v in 1..h - 1 {
            for u in 1..w - 1 {
                let i = v * w + u;
                if !x[i].is_finite() {
                    continue;
                }
                decoded += 1;
                nb.clear();
                for dv in [-1isize, 0, 1] {
                    for du in [-1isize, 0, 1] {
                        let j = (i as isize + dv * w as isize + du) as usize;
                        if x[j].is_finite() {
                            nb.push(x[j]);
                        }
                    }
                }
                nb.sort_by(f32::total_cmp);
                rough += usize::from((x[i] - nb[nb.len() / 2]).abs() > 2.0);
                if viz.data[ch * i] == 128 {
                    both += 1;
                    let d = (x[i] - viz.data[ch * i + 2] as f32).rem_euclid(256.0);
                    off += usize::from(d.min(256.0 - d) > 3.0);
                }
            }
        }
        eprintln!(
            "| {limit} DN | {decoded} ({:.2} %) | {:.3} % | {:.3} % of {both} |",
            100.0 * decoded as f64 / (w * h) as f64,
            100.0 * rough as f64 / decoded as f64,
            100.0 * off as f64 / both as f64
        );
    }
}
