//! `fringecast bench`: per-stage and whole-path speed on in-memory virtual-rig frames, with the
//! memory-copy bound measured in the same run (and optionally a numpy implementation).

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;
use rayon::prelude::*;
use serde::Serialize;

use fringecast_codec::{Decoder, EncodedImage, Encoder, EncoderConfig, FrameLayout};
use fringecast_core::{CfaPattern, FringeAxis, PatternSet, PhaseShiftGroup};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig, TriangulationMaps};
use fringecast_phase::demosaic::{demosaic_mhc, grey_to_rgb};
use fringecast_phase::unwrap::{jump_fix, two_frequency, TwoFrequency};
use fringecast_phase::wrap::{wrap, ShiftTable, Wrapped};
use fringecast_sim::render::Renderer;
use fringecast_sim::{rig_with_camera, RenderOptions, SceneKind};
use fringecast_video::{H264Decoder, H264Encoder, VideoSpec};

#[derive(Debug, Parser)]
pub struct Args {
    /// Camera size WxH.
    #[arg(long, default_value = "640x480")]
    size: String,
    /// Seconds to spend on each stage (at least 5 iterations).
    #[arg(long, default_value_t = 1.0)]
    seconds: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Also time a vectorised numpy implementation of the same six-image pipeline (python3 with
    /// numpy must be installed; FRINGECAST_PYTHON names another interpreter).
    #[arg(long)]
    numpy: bool,
    /// Frame layout of the frame-encoding and video stages (the live server's default).
    #[arg(long, default_value = "luma_tiles")]
    layout: String,
    /// Video codec of the x264 stages (the live server's default).
    #[arg(long, default_value = fringecast_stream::pipeline::DEFAULT_VIDEO)]
    video: String,
    /// Time only the stages whose names contain one of these words (comma-separated); the
    /// others run once, untimed, for the data later stages need. The fused fast path and the
    /// memcpy are always timed (the ratio needs them).
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
}

#[derive(Debug, Serialize)]
struct Stage {
    name: String,
    /// Median over the repeats.
    ms_per_frame: f64,
    /// Fastest repeat (the least disturbed by other load on a shared machine).
    min_ms: f64,
    frames_per_second: f64,
    ns_per_pixel: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    width: usize,
    height: usize,
    threads: usize,
    cpu: String,
    layout: String,
    video: String,
    stages: Vec<Stage>,
    /// Bytes the sensing path must read (6 images) and write (phase, XYZ, RGB texture).
    path_bytes: usize,
    memcpy_ms: f64,
    /// Median fast-path time over median memcpy time.
    fast_path_over_memcpy: f64,
    /// The same ratio of the fastest repeats.
    fast_path_over_memcpy_min: f64,
    numpy_ms: Option<f64>,
}

/// Median and minimum milliseconds per call of `f`.
#[derive(Clone, Copy, Debug)]
struct Timing {
    median: f64,
    min: f64,
}

/// The report's stages as they are timed, and which ones `--only` keeps.
struct Stages<'a> {
    list: Vec<Stage>,
    only: &'a [String],
    seconds: f64,
    pixels: usize,
}

impl Stages<'_> {
    fn wanted(&self, name: &str) -> bool {
        self.only.is_empty() || self.only.iter().any(|o| name.contains(o.as_str()))
    }

    fn push(&mut self, name: &str, t: Timing) {
        self.list.push(Stage {
            name: name.into(),
            ms_per_frame: t.median,
            min_ms: t.min,
            frames_per_second: 1e3 / t.median,
            ns_per_pixel: t.median * 1e6 / self.pixels as f64,
        })
    }

    /// Time `f` as stage `name`; a stage `--only` leaves out runs once, untimed, for the data
    /// later stages need.
    fn run(&mut self, name: &str, mut f: impl FnMut()) {
        if self.wanted(name) {
            let t = time(self.seconds, f);
            self.push(name, t);
        } else {
            f();
        }
    }

    /// [`Stages::run`] for stages that can fail.
    fn try_run(&mut self, name: &str, mut f: impl FnMut() -> Result<()>) -> Result<()> {
        if self.wanted(name) {
            let t = try_time(self.seconds, f)?;
            self.push(name, t);
            Ok(())
        } else {
            f()
        }
    }
}

