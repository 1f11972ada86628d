//! The rig file (`docs/rig-file.md`): which calibration, pattern set, projector, camera and
//! synchronisation a live rig uses. TOML (`.toml`) or JSON (`.json`), chosen by extension.
//!
//! Paths in the file are relative to the file's folder. Unknown keys are refused, and every
//! error names the file, the key and what was expected.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use fringecast_core::{Calibration, FringeAxis, PatternGroup, PatternSet, PhaseShiftGroup};

use crate::config::{CameraKind, ProjectorKind};
use crate::emulated::{EmulatedTiming, Fault};
use crate::{CameraConfig, ProjectorConfig, RigError, SyncConfig, SyncMode, TriggerMode};

/// The largest rig file read.
const MAX_RIG_FILE_BYTES: u64 = 1 << 20;

/// Why [`read_bounded`] gave up.
enum Bounded {
    Io(std::io::Error),
    /// Not a regular file, or longer than the limit.
    Why(String),
}

/// The bytes of the regular file `path`, at most `max` of them: a device (`/dev/zero`), a FIFO
/// or a longer file is refused without reading more than `max + 1` bytes.
fn read_bounded(path: &Path, max: u64) -> Result<Vec<u8>, Bounded> {
    use std::io::Read;
    // (stat first: opening a FIFO for reading would block until a writer comes)
    if !std::fs::metadata(path).map_err(Bounded::Io)?.is_file() {
        return Err(Bounded::Why("not a regular file".into()));
    }
    let f = std::fs::File::open(path).map_err(Bounded::Io)?;
    let mut out = Vec::new();
    f.take(max + 1).read_to_end(&mut out).map_err(Bounded::Io)?;
    if out.len() as u64 > max {
        return Err(Bounded::Why(format!("more than {max} bytes")));
    }
    Ok(out)
}

/// The file as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigFileSpec {
    /// The calibration JSON (`rig.json`), relative to the rig file.
    pub calibration: PathBuf,
    /// A `patterns.json` as `fringecast patterns` writes it, relative to the rig file.
    #[serde(default)]
    pub patterns: Option<PathBuf>,
    /// Or: fringe periods in projector pixels, in capture order (default `[36, 380]`).
    #[serde(default)]
    pub periods: Option<Vec<f64>>,
    /// Phase steps per period (default 3).
    #[serde(default)]
    pub steps: Option<usize>,
    /// Fringe axis, `x` or `y` (default `x`).
    #[serde(default)]
    pub axis: Option<FringeAxis>,
    pub projector: ProjectorConfig,
    pub camera: CameraConfig,
    pub sync: SyncConfig,
    /// Settings of the emulated devices (`kind = "emulated"`).
    #[serde(default)]
    pub emulated: Option<EmulatedConfig>,
    /// Faults injected into a real camera, by delivered-frame index (tests of slip detection
    /// on hardware: `crate::inject`).
    #[serde(default)]
    pub inject: Vec<FaultSpec>,
}

/// `[emulated]`: the virtual rig behind emulated devices.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EmulatedConfig {
    /// The scene: `sphere`, `steps` or `bust`.
    #[serde(default = "sphere")]
    pub scene: String,
    /// Sensor noise σ (DN).
    #[serde(default = "one")]
    pub noise: f64,
    /// Projector refresh rate (Hz).
    #[serde(default = "refresh_hz")]
    pub refresh_hz: f64,
    /// Presented → visible: minimum and uniform jitter (ms).
    #[serde(default = "five")]
    pub latency_ms: f64,
    #[serde(default = "ten")]
    pub jitter_ms: f64,
    /// Trigger → exposure start (ms).
    #[serde(default = "trigger_delay")]
    pub trigger_delay_ms: f64,
    /// Exposure end → received: minimum and uniform jitter (ms).
    #[serde(default = "one")]
    pub transfer_ms: f64,
    #[serde(default = "one")]
    pub transfer_jitter_ms: f64,
    /// Free-running camera frame rate (Hz).
    #[serde(default = "camera_fps")]
    pub camera_fps: f64,
    /// Cycling (hardware-sync) projector pattern rate (Hz).
    #[serde(default = "pattern_hz")]
    pub pattern_hz: f64,
    /// Jitter seed.
    #[serde(default = "seed")]
    pub seed: u64,
    /// Injected faults: `{ at = EXPOSURE_INDEX, fault = "drop" | "miss_trigger" | "double" |
    /// "previous_pattern" }`.
    #[serde(default)]
    pub faults: Vec<FaultSpec>,
}

impl Default for EmulatedConfig {
    fn default() -> Self {
        Self {
            scene: sphere(),
            noise: one(),
            refresh_hz: refresh_hz(),
            latency_ms: five(),
            jitter_ms: ten(),
            trigger_delay_ms: trigger_delay(),
            transfer_ms: one(),
            transfer_jitter_ms: one(),
            camera_fps: camera_fps(),
            pattern_hz: pattern_hz(),
            seed: seed(),
            faults: Vec::new(),
        }
    }
}

