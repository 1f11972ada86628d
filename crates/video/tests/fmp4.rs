//! Fragmented MP4 (CMAF): H.264 from our encoder and HEVC from the ffmpeg command line are
//! muxed into init + fragments that ffprobe/ffmpeg read and decode exactly like the raw
//! stream; our reader round-trips the access units; recordings cut at any byte recover
//! exactly their complete fragments; bad boxes and write errors fail clearly.

mod common;
use std::io::Cursor;
use std::path::Path;
use std::process::Command;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use fringecast_codec::*;
use fringecast_testkit::*;
use fringecast_video::fmp4::*;
use fringecast_video::nal::split_annexb;
use fringecast_video::*;

use common::sequence;

struct Stream {
    images: Vec<EncodedImage>,
    aus: Vec<AccessUnit>,
    track: TrackConfig,
    header: RecordingHeader,
    geometry: LayoutGeometry,
}

fn stream(layout: FrameLayout, n: usize, f: impl FnOnce(&mut VideoConfig)) -> Stream {
    let (enc, images) = sequence(layout, n);
    let g = enc.geometry().clone();
    let mut cfg = VideoConfig::for_layout(&g, 30.0, VideoMode::Lossless);
    cfg.preset = "ultrafast".into();
    f(&mut cfg);
    let mut venc = H264Encoder::new(&cfg).expect("libx264");
    let mut aus = Vec::new();
    for (i, img) in images.iter().enumerate() {
        venc.encode(img, cfg.pts_of(i as u64), &mut aus)
            .expect("H.264 encode");
    }
    venc.flush(&mut aus).expect("H.264 flush");
    let header = RecordingHeader::new(
        FrameHeader {
            params: enc.params().clone(),
            calibration: Some(rig_scaled(4)),
        },
        cfg,
    );
    Stream {
        images,
        aus,
        track: TrackConfig::h264(&venc),
        header,
        geometry: g,
    }
}

fn mux(s: &Stream, opts: MuxOptions) -> (Vec<u8>, Vec<Fragment>) {
    let mut m = Fmp4Muxer::with_options(s.track.clone(), opts).expect("muxer");
    let init = m.init_segment(Some(&s.header));
    let mut frags = Vec::new();
    for au in &s.aus {
        m.push(au).expect("mux push");
        while let Some(f) = m.fragment() {
            frags.push(f);
        }
    }
    frags.extend(m.finish().expect("mux finish"));
    (init, frags)
}

fn file_of(init: &[u8], frags: &[Fragment]) -> Vec<u8> {
    let mut v = init.to_vec();
    for f in frags {
        v.extend_from_slice(&f.bytes);
    }
    v
}

