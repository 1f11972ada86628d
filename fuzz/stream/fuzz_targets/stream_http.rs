//! What the server's own code parses from an HTTP request head (hyper parses the rest): the
//! path check before routing (`bad_path`), route parameters (`valid_param`), the HLS file
//! names (`HlsFile::parse`: `seg_N.ts`, `seg_N.m4s`, `part_N_K.m4s`, `init_N.mp4`), the
//! Low-Latency HLS query (`blocking_params`: `_HLS_msn`, `_HLS_part`) and the `Range` header
//! (`byte_range`, over a length taken from the first 8 bytes).
#![no_main]
use fringecast_stream::hub::{part_uri, segment_uri, HlsFile};
use fringecast_stream::server::{bad_path, blocking_params, byte_range, valid_param};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let (len, rest) = match data.split_first_chunk::<8>() {
        Some((l, r)) => (u64::from_le_bytes(*l) >> (l[0] % 64), r),
        None => (0, data),
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let _ = bad_path(text);
    let _ = valid_param(text);
    // a parsed name's own (canonical) spelling parses back to the same file
    if let Some(f) = HlsFile::parse(text) {
        let canonical = match f {
            HlsFile::Segment(n, format) => segment_uri(n, format),
            HlsFile::Part(n, k) => part_uri(n, k),
            HlsFile::Map(n) => format!("init_{n}.mp4"),
        };
        assert_eq!(HlsFile::parse(&canonical), Some(f), "{text:?}");
        assert!(text.len() >= canonical.len());
    }
    if let Ok(Some((_, part))) = blocking_params(Some(text)) {
        assert!(part.is_none() || text.contains("_HLS_part"));
    }
    if let Ok(Some((a, b))) = byte_range(Some(text), len) {
        assert!(a <= b && b < len, "range {a}-{b} of {len}");
    }
});
