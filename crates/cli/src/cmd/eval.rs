//! `fringecast eval`: compression ratio versus OBJ and 3D error of each codec on a capture.
//! The harness (runs, pooling, rate figures) is `fringecast_codec::eval`; this command senses
//! the capture, supplies the H.264 runs and prints the table.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_codec::eval::{is_video_codec, EvalRun, MBPS_FPS};
use fringecast_codec::{compare, obj_bytes, Container, FrameLayout};
use fringecast_io::npy;

use crate::common::{encoder_config, CaptureArgs, CodecOpts, SensedCapture, SensingArgs};

#[derive(Debug, Parser)]
pub struct Args {
    /// Capture folder (with capture.json or --manifest; truth_xyz.npy per frame is used when
    /// present).
    #[command(flatten)]
    capture: CaptureArgs,
    /// Calibration file: JSON or OpenCV YAML/XML (default: DIR/rig.json).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Codecs to evaluate (repeatable): png, jpeg:Q, jpeg:Q:420 …, h264:lossless,
    /// h264:crf=N[:options] (see encode --help; :layout=L overrides --layout per codec).
    #[arg(long, required_unless_present = "ladder")]
    codec: Vec<String>,
    /// Evaluate each rendition of a codec's adaptive HLS ladder (`serve --codec NAME
    /// --ladder`: h264, hevc, av1, av110) with the specifications the server sends.
    #[arg(long, value_name = "CODEC")]
    ladder: Option<String>,
    #[command(flatten)]
    opts: CodecOpts,
    #[command(flatten)]
    sensing: SensingArgs,
    /// Boundary erosion of the reference mask (pixels).
    #[arg(long, default_value_t = 2)]
    erosion: usize,
    /// Use only the first N frames.
    #[arg(long)]
    frames: Option<usize>,
    /// Write the full report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// An H.264 run of `eval` (the video crate's [`fringecast_video::eval::H264Codec`]).
#[cfg(feature = "video")]
fn video_run(
    c: &str,
    s: &SensedCapture,
    base: &fringecast_codec::EncoderConfig,
    fps: f64,
) -> Result<EvalRun> {
    let spec = fringecast_video::VideoSpec::parse(c)?;
    let cfg = crate::common::encoder_config_for(base, Some(&spec));
    let g = cfg.layout.geometry(s.frame.width, s.frame.height);
    let video = fringecast_video::eval::H264Codec::new(c, &spec.config(&g, fps), g, fps)
        .with_context(|| format!("codec {c}"))?;
    Ok(EvalRun::video(c, &s.calib, &cfg, Box::new(video))?)
}

#[cfg(not(feature = "video"))]
fn video_run(
    c: &str,
    _: &SensedCapture,
    _: &fringecast_codec::EncoderConfig,
    _: f64,
) -> Result<EvalRun> {
    anyhow::bail!("--codec {c}: H.264 needs the FFmpeg libraries, and this fringecast was built without its `video` feature")
}

/// The renditions of the server's ladder for `codec`: (name, specification), its own video
/// first.
#[cfg(feature = "video")]
fn ladder_specs(codec: &str) -> Result<Vec<(Option<String>, String)>> {
    use fringecast_stream::pipeline::{ladder, MAIN_RENDITION};
    // (a specification without a layout has serve's default one, not eval's)
    let served = |v: &str| {
        if v.split(':').any(|o| o.starts_with("layout=")) {
            v.to_string()
        } else {
            format!("{v}:layout={}", crate::serving::DEFAULT_LAYOUT)
        }
    };
    let (main, others) = ladder(codec)?;
    let mut out = vec![(Some(MAIN_RENDITION.to_string()), served(&main))];
    out.extend(others.into_iter().map(|r| (Some(r.name), served(&r.video))));
    Ok(out)
}

#[cfg(not(feature = "video"))]
fn ladder_specs(codec: &str) -> Result<Vec<(Option<String>, String)>> {
    anyhow::bail!("--ladder {codec}: the server's ladders need the FFmpeg libraries, and this fringecast was built without its `video` feature")
}

pub fn run(a: Args) -> Result<()> {
    let mut s = SensedCapture::open(&a.capture, a.calib.as_deref(), &a.sensing, None)?;
    let base = encoder_config(&s, &a.opts)?;
    let frames = a
        .frames
        .unwrap_or(s.cap.manifest.frames)
        .min(s.cap.manifest.frames);
    anyhow::ensure!(frames > 0, "no frames to evaluate");
    let fps = s.cap.manifest.frame_rate;
    let mut runs = Vec::new();
    // (rendition name, specification) of each run
    let mut specs: Vec<(Option<String>, String)> =
        a.codec.iter().map(|c| (None, c.clone())).collect();
    if let Some(codec) = &a.ladder {
        specs.extend(ladder_specs(codec)?);
    }
    for (_, c) in &specs {
        let run = if is_video_codec(c) {
            video_run(c, &s, &base, fps)?
        } else {
            EvalRun::still(c, &s.calib, &base, Container::parse(c)?)?
        };
        runs.push(run);
    }
    let (w, h) = (s.frame.width, s.frame.height);
    // Pass 1: the video encodes (the encoders hold frames back; decoding follows in pass 2).
    if runs.iter().any(EvalRun::is_video) {
        let pb = crate::progress::bar(frames as u64, "H.264 encode");
        for i in 0..frames {
            s.sense(i)?;
            for r in &mut runs {
                r.encode_video(&s.frame, i)?;
            }
            pb.inc(1);
        }
        pb.finish_and_clear();
        for r in &mut runs {
            r.finish_video(frames)?;
        }
    }
    // Pass 2: reference, then each codec's decode of the same frame.
    let pb = crate::progress::bar(frames as u64, "evaluate");
    for i in 0..frames {
        s.sense(i)?;
        let (obj, _) = obj_bytes(&s.frame, None)?;
        let truth_path = s.cap.frame_dir(i).join("truth_xyz.npy");
        let truth = if truth_path.is_file() {
            let (tw, th, t) = npy::read_xyz(&truth_path)?;
            // (a transposed truth has as many values: compared as it is, its errors would be
            // plausible and wrong)
            anyhow::ensure!(
                (tw, th) == (w, h),
                "{}: ground truth of {th}×{tw}×3, expected the camera's {h}×{w}×3",
                truth_path.display()
            );
            Some(t)
        } else {
            None
        };
        let rec_vs_truth = truth
            .as_ref()
            .map(|t| compare(t, &s.frame.xyz, w, h, a.erosion))
            .transpose()?;
        for r in &mut runs {
            r.evaluate(
                &s.frame,
                i,
                obj.len(),
                truth.as_deref(),
                rec_vs_truth,
                a.erosion,
            )
            .with_context(|| format!("{}: frame {i}", r.name))?;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    println!(
        "frames {frames}, camera {w}×{h}; error of the decoded 3D against the uncompressed reconstruction over the \
         reference's valid pixels eroded by {} px (boundary excluded; pixels the decoder drops are counted as missing, \
         outliers > 1 mm are included); ratio = OBJ bytes / encoded bytes (totals); Mbps at {MBPS_FPS} Hz; \
         video bytes are the H.264 access units",
        a.erosion
    );
    println!(
        "{:<34} {:<15} {:>6} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>8} {:>7} {:>7}",
        "codec",
        "layout",
        "scale",
        "bytes/fr",
        "ratio",
        "Mbps",
        "mean3D",
        "std3D",
        "mean|dz|",
        "std|dz|",
        "miss%",
        "vs truth",
        "enc fps",
        "dec fps"
    );
    let mut summary = Vec::new();
    for (r, (rendition, _)) in runs.iter().zip(&specs) {
        let m = r.summary();
        let p = r.encoder().params();
        let layout = if p.layout == FrameLayout::LumaTilesDual {
            format!("{}(k={})", p.layout.name(), p.fine_factor)
        } else {
            p.layout.name().to_string()
        };
        let shown = match rendition {
            Some(n) => format!("{n}: {}", r.name),
            None => r.name.clone(),
        };
        println!(
            "{:<34} {:<15} {:>6.3} {:>9.0} {:>6.0}:1 {:>8.3} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>7.3} {:>8} {:>7.1} {:>7.1}",
            shown,
            layout,
            p.scale,
            m.bytes_per_frame,
            m.ratio,
            m.mbps_at_30hz,
            m.mean_3d_mm,
            m.std_3d_mm,
            m.mean_abs_dz_mm,
            m.std_abs_dz_mm,
            m.missing_percent,
            m.vs_truth_mean_3d_mm.map_or("-".into(), |t| format!("{t:.4}")),
            m.encode_fps,
            m.decode_fps
        );
        summary.push(serde_json::json!({
            "codec": r.name, "rendition": rendition, "params": p, "bytes_per_frame": m.bytes_per_frame,
            "obj_bytes_per_frame": m.obj_bytes_per_frame,
            "ratio": m.ratio, "mbps_at_30hz": m.mbps_at_30hz,
            "mean_3d_mm": m.mean_3d_mm, "std_3d_mm": m.std_3d_mm,
            "mean_abs_dz_mm": m.mean_abs_dz_mm, "std_abs_dz_mm": m.std_abs_dz_mm,
            "missing_percent": m.missing_percent, "vs_truth_mean_3d_mm": m.vs_truth_mean_3d_mm,
            "encode_fps": m.encode_fps, "decode_fps": m.decode_fps, "frames": r.evals,
        }));
    }
    if let Some(p) = &a.json {
        let report = serde_json::json!({
            "capture": a.capture.dir,
            "erosion": a.erosion,
            "results": summary,
        });
        let tmp = p.with_extension("json.partial");
        fringecast_io::output::write_file(&tmp, serde_json::to_string_pretty(&report)?.as_bytes())?;
        std::fs::rename(&tmp, p)
            .with_context(|| format!("cannot move the report to {}", p.display()))?;
    }
    Ok(())
}
