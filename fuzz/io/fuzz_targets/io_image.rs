//! Captured images: PNG, BMP and TIFF bytes (`image::decode_any`) under a 4 MiB sample limit.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = fringecast_io::image::decode_any(Path::new("fuzz.img"), data, 4 << 20);
});
