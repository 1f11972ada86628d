//! The capture stage's source, behind a trait: the virtual rig and capture folders (replayed
//! from memory, looped, paced by [`Pacer`]) and, later, a live rig (which paces itself by
//! blocking in [`CaptureSource::next`]).
//!
//! A source fills the capture stage's [`CaptureImages`] with one 3D frame's images and says
//! what happened ([`CaptureEvent`]): a frame, a stall (the stream stays up and is shown as
//! `stalled` with the reason until frames flow again), or the end. An error from `next` fails
//! the capture stage: the stream is marked `down` with the error (see [`crate::state`]).

use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime};

use fringecast_core::{Calibration, CfaPattern, PatternSet, Plane};
use fringecast_io::{FrameBuffers, FrameSlices};

use crate::StreamError;

/// What the pipeline needs to know about a source before its first frame.
#[derive(Clone, Debug)]
pub struct SourceInfo {
    /// The rig's calibration (camera, projector, pose).
    pub calibration: Calibration,
    /// The patterns projected for each 3D frame, in capture order.
    pub patterns: PatternSet,
    /// Camera size in pixels.
    pub width: usize,
    pub height: usize,
    /// The camera's colour-filter layout (`None`: grey).
    pub bayer: Option<CfaPattern>,
    /// 3D frames per second.
    pub fps: f64,
    /// Bits per sample: 8 or 16.
    pub bit_depth: u8,
}

/// The images of one 3D frame, in pattern-set order.
#[derive(Clone, Debug)]
pub enum CaptureImages {
    /// Buffers the source fills (reused from frame to frame; a live camera's frames).
    Buffers(FrameBuffers),
    /// An 8-bit frame held in memory and shared, not copied (the virtual rig).
    Planes(Arc<Vec<Plane<u8>>>),
    /// A frame read once and shared, not copied (a replayed capture folder, 8- or 16-bit).
    Shared(Arc<FrameBuffers>),
}

impl Default for CaptureImages {
    fn default() -> Self {
        CaptureImages::Buffers(FrameBuffers::U8(Vec::new()))
    }
}

impl CaptureImages {
    /// The images as slices, for the sensor.
    pub fn slices(&self) -> FrameSlices<'_> {
        match self {
            CaptureImages::Buffers(b) => b.as_slices(),
            CaptureImages::Shared(b) => b.as_slices(),
            CaptureImages::Planes(p) => FrameSlices::U8(p.iter().map(|p| p.as_slice()).collect()),
        }
    }

    /// The number of images.
    pub fn len(&self) -> usize {
        match self {
            CaptureImages::Buffers(b) => b.len(),
            CaptureImages::Shared(b) => b.len(),
            CaptureImages::Planes(p) => p.len(),
        }
    }

    /// Whether there is no image.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Owned buffers of `bit_depth` (8 or 16) to fill: the ones held when they have that
    /// depth (their allocations are reused), fresh ones otherwise.
    pub fn buffers_mut(&mut self, bit_depth: u8) -> &mut FrameBuffers {
        let reuse =
            matches!(self, CaptureImages::Buffers(b) if (b.bit_depth() > 8) == (bit_depth > 8));
        if !reuse {
            *self = CaptureImages::Buffers(FrameBuffers::for_bit_depth(bit_depth));
        }
        match self {
            CaptureImages::Buffers(b) => b,
            // (replaced just above)
            _ => unreachable!("capture images were just made owned buffers"),
        }
    }
}

/// What [`CaptureSource::next`] produced.
#[derive(Clone, Debug, PartialEq)]
pub enum CaptureEvent {
    /// A frame is in the images: its index (counting from 0 across loops) and when it was
    /// captured.
    Frame { index: u64, captured_at: SystemTime },
    /// No frame this time, and the source says why (a camera that stopped triggering, a
    /// cable pulled …). The stream stays up, shown as `stalled`, and recovers with the next
    /// frame. The images are left as they were.
    Stalled { reason: String },
    /// The source has no more frames: the capture stage ends (the stream goes `down`).
    End,
}

