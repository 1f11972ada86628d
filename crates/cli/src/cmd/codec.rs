//! `fringecast encode`, `decode` and `eval`: the 3D frame codec on capture folders.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_codec::{
    compare, decode_frame_bytes, obj_bytes, read, Container, Decoder, EncodedImage, Encoder,
    EncoderConfig, ErrorStats, FrameEval, FrameHeader, FrameLayout, Limits, RateStats, TextureMode,
};
use fringecast_core::{Calibration, FringeAxis, PatternGroup};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_io::{npy, ply, CaptureFolder, StagedDir};

use super::reconstruct::{load_calibration, read_frame, Buffers};

/// Codec options shared by `encode` and `eval`.
#[derive(Debug, Parser)]
pub struct CodecOpts {
    /// Frame layout: paper, luma_tiles, luma_tiles_dual or paper_mosaic.
    #[arg(long, default_value = "paper")]
    layout: String,
    /// Scale s (default T2/T1 + 1.1).
    #[arg(long)]
    scale: Option<f64>,
    /// Store the raw Bayer value (colour captures) instead of grey texture.
    #[arg(long)]
    grey_texture: bool,
}

/// A capture being reconstructed frame by frame.
struct Sensing {
    cap: CaptureFolder,
    calib: Calibration,
    rec: Reconstructor,
    bufs: Buffers,
    frame: Frame3d,
    cfg: EncoderConfig,
}

impl Sensing {
    fn open(dir: &Path, calib: Option<&Path>, o: &CodecOpts) -> Result<Self> {
        let cap = CaptureFolder::open(dir)?;
        let m = cap.manifest.clone();
        let (calib_path, calib) = load_calibration(dir, calib)?;
        let sc = SensorConfig {
            saturation: if m.bit_depth == 16 { 65535.0 } else { 255.0 },
            min_amplitude: if m.bit_depth == 16 { 8.0 * 257.0 } else { 8.0 },
            ..Default::default()
        };
        let rec = Reconstructor::new(&calib, &m.patterns, m.width, m.height, m.bayer, sc)
            .with_context(|| {
                format!(
                    "calibration {} does not fit capture {}",
                    calib_path.display(),
                    dir.display()
                )
            })?;
        cap.check_files()?;
        let periods: Vec<(FringeAxis, f64)> = m
            .patterns
            .groups
            .iter()
            .map(|g| match g {
                PatternGroup::PhaseShift(p) => (p.axis, p.period),
            })
            .collect();
        let axis = periods.first().map(|p| p.0).unwrap_or(FringeAxis::X);
        let t1 = rec.high_period();
        let t2 = periods.iter().map(|p| p.1).fold(t1, f64::max);
        let layout = FrameLayout::parse(&o.layout)?;
        let texture = match (m.bayer, o.grey_texture) {
            (Some(cfa), false) => TextureMode::Bayer { cfa },
            _ => TextureMode::Grey,
        };
        let cfg = EncoderConfig {
            scale: o.scale,
            texture,
            ..EncoderConfig::new(layout, axis, t1, t2)
        };
        let n = m.images_per_frame();
        let bufs = if m.bit_depth == 16 {
            Buffers::U16(vec![Vec::new(); n])
        } else {
            Buffers::U8(vec![Vec::new(); n])
        };
        Ok(Self {
            frame: Frame3d::new(m.width, m.height),
            cap,
            calib,
            rec,
            bufs,
            cfg,
        })
    }

    fn reconstruct(&mut self, i: usize) -> Result<()> {
        read_frame(&self.cap, i, &mut self.bufs)?;
        match &self.bufs {
            Buffers::U8(b) => {
                let refs: Vec<&[u8]> = b.iter().map(Vec::as_slice).collect();
                self.rec.process(&refs, &mut self.frame)?;
            }
            Buffers::U16(b) => {
                let refs: Vec<&[u16]> = b.iter().map(Vec::as_slice).collect();
                self.rec.process(&refs, &mut self.frame)?;
            }
        }
        Ok(())
    }
}

#[derive(Debug, Parser)]
pub struct EncodeArgs {
    /// Capture folder (with capture.json).
    dir: PathBuf,
    /// Calibration file (default: DIR/rig.json).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// png, jpeg:Q, jpeg:Q:420 or jpeg:Q:444.
    #[arg(long)]
    codec: String,
    #[command(flatten)]
    opts: CodecOpts,
    /// Do not store the calibration in each frame (decode then needs --calib).
    #[arg(long)]
    no_embed_calib: bool,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
}