/// One injected fault of the emulated camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultSpec {
    /// The exposure index (0 = the first exposure after the camera starts).
    pub at: u64,
    pub fault: FaultKind,
}

/// The fault kinds of [`FaultSpec`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    Drop,
    MissTrigger,
    Double,
    PreviousPattern,
}

impl From<FaultKind> for Fault {
    fn from(k: FaultKind) -> Self {
        match k {
            FaultKind::Drop => Fault::Drop,
            FaultKind::MissTrigger => Fault::MissTrigger,
            FaultKind::Double => Fault::Double,
            FaultKind::PreviousPattern => Fault::PreviousPattern,
        }
    }
}

fn sphere() -> String {
    "sphere".into()
}
fn one() -> f64 {
    1.0
}
fn five() -> f64 {
    5.0
}
fn ten() -> f64 {
    10.0
}
fn refresh_hz() -> f64 {
    500.0
}
fn trigger_delay() -> f64 {
    0.2
}
fn camera_fps() -> f64 {
    500.0
}
fn pattern_hz() -> f64 {
    200.0
}
fn seed() -> u64 {
    1
}

/// A loaded, validated rig file.
#[derive(Clone, Debug, PartialEq)]
pub struct RigFile {
    /// The rig file itself.
    pub path: PathBuf,
    /// The calibration file (resolved) and its contents.
    pub calibration_path: PathBuf,
    pub calibration: Calibration,
    /// The pattern set (without the hardware-sync marker).
    pub patterns: PatternSet,
    pub projector: ProjectorConfig,
    pub camera: CameraConfig,
    pub sync: SyncConfig,
    /// The `[emulated]` section, defaults filled in.
    pub emulated: EmulatedConfig,
    /// Faults injected into a real camera (`inject = [...]`).
    pub inject: Vec<FaultSpec>,
}

impl RigFile {
    /// Read and validate a rig file (`.toml` or `.json`).
    pub fn load(path: &Path) -> Result<Self, RigError> {
        let shown = path.display().to_string();
        let io = |source| RigError::Io {
            path: shown.clone(),
            source,
        };
        let bytes = read_bounded(path, MAX_RIG_FILE_BYTES).map_err(|e| match e {
            Bounded::Io(source) => io(source),
            Bounded::Why(why) => RigError::Config(format!("{shown}: {why}, expected a rig file")),
        })?;
        let text = String::from_utf8(bytes).map_err(|_| {
            RigError::Config(format!("{shown}: not UTF-8 text, expected a rig file"))
        })?;
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        let spec: RigFileSpec = match ext.as_deref() {
            Some("toml") => toml::from_str(&text)
                .map_err(|e| RigError::Config(format!("{shown}: {}", e.to_string().trim_end())))?,
            Some("json") => serde_json::from_str(&text)
                .map_err(|e| RigError::Config(format!("{shown}: {e}")))?,
            _ => {
                return Err(RigError::Config(format!(
                    "{shown}: expected a rig file ending in .toml or .json"
                )))
            }
        };
        let base = path.parent().unwrap_or_else(|| Path::new("."));
        Self::from_spec(spec, path, base)
    }

