//! `fringecast decode`: phase-encoded frames (PNG/JPEG files, an H.264 recording or an HLS
//! playlist) back to PLY (+ NPY) and texture per frame.

#[cfg(feature = "video")]
use std::path::Path;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;

use fringecast_codec::{decode_frame_bytes, Limits};
use fringecast_io::StagedDir;
#[cfg(feature = "video")]
use {
    fringecast_codec::{CodecError, Decoder, EncodedImage, FrameHeader},
    fringecast_geometry::Frame3d,
    fringecast_video::hls::{find_frame_header, parse_media_playlist, HlsSource},
    fringecast_video::{AccessUnitSource, Mp4Reader, VideoReader},
};

#[derive(Debug, Parser)]
pub struct Args {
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

pub fn run(a: Args) -> Result<()> {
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
        .map(crate::common::read_calibration)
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
        fringecast_io::output::write_frame(
            out.path(),
            &stem,
            w,
            h,
            &frame.xyz,
            &frame.texture,
            a.xyz,
        )?;
        pb.inc(1);
    }
    pb.finish_and_clear();
    let path = out.commit()?;
    tracing::info!("decoded {} frame(s) into {}", inputs.len(), path.display());
    Ok(())
}

/// Largest HLS playlist / sidecar read (bytes) and segments listed.
#[cfg(feature = "video")]
const MAX_PLAYLIST_BYTES: u64 = 4 << 20;
#[cfg(feature = "video")]
const MAX_SEGMENTS: usize = 100_000;

#[cfg(feature = "video")]
/// `decode rec.mp4` / `decode index.m3u8`.
fn decode_video(a: Args, ext: &str) -> Result<()> {
    let limits = Limits::default();
    let calib = a
        .calib
        .as_deref()
        .map(crate::common::read_calibration)
        .transpose()?;
    let name = a.input.display().to_string();
    let out = StagedDir::new(&a.out, a.force)?;
    let n = if ext == "mp4" {
        anyhow::ensure!(
            a.params.is_none(),
            "--params is for HLS playlists; a recording carries its own"
        );
        // a fragmented-MP4 recording (`serve --record`), read up to its last complete
        // fragment; else a classic MP4 (older recordings, `encode`)
        match fringecast_video::Fmp4File::open(&a.input, &fringecast_video::Fmp4Limits::default()) {
            Ok(f) if f.header().is_some() => {
                let header = f.header().map(|h| h.frame.clone()).expect("checked");
                let codec = f.reader().codec().codec();
                let mut f = f;
                let n =
                    decode_frames_of(ByRef(&mut f), codec, &header, calib.as_ref(), &out, a.xyz)
                        .with_context(|| name.clone())?;
                if let Some(why) = f.torn() {
                    tracing::warn!(
                        "{name}: torn tail after byte {} ({why}); decoded the {} complete \
                         fragment(s); `fringecast recover --repair` cuts it off",
                        f.good_bytes(),
                        f.fragments()
                    );
                }
                n
            }
            _ => {
                let r = Mp4Reader::open(&a.input, &limits).with_context(|| name.clone())?;
                let header = r.header().frame.clone();
                decode_frames(r, &header, calib.as_ref(), &out, a.xyz)
                    .with_context(|| name.clone())?
            }
        }
    } else {
        let text = fringecast_io::limits::read_limited(&a.input, MAX_PLAYLIST_BYTES)?;
        let text = String::from_utf8(text).with_context(|| format!("{name} is not UTF-8 text"))?;
        let playlist = parse_media_playlist(&text, MAX_SEGMENTS).with_context(|| name.clone())?;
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
        let src = HlsSource::with_map(&dir, &playlist, &fringecast_video::Fmp4Limits::default())
            .with_context(|| name.clone())?;
        let codec = src.codec();
        decode_frames_of(src, codec, &header, calib.as_ref(), &out, a.xyz)
            .with_context(|| name.clone())?
    };
    let path = out.commit()?;
    tracing::info!("decoded {n} frame(s) into {}", path.display());
    Ok(())
}

/// A source read through a borrow (so that the caller can ask it about its end afterwards).
#[cfg(feature = "video")]
struct ByRef<'a, S>(&'a mut S);

#[cfg(feature = "video")]
impl<S: AccessUnitSource> AccessUnitSource for ByRef<'_, S> {
    fn next_access_unit(
        &mut self,
    ) -> Result<Option<fringecast_video::AccessUnit>, fringecast_video::VideoError> {
        self.0.next_access_unit()
    }
}

#[cfg(feature = "video")]
fn decode_frames<S: AccessUnitSource>(
    source: S,
    header: &FrameHeader,
    calib: Option<&fringecast_core::Calibration>,
    out: &StagedDir,
    xyz: bool,
) -> Result<usize> {
    decode_frames_of(
        source,
        fringecast_video::Codec::H264,
        header,
        calib,
        out,
        xyz,
    )
}

#[cfg(feature = "video")]
fn decode_frames_of<S: AccessUnitSource>(
    source: S,
    codec: fringecast_video::Codec,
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
    let mut reader = VideoReader::with_codec(source, &g, codec)?;
    reader.set_sample_bits(p.sample_bits)?;
    let mut img = EncodedImage::default();
    let mut frame = Frame3d::new(p.width, p.height);
    let mut i = 0;
    let pb = crate::progress::bar(0, "decode");
    while reader.next_image(&mut img)?.is_some() {
        dec.decode(&img, &mut frame)?;
        fringecast_io::output::write_frame(
            out.path(),
            &format!("frame_{i:06}"),
            p.width,
            p.height,
            &frame.xyz,
            &frame.texture,
            xyz,
        )?;
        i += 1;
        pb.inc(1);
    }
    pb.finish_and_clear();
    anyhow::ensure!(i > 0, "the video holds no frames");
    Ok(i)
}

#[cfg(not(feature = "video"))]
fn decode_video(a: Args, _ext: &str) -> Result<()> {
    anyhow::bail!("{}: reading recordings and HLS needs the FFmpeg libraries, and this fringecast was built without its `video` feature", a.input.display())
}
