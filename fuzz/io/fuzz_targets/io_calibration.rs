//! Calibration JSON (`rig.json`, `calibration.json`): parsed and validated as
//! `fringecast_io::read_calibration` does.
#![no_main]
use fringecast_core::Calibration;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(c) = serde_json::from_slice::<Calibration>(data) {
        let _ = c.validate();
    }
});