pub fn encode(a: EncodeArgs) -> Result<()> {
    let container = Container::parse(&a.codec)?;
    let mut s = Sensing::open(&a.dir, a.calib.as_deref(), &a.opts)?;
    let enc = Encoder::new(&s.calib, &s.cfg)?;
    let header = FrameHeader {
        params: enc.params().clone(),
        calibration: (!a.no_embed_calib).then(|| s.calib.clone()),
    };
    let out = StagedDir::new(&a.out, a.force)?;
    let frames = s.cap.manifest.frames;
    let mut img = EncodedImage::default();
    let mut per_frame = Vec::with_capacity(frames);
    let pb = crate::progress::bar(frames as u64, "encode");
    for i in 0..frames {
        s.reconstruct(i)?;
        let st = enc.encode_frame(&s.frame, &mut img)?;
        let bytes = fringecast_codec::write(&header, &img, container)?;
        fringecast_io::output::write_file(
            &out.join(format!("frame_{i:06}.{}", container.extension())),
            &bytes,
        )?;
        per_frame.push(serde_json::json!({ "bytes": bytes.len(), "valid": st.valid, "out_of_range": st.out_of_range }));
        pb.inc(1);
    }
    pb.finish_and_clear();
    let summary = serde_json::json!({ "capture": a.dir, "container": container, "params": enc.params(), "frames": per_frame });
    fringecast_io::output::write_file(
        &out.join("codec.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    let path = out.commit()?;
    tracing::info!("encoded {frames} frame(s) into {}", path.display());
    Ok(())
}

#[derive(Debug, Parser)]
pub struct DecodeArgs {
    /// An encoded frame (PNG/JPEG) or a folder of frame_NNNNNN.png / .jpg.
    input: PathBuf,
    /// Calibration (default: the one embedded in each frame).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Also write frame_NNNNNN_xyz.npy (H×W×3 float32 mm, NaN where invalid).
    #[arg(long)]
    xyz: bool,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
}

/// Largest encoded frame file read (bytes).
const MAX_FRAME_BYTES: u64 = 256 << 20;

pub fn decode(a: DecodeArgs) -> Result<()> {
    let mut inputs: Vec<PathBuf> = if a.input.is_dir() {
        std::fs::read_dir(&a.input)
            .with_context(|| format!("cannot list {}", a.input.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let n = p
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                n.starts_with("frame_") && (n.ends_with(".png") || n.ends_with(".jpg"))
            })
            .collect()
    } else {
        vec![a.input.clone()]
    };
    inputs.sort();
    anyhow::ensure!(
        !inputs.is_empty(),
        "{} holds no frame_NNNNNN.png or .jpg",
        a.input.display()
    );
    let calib = a
        .calib
        .as_deref()
        .map(fringecast_io::read_calibration)
        .transpose()?;
    let out = StagedDir::new(&a.out, a.force)?;
    let limits = Limits::default();
    let pb = crate::progress::bar(inputs.len() as u64, "decode");
    for p in &inputs {
        let bytes = fringecast_io::limits::read_limited(p, MAX_FRAME_BYTES)?;
        let (header, frame, _) = decode_frame_bytes(&bytes, calib.as_ref(), &limits)
            .with_context(|| format!("{}", p.display()))?;
        let stem = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "frame".into());
        let (w, h) = (header.params.width, header.params.height);
        ply::write_ply(&out.join(format!("{stem}.ply")), &frame.xyz, &frame.texture)?;
        fringecast_io::image::write_rgb8(
            &out.join(format!("{stem}_texture.png")),
            w,
            h,
            &frame.texture,
        )?;
        if a.xyz {
            npy::write_xyz(&out.join(format!("{stem}_xyz.npy")), w, h, &frame.xyz)?;
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let path = out.commit()?;
    tracing::info!("decoded {} frame(s) into {}", inputs.len(), path.display());
    Ok(())
}

#[derive(Debug, Parser)]
pub struct EvalArgs {
    /// Capture folder (with capture.json; truth_xyz.npy per frame is used when present).
    dir: PathBuf,
    /// Calibration file (default: DIR/rig.json).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Containers to evaluate (repeatable): png, jpeg:Q, jpeg:Q:420 …
    #[arg(long, required = true)]
    codec: Vec<String>,
    #[command(flatten)]
    opts: CodecOpts,
    /// Boundary erosion of the reference mask (pixels).
    #[arg(long, default_value_t = 2)]
    erosion: usize,
    /// Write the full report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn eval(a: EvalArgs) -> Result<()> {
    let containers: Vec<Container> = a
        .codec
        .iter()
        .map(|c| Container::parse(c))
        .collect::<Result<_, _>>()?;
    let mut s = Sensing::open(&a.dir, a.calib.as_deref(), &a.opts)?;
    let enc = Encoder::new(&s.calib, &s.cfg)?;
    let mut dec = Decoder::new(&s.calib, enc.params())?;
    let header = FrameHeader {
        params: enc.params().clone(),
        calibration: None,
    };
    let (w, h) = (s.frame.width, s.frame.height);
    let frames = s.cap.manifest.frames;
    let mut img = EncodedImage::default();
    let mut decoded = Frame3d::new(w, h);
    let mut rows: Vec<(String, Vec<FrameEval>)> = containers
        .iter()
        .map(|c| (container_name(c), Vec::new()))
        .collect();
    for i in 0..frames {
        s.reconstruct(i)?;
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
        enc.encode_frame(&s.frame, &mut img)?;
        for (c, (_, evals)) in containers.iter().zip(rows.iter_mut()) {
            let bytes = fringecast_codec::write(&header, &img, *c)?;
            let (_, back) = read(&bytes, &Limits::default())?;
            dec.decode(&back, &mut decoded)?;
            evals.push(FrameEval {
                rate: RateStats::new(bytes.len(), obj.len(), w * h),
                vs_reconstruction: compare(&s.frame.xyz, &decoded.xyz, w, h, a.erosion)?,
                vs_truth: truth
                    .as_ref()
                    .map(|t| compare(t, &decoded.xyz, w, h, a.erosion))
                    .transpose()?,
                reconstruction_vs_truth: rec_vs_truth,
            });
        }
    }
    println!(
        "layout {}  s = {:.3}  frames {frames}  erosion {} px  (means over frames; error vs the uncompressed reconstruction)",
        enc.params().layout.name(),
        enc.params().scale,
        a.erosion
    );
    println!(
        "{:<14} {:>10} {:>9} {:>12} {:>12} {:>12} {:>10} {:>12}",
        "codec",
        "bytes",
        "ratio",
        "mean|dz| mm",
        "std|dz| mm",
        "mean 3D mm",
        "outliers",
        "vs truth mm"
    );
    for (name, evals) in &rows {
        let nf = evals.len().max(1) as f64;
        let avg = |f: &dyn Fn(&FrameEval) -> f64| evals.iter().map(f).sum::<f64>() / nf;
        let truth = if evals.iter().all(|e| e.vs_truth.is_some()) && !evals.is_empty() {
            format!(
                "{:.4}",
                avg(&|e| e.vs_truth.map_or(0.0, |t: ErrorStats| t.dist.mean))
            )
        } else {
            "-".into()
        };
        println!(
            "{name:<14} {:>10.0} {:>8.1}:1 {:>12.4} {:>12.4} {:>12.4} {:>10.0} {:>12}",
            avg(&|e| e.rate.encoded_bytes as f64),
            avg(&|e| e.rate.ratio),
            avg(&|e| e.vs_reconstruction.abs_dz.mean),
            avg(&|e| e.vs_reconstruction.abs_dz.std),
            avg(&|e| e.vs_reconstruction.dist.mean),
            avg(&|e| e.vs_reconstruction.outliers as f64),
            truth
        );
    }
    if let Some(p) = &a.json {
        let report = serde_json::json!({
            "capture": a.dir,
            "params": enc.params(),
            "results": rows.iter().map(|(n, e)| serde_json::json!({ "codec": n, "frames": e })).collect::<Vec<_>>(),
        });
        let tmp = p.with_extension("json.partial");
        fringecast_io::output::write_file(&tmp, serde_json::to_string_pretty(&report)?.as_bytes())?;
        std::fs::rename(&tmp, p)
            .with_context(|| format!("cannot move the report to {}", p.display()))?;
    }
    Ok(())
}

fn container_name(c: &Container) -> String {
    match c {
        Container::Png { .. } => "png".into(),
        Container::Jpeg {
            quality,
            subsampling,
        } => match subsampling {
            fringecast_codec::ChromaSubsampling::S444 => format!("jpeg:{quality}"),
            fringecast_codec::ChromaSubsampling::S420 => format!("jpeg:{quality}:420"),
        },
    }
}
