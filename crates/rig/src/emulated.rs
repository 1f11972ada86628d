//! Emulated devices over the virtual rig (`fringecast-sim`), for tests and `kind = "emulated"`
//! rig files.
//!
//! [`EmulatedRig::new`] renders the camera image of every projector image once (the pattern
//! sequence plus full white and full black, for a static scene) and returns an
//! [`EmulatedProjector`] and an [`EmulatedCamera`] that share a timeline through
//! `Arc<Mutex<…>>`: the projector records what became visible when, and the camera returns the
//! pre-rendered image of what was lit at the middle of each exposure. Time is the real clock
//! (`Instant`, `thread::sleep`), with delays of a few milliseconds.
//!
//! Timing model ([`EmulatedTiming`]):
//!
//! * the projector presents on its refresh clock (`show` sleeps to the next refresh tick and
//!   reports that tick as `Presented::at`); the image becomes visible `latency + U(0, jitter)`
//!   later;
//! * a software-triggered camera exposes from `trigger + trigger_delay` for `exposure`; a
//!   free-running one every `camera_period` from `start`; a hardware-triggered one at every
//!   pattern slot of a cycling projector (`t0 + j · pattern_period + trigger_delay`);
//! * a frame is received `transfer + U(0, transfer_jitter)` after its exposure ends; its device
//!   timestamp is its exposure start on the camera's own clock (an arbitrary offset from the
//!   host clock).
//!
//! Frames that are due but not read stay queued (at most `buffers` of them; older ones are lost
//! and counted, as a GenICam stream does when its buffer pool runs dry).
//!
//! Faults ([`Fault`]) are scheduled by exposure index (0 = the first exposure after `start`)
//! and logged ([`EmulatedProbe::applied_faults`]) with the frame id and device timestamp they
//! hit, so that tests can tell which sequences they touched.

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use fringecast_core::{Calibration, PatternGroup, PatternSet, Plane};
use fringecast_sim::render::Renderer;
use fringecast_sim::{RenderOptions, SceneKind};

use crate::{Camera, CameraFrame, FrameData, Presented, Projector, RigError, Still, TriggerMode};

/// Timing of the emulated projector and camera.
#[derive(Clone, Debug, PartialEq)]
pub struct EmulatedTiming {
    /// Projector refresh period.
    pub refresh: Duration,
    /// Minimum time from "presented" to "visible on the scene".
    pub latency: Duration,
    /// Extra latency, uniform in `[0, jitter]`, drawn per present.
    pub jitter: Duration,
    /// Camera exposure time.
    pub exposure: Duration,
    /// Time from a trigger (software call or projector trigger output) to exposure start.
    pub trigger_delay: Duration,
    /// Minimum time from exposure end to the frame's reception.
    pub transfer: Duration,
    /// Extra transfer time, uniform in `[0, transfer_jitter]`, per frame.
    pub transfer_jitter: Duration,
    /// Free-running camera: the frame period.
    pub camera_period: Duration,
    /// Cycling (DLP) projector: how long each pattern of the stored sequence is shown.
    pub pattern_period: Duration,
    /// Frames the camera queues before it loses the oldest.
    pub buffers: usize,
    /// Seed of the jitter draws.
    pub seed: u64,
}

impl Default for EmulatedTiming {
    fn default() -> Self {
        let ms = Duration::from_millis;
        Self {
            refresh: ms(2),
            latency: ms(5),
            jitter: ms(10),
            exposure: ms(1),
            trigger_delay: Duration::from_micros(200),
            transfer: ms(1),
            transfer_jitter: ms(1),
            camera_period: ms(2),
            pattern_period: ms(5),
            buffers: 16,
            seed: 1,
        }
    }
}

/// A fault injected at one exposure of the emulated camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// The frame is lost in the stream: its frame id is skipped and
    /// [`Camera::lost_frames`] counts it (what a GenICam stream reports).
    Drop,
    /// The trigger is missed silently: no frame, no frame id, nothing counted (a DLP trigger
    /// pulse the camera did not see). Only the sequence layout can find it.
    MissTrigger,
    /// An extra frame: a second exposure right after this one (a bouncing trigger line).
    Double,
    /// The frame shows the pattern that was lit before the one lit at its exposure (a
    /// latency longer than the settle delay).
    PreviousPattern,
}