fn tool(name: &str, args: &[&str]) -> Vec<u8> {
    let out = Command::new(name)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{name} (scripts/install-deps.sh installs ffmpeg): {e}"));
    assert!(
        out.status.success(),
        "{name} {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

fn ffprobe_frames(path: &Path) -> (String, u64) {
    let p = path.display().to_string();
    let out = tool(
        "ffprobe",
        &[
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-count_frames",
            "-show_entries",
            "stream=codec_name,nb_read_frames",
            "-of",
            "csv=p=0",
            &p,
        ],
    );
    let text = String::from_utf8(out).expect("ffprobe output is UTF-8");
    let line = text.lines().next().unwrap_or("").to_string();
    let (codec, n) = line.split_once(',').unwrap_or((&line, "0"));
    (codec.to_string(), n.trim().parse().unwrap_or(0))
}

/// ffmpeg's per-frame MD5s of the decoded pictures (the hash column of `framemd5`).
fn framemd5(path: &Path, input_format: Option<&str>) -> Vec<String> {
    let p = path.display().to_string();
    let mut args = vec!["-v", "error"];
    if let Some(f) = input_format {
        args.extend(["-f", f]);
    }
    args.extend([
        "-i",
        &p,
        "-map",
        "0:v:0",
        "-vsync",
        "passthrough",
        "-f",
        "framemd5",
        "-",
    ]);
    let text = String::from_utf8(tool("ffmpeg", &args)).expect("ffmpeg output is UTF-8");
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| l.rsplit(',').next().unwrap_or("").trim().to_string())
        .collect()
}

fn read_all<S: AccessUnitSource>(source: S, g: &LayoutGeometry) -> Vec<EncodedImage> {
    let mut r = VideoReader::new(source, g).expect("video reader");
    let mut out = Vec::new();
    let mut img = EncodedImage::default();
    while r.next_image(&mut img).expect("decode").is_some() {
        out.push(img.clone());
    }
    out
}

fn limits() -> Fmp4Limits {
    Fmp4Limits::default()
}

#[test]
fn h264_fragments_are_read_by_ffmpeg_and_round_trip_bit_exactly() {
    let s = stream(FrameLayout::LumaTiles, 10, |c| {
        c.pixel = PixelMode::Gray;
        c.keyint = 4;
    });
    let (init, frags) = mux(&s, MuxOptions::default());
    // One fragment per GOP.
    assert_eq!(
        frags.iter().map(|f| f.frames).collect::<Vec<_>>(),
        [4, 4, 2]
    );
    assert_eq!(
        frags.iter().map(|f| f.sequence).collect::<Vec<_>>(),
        [1, 2, 3]
    );
    assert!(frags.iter().all(|f| f.key));
    assert_eq!(
        frags.iter().map(|f| f.first_pts).collect::<Vec<_>>(),
        [0, 12000, 24000]
    );
    assert_eq!(frags[0].duration, 12000);
    assert_eq!(frags[2].duration, 6000);
    assert!(init.windows(4).any(|w| w == b"avcC") && init.windows(4).any(|w| w == b"mvex"));

    let annexb: usize = s.aus.iter().map(|a| a.data.len()).sum();
    let fragments: usize = frags.iter().map(|f| f.bytes.len()).sum();
    eprintln!(
        "init segment {} bytes ({} of them the header JSON); fragments {fragments} bytes for \
         {annexb} bytes of Annex-B access units",
        init.len(),
        s.header.to_json().len()
    );
    // Our reader: the access units exactly (AUD, SPS/PPS on key frames, slices).
    let r = Fmp4Reader::parse(&init, &limits()).unwrap();
    assert_eq!(r.header(), Some(&s.header));
    assert_eq!(r.codec(), VideoCodec::H264);
    let mut back = Vec::new();
    for f in &frags {
        let info = r.read_fragment(&f.bytes, &mut back).unwrap();
        assert_eq!(
            (info.sequence, info.frames, info.key),
            (f.sequence, f.frames, f.key)
        );
        assert_eq!(info.bytes, f.bytes.len());
    }
    assert_eq!(back, s.aus, "access units round-trip bit-exactly");

    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("rec.mp4");
    std::fs::write(&path, file_of(&init, &frags)).unwrap();
    // ffprobe reads every frame, and the header as a format tag.
    assert_eq!(ffprobe_frames(&path), ("h264".to_string(), 10));
    let p = path.display().to_string();
    let tag = tool(
        "ffprobe",
        &[
            "-v",
            "error",
            "-show_entries",
            "format_tags=fringecast",
            "-of",
            "default=nw=1:nk=1",
            &p,
        ],
    );
    assert_eq!(String::from_utf8(tag).unwrap().trim(), s.header.to_json());
    // ffmpeg decodes the lossless input exactly (gray: the samples are the image bytes) …
    let raw = tool(
        "ffmpeg",
        &[
            "-v", "error", "-i", &p, "-f", "rawvideo", "-pix_fmt", "gray", "-",
        ],
    );
    let want: Vec<u8> = s
        .images
        .iter()
        .flat_map(|i| i.data.iter().copied())
        .collect();
    assert_eq!(raw.len(), want.len());
    assert!(
        raw == want,
        "ffmpeg's decode of the fMP4 is the lossless input"
    );
    // … and the same pictures as from the raw Annex-B stream.
    let h264 = tmp.path().join("rec.h264");
    std::fs::write(
        &h264,
        s.aus
            .iter()
            .flat_map(|a| a.data.clone())
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    let a = framemd5(&path, None);
    assert_eq!(a.len(), 10);
    assert_eq!(a, framemd5(&h264, Some("h264")));
    // Our decode through the file reader, and through FFmpeg's demuxer (Mp4Reader).
    let f = Fmp4File::open(&path, &limits()).unwrap();
    assert_eq!(read_all(f, &s.geometry), s.images);
    let m = Mp4Reader::open(&path, &Limits::default()).unwrap();
    assert_eq!(m.header(), &s.header);
    assert_eq!(read_all(m, &s.geometry), s.images);
    // A clean file has no tail.
    let rec = recover(&path, &limits()).unwrap();
    assert_eq!((rec.complete_fragments, rec.torn_tail_bytes), (3, 0));
    assert!(rec.tail.is_none());
    assert_eq!(rec.access_units, s.aus);
}

#[test]
fn our_recordings_remuxed_by_ffmpeg_in_every_mp4_layout_still_open_and_round_trip() {
    // Mp4Reader walks every box and table before FFmpeg sees the file: the layouts the ffmpeg
    // command line writes (moov first or last, fragmented with and without an empty moov,
    // with a movie fragment index `mfra`/`tfra`, one moof per track) must all pass it.
    let s = stream(FrameLayout::Paper, 10, |_| {});
    let (init, frags) = mux(&s, MuxOptions::default());
    let tmp = tempfile::tempdir().unwrap();
    let ours = tmp.path().join("rec.mp4");
    std::fs::write(&ours, file_of(&init, &frags)).unwrap();
    let src = ours.display().to_string();
    let mut walked_mfra = false;
    for flags in [
        "use_metadata_tags",
        "use_metadata_tags+faststart",
        "use_metadata_tags+frag_keyframe+empty_moov",
        "use_metadata_tags+frag_keyframe+empty_moov+default_base_moof",
        "use_metadata_tags+frag_keyframe+separate_moof+omit_tfhd_offset",
        "use_metadata_tags+frag_keyframe+global_sidx",
    ] {
        let out = tmp
            .path()
            .join(format!("remux-{}.mp4", flags.replace('+', "-")));
        let o = out.display().to_string();
        tool(
            "ffmpeg",
            &[
                "-v",
                "error",
                "-i",
                &src,
                "-c",
                "copy",
                "-map_metadata",
                "0",
                "-movflags",
                flags,
                "-y",
                &o,
            ],
        );
        walked_mfra |= std::fs::read(&out)
            .unwrap()
            .windows(4)
            .any(|w| w == b"tfra");
        let m = Mp4Reader::open(&out, &Limits::default())
            .unwrap_or_else(|e| panic!("-movflags {flags}: {e}"));
        assert_eq!(m.header(), &s.header, "-movflags {flags}");
        assert_eq!(read_all(m, &s.geometry), s.images, "-movflags {flags}");
    }
    assert!(walked_mfra, "no layout wrote a movie fragment index (tfra)");
}

#[test]
fn b_frames_keep_their_presentation_times() {
    let s = stream(FrameLayout::LumaTilesDual, 14, |c| {
        c.mode = VideoMode::Crf(20);
        c.pixel = PixelMode::Gray10;
        c.keyint = 4;
        c.preset = "medium".into();
    });
    assert!(s.aus.iter().any(|a| a.pts != a.dts), "B-frames expected");
    // x264's later key frames here are non-IDR I pictures with a recovery point SEI.
    assert!(s.aus[4].key && !fringecast_video::nal::has_idr(&s.aus[4].data));
    let shift = s.aus[0].pts - s.aus[0].dts;
    assert!(shift > 0);
    let (init, frags) = mux(&s, MuxOptions::default());
    // Negative composition offsets: trun version 1.
    assert!(frags.iter().any(|f| {
        let i = f.bytes.windows(4).position(|w| w == b"trun").unwrap();
        f.bytes[i + 4] == 1
    }));
    let r = Fmp4Reader::parse(&init, &limits()).unwrap();
    let mut back = Vec::new();
    r.read_fragments(&file_of(&[], &frags), &mut back).unwrap();
    assert_eq!(back.len(), s.aus.len());
    for (b, a) in back.iter().zip(&s.aus) {
        assert_eq!((&b.data, b.pts, b.key), (&a.data, a.pts, a.key));
        assert_eq!(
            b.dts,
            a.dts + shift,
            "decode timeline shifted by the B-frame delay"
        );
    }
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("b.mp4");
    std::fs::write(&path, file_of(&init, &frags)).unwrap();
    assert_eq!(ffprobe_frames(&path), ("h264".to_string(), 14));
    // ffmpeg sees the access units' presentation times, in decoding order, up to one
    // constant: its MP4 demuxer shifts negative composition offsets to make pts ≥ dts
    // (players following ISO/IEC 14496-12 use decode time + offset, i.e. our pts).
    let p = path.display().to_string();
    let out = tool(
        "ffprobe",
        &[
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            "packet=pts",
            "-of",
            "csv=p=0",
            &p,
        ],
    );
    let pts: Vec<i64> = String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| l.trim().parse().unwrap())
        .collect();
    let c = pts[0] - s.aus[0].pts;
    assert!((0..=shift).contains(&c), "ffmpeg's shift {c}");
    assert_eq!(pts, s.aus.iter().map(|a| a.pts + c).collect::<Vec<_>>());
    let h264 = tmp.path().join("b.h264");
    std::fs::write(
        &h264,
        s.aus
            .iter()
            .flat_map(|a| a.data.clone())
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    assert_eq!(framemd5(&path, None), framemd5(&h264, Some("h264")));
    let f = Fmp4File::open(&path, &limits()).unwrap();
    assert_eq!(read_all(f, &s.geometry).len(), 14);
}

#[test]
fn ll_hls_parts_are_independent_only_at_key_frames() {
    let s = stream(FrameLayout::LumaTiles, 10, |c| {
        c.mode = VideoMode::Crf(24);
        c.keyint = 5;
        c.zerolatency = true;
    });
    // Parts of 2 frames (200 ms at 10 fps would be 2 frames; here 66 ms at 30 fps).
    let (init, parts) = mux(
        &s,
        MuxOptions {
            part_ticks: Some(6000),
            styp: true,
            bounded_parts: false,
        },
    );
    assert_eq!(
        parts.iter().map(|p| p.frames).collect::<Vec<_>>(),
        [2, 2, 1, 2, 2, 1]
    );
    assert_eq!(
        parts.iter().map(|p| p.key).collect::<Vec<_>>(),
        [true, false, false, true, false, false]
    );
    assert!(parts.iter().all(|p| &p.bytes[4..8] == b"styp"));
    let r = Fmp4Reader::parse(&init, &limits()).unwrap();
    let mut back = Vec::new();
    for p in &parts {
        r.read_fragment(&p.bytes, &mut back).unwrap();
    }
    assert_eq!(back, s.aus);
    // An HLS segment = the parts of one GOP; the second segment alone after the init
    // segment decodes in ffmpeg.
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("seg1.mp4");
    std::fs::write(&path, file_of(&init, &parts[3..])).unwrap();
    assert_eq!(ffprobe_frames(&path), ("h264".to_string(), 5));
    // Manual parts.
    let mut m = Fmp4Muxer::new(s.track.clone()).unwrap();
    assert!(m.cut_part().unwrap().is_none());
    m.push(&s.aus[0]).unwrap();
    m.push(&s.aus[1]).unwrap();
    let p = m.cut_part().unwrap().unwrap();
    assert_eq!((p.frames, p.key, p.duration), (2, true, 6000));
    m.push(&s.aus[2]).unwrap();
    let p = m.cut_part().unwrap().unwrap();
    assert_eq!((p.frames, p.key, p.first_dts), (1, false, 6000));
    // The codec string for the playlist's CODECS attribute.
    let c = s.track.codec_string().unwrap();
    assert!(c.starts_with("avc1.") && c.len() == 11, "{c}");
}

/// A sink that fails after `limit` bytes (like a full disk), counting syncs.
#[derive(Debug)]
struct Failing {
    file: std::fs::File,
    written: u64,
    limit: u64,
    syncs: Arc<AtomicUsize>,
    truncate_fails: bool,
}

impl RecordSink for Failing {
    fn append(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        use std::io::Write;
        let room = self.limit.saturating_sub(self.written) as usize;
        let n = room.min(bytes.len());
        self.file.write_all(&bytes[..n])?;
        self.written += n as u64;
        if n < bytes.len() {
            return Err(std::io::Error::other("No space left on device (injected)"));
        }
        Ok(())
    }
    fn sync(&mut self) -> std::io::Result<()> {
        self.syncs.fetch_add(1, Ordering::SeqCst);
        Ok(())
    }
    fn truncate(&mut self, len: u64) -> std::io::Result<()> {
        if self.truncate_fails {
            return Err(std::io::Error::other("truncate refused (injected)"));
        }
        self.written = len;
        RecordSink::truncate(&mut self.file, len)
    }
}

fn small_stream() -> Stream {
    stream(FrameLayout::LumaTiles, 12, |c| {
        c.mode = VideoMode::Crf(30);
        c.keyint = 3;
        c.zerolatency = true;
    })
}

#[test]
fn a_recording_cut_at_any_byte_recovers_exactly_its_complete_fragments() {
    let s = small_stream();
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("rec.mp4");
    let mut rec = Fmp4Recorder::create(
        &path,
        &s.header,
        s.track.clone(),
        RecorderOptions::default(),
    )
    .unwrap();
    let mut ends = vec![rec.stats().bytes]; // end of init, then of each fragment
    let mut frames_at = vec![0usize];
    for au in &s.aus {
        rec.push(au).unwrap();
        if rec.stats().bytes != *ends.last().unwrap() {
            ends.push(rec.stats().bytes);
            frames_at.push(rec.stats().frames as usize);
        }
    }
    let st = rec.finish().unwrap();
    ends.push(st.bytes);
    frames_at.push(st.frames as usize);
    assert_eq!((st.fragments, st.frames), (4, 12));
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(bytes.len() as u64, st.bytes);
    let init_len = ends[0] as usize;

    let check = |cut: usize| {
        let r = Fmp4File::from_reader(Cursor::new(&bytes[..cut]), "cut", &limits());
        if cut < init_len {
            let e = r.expect_err("no init segment").to_string();
            assert!(
                e.contains("init segment") || e.contains("ftyp"),
                "cut {cut}: {e}"
            );
            return;
        }
        let got = recover_from(r.unwrap()).unwrap();
        let k = ends.iter().rposition(|&e| e as usize <= cut).unwrap();
        assert_eq!(got.complete_fragments, k, "cut at {cut}");
        assert_eq!(got.good_bytes, ends[k], "cut at {cut}");
        assert_eq!(got.torn_tail_bytes as usize, cut - ends[k] as usize);
        assert_eq!(got.tail.is_some(), cut != ends[k] as usize, "cut at {cut}");
        assert_eq!(got.access_units, s.aus[..frames_at[k]], "cut at {cut}");
        assert_eq!(got.header.as_ref(), Some(&s.header));
    };
    let last_two = ends[ends.len() - 3] as usize;
    for cut in last_two..=bytes.len() {
        check(cut);
    }
    for cut in (0..last_two).step_by(37) {
        check(cut);
    }
    // ffprobe and our decoder read a torn file up to the last complete fragment.
    let cut = (ends[2] as usize + ends[3] as usize) / 2;
    let torn = tmp.path().join("torn.mp4");
    std::fs::write(&torn, &bytes[..cut]).unwrap();
    let (codec, n) = ffprobe_frames(&torn);
    assert_eq!(codec, "h264");
    assert!(
        n >= frames_at[2] as u64 && n <= 12,
        "ffprobe read {n} frames"
    );
    let f = Fmp4File::open(&torn, &limits()).unwrap();
    let images = read_all(f, &s.geometry);
    assert_eq!(images.len(), frames_at[2]);
    // repair() cuts the tail off.
    let got = repair(&torn, &limits()).unwrap();
    assert_eq!(std::fs::metadata(&torn).unwrap().len(), got.good_bytes);
    assert_eq!(recover(&torn, &limits()).unwrap().torn_tail_bytes, 0);
}

#[test]
fn a_write_error_closes_the_recording_at_its_last_good_fragment() {
    let s = small_stream();
    // Where the fragments end when nothing fails.
    let (init, frags) = mux(&s, MuxOptions::default());
    let after_two = (init.len() + frags[0].bytes.len() + frags[1].bytes.len()) as u64;
    let tmp = tempfile::tempdir().unwrap();
    for truncate_fails in [false, true] {
        let path = tmp.path().join(format!("full_{truncate_fails}.mp4"));
        let sink = Failing {
            file: std::fs::File::create(&path).unwrap(),
            written: 0,
            limit: after_two + frags[2].bytes.len() as u64 / 2,
            syncs: Arc::new(AtomicUsize::new(0)),
            truncate_fails,
        };
        let mut rec = Fmp4Recorder::with_sink(
            sink,
            "full.mp4",
            &s.header,
            s.track.clone(),
            RecorderOptions::default(),
        )
        .unwrap();
        let mut errors = Vec::new();
        for au in &s.aus {
            if let Err(e) = rec.push(au) {
                errors.push(e.to_string());
            }
        }
        assert!(
            errors[0].contains("No space left") && errors[0].contains("2 complete fragments"),
            "{}",
            errors[0]
        );
        assert!(
            errors[1..].iter().all(|e| e.contains("is closed")),
            "{errors:?}"
        );
        assert!(rec.closed().is_some());
        assert_eq!(rec.stats().fragments, 2);
        assert!(rec.finish().is_err());
        let got = recover(&path, &limits()).unwrap();
        assert_eq!(got.complete_fragments, 2);
        assert_eq!(got.access_units, s.aus[..6]);
        let size = std::fs::metadata(&path).unwrap().len();
        if truncate_fails {
            assert!(errors[0].contains("truncate refused"), "{}", errors[0]);
            assert!(got.torn_tail_bytes > 0 && size > after_two);
        } else {
            assert_eq!((size, got.torn_tail_bytes), (after_two, 0));
        }
        let f = Fmp4File::open(&path, &limits()).unwrap();
        assert_eq!(read_all(f, &s.geometry).len(), 6);
    }
    // Sync rules: every fragment, or once per interval of media.
    for (rule, want) in [
        (SyncRule::EachFragment, 1 + 4 + 1),
        (SyncRule::Interval(18000), 1 + 2 + 1),
        (SyncRule::Never, 1),
    ] {
        let syncs = Arc::new(AtomicUsize::new(0));
        let sink = Failing {
            file: tempfile::tempfile().unwrap(),
            written: 0,
            limit: u64::MAX,
            syncs: syncs.clone(),
            truncate_fails: false,
        };
        let opts = RecorderOptions {
            sync: rule,
            fragment_ticks: None,
        };
        let mut rec = Fmp4Recorder::with_sink(sink, "x", &s.header, s.track.clone(), opts).unwrap();
        for au in &s.aus {
            rec.push(au).unwrap();
        }
        let st = rec.finish().unwrap();
        assert_eq!(st.fragments, 4);
        assert_eq!(syncs.load(Ordering::SeqCst), want, "{rule:?}");
    }
}

fn be(n: u32) -> [u8; 4] {
    n.to_be_bytes()
}

fn boxed(kind: &[u8; 4], body: &[u8]) -> Vec<u8> {
    let mut v = be(8 + body.len() as u32).to_vec();
    v.extend_from_slice(kind);
    v.extend_from_slice(body);
    v
}

#[test]
fn bad_boxes_are_errors_never_panics() {
    let s = small_stream();
    let (init, frags) = mux(&s, MuxOptions::default());
    let l = limits();
    let msg = |r: Result<Fmp4Reader, VideoError>| r.expect_err("must fail").to_string();
    assert!(msg(Fmp4Reader::parse(&[], &l)).contains("ftyp"));
    assert!(msg(Fmp4Reader::parse(b"hello world, not an mp4", &l)).contains("declares"));
    // Every truncation of the init segment.
    for cut in 0..init.len() {
        assert!(
            Fmp4Reader::parse(&init[..cut], &l).is_err(),
            "init cut at {cut}"
        );
    }
    // A 64-bit size that overflows, a size below the header.
    let mut huge = init.clone();
    huge.extend_from_slice(&be(1));
    huge.extend_from_slice(b"free");
    huge.extend_from_slice(&u64::MAX.to_be_bytes());
    assert!(msg(Fmp4Reader::parse(&huge, &l)).contains("declares"));
    let mut small = init.clone();
    small.extend_from_slice(&[0, 0, 0, 3, b'f', b'r', b'e', b'e']);
    assert!(msg(Fmp4Reader::parse(&small, &l)).contains("less than its 8-byte header"));
    // Deep nesting.
    let mut deep = boxed(b"free", &[]);
    for _ in 0..40 {
        deep = boxed(b"trak", &deep);
    }
    let mut d = init[..init.len()].to_vec();
    d.extend_from_slice(&boxed(b"moov", &deep));
    assert!(msg(Fmp4Reader::parse(&d, &l)).contains("nested more than 16 deep"));
    // Not fragmented.
    let ftyp_len = u32::from_be_bytes([init[0], init[1], init[2], init[3]]) as usize;
    let mut nf = init[..ftyp_len].to_vec();
    nf.extend_from_slice(&boxed(b"moov", &boxed(b"mvhd", &[0; 100])));
    assert!(msg(Fmp4Reader::parse(&nf, &l)).contains("not a fragmented MP4"));
    // Limits.
    let tight = Fmp4Limits {
        max_init_bytes: 100,
        ..limits()
    };
    assert!(msg(Fmp4Reader::parse(&init, &tight)).contains("above the limit"));
    let r = Fmp4Reader::parse(&init, &l).unwrap();
    let few = Fmp4Reader::parse(
        &init,
        &Fmp4Limits {
            max_samples: 2,
            ..limits()
        },
    )
    .unwrap();
    let mut out = Vec::new();
    let e = few.read_fragment(&frags[0].bytes, &mut out).unwrap_err();
    assert!(
        e.to_string().contains("samples in an fMP4 fragment is 3"),
        "{e}"
    );
    // Fragments: every truncation is an error; a sample count beyond the trun; a sample
    // size beyond the mdat.
    let f = &frags[1].bytes;
    for cut in 0..f.len() {
        let e = r.read_fragment(&f[..cut], &mut out);
        assert!(e.is_err(), "fragment cut at {cut}");
    }
    let trun = f.windows(4).position(|w| w == b"trun").unwrap();
    let mut bad = f.clone();
    bad[trun + 8..trun + 12].copy_from_slice(&be(0x4000_0000));
    let e = r.read_fragment(&bad, &mut out).unwrap_err().to_string();
    assert!(
        e.contains("above the limit") || e.contains("trun declares"),
        "{e}"
    );
    let mut bad = f.clone();
    bad[trun + 20..trun + 24].copy_from_slice(&be(0x00ff_ffff)); // first sample's size
    let e = r.read_fragment(&bad, &mut out).unwrap_err().to_string();
    assert!(e.contains("outside the mdat"), "{e}");
    // Random corruption of the init segment and of a fragment: errors or access units,
    // never a panic.
    let mut x = 0x2545_f491_4f6c_dd1du64;
    let mut rnd = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    for _ in 0..3000 {
        let mut i = init.clone();
        let mut g = f.clone();
        for _ in 0..1 + rnd() % 4 {
            let k = rnd() as usize % i.len();
            i[k] = rnd() as u8;
            let k = rnd() as usize % g.len();
            g[k] = rnd() as u8;
        }
        let _ = Fmp4Reader::parse(&i, &l);
        out.clear();
        let _ = r.read_fragment(&g, &mut out);
    }
    // The muxer refuses what avc1 cannot carry.
    let mut m = Fmp4Muxer::new(s.track.clone()).unwrap();
    let e = m.push(&s.aus[1]).unwrap_err().to_string();
    assert!(e.contains("first access unit must be a key frame"), "{e}");
    let mut au = s.aus[0].clone();
    let sps = au
        .data
        .windows(5)
        .position(|w| w == [0, 0, 0, 1, 0x67])
        .unwrap();
    au.data[sps + 6] ^= 0x01; // another SPS
    let e = m.push(&au).unwrap_err().to_string();
    assert!(e.contains("in-band parameter set"), "{e}");
    m.push(&s.aus[0]).unwrap();
    let e = m.push(&s.aus[0]).unwrap_err().to_string();
    assert!(e.contains("decoding times must increase"), "{e}");
    let mut t = s.track.clone();
    t.parameter_sets.clear();
    assert!(Fmp4Muxer::new(t)
        .unwrap_err()
        .to_string()
        .contains("an SPS and a PPS"));
}

/// HEVC access units of a raw Annex-B stream: a new one starts at a VPS/SPS/PPS/AUD/prefix
/// SEI after a picture, or at a slice with `first_slice_segment_in_pic_flag`.
fn hevc_access_units(raw: &[u8], fps: f64) -> Vec<AccessUnit> {
    let mut aus: Vec<AccessUnit> = Vec::new();
    let mut has_vcl = false;
    let ticks = (90000.0 / fps).round() as i64;
    for n in split_annexb(raw) {
        let t = hevc_nal_type(n);
        let first_slice = t < 32 && n.len() > 2 && n[2] & 0x80 != 0;
        let starts = aus.is_empty()
            || (has_vcl && (first_slice || matches!(t, 32..=35 | 39 | 41..=44 | 48..=55)));
        if starts {
            let i = aus.len() as i64;
            aus.push(AccessUnit {
                data: Vec::new(),
                pts: i * ticks,
                dts: i * ticks,
                key: false,
            });
            has_vcl = false;
        }
        let au = aus.last_mut().expect("an access unit started");
        au.data.extend_from_slice(&[0, 0, 0, 1]);
        au.data.extend_from_slice(n);
        if t < 32 {
            has_vcl = true;
        }
        if (16..=23).contains(&t) {
            au.key = true;
        }
    }
    aus
}

#[test]
fn hevc_from_the_ffmpeg_command_line_muxes_as_hvc1() {
    let tmp = tempfile::tempdir().unwrap();
    let raw_path = tmp.path().join("x.h265");
    let rp = raw_path.display().to_string();
    let have_x265 = Command::new("ffmpeg")
        .args(["-hide_banner", "-encoders"])
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).contains("libx265"))
        .unwrap_or(false);
    if !have_x265 {
        eprintln!("SKIPPED: this ffmpeg has no libx265");
        return;
    }
    tool(
        "ffmpeg",
        &[
            "-v",
            "error",
            "-y",
            "-f",
            "lavfi",
            "-i",
            "testsrc2=s=160x120:r=30",
            "-frames:v",
            "20",
            "-c:v",
            "libx265",
            "-x265-params",
            "keyint=10:min-keyint=10:bframes=0:scenecut=0:open-gop=0:log-level=error",
            "-f",
            "hevc",
            &rp,
        ],
    );
    let raw = std::fs::read(&raw_path).unwrap();
    let aus = hevc_access_units(&raw, 30.0);
    assert_eq!(aus.len(), 20);
    assert_eq!(aus.iter().filter(|a| a.key).count(), 2);
    let ps: Vec<u8> = split_annexb(&aus[0].data)
        .into_iter()
        .filter(|n| (32..=34).contains(&hevc_nal_type(n)))
        .flat_map(|n| [&[0u8, 0, 0, 1][..], n].concat())
        .collect();
    let track = TrackConfig::hevc(&ps, 30.0).unwrap();
    assert_eq!((track.width, track.height), (160, 120));
    let codec = track.codec_string().unwrap();
    assert!(codec.starts_with("hvc1.1.6.L"), "{codec}");
    let mut m = Fmp4Muxer::new(track).unwrap();
    let init = m.init_segment(None);
    let mut frags = Vec::new();
    for au in &aus {
        m.push(au).unwrap();
        frags.extend(std::iter::from_fn(|| m.fragment()));
    }
    frags.extend(m.finish().unwrap());
    assert_eq!(frags.iter().map(|f| f.frames).collect::<Vec<_>>(), [10, 10]);
    let path = tmp.path().join("x.mp4");
    std::fs::write(&path, file_of(&init, &frags)).unwrap();
    assert_eq!(ffprobe_frames(&path), ("hevc".to_string(), 20));
    let p = path.display().to_string();
    let tag = tool(
        "ffprobe",
        &[
            "-v",
            "error",
            "-show_entries",
            "stream=codec_tag_string",
            "-of",
            "csv=p=0",
            &p,
        ],
    );
    assert_eq!(String::from_utf8(tag).unwrap().trim(), "hvc1");
    assert_eq!(framemd5(&path, None), framemd5(&raw_path, Some("hevc")));
    // Our reader: the same NAL units (parameter sets back before each key frame).
    let r = Fmp4Reader::parse(&init, &limits()).unwrap();
    assert_eq!(
        (r.codec(), r.size(), r.header()),
        (VideoCodec::Hevc, (160, 120), None)
    );
    let mut back = Vec::new();
    r.read_fragments(&file_of(&[], &frags), &mut back).unwrap();
    assert_eq!(back.len(), 20);
    for (b, a) in back.iter().zip(&aus) {
        let nals = |d: &[u8]| -> Vec<Vec<u8>> {
            split_annexb(d)
                .into_iter()
                .filter(|n| hevc_nal_type(n) != 35)
                .map(<[u8]>::to_vec)
                .collect()
        };
        assert_eq!(nals(&b.data), nals(&a.data));
        assert_eq!((b.pts, b.key), (a.pts, a.key));
    }
}

