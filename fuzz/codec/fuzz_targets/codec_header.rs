//! The frame header / codec parameters JSON (`FrameHeader::from_json`).
#![no_main]
use fringecast_codec::FrameHeader;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(h) = FrameHeader::from_json(data, 64 << 10) {
        // what was accepted writes back and reads back
        let again = FrameHeader::from_json(&h.to_json(), 1 << 20);
        assert!(again.is_ok(), "{again:?}");
    }
});
