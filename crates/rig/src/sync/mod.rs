//! Synchronisation: pairing every camera frame with the pattern that was lit while it was
//! exposed, and never letting a slip pass silently (`docs/synchronisation.md`).
//!
//! A [`Sequencer`] drives a [`Projector`] and a [`Camera`] through one pattern sequence per
//! [`Sequencer::run`] call, in one of three [`SyncMode`]s, and returns the images (in
//! pattern-set order) with a [`SyncReport`]. Each sequence gets a [`Verdict`]: timing checks
//! first (frame ids, timestamp order, the hardware marker), then the image
//! [`quality`](quality::sequence_quality) check. A sequence that fails is counted in
//! [`SyncStats`] and its images are removed from the output buffer, so they cannot be turned
//! into wrong 3D.

pub mod latency;
pub mod quality;

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use fringecast_core::{PatternGroup, PatternSet};

use crate::{
    Camera, CameraConfig, CameraFrame, FrameData, Projector, RigError, Still, SyncConfig, SyncMode,
};
pub use latency::{measure_latency, LatencyOptions, LatencyReport};
pub use quality::{frame_mean, sequence_quality, Quality, QualityOptions};

/// The projector sequence for hardware sync: one black marker image, then the pattern set.
///
/// A projector that cycles its stored sequence (a DLP with a trigger output) must hold exactly
/// these images in this order; `fringecast patterns` writes them with the marker as image 0.
/// A set that already has a black reference is refused: its black image would look like the
/// marker.
pub fn marker_sequence(set: &PatternSet) -> Result<PatternSet, RigError> {
    if set.reference_offsets().1.is_some() {
        return Err(RigError::Config(
            "hardware sync: the pattern set has a black reference image, which would look \
             like the sequence marker (an all-black image); remove the black group"
                .into(),
        ));
    }
    let mut groups = Vec::with_capacity(set.groups.len() + 1);
    groups.push(PatternGroup::Black);
    groups.extend(set.groups.iter().cloned());
    Ok(PatternSet {
        projector_width: set.projector_width,
        projector_height: set.projector_height,
        projector_pixels: Default::default(),
        groups,
    })
}

/// A frame is a marker when its mean is below this fraction of the sequence's pattern level.
pub const MARKER_RATIO: f64 = 0.5;

/// How a sequencer runs.
#[derive(Clone, Debug, PartialEq)]
pub struct SyncOptions {
    pub mode: SyncMode,
    /// Presented → trigger (software) or → earliest exposure start (free-running).
    pub settle: Duration,
    /// The longest wait for one frame.
    pub timeout: Duration,
    /// The camera's exposure time (free-running: maps the device timestamp, taken at exposure
    /// start, against receive times, which follow exposure end).
    pub exposure: Duration,
    /// Slack of the timestamp checks.
    pub tolerance: Duration,
    pub quality: QualityOptions,
}

impl SyncOptions {
    /// Options from a rig file's `[sync]` and `[camera]` sections.
    pub fn from_config(sync: &SyncConfig, camera: &CameraConfig) -> Self {
        Self {
            mode: sync.mode,
            settle: Duration::from_secs_f64(sync.settle_ms.max(0.0) / 1e3),
            timeout: Duration::from_secs_f64(sync.timeout_ms.max(1.0) / 1e3),
            exposure: Duration::from_secs_f64(camera.exposure_us.unwrap_or(0.0).max(0.0) / 1e6),
            tolerance: Duration::from_millis(1),
            quality: QualityOptions {
                limit: sync.quality_limit,
                full_scale_u16: match camera.pixel_format.as_deref() {
                    Some(f) if f.ends_with("10") => 1023.0,
                    Some(f) if f.ends_with("12") => 4095.0,
                    Some(f) if f.ends_with("14") => 16383.0,
                    _ => 65535.0,
                },
                ..QualityOptions::default()
            },
        }
    }
}

