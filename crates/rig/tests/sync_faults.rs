//! Injected faults (a frame dropped, doubled, or showing the previous pattern) are detected
//! and counted in every mode, and a faulty sequence's images are never returned as good. These
//! tests fail if slip detection (frame-id, timestamp and marker checks) or the quality check is
//! removed: the counts would be zero and wrong images would pass as good.

mod sync_common;

use fringecast_rig::emulated::{AppliedFault, Fault};
use fringecast_rig::sync::Sequencer;
use fringecast_rig::{LiveRig, SequenceOutcome, SyncReport, TriggerMode};
use sync_common::*;

/// Run `n` counted sequences (stalls are not sequences) and collect the good and the dropped
/// reports; every good one must hold exactly the images of its patterns.
fn run(live: &mut LiveRig, n: u64, first: usize) -> (Vec<SyncReport>, Vec<SyncReport>, u64) {
    let mut out = Vec::new();
    let (mut good, mut dropped, mut stalled) = (Vec::new(), Vec::new(), 0);
    let mut calls = 0;
    while live.stats().sequences < n {
        calls += 1;
        assert!(calls < 3 * n + 20, "too many calls: {:?}", live.stats());
        match live.next_sequence(&mut out).unwrap() {
            SequenceOutcome::Good(r) => {
                assert!(
                    images_match(live.probe().unwrap(), &out, first),
                    "sequence {}: wrong images returned as good (frames {:?})",
                    r.sequence,
                    r.frame_ids
                );
                good.push(r);
            }
            SequenceOutcome::Dropped(r, why) => {
                assert!(
                    out.is_empty(),
                    "a dropped sequence's images are not returned"
                );
                assert!(!why.is_empty());
                dropped.push(r);
            }
            SequenceOutcome::Stalled(e) => {
                assert!(out.is_empty());
                assert!(e.to_string().contains("no frame within"), "{e}");
                stalled += 1;
            }
        }
    }
    (good, dropped, stalled)
}

fn live(trigger: TriggerMode, faults: &[(u64, Fault)], settle_ms: f64) -> LiveRig {
    let e = emulated(trigger, timing(), faults);
    let seq = Sequencer::new(&set(), options(mode_of(trigger), settle_ms)).unwrap();
    LiveRig::new(Box::new(e.projector), Box::new(e.camera), seq)
        .unwrap()
        .with_probe(e.probe)
}

fn in_range(f: &AppliedFault, r: &SyncReport) -> bool {
    let (lo, hi) = (
        *r.device_timestamps_ns.first().unwrap(),
        *r.device_timestamps_ns.last().unwrap(),
    );
    (lo..=hi).contains(&f.device_timestamp_ns)
}

#[test]
fn software_sync_detects_doubles_wrong_patterns_and_drops() {
    // exposure index = trigger index: sequence s, pattern k is exposure 6 s + k (until a drop
    // restarts a sequence)
    let faults = [
        (20, Fault::Double),
        (45, Fault::PreviousPattern),
        (70, Fault::Drop),
        (100, Fault::Double),
        (133, Fault::PreviousPattern),
        (160, Fault::Drop),
        (191, Fault::Double),
    ];
    let mut l = live(TriggerMode::Software, &faults, 17.0);
    let (good, dropped, stalled) = run(&mut l, 40, 0);
    let st = l.stats().clone();
    let applied = l.probe().unwrap().applied_faults();
    assert_eq!(applied.len(), faults.len(), "{applied:?}");
    // a double: the extra frame is stale when the next pattern is triggered → a slip
    assert_eq!(st.dropped_slip, 3, "{st:?}");
    assert_eq!(st.extra_frames, 3, "{st:?}");
    // the previous pattern: only the images tell → the quality check
    assert_eq!(st.dropped_quality, 2, "{st:?}");
    // a drop: the trigger's frame never comes → a stall, the camera is reopened
    assert_eq!((stalled, st.stalls, st.reopens), (2, 2, 2), "{st:?}");
    assert_eq!(st.lost_frames, 2, "{st:?}");
    assert_eq!(st.good, 40 - 5);
    assert_eq!(good.len() as u64 + dropped.len() as u64, 40);
    // no good sequence contains a faulty frame
    for f in applied.iter().filter(|f| f.fault == Fault::PreviousPattern) {
        assert!(!good.iter().any(|r| in_range(f, r)), "{f:?} passed as good");
        assert!(dropped
            .iter()
            .any(|r| r.frame_ids.contains(&f.frame_id.unwrap())));
    }
}

#[test]
fn hardware_sync_detects_missed_triggers_doubles_drops_and_wrong_patterns() {
    let faults = [
        (60, Fault::MissTrigger),
        (131, Fault::Double),
        (200, Fault::PreviousPattern),
        (272, Fault::MissTrigger),
        (345, Fault::Drop),
        (414, Fault::Double),
        (488, Fault::PreviousPattern),
    ];
    let mut l = live(TriggerMode::Hardware, &faults, 0.0);
    let (good, dropped, stalled) = run(&mut l, 80, 1);
    let st = l.stats().clone();
    assert_eq!(stalled, 0);
    let applied = l.probe().unwrap().applied_faults();
    assert_eq!(applied.len(), faults.len(), "{applied:?}");
    // every fault drops exactly one sequence (slip or quality, by where it falls)
    assert_eq!(
        st.dropped_slip + st.dropped_quality,
        faults.len() as u64,
        "{st:?}"
    );
    assert!(st.dropped_slip >= 5, "{st:?}");
    assert_eq!(st.lost_frames, 1, "the stream loss is counted: {st:?}");
    for f in &applied {
        assert!(!good.iter().any(|r| in_range(f, r)), "{f:?} passed as good");
    }
    assert_eq!(good.len() + dropped.len(), 80);
}

#[test]
fn free_running_sync_counts_lost_frames_and_drops_wrong_patterns() {
    // the camera runs at 500 fps: exposure indices advance by about 10 per pattern
    let faults = [
        (300, Fault::PreviousPattern),
        (900, Fault::PreviousPattern),
        (1500, Fault::Drop),
        (1501, Fault::Drop),
    ];
    let mut l = live(TriggerMode::FreeRunning, &faults, 17.0);
    let (good, _dropped, _) = run(&mut l, 40, 0);
    let st = l.stats().clone();
    let applied = l.probe().unwrap().applied_faults();
    assert_eq!(applied.len(), 4, "{applied:?}");
    // a wrong frame is only a fault when it is the one chosen for a pattern
    let chosen: Vec<_> = applied
        .iter()
        .filter(|f| f.fault == Fault::PreviousPattern)
        .filter(|f| {
            good.iter()
                .any(|r| r.frame_ids.contains(&f.frame_id.unwrap()))
        })
        .collect();
    assert!(chosen.is_empty(), "{chosen:?} passed as good");
    // lost frames are counted (a free-running stream may lose frames it does not need)
    assert_eq!(st.lost_frames, 2, "{st:?}");
}

#[test]
fn a_camera_that_stops_delivering_stalls_and_is_reopened() {
    // every trigger from exposure 12 to 15 is lost: the sequencer stalls until they pass
    let faults: Vec<_> = (12..16).map(|e| (e, Fault::Drop)).collect();
    let mut l = live(TriggerMode::Software, &faults, 17.0);
    let (_good, _, stalled) = run(&mut l, 6, 0);
    assert_eq!(stalled, 4);
    assert_eq!(l.stats().reopens, 4);
    assert_eq!(l.stats().good, 6);
    // keep the Camera trait in use for the reopen contract
    assert!(l.camera.name().contains("emulated"));
}
