//! Live hardware for fringecast: a projector that shows a pattern sequence, a camera that
//! captures it, and the synchronisation that pairs every camera frame with the pattern that was
//! lit while it was exposed.
//!
//! This crate does I/O (windows, cameras, clocks), so it sits beside `fringecast-io`, not among
//! the compute crates. Its parts meet in two traits:
//!
//! * [`Projector`]: shows pattern `k` (or a still image) and says when it was presented;
//! * [`Camera`]: delivers frames with the device's timestamp and frame id, on a trigger or
//!   free-running.
//!
//! [`sync`] drives one of each through a pattern sequence in one of three [`SyncMode`]s and
//! returns the sequence's images with its [`SyncReport`] (quality, slips, latency). A sequence
//! that fails its checks is dropped and counted, never turned into 3D.
//!
//! Implementations: the projector window ([`projector`]), GenICam cameras through Aravis and
//! FFmpeg input devices (V4L2, x11grab) ([`camera`]), and emulated devices over the virtual rig
//! for tests ([`emulated`]). The rig file ([`rigfile`], `docs/rig-file.md`) names which.

pub mod camera;
pub mod capture;
pub mod config;
pub mod emulated;
pub mod error;
pub mod inject;
pub mod live;
pub mod projector;
pub mod rigfile;
pub mod source;
pub mod sync;

pub use camera::aravis::AravisCamera;
pub use camera::ffmpeg::FfmpegCamera;
pub use config::{CameraConfig, ProjectorConfig, SyncConfig, SyncMode};
pub use error::RigError;
pub use live::{DeviceHooks, LiveRig, SequenceOutcome};
pub use projector::WindowProjector;
pub use rigfile::RigFile;
pub use sync::{Sequencer, SyncReport, SyncStats, Verdict};

use std::time::{Duration, Instant};

use fringecast_core::Plane;

/// What a projector shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Still {
    /// Full white (255 before gamma pre-compensation).
    White,
    /// Full black.
    Black,
    /// Pattern `k` of the pattern set, held.
    Pattern(usize),
}

/// When a projector image reached the display.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Presented {
    /// The pattern index (`None` for a still white/black image).
    pub pattern: Option<usize>,
    /// The host time the image was presented (on screen, as well as the platform can say).
    pub at: Instant,
    /// `true` when `at` comes from present/vsync feedback of the platform; `false` when it is
    /// the time the present call returned plus the measured display latency.
    pub from_vsync: bool,
    /// Presents since the projector started (counts every refresh the image was shown on).
    pub present_id: u64,
}

/// A pattern projector: a window on a display, an emulation, or a DLP that cycles a stored
/// sequence (which only reports timing).
pub trait Projector: Send {
    /// The projector image size in pixels (width, height).
    fn size(&self) -> (usize, usize);
    /// The number of patterns in the loaded sequence.
    fn pattern_count(&self) -> usize;
    /// Show pattern `k` (or a still) and return when it was presented.
    fn show(&mut self, what: Still) -> Result<Presented, RigError>;
    /// The display refresh period (e.g. 16.67 ms at 60 Hz).
    fn refresh_period(&self) -> Duration;
}

/// The sample type of a camera frame.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameData {
    /// 8-bit samples (Mono8, or Bayer8 raw).
    U8(Plane<u8>),
    /// 16-bit samples (Mono12/Mono16, left as the camera delivers them: 0–4095 or 0–65535).
    U16(Plane<u16>),
}

impl FrameData {
    /// The image size (width, height).
    pub fn size(&self) -> (usize, usize) {
        match self {
            FrameData::U8(p) => p.size(),
            FrameData::U16(p) => p.size(),
        }
    }
}

/// One camera frame.
#[derive(Clone, Debug)]
pub struct CameraFrame {
    pub data: FrameData,
    /// The device's own timestamp (ns, the camera's clock; monotonic per camera).
    pub device_timestamp_ns: u64,
    /// The device's frame id (GenICam block id; a counter for other devices).
    pub frame_id: u64,
    /// The host time the frame was received.
    pub received: Instant,
}

/// How the camera is triggered.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TriggerMode {
    /// One frame per [`Camera::trigger`] call.
    Software,
    /// One frame per edge on a trigger input line (e.g. `Line0`), from the projector.
    Hardware,
    /// The camera runs at its own rate.
    FreeRunning,
}

/// A camera that delivers frames.
pub trait Camera: Send {
    /// A human name for errors: vendor, model and id, or the FFmpeg device URL.
    fn name(&self) -> &str;
    /// The frame size (width, height).
    fn size(&self) -> (usize, usize);
    /// Start acquisition (after configuration).
    fn start(&mut self) -> Result<(), RigError>;
    /// Stop acquisition.
    fn stop(&mut self) -> Result<(), RigError>;
    /// Issue one software trigger (an error for a camera not in [`TriggerMode::Software`]).
    fn trigger(&mut self) -> Result<(), RigError>;
    /// The next frame, waiting at most `timeout` ([`RigError::Timeout`] after it).
    fn next_frame(&mut self, timeout: Duration) -> Result<CameraFrame, RigError>;
    /// Frames the device or its stream reported lost since start.
    fn lost_frames(&self) -> u64;
    /// Open the device again after [`RigError::Disconnected`] or [`RigError::Timeout`], with the
    /// same configuration, and start it (an error while the device is still away).
    fn reopen(&mut self) -> Result<(), RigError>;
}
