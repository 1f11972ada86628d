//! PLY point clouds (`ply::decode_ply`).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((xyz, rgb)) = fringecast_io::ply::decode_ply(data) {
        assert!(rgb.is_empty() || rgb.len() == xyz.len());
    }
});