/// A fault as it was applied.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AppliedFault {
    pub fault: Fault,
    /// The exposure index it was scheduled at.
    pub exposure: u64,
    /// The frame id of the frame it hit (the skipped id for [`Fault::Drop`], the extra frame's
    /// id for [`Fault::Double`]; `None` for [`Fault::MissTrigger`]).
    pub frame_id: Option<u64>,
    /// The device timestamp of the exposure (ns, camera clock).
    pub device_timestamp_ns: u64,
}

/// What the projector shows: an index into the image bank.
type BankIndex = usize;

#[derive(Debug)]
struct Cycle {
    t0: Instant,
    period: Duration,
    len: usize,
}

#[derive(Debug, Default)]
struct Timeline {
    /// `(visible from, bank index)`, in time order.
    entries: VecDeque<(Instant, BankIndex)>,
    /// A cycling projector's stored sequence, once started.
    cycle: Option<Cycle>,
    /// Every present, for tests: `(presented at, what)`.
    shown: Vec<(Instant, Still)>,
    applied: Vec<AppliedFault>,
}

struct Shared {
    timeline: Mutex<Timeline>,
    bank: Vec<Plane<u8>>,
    white: BankIndex,
    black: BankIndex,
    /// Images of the loaded sequence (the bank's first `count`).
    count: usize,
    timing: EmulatedTiming,
}

impl std::fmt::Debug for Shared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shared")
            .field("images", &self.bank.len())
            .field("patterns", &self.count)
            .field("timing", &self.timing)
            .finish_non_exhaustive()
    }
}

/// Presents kept in the probe's log.
const SHOWN_LOG: usize = 4096;

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Timeline> {
        // a panic while holding the lock leaves a consistent timeline: keep going
        self.timeline
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// What is lit at `t`, and what was lit before it.
    fn lit_at(&self, t: Instant) -> (BankIndex, BankIndex) {
        let tl = self.lock();
        if let Some(c) = &tl.cycle {
            if t < c.t0 {
                return (self.black, self.black);
            }
            let p = c.period.as_nanos().max(1);
            let j = ((t - c.t0).as_nanos() / p) as u64;
            let visible = c.t0 + c.period * j as u32 + latency_draw(&self.timing, j);
            let slot = if t >= visible { j } else { j.saturating_sub(1) };
            let cur = (slot % c.len as u64) as usize;
            let prev = ((slot + c.len as u64 - 1) % c.len as u64) as usize;
            return (cur, prev);
        }
        let mut cur = self.black;
        let mut prev = self.black;
        for &(from, what) in &tl.entries {
            if from > t {
                break;
            }
            if what != cur {
                prev = cur;
                cur = what;
            }
        }
        (cur, prev)
    }
}

/// A deterministic uniform draw in `[0, 1)` for stream `s`, index `i`.
fn unit(seed: u64, s: u64, i: u64) -> f64 {
    let mut z =
        seed ^ s.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ i.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64
}

fn latency_draw(t: &EmulatedTiming, i: u64) -> Duration {
    t.latency + t.jitter.mul_f64(unit(t.seed, 1, i))
}

fn transfer_draw(t: &EmulatedTiming, i: u64) -> Duration {
    t.transfer + t.transfer_jitter.mul_f64(unit(t.seed, 2, i))
}

fn sleep_until(t: Instant) {
    let now = Instant::now();
    if t > now {
        std::thread::sleep(t - now);
    }
}

/// A handle on the emulation for tests: what was shown, which faults were applied.
#[derive(Clone, Debug)]
pub struct EmulatedProbe {
    shared: Arc<Shared>,
}

impl EmulatedProbe {
    /// The faults applied so far, in order.
    pub fn applied_faults(&self) -> Vec<AppliedFault> {
        self.shared.lock().applied.clone()
    }

    /// The presents so far (the last 4096 of a cycling projector's first ones): `(presented
    /// at, what)`.
    pub fn shown(&self) -> Vec<(Instant, Still)> {
        self.shared.lock().shown.clone()
    }

    /// The pre-rendered camera image of projector image `k` of the loaded sequence.
    pub fn image(&self, k: usize) -> Option<&Plane<u8>> {
        (k < self.shared.count).then(|| &self.shared.bank[k])
    }

    /// The pre-rendered camera images of full white and full black.
    pub fn white_black(&self) -> (&Plane<u8>, &Plane<u8>) {
        (
            &self.shared.bank[self.shared.white],
            &self.shared.bank[self.shared.black],
        )
    }
}