/// The environment variable that makes [`kill_9_child_records_until_killed`] record.
const CHILD_ENV: &str = "FRINGECAST_FMP4_KILL_CHILD";

/// The child process of [`kill_9_during_a_recording_leaves_a_file_that_plays`] (ignored in
/// normal runs): records the small stream over and over into the file named by
/// [`CHILD_ENV`] until it is killed.
#[test]
#[ignore = "run by kill_9_during_a_recording_leaves_a_file_that_plays"]
fn kill_9_child_records_until_killed() {
    let path = std::env::var(CHILD_ENV).expect("run by the kill -9 test");
    let s = small_stream();
    let opts = RecorderOptions {
        sync: SyncRule::Never,
        fragment_ticks: None,
    };
    let mut rec = Fmp4Recorder::create(Path::new(&path), &s.header, s.track.clone(), opts).unwrap();
    let span = s.aus.len() as i64 * 3000;
    for round in 0.. {
        for au in &s.aus {
            let mut au = au.clone();
            au.pts += round * span;
            au.dts += round * span;
            rec.push(&au).unwrap();
        }
    }
}

#[test]
fn kill_9_during_a_recording_leaves_a_file_that_plays() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("killed.mp4");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "kill_9_child_records_until_killed",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, &path)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Let it write some hundred fragments, then SIGKILL it mid-stream.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(300);
    while std::fs::metadata(&path).map_or(0, |m| m.len()) < 400_000 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the recording child exited on its own"
        );
        assert!(
            std::time::Instant::now() < deadline,
            "the child wrote too little"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let got = recover(&path, &limits()).unwrap();
    let len = std::fs::metadata(&path).unwrap().len();
    eprintln!(
        "killed at {len} bytes: {} complete fragments, {} frames, torn tail {} bytes",
        got.complete_fragments,
        got.access_units.len(),
        got.torn_tail_bytes
    );
    assert!(got.complete_fragments > 10);
    assert_eq!(got.access_units.len(), 3 * got.complete_fragments);
    assert_eq!(got.good_bytes + got.torn_tail_bytes, len);
    let s = small_stream();
    assert_eq!(got.header.as_ref(), Some(&s.header));
    // Every complete fragment is the stream's next GOP, bit-exactly.
    for (i, au) in got.access_units.iter().enumerate() {
        let want = &s.aus[i % s.aus.len()];
        assert_eq!(au.data, want.data, "frame {i}");
        assert_eq!(
            au.pts,
            want.pts + (i / s.aus.len()) as i64 * 36000,
            "frame {i}"
        );
    }
    let (codec, n) = ffprobe_frames(&path);
    assert_eq!(codec, "h264");
    assert!(
        n >= got.access_units.len() as u64,
        "ffprobe read {n} frames"
    );
    let f = Fmp4File::open(&path, &limits()).unwrap();
    assert_eq!(read_all(f, &s.geometry).len(), got.access_units.len());
}

