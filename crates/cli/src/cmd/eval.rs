//! `fringecast eval`: compression ratio versus OBJ and 3D error of each codec on a capture.
//! The harness (runs, pooling, rate figures) is `fringecast_codec::eval`; this command senses
//! the capture, supplies the H.264 runs and prints the table.

use std::collections::{HashMap, VecDeque};
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_codec::eval::{EvalRun, VideoCodec, MBPS_FPS};
use fringecast_codec::{compare, obj_bytes, CodecError, Container, EncodedImage, FrameLayout};
use fringecast_io::npy;
use fringecast_video::{
    AccessUnit, AccessUnitSource, H264Encoder, VideoError, VideoReader, VideoSpec, CLOCK_HZ,
};

use crate::common::{
    encoder_config, encoder_config_for, CaptureArgs, CodecOpts, SensedCapture, SensingArgs,
};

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
    #[arg(long, required = true)]
    codec: Vec<String>,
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

/// Access units held in memory.
struct VecSource(VecDeque<AccessUnit>);

impl AccessUnitSource for VecSource {
    fn next_access_unit(&mut self) -> Result<Option<AccessUnit>, VideoError> {
        Ok(self.0.pop_front())
    }
}

/// An H.264 run: every frame encoded first, then decoded in order from memory.
struct H264Run {
    name: String,
    venc: H264Encoder,
    geometry: fringecast_codec::LayoutGeometry,
    fps: f64,
    aus: Vec<AccessUnit>,
    bytes_by_pts: HashMap<i64, usize>,
    reader: Option<VideoReader<VecSource>>,
}

impl H264Run {
    fn pts_of(&self, i: usize) -> i64 {
        (i as f64 * CLOCK_HZ as f64 / self.fps).round() as i64
    }
}

fn other(message: String) -> CodecError {
    CodecError::Video(message)
}

/// A video error as the eval harness's error (the frame codec's own errors pass through).
fn cv(e: VideoError) -> CodecError {
    match e {
        VideoError::Codec(c) => c,
        e => CodecError::Video(e.to_string()),
    }
}

impl VideoCodec for H264Run {
    fn encode(&mut self, image: &EncodedImage, index: usize) -> Result<(), CodecError> {
        let pts = self.pts_of(index);
        self.venc.encode(image, pts, &mut self.aus).map_err(cv)
    }

    fn finish(&mut self, frames: usize) -> Result<(), CodecError> {
        self.venc.flush(&mut self.aus).map_err(cv)?;
        if self.aus.len() != frames {
            return Err(other(format!(
                "{}: {} access units for {frames} frames",
                self.name,
                self.aus.len()
            )));
        }
        for au in &self.aus {
            self.bytes_by_pts.insert(au.pts, au.data.len());
        }
        let src = VecSource(std::mem::take(&mut self.aus).into());
        self.reader = Some(VideoReader::new(src, &self.geometry).map_err(cv)?);
        Ok(())
    }

    fn decode_next(&mut self, index: usize, out: &mut EncodedImage) -> Result<usize, CodecError> {
        let want = self.pts_of(index);
        let rd = self.reader.as_mut().ok_or_else(|| {
            other(format!(
                "{}: decoding before the encoder was flushed",
                self.name
            ))
        })?;
        let pts = rd
            .next_image(out)
            .map_err(cv)?
            .ok_or_else(|| other(format!("{}: the video ended at frame {index}", self.name)))?;
        if pts != want {
            return Err(other(format!(
                "{}: frame {index} decoded with pts {pts}",
                self.name
            )));
        }
        Ok(self.bytes_by_pts.get(&pts).copied().unwrap_or(0))
    }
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
    for c in &a.codec {
        let run = if VideoSpec::is_video(c) {
            let spec = VideoSpec::parse(c)?;
            let cfg = encoder_config_for(&base, Some(&spec));
            let g = cfg.layout.geometry(s.frame.width, s.frame.height);
            let venc =
                H264Encoder::new(&spec.config(&g, fps)).with_context(|| format!("codec {c}"))?;
            let video = H264Run {
                name: c.clone(),
                venc,
                geometry: g,
                fps,
                aus: Vec::new(),
                bytes_by_pts: HashMap::new(),
                reader: None,
            };
            EvalRun::video(c, &s.calib, &cfg, Box::new(video))?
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
            Some(npy::read_xyz(&truth_path)?.2)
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
    for r in &runs {
        let m = r.summary();
        let p = r.encoder().params();
        let layout = if p.layout == FrameLayout::LumaTilesDual {
            format!("{}(k={})", p.layout.name(), p.fine_factor)
        } else {
            p.layout.name().to_string()
        };
        println!(
            "{:<34} {:<15} {:>6.3} {:>9.0} {:>6.0}:1 {:>8.3} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>7.3} {:>8} {:>7.1} {:>7.1}",
            r.name,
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
            "codec": r.name, "params": p, "bytes_per_frame": m.bytes_per_frame,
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
