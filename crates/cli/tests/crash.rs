//! `fringecast serve --record rec.mp4` killed with SIGKILL mid-way (as a power cut or the OOM
//! killer would): the file under the target name decodes back to every frame but those of
//! about the last second, bit-exact with the frames a WebSocket client received from the
//! same server at the same time; `fringecast recover` reports it and `--repair` cuts its torn
//! tail; `fringecast decode` reads it as it is.
#![cfg(feature = "video")]

use std::collections::BTreeMap;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use fringecast_codec::EncodedImage;
use fringecast_stream::protocol::{parse_au_header, InitMessage, FLAG_CONFIG, FLAG_KEY};
use fringecast_video::{Fmp4File, Fmp4Limits, H264Decoder, VideoReader};

#[test]
fn a_recording_killed_mid_way_decodes_to_all_but_its_last_second_bit_exact() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = tmp.path().join("rec.mp4");
    let (mut child, addr) = fringecast_testkit::serve::spawn(
        Command::new(env!("CARGO_BIN_EXE_fringecast"))
            .args(["serve", "--listen", "127.0.0.1:0", "--source", "sim:sphere"])
            .args(["--loop-frames", "2", "--record", rec.to_str().unwrap()])
            .stderr(Stdio::null()),
    );

    // a low-latency client records what the server sends
    let (mut ws, _) = tungstenite::connect(format!("ws://{addr}/ws/sphere")).unwrap();
    let init: InitMessage = serde_json::from_str(ws.read().unwrap().to_text().unwrap()).unwrap();
    ws.send(tungstenite::Message::Text(
        r#"{"type":"subscribe","channel":"lowlatency"}"#.into(),
    ))
    .unwrap();
    let vcfg: fringecast_video::VideoConfig =
        serde_json::from_value(init.codec["video"].clone()).unwrap();
    let g = init.encoding.layout.geometry(init.width, init.height);
    let mut sent: Vec<(i64, Vec<u8>)> = Vec::new();
    let t = Instant::now();
    // about 4 s of units from a key frame on (on a slow machine: at least 90 units)
    while t.elapsed() < Duration::from_secs(4) || sent.len() < 90 {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "the server sends too little"
        );
        let m = ws.read().unwrap();
        if let tungstenite::Message::Binary(b) = m {
            let (flags, index, _) = parse_au_header(&b).unwrap();
            if flags & FLAG_CONFIG != 0 || (sent.is_empty() && flags & FLAG_KEY == 0) {
                continue;
            }
            sent.push((vcfg.pts_of(index), b[24..].to_vec()));
        }
    }
    // SIGKILL: nothing runs after it, no finishing
    child.kill().unwrap();
    child.wait().unwrap();
    drop(ws);

    // no temporaries: only the target
    let names: Vec<String> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names, vec!["rec.mp4".to_string()]);

    // the recording decodes up to its last complete fragment
    let f = Fmp4File::open(&rec, &Fmp4Limits::default()).unwrap();
    let header = f
        .header()
        .expect("the init segment carries the header")
        .clone();
    assert_eq!(header.frame.params, init.encoding);
    assert_eq!(header.frame.calibration.as_ref(), Some(&init.calibration));
    let mut reader = VideoReader::new(f, &g).unwrap();
    let mut recorded = BTreeMap::new();
    let mut img = EncodedImage::default();
    while let Some(pts) = reader.next_image(&mut img).unwrap() {
        recorded.insert(pts, img.data.clone());
    }
    let decoded = decode_units(&g, &sent);
    assert_eq!(decoded.len(), sent.len(), "every sent unit decodes");
    let last_sent = *decoded.keys().last().unwrap();
    // one second of ticks, and the longest gap between two sent frames of slack (a fragment
    // is cut at the first frame at or past 1 s; a loaded machine drops frames at capture)
    let keys: Vec<i64> = decoded.keys().copied().collect();
    let gap = keys
        .windows(2)
        .map(|w| w[1] - w[0])
        .max()
        .unwrap_or(0)
        .max(vcfg.pts_of(1) - vcfg.pts_of(0));
    let second = fringecast_video::CLOCK_HZ + gap;
    let mut lost = 0;
    for (pts, pic) in &decoded {
        match recorded.get(pts) {
            Some(r) => assert!(r == pic, "frame at pts {pts} differs from what was sent"),
            None => {
                assert!(
                    *pts > last_sent - second,
                    "frame at pts {pts} ({} s before the last sent) is not in the recording",
                    (last_sent - pts) as f64 / fringecast_video::CLOCK_HZ as f64
                );
                lost += 1;
            }
        }
    }
    assert!(
        decoded.len() - lost >= 60,
        "{lost} of {} sent frames lost",
        decoded.len()
    );
    eprintln!(
        "kill -9: {} frames sent, {} in the recording, {lost} sent frames lost (the fragment \
         being built)",
        decoded.len(),
        recorded.len()
    );

    // `recover` reports it; `--repair` leaves a file that ends at its last complete fragment
    let o = Command::new(env!("CARGO_BIN_EXE_fringecast"))
        .arg("recover")
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        text.contains(&format!("{} frame(s)", recorded.len())),
        "{text}"
    );
    let o = Command::new(env!("CARGO_BIN_EXE_fringecast"))
        .args(["recover", "--repair"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(o.status.success());
    let r = fringecast_video::recover(&rec, &Fmp4Limits::default()).unwrap();
    assert_eq!(r.torn_tail_bytes, 0);
    assert_eq!(r.good_bytes, std::fs::metadata(&rec).unwrap().len());
    assert_eq!(r.access_units.len(), recorded.len());

    // cut inside its last fragment: recover reports one fragment less and the torn tail
    let cut = tmp.path().join("cut.mp4");
    let bytes = std::fs::read(&rec).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() - 7]).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_fringecast"))
        .arg("recover")
        .arg(&cut)
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        text.contains(&format!(
            "{} complete fragment(s)",
            r.complete_fragments - 1
        )),
        "{text}"
    );
    assert!(!text.contains("torn tail 0 byte(s)"), "{text}");
}

/// Decode Annex-B units (from a key frame on) to pictures keyed by timestamp.
fn decode_units(
    g: &fringecast_codec::LayoutGeometry,
    units: &[(i64, Vec<u8>)],
) -> BTreeMap<i64, Vec<u8>> {
    let mut dec = H264Decoder::new(g).unwrap();
    let mut out = BTreeMap::new();
    let mut img = EncodedImage::default();
    for (pts, data) in units {
        dec.send(data, *pts).unwrap();
        while let Some(p) = dec.receive(&mut img).unwrap() {
            out.insert(p, img.data.clone());
        }
    }
    dec.send_eof().unwrap();
    while let Some(p) = dec.receive(&mut img).unwrap() {
        out.insert(p, img.data.clone());
    }
    out
}