/// The emulated rig: build it, then take its devices.
#[derive(Debug)]
pub struct EmulatedRig {
    pub projector: EmulatedProjector,
    pub camera: EmulatedCamera,
    pub probe: EmulatedProbe,
}

impl EmulatedRig {
    /// Render the camera image of every image of `sequence` (what the projector holds: the
    /// pattern set, or [`crate::sync::marker_sequence`] of it for hardware sync) for `scene` at
    /// time 0, and build the devices. `cycling` makes a DLP-like projector that cycles the
    /// sequence every `timing.pattern_period` once shown, and `trigger` is the camera's mode.
    pub fn new(
        calib: &Calibration,
        sequence: &PatternSet,
        scene: SceneKind,
        render: RenderOptions,
        timing: EmulatedTiming,
        trigger: TriggerMode,
        faults: BTreeMap<u64, Fault>,
    ) -> Result<Self, RigError> {
        let sim = |e: fringecast_sim::SimError| RigError::Config(format!("emulated rig: {e}"));
        for (what, d) in [
            ("refresh", timing.refresh),
            ("camera_period", timing.camera_period),
            ("pattern_period", timing.pattern_period),
            ("exposure", timing.exposure),
        ] {
            if d.is_zero() {
                return Err(RigError::Config(format!(
                    "emulated rig: {what} is 0, expected a positive duration"
                )));
            }
        }
        let mut groups = sequence.groups.clone();
        let (w0, b0) = sequence.reference_offsets();
        let n = sequence.image_count();
        let mut extra = n;
        let white = w0.unwrap_or_else(|| {
            groups.push(PatternGroup::White);
            extra += 1;
            extra - 1
        });
        let black = b0.unwrap_or_else(|| {
            groups.push(PatternGroup::Black);
            extra += 1;
            extra - 1
        });
        let all = PatternSet {
            projector_width: sequence.projector_width,
            projector_height: sequence.projector_height,
            projector_pixels: Default::default(),
            groups,
        };
        let renderer = Renderer::new(calib, &all, render).map_err(sim)?;
        let bank = renderer.render(&scene.build(0.0), 0).images;
        let shared = Arc::new(Shared {
            timeline: Mutex::new(Timeline::default()),
            bank,
            white,
            black,
            count: n,
            timing: timing.clone(),
        });
        let epoch = Instant::now();
        let projector = EmulatedProjector {
            shared: shared.clone(),
            size: (sequence.projector_width, sequence.projector_height),
            count: n,
            epoch,
            presents: 0,
            cycling: matches!(trigger, TriggerMode::Hardware),
        };
        let camera = EmulatedCamera {
            shared: shared.clone(),
            name: format!("emulated camera ({} scene)", scene.name()),
            size: (calib.camera.width, calib.camera.height),
            mode: trigger,
            faults,
            clock_base: epoch,
            st: CamState::default(),
        };
        Ok(Self {
            projector,
            camera,
            probe: EmulatedProbe { shared },
        })
    }
}

/// The emulated projector: presents on a refresh clock and records what is visible when. In
/// cycling mode (a DLP with hardware trigger) the first `show` starts the stored sequence,
/// which then repeats every `pattern_period · len` on its own; later shows only report the
/// current slot.
#[derive(Debug)]
pub struct EmulatedProjector {
    shared: Arc<Shared>,
    size: (usize, usize),
    count: usize,
    epoch: Instant,
    presents: u64,
    cycling: bool,
}

impl Projector for EmulatedProjector {
    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn pattern_count(&self) -> usize {
        self.count
    }

