//! `H×W×3` float32 NPY bytes (`npy::decode_xyz`, what `npy::read_xyz` reads a file with).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((w, h, v)) = fringecast_io::npy::decode_xyz(data) {
        assert_eq!(v.len(), w * h * 3);
    }
});
