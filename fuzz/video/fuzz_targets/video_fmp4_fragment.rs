//! fMP4 fragments (`[styp] moof mdat`, back to back: recordings after their init segment,
//! fMP4 HLS segments and LL-HLS parts) through `Fmp4Reader::read_fragment(s)`, after one of
//! four fixed, valid init segments (ours and FFmpeg's, H.264 and HEVC) picked by the first
//! byte, so that mutations reach the fragment parser.
#![no_main]
use std::sync::OnceLock;

use fringecast_video::{Fmp4Limits, Fmp4Reader};
use libfuzzer_sys::fuzz_target;

const INITS: [&[u8]; 4] = [
    include_bytes!("../inits/rec_h264.mp4"),
    include_bytes!("../inits/rec_hevc.mp4"),
    include_bytes!("../inits/ffmpeg_h264.mp4"),
    include_bytes!("../inits/ffmpeg_hevc.mp4"),
];

fn limits() -> Fmp4Limits {
    Fmp4Limits {
        max_fragment_bytes: 1 << 20,
        max_samples: 4096,
        ..Fmp4Limits::default()
    }
}

fn readers() -> &'static Vec<Fmp4Reader> {
    static R: OnceLock<Vec<Fmp4Reader>> = OnceLock::new();
    R.get_or_init(|| {
        INITS
            .iter()
            .map(|i| Fmp4Reader::parse(i, &limits()).expect("a valid init segment"))
            .collect()
    })
}

fuzz_target!(|data: &[u8]| {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    let reader = &readers()[pick as usize % INITS.len()];
    let mut out = Vec::new();
    if let Ok(info) = reader.read_fragment(bytes, &mut out) {
        assert!(info.bytes <= bytes.len());
        assert_eq!(info.frames, out.len());
    }
    out.clear();
    if let Ok(infos) = reader.read_fragments(bytes, &mut out) {
        assert_eq!(infos.iter().map(|i| i.bytes).sum::<usize>(), bytes.len());
    }
});
