//! Fragmented MP4 recordings read by our own reader (`fmp4`): the whole file through
//! `Fmp4File::from_reader` (init segment: `Fmp4Reader::parse`), its fragments through
//! `read_fragments`, and `recover_from` (the torn-file path of `fringecast recover`).
#![no_main]
use std::io::Cursor;

use fringecast_codec::Limits;
use fringecast_video::fmp4::recover_from;
use fringecast_video::{Fmp4File, Fmp4Limits, Fmp4Reader};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let limits = Fmp4Limits {
        max_init_bytes: 64 << 10,
        max_fragment_bytes: 1 << 20,
        max_samples: 4096,
        max_depth: 16,
        header: Limits::default(),
    };
    let _ = Fmp4Reader::parse(data, &limits);
    let Ok(file) = Fmp4File::from_reader(Cursor::new(data), "fuzz.mp4", &limits) else {
        return;
    };
    let init_end = file.good_bytes() as usize;
    assert!(init_end <= data.len());
    let mut out = Vec::new();
    if let Ok(infos) = file.reader().read_fragments(&data[init_end..], &mut out) {
        assert_eq!(
            infos.iter().map(|i| i.bytes).sum::<usize>(),
            data.len() - init_end
        );
        assert!(infos
            .iter()
            .all(|i| i.frames <= limits.max_samples as usize));
    }
    if let Ok(r) = recover_from(file) {
        assert_eq!(r.good_bytes + r.torn_tail_bytes, data.len() as u64);
        assert!(r.good_bytes as usize >= init_end);
    }
});
