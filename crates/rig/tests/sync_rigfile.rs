//! Rig files: good TOML and JSON files (and every example of docs/rig-file.md), unknown keys,
//! bad values, a missing calibration, inconsistent sections — each error names the file, the
//! key and what was expected — and an emulated rig opened from a file.

mod sync_common;

use std::path::{Path, PathBuf};

use fringecast_rig::config::{CameraKind, ProjectorKind};
use fringecast_rig::{LiveRig, RigFile, SequenceOutcome, SyncMode, TriggerMode};
use sync_common::*;

fn folder() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    fringecast_io::write_calibration(&d.path().join("rig.json"), &rig()).unwrap();
    d
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

const EMULATED: &str = r#"
calibration = "rig.json"

[projector]
kind = "emulated"

[camera]
kind = "emulated"
exposure_us = 1000

[sync]
mode = "software"
settle_ms = 17

[emulated]
scene = "sphere"
latency_ms = 5
jitter_ms = 10
"#;

fn load_err(dir: &Path, name: &str, text: &str) -> String {
    let p = write(dir, name, text);
    let e = RigFile::load(&p).unwrap_err().to_string();
    assert!(e.contains(name), "the error names the file: {e}");
    e
}

#[test]
fn an_emulated_rig_file_loads_and_opens() {
    let d = folder();
    let p = write(d.path(), "rig.toml", EMULATED);
    let r = RigFile::load(&p).unwrap();
    assert_eq!(r.calibration_path, d.path().join("rig.json"));
    assert_eq!(
        r.patterns,
        set(),
        "default: 36/380 3-step along x at the projector size"
    );
    assert_eq!(r.sync.mode, SyncMode::Software);
    assert_eq!(r.sync.settle_ms, 17.0);
    assert_eq!(r.sync.timeout_ms, 2000.0, "default");
    assert_eq!(r.emulated.latency_ms, 5.0);
    assert_eq!(r.emulated_timing().exposure, ms(1.0));
    let mut live = LiveRig::open(&r).unwrap();
    let mut out = Vec::new();
    for _ in 0..5 {
        match live.next_sequence(&mut out).unwrap() {
            SequenceOutcome::Good(rep) => {
                assert!(images_match(live.probe().unwrap(), &out, 0), "{rep:?}")
            }
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn a_json_rig_file_with_a_patterns_file_and_hardware_sync() {
    let d = folder();
    let four = fringecast_core::PatternSet {
        projector_width: 1140,
        projector_height: 912,
        projector_pixels: Default::default(),
        groups: vec![
            fringecast_core::PatternGroup::PhaseShift(fringecast_core::PhaseShiftGroup::new(
                fringecast_core::FringeAxis::X,
                36.0,
                4,
            )),
            fringecast_core::PatternGroup::PhaseShift(fringecast_core::PhaseShiftGroup::new(
                fringecast_core::FringeAxis::X,
                380.0,
                4,
            )),
        ],
    };
    std::fs::create_dir(d.path().join("pat")).unwrap();
    write(
        d.path(),
        "pat/patterns.json",
        &serde_json::to_string_pretty(&four).unwrap(),
    );
    let p = write(
        d.path(),
        "rig.json5.json",
        r#"{
          "calibration": "rig.json",
          "patterns": "pat/patterns.json",
          "projector": { "kind": "emulated" },
          "camera": { "kind": "emulated", "trigger": "hardware", "buffers": 256 },
          "sync": { "mode": "hardware", "timeout_ms": 200 },
          "emulated": { "pattern_hz": 200, "latency_ms": 0.2, "jitter_ms": 0.2, "trigger_delay_ms": 0.6 }
        }"#,
    );
    let r = RigFile::load(&p).unwrap();
    assert_eq!(r.patterns, four);
    assert_eq!(r.camera.trigger, TriggerMode::Hardware);
    let mut live = LiveRig::open(&r).unwrap();
    assert_eq!(live.projector.pattern_count(), 9, "marker + 8 patterns");
    let mut out = Vec::new();
    for _ in 0..5 {
        match live.next_sequence(&mut out).unwrap() {
            SequenceOutcome::Good(rep) => {
                assert_eq!(out.len(), 8);
                assert_eq!(rep.frame_ids.len(), 8);
            }
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn unknown_keys_are_refused_with_the_key_and_the_expected_ones() {
    let d = folder();
    let e = load_err(
        d.path(),
        "a.toml",
        &EMULATED.replace("settle_ms", "setle_ms"),
    );
    assert!(
        e.contains("setle_ms") && e.contains("expected one of"),
        "{e}"
    );
    assert!(e.contains("settle_ms"), "the known keys are listed: {e}");
    let e = load_err(d.path(), "b.toml", &format!("colour = 1\n{EMULATED}"));
    assert!(e.contains("colour"), "{e}");
    let e = load_err(
        d.path(),
        "c.json",
        r#"{"calibration": "rig.json", "projector": {"kind": "emulated", "screen": 2},
            "camera": {"kind": "emulated"}, "sync": {"mode": "software"}}"#,
    );
    assert!(e.contains("screen") && e.contains("expected one of"), "{e}");
}

#[test]
fn bad_values_name_the_key_and_the_range() {
    let d = folder();
    let e = load_err(
        d.path(),
        "a.toml",
        &EMULATED.replace("settle_ms = 17", "settle_ms = -3"),
    );
    assert!(
        e.contains("sync.settle_ms") && e.contains("expected 0 to 10000"),
        "{e}"
    );
    let e = load_err(
        d.path(),
        "b.toml",
        &EMULATED.replace("\"software\"", "\"sometimes\""),
    );
    assert!(e.contains("sometimes") && e.contains("free_running"), "{e}");
    let e = load_err(
        d.path(),
        "c.toml",
        &EMULATED.replace("jitter_ms = 10", "jitter_ms = \"ten\""),
    );
    assert!(e.contains("jitter_ms") && e.contains("expected"), "{e}");
    let e = load_err(
        d.path(),
        "g.toml",
        &EMULATED.replace("[projector]", "[projector]\nlevels = [200, 100]"),
    );
    assert!(
        e.contains("projector.levels") && e.contains("low < high"),
        "{e}"
    );
    let e = load_err(
        d.path(),
        "d.toml",
        &EMULATED.replace("\"sphere\"", "\"teapot\""),
    );
    assert!(e.contains("emulated.scene") && e.contains("teapot"), "{e}");
    let e = load_err(
        d.path(),
        "e.toml",
        &format!("periods = [36, 2]\n{EMULATED}"),
    );
    assert!(e.contains("periods") && e.contains("period 2"), "{e}");
    let e = load_err(
        d.path(),
        "f.toml",
        &EMULATED.replace(
            "exposure_us = 1000",
            "exposure_us = 1000\ntrigger = \"hardware\"",
        ),
    );
    assert!(
        e.contains("camera.trigger") && e.contains("expected camera.trigger = software"),
        "{e}"
    );
    let e = load_err(
        d.path(),
        "g.toml",
        &EMULATED.replace(
            "kind = \"emulated\"\n\n[camera]",
            "kind = \"window\"\n\n[camera]",
        ),
    );
    assert!(
        e.contains("projector.kind") && e.contains("emulated"),
        "{e}"
    );
    let e = load_err(d.path(), "h.yaml", EMULATED);
    assert!(e.contains(".toml or .json"), "{e}");
}

#[test]
fn a_missing_calibration_is_named() {
    let d = tempfile::tempdir().unwrap();
    let e = load_err(d.path(), "rig.toml", EMULATED);
    assert!(
        e.contains("calibration") && e.contains("does not exist"),
        "{e}"
    );
    assert!(e.contains("rig.json"), "{e}");
}

#[test]
fn real_devices_without_an_implementation_or_a_display_are_refused_clearly() {
    let d = folder();
    let p = write(
        d.path(),
        "real.toml",
        r#"
calibration = "rig.json"
[projector]
kind = "window"
monitor = "HDMI-1"
[camera]
kind = "aravis"
[sync]
mode = "software"
"#,
    );
    let r = RigFile::load(&p).unwrap();
    assert_eq!(r.projector.kind, ProjectorKind::Window);
    assert_eq!(r.camera.kind, CameraKind::Aravis);
    // hooks without the real implementations: refused by name
    let e = LiveRig::open_with(&r, &fringecast_rig::DeviceHooks::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("not available"), "{e}");
    // the built-in ones, on an X display that does not exist: the display is named
    let mut r = r;
    r.projector.display = Some(":987".into());
    let e = LiveRig::open(&r).unwrap_err().to_string();
    assert!(e.contains(":987"), "{e}");
}

/// Every ```toml block of docs/rig-file.md is a valid rig file.
#[test]
fn the_documented_examples_load() {
    let doc = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/rig-file.md"),
    )
    .unwrap();
    let d = folder();
    write(
        d.path(),
        "patterns.json",
        &serde_json::to_string(&set()).unwrap(),
    );
    let mut n = 0;
    for (i, block) in doc.split("```toml").skip(1).enumerate() {
        let text = block.split("```").next().unwrap();
        let p = write(d.path(), &format!("example{i}.toml"), text);
        RigFile::load(&p).unwrap_or_else(|e| panic!("example {i}: {e}\n{text}"));
        n += 1;
    }
    assert!(n >= 4, "{n} examples");
}

#[test]
fn a_rig_file_or_patterns_file_that_is_a_device_fifo_or_too_long_is_refused_without_reading_it() {
    let d = folder();
    // a patterns "file" that never ends, or would block
    let fifo = d.path().join("fifo.json");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    for target in ["/dev/zero", fifo.to_str().unwrap()] {
        let e = load_err(
            d.path(),
            "dev.json",
            &format!(
                r#"{{"calibration": "rig.json", "patterns": "{target}",
                    "projector": {{"kind": "emulated"}}, "camera": {{"kind": "emulated"}},
                    "sync": {{"mode": "software"}}}}"#
            ),
        );
        assert!(
            e.contains("patterns") && e.contains("not a regular file"),
            "{target}: {e}"
        );
    }
    // the rig file itself: a device, and one over the limit
    let e = RigFile::load(std::path::Path::new("/dev/zero"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("not a regular file"), "{e}");
    let big = write(d.path(), "big.toml", &"# padding\n".repeat(120_000));
    let e = RigFile::load(&big).unwrap_err().to_string();
    assert!(e.contains("more than 1048576 bytes"), "{e}");
}