    fn show(&mut self, what: Still) -> Result<Presented, RigError> {
        let idx = match what {
            Still::White => self.shared.white,
            Still::Black => self.shared.black,
            Still::Pattern(k) if k < self.count => k,
            Still::Pattern(k) => {
                return Err(RigError::Display(format!(
                    "emulated projector: pattern {k} asked, the sequence has {} (0 to {})",
                    self.count,
                    self.count.saturating_sub(1)
                )))
            }
        };
        let t = &self.shared.timing;
        let refresh = t.refresh;
        let now = Instant::now();
        let m = ((now - self.epoch).as_nanos() / refresh.as_nanos().max(1)) as u64 + 1;
        let tick = self.epoch + refresh * m as u32;
        if self.cycling {
            let mut tl = self.shared.lock();
            let len = self.count.max(1);
            let c = tl.cycle.get_or_insert(Cycle {
                t0: tick,
                period: t.pattern_period,
                len,
            });
            let t0 = c.t0;
            let j = now.saturating_duration_since(t0).as_nanos() / t.pattern_period.as_nanos();
            let at = t0 + t.pattern_period * j as u32;
            if tl.shown.len() < SHOWN_LOG {
                tl.shown.push((at, what));
            }
            drop(tl);
            sleep_until(at);
            self.presents += 1;
            return Ok(Presented {
                pattern: Some((j as usize) % len),
                at,
                from_vsync: true,
                present_id: self.presents,
            });
        }
        sleep_until(tick);
        self.presents += 1;
        let visible = tick + latency_draw(t, self.presents);
        {
            let mut tl = self.shared.lock();
            tl.entries.push_back((visible, idx));
            if tl.shown.len() == SHOWN_LOG {
                tl.shown.remove(0);
            }
            tl.shown.push((tick, what));
            // keep two seconds of history (and at least the last two entries)
            while tl.entries.len() > 2 && tl.entries[1].0 + Duration::from_secs(2) < tick {
                tl.entries.pop_front();
            }
        }
        Ok(Presented {
            pattern: match what {
                Still::Pattern(k) => Some(k),
                _ => None,
            },
            at: tick,
            from_vsync: true,
            present_id: m,
        })
    }

    fn refresh_period(&self) -> Duration {
        self.shared.timing.refresh
    }
}

#[derive(Debug, Default)]
struct CamState {
    started: bool,
    start_at: Option<Instant>,
    /// Software triggers not yet turned into frames.
    triggers: VecDeque<Instant>,
    /// The next free-running frame / hardware slot index.
    next_slot: u64,
    /// Exposures made so far (the fault schedule's index).
    exposures: u64,
    frame_id: u64,
    lost: u64,
    /// The extra frame of a [`Fault::Double`]: exposure start, due time.
    extra: Option<(Instant, Instant, u64)>,
}

/// The emulated camera (mono 8-bit).
#[derive(Debug)]
pub struct EmulatedCamera {
    shared: Arc<Shared>,
    name: String,
    size: (usize, usize),
    mode: TriggerMode,
    faults: BTreeMap<u64, Fault>,
    clock_base: Instant,
    st: CamState,
}

/// Device clock: exposure start in ns since the camera's base, plus an arbitrary offset so that
/// device and host times cannot be mixed up by accident.
const DEVICE_CLOCK_OFFSET_NS: u64 = 1_000_000_000_000;

impl EmulatedCamera {
    fn device_ts(&self, t: Instant) -> u64 {
        DEVICE_CLOCK_OFFSET_NS + t.saturating_duration_since(self.clock_base).as_nanos() as u64
    }

    /// The next exposure start (without consuming it), or `None` when none can come.
    fn next_start(&self) -> Option<Instant> {
        let t = &self.shared.timing;
        match self.mode {
            TriggerMode::Software => self.st.triggers.front().map(|&at| at + t.trigger_delay),
            TriggerMode::FreeRunning => self
                .st
                .start_at
                .map(|s| s + t.camera_period * self.st.next_slot as u32),
            TriggerMode::Hardware => {
                let tl = self.shared.lock();
                tl.cycle
                    .as_ref()
                    .map(|c| c.t0 + c.period * self.st.next_slot as u32 + t.trigger_delay)
            }
        }
    }

    /// Consume the exposure at the head, with a first slot aligned to the camera's start.
    fn consume(&mut self) {
        match self.mode {
            TriggerMode::Software => {
                self.st.triggers.pop_front();
            }
            _ => self.st.next_slot += 1,
        }
    }

    fn align_hardware(&mut self) {
        if self.mode != TriggerMode::Hardware || self.st.next_slot > 0 {
            return;
        }
        let tl = self.shared.lock();
        if let (Some(c), Some(start)) = (&tl.cycle, self.st.start_at) {
            if start > c.t0 {
                let p = c.period.as_nanos().max(1);
                self.st.next_slot = (start - c.t0).as_nanos().div_ceil(p) as u64;
            }
        }
    }

