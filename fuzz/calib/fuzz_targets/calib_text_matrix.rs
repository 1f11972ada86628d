//! Plain text matrices (`import::parse_text_matrix`) and what is built from them: intrinsics,
//! poses and the decomposition of a 3×4 projection matrix.
#![no_main]
use fringecast_calib::import;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(m) = import::parse_text_matrix("fuzz", text) else {
        return;
    };
    assert_eq!(m.data.len(), m.rows * m.cols);
    let _ = import::intrinsics("fuzz", &m, None, (640, 480));
    let _ = import::pose("fuzz", &m);
    let _ = import::rotation("fuzz", &m);
    let _ = import::translation("fuzz", &m);
    let _ = import::decompose_projection("fuzz", &m);
});
