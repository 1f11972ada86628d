//! `fringecast encode`, `decode` and `eval`: the 3D frame codec on capture folders.

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_codec::{
    compare, decode_frame_bytes, obj_bytes, read, CodecError, Container, Decoder, EncodedImage,
    Encoder, EncoderConfig, ErrorStats, FrameEval, FrameHeader, FrameLayout, Limits, RateStats,
    TextureMode,
};
use fringecast_core::{Calibration, FringeAxis};
use fringecast_geometry::{Frame3d, Reconstructor, SensorConfig};
use fringecast_io::{npy, ply, CaptureFolder, StagedDir};
use fringecast_video::hls::{find_frame_header, parse_playlist, segment_name, HlsSource};
use fringecast_video::{
    AccessUnit, AccessUnitSource, H264Encoder, HlsPlaylist, Mp4Reader, Mp4Writer, RecordingHeader,
    TsSegmenter, VideoReader, VideoSpec,
};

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
    /// Fine factor k of luma_tiles_dual (default 4).
    #[arg(long)]
    fine: Option<f64>,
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
            .filter_map(|g| g.as_phase_shift().map(|p| (p.axis, p.period)))
            .collect();
        let axis = periods.first().map(|p| p.0).unwrap_or(FringeAxis::X);
        let t1 = rec.high_period();
        let t2 = periods.iter().map(|p| p.1).fold(t1, f64::max);
        let layout = FrameLayout::parse(&o.layout)?;
        let texture = match (m.bayer, o.grey_texture) {
            (Some(cfa), false) => TextureMode::Bayer { cfa },
            _ => TextureMode::Grey,
        };
        let mut cfg = EncoderConfig {
            scale: o.scale,
            texture,
            ..EncoderConfig::new(layout, axis, t1, t2)
        };
        if let Some(k) = o.fine {
            cfg.fine_factor = k;
        }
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
    /// png, jpeg:Q, jpeg:Q:420, jpeg:Q:444, or H.264: h264:lossless, h264:crf=N, with
    /// options :pix=gbr|yuv420p|yuv420p10|gray|gray10 :preset=P :tune=T :keyint=K
    /// :zerolatency :layout=L :fine=K :x264=k=v:k=v (H.264 writes OUT/rec.mp4).
    #[arg(long)]
    codec: String,
    #[command(flatten)]
    opts: CodecOpts,
    /// Do not store the calibration in each frame (decode then needs --calib).
    #[arg(long)]
    no_embed_calib: bool,
    /// H.264 only: also write an HLS stream, OUT/hls/index.m3u8 + seg_NNNNNN.ts (one GOP
    /// each) + init.json (the recording header: parameters and calibration).
    #[arg(long)]
    hls: bool,
    /// H.264 frame rate (default: the capture's).
    #[arg(long)]
    fps: Option<f64>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
}

