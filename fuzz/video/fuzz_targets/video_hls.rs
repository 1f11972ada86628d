//! HLS media playlists read by `decode` (`hls::parse_playlist`).
#![no_main]
use fringecast_video::hls;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(entries) = hls::parse_playlist(text, 64) {
            assert!(entries.len() <= 64);
        }
    }
});