/// A source of fringe captures for the capture stage (run on its own thread).
///
/// `next` should return within about a second even when no frame comes (reporting
/// [`CaptureEvent::Stalled`]), so that the stage can notice that its stream is stopping.
pub trait CaptureSource: Send {
    /// The calibration, patterns, camera size and layout, frame rate and bit depth.
    fn info(&self) -> &SourceInfo;
    /// The next frame into `out`. A replayed source waits for its frame time (with a
    /// [`Pacer`]); a live source blocks until the camera delivers.
    fn next(&mut self, out: &mut CaptureImages) -> Result<CaptureEvent, StreamError>;
}

/// Paces a replayed source at its frame rate: the first [`Pacer::wait`] returns at once, each
/// later one a frame period after the one before. A source that falls behind is not made to
/// catch up in a burst: the schedule restarts from now.
#[derive(Debug, Clone)]
pub struct Pacer {
    period: Duration,
    next: Option<Instant>,
}

impl Pacer {
    /// A pacer at `fps` frames per second (clamped to 10,000).
    pub fn new(fps: f64) -> Self {
        let fps = if fps.is_finite() {
            fps.clamp(1e-3, 1e4)
        } else {
            30.0
        };
        Self {
            period: Duration::from_secs_f64(1.0 / fps),
            next: None,
        }
    }

    /// Wait until the next frame time.
    pub fn wait(&mut self) {
        let now = Instant::now();
        let Some(next) = self.next.as_mut() else {
            self.next = Some(now);
            return;
        };
        *next += self.period;
        if *next > now {
            std::thread::sleep(*next - now);
        } else {
            *next = now;
        }
    }
}

/// A replayed source: frames held in memory, sent in order and looped, at the source's frame
/// rate.
#[derive(Debug)]
pub struct Looped {
    info: SourceInfo,
    frames: Vec<CaptureImages>,
    index: u64,
    pacer: Pacer,
}

impl Looped {
    /// Loop `frames` (at least one, each with the pattern set's number of images).
    pub fn new(info: SourceInfo, frames: Vec<CaptureImages>) -> Result<Self, StreamError> {
        let n = info.patterns.image_count();
        if frames.is_empty() {
            return Err(StreamError::Config(
                "a replayed source needs at least one frame".into(),
            ));
        }
        if let Some(bad) = frames.iter().position(|f| f.len() != n) {
            return Err(StreamError::Config(format!(
                "frame {bad} has {} images, expected {n} (one per pattern)",
                frames[bad].len()
            )));
        }
        Ok(Self {
            pacer: Pacer::new(info.fps),
            info,
            frames,
            index: 0,
        })
    }
}

impl CaptureSource for Looped {
    fn info(&self) -> &SourceInfo {
        &self.info
    }

    fn next(&mut self, out: &mut CaptureImages) -> Result<CaptureEvent, StreamError> {
        self.pacer.wait();
        let index = self.index;
        *out = self.frames[(index % self.frames.len() as u64) as usize].clone();
        self.index += 1;
        Ok(CaptureEvent::Frame {
            index,
            captured_at: SystemTime::now(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn owned_buffers_keep_their_depth_and_allocations() {
        let mut im = CaptureImages::default();
        match im.buffers_mut(16) {
            FrameBuffers::U16(v) => v.push(vec![1, 2, 3]),
            FrameBuffers::U8(_) => panic!("asked for 16-bit buffers"),
        }
        // the same depth again: the image is still there
        assert_eq!(im.buffers_mut(16).len(), 1);
        assert!(matches!(im.slices(), FrameSlices::U16(v) if v[0] == [1, 2, 3]));
        // another depth: fresh buffers
        assert_eq!(im.buffers_mut(8).bit_depth(), 8);
        assert!(im.is_empty());
    }

    #[test]
    fn pacer_first_wait_is_immediate_and_a_late_one_does_not_burst() {
        let mut p = Pacer::new(1e-3); // one frame per 1000 s
        let t0 = Instant::now();
        p.wait();
        assert!(t0.elapsed() < Duration::from_secs(100), "first wait slept");
        // a schedule that fell behind restarts from now instead of sleeping
        p.next = Some(Instant::now() - Duration::from_secs(5000));
        let t1 = Instant::now();
        p.wait();
        assert!(t1.elapsed() < Duration::from_secs(100), "late wait slept");
        assert!(p.next.unwrap() >= t1);
    }
}
