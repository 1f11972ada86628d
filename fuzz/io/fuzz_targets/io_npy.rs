//! `H×W×3` float32 NPY files (`npy::read_xyz`), from a temporary file since it opens paths.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("fringecast-fuzz-{}.npy", std::process::id()));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    if let Ok((w, h, v)) = fringecast_io::npy::read_xyz(&path) {
        assert_eq!(v.len(), w * h * 3);
    }
    let _ = std::fs::remove_file(&path);
});
