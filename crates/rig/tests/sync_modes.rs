//! The three sync modes against the emulated rig: every sequence good, every good sequence's
//! images exactly the images of its patterns (no undetected slip), and the latency test.

mod sync_common;

use fringecast_rig::sync::{measure_latency, LatencyOptions, Sequencer};
use fringecast_rig::{Camera, SyncMode, TriggerMode, Verdict};
use sync_common::*;

#[test]
fn software_sync_with_latency_and_jitter_pairs_every_frame() {
    let mut e = emulated(TriggerMode::Software, timing(), &[]);
    let mut seq = Sequencer::new(&set(), options(SyncMode::Software, 17.0)).unwrap();
    e.camera.start().unwrap();
    let mut out = Vec::new();
    let mut last_id = None;
    for s in 0..300u64 {
        let rep = seq.run(&mut e.projector, &mut e.camera, &mut out).unwrap();
        assert_eq!(rep.sequence, s);
        assert_eq!(
            rep.verdict,
            Verdict::Good,
            "sequence {s}: {:?}",
            rep.verdict
        );
        assert!(
            images_match(&e.probe, &out, 0),
            "sequence {s}: wrong images passed"
        );
        assert_eq!(rep.patterns, (0..6).collect::<Vec<_>>());
        for w in rep.frame_ids.windows(2) {
            assert_eq!(w[1], w[0] + 1);
        }
        if let Some(l) = last_id {
            assert_eq!(rep.frame_ids[0], l + 1);
        }
        last_id = rep.frame_ids.last().copied();
        // a frame is received after its trigger: presented + settle + exposure
        assert!(
            rep.latency.iter().all(|l| *l >= ms(18.0)),
            "{:?}",
            rep.latency
        );
        let q = rep.quality.unwrap();
        assert!(q.value().unwrap() < 0.05, "{q:?}");
    }
    let st = seq.stats();
    assert_eq!((st.sequences, st.good), (300, 300));
    assert_eq!(
        (
            st.dropped_slip,
            st.dropped_quality,
            st.lost_frames,
            st.extra_frames
        ),
        (0, 0, 0, 0)
    );
}

#[test]
fn a_settle_shorter_than_the_latency_drops_every_sequence() {
    // latency 5–15 ms, settle 1 ms: every frame shows the pattern before its own
    let mut e = emulated(TriggerMode::Software, timing(), &[]);
    let mut seq = Sequencer::new(&set(), options(SyncMode::Software, 1.0)).unwrap();
    e.camera.start().unwrap();
    let mut out = Vec::new();
    for _ in 0..10 {
        let rep = seq.run(&mut e.projector, &mut e.camera, &mut out).unwrap();
        assert!(
            matches!(rep.verdict, Verdict::Quality(_)),
            "{:?}",
            rep.verdict
        );
        assert!(
            out.is_empty(),
            "a dropped sequence's images are not returned"
        );
    }
    assert_eq!(seq.stats().dropped_quality, 10);
    assert_eq!(seq.stats().good, 0);
}

#[test]
fn hardware_sync_assigns_frames_by_the_marker() {
    let mut e = emulated(TriggerMode::Hardware, timing(), &[]);
    let mut seq = Sequencer::new(&set(), options(SyncMode::Hardware, 0.0)).unwrap();
    e.camera.start().unwrap();
    let mut out = Vec::new();
    let mut prev_close = None;
    for s in 0..100 {
        let rep = seq.run(&mut e.projector, &mut e.camera, &mut out).unwrap();
        assert_eq!(
            rep.verdict,
            Verdict::Good,
            "sequence {s}: {:?}",
            rep.verdict
        );
        assert!(
            images_match(&e.probe, &out, 1),
            "sequence {s}: wrong images passed"
        );
        let (open, close) = rep.markers.unwrap();
        assert_eq!(close, open + 7, "marker, six patterns, marker");
        if let Some(p) = prev_close {
            assert_eq!(open, p, "the closing marker opens the next sequence");
        }
        prev_close = Some(close);
    }
    assert_eq!(seq.stats().good, 100);
    // the projector was asked once: a DLP cycles on its own
    assert_eq!(e.probe.shown().len(), 1);
}

