//! `capture.json` manifests: parsed and validated as `CaptureFolder::open` does, then every
//! image path the manifest names is formed.
#![no_main]
use fringecast_io::CaptureManifest;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if data.len() > 1 << 20 {
        return;
    }
    let Ok(m) = serde_json::from_slice::<CaptureManifest>(data) else {
        return;
    };
    if m.validate().is_ok() {
        let _ = m.images_per_frame();
    }
});
