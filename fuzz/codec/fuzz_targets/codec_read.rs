//! `fringecast_codec::read` on outside PNG/JPEG frame bytes (with the embedded header), under
//! the default limits and under tight ones.
#![no_main]
use fringecast_codec::{read, Limits};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = read(data, &Limits::default());
    let tight = Limits {
        max_pixels: 1 << 16,
        max_header_bytes: 4 << 10,
    };
    if let Ok((_, img)) = read(data, &tight) {
        assert!((img.width as u64) * (img.height as u64) <= tight.max_pixels);
    }
});
