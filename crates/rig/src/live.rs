//! A live rig: a projector, a camera and a [`Sequencer`], delivering one pattern sequence per
//! call and surviving camera stalls.
//!
//! [`LiveRig::next_sequence`] returns [`SequenceOutcome::Good`] (the images are in the output
//! buffer), [`SequenceOutcome::Dropped`] (a slip or a failed quality check: counted, no
//! images) or [`SequenceOutcome::Stalled`] (the camera timed out or went away). After a stall
//! the next calls reopen the camera, waiting 0, 50, 100, … ms (at most 2 s) between failed
//! attempts, so a caller simply keeps calling.

use std::time::{Duration, Instant};

use crate::config::{CameraKind, ProjectorKind};
use crate::emulated::{EmulatedProbe, EmulatedRig};
use crate::sync::{marker_sequence, Sequencer, SyncOptions, SyncReport, SyncStats};
use crate::{Camera, FrameData, Projector, RigError, RigFile, SyncMode, TriggerMode};

/// Builds a real projector from a rig file.
pub type ProjectorFactory = fn(&RigFile) -> Result<Box<dyn Projector>, RigError>;
/// Builds (opens, configures, does not start) a real camera from a rig file.
pub type CameraFactory = fn(&RigFile) -> Result<Box<dyn Camera>, RigError>;

/// The real device implementations, by kind. [`LiveRig::open`] uses
/// [`DeviceHooks::builtin`]; a kind without a hook is refused with a clear message.
#[derive(Clone, Copy, Debug, Default)]
pub struct DeviceHooks {
    pub window: Option<ProjectorFactory>,
    pub dlp: Option<ProjectorFactory>,
    pub aravis: Option<CameraFactory>,
    pub ffmpeg: Option<CameraFactory>,
}

impl DeviceHooks {
    /// The implementations built into this crate: the projector window
    /// ([`crate::WindowProjector`]), a DLP that cycles its stored sequence ([`DlpProjector`]),
    /// GenICam cameras ([`crate::AravisCamera`]) and FFmpeg input devices
    /// ([`crate::FfmpegCamera`]).
    pub fn builtin() -> Self {
        Self {
            window: Some(|rig| {
                Ok(Box::new(crate::WindowProjector::open(
                    &rig.projector,
                    &rig.patterns,
                )?))
            }),
            dlp: Some(|rig| Ok(Box::new(DlpProjector::new(rig)?))),
            aravis: Some(|rig| Ok(Box::new(crate::AravisCamera::open(&rig.camera)?))),
            ffmpeg: Some(|rig| Ok(Box::new(crate::FfmpegCamera::open(&rig.camera)?))),
        }
    }
}

/// `[projector] kind = "dlp"`: a projector that cycles its stored sequence (the black marker,
/// then the pattern set: [`marker_sequence`]) and triggers the camera itself. fringecast shows
/// nothing on it; [`Projector::show`] only reports the time, and the hardware sequencer assigns
/// frames by the marker.
#[derive(Debug)]
pub struct DlpProjector {
    size: (usize, usize),
    count: usize,
    presents: u64,
}

impl DlpProjector {
    /// The stored sequence of a rig file (hardware sync: marker + patterns).
    pub fn new(rig: &RigFile) -> Result<Self, RigError> {
        let seq = marker_sequence(&rig.patterns)?;
        Ok(Self {
            size: (seq.projector_width, seq.projector_height),
            count: seq.image_count(),
            presents: 0,
        })
    }
}

impl Projector for DlpProjector {
    fn size(&self) -> (usize, usize) {
        self.size
    }
    fn pattern_count(&self) -> usize {
        self.count
    }
    fn show(&mut self, what: crate::Still) -> Result<crate::Presented, RigError> {
        self.presents += 1;
        Ok(crate::Presented {
            pattern: match what {
                crate::Still::Pattern(k) => Some(k),
                _ => None,
            },
            at: Instant::now(),
            from_vsync: false,
            present_id: self.presents,
        })
    }
    fn refresh_period(&self) -> Duration {
        // the projector's own cycle; only the marker places frames
        Duration::from_millis(1)
    }
}

