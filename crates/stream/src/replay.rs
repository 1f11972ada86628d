//! Replaying a recording (`--source rec.mp4`): the access units of an MP4 written by
//! `--record` or `fringecast encode --codec h264:…` are re-sent as they are — no decoding, no
//! re-encoding — at the recording's frame rate, looped.
//!
//! Everything the init message needs comes from the recording's header (the `fringecast`
//! metadata tag, see `fringecast_video::mp4`): the frame codec's parameters (layout,
//! scale, `z_min`, texture mode and Bayer layout, …), the calibration (which must be embedded:
//! a recording made with `--no-embed-calib` is refused) and the video configuration (frame
//! rate, pixel mode). The camera size and the Bayer layout are the parameters' own.
//!
//! Timestamps are re-stamped on the replay's own timeline: replayed unit `i` (counting across
//! loops) has decoding time `pts_of(i)` and keeps the recording's presentation delay
//! (`pts − dts`, zero without B-frames), so HLS segments stay continuous across a loop. Each
//! loop starts at the recording's first unit, a key frame with its parameter sets, which resets
//! any decoder. The capture time in the low-latency header is the moment the unit was sent.

use std::path::{Path, PathBuf};

use fringecast_codec::Limits;
use fringecast_core::Calibration;
use fringecast_video::nal::parameter_sets;
use fringecast_video::{AccessUnitSource, Mp4Reader, RecordingHeader};

use crate::StreamError;

/// An opened recording: its header, calibration and parameter sets.
#[derive(Debug, Clone)]
pub struct Recording {
    pub path: PathBuf,
    pub header: RecordingHeader,
    pub calibration: Calibration,
    /// SPS and PPS (Annex-B, start codes) of the first key frame.
    pub parameter_sets: Vec<u8>,
    /// Access units in the file's index.
    pub frames: Option<u64>,
}

impl Recording {
    /// Open and check a recording: a readable MP4 with a recording header and an embedded
    /// calibration, starting with a key frame that carries its parameter sets.
    pub fn open(path: &Path) -> Result<Self, StreamError> {
        let mut r = Mp4Reader::open(path, &Limits::default())?;
        let header = r.header().clone();
        let calibration = header.frame.calibration.clone().ok_or_else(|| {
            StreamError::Config(format!(
                "{}: the recording carries no calibration (it was encoded with \
                 --no-embed-calib); a stream needs it in the init message",
                path.display()
            ))
        })?;
        header.video.validate()?;
        if header.video.codec != fringecast_video::Codec::H264 {
            return Err(StreamError::Config(format!(
                "{}: a {} recording; replaying as a source takes H.264 recordings only \
                 (`fringecast decode` reads the others)",
                path.display(),
                header.video.codec.name()
            )));
        }
        let first = r.next_access_unit()?.ok_or_else(|| {
            StreamError::Config(format!("{}: the recording has no frames", path.display()))
        })?;
        if !first.key {
            return Err(StreamError::Config(format!(
                "{}: the recording does not start with a key frame",
                path.display()
            )));
        }
        let parameter_sets = parameter_sets(&first.data);
        if parameter_sets.is_empty() {
            return Err(StreamError::Config(format!(
                "{}: the first key frame carries no SPS/PPS",
                path.display()
            )));
        }
        Ok(Self {
            path: path.to_path_buf(),
            frames: r.frames(),
            header,
            calibration,
            parameter_sets,
        })
    }

    /// A fresh reader at the first access unit.
    pub fn reader(&self) -> Result<Mp4Reader, StreamError> {
        Ok(Mp4Reader::open(&self.path, &Limits::default())?)
    }
}