#[test]
fn free_running_sync_chooses_frames_by_timestamp() {
    let mut e = emulated(TriggerMode::FreeRunning, timing(), &[]);
    let mut seq = Sequencer::new(&set(), options(SyncMode::FreeRunning, 17.0)).unwrap();
    e.camera.start().unwrap();
    let mut out = Vec::new();
    for s in 0..60 {
        let rep = seq.run(&mut e.projector, &mut e.camera, &mut out).unwrap();
        assert_eq!(
            rep.verdict,
            Verdict::Good,
            "sequence {s}: {:?}",
            rep.verdict
        );
        assert!(
            images_match(&e.probe, &out, 0),
            "sequence {s}: wrong images passed"
        );
        // frames between the chosen ones were skipped: ids increase by more than one
        assert!(rep.frame_ids.windows(2).all(|w| w[1] > w[0] + 1));
    }
    assert_eq!(seq.stats().good, 60);
    assert_eq!(seq.stats().lost_frames, 0);
}

#[test]
fn free_running_without_settle_is_caught_by_the_quality_check() {
    let mut e = emulated(TriggerMode::FreeRunning, timing(), &[]);
    let mut seq = Sequencer::new(&set(), options(SyncMode::FreeRunning, 0.0)).unwrap();
    e.camera.start().unwrap();
    let mut out = Vec::new();
    for _ in 0..10 {
        let rep = seq.run(&mut e.projector, &mut e.camera, &mut out).unwrap();
        if rep.verdict.is_good() {
            assert!(images_match(&e.probe, &out, 0), "wrong images passed");
        }
    }
    assert!(seq.stats().dropped_quality >= 9, "{:?}", seq.stats());
}

#[test]
fn the_latency_test_measures_the_emulated_latency_and_its_settle_works() {
    let mut e = emulated(TriggerMode::Software, timing(), &[]);
    e.camera.start().unwrap();
    let opts = LatencyOptions {
        rounds: 30,
        trigger: TriggerMode::Software,
        hold: ms(40.0),
        timeout: ms(200.0),
        exposure: ms(1.0),
    };
    let r = measure_latency(&mut e.projector, &mut e.camera, &opts).unwrap();
    println!(
        "latency p50 {:.2} p95 {:.2} p99 {:.2} max {:.2} ms, suggested settle {:.2} ms",
        r.p50_ms, r.p95_ms, r.p99_ms, r.max_ms, r.suggested_settle_ms
    );
    assert_eq!(r.samples_ms.len(), 30, "{r:?}");
    assert_eq!(r.failed_rounds, 0);
    // presented → visible is 5 to 15 ms; a frame counts from its trigger, which can precede
    // visibility by up to the trigger delay plus half the exposure
    assert!(r.samples_ms.iter().all(|&s| s >= 4.0), "{r:?}");
    assert!(r.p50_ms <= r.p95_ms && r.p95_ms <= r.p99_ms && r.p99_ms <= r.max_ms);
    assert!(r.suggested_settle_ms >= r.p99_ms + 2.0);
    assert!(r.bright_level > r.dark_level + 50.0, "{r:?}");
    // and the suggested settle delay gives good sequences
    let mut seq =
        Sequencer::new(&set(), options(SyncMode::Software, r.suggested_settle_ms)).unwrap();
    let mut out = Vec::new();
    for _ in 0..20 {
        let rep = seq.run(&mut e.projector, &mut e.camera, &mut out).unwrap();
        assert_eq!(rep.verdict, Verdict::Good, "{:?}", rep.verdict);
        assert!(images_match(&e.probe, &out, 0));
    }
}