/// Why a sequence was kept or dropped.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    Good,
    /// A timing check failed: a frame was lost, doubled, stale or out of order, or the
    /// hardware marker was not where it belongs.
    Slip(String),
    /// The images do not look like the pattern set (an image shows the wrong pattern).
    Quality(String),
}

impl Verdict {
    pub fn is_good(&self) -> bool {
        matches!(self, Verdict::Good)
    }
}

/// What happened in one sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct SyncReport {
    /// Sequences run by this sequencer before this one.
    pub sequence: u64,
    pub mode: SyncMode,
    /// Per image: the pattern index it was assigned to (`0..n`, pattern-set order).
    pub patterns: Vec<usize>,
    /// Per image: the camera frame id and device timestamp (ns, camera clock).
    pub frame_ids: Vec<u64>,
    pub device_timestamps_ns: Vec<u64>,
    /// Per image: presented → received (software and free-running modes; empty in hardware
    /// mode, where the projector reports no present per image).
    pub latency: Vec<Duration>,
    /// The image check (`None` when a timing check failed first).
    pub quality: Option<Quality>,
    pub verdict: Verdict,
    /// Frames lost (frame-id gaps or the camera's count) during this sequence.
    pub lost_frames: u64,
    /// Stale, doubled or surplus frames discarded during this sequence (the stats also count
    /// frames drained before a sequence).
    pub extra_frames: u64,
    /// Hardware mode: the ids of the marker frames that open and close the sequence.
    pub markers: Option<(u64, u64)>,
}

impl SyncReport {
    fn new(sequence: u64, mode: SyncMode) -> Self {
        Self {
            sequence,
            mode,
            patterns: Vec::new(),
            frame_ids: Vec::new(),
            device_timestamps_ns: Vec::new(),
            latency: Vec::new(),
            quality: None,
            verdict: Verdict::Good,
            lost_frames: 0,
            extra_frames: 0,
            markers: None,
        }
    }

    /// Record a slip (the first reason is kept).
    fn slip(&mut self, why: String) {
        tracing::debug!(sequence = self.sequence, "slip: {why}");
        if self.verdict.is_good() {
            self.verdict = Verdict::Slip(why);
        }
    }
}

/// Counters over a run.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SyncStats {
    /// Sequences attempted (every [`Sequencer::run`] that returned a report).
    pub sequences: u64,
    pub good: u64,
    pub dropped_slip: u64,
    pub dropped_quality: u64,
    pub lost_frames: u64,
    pub extra_frames: u64,
    /// Runs that ended in a device error (timeout, disconnect) — counted by [`crate::live`].
    pub stalls: u64,
    /// Successful `Camera::reopen` calls — counted by [`crate::live`].
    pub reopens: u64,
}

/// Maps device timestamps to host time: `host ≈ device + min(received − device)` over the last
/// frames. The minimum is reached by the frame with the shortest exposure-end-to-receive path,
/// so the mapped time is the exposure start plus (exposure + the shortest transfer): never
/// before the true exposure start.
#[derive(Debug)]
struct ClockMap {
    epoch: Instant,
    offsets: VecDeque<i128>,
}

const CLOCK_WINDOW: usize = 64;

impl ClockMap {
    fn new() -> Self {
        Self {
            epoch: Instant::now(),
            offsets: VecDeque::with_capacity(CLOCK_WINDOW),
        }
    }

    fn ns(&self, t: Instant) -> i128 {
        match t.checked_duration_since(self.epoch) {
            Some(d) => d.as_nanos() as i128,
            None => -((self.epoch - t).as_nanos() as i128),
        }
    }

    fn observe(&mut self, f: &CameraFrame) {
        if self.offsets.len() == CLOCK_WINDOW {
            self.offsets.pop_front();
        }
        self.offsets
            .push_back(self.ns(f.received) - f.device_timestamp_ns as i128);
    }

    /// The host time (ns since the epoch) of a device timestamp.
    fn host(&self, ts: u64) -> i128 {
        ts as i128 + self.offsets.iter().copied().min().unwrap_or(0)
    }

