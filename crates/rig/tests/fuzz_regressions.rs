//! The fuzzers' inputs replayed in `cargo test` (docs/fuzzing.md): every file of the committed
//! corpus and crashers of `rig_file` (`fuzz/corpus/rig_file`, `fuzz/regressions/rig_file`)
//! through the same calls as the fuzz target, which must return, never panic.

use std::path::{Component, Path};

use fringecast_rig::rigfile::RigFileSpec;
use fringecast_rig::RigFile;

fn inputs(target: &str) -> Vec<Vec<u8>> {
    fringecast_testkit::fuzz::corpus_bytes(target)
}

#[test]
fn rig_files() {
    let fuzz = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz");
    let d = tempfile::tempdir().unwrap();
    std::fs::copy(fuzz.join("rig/rig.json"), d.path().join("rig.json")).unwrap();
    let inside = |p: &Path| p.components().all(|c| matches!(c, Component::Normal(_)));
    let mut valid = 0;
    for data in inputs("rig_file") {
        let Some((&kind, rest)) = data.split_first() else {
            continue;
        };
        let Ok(text) = std::str::from_utf8(rest) else {
            continue;
        };
        let spec = if kind % 2 == 0 {
            toml::from_str::<RigFileSpec>(text).ok()
        } else {
            serde_json::from_str::<RigFileSpec>(text).ok()
        };
        if let Some(spec) = spec {
            if inside(&spec.calibration) && spec.patterns.as_deref().is_none_or(inside) {
                valid += usize::from(
                    RigFile::from_spec(spec, &d.path().join("rig.toml"), d.path()).is_ok(),
                );
            }
        }
    }
    // the seeds include the emulated rig of the tests, which is valid
    assert!(valid > 0);
    // and a rig file whose calibration is missing is refused
    let spec: RigFileSpec = toml::from_str(
        "calibration = \"none.json\"\n[projector]\nkind = \"emulated\"\n[camera]\n\
         kind = \"emulated\"\n[sync]\nmode = \"software\"\n",
    )
    .unwrap();
    assert!(RigFile::from_spec(spec, &d.path().join("rig.toml"), d.path()).is_err());
}