#[test]
fn fragmented_mp4_from_ffmpegs_muxer_is_read_too() {
    let s = stream(FrameLayout::LumaTiles, 10, |c| {
        c.pixel = PixelMode::Gray;
        c.keyint = 4;
    });
    let tmp = tempfile::tempdir().unwrap();
    let h264 = tmp.path().join("in.h264");
    std::fs::write(
        &h264,
        s.aus
            .iter()
            .flat_map(|a| a.data.clone())
            .collect::<Vec<u8>>(),
    )
    .unwrap();
    let out = tmp.path().join("ffmpeg.mp4");
    let (i, o) = (h264.display().to_string(), out.display().to_string());
    tool(
        "ffmpeg",
        &[
            "-v",
            "error",
            "-y",
            "-r",
            "30",
            "-f",
            "h264",
            "-i",
            &i,
            "-c",
            "copy",
            "-movflags",
            "frag_keyframe+empty_moov+default_base_moof",
            &o,
        ],
    );
    let f = Fmp4File::open(&out, &limits()).unwrap();
    assert!(f.header().is_none());
    assert_eq!(f.reader().codec(), VideoCodec::H264);
    assert_eq!(read_all(f, &s.geometry), s.images);
    let got = recover(&out, &limits()).unwrap();
    assert_eq!(got.access_units.len(), 10);
    assert_eq!(got.torn_tail_bytes, 0, "{:?}", got.tail);
    assert_eq!(
        got.access_units.iter().map(|a| a.key).collect::<Vec<_>>(),
        s.aus.iter().map(|a| a.key).collect::<Vec<_>>()
    );
}

