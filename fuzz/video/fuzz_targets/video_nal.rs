//! H.264 NAL parsing: Annex-B splitting, avcC records and length-prefixed samples.
#![no_main]
use fringecast_video::nal;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for n in nal::split_annexb(data) {
        let _ = nal::nal_type(n);
    }
    let _ = nal::parameter_sets(data);
    let _ = nal::has_idr(data);
    // first byte: where the avcC record ends and the sample begins
    if let Some((&cut, rest)) = data.split_first() {
        let cut = (cut as usize).min(rest.len());
        let (extradata, sample) = rest.split_at(cut);
        if let Ok(cfg) = nal::parse_avcc(extradata) {
            let mut out = Vec::new();
            let _ = nal::avcc_to_annexb(sample, &cfg, true, &mut out);
            out.clear();
            let _ = nal::avcc_to_annexb(sample, &cfg, false, &mut out);
        }
    }
});
