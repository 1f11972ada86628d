//! `fringecast sync-test`: the rig's pattern-to-frame latency and a suggested settle delay.
//!
//! Each round shows full black, waits `hold`, takes a dark frame, shows full white, and takes
//! frames back to back until `hold` after the present, then one last (bright) frame. A frame
//! is *bright* when its mean is at least `dark + 0.9 (bright − dark)`. The round's latency is
//! the time from "presented" to the exposure start of the first bright frame after which every
//! frame is bright: the trigger time for a software-triggered camera, the device timestamp
//! mapped to host time for a free-running one. The suggested settle delay is the 99th
//! percentile plus a margin of one refresh period (at least 2 ms).

use std::time::{Duration, Instant};

use crate::{Camera, CameraFrame, Projector, RigError, Still, TriggerMode};

use super::quality::frame_mean;

/// How to measure.
#[derive(Clone, Debug, PartialEq)]
pub struct LatencyOptions {
    /// Black → white steps to time.
    pub rounds: usize,
    /// How the camera is triggered (hardware-triggered cameras cannot take this test: a
    /// cycling projector has no black/white steps to time).
    pub trigger: TriggerMode,
    /// How long each of black and white is held (longer than the latency).
    pub hold: Duration,
    /// The longest wait for one frame.
    pub timeout: Duration,
    /// The camera's exposure (maps free-running timestamps to exposure start).
    pub exposure: Duration,
}

impl Default for LatencyOptions {
    fn default() -> Self {
        Self {
            rounds: 50,
            trigger: TriggerMode::Software,
            hold: Duration::from_millis(300),
            timeout: Duration::from_secs(2),
            exposure: Duration::ZERO,
        }
    }
}

/// The measured latency (ms).
#[derive(Clone, Debug, PartialEq)]
pub struct LatencyReport {
    /// One sample per successful round, in round order.
    pub samples_ms: Vec<f64>,
    pub p50_ms: f64,
    pub p95_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
    /// `p99 + max(refresh period, 2 ms)`, for `[sync] settle_ms`.
    pub suggested_settle_ms: f64,
    /// Mean frame levels of black and white (DN), over the rounds.
    pub dark_level: f64,
    pub bright_level: f64,
    /// Rounds with too little black/white contrast or no settled bright frame.
    pub failed_rounds: usize,
}

/// The nearest-rank percentile of sorted values.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let r = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    sorted[r.clamp(1, sorted.len()) - 1]
}

struct Grabber {
    trigger: TriggerMode,
    timeout: Duration,
    exposure: Duration,
    offset: Option<i128>,
    epoch: Instant,
}

impl Grabber {
    fn ns(&self, t: Instant) -> i128 {
        match t.checked_duration_since(self.epoch) {
            Some(d) => d.as_nanos() as i128,
            None => -((self.epoch - t).as_nanos() as i128),
        }
    }

    /// One frame exposed after now, with its exposure start (ns since the epoch).
    fn grab(&mut self, camera: &mut dyn Camera) -> Result<(CameraFrame, i128), RigError> {
        let asked = Instant::now();
        if self.trigger == TriggerMode::Software {
            camera.trigger()?;
            let f = camera.next_frame(self.timeout)?;
            return Ok((f, self.ns(asked)));
        }
        let deadline = asked + self.timeout;
        loop {
            let f = camera.next_frame(deadline.saturating_duration_since(Instant::now()))?;
            let off = self.ns(f.received) - f.device_timestamp_ns as i128;
            let o = *self.offset.get_or_insert(off);
            self.offset = Some(o.min(off));
            let start =
                f.device_timestamp_ns as i128 + o.min(off) - self.exposure.as_nanos() as i128;
            if start >= self.ns(asked) {
                return Ok((f, start));
            }
        }
    }
}

/// Time `rounds` black → white steps (see the module docs).
pub fn measure_latency(
    projector: &mut dyn Projector,
    camera: &mut dyn Camera,
    opts: &LatencyOptions,
) -> Result<LatencyReport, RigError> {
    if opts.trigger == TriggerMode::Hardware {
        return Err(RigError::Config(
            "sync-test needs a software-triggered or free-running camera: a hardware-triggered \
             camera follows the projector's stored sequence, which has no black/white steps"
                .into(),
        ));
    }
    if opts.rounds == 0 {
        return Err(RigError::Config(
            "sync-test: rounds is 0, expected at least 1".into(),
        ));
    }
    let mut g = Grabber {
        trigger: opts.trigger,
        timeout: opts.timeout,
        exposure: opts.exposure,
        offset: None,
        epoch: Instant::now(),
    };
    let mut samples = Vec::with_capacity(opts.rounds);
    let (mut dark_sum, mut bright_sum, mut levels) = (0.0, 0.0, 0usize);
    let mut failed = 0;
    for _ in 0..opts.rounds {
        projector.show(Still::Black)?;
        std::thread::sleep(opts.hold);
        let dark = frame_mean(&g.grab(camera)?.0.data);
        let pres = projector.show(Still::White)?;
        let p_ns = g.ns(pres.at);
        let end = pres.at + opts.hold;
        let mut seen = Vec::new();
        while Instant::now() < end {
            let (f, start) = g.grab(camera)?;
            seen.push((start, frame_mean(&f.data)));
        }
        let (f, _) = g.grab(camera)?;
        let bright = frame_mean(&f.data);
        if bright - dark < 10.0 {
            failed += 1;
            continue;
        }
        dark_sum += dark;
        bright_sum += bright;
        levels += 1;
        let thr = dark + 0.9 * (bright - dark);
        // the first frame after which every frame is bright
        let mut first = None;
        for (i, &(_, m)) in seen.iter().enumerate().rev() {
            if m < thr {
                break;
            }
            first = Some(i);
        }
        match first {
            Some(i) => samples.push(((seen[i].0 - p_ns) as f64 / 1e6).max(0.0)),
            None => failed += 1,
        }
    }
    if samples.is_empty() {
        return Err(RigError::Unexpected {
            device: camera.name().to_string(),
            detail: format!(
                "sync-test: no round saw the white step settle ({failed} of {} failed: black \
                 and white differ by under 10 DN, or the latency exceeds the hold of {} ms)",
                opts.rounds,
                opts.hold.as_millis()
            ),
        });
    }
    let mut sorted = samples.clone();
    sorted.sort_by(f64::total_cmp);
    let p99 = percentile(&sorted, 99.0);
    let margin = (projector.refresh_period().as_secs_f64() * 1e3).max(2.0);
    Ok(LatencyReport {
        p50_ms: percentile(&sorted, 50.0),
        p95_ms: percentile(&sorted, 95.0),
        p99_ms: p99,
        max_ms: sorted[sorted.len() - 1],
        suggested_settle_ms: p99 + margin,
        dark_level: dark_sum / levels.max(1) as f64,
        bright_level: bright_sum / levels.max(1) as f64,
        samples_ms: samples,
        failed_rounds: failed,
    })
}