/// The result of one [`LiveRig::next_sequence`] call.
#[derive(Debug)]
pub enum SequenceOutcome {
    /// The images are good; they are in the output buffer.
    Good(SyncReport),
    /// The sequence failed a check (the reason); the output buffer is empty.
    Dropped(SyncReport, String),
    /// The camera timed out or disconnected; later calls reopen it.
    Stalled(RigError),
}

#[derive(Debug)]
struct Reopen {
    pending: bool,
    next_try: Instant,
    backoff: Duration,
}

const BACKOFF_START: Duration = Duration::from_millis(50);
const BACKOFF_MAX: Duration = Duration::from_secs(2);

/// A projector, a camera and their sequencer.
pub struct LiveRig {
    pub projector: Box<dyn Projector>,
    pub camera: Box<dyn Camera>,
    pub sequencer: Sequencer,
    probe: Option<EmulatedProbe>,
    reopen: Reopen,
}

impl std::fmt::Debug for LiveRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (w, h) = self.projector.size();
        f.debug_struct("LiveRig")
            .field(
                "projector",
                &format_args!("{w}×{h}, {} patterns", self.projector.pattern_count()),
            )
            .field("camera", &self.camera.name())
            .field("sequencer", &self.sequencer)
            .field("reopen", &self.reopen)
            .finish()
    }
}

impl LiveRig {
    /// Put devices together and start the camera.
    pub fn new(
        projector: Box<dyn Projector>,
        mut camera: Box<dyn Camera>,
        sequencer: Sequencer,
    ) -> Result<Self, RigError> {
        camera.start()?;
        Ok(Self {
            projector,
            camera,
            sequencer,
            probe: None,
            reopen: Reopen {
                pending: false,
                next_try: Instant::now(),
                backoff: Duration::ZERO,
            },
        })
    }

    /// Open the rig a rig file names, with the built-in device implementations.
    pub fn open(rig: &RigFile) -> Result<Self, RigError> {
        Self::open_with(rig, &DeviceHooks::builtin())
    }

    /// Open the rig a rig file names: emulated devices are built here, real ones through
    /// `hooks`.
    pub fn open_with(rig: &RigFile, hooks: &DeviceHooks) -> Result<Self, RigError> {
        let mut opts = SyncOptions::from_config(&rig.sync, &rig.camera);
        if rig.camera.kind == CameraKind::Emulated {
            opts.exposure = rig.emulated_timing().exposure;
        }
        let sequencer = Sequencer::new(&rig.patterns, opts)?;
        let missing = |what: &str| {
            RigError::Config(format!(
                "{}: {what} is not available in this build (expected one of the emulated \
                 devices, or a build with the {what} implementation registered)",
                rig.path.display()
            ))
        };
        if rig.camera.kind == CameraKind::Emulated {
            let sequence = match rig.sync.mode {
                SyncMode::Hardware => marker_sequence(&rig.patterns)?,
                _ => rig.patterns.clone(),
            };
            let scene = fringecast_sim::SceneKind::parse(&rig.emulated.scene).map_err(|e| {
                RigError::Config(format!("{}: emulated.scene: {e}", rig.path.display()))
            })?;
            let render = fringecast_sim::RenderOptions {
                noise: rig.emulated.noise,
                seed: rig.emulated.seed,
                ..Default::default()
            };
            let e = EmulatedRig::new(
                &rig.calibration,
                &sequence,
                scene,
                render,
                rig.emulated_timing(),
                rig.camera.trigger,
                rig.emulated_faults(),
            )?;
            let mut live = Self::new(Box::new(e.projector), Box::new(e.camera), sequencer)?;
            live.probe = Some(e.probe);
            return Ok(live);
        }
        let projector = match rig.projector.kind {
            ProjectorKind::Window => hooks
                .window
                .ok_or_else(|| missing("the projector window"))?,
            ProjectorKind::Dlp => hooks.dlp.ok_or_else(|| missing("the DLP projector"))?,
            ProjectorKind::Emulated => unreachable_emulated()?,
        }(rig)?;
        let camera = match rig.camera.kind {
            CameraKind::Aravis => hooks.aravis.ok_or_else(|| missing("the Aravis camera"))?,
            CameraKind::Ffmpeg => hooks.ffmpeg.ok_or_else(|| missing("the FFmpeg camera"))?,
            CameraKind::Emulated => unreachable_emulated()?,
        }(rig)?;
        let camera: Box<dyn Camera> = if rig.inject.is_empty() {
            camera
        } else {
            let faults = rig.inject.iter().map(|f| (f.at, f.fault.into())).collect();
            Box::new(crate::inject::FaultyCamera::new(
                camera,
                faults,
                rig.camera.trigger == TriggerMode::Software,
            ))
        };
        if rig.camera.trigger == TriggerMode::Hardware && rig.sync.mode != SyncMode::Hardware {
            return Err(RigError::Config(format!(
                "{}: camera.trigger = hardware needs sync.mode = hardware",
                rig.path.display()
            )));
        }
        Self::new(projector, camera, sequencer)
    }

