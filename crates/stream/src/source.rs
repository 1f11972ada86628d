//! Sources of fringe captures: the virtual rig (a pre-rendered moving sequence, looped) and
//! capture folders (8- or 16-bit, read once, replayed at their frame rate, looped). Both are
//! [`crate::capture::Looped`] sources for the capture stage ([`open`]). A recording (`rec.mp4`, written by
//! `--record` or `fringecast encode`) is not a source of captures: its access units are re-sent
//! as they are ([`crate::replay`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use fringecast_core::{Calibration, CfaPattern, FringeAxis, PatternSet, Plane};
use fringecast_io::{CaptureFolder, FrameBuffers};
use fringecast_sim::render::Renderer;
use fringecast_sim::{default_rig, rig_with_camera, RenderOptions, SceneKind};

use crate::capture::{CaptureImages, CaptureSource, Looped, SourceInfo};
use crate::StreamError;

/// Frames of a capture folder (or of the virtual rig's loop) held in memory at most.
pub const MAX_FRAMES: usize = 3600;

/// What `--source` names.
#[derive(Clone, Debug, PartialEq)]
pub enum SourceSpec {
    /// `sim:SCENE` or `sim:SCENE@WxH` — the virtual rig, with its default 640×480 camera or
    /// one of `W×H` pixels and the same field of view.
    Sim {
        scene: SceneKind,
        loop_frames: usize,
        camera: Option<(usize, usize)>,
    },
    /// A capture folder (8- or 16-bit), with the calibration file (default `DIR/rig.json`)
    /// and the manifest (default `DIR/capture.json`).
    Folder {
        dir: PathBuf,
        calibration: Option<PathBuf>,
        manifest: Option<PathBuf>,
    },
    /// An MP4 recording with its recording header (parameters and calibration), replayed at
    /// its frame rate, looped, without re-encoding.
    Recording(PathBuf),
}

impl SourceSpec {
    /// Parse `sim:SCENE`, `sim:SCENE@WxH`, a capture-folder path or a recording.
    pub fn parse(s: &str, loop_frames: usize) -> Result<Self, StreamError> {
        if let Some(rest) = s.strip_prefix("sim:") {
            let (scene, camera) = match rest.split_once('@') {
                None => (rest, None),
                Some((scene, size)) => {
                    let bad = || {
                        StreamError::Config(format!(
                            "--source {s:?}: expected sim:SCENE@WxH with W and H from 16 to \
                             8192 pixels, e.g. sim:bust@1920x1200"
                        ))
                    };
                    let (w, h) = size.split_once('x').ok_or_else(bad)?;
                    let dim = |v: &str| {
                        v.parse::<usize>()
                            .ok()
                            .filter(|n| (16..=8192).contains(n))
                            .ok_or_else(bad)
                    };
                    (scene, Some((dim(w)?, dim(h)?)))
                }
            };
            return Ok(SourceSpec::Sim {
                scene: SceneKind::parse(scene)?,
                loop_frames,
                camera,
            });
        }
        let p = PathBuf::from(s);
        if p.is_dir() {
            return Ok(SourceSpec::folder(p));
        }
        if p.is_file() {
            return Ok(SourceSpec::Recording(p));
        }
        Err(StreamError::Config(format!(
            "--source {s:?}: expected sim:SCENE (sphere, steps, bust), a capture folder with \
             capture.json or a recording (rec.mp4); no such file or folder"
        )))
    }

    /// The capture folder `dir` with its own `rig.json` and `capture.json`.
    pub fn folder(dir: impl Into<PathBuf>) -> Self {
        SourceSpec::Folder {
            dir: dir.into(),
            calibration: None,
            manifest: None,
        }
    }

    /// A short id for URLs.
    pub fn id(&self) -> String {
        match self {
            SourceSpec::Sim { scene, .. } => scene.name().to_string(),
            SourceSpec::Folder { dir: p, .. } | SourceSpec::Recording(p) => match self {
                SourceSpec::Recording(_) => p.file_stem(),
                _ => p.file_name(),
            }
            .map(|n| {
                n.to_string_lossy()
                    .chars()
                    .filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '_')
                    .collect()
            })
            .filter(|s: &String| !s.is_empty())
            .unwrap_or_else(|| "capture".into()),
        }
    }
}

/// One 3D frame's captures.
#[derive(Debug)]
pub struct Capture {
    pub index: u64,
    pub images: Vec<Plane<u8>>,
}

/// A loaded source: its calibration, pattern set, frame rate and frames (looped).
#[derive(Debug)]
pub struct Source {
    pub calibration: Calibration,
    pub patterns: PatternSet,
    pub width: usize,
    pub height: usize,
    pub bayer: Option<CfaPattern>,
    pub fps: f64,
    pub frames: Vec<Arc<Vec<Plane<u8>>>>,
}

