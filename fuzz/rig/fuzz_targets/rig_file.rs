//! The `rig_file` target: `fringecast_fuzzing::rig_file` (crates/fuzzing) on every input, in a
//! temporary folder of this process holding the fixed `rig.json`; the replay test of that crate
//! runs the same function over the committed corpus.
#![no_main]
use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

fn folder() -> &'static PathBuf {
    static D: OnceLock<PathBuf> = OnceLock::new();
    D.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("fringecast-fuzz-rig-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("a temporary folder");
        std::fs::write(d.join("rig.json"), fringecast_fuzzing::RIG_JSON).expect("rig.json");
        d
    })
}

fuzz_target!(|data: &[u8]| {
    fringecast_fuzzing::rig_file(data, folder());
});