    /// Validate a parsed file; `base` resolves its relative paths, `path` names it in errors.
    pub fn from_spec(spec: RigFileSpec, path: &Path, base: &Path) -> Result<Self, RigError> {
        let shown = path.display().to_string();
        let bad = |key: &str, detail: String| RigError::Config(format!("{shown}: {key}: {detail}"));

        let calibration_path = base.join(&spec.calibration);
        if !calibration_path.is_file() {
            return Err(bad(
                "calibration",
                format!(
                    "{} does not exist (expected a calibration JSON such as the rig.json of \
                     `fringecast sim` or `fringecast calibrate`, relative to the rig file)",
                    calibration_path.display()
                ),
            ));
        }
        let calibration = fringecast_io::read_calibration(&calibration_path)
            .map_err(|e| bad("calibration", e.to_string()))?;
        let (pw, ph) = (calibration.projector.width, calibration.projector.height);

        let patterns = match &spec.patterns {
            Some(p) => {
                for (key, given) in [
                    ("periods", spec.periods.is_some()),
                    ("steps", spec.steps.is_some()),
                    ("axis", spec.axis.is_some()),
                ] {
                    if given {
                        return Err(bad(
                            key,
                            "given together with `patterns`: expected either a patterns.json \
                             or periods/steps/axis"
                                .into(),
                        ));
                    }
                }
                let file = base.join(p);
                let bytes = read_bounded(&file, MAX_RIG_FILE_BYTES).map_err(|e| {
                    let e = match e {
                        Bounded::Io(e) => e.to_string(),
                        Bounded::Why(why) => why,
                    };
                    bad(
                        "patterns",
                        format!(
                            "{}: {e} (expected the patterns.json of `fringecast patterns`)",
                            file.display()
                        ),
                    )
                })?;
                serde_json::from_slice::<PatternSet>(&bytes).map_err(|e| {
                    bad(
                        "patterns",
                        format!("{}: {e} (expected a pattern set)", file.display()),
                    )
                })?
            }
            None => {
                let periods = spec.periods.clone().unwrap_or_else(|| vec![36.0, 380.0]);
                if periods.is_empty() {
                    return Err(bad(
                        "periods",
                        "empty, expected at least one fringe period".into(),
                    ));
                }
                let steps = spec.steps.unwrap_or(3);
                if !(3..=64).contains(&steps) {
                    return Err(bad("steps", format!("{steps}, expected 3 to 64")));
                }
                let axis = spec.axis.unwrap_or(FringeAxis::X);
                PatternSet {
                    projector_width: pw,
                    projector_height: ph,
                    projector_pixels: Default::default(),
                    groups: periods
                        .iter()
                        .map(|&t| PatternGroup::PhaseShift(PhaseShiftGroup::new(axis, t, steps)))
                        .collect(),
                }
            }
        };
        patterns.validate().map_err(|e| {
            bad(
                if spec.patterns.is_some() {
                    "patterns"
                } else {
                    "periods"
                },
                format!("invalid pattern set: {e}"),
            )
        })?;
        if (patterns.projector_width, patterns.projector_height) != (pw, ph) {
            return Err(bad(
                "patterns",
                format!(
                    "the pattern set is {}×{}, expected the calibration's projector size {pw}×{ph}",
                    patterns.projector_width, patterns.projector_height
                ),
            ));
        }

        // [sync]
        let s = &spec.sync;
        if !(s.settle_ms.is_finite() && (0.0..=10_000.0).contains(&s.settle_ms)) {
            return Err(bad(
                "sync.settle_ms",
                format!("{}, expected 0 to 10000 (ms)", s.settle_ms),
            ));
        }
        if !(s.timeout_ms.is_finite() && (1.0..=600_000.0).contains(&s.timeout_ms)) {
            return Err(bad(
                "sync.timeout_ms",
                format!("{}, expected 1 to 600000 (ms)", s.timeout_ms),
            ));
        }
        if !(s.quality_limit.is_finite() && s.quality_limit > 0.0 && s.quality_limit <= 10.0) {
            return Err(bad(
                "sync.quality_limit",
                format!("{}, expected above 0 and at most 10", s.quality_limit),
            ));
        }
        let want = match s.mode {
            SyncMode::Software => TriggerMode::Software,
            SyncMode::Hardware => TriggerMode::Hardware,
            SyncMode::FreeRunning => TriggerMode::FreeRunning,
        };
        if spec.camera.trigger != want {
            return Err(bad(
                "camera.trigger",
                format!(
                    "{} with sync.mode = {}, expected camera.trigger = {}",
                    trigger_name(spec.camera.trigger),
                    mode_name(s.mode),
                    trigger_name(want)
                ),
            ));
        }
        if s.mode == SyncMode::Hardware {
            crate::sync::marker_sequence(&patterns).map_err(|e| bad("patterns", e.to_string()))?;
            if spec.projector.kind == ProjectorKind::Window {
                return Err(bad(
                    "projector.kind",
                    "window with sync.mode = hardware, expected dlp (a projector that cycles \
                     its stored sequence and triggers the camera) or emulated"
                        .into(),
                ));
            }
        } else if spec.projector.kind == ProjectorKind::Dlp {
            return Err(bad(
                "sync.mode",
                format!(
                    "{} with projector.kind = dlp, expected hardware (a DLP cycles its own \
                     sequence)",
                    mode_name(s.mode)
                ),
            ));
        }
        // [projector], [camera]
        if spec.projector.refreshes_per_pattern == 0 {
            return Err(bad(
                "projector.refreshes_per_pattern",
                "0, expected at least 1".into(),
            ));
        }
        if let Some(g) = spec.projector.gamma {
            if !(g.is_finite() && (0.2..=5.0).contains(&g)) {
                return Err(bad("projector.gamma", format!("{g}, expected 0.2 to 5")));
            }
        }
        let [lo, hi] = spec.projector.levels;
        if lo >= hi {
            return Err(bad(
                "projector.levels",
                format!("[{lo}, {hi}], expected [low, high] with low < high"),
            ));
        }
        let c = &spec.camera;
        if let Some(e) = c.exposure_us {
            if !(e.is_finite() && e > 0.0 && e <= 10_000_000.0) {
                return Err(bad(
                    "camera.exposure_us",
                    format!("{e}, expected above 0 and at most 10000000 (µs)"),
                ));
            }
        }
        if c.buffers == 0 || c.buffers > 1024 {
            return Err(bad(
                "camera.buffers",
                format!("{}, expected 1 to 1024", c.buffers),
            ));
        }
        match c.kind {
            CameraKind::Ffmpeg if c.url.is_none() => {
                return Err(bad(
                    "camera.url",
                    "missing, expected the FFmpeg device URL (e.g. /dev/video0) for kind = \
                     ffmpeg"
                        .into(),
                ))
            }
            _ => {}
        }
        let proj_emulated = spec.projector.kind == ProjectorKind::Emulated;
        let cam_emulated = c.kind == CameraKind::Emulated;
        if proj_emulated != cam_emulated {
            return Err(bad(
                if cam_emulated {
                    "projector.kind"
                } else {
                    "camera.kind"
                },
                "an emulated camera sees only an emulated projector: expected both \
                 projector.kind and camera.kind = emulated, or neither"
                    .into(),
            ));
        }
        if spec.emulated.is_some() && !cam_emulated {
            return Err(bad(
                "emulated",
                "an [emulated] section without emulated devices, expected projector.kind and \
                 camera.kind = emulated"
                    .into(),
            ));
        }
        let emulated = spec.emulated.clone().unwrap_or_default();
        if cam_emulated && !spec.inject.is_empty() {
            return Err(bad(
                "inject",
                "given with emulated devices, expected [emulated] faults for those".into(),
            ));
        }
        if cam_emulated {
            emulated_timing(&emulated, c).map_err(|(k, d)| bad(&format!("emulated.{k}"), d))?;
            fringecast_sim::SceneKind::parse(&emulated.scene)
                .map_err(|e| bad("emulated.scene", e.to_string()))?;
            if !(emulated.noise.is_finite() && (0.0..=100.0).contains(&emulated.noise)) {
                return Err(bad(
                    "emulated.noise",
                    format!("{}, expected 0 to 100 (DN)", emulated.noise),
                ));
            }
        }
        Ok(Self {
            path: path.to_path_buf(),
            calibration_path,
            calibration,
            patterns,
            projector: spec.projector,
            camera: spec.camera,
            sync: spec.sync,
            emulated,
            inject: spec.inject,
        })
    }