    fn clear(&mut self) {
        self.offsets.clear();
    }
}

#[derive(Debug, Default)]
struct HardwareState {
    started: bool,
    /// The marker frame that opens the next sequence (the previous one's closing marker).
    pending: Option<FrameMeta>,
    /// The median mean brightness of the last sequence's pattern images.
    level: Option<f64>,
}

#[derive(Clone, Copy, Debug)]
struct FrameMeta {
    id: u64,
    ts: u64,
    mean: f64,
}

fn meta(f: &CameraFrame) -> FrameMeta {
    FrameMeta {
        id: f.frame_id,
        ts: f.device_timestamp_ns,
        mean: frame_mean(&f.data),
    }
}

fn sleep_until(t: Instant) {
    let now = Instant::now();
    if t > now {
        std::thread::sleep(t - now);
    }
}

fn ms(ns: i128) -> f64 {
    ns as f64 / 1e6
}

/// Drives one projector and one camera through pattern sequences.
#[derive(Debug)]
pub struct Sequencer {
    set: PatternSet,
    opts: SyncOptions,
    next_sequence: u64,
    stats: SyncStats,
    clock: ClockMap,
    /// The last accepted frame's id and device timestamp.
    last: Option<(u64, u64)>,
    /// The camera's lost-frame count at the end of the last run.
    camera_lost: Option<u64>,
    need_drain: bool,
    hw: HardwareState,
}

impl Sequencer {
    /// A sequencer for `set` (the pattern set, without the hardware marker).
    pub fn new(set: &PatternSet, opts: SyncOptions) -> Result<Self, RigError> {
        set.validate()
            .map_err(|e| RigError::Config(format!("sync: the pattern set is invalid: {e}")))?;
        if opts.mode == SyncMode::Hardware {
            marker_sequence(set)?;
        }
        Ok(Self {
            set: set.clone(),
            opts,
            next_sequence: 0,
            stats: SyncStats::default(),
            clock: ClockMap::new(),
            last: None,
            camera_lost: None,
            need_drain: true,
            hw: HardwareState::default(),
        })
    }

    pub fn options(&self) -> &SyncOptions {
        &self.opts
    }

    pub fn pattern_set(&self) -> &PatternSet {
        &self.set
    }

    pub fn stats(&self) -> &SyncStats {
        &self.stats
    }

    pub fn stats_mut(&mut self) -> &mut SyncStats {
        &mut self.stats
    }

    /// Forget the stream state after the camera was reopened (frame ids restart, queued frames
    /// are stale): the next run drains the camera and, in hardware mode, looks for a marker.
    pub fn reset(&mut self) {
        self.last = None;
        self.need_drain = true;
        self.clock.clear();
        self.hw.pending = None;
    }