pub fn encode(a: EncodeArgs) -> Result<()> {
    if VideoSpec::is_video(&a.codec) {
        return encode_video(a);
    }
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
    /// An encoded frame (PNG/JPEG), a folder of frame_NNNNNN.png / .jpg, an H.264 recording
    /// (.mp4, written by encode --codec h264:…) or an HLS media playlist (.m3u8).
    input: PathBuf,
    /// Calibration (default: the one embedded in each frame / the recording / the sidecar).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// HLS only: JSON holding the codec parameters (a frame header, a recording header, or
    /// the server's init message); default: init.json beside the playlist.
    #[arg(long)]
    params: Option<PathBuf>,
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
    let ext = a
        .input
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if a.input.is_file() && (ext == "mp4" || ext == "m3u8") {
        return decode_video(a, &ext);
    }
    anyhow::ensure!(
        a.params.is_none(),
        "--params is for HLS playlists (.m3u8) only"
    );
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
    /// Codecs to evaluate (repeatable): png, jpeg:Q, jpeg:Q:420 …, h264:lossless,
    /// h264:crf=N[:options] (see encode --help; :layout=L overrides --layout per codec).
    #[arg(long, required = true)]
    codec: Vec<String>,
    #[command(flatten)]
    opts: CodecOpts,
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

/// The rate the Mbps column is given at (the paper's 30 Hz).
const MBPS_FPS: f64 = 30.0;

/// One per evaluated codec (a few values: the size difference does not matter).
#[allow(clippy::large_enum_variant)]
enum EvalKind {
    Still(Container),
    Video {
        venc: H264Encoder,
        aus: Vec<AccessUnit>,
        bytes_by_pts: HashMap<i64, usize>,
        reader: Option<VideoReader<VecSource>>,
    },
}

struct EvalRun {
    name: String,
    enc: Encoder,
    dec: Decoder,
    kind: EvalKind,
    evals: Vec<FrameEval>,
    enc_time: Duration,
    dec_time: Duration,
}

/// Access units held in memory.
struct VecSource(VecDeque<AccessUnit>);

impl AccessUnitSource for VecSource {
    fn next_access_unit(&mut self) -> Result<Option<AccessUnit>, fringecast_video::VideoError> {
        Ok(self.0.pop_front())
    }
}

/// Pooled mean and standard deviation over frames (weighted by compared pixels).
fn pooled(
    evals: &[FrameEval],
    f: impl Fn(&ErrorStats) -> fringecast_codec::metrics::MeanStd,
) -> (f64, f64) {
    let (mut n, mut s1, mut s2) = (0f64, 0f64, 0f64);
    for e in evals {
        let st = &e.vs_reconstruction;
        let m = f(st);
        let k = st.compared as f64;
        if k > 0.0 {
            n += k;
            s1 += k * m.mean;
            s2 += k * (m.std * m.std + m.mean * m.mean);
        }
    }
    if n == 0.0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = s1 / n;
    (mean, (s2 / n - mean * mean).max(0.0).sqrt())
}

fn encoder_config_for(base: &EncoderConfig, spec: Option<&VideoSpec>) -> EncoderConfig {
    let mut c = base.clone();
    if let Some(s) = spec {
        if let Some(l) = s.layout {
            c.layout = l;
        }
        if let Some(k) = s.fine_factor {
            c.fine_factor = k;
        }
    }
    c
}

pub fn eval(a: EvalArgs) -> Result<()> {
    let mut s = Sensing::open(&a.dir, a.calib.as_deref(), &a.opts)?;
    let frames = a
        .frames
        .unwrap_or(s.cap.manifest.frames)
        .min(s.cap.manifest.frames);
    anyhow::ensure!(frames > 0, "no frames to evaluate");
    let fps = s.cap.manifest.frame_rate;
    let mut runs = Vec::new();
    for c in &a.codec {
        let (cfg, kind) = if VideoSpec::is_video(c) {
            let spec = VideoSpec::parse(c)?;
            let cfg = encoder_config_for(&s.cfg, Some(&spec));
            let g = cfg.layout.geometry(s.frame.width, s.frame.height);
            let venc =
                H264Encoder::new(&spec.config(&g, fps)).with_context(|| format!("codec {c}"))?;
            (
                cfg,
                EvalKind::Video {
                    venc,
                    aus: Vec::new(),
                    bytes_by_pts: HashMap::new(),
                    reader: None,
                },
            )
        } else {
            (s.cfg.clone(), EvalKind::Still(Container::parse(c)?))
        };
        let enc = Encoder::new(&s.calib, &cfg)?;
        let dec = Decoder::new(&s.calib, enc.params())?;
        runs.push(EvalRun {
            name: c.clone(),
            enc,
            dec,
            kind,
            evals: Vec::new(),
            enc_time: Duration::ZERO,
            dec_time: Duration::ZERO,
        });
    }
    let (w, h) = (s.frame.width, s.frame.height);
    let mut img = EncodedImage::default();
    let mut back = EncodedImage::default();
    let mut decoded = Frame3d::new(w, h);
    let pts_of = |i: usize| (i as f64 * fringecast_video::CLOCK_HZ as f64 / fps).round() as i64;
    // Pass 1: the video encodes (the encoders hold frames back; decoding follows in pass 2).
    if runs
        .iter()
        .any(|r| matches!(r.kind, EvalKind::Video { .. }))
    {
        let pb = crate::progress::bar(frames as u64, "H.264 encode");
        for i in 0..frames {
            s.reconstruct(i)?;
            for r in &mut runs {
                if let EvalKind::Video { venc, aus, .. } = &mut r.kind {
                    let t = Instant::now();
                    r.enc.encode_frame(&s.frame, &mut img)?;
                    venc.encode(&img, pts_of(i), aus)?;
                    r.enc_time += t.elapsed();
                }
            }
            pb.inc(1);
        }
        pb.finish_and_clear();
        for r in &mut runs {
            if let EvalKind::Video {
                venc,
                aus,
                bytes_by_pts,
                reader,
            } = &mut r.kind
            {
                let t = Instant::now();
                venc.flush(aus)?;
                r.enc_time += t.elapsed();
                anyhow::ensure!(
                    aus.len() == frames,
                    "{}: {} access units for {frames} frames",
                    r.name,
                    aus.len()
                );
                for au in aus.iter() {
                    bytes_by_pts.insert(au.pts, au.data.len());
                }
                let g = r.enc.geometry().clone();
                *reader = Some(VideoReader::new(VecSource(std::mem::take(aus).into()), &g)?);
            }
        }
    }
    // Pass 2: reference, then each codec's decode of the same frame.
    let header_of = |e: &Encoder| FrameHeader {
        params: e.params().clone(),
        calibration: None,
    };
    let pb = crate::progress::bar(frames as u64, "evaluate");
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
        for r in &mut runs {
            let bytes = match &mut r.kind {
                EvalKind::Still(c) => {
                    let t = Instant::now();
                    r.enc.encode_frame(&s.frame, &mut img)?;
                    let bytes = fringecast_codec::write(&header_of(&r.enc), &img, *c)?;
                    r.enc_time += t.elapsed();
                    let t = Instant::now();
                    let (_, im) = read(&bytes, &Limits::default())?;
                    r.dec.decode(&im, &mut decoded)?;
                    r.dec_time += t.elapsed();
                    bytes.len()
                }
                EvalKind::Video {
                    reader,
                    bytes_by_pts,
                    ..
                } => {
                    let t = Instant::now();
                    let rd = reader.as_mut().context("video reader")?;
                    let pts = rd
                        .next_image(&mut back)
                        .with_context(|| format!("{}: decoding frame {i}", r.name))?
                        .with_context(|| format!("{}: the video ended at frame {i}", r.name))?;
                    anyhow::ensure!(
                        pts == pts_of(i),
                        "{}: frame {i} decoded with pts {pts}",
                        r.name
                    );
                    r.dec.decode(&back, &mut decoded)?;
                    r.dec_time += t.elapsed();
                    bytes_by_pts.get(&pts).copied().unwrap_or(0)
                }
            };
            r.evals.push(FrameEval {
                rate: RateStats::new(bytes, obj.len(), w * h),
                vs_reconstruction: compare(&s.frame.xyz, &decoded.xyz, w, h, a.erosion)?,
                vs_truth: truth
                    .as_ref()
                    .map(|t| compare(t, &decoded.xyz, w, h, a.erosion))
                    .transpose()?,
                reconstruction_vs_truth: rec_vs_truth,
            });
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
        let e = &r.evals;
        let nf = e.len().max(1) as f64;
        let bytes: f64 = e.iter().map(|e| e.rate.encoded_bytes as f64).sum::<f64>() / nf;
        let obj: f64 = e.iter().map(|e| e.rate.obj_bytes as f64).sum::<f64>() / nf;
        let (m3, s3) = pooled(e, |s| s.dist);
        let (mz, sz) = pooled(e, |s| s.abs_dz);
        let missing: f64 = e
            .iter()
            .map(|e| e.vs_reconstruction.missing as f64)
            .sum::<f64>()
            / e.iter()
                .map(|e| e.vs_reconstruction.eroded_valid as f64)
                .sum::<f64>()
                .max(1.0)
            * 100.0;
        let truth = (e.iter().all(|e| e.vs_truth.is_some()) && !e.is_empty()).then(|| {
            e.iter()
                .map(|e| e.vs_truth.map_or(0.0, |t| t.dist.mean))
                .sum::<f64>()
                / nf
        });
        let enc_fps = nf / r.enc_time.as_secs_f64().max(1e-9);
        let dec_fps = nf / r.dec_time.as_secs_f64().max(1e-9);
        let p = r.enc.params();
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
            bytes,
            obj / bytes.max(1.0),
            bytes * 8.0 * MBPS_FPS / 1e6,
            m3,
            s3,
            mz,
            sz,
            missing,
            truth.map_or("-".into(), |t| format!("{t:.4}")),
            enc_fps,
            dec_fps
        );
        summary.push(serde_json::json!({
            "codec": r.name, "params": p, "bytes_per_frame": bytes, "obj_bytes_per_frame": obj,
            "ratio": obj / bytes.max(1.0), "mbps_at_30hz": bytes * 8.0 * MBPS_FPS / 1e6,
            "mean_3d_mm": m3, "std_3d_mm": s3, "mean_abs_dz_mm": mz, "std_abs_dz_mm": sz,
            "missing_percent": missing, "vs_truth_mean_3d_mm": truth,
            "encode_fps": enc_fps, "decode_fps": dec_fps, "frames": e,
        }));
    }
    if let Some(p) = &a.json {
        let report = serde_json::json!({
            "capture": a.dir,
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

/// `encode --codec h264:…`: OUT/rec.mp4 (and with --hls an HLS stream in OUT/hls).
fn encode_video(a: EncodeArgs) -> Result<()> {
    let spec = VideoSpec::parse(&a.codec)?;
    let mut s = Sensing::open(&a.dir, a.calib.as_deref(), &a.opts)?;
    let cfg = encoder_config_for(&s.cfg, Some(&spec));
    let enc = Encoder::new(&s.calib, &cfg)?;
    let fps = a.fps.unwrap_or(s.cap.manifest.frame_rate);
    let vcfg = spec.config(enc.geometry(), fps);
    let mut venc = H264Encoder::new(&vcfg)?;
    let header = RecordingHeader::new(
        FrameHeader {
            params: enc.params().clone(),
            calibration: (!a.no_embed_calib).then(|| s.calib.clone()),
        },
        vcfg.clone(),
    );
    let out = StagedDir::new(&a.out, a.force)?;
    let mut mp4 = Mp4Writer::create(&out.join("rec.mp4"), &venc, &header)?;
    let mut hls = if a.hls {
        let dir = out.join("hls");
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        Some((
            TsSegmenter::new(fps),
            HlsPlaylist::new(0, vcfg.gop() as f64 / fps),
            dir,
        ))
    } else {
        None
    };
    let frames = s.cap.manifest.frames;
    let mut img = EncodedImage::default();
    let mut aus = Vec::new();
    let mut sizes = Vec::with_capacity(frames);
    let mut sink = |aus: &mut Vec<AccessUnit>,
                    mp4: &mut Mp4Writer,
                    hls: &mut Option<(TsSegmenter, HlsPlaylist, PathBuf)>,
                    last: bool|
     -> Result<()> {
        for au in aus.drain(..) {
            mp4.write(&au)?;
            sizes.push(serde_json::json!({ "pts": au.pts, "bytes": au.data.len(), "key": au.key }));
            if let Some((seg, _, _)) = hls.as_mut() {
                if let Some(done) = seg.push(&au)? {
                    write_segment(hls, done)?;
                }
            }
        }
        if last {
            if let Some(done) = hls.as_mut().and_then(|h| h.0.finish()) {
                write_segment(hls, done)?;
            }
        }
        Ok(())
    };
    let pb = crate::progress::bar(frames as u64, "encode");
    for i in 0..frames {
        s.reconstruct(i)?;
        enc.encode_frame(&s.frame, &mut img)?;
        venc.encode(&img, vcfg.pts_of(i as u64), &mut aus)?;
        sink(&mut aus, &mut mp4, &mut hls, false)?;
        pb.inc(1);
    }
    venc.flush(&mut aus)?;
    sink(&mut aus, &mut mp4, &mut hls, true)?;
    pb.finish_and_clear();
    mp4.finish()?;
    if let Some((_, mut pl, dir)) = hls {
        pl.end();
        fringecast_io::output::write_file(&dir.join("index.m3u8"), pl.render().as_bytes())?;
        fringecast_io::output::write_file(&dir.join("init.json"), header.to_json().as_bytes())?;
    }
    let total: u64 = sizes.iter().filter_map(|v| v["bytes"].as_u64()).sum();
    let summary = serde_json::json!({
        "capture": a.dir, "codec": a.codec, "recording": header,
        "frames": frames, "bytes": total,
        "mbps": total as f64 * 8.0 * fps / frames.max(1) as f64 / 1e6,
        "access_units": sizes,
    });
    fringecast_io::output::write_file(
        &out.join("codec.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    let path = out.commit()?;
    tracing::info!(
        "encoded {frames} frame(s) as H.264 ({:.2} Mbps at {fps} Hz) into {}",
        total as f64 * 8.0 * fps / frames.max(1) as f64 / 1e6,
        path.join("rec.mp4").display()
    );
    Ok(())
}

fn write_segment(
    hls: &mut Option<(TsSegmenter, HlsPlaylist, PathBuf)>,
    seg: fringecast_video::TsSegment,
) -> Result<()> {
    if let Some((_, pl, dir)) = hls.as_mut() {
        let name = segment_name(seg.sequence);
        fringecast_io::output::write_file(&dir.join(&name), &seg.data)?;
        pl.push(seg.sequence, &name, seg.duration());
    }
    Ok(())
}

/// Largest HLS playlist / sidecar read (bytes) and segments listed.
const MAX_PLAYLIST_BYTES: u64 = 4 << 20;
const MAX_SEGMENTS: usize = 100_000;

/// `decode rec.mp4` / `decode index.m3u8`.
fn decode_video(a: DecodeArgs, ext: &str) -> Result<()> {
    let limits = Limits::default();
    let calib = a
        .calib
        .as_deref()
        .map(fringecast_io::read_calibration)
        .transpose()?;
    let name = a.input.display().to_string();
    let out = StagedDir::new(&a.out, a.force)?;
    let n = if ext == "mp4" {
        anyhow::ensure!(
            a.params.is_none(),
            "--params is for HLS playlists; a recording carries its own"
        );
        let r = Mp4Reader::open(&a.input, &limits).with_context(|| name.clone())?;
        let header = r.header().frame.clone();
        decode_frames(r, &header, calib.as_ref(), &out, a.xyz).with_context(|| name.clone())?
    } else {
        let text = fringecast_io::limits::read_limited(&a.input, MAX_PLAYLIST_BYTES)?;
        let text = String::from_utf8(text).with_context(|| format!("{name} is not UTF-8 text"))?;
        let entries = parse_playlist(&text, MAX_SEGMENTS).with_context(|| name.clone())?;
        let dir = a.input.parent().unwrap_or(Path::new(".")).to_path_buf();
        let side = a.params.clone().unwrap_or_else(|| dir.join("init.json"));
        anyhow::ensure!(
            side.is_file(),
            "{name}: an HLS stream carries no fringecast parameters; pass --params FILE or put \
             init.json (the server's init message or a recording header) beside the playlist \
             ({} does not exist)",
            side.display()
        );
        let bytes = fringecast_io::limits::read_limited(&side, MAX_PLAYLIST_BYTES)?;
        let header = find_frame_header(&bytes, bytes.len().max(1))
            .with_context(|| format!("parameters from {}", side.display()))?;
        let src = HlsSource::new(&dir, &entries);
        decode_frames(src, &header, calib.as_ref(), &out, a.xyz).with_context(|| name.clone())?
    };
    let path = out.commit()?;
    tracing::info!("decoded {n} frame(s) into {}", path.display());
    Ok(())
}

fn decode_frames<S: AccessUnitSource>(
    source: S,
    header: &FrameHeader,
    calib: Option<&fringecast_core::Calibration>,
    out: &StagedDir,
    xyz: bool,
) -> Result<usize> {
    let c = match (calib, &header.calibration) {
        (Some(c), _) => c,
        (None, Some(c)) => c,
        (None, None) => return Err(CodecError::NoCalibration.into()),
    };
    let p = &header.params;
    let mut dec = Decoder::new(c, p)?;
    let g = p.layout.geometry(p.width, p.height);
    let mut reader = VideoReader::new(source, &g)?;
    let mut img = EncodedImage::default();
    let mut frame = Frame3d::new(p.width, p.height);
    let mut i = 0;
    let pb = crate::progress::bar(0, "decode");
    while reader.next_image(&mut img)?.is_some() {
        dec.decode(&img, &mut frame)?;
        let stem = format!("frame_{i:06}");
        ply::write_ply(&out.join(format!("{stem}.ply")), &frame.xyz, &frame.texture)?;
        fringecast_io::image::write_rgb8(
            &out.join(format!("{stem}_texture.png")),
            p.width,
            p.height,
            &frame.texture,
        )?;
        if xyz {
            npy::write_xyz(
                &out.join(format!("{stem}_xyz.npy")),
                p.width,
                p.height,
                &frame.xyz,
            )?;
        }
        i += 1;
        pb.inc(1);
    }
    pb.finish_and_clear();
    anyhow::ensure!(i > 0, "the video holds no frames");
    Ok(i)
}