/// The `trun` sample flags of a fragment (our layout: duration, size, flags[, offset]).
fn trun_flags(fragment: &[u8]) -> Vec<u32> {
    let i = fragment
        .windows(4)
        .position(|w| w == b"trun")
        .expect("a trun box")
        + 4;
    let word = |k: usize| u32::from_be_bytes(fragment[k..k + 4].try_into().expect("4 bytes"));
    let flags = word(i) & 0xff_ffff;
    let per = if flags & 0x800 != 0 { 16 } else { 12 };
    (0..word(i + 4) as usize)
        .map(|s| word(i + 12 + s * per + 8))
        .collect()
}

#[test]
fn open_gop_leading_pictures_are_flagged_and_key_frames_need_an_intra_start() {
    let s = small_stream();
    let nal = |bytes: &[u8]| [&[0u8, 0, 0, 1][..], bytes].concat();
    let slice = nal(&[0x41, 0x9a, 0x02, 0x03]); // non-IDR slice
    let recovery_sei = nal(&[0x06, 0x06, 0x01, 0x84, 0x80]); // SEI: recovery point
    let au = |data: Vec<u8>, pts: i64, dts: i64, key: bool| AccessUnit {
        data,
        pts,
        dts,
        key,
    };
    let open_i = [s.track.parameter_sets.clone(), recovery_sei, slice.clone()].concat();
    let stream = [
        au(s.aus[0].data.clone(), 0, 0, true),
        au(slice.clone(), 3000, 3000, false),
        au(open_i, 12000, 6000, true),        // open-GOP I picture
        au(slice.clone(), 9000, 9000, false), // leading: shown before it
        au(slice.clone(), 15000, 12000, false),
    ];
    let mut m = Fmp4Muxer::new(s.track.clone()).unwrap();
    for a in &stream {
        m.push(a).unwrap();
    }
    let frags = m.finish().unwrap();
    assert_eq!(frags.len(), 2);
    assert_eq!(trun_flags(&frags[0].bytes), [SYNC_FLAGS, NON_SYNC_FLAGS]);
    assert_eq!(
        trun_flags(&frags[1].bytes),
        [SYNC_FLAGS, NON_SYNC_FLAGS | LEADING_FLAGS, NON_SYNC_FLAGS]
    );
    let r = Fmp4Reader::parse(&m.init_segment(None), &limits()).unwrap();
    let mut back = Vec::new();
    r.read_fragment(&frags[1].bytes, &mut back).unwrap();
    assert_eq!(
        back.iter().map(|a| a.key).collect::<Vec<_>>(),
        [true, false, false]
    );
    assert_eq!(
        back.iter().map(|a| a.pts).collect::<Vec<_>>(),
        [12000, 9000, 15000]
    );
    // A "key frame" of P slices only is refused.
    let mut m = Fmp4Muxer::new(s.track.clone()).unwrap();
    m.push(&stream[0]).unwrap();
    let e = m
        .push(&au(slice, 3000, 3000, true))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no IDR picture or recovery point"), "{e}");
}