    /// Run one sequence. The images go into `out` (resized to the pattern count, one
    /// [`FrameData`] per pattern, in pattern-set order) when the verdict is good; `out` is
    /// emptied otherwise. A device error (timeout, disconnect) is returned as `Err` and the
    /// sequence is not counted; call [`Sequencer::reset`] after reopening the camera.
    pub fn run(
        &mut self,
        projector: &mut dyn Projector,
        camera: &mut dyn Camera,
        out: &mut Vec<FrameData>,
    ) -> Result<SyncReport, RigError> {
        let mut rep = SyncReport::new(self.next_sequence, self.opts.mode);
        let n = self.set.image_count();
        if self.opts.mode == SyncMode::Hardware {
            if projector.pattern_count() != n + 1 {
                return Err(RigError::Config(format!(
                    "hardware sync: the projector holds {} images, expected {} (one black \
                     marker, then the {n} patterns: sync::marker_sequence)",
                    projector.pattern_count(),
                    n + 1
                )));
            }
        } else if projector.pattern_count() != n {
            return Err(RigError::Config(format!(
                "sync: the projector holds {} patterns, the pattern set has {n}",
                projector.pattern_count()
            )));
        }
        if self.need_drain && self.opts.mode != SyncMode::Hardware {
            self.drain(camera)?;
        }
        out.clear();
        let r = match self.opts.mode {
            SyncMode::Software => self.run_software(projector, camera, out, &mut rep),
            SyncMode::FreeRunning => self.run_free(projector, camera, out, &mut rep),
            SyncMode::Hardware => self.run_hardware(projector, camera, out, &mut rep),
        };
        let lost_now = camera.lost_frames();
        let camera_delta = match self.camera_lost {
            Some(before) if lost_now >= before => lost_now - before,
            // a camera that restarted its count
            Some(_) => lost_now,
            None => 0,
        };
        self.camera_lost = Some(lost_now);
        if let Err(e) = r {
            self.stats.lost_frames += camera_delta.max(rep.lost_frames);
            self.need_drain = true;
            self.hw.pending = None;
            out.clear();
            return Err(e);
        }
        rep.lost_frames = rep.lost_frames.max(camera_delta);
        if camera_delta > 0 && self.opts.mode != SyncMode::FreeRunning {
            rep.slip(format!(
                "the camera reported {camera_delta} lost frame(s) during the sequence"
            ));
        }
        if rep.verdict.is_good() {
            let q = sequence_quality(&self.set, out, &self.opts.quality)?;
            if let Err(why) = q.check(&self.opts.quality) {
                rep.verdict = Verdict::Quality(why);
            }
            rep.quality = Some(q);
        }
        self.next_sequence += 1;
        let s = &mut self.stats;
        s.sequences += 1;
        s.lost_frames += rep.lost_frames;
        s.extra_frames += rep.extra_frames;
        match rep.verdict {
            Verdict::Good => s.good += 1,
            Verdict::Slip(_) => s.dropped_slip += 1,
            Verdict::Quality(_) => s.dropped_quality += 1,
        }
        if !rep.verdict.is_good() {
            out.clear();
        }
        Ok(rep)
    }

    /// Discard frames already queued (stale after a start, reopen or error).
    fn drain(&mut self, camera: &mut dyn Camera) -> Result<(), RigError> {
        for _ in 0..4096 {
            match camera.next_frame(Duration::from_millis(1)) {
                Ok(_) => self.stats.extra_frames += 1,
                Err(RigError::Timeout { .. }) => {
                    // the drained frames were never paired: continuity starts afresh
                    self.last = None;
                    self.need_drain = false;
                    return Ok(());
                }
                Err(e) => return Err(e),
            }
        }
        Err(RigError::Unexpected {
            device: camera.name().to_string(),
            detail: "frames keep arriving without a trigger (expected none while draining)".into(),
        })
    }

    /// Frame-id and timestamp order against the last accepted frame. Returns `false` when the
    /// frame goes back in id or time (it is not used). A forward id gap counts lost frames and,
    /// except free-running, is a slip.
    fn continuity(&mut self, f: &CameraFrame, rep: &mut SyncReport, gap_is_slip: bool) -> bool {
        let Some((id, ts)) = self.last else {
            return true;
        };
        if f.frame_id <= id {
            rep.extra_frames += 1;
            rep.slip(format!(
                "frame id {} after {id}: the camera repeated or reordered a frame",
                f.frame_id
            ));
            return false;
        }
        if f.device_timestamp_ns <= ts {
            rep.extra_frames += 1;
            rep.slip(format!(
                "frame {}: device timestamp {} ns is not after the previous frame's {ts} ns",
                f.frame_id, f.device_timestamp_ns
            ));
            return false;
        }
        if f.frame_id > id + 1 {
            let gap = f.frame_id - id - 1;
            rep.lost_frames += gap;
            if gap_is_slip {
                rep.slip(format!(
                    "frame id jumped from {id} to {}: {gap} frame(s) lost",
                    f.frame_id
                ));
            }
        }
        true
    }

    fn accept(&mut self, f: CameraFrame, k: usize, rep: &mut SyncReport, out: &mut Vec<FrameData>) {
        self.last = Some((f.frame_id, f.device_timestamp_ns));
        rep.patterns.push(k);
        rep.frame_ids.push(f.frame_id);
        rep.device_timestamps_ns.push(f.device_timestamp_ns);
        out.push(f.data);
    }