    fn frame(&self, start: Instant, id: u64, previous: bool) -> CameraFrame {
        let t = &self.shared.timing;
        let (cur, prev) = self.shared.lit_at(start + t.exposure / 2);
        let idx = if previous { prev } else { cur };
        CameraFrame {
            data: FrameData::U8(self.shared.bank[idx].clone()),
            device_timestamp_ns: self.device_ts(start),
            frame_id: id,
            received: Instant::now(),
        }
    }

    fn log(&self, fault: Fault, exposure: u64, frame_id: Option<u64>, start: Instant) {
        let ts = self.device_ts(start);
        self.shared.lock().applied.push(AppliedFault {
            fault,
            exposure,
            frame_id,
            device_timestamp_ns: ts,
        });
    }
}

impl Camera for EmulatedCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn size(&self) -> (usize, usize) {
        self.size
    }

    fn start(&mut self) -> Result<(), RigError> {
        if !self.st.started {
            self.st.started = true;
            self.st.start_at = Some(Instant::now());
            self.st.next_slot = 0;
        }
        Ok(())
    }

    fn stop(&mut self) -> Result<(), RigError> {
        self.st.started = false;
        self.st.triggers.clear();
        self.st.extra = None;
        Ok(())
    }

    fn trigger(&mut self) -> Result<(), RigError> {
        if self.mode != TriggerMode::Software {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: format!(
                    "software trigger asked, but the camera is in {:?} mode",
                    self.mode
                ),
            });
        }
        if !self.st.started {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: "trigger before start".into(),
            });
        }
        self.st.triggers.push_back(Instant::now());
        Ok(())
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<CameraFrame, RigError> {
        let deadline = Instant::now() + timeout;
        let timed_out = |name: &str| RigError::Timeout {
            device: name.to_string(),
            waited_ms: timeout.as_millis() as u64,
        };
        if !self.st.started {
            return Err(RigError::Unexpected {
                device: self.name.clone(),
                detail: "next_frame before start".into(),
            });
        }
        let t = self.shared.timing.clone();
        loop {
            if let Some((start, due, id)) = self.st.extra {
                if due > deadline {
                    sleep_until(deadline);
                    return Err(timed_out(&self.name));
                }
                sleep_until(due);
                self.st.extra = None;
                return Ok(self.frame(start, id, false));
            }
            self.align_hardware();
            let Some(start) = self.next_start() else {
                sleep_until(deadline);
                return Err(timed_out(&self.name));
            };
            let e = self.st.exposures;
            let due = start + t.exposure + transfer_draw(&t, e);
            let fault = self.faults.get(&e).copied();
            if fault == Some(Fault::MissTrigger) {
                self.consume();
                self.st.exposures += 1;
                self.log(Fault::MissTrigger, e, None, start);
                continue;
            }
            // a queue longer than the buffer pool loses its oldest frames
            if self.mode != TriggerMode::Software {
                let now = Instant::now();
                let period = match self.mode {
                    TriggerMode::FreeRunning => t.camera_period,
                    _ => t.pattern_period,
                };
                if now > due + period * t.buffers as u32 {
                    self.consume();
                    self.st.exposures += 1;
                    self.st.frame_id += 1;
                    self.st.lost += 1;
                    continue;
                }
            }
            if due > deadline {
                sleep_until(deadline);
                return Err(timed_out(&self.name));
            }
            sleep_until(due);
            self.consume();
            self.st.exposures += 1;
            let id = self.st.frame_id;
            self.st.frame_id += 1;
            match fault {
                Some(Fault::Drop) => {
                    self.st.lost += 1;
                    self.log(Fault::Drop, e, Some(id), start);
                    continue;
                }
                Some(Fault::Double) => {
                    let start2 = start + t.exposure;
                    let id2 = self.st.frame_id;
                    self.st.frame_id += 1;
                    self.st.extra = Some((start2, due + t.exposure, id2));
                    self.log(Fault::Double, e, Some(id2), start2);
                }
                Some(Fault::PreviousPattern) => {
                    self.log(Fault::PreviousPattern, e, Some(id), start);
                    return Ok(self.frame(start, id, true));
                }
                _ => {}
            }
            return Ok(self.frame(start, id, false));
        }
    }

    fn lost_frames(&self) -> u64 {
        self.st.lost
    }

    fn reopen(&mut self) -> Result<(), RigError> {
        // a device that comes back restarts its frame counter, as a GenICam block id does
        self.st = CamState {
            exposures: self.st.exposures,
            lost: self.st.lost,
            ..CamState::default()
        };
        self.start()
    }
}
