//! The sections of a rig file (`docs/rig-file.md`): which projector, camera and
//! synchronisation a live rig uses, and their settings. Each section is owned by the module that
//! implements it; [`crate::rigfile`] reads and validates the whole file.

use serde::{Deserialize, Serialize};

use crate::TriggerMode;

/// `[projector]`: what shows the patterns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProjectorConfig {
    /// `window` (a borderless fullscreen window on a display), `dlp` (a projector that cycles
    /// its stored sequence and triggers the camera; fringecast only receives frames) or
    /// `emulated` (the virtual rig, for tests).
    pub kind: ProjectorKind,
    /// The X display to open (default: `$DISPLAY`).
    #[serde(default)]
    pub display: Option<String>,
    /// The monitor the window covers: an index into the display's monitors (0 = first) or a
    /// monitor name (e.g. `HDMI-1`). Default: the last monitor (a projector is usually the
    /// second output).
    #[serde(default)]
    pub monitor: Option<MonitorChoice>,
    /// Display refreshes each pattern stays on screen (1 = one pattern per refresh).
    #[serde(default = "one")]
    pub refreshes_per_pattern: u32,
    /// Projector gamma to pre-compensate (the image sent is `255 · (v / 255)^(1/γ)`); `None`
    /// sends the patterns as they are.
    #[serde(default)]
    pub gamma: Option<f64>,
    /// The output range `[low, high]` the patterns are mapped into after the gamma (default
    /// `[0, 255]`): below full scale where the camera would clip the brightest samples.
    #[serde(default = "full_levels")]
    pub levels: [u8; 2],
}

fn full_levels() -> [u8; 2] {
    [0, 255]
}

/// How a monitor is chosen.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum MonitorChoice {
    Index(usize),
    Name(String),
}

/// The projector implementations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProjectorKind {
    Window,
    Dlp,
    Emulated,
}

/// `[camera]`: what captures the patterns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// `aravis` (GenICam: GigE Vision, USB3 Vision), `ffmpeg` (an FFmpeg input device: V4L2
    /// webcams, x11grab, …) or `emulated` (the virtual rig).
    pub kind: CameraKind,
    /// Aravis: the device id as `arv-tool-0.8` lists it (e.g. `Aravis-Fake-GV01`, or an IP
    /// address); default: the first camera found.
    #[serde(default)]
    pub id: Option<String>,
    /// FFmpeg: the input format (`v4l2`, `x11grab`, …).
    #[serde(default)]
    pub format: Option<String>,
    /// FFmpeg: the device URL (`/dev/video0`, `:99.0+0,0`, …).
    #[serde(default)]
    pub url: Option<String>,
    /// FFmpeg: input options (e.g. `video_size = "640x480"`, `framerate = "60"`).
    #[serde(default)]
    pub options: std::collections::BTreeMap<String, String>,
    /// GenICam pixel format: `Mono8`, `Mono12`, `Mono16`, `BayerRG8`, … (default `Mono8`).
    #[serde(default)]
    pub pixel_format: Option<String>,
    /// Exposure time in µs.
    #[serde(default)]
    pub exposure_us: Option<f64>,
    /// Analogue gain in dB.
    #[serde(default)]
    pub gain_db: Option<f64>,
    /// Region of interest `[x, y, width, height]` in sensor pixels.
    #[serde(default)]
    pub roi: Option<[u32; 4]>,
    /// How frames are triggered (default: `software`).
    #[serde(default = "software")]
    pub trigger: TriggerMode,
    /// The input line of a hardware trigger (GenICam `TriggerSource`, e.g. `Line0`).
    #[serde(default)]
    pub trigger_line: Option<String>,
    /// Buffers in the stream's pool (default 8).
    #[serde(default = "eight")]
    pub buffers: usize,
}

/// The camera implementations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraKind {
    Aravis,
    Ffmpeg,
    Emulated,
}

/// `[sync]`: how frames are paired with patterns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyncConfig {
    /// `software` (show, settle, trigger, receive), `hardware` (the projector triggers the
    /// camera; frames assigned by sequence with a marker) or `free_running` (camera faster than
    /// the projector; frames chosen by timestamp).
    pub mode: SyncMode,
    /// Time from "presented" to "the pattern is on the sensor" before triggering (software
    /// mode), in ms. `fringecast sync-test` measures it.
    #[serde(default = "settle")]
    pub settle_ms: f64,
    /// How long to wait for a frame before the camera counts as stalled, in ms.
    #[serde(default = "timeout")]
    pub timeout_ms: f64,
    /// The largest acceptable sequence quality value (the phase-shift consistency metric of
    /// `docs/synchronisation.md`); a sequence above it is dropped as showing a wrong pattern.
    #[serde(default = "quality_limit")]
    pub quality_limit: f64,
}

/// The synchronisation modes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SyncMode {
    Software,
    Hardware,
    FreeRunning,
}

fn one() -> u32 {
    1
}
fn eight() -> usize {
    8
}
fn software() -> TriggerMode {
    TriggerMode::Software
}
fn settle() -> f64 {
    30.0
}
fn timeout() -> f64 {
    2000.0
}
fn quality_limit() -> f64 {
    crate::sync::quality::DEFAULT_QUALITY_LIMIT
}
