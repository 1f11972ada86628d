//! The `video_hls` target: `fringecast_fuzzing::video_hls` (crates/fuzzing) on every input; the replay
//! test of that crate runs the same function over the committed corpus.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    fringecast_fuzzing::video_hls(data);
});
