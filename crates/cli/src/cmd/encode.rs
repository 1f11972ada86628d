//! `fringecast encode`: reconstruct a capture and encode every frame as a phase-encoded PNG or
//! JPEG, or as an H.264 recording (+ HLS).

use std::path::PathBuf;

#[cfg(feature = "video")]
use anyhow::Context;
use anyhow::Result;
use clap::Parser;

use fringecast_codec::{Container, EncodedImage, Encoder, FrameHeader};
use fringecast_io::StagedDir;
#[cfg(feature = "video")]
use fringecast_video::hls::segment_name;
#[cfg(feature = "video")]
use fringecast_video::{
    AccessUnit, H264Encoder, HlsPlaylist, Mp4Writer, RecordingHeader, TsSegmenter, VideoSpec,
};

#[cfg(feature = "video")]
use crate::common::encoder_config_for;
use crate::common::{encoder_config, CaptureArgs, CodecOpts, SensedCapture, SensingArgs};

#[derive(Debug, Parser)]
pub struct Args {
    #[command(flatten)]
    capture: CaptureArgs,
    /// Calibration file: JSON or OpenCV YAML/XML (default: DIR/rig.json).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// png, jpeg:Q, jpeg:Q:420, jpeg:Q:444, or H.264: h264:lossless, h264:crf=N, with
    /// options :pix=gbr|yuv420p|yuv420p10|gray|gray10 :preset=P :tune=T :keyint=K
    /// :zerolatency :layout=L :fine=K :x264=k=v:k=v (H.264 writes OUT/rec.mp4).
    #[arg(long)]
    codec: String,
    #[command(flatten)]
    opts: CodecOpts,
    #[command(flatten)]
    sensing: SensingArgs,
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

pub fn run(a: Args) -> Result<()> {
    if fringecast_codec::eval::is_video_codec(&a.codec) {
        return encode_video(a);
    }
    let container = Container::parse(&a.codec)?;
    let mut s = SensedCapture::open(&a.capture, a.calib.as_deref(), &a.sensing, None)?;
    let cfg = encoder_config(&s, &a.opts)?;
    let enc = Encoder::new(&s.calib, &cfg)?;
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
        s.sense(i)?;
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
    let summary = serde_json::json!({ "capture": a.capture.dir, "container": container, "params": enc.params(), "frames": per_frame });
    fringecast_io::output::write_file(
        &out.join("codec.json"),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    let path = out.commit()?;
    tracing::info!("encoded {frames} frame(s) into {}", path.display());
    Ok(())
}

#[cfg(feature = "video")]
/// `encode --codec h264:…`: OUT/rec.mp4 (and with --hls an HLS stream in OUT/hls).
fn encode_video(a: Args) -> Result<()> {
    let spec = VideoSpec::parse(&a.codec)?;
    let mut s = SensedCapture::open(&a.capture, a.calib.as_deref(), &a.sensing, None)?;
    let cfg = encoder_config_for(&encoder_config(&s, &a.opts)?, Some(&spec));
    let enc = Encoder::new(&s.calib, &cfg)?;
    let fps = a.fps.unwrap_or(s.cap.manifest.frame_rate);
    let vcfg = spec.config(enc.geometry(), fps);
    anyhow::ensure!(
        vcfg.codec == fringecast_video::Codec::H264,
        "encode --codec {}: encode writes H.264 (MP4 and MPEG-TS); {} video is measured by \
         `eval` and recorded by `serve --record` (fMP4, HEVC)",
        a.codec,
        vcfg.codec.name()
    );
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
        s.sense(i)?;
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
        "capture": a.capture.dir, "codec": a.codec, "recording": header,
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

#[cfg(feature = "video")]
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

#[cfg(not(feature = "video"))]
fn encode_video(a: Args) -> Result<()> {
    anyhow::bail!("--codec {}: H.264 needs the FFmpeg libraries, and this fringecast was built without its `video` feature", a.codec)
}
