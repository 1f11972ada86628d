//! Rig files (`--rig rig.toml`, docs/rig-file.md): TOML (or JSON, first byte odd) into
//! `RigFileSpec`, then `RigFile::from_spec`'s validation, with a fixed `rig.json` calibration
//! beside it in a temporary folder (as `RigFile::load` does after reading the file).
#![no_main]
use std::path::PathBuf;
use std::sync::OnceLock;

use fringecast_rig::rigfile::RigFileSpec;
use fringecast_rig::RigFile;
use libfuzzer_sys::fuzz_target;

fn base() -> &'static PathBuf {
    static B: OnceLock<PathBuf> = OnceLock::new();
    B.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("fringecast-fuzz-rig-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("a temporary folder");
        std::fs::write(d.join("rig.json"), include_bytes!("../rig.json")).expect("rig.json");
        d
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&kind, rest)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let spec = if kind % 2 == 0 {
        toml::from_str::<RigFileSpec>(text).ok()
    } else {
        serde_json::from_str::<RigFileSpec>(text).ok()
    };
    if let Some(spec) = spec {
        // only the temporary folder's own files: no absolute paths or `..` (the fuzzer would
        // otherwise read any file of the machine)
        let inside = |p: &std::path::Path| {
            p.components()
                .all(|c| matches!(c, std::path::Component::Normal(_)))
        };
        if inside(&spec.calibration) && spec.patterns.as_deref().is_none_or(inside) {
            let _ = RigFile::from_spec(spec, &base().join("rig.toml"), base());
        }
    }
});
