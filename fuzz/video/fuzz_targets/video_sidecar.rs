//! The frame-header sidecar JSON next to HLS playlists (`hls::find_frame_header`).
#![no_main]
use fringecast_video::hls;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = hls::find_frame_header(data, 64 << 10);
});
