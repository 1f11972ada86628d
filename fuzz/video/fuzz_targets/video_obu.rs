//! AV1 OBU parsing (`obu`): splitting a temporal unit, finding its sequence header, the
//! sequence header's fields (`SequenceInfo::parse`, `codec_string`), and inserting a sequence
//! header before a key frame (`with_sequence_header`).
#![no_main]
use fringecast_video::obu;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(obus) = obu::split(data) {
        assert_eq!(
            obus.iter().map(|o| o.bytes.len()).sum::<usize>(),
            data.len()
        );
        for o in &obus {
            assert!(o.kind < 16 && o.payload.len() <= o.bytes.len());
            if o.kind == obu::OBU_SEQUENCE_HEADER {
                let _ = obu::SequenceInfo::parse(o.payload);
            }
        }
    }
    let _ = obu::codec_string(data);
    let _ = obu::SequenceInfo::parse(data);
    if let Ok(Some(seq)) = obu::sequence_header(data) {
        let mut out = Vec::new();
        if obu::with_sequence_header(data, seq, true, &mut out).is_ok() {
            assert!(out.len() >= data.len());
        }
    }
    // the first OBU as the sequence header inserted into the rest
    if let Some(&first) = data.first() {
        let cut = (first as usize).min(data.len());
        let (seq, tu) = data.split_at(cut);
        let mut out = Vec::new();
        if obu::with_sequence_header(tu, seq, true, &mut out).is_ok() {
            assert!(out.len() == tu.len() || out.len() == tu.len() + seq.len());
        }
    }
});