#[test]
fn an_fmp4_hls_playlist_of_our_segments_plays_in_ffmpeg() {
    let s = stream(FrameLayout::LumaTiles, 10, |c| {
        c.pixel = PixelMode::Gray;
        c.keyint = 4;
        c.zerolatency = true;
    });
    let (init, frags) = mux(
        &s,
        MuxOptions {
            part_ticks: None,
            styp: true,
            bounded_parts: false,
        },
    );
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("init.mp4"), &init).unwrap();
    let mut m3u8 = String::from(
        "#EXTM3U\n#EXT-X-VERSION:7\n#EXT-X-TARGETDURATION:1\n#EXT-X-MEDIA-SEQUENCE:1\n\
         #EXT-X-PLAYLIST-TYPE:VOD\n#EXT-X-INDEPENDENT-SEGMENTS\n#EXT-X-MAP:URI=\"init.mp4\"\n",
    );
    for f in &frags {
        let name = format!("seg{}.m4s", f.sequence);
        std::fs::write(tmp.path().join(&name), &f.bytes).unwrap();
        m3u8.push_str(&format!("#EXTINF:{:.5},\n{name}\n", f.duration_seconds()));
    }
    m3u8.push_str("#EXT-X-ENDLIST\n");
    let pl = tmp.path().join("index.m3u8");
    std::fs::write(&pl, m3u8).unwrap();
    let p = pl.display().to_string();
    let raw = tool(
        "ffmpeg",
        &[
            "-v", "error", "-i", &p, "-f", "rawvideo", "-pix_fmt", "gray", "-",
        ],
    );
    let want: Vec<u8> = s
        .images
        .iter()
        .flat_map(|i| i.data.iter().copied())
        .collect();
    assert!(
        raw == want,
        "ffmpeg's decode of the HLS stream is the lossless input"
    );
}