fn time(seconds: f64, mut f: impl FnMut()) -> Timing {
    f(); // warm up
    let mut times = Vec::new();
    let start = Instant::now();
    while times.len() < 5
        || (start.elapsed() < Duration::from_secs_f64(seconds) && times.len() < 10_000)
    {
        let t = Instant::now();
        f();
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Timing {
        median: times[times.len() / 2] * 1e3,
        min: times[0] * 1e3,
    }
}

fn parse_size(s: &str) -> Result<(usize, usize)> {
    let bad = || anyhow::anyhow!("--size {s:?}: expected WxH, e.g. 640x480");
    let (w, h) = s.split_once('x').ok_or_else(bad)?;
    let (w, h): (usize, usize) = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
    anyhow::ensure!(
        (16..=8192).contains(&w) && (16..=8192).contains(&h),
        "--size {w}x{h}: expected 16 to 8192 per side"
    );
    Ok((w, h))
}

fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// Like [`time`] for stages that can fail: the first error ends the stage.
fn try_time(seconds: f64, mut f: impl FnMut() -> Result<()>) -> Result<Timing> {
    let mut err = None;
    let ms = time(seconds, || {
        if err.is_none() {
            if let Err(e) = f() {
                err = Some(e);
            }
        }
    });
    match err {
        Some(e) => Err(e),
        None => Ok(ms),
    }
}

pub fn run(a: Args) -> Result<()> {
    let (w, h) = parse_size(&a.size)?;
    anyhow::ensure!(
        a.seconds.is_finite() && (0.0..=3600.0).contains(&a.seconds),
        "--seconds {}: expected 0 to 3600 (each stage runs at least 5 times)",
        a.seconds
    );
    let layout = FrameLayout::parse(&a.layout)?;
    let vspec = VideoSpec::parse(&a.video)?;
    // refuse a size the video stages cannot take (odd heights for 4:2:0) before any timing
    vspec
        .config(&layout.geometry(w, h), 30.0)
        .validate()
        .with_context(|| format!("--size {w}x{h} with --video {}", a.video))?;
    let n = w * h;
    let rig = rig_with_camera(w, h);
    let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
    if !a.json {
        eprintln!("rendering a {w}×{h} frame with the virtual rig…");
    }
    let renderer = Renderer::new(&rig, &set, RenderOptions::default())?;
    let frame = renderer.render(&SceneKind::Bust.build(0.0), 0);
    let imgs: Vec<&[u8]> = frame.images.iter().map(|p| p.as_slice()).collect();
    // a second, moved frame: the video stages alternate between the two so that x264 codes
    // motion rather than a still picture
    let frame_b = renderer.render(&SceneKind::Bust.build(0.2), 1);
    let imgs_b: Vec<&[u8]> = frame_b.images.iter().map(|p| p.as_slice()).collect();
    let mut st = Stages {
        list: Vec::new(),
        only: &a.only,
        seconds: a.seconds,
        pixels: n,
    };

    let t1 = ShiftTable::new(&PhaseShiftGroup::new(FringeAxis::X, 36.0, 3))?;
    let t2 = ShiftTable::new(&PhaseShiftGroup::new(FringeAxis::X, 380.0, 3))?;
    let (mut ph, mut ah, mut mh) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    let (mut pl, mut al, mut ml) = (vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    st.run("wrapped phase, both groups (scalar kernel)", || {
        let _ = wrap(
            &t1,
            &imgs[..3],
            w,
            255.0,
            Wrapped {
                phase: &mut ph,
                amplitude: &mut ah,
                mean: &mut mh,
            },
        );
        let _ = wrap(
            &t2,
            &imgs[3..],
            w,
            255.0,
            Wrapped {
                phase: &mut pl,
                amplitude: &mut al,
                mean: &mut ml,
            },
        );
    });
    let maps = TriangulationMaps::new(&rig, FringeAxis::X)?;
    let reference = fringecast_geometry::ReferencePhase::new(&rig, &maps, 380.0, 600.0)?;
    let params = TwoFrequency::new(36.0, 380.0, reference.direction)?;
    let mut abs = vec![0f32; n];
    st.run("unwrap, two-frequency (scalar kernel)", || {
        let _ = two_frequency(&params, &ph, &pl, &reference.phase, &mut abs);
    });
    let mut fixed = vec![0f32; n];
    st.run("jump fix, 3×3 median (scalar kernel)", || {
        let _ = jump_fix(&abs, w, h, &mut fixed);
    });
    let mut xyz = vec![0f32; 3 * n];
    st.run("phase → XYZ (scalar kernel)", || {
        let _ = maps.phase_to_xyz(&fixed, 36.0 / std::f32::consts::TAU, &mut xyz);
    });
    let mut rgb = vec![0u8; 3 * n];
    st.run("texture, grey → RGB", || {
        let _ = grey_to_rgb(&mh, 1.0, &mut rgb);
    });
    st.run("texture, Bayer demosaic (Malvar–He–Cutler)", || {
        let _ = demosaic_mhc(&mh, w, h, CfaPattern::Rggb, 1.0, &mut rgb);
    });
    let mut out = Frame3d::new(w, h);
    let mut slow = Reconstructor::new(
        &rig,
        &set,
        w,
        h,
        None,
        SensorConfig {
            fast: false,
            ..Default::default()
        },
    )?;
    st.run(
        "sensing path, scalar oracle (6 images → XYZ + texture)",
        || {
            let _ = slow.process(&imgs, &mut out);
        },
    );
    let mut fast = Reconstructor::new(&rig, &set, w, h, None, SensorConfig::default())?;
    anyhow::ensure!(
        fast.uses_fast_path(),
        "the fast path does not apply to this rig"
    );
    let fast_ms = time(a.seconds, || {
        let _ = fast.process(&imgs, &mut out);
    });
    st.push(
        "sensing path, fused fast (6 images → XYZ + texture)",
        fast_ms,
    );

    // Frame encoding, x264 and decoding, on the two frames.
    let mut out_b = Frame3d::new(w, h);
    fast.process(&imgs, &mut out)?;
    fast.process(&imgs_b, &mut out_b)?;
    let encoder = Encoder::new(
        &rig,
        &EncoderConfig::new(layout, FringeAxis::X, 36.0, 380.0),
    )?;
    let (mut img_a, mut img_b) = (EncodedImage::default(), EncodedImage::default());
    encoder.encode_frame(&out_b, &mut img_b)?;
    let name = format!(
        "frame encoding, {} layout (phase + texture → image)",
        layout.name()
    );
    st.try_run(&name, || {
        encoder.encode_frame(&out, &mut img_a)?;
        Ok(())
    })?;
    let vcfg = vspec.config(encoder.geometry(), 30.0);
    let mut x264 = H264Encoder::new(&vcfg)?;
    let (mut aus, mut gop) = (Vec::new(), Vec::new());
    let mut k = 0u64;
    let name = format!("x264 encode ({})", a.video);
    st.try_run(&name, || {
        aus.clear();
        x264.encode(
            if k.is_multiple_of(2) { &img_a } else { &img_b },
            vcfg.pts_of(k),
            &mut aus,
        )?;
        k += 1;
        Ok(())
    })?;
    // one key-frame interval of access units, then decode it round and round
    let mut x264 = H264Encoder::new(&vcfg)?;
    for k in 0..vcfg.gop() as u64 {
        x264.encode(
            if k % 2 == 0 { &img_a } else { &img_b },
            vcfg.pts_of(k),
            &mut gop,
        )?;
    }
    x264.flush(&mut gop)?;
    let mut h264 = H264Decoder::new(encoder.geometry())?;
    let mut pic = EncodedImage::default();
    let mut j = 0usize;
    st.try_run("H.264 decode (FFmpeg)", || {
        h264.send(&gop[j % gop.len()].data, j as i64 * 3000)?;
        while h264.receive(&mut pic)?.is_some() {}
        j += 1;
        Ok(())
    })?;
    let mut decoder = Decoder::new(&rig, encoder.params())?;
    let mut decoded = Frame3d::new(w, h);
    st.try_run("frame decoding (image → phase, XYZ, texture)", || {
        decoder.decode(&img_a, &mut decoded)?;
        Ok(())
    })?;
    let mut x264 = H264Encoder::new(&vcfg)?;
    let mut k = 0u64;
    let mut img = EncodedImage::default();
    st.try_run(
        "live path: 6 images → 3D → frame encoding → x264 (per frame)",
        || {
            fast.process(if k.is_multiple_of(2) { &imgs } else { &imgs_b }, &mut out)?;
            encoder.encode_frame(&out, &mut img)?;
            aus.clear();
            x264.encode(&img, vcfg.pts_of(k), &mut aus)?;
            k += 1;
            Ok(())
        },
    )?;

    // The live server's shape (crates/stream/src/pipeline.rs): sensing + frame encoding on
    // this thread, x264 on another, one encoded frame in flight between them, so the two
    // halves overlap. Reported: wall time over frames (the sustained rate).
    let name = "live path, pipelined as the server runs it (sustained mean)";
    if st.wanted(name) {
        let (to_x264, from_main) = std::sync::mpsc::sync_channel::<(u64, EncodedImage)>(1);
        let (to_pool, pool) = std::sync::mpsc::sync_channel::<EncodedImage>(3);
        for _ in 0..3 {
            to_pool.send(EncodedImage::default())?;
        }
        let mut x264 = H264Encoder::new(&vcfg)?;
        let vcfg = &vcfg;
        let ms = std::thread::scope(|sc| -> Result<f64> {
            let worker = sc.spawn(move || -> Result<()> {
                let mut aus = Vec::new();
                while let Ok((k, img)) = from_main.recv() {
                    aus.clear();
                    x264.encode(&img, vcfg.pts_of(k), &mut aus)?;
                    let _ = to_pool.send(img);
                }
                Ok(())
            });
            let start = Instant::now();
            let mut k = 0u64;
            while k < 10 || start.elapsed().as_secs_f64() < a.seconds {
                fast.process(if k.is_multiple_of(2) { &imgs } else { &imgs_b }, &mut out)?;
                // (a closed pool or queue means the x264 thread failed: its error follows)
                let Ok(mut img) = pool.recv() else { break };
                encoder.encode_frame(&out, &mut img)?;
                if to_x264.send((k, img)).is_err() {
                    break;
                }
                k += 1;
            }
            drop(to_x264);
            worker
                .join()
                .map_err(|_| anyhow::anyhow!("the x264 thread panicked"))??;
            Ok(start.elapsed().as_secs_f64() * 1e3 / k.max(1) as f64)
        })?;
        st.push(
            name,
            Timing {
                median: ms,
                min: ms,
            },
        );
    }

    // The memory bound: copy the input once and write the output once, in parallel strips.
    let path_bytes = 6 * n + 4 * n + 12 * n + 3 * n;
    let src_in: Vec<u8> = imgs.concat();
    let mut dst_in = vec![0u8; 6 * n];
    let src_out = vec![1u8; 19 * n];
    let mut dst_out = vec![0u8; 19 * n];
    let chunk = 1 << 16;
    let memcpy_ms = time(a.seconds, || {
        dst_in
            .par_chunks_mut(chunk)
            .zip(src_in.par_chunks(chunk))
            .for_each(|(d, s)| d.copy_from_slice(s));
        dst_out
            .par_chunks_mut(chunk)
            .zip(src_out.par_chunks(chunk))
            .for_each(|(d, s)| d.copy_from_slice(s));
    });
    st.push(
        "memcpy of the path's bytes (read 6 B + write 19 B per pixel)",
        memcpy_ms,
    );

    let numpy_ms = if a.numpy {
        Some(numpy(&imgs, &maps, &reference.phase, w, h)?)
    } else {
        None
    };
    if let Some(ms) = numpy_ms {
        st.push(
            "numpy, same six-image pipeline (python3, vectorised)",
            Timing {
                median: ms,
                min: ms,
            },
        );
    }
    let report = Report {
        width: w,
        height: h,
        threads: rayon::current_num_threads(),
        cpu: cpu_name(),
        layout: layout.name().to_string(),
        video: a.video.clone(),
        stages: st.list,
        path_bytes,
        memcpy_ms: memcpy_ms.median,
        fast_path_over_memcpy: fast_ms.median / memcpy_ms.median,
        fast_path_over_memcpy_min: fast_ms.min / memcpy_ms.min,
        numpy_ms,
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "fringecast bench: {w}×{h}, {} threads, {}; layout {}, video {}",
            report.threads, report.cpu, report.layout, report.video
        );
        println!(
            "{:<62} {:>10} {:>10} {:>10} {:>9}",
            "stage", "ms/frame", "min ms", "frames/s", "ns/px"
        );
        for s in &report.stages {
            println!(
                "{:<62} {:>10.3} {:>10.3} {:>10.1} {:>9.2}",
                s.name, s.ms_per_frame, s.min_ms, s.frames_per_second, s.ns_per_pixel
            );
        }
        println!(
            "fast path / memcpy of the same {} bytes: {:.2}× median, {:.2}× fastest (target ≤ 2×)",
            report.path_bytes, report.fast_path_over_memcpy, report.fast_path_over_memcpy_min
        );
    }
    Ok(())
}

/// Time `bench/numpy_pipeline.py` on the same frame and maps.
fn numpy(
    imgs: &[&[u8]],
    maps: &TriangulationMaps,
    reference: &[f32],
    w: usize,
    h: usize,
) -> Result<f64> {
    let dir = tempfile_dir()?;
    let stack: Vec<f32> = (0..w * h)
        .flat_map(|i| imgs.iter().map(move |im| im[i] as f32))
        .collect();
    // images as H×W×6 (stored through the H×W×3 writer as two halves)
    let (first, second): (Vec<f32>, Vec<f32>) = stack
        .chunks_exact(6)
        .map(|p| ([p[0], p[1], p[2]], [p[3], p[4], p[5]]))
        .fold(
            (Vec::with_capacity(3 * w * h), Vec::with_capacity(3 * w * h)),
            |(mut a, mut b), (x, y)| {
                a.extend_from_slice(&x);
                b.extend_from_slice(&y);
                (a, b)
            },
        );
    fringecast_io::npy::write_xyz(&dir.join("high.npy"), w, h, &first)?;
    fringecast_io::npy::write_xyz(&dir.join("low.npy"), w, h, &second)?;
    let (dx, dy) = maps.rays();
    let aux: Vec<f32> = (0..w * h)
        .flat_map(|i| [dx[i], dy[i], reference[i]])
        .collect();
    fringecast_io::npy::write_xyz(&dir.join("aux.npy"), w, h, &aux)?;
    let coeff: Vec<f32> = (0..w * h)
        .flat_map(|i| {
            let c = maps.coefficients(i);
            [c[0], c[1], c[2]]
        })
        .collect();
    let coeff2: Vec<f32> = (0..w * h)
        .flat_map(|i| {
            let c = maps.coefficients(i);
            [c[3], maps.c_ref(), 0.0]
        })
        .collect();
    fringecast_io::npy::write_xyz(&dir.join("coeff.npy"), w, h, &coeff)?;
    fringecast_io::npy::write_xyz(&dir.join("coeff2.npy"), w, h, &coeff2)?;
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../../bench/numpy_pipeline.py");
    // FRINGECAST_PYTHON picks the interpreter (e.g. /usr/bin/python3 where a pyenv shim without
    // numpy comes first on the PATH)
    let python = std::env::var("FRINGECAST_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = std::process::Command::new(&python)
        .arg(script)
        .arg(&dir)
        .output()
        .with_context(|| format!("running {python} bench/numpy_pipeline.py"))?;
    let _ = std::fs::remove_dir_all(&dir);
    anyhow::ensure!(
        out.status.success(),
        "numpy benchmark failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
    v["ms_per_frame"]
        .as_f64()
        .context("numpy benchmark printed no ms_per_frame")
}

fn tempfile_dir() -> Result<std::path::PathBuf> {
    let d = std::env::temp_dir().join(format!("fringecast-bench-{}", std::process::id()));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}