    fn run_software(
        &mut self,
        projector: &mut dyn Projector,
        camera: &mut dyn Camera,
        out: &mut Vec<FrameData>,
        rep: &mut SyncReport,
    ) -> Result<(), RigError> {
        let tol = self.opts.tolerance.as_nanos() as i128;
        for k in 0..self.set.image_count() {
            let pres = projector.show(Still::Pattern(k))?;
            sleep_until(pres.at + self.opts.settle);
            let t_trig = Instant::now();
            camera.trigger()?;
            let deadline = t_trig + self.opts.timeout;
            loop {
                let wait = deadline.saturating_duration_since(Instant::now());
                let f = camera.next_frame(wait)?;
                self.clock.observe(&f);
                if !self.continuity(&f, rep, true) {
                    continue;
                }
                // the mapped time is never before the true exposure start: a frame mapped
                // before the trigger was exposed before it
                let early = self.clock.ns(t_trig) - self.clock.host(f.device_timestamp_ns);
                if early > tol {
                    rep.extra_frames += 1;
                    rep.slip(format!(
                        "pattern {k}: frame {} was exposed {:.1} ms before its trigger (a stale \
                         or doubled frame); discarded",
                        f.frame_id,
                        ms(early)
                    ));
                    self.last = Some((f.frame_id, f.device_timestamp_ns));
                    continue;
                }
                rep.latency
                    .push(f.received.saturating_duration_since(pres.at));
                self.accept(f, k, rep, out);
                break;
            }
        }
        Ok(())
    }

    fn run_free(
        &mut self,
        projector: &mut dyn Projector,
        camera: &mut dyn Camera,
        out: &mut Vec<FrameData>,
        rep: &mut SyncReport,
    ) -> Result<(), RigError> {
        let exposure = self.opts.exposure.as_nanos() as i128;
        for k in 0..self.set.image_count() {
            let pres = projector.show(Still::Pattern(k))?;
            let earliest = self.clock.ns(pres.at + self.opts.settle);
            let deadline = pres.at + self.opts.settle + self.opts.timeout;
            loop {
                let wait = deadline.saturating_duration_since(Instant::now());
                if wait.is_zero() {
                    return Err(RigError::Timeout {
                        device: camera.name().to_string(),
                        waited_ms: self.opts.timeout.as_millis() as u64,
                    });
                }
                let f = camera.next_frame(wait)?;
                self.clock.observe(&f);
                if !self.continuity(&f, rep, false) {
                    continue;
                }
                self.last = Some((f.frame_id, f.device_timestamp_ns));
                // exposure start on the host clock (late by at most the shortest transfer)
                let start = self.clock.host(f.device_timestamp_ns) - exposure;
                if start < earliest {
                    continue;
                }
                rep.latency
                    .push(f.received.saturating_duration_since(pres.at));
                self.accept(f, k, rep, out);
                break;
            }
        }
        Ok(())
    }