impl Source {
    /// Load (render, or read) every frame of the source into memory. A recording has no
    /// captures to load (see [`crate::replay::Recording`]).
    pub fn load(spec: &SourceSpec) -> Result<Self, StreamError> {
        match spec {
            SourceSpec::Recording(p) => Err(StreamError::Config(format!(
                "{}: a recording holds encoded video, not fringe captures; it is replayed \
                 as it is (Stream::start)",
                p.display()
            ))),
            SourceSpec::Sim {
                scene,
                loop_frames,
                camera,
            } => {
                let n = (*loop_frames).clamp(1, MAX_FRAMES);
                let rig = match camera {
                    Some((w, h)) => rig_with_camera(*w, *h),
                    None => default_rig(),
                };
                let patterns = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
                let r = Renderer::new(&rig, &patterns, RenderOptions::default())?;
                let fps = 30.0;
                let frames = (0..n)
                    .map(|i| Arc::new(r.render(&scene.build(i as f64 / fps), i as u64).images))
                    .collect();
                Ok(Self {
                    width: rig.camera.width,
                    height: rig.camera.height,
                    calibration: rig,
                    patterns,
                    bayer: None,
                    fps,
                    frames,
                })
            }
            SourceSpec::Folder {
                dir,
                calibration,
                manifest,
            } => {
                let (info, frames) = read_folder(dir, calibration.as_deref(), manifest.as_deref())?;
                let frames = frames
                    .into_iter()
                    .map(|f| match f {
                        FrameBuffers::U8(b) => b
                            .into_iter()
                            .map(|v| {
                                Plane::from_vec(info.width, info.height, v)
                                    .map_err(|e| StreamError::Config(e.to_string()))
                            })
                            .collect::<Result<Vec<_>, _>>()
                            .map(Arc::new),
                        FrameBuffers::U16(_) => Err(StreamError::Config(format!(
                            "{}: a 16-bit capture streams through Stream::start \
                             (source::open); Source holds 8-bit frames",
                            dir.display()
                        ))),
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                Ok(Self {
                    calibration: info.calibration,
                    patterns: info.patterns,
                    width: info.width,
                    height: info.height,
                    bayer: info.bayer,
                    fps: info.fps,
                    frames,
                })
            }
        }
    }

    /// What the pipeline needs to know of this source (8-bit samples).
    pub fn info(&self) -> SourceInfo {
        SourceInfo {
            calibration: self.calibration.clone(),
            patterns: self.patterns.clone(),
            width: self.width,
            height: self.height,
            bayer: self.bayer,
            fps: self.fps,
            bit_depth: 8,
        }
    }

    /// The source for the capture stage: its frames looped at its frame rate.
    pub fn into_capture(self) -> Result<Looped, StreamError> {
        let info = self.info();
        let frames = self.frames.into_iter().map(CaptureImages::Planes).collect();
        Looped::new(info, frames)
    }
}

/// Open the capture source that `spec` names: the virtual rig or a capture folder (a
/// recording has no captures; see [`crate::replay`]).
pub fn open(spec: &SourceSpec) -> Result<Box<dyn CaptureSource>, StreamError> {
    match spec {
        SourceSpec::Folder {
            dir,
            calibration,
            manifest,
        } => {
            let (info, frames) = read_folder(dir, calibration.as_deref(), manifest.as_deref())?;
            let frames = frames
                .into_iter()
                .map(|f| CaptureImages::Shared(Arc::new(f)))
                .collect();
            Ok(Box::new(Looped::new(info, frames)?))
        }
        _ => Ok(Box::new(Source::load(spec)?.into_capture()?)),
    }
}

/// Read a capture folder's first [`MAX_FRAMES`] frames (8- or 16-bit) with the same code as
/// the command line's capture reading ([`CaptureFolder::read_frame`]), and its calibration
/// (`calibration`, or `DIR/rig.json`).
pub fn read_folder(
    dir: &Path,
    calibration: Option<&Path>,
    manifest: Option<&Path>,
) -> Result<(SourceInfo, Vec<FrameBuffers>), StreamError> {
    let cap = CaptureFolder::open_any(dir, manifest)?;
    let m = &cap.manifest;
    cap.check_files()?;
    let calib_path = match calibration {
        Some(p) => p.to_path_buf(),
        None => {
            let p = dir.join("rig.json");
            if !p.is_file() {
                return Err(StreamError::Config(format!(
                    "{} has no rig.json: give the rig's calibration file",
                    dir.display()
                )));
            }
            p
        }
    };
    let calibration = fringecast_io::read_calibration(&calib_path)?;
    let n = m.frames.min(MAX_FRAMES);
    let mut frames = Vec::with_capacity(n);
    for i in 0..n {
        let mut b = cap.frame_buffers();
        cap.read_frame(i, &mut b)?;
        frames.push(b);
    }
    let info = SourceInfo {
        calibration,
        patterns: m.patterns.clone(),
        width: m.width,
        height: m.height,
        bayer: m.bayer,
        fps: m.frame_rate,
        bit_depth: m.bit_depth,
    };
    Ok((info, frames))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_sources_take_an_optional_camera_size() {
        let p = |s: &str| SourceSpec::parse(s, 3);
        assert_eq!(
            p("sim:bust").unwrap(),
            SourceSpec::Sim {
                scene: SceneKind::Bust,
                loop_frames: 3,
                camera: None
            }
        );
        assert_eq!(
            p("sim:steps@1920x1200").unwrap(),
            SourceSpec::Sim {
                scene: SceneKind::Steps,
                loop_frames: 3,
                camera: Some((1920, 1200))
            }
        );
        for bad in [
            "sim:bust@",
            "sim:bust@1920",
            "sim:bust@8x8",
            "sim:bust@1920x99999",
            "sim:bust@axb",
        ] {
            let e = p(bad).unwrap_err().to_string();
            assert!(e.contains("sim:SCENE@WxH"), "{bad}: {e}");
        }
        let e = p("sim:nope@640x480").unwrap_err().to_string();
        assert!(e.contains("unknown scene"), "{e}");
        // the camera size reaches the rig
        let src = Source::load(&SourceSpec::Sim {
            scene: SceneKind::Sphere,
            loop_frames: 1,
            camera: Some((320, 200)),
        })
        .unwrap();
        assert_eq!((src.width, src.height), (320, 200));
        assert_eq!(src.frames[0][0].width(), 320);
    }
}