fn cmaf(s: &Stream, part_ticks: Option<i64>) -> (CmafSegmenter, Vec<CmafPart>, Vec<MediaSegment>) {
    let mut c = CmafSegmenter::new(s.track.clone(), part_ticks).expect("segmenter");
    let (mut parts, mut segs) = (Vec::new(), Vec::new());
    for au in &s.aus {
        c.push(au).expect("push");
        // a part is always out before the segment it completes
        let new_parts = c.take_parts();
        let new_segs = c.take_segments();
        for sg in &new_segs {
            assert!(parts
                .iter()
                .chain(&new_parts)
                .any(|p: &CmafPart| p.segment == sg.sequence));
        }
        parts.extend(new_parts);
        segs.extend(new_segs);
    }
    c.finish().unwrap();
    parts.extend(c.take_parts());
    segs.extend(c.take_segments());
    (c, parts, segs)
}

#[test]
fn cmaf_segments_are_their_parts_concatenated_and_start_at_key_frames() {
    let s = stream(FrameLayout::LumaTiles, 13, |c| {
        c.mode = VideoMode::Crf(24);
        c.keyint = 5;
        c.zerolatency = true;
    });
    let r = Fmp4Reader::parse(
        CmafSegmenter::new(s.track.clone(), None)
            .unwrap()
            .init_segment(),
        &limits(),
    )
    .unwrap();
    for part_ticks in [Some(6000), Some(3000), None] {
        let (c, parts, segs) = cmaf(&s, part_ticks);
        // one segment per GOP of 5 frames: 5, 5, 3
        assert_eq!(segs.iter().map(|g| g.frames).collect::<Vec<_>>(), [5, 5, 3]);
        assert_eq!(
            segs.iter().map(|g| g.sequence).collect::<Vec<_>>(),
            [0, 1, 2]
        );
        let mut back = Vec::new();
        for g in &segs {
            let mine: Vec<&CmafPart> = parts.iter().filter(|p| p.segment == g.sequence).collect();
            let cat: Vec<u8> = mine.iter().flat_map(|p| p.data.iter().copied()).collect();
            assert!(cat == g.data, "segment {} is its parts", g.sequence);
            assert_eq!(
                mine.iter().map(|p| p.index).collect::<Vec<_>>(),
                (0..mine.len() as u32).collect::<Vec<_>>()
            );
            assert_eq!(
                mine.iter().map(|p| p.independent).collect::<Vec<_>>(),
                (0..mine.len()).map(|i| i == 0).collect::<Vec<_>>()
            );
            assert_eq!(
                g.duration_ticks,
                mine.iter().map(|p| p.duration_ticks).sum::<i64>()
            );
            if let Some(t) = part_ticks {
                assert!(mine.iter().all(|p| p.duration_ticks <= t), "{part_ticks:?}");
            } else {
                assert_eq!(mine.len(), 1);
            }
            // each segment alone after the init segment: its access units, key frame first
            let mut aus = Vec::new();
            let mut at = 0;
            while at < g.data.len() {
                let info = r.read_fragment(&g.data[at..], &mut aus).unwrap();
                at += info.bytes;
            }
            assert!(aus[0].key && aus[1..].iter().all(|a| !a.key));
            back.extend(aus);
        }
        assert_eq!(back, s.aus, "{part_ticks:?}");
        assert_eq!(c.part_ticks(), part_ticks);
    }
    // parts of 2 frames: 2+2+1 per GOP of 5
    let (_, parts, _) = cmaf(&s, Some(6000));
    assert_eq!(
        parts.iter().map(|p| p.frames).collect::<Vec<_>>(),
        [2, 2, 1, 2, 2, 1, 2, 1]
    );
    // dropped frames (a gap in the decoding times) never stretch a part past its target
    let mut gappy = Stream {
        aus: s.aus.clone(),
        images: Vec::new(),
        track: s.track.clone(),
        header: s.header.clone(),
        geometry: s.geometry.clone(),
    };
    // frames 2 and 3 of the first GOP (inside a part), 7, 8 and 9 of the second (the gap ends
    // at the next key frame: the GOP's last part must not run up to it)
    gappy.aus.drain(7..10);
    gappy.aus.drain(2..4);
    let (_, parts, segs) = cmaf(&gappy, Some(9000));
    assert!(
        parts.iter().all(|p| p.duration_ticks <= 9000),
        "{:?}",
        parts.iter().map(|p| p.duration_ticks).collect::<Vec<_>>()
    );
    assert_eq!(segs.iter().map(|g| g.frames).collect::<Vec<_>>(), [3, 2, 3]);
    // every access unit is still there, at its own times
    let mut back = Vec::new();
    for g in &segs {
        let mut at = 0;
        while at < g.data.len() {
            at += r.read_fragment(&g.data[at..], &mut back).unwrap().bytes;
        }
    }
    assert_eq!(back, gappy.aus);
    // a part target under one frame is refused
    let e = CmafSegmenter::new(s.track.clone(), Some(1000)).unwrap_err();
    assert!(e.to_string().contains("at least one frame"), "{e}");
}

/// (size, flags) of every sample of a fragment's `trun` (our layout).
fn trun_samples(fragment: &[u8]) -> Vec<(u32, u32)> {
    let i = fragment
        .windows(4)
        .position(|w| w == b"trun")
        .expect("a trun box")
        + 4;
    let word = |k: usize| u32::from_be_bytes(fragment[k..k + 4].try_into().expect("4 bytes"));
    let flags = word(i) & 0xff_ffff;
    let per = if flags & 0x800 != 0 { 16 } else { 12 };
    (0..word(i + 4) as usize)
        .map(|s| (word(i + 12 + s * per + 4), word(i + 12 + s * per + 8)))
        .collect()
}

/// Access units held in memory.
struct Aus(std::collections::VecDeque<AccessUnit>);

impl AccessUnitSource for Aus {
    fn next_access_unit(&mut self) -> Result<Option<AccessUnit>, VideoError> {
        Ok(self.0.pop_front())
    }
}

fn decode_with(codec: Codec, g: &LayoutGeometry, source: impl AccessUnitSource) -> Vec<Vec<u8>> {
    let mut r = VideoReader::with_codec(source, g, codec).expect("video reader");
    let mut out = Vec::new();
    let mut img = EncodedImage::default();
    while r.next_image(&mut img).expect("decode").is_some() {
        out.push(img.data.clone());
    }
    out
}

