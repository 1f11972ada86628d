//! Shared set-up of the sync tests: a 160×120 virtual rig, the default two-frequency set.
#![allow(dead_code, clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::time::Duration;

use fringecast_core::{Calibration, FringeAxis, PatternSet};
use fringecast_rig::emulated::{EmulatedProbe, EmulatedRig, EmulatedTiming, Fault};
use fringecast_rig::sync::{marker_sequence, QualityOptions, SyncOptions};
use fringecast_rig::{FrameData, SyncMode, TriggerMode};
use fringecast_sim::{RenderOptions, SceneKind};

pub fn rig() -> Calibration {
    fringecast_sim::rig_with_camera(160, 120)
}

pub fn set() -> PatternSet {
    PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0)
}

pub fn ms(v: f64) -> Duration {
    Duration::from_secs_f64(v / 1e3)
}

/// Latency 5–15 ms (5 ms plus up to 10 ms of jitter), 1 ms exposure, 1–2 ms transfer, a 500 Hz
/// projector, a 500 fps free-running camera, a 200 Hz DLP; a deep buffer pool so that a slow
/// test thread does not lose frames.
pub fn timing() -> EmulatedTiming {
    EmulatedTiming {
        refresh: ms(2.0),
        latency: ms(5.0),
        jitter: ms(10.0),
        exposure: ms(1.0),
        trigger_delay: ms(0.2),
        transfer: ms(1.0),
        transfer_jitter: ms(1.0),
        camera_period: ms(2.0),
        pattern_period: ms(5.0),
        buffers: 1024,
        seed: 7,
    }
}

pub fn mode_of(trigger: TriggerMode) -> SyncMode {
    match trigger {
        TriggerMode::Software => SyncMode::Software,
        TriggerMode::Hardware => SyncMode::Hardware,
        TriggerMode::FreeRunning => SyncMode::FreeRunning,
    }
}

pub fn emulated(
    trigger: TriggerMode,
    timing: EmulatedTiming,
    faults: &[(u64, Fault)],
) -> EmulatedRig {
    let seq = match trigger {
        TriggerMode::Hardware => marker_sequence(&set()).unwrap(),
        _ => set(),
    };
    EmulatedRig::new(
        &rig(),
        &seq,
        SceneKind::Sphere,
        RenderOptions::default(),
        timing,
        trigger,
        faults.iter().copied().collect::<BTreeMap<_, _>>(),
    )
    .unwrap()
}

/// Settle 17 ms: the longest latency (15 ms) plus 2 ms.
pub fn options(mode: SyncMode, settle_ms: f64) -> SyncOptions {
    SyncOptions {
        mode,
        settle: ms(settle_ms),
        timeout: ms(150.0),
        exposure: ms(1.0),
        tolerance: ms(1.0),
        quality: QualityOptions::default(),
    }
}

/// Whether `out` holds exactly the camera images of the set's patterns, in order (`first`:
/// the index of pattern 0 in the projector's sequence; 1 behind a hardware marker).
pub fn images_match(probe: &EmulatedProbe, out: &[FrameData], first: usize) -> bool {
    out.len() == set().image_count()
        && out.iter().enumerate().all(|(k, f)| match f {
            FrameData::U8(p) => Some(p) == probe.image(first + k),
            FrameData::U16(_) => false,
        })
}
