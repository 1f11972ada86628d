//! A live rig as a stream source (`fringecast serve --source live:RIG.toml`): good sequences
//! become frames of the stream's pipeline (sensing, encoding, WebSocket and HLS), dropped ones
//! are counted and skipped, a camera stall becomes [`CaptureEvent::Stalled`] with the camera's
//! error (the next calls reopen the camera, so the stream comes back by itself).

use std::path::Path;
use std::time::{Duration, Instant, SystemTime};

use fringecast_stream::capture::{CaptureEvent, CaptureImages, CaptureSource, SourceInfo};
use fringecast_stream::{Stream, StreamConfig, StreamError};

use crate::{FrameData, LiveRig, RigError, RigFile, SequenceOutcome};

/// The longest a [`CaptureSource::next`] call keeps retrying dropped sequences before it
/// reports a stall (the capture stage wants an answer about once a second).
const MAX_BUSY: Duration = Duration::from_secs(1);

/// A [`LiveRig`] behind the stream's [`CaptureSource`].
pub struct LiveSource {
    rig: LiveRig,
    info: SourceInfo,
    images: Vec<FrameData>,
    index: u64,
    /// Sequences dropped since the stream started.
    pub dropped: u64,
}

impl std::fmt::Debug for LiveSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveSource")
            .field("camera", &self.rig.camera.name())
            .field("index", &self.index)
            .field("dropped", &self.dropped)
            .finish()
    }
}

impl LiveSource {
    /// Open the rig a rig file names.
    pub fn open(path: &Path) -> Result<Self, RigError> {
        let file = RigFile::load(path)?;
        let rig = LiveRig::open(&file)?;
        let (width, height) = rig.camera.size();
        let bit_depth = match file.camera.pixel_format.as_deref() {
            None => 8,
            Some(f) if f.ends_with('8') => 8,
            Some(_) => 16,
        };
        // a nominal rate until frames flow: settle + one refresh per image
        let per_image = file.sync.settle_ms / 1e3 + rig.projector.refresh_period().as_secs_f64();
        let fps = 1.0 / (per_image * file.patterns.image_count().max(1) as f64).max(1e-3);
        let info = SourceInfo {
            calibration: file.calibration.clone(),
            patterns: file.patterns.clone(),
            width,
            height,
            bayer: None,
            fps,
            bit_depth,
        };
        Ok(Self {
            rig,
            info,
            images: Vec::new(),
            index: 0,
            dropped: 0,
        })
    }

    fn fill(&mut self, out: &mut CaptureImages) {
        let depth = match self.images.first() {
            Some(FrameData::U16(_)) => 16,
            _ => 8,
        };
        match out.buffers_mut(depth) {
            fringecast_io::FrameBuffers::U8(b) => {
                b.resize(self.images.len(), Vec::new());
                for (dst, src) in b.iter_mut().zip(&self.images) {
                    if let FrameData::U8(p) = src {
                        dst.clear();
                        dst.extend_from_slice(p.as_slice());
                    }
                }
            }
            fringecast_io::FrameBuffers::U16(b) => {
                b.resize(self.images.len(), Vec::new());
                for (dst, src) in b.iter_mut().zip(&self.images) {
                    if let FrameData::U16(p) = src {
                        dst.clear();
                        dst.extend_from_slice(p.as_slice());
                    }
                }
            }
        }
    }
}

impl CaptureSource for LiveSource {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next(&mut self, out: &mut CaptureImages) -> Result<CaptureEvent, StreamError> {
        let start = Instant::now();
        loop {
            let outcome = self
                .rig
                .next_sequence(&mut self.images)
                .map_err(|e| StreamError::Config(format!("live rig: {e}")))?;
            match outcome {
                SequenceOutcome::Good(_) => {
                    self.fill(out);
                    let index = self.index;
                    self.index += 1;
                    return Ok(CaptureEvent::Frame {
                        index,
                        captured_at: SystemTime::now(),
                    });
                }
                SequenceOutcome::Dropped(rep, why) => {
                    self.dropped += 1;
                    tracing::debug!("live rig: sequence {} dropped: {why}", rep.sequence);
                    if start.elapsed() >= MAX_BUSY {
                        return Ok(CaptureEvent::Stalled {
                            reason: format!("every sequence for a second was dropped: {why}"),
                        });
                    }
                }
                SequenceOutcome::Stalled(e) => {
                    return Ok(CaptureEvent::Stalled {
                        reason: e.to_string(),
                    })
                }
            }
        }
    }
}

/// The stream id of a rig file: `live-` and its file stem, other characters than ASCII
/// letters, digits and `-` as `_`.
pub fn stream_id(path: &Path) -> String {
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("rig");
    let name: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("live-{name}")
}

/// Start a stream over the live rig of `path`, named by [`stream_id`].
pub fn start(path: &Path, cfg: &StreamConfig) -> Result<Stream, RigError> {
    let src = LiveSource::open(path)?;
    Stream::start_source(stream_id(path), Box::new(src), cfg)
        .map_err(|e| RigError::Config(format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stream_ids_are_safe_names() {
        assert_eq!(stream_id(Path::new("/a/rig.toml")), "live-rig");
        assert_eq!(stream_id(Path::new("lab 2.rig.json")), "live-lab_2_rig");
        assert_eq!(stream_id(Path::new("../x/ü-1.toml")), "live-_-1");
    }
}