#[test]
fn av1_from_svt_av1_muxes_as_av01_and_decodes_like_the_raw_obus() {
    let (enc, images) = sequence(FrameLayout::LumaTiles, 12);
    let g = enc.geometry().clone();
    for (spec, depth, pix) in [
        ("av1:crf=35:zerolatency", ".08", "yuv420p"),
        ("av110:crf=35:zerolatency", ".10", "yuv420p10le"),
    ] {
        let mut cfg = VideoSpec::parse(spec).unwrap().config(&g, 30.0);
        cfg.keyint = 5;
        let mut venc = VideoEncoder::new(&cfg).unwrap();
        let mut aus = Vec::new();
        for (i, img) in images.iter().enumerate() {
            venc.encode(img, cfg.pts_of(i as u64), &mut aus).unwrap();
        }
        venc.flush(&mut aus).unwrap();
        assert_eq!(aus.len(), 12, "{spec}");
        assert_eq!(
            aus.iter().map(|a| a.key).collect::<Vec<_>>(),
            (0..12).map(|i| i % 5 == 0).collect::<Vec<_>>(),
            "{spec}: a key frame every 5"
        );
        // every temporal unit starts with its temporal delimiter; the key frames carry the
        // encoder's sequence header (the track's), not libsvtav1's differing global header
        for a in &aus {
            assert_eq!(a.data[..2], obu::TEMPORAL_DELIMITER, "{spec}");
            if a.key {
                assert_eq!(
                    obu::sequence_header(&a.data).unwrap(),
                    Some(venc.extradata()),
                    "{spec}"
                );
            }
        }
        let track = TrackConfig::of_encoder(&venc).unwrap();
        assert_eq!(
            (track.codec, track.width, track.height),
            (VideoCodec::Av1, g.image_width as u32, g.image_height as u32)
        );
        let cs = track.codec_string().unwrap();
        assert!(
            cs.starts_with("av01.0.") && cs.ends_with(depth),
            "{spec}: {cs}"
        );
        // CMAF: one segment per GOP (5, 5, 2), each of parts of at most 2 frames
        let mut c = CmafSegmenter::new(track.clone(), Some(6000)).unwrap();
        let init = c.init_segment().to_vec();
        for a in &aus {
            c.push(a).unwrap();
        }
        c.finish().unwrap();
        let parts = c.take_parts();
        let segs = c.take_segments();
        assert_eq!(segs.iter().map(|s| s.frames).collect::<Vec<_>>(), [5, 5, 2]);
        assert!(parts
            .iter()
            .all(|p| p.frames <= 2 && p.independent == (p.index == 0)));
        // av1C: marker/version 0x81, profile 0, 4:2:0, the sequence header as configOBUs
        let at = init.windows(4).position(|w| w == b"av1C").unwrap();
        let size = u32::from_be_bytes(init[at - 4..at].try_into().unwrap()) as usize;
        let av1c = &init[at + 4..at - 4 + size];
        assert_eq!(av1c[0], 0x81);
        assert_eq!(av1c[1] >> 5, 0, "{spec}: seq_profile 0");
        assert_eq!(av1c[2] & 0x40 != 0, depth == ".10", "{spec}: high_bitdepth");
        assert_eq!(av1c[2] & 0x0c, 0x0c, "{spec}: chroma subsampling x and y");
        assert_eq!(&av1c[4..], venc.extradata());
        let (info, seq) = obu::parse_av1c(av1c).unwrap();
        assert_eq!(seq, venc.extradata());
        assert_eq!(info.bit_depth, if depth == ".10" { 10 } else { 8 });
        // samples: the temporal units without their 2-byte temporal delimiter; sync samples
        // are the key frames
        let samples: Vec<(u32, u32)> = parts.iter().flat_map(|p| trun_samples(&p.data)).collect();
        assert_eq!(
            samples.iter().map(|s| s.0 as usize).collect::<Vec<_>>(),
            aus.iter().map(|a| a.data.len() - 2).collect::<Vec<_>>()
        );
        assert_eq!(
            samples
                .iter()
                .map(|s| s.1 == SYNC_FLAGS)
                .collect::<Vec<_>>(),
            aus.iter().map(|a| a.key).collect::<Vec<_>>()
        );
        let media: Vec<u8> = segs.iter().flat_map(|s| s.data.iter().copied()).collect();
        // our reader: exactly the encoder's temporal units
        let r = Fmp4Reader::parse(&init, &limits()).unwrap();
        assert_eq!(
            (r.codec(), r.size()),
            (
                VideoCodec::Av1,
                (g.image_width as u32, g.image_height as u32)
            )
        );
        let mut back = Vec::new();
        r.read_fragments(&media, &mut back).unwrap();
        assert_eq!(back, aus, "{spec}: the temporal units round-trip");
        // a file of init + segments: recover() and Fmp4File give them too
        let file = [&init[..], &media[..]].concat();
        let got =
            recover_from(Fmp4File::from_reader(Cursor::new(file.clone()), "x", &limits()).unwrap())
                .unwrap();
        assert_eq!((got.codec, got.torn_tail_bytes), (VideoCodec::Av1, 0));
        assert_eq!(got.access_units, aus);
        // FFmpeg's demuxer and decoder (the command line): the same pictures as the raw OBUs
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("x.mp4");
        std::fs::write(&path, &file).unwrap();
        let raw_path = tmp.path().join("x.obu");
        std::fs::write(
            &raw_path,
            aus.iter()
                .flat_map(|a| a.data.iter().copied())
                .collect::<Vec<u8>>(),
        )
        .unwrap();
        assert_eq!(ffprobe_frames(&path), ("av1".to_string(), 12));
        let p = path.display().to_string();
        let tag = tool(
            "ffprobe",
            &[
                "-v",
                "error",
                "-show_entries",
                "stream=codec_tag_string,pix_fmt",
                "-of",
                "csv=p=0",
                &p,
            ],
        );
        assert_eq!(
            String::from_utf8(tag).unwrap().trim(),
            format!("av01,{pix}")
        );
        let md5 = framemd5(&path, None);
        assert_eq!(md5.len(), 12);
        assert_eq!(md5, framemd5(&raw_path, Some("obu")), "{spec}");
        // the linked FFmpeg's decoder: from the fMP4 file as from the raw temporal units
        let from_file = decode_with(
            Codec::Av1,
            &g,
            Fmp4File::from_reader(Cursor::new(file), "x", &limits()).unwrap(),
        );
        assert_eq!(from_file.len(), 12);
        assert!(
            from_file == decode_with(Codec::Av1, &g, Aus(aus.clone().into())),
            "{spec}"
        );
        // bad input: another sequence header in band, a key flag on an inter frame, a bad av1C
        let mut m = Fmp4Muxer::new(track.clone()).unwrap();
        let mut other = aus[0].clone();
        let sh_at = other
            .data
            .windows(venc.extradata().len())
            .position(|w| w == venc.extradata())
            .unwrap();
        let last = sh_at + venc.extradata().len() - 1;
        other.data[last] ^= 0x01;
        let e = m.push(&other).unwrap_err().to_string();
        assert!(e.contains("sequence header"), "{e}");
        let mut m = Fmp4Muxer::new(track.clone()).unwrap();
        let mut fake = aus[1].clone();
        fake.key = true;
        let e = m.push(&fake).unwrap_err().to_string();
        assert!(e.contains("no key frame (AV1)"), "{e}");
        let mut bad = av1c.to_vec();
        bad[0] = 0x01;
        assert!(obu::parse_av1c(&bad)
            .unwrap_err()
            .to_string()
            .contains("0x81"));
        bad[0] = 0x81;
        bad[2] ^= 0x40;
        assert!(obu::parse_av1c(&bad)
            .unwrap_err()
            .to_string()
            .contains("disagree"));
        assert!(obu::parse_av1c(&av1c[..4]).is_err());
    }
}
