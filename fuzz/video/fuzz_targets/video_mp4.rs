//! The `video_mp4` target: `fringecast_fuzzing::video_mp4` (crates/fuzzing) on every input,
//! through a temporary file of this process (FFmpeg's demuxer opens paths); the replay test of
//! that crate runs the same function over the committed corpus.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("fringecast-fuzz-{}.mp4", std::process::id()));
    fringecast_fuzzing::video_mp4(data, &path);
});
