//! HLS media playlists with their init segment (`hls::parse_media_playlist`: MPEG-TS or fMP4
//! after `EXT-X-MAP`, Low-Latency HLS tags skipped), at most 64 entries (asserted).
#![no_main]
use fringecast_video::hls;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(p) = hls::parse_media_playlist(text, 64) {
            assert!(!p.entries.is_empty() && p.entries.len() <= 64);
            for e in &p.entries {
                assert!(e.duration.is_finite() && e.duration >= 0.0);
                assert!(!e.uri.contains("://") && !e.uri.starts_with('/'));
            }
            if let Some(m) = &p.map {
                assert!(!m.contains("://") && !m.starts_with('/'));
            }
        }
    }
});
