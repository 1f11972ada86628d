//! MPEG-TS segments read by `decode` from an HLS playlist (`HlsSource`, FFmpeg's demuxer),
//! from a temporary folder since the source opens files.
#![no_main]
use fringecast_video::hls::{HlsEntry, HlsSource};
use fringecast_video::AccessUnitSource;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let dir = std::env::temp_dir().join(format!("fringecast-fuzz-ts-{}", std::process::id()));
    if std::fs::create_dir_all(&dir).is_err() || std::fs::write(dir.join("seg_0.ts"), data).is_err()
    {
        return;
    }
    let entries = [HlsEntry {
        sequence: 0,
        uri: "seg_0.ts".into(),
        duration: 1.0,
    }];
    let mut src = HlsSource::new(&dir, &entries);
    for _ in 0..64 {
        match src.next_access_unit() {
            Ok(Some(_)) => {}
            _ => break,
        }
    }
});
