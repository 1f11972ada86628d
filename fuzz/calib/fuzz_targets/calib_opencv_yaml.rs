//! OpenCV FileStorage calibrations (YAML/XML text, read in memory by OpenCV).
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = fringecast_calib::from_opencv_yaml(text);
    }
});
