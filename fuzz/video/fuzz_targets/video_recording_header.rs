//! The MP4 recording header (`RecordingHeader::from_json`, the JSON in the MP4 metadata).
#![no_main]
use fringecast_codec::Limits;
use fringecast_video::RecordingHeader;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = RecordingHeader::from_json(data, &Limits::default());
});