    /// Attach the probe of emulated devices (what [`LiveRig::open`] does for an emulated rig).
    pub fn with_probe(mut self, probe: EmulatedProbe) -> Self {
        self.probe = Some(probe);
        self
    }

    /// The emulation's probe, for an emulated rig.
    pub fn probe(&self) -> Option<&EmulatedProbe> {
        self.probe.as_ref()
    }

    pub fn stats(&self) -> &SyncStats {
        self.sequencer.stats()
    }

    /// Run one sequence into `out` (see [`SequenceOutcome`]). `Err` only for errors a retry
    /// cannot fix (configuration, display).
    pub fn next_sequence(&mut self, out: &mut Vec<FrameData>) -> Result<SequenceOutcome, RigError> {
        if self.reopen.pending {
            let now = Instant::now();
            if self.reopen.next_try > now {
                std::thread::sleep(self.reopen.next_try - now);
            }
            match self.camera.reopen() {
                Ok(()) => {
                    tracing::info!("{}: reopened", self.camera.name());
                    self.reopen.pending = false;
                    self.reopen.backoff = Duration::ZERO;
                    self.sequencer.reset();
                    self.sequencer.stats_mut().reopens += 1;
                }
                Err(e) => {
                    self.reopen.backoff =
                        (self.reopen.backoff * 2).clamp(BACKOFF_START, BACKOFF_MAX);
                    self.reopen.next_try = Instant::now() + self.reopen.backoff;
                    self.sequencer.stats_mut().stalls += 1;
                    out.clear();
                    return Ok(SequenceOutcome::Stalled(e));
                }
            }
        }
        match self
            .sequencer
            .run(self.projector.as_mut(), self.camera.as_mut(), out)
        {
            Ok(rep) => Ok(match &rep.verdict {
                crate::Verdict::Good => SequenceOutcome::Good(rep),
                crate::Verdict::Slip(w) | crate::Verdict::Quality(w) => {
                    let w = w.clone();
                    SequenceOutcome::Dropped(rep, w)
                }
            }),
            Err(
                e @ (RigError::Timeout { .. }
                | RigError::Disconnected { .. }
                | RigError::Unexpected { .. }),
            ) => {
                tracing::warn!("{e}; reopening the camera");
                self.sequencer.stats_mut().stalls += 1;
                self.reopen.pending = true;
                self.reopen.next_try = Instant::now();
                out.clear();
                Ok(SequenceOutcome::Stalled(e))
            }
            Err(e) => Err(e),
        }
    }
}

fn unreachable_emulated<T>() -> Result<T, RigError> {
    Err(RigError::Config(
        "an emulated projector needs an emulated camera (the rig file check refuses this)".into(),
    ))
}
