//! The `video_ts` target: `fringecast_fuzzing::video_ts` (crates/fuzzing) on every input,
//! through a temporary folder of this process (the HLS source opens files); the replay test of
//! that crate runs the same function over the committed corpus.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = std::env::temp_dir().join(format!("fringecast-fuzz-ts-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_ok() {
        fringecast_fuzzing::video_ts(data, &dir);
    }
});
