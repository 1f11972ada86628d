//! MP4 recordings through FFmpeg's demuxer (`Mp4Reader::open` and reading every access
//! unit), from a temporary file since the reader opens paths.
#![no_main]
use fringecast_codec::Limits;
use fringecast_video::{AccessUnitSource, Mp4Reader};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("fringecast-fuzz-{}.mp4", std::process::id()));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    if let Ok(mut r) = Mp4Reader::open(&path, &Limits::default()) {
        for _ in 0..64 {
            match r.next_access_unit() {
                Ok(Some(_)) => {}
                _ => break,
            }
        }
    }
    let _ = std::fs::remove_file(&path);
});