    /// The emulated devices' timing from the `[emulated]` and `[camera]` sections.
    pub fn emulated_timing(&self) -> EmulatedTiming {
        emulated_timing(&self.emulated, &self.camera).unwrap_or_default()
    }

    /// The faults of the `[emulated]` section, by exposure index.
    pub fn emulated_faults(&self) -> BTreeMap<u64, Fault> {
        self.emulated
            .faults
            .iter()
            .map(|f| (f.at, f.fault.into()))
            .collect()
    }
}

fn trigger_name(t: TriggerMode) -> &'static str {
    match t {
        TriggerMode::Software => "software",
        TriggerMode::Hardware => "hardware",
        TriggerMode::FreeRunning => "free_running",
    }
}

fn mode_name(m: SyncMode) -> &'static str {
    match m {
        SyncMode::Software => "software",
        SyncMode::Hardware => "hardware",
        SyncMode::FreeRunning => "free_running",
    }
}

fn emulated_timing(
    e: &EmulatedConfig,
    c: &CameraConfig,
) -> Result<EmulatedTiming, (&'static str, String)> {
    let ms = |key: &'static str, v: f64| {
        if v.is_finite() && (0.0..=10_000.0).contains(&v) {
            Ok(Duration::from_secs_f64(v / 1e3))
        } else {
            Err((key, format!("{v}, expected 0 to 10000 (ms)")))
        }
    };
    let hz = |key: &'static str, v: f64| {
        if v.is_finite() && (0.1..=100_000.0).contains(&v) {
            Ok(Duration::from_secs_f64(1.0 / v))
        } else {
            Err((key, format!("{v}, expected 0.1 to 100000 (Hz)")))
        }
    };
    Ok(EmulatedTiming {
        refresh: hz("refresh_hz", e.refresh_hz)?,
        latency: ms("latency_ms", e.latency_ms)?,
        jitter: ms("jitter_ms", e.jitter_ms)?,
        exposure: Duration::from_secs_f64(c.exposure_us.unwrap_or(1000.0) / 1e6),
        trigger_delay: ms("trigger_delay_ms", e.trigger_delay_ms)?,
        transfer: ms("transfer_ms", e.transfer_ms)?,
        transfer_jitter: ms("transfer_jitter_ms", e.transfer_jitter_ms)?,
        camera_period: hz("camera_fps", e.camera_fps)?,
        pattern_period: hz("pattern_hz", e.pattern_hz)?,
        buffers: c.buffers,
        seed: e.seed,
    })
}