    fn run_hardware(
        &mut self,
        projector: &mut dyn Projector,
        camera: &mut dyn Camera,
        out: &mut Vec<FrameData>,
        rep: &mut SyncReport,
    ) -> Result<(), RigError> {
        let n = self.set.image_count();
        if !self.hw.started {
            // a cycling projector starts its stored sequence (or is already running)
            projector.show(Still::Pattern(0))?;
            self.hw.started = true;
        }
        let timeout = self.opts.timeout;
        let marker = match self.hw.pending.take() {
            Some(m) => m,
            None => match self.find_marker(camera, n)? {
                Some(m) => m,
                None => {
                    rep.slip(format!(
                        "no marker frame in {} frames (expected one black frame every {})",
                        3 * (n + 1) + 1,
                        n + 1
                    ));
                    return Ok(());
                }
            },
        };
        let mut metas = Vec::with_capacity(n + 2);
        metas.push(marker);
        for k in 0..n {
            let f = camera.next_frame(timeout)?;
            metas.push(meta(&f));
            rep.patterns.push(k);
            rep.frame_ids.push(f.frame_id);
            rep.device_timestamps_ns.push(f.device_timestamp_ns);
            out.push(f.data);
        }
        let closing = camera.next_frame(timeout)?;
        metas.push(meta(&closing));
        rep.markers = Some((marker.id, closing.frame_id));
        self.last = Some((closing.frame_id, closing.device_timestamp_ns));

        // frame ids and timestamps: consecutive and increasing
        for w in metas.windows(2) {
            if w[1].id <= w[0].id || w[1].ts <= w[0].ts {
                rep.extra_frames += 1;
                rep.slip(format!(
                    "frame {} (t {} ns) follows frame {} (t {} ns): ids and timestamps must \
                     increase",
                    w[1].id, w[1].ts, w[0].id, w[0].ts
                ));
            } else if w[1].id > w[0].id + 1 {
                let gap = w[1].id - w[0].id - 1;
                rep.lost_frames += gap;
                rep.slip(format!(
                    "frame id jumped from {} to {}: {gap} frame(s) lost",
                    w[0].id, w[1].id
                ));
            }
        }
        // the projector's pattern period: every interval within ±50% of the median
        let mut iv: Vec<u64> = metas
            .windows(2)
            .map(|w| w[1].ts.saturating_sub(w[0].ts))
            .collect();
        let intervals = iv.clone();
        iv.sort_unstable();
        let median = iv[iv.len() / 2];
        for (i, &d) in intervals.iter().enumerate() {
            if 2 * d < median || 2 * d > 3 * median {
                rep.slip(format!(
                    "frame {}: {:.2} ms after the previous frame, the sequence's period is {:.2} \
                     ms (a dropped or extra frame)",
                    metas[i + 1].id,
                    d as f64 / 1e6,
                    median as f64 / 1e6
                ));
                break;
            }
        }
        // the marker: dark before and after the patterns, never among them
        let mut means: Vec<f64> = metas[1..=n].iter().map(|m| m.mean).collect();
        means.sort_by(f64::total_cmp);
        let level = means[n / 2];
        self.hw.level = Some(level);
        let is_marker = |m: &FrameMeta| m.mean < MARKER_RATIO * level;
        if !is_marker(&marker) {
            rep.slip(format!(
                "the opening frame {} (mean {:.1}) is not a marker (pattern level {level:.1})",
                marker.id, marker.mean
            ));
        }
        if let Some((k, m)) = metas[1..=n].iter().enumerate().find(|(_, m)| is_marker(m)) {
            rep.slip(format!(
                "image {k} (frame {}, mean {:.1}) looks like the marker (pattern level \
                 {level:.1}): a frame was dropped",
                m.id, m.mean
            ));
        }
        let close = metas[n + 1];
        if is_marker(&close) {
            self.hw.pending = Some(close);
        } else {
            rep.slip(format!(
                "no marker after the sequence: frame {} has mean {:.1}, the pattern level is \
                 {level:.1} (a dropped or extra frame); resynchronising at the next marker",
                close.id, close.mean
            ));
        }
        Ok(())
    }

    /// Read frames until one is a marker (dark against the known pattern level, or against the
    /// brightest frame seen so far). `None` after three sequences' worth of frames.
    fn find_marker(
        &mut self,
        camera: &mut dyn Camera,
        n: usize,
    ) -> Result<Option<FrameMeta>, RigError> {
        let mut hi: f64 = 0.0;
        for _ in 0..3 * (n + 1) + 1 {
            let f = camera.next_frame(self.opts.timeout)?;
            let m = meta(&f);
            let reference = self.hw.level.unwrap_or(hi);
            if reference > 0.0 && m.mean < MARKER_RATIO * reference {
                return Ok(Some(m));
            }
            hi = hi.max(m.mean);
        }
        Ok(None)
    }
}
