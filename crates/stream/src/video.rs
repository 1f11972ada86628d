//! The video stage of a stream: encoded frame images → access units.
//!
//! [`PngStage`] (every frame a lossless PNG with its fringecast header, every unit a key
//! frame) is the fallback that needs no video codec; it serves the low-latency channel but not
//! HLS. The video stage ([`H264Stage`]: H.264, HEVC or AV1) plugs in behind the same trait.

use fringecast_codec::{container, Container, EncodedImage, FrameHeader, PngCompression};

use std::sync::atomic::Ordering;
use std::sync::Arc;

use fringecast_video::fmp4::{Fmp4Recorder, RecordSink, RecorderOptions, SyncRule, TrackConfig};
use fringecast_video::{CmafPart, CmafSegmenter, MediaSegment, TsSegmenter};

use crate::hub::{HlsFormat, RecordingStatus};
use crate::StreamError;

/// One encoded unit.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Unit {
    pub data: Vec<u8>,
    pub key: bool,
    /// Parameter sets only (sent to new low-latency subscribers first).
    pub config: bool,
}

/// Encoded frame images → access units.
pub trait VideoStage: Send {
    /// The `codec` object of the init message.
    fn describe(&self) -> serde_json::Value;
    /// Encode one frame image; appends zero or more units.
    fn encode(
        &mut self,
        img: &EncodedImage,
        index: u64,
        out: &mut Vec<Unit>,
    ) -> Result<(), StreamError>;
    /// How the stage packages HLS segments (`None`: no HLS, e.g. PNG frames).
    fn hls_format(&self) -> Option<HlsFormat>;
    /// The Low-Latency HLS part target (s), when the stage cuts parts.
    fn hls_part_target(&self) -> Option<f64> {
        None
    }
    /// True when the units are PNG frames (not video access units).
    fn is_png(&self) -> bool {
        false
    }
    /// HLS parts, segments and init segments finished since the last call.
    fn take_hls(&mut self) -> HlsOutput {
        HlsOutput::default()
    }
    /// The codec's parameter sets, sent first to new low-latency subscribers.
    fn parameter_sets(&self) -> Option<Vec<u8>> {
        None
    }
    /// Start a fresh encoder after a failure: its next unit is a key frame. HLS segments and
    /// the recording go on.
    fn restart(&mut self) -> Result<(), StreamError> {
        Ok(())
    }
    /// The status of the stage's recording, when it records.
    fn recording(&self) -> Option<Arc<RecordingStatus>> {
        None
    }
    /// End of stream: flush and close any recording.
    fn finish(&mut self) -> Result<(), StreamError> {
        Ok(())
    }
}

/// What a video stage made for HLS since it was last asked, in this order: parts, then the
/// segments they complete, then a new init segment for the segments after them.
#[derive(Debug, Default)]
pub struct HlsOutput {
    pub parts: Vec<CmafPart>,
    pub segments: Vec<MediaSegment>,
    /// A new fMP4 init segment (the first, or after an encoder restart with other parameter
    /// sets), in force from the segmenter's sequence `.1` on.
    pub map: Option<(Vec<u8>, u64)>,
}

/// What the server asks of HLS (`serve --hls-format`, `--ll-hls`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct HlsOptions {
    /// The packaging; `None`: the codec's default (MPEG-TS for H.264, fMP4 for HEVC and AV1).
    pub format: Option<HlsFormat>,
    /// Cut Low-Latency HLS parts of this many seconds (fMP4 only).
    pub part_target: Option<f64>,
}

/// The HLS segmenter of a video stage.
#[derive(Debug)]
enum Segmenter {
    Ts(TsSegmenter),
    Cmaf(Box<CmafSegmenter>),
}

/// Every frame as a PNG with its fringecast header.
#[derive(Debug)]
pub struct PngStage {
    header: FrameHeader,
}

impl PngStage {
    pub fn new(header: FrameHeader) -> Self {
        Self { header }
    }
}

impl VideoStage for PngStage {
    fn describe(&self) -> serde_json::Value {
        serde_json::json!({ "name": "png" })
    }

    fn encode(
        &mut self,
        img: &EncodedImage,
        _index: u64,
        out: &mut Vec<Unit>,
    ) -> Result<(), StreamError> {
        // fast deflate: this stage is on the live path
        let bytes = container::write(
            &self.header,
            img,
            Container::Png {
                compression: PngCompression::Fast,
            },
        )?;
        out.push(Unit {
            data: bytes,
            key: true,
            config: false,
        });
        Ok(())
    }

    fn hls_format(&self) -> Option<HlsFormat> {
        None
    }

    fn is_png(&self) -> bool {
        true
    }
}

/// Video through the video crate's encoder: H.264 (x264), HEVC (x265) or AV1 (SVT-AV1), cut
/// into HLS segments at every key frame: MPEG-TS (H.264) or CMAF fMP4 (H.264, HEVC, AV1),
/// with Low-Latency HLS parts on request.
pub struct H264Stage {
    enc: fringecast_video::H264Encoder,
    cfg: fringecast_video::VideoConfig,
    seg: Segmenter,
    part_target: Option<f64>,
    aus: Vec<fringecast_video::AccessUnit>,
    hls: HlsOutput,
    codec_string: String,
    recorder: Option<Recorder>,
}

/// Where a recording's bytes go: a file, or (tests) an injected sink that fails on demand.
pub type BoxSink = Box<dyn RecordSink + Send>;

/// [`RecordSink`] for a boxed sink.
#[derive(Debug)]
pub struct DynSink(pub BoxSink);

impl RecordSink for DynSink {
    fn append(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.0.append(bytes)
    }
    fn sync(&mut self) -> std::io::Result<()> {
        self.0.sync()
    }
    fn truncate(&mut self, len: u64) -> std::io::Result<()> {
        self.0.truncate(len)
    }
}

/// The recorder options of `--record`: one fragment per GOP and at least one a second, each
/// synced as it is written. A crash (power cut, `kill -9`) loses at most the fragment being
/// built: about the last second.
pub fn record_options() -> RecorderOptions {
    RecorderOptions {
        sync: SyncRule::EachFragment,
        fragment_ticks: Some(fringecast_video::CLOCK_HZ),
    }
}

/// A crash-safe fragmented-MP4 recording being written under its target name (see
/// docs/recording.md). A write error closes it at its last good fragment; the stream goes on.
struct Recorder {
    rec: Option<Fmp4Recorder<DynSink>>,
    name: String,
    status: Arc<RecordingStatus>,
}

impl Recorder {
    fn push(&mut self, au: &fringecast_video::AccessUnit) {
        let Some(r) = self.rec.as_mut() else {
            return;
        };
        let res = r.push(au);
        let st = r.stats().clone();
        self.status.fragments.store(st.fragments, Ordering::Relaxed);
        self.status.frames.store(st.frames, Ordering::Relaxed);
        if let Err(e) = res {
            // dropped: the file ends at its last good fragment
            self.rec = None;
            self.status.errors.fetch_add(1, Ordering::Relaxed);
            self.status
                .state
                .store(RecordingStatus::CLOSED, Ordering::Relaxed);
            tracing::error!(
                "recording {} closed after a write error; it keeps its {} complete fragments \
                 ({} frames); the stream goes on: {e}",
                self.name,
                st.fragments,
                st.frames
            );
        }
    }

    /// Finish the recording now and count it closed (an error) for `why`; the stream goes on.
    fn close(&mut self, why: &str) {
        if self.rec.is_none() {
            return;
        }
        self.finish();
        // (a last fragment that failed has counted its own error)
        if self.status.state.load(Ordering::Relaxed) == RecordingStatus::FINISHED {
            self.status.errors.fetch_add(1, Ordering::Relaxed);
            self.status
                .state
                .store(RecordingStatus::CLOSED, Ordering::Relaxed);
        }
        tracing::error!(
            "recording {} closed after {} frames: {why}; the stream goes on",
            self.name,
            self.status.frames.load(Ordering::Relaxed)
        );
    }

    fn finish(&mut self) {
        if let Some(r) = self.rec.take() {
            match r.finish() {
                Ok(st) => {
                    self.status.fragments.store(st.fragments, Ordering::Relaxed);
                    self.status.frames.store(st.frames, Ordering::Relaxed);
                    self.status
                        .state
                        .store(RecordingStatus::FINISHED, Ordering::Relaxed);
                    tracing::info!(
                        "recording {} finished: {} frames in {} fragments, {} bytes",
                        self.name,
                        st.frames,
                        st.fragments,
                        st.bytes
                    );
                }
                Err(e) => {
                    self.status.errors.fetch_add(1, Ordering::Relaxed);
                    self.status
                        .state
                        .store(RecordingStatus::CLOSED, Ordering::Relaxed);
                    tracing::error!("recording {}: its last fragment failed: {e}", self.name);
                }
            }
        }
    }
}

impl std::fmt::Debug for H264Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("H264Stage")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

/// `avc1.PPCCLL` from the first SPS of Annex-B parameter sets.
pub fn codec_string(parameter_sets: &[u8]) -> String {
    use fringecast_video::nal::{nal_type, split_annexb};
    split_annexb(parameter_sets)
        .into_iter()
        .find(|n| nal_type(n) == 7 && n.len() >= 4)
        .map(|sps| format!("avc1.{:02X}{:02X}{:02X}", sps[1], sps[2], sps[3]))
        .unwrap_or_else(|| "avc1.640028".into())
}

/// The RFC 6381 / WebCodecs codec string of an encoder's stream: `avc1.PPCCLL`,
/// `hvc1.P.C.Lnn.Bxx` (from the SPS) or `av01.P.LLT.DD` (from the sequence header).
pub fn encoder_codec_string(enc: &fringecast_video::VideoEncoder) -> Result<String, StreamError> {
    use fringecast_video::Codec;
    let c = enc.config();
    Ok(match c.codec {
        Codec::H264 => codec_string(enc.extradata()),
        Codec::Hevc => TrackConfig::hevc(enc.extradata(), c.fps)?.codec_string()?,
        Codec::Av1 => fringecast_video::obu::codec_string(enc.extradata())?,
    })
}

impl H264Stage {
    /// An encoder for the images of `geometry` at `fps` with a video specification (`h264:…`,
    /// `hevc:…`, `hevc10:…`, `av1:…`, `av110:…`).
    pub fn new(
        spec: &str,
        geometry: &fringecast_codec::LayoutGeometry,
        fps: f64,
        hls: HlsOptions,
    ) -> Result<Self, StreamError> {
        use fringecast_video::Codec;
        let vs = fringecast_video::VideoSpec::parse(spec)?;
        let cfg = vs.config(geometry, fps);
        let enc = fringecast_video::H264Encoder::new(&cfg)?;
        let codec_string = encoder_codec_string(&enc)?;
        let name = cfg.codec.name();
        let format = match (cfg.codec, hls.format, hls.part_target) {
            (_, Some(HlsFormat::Ts), Some(_)) => {
                return Err(StreamError::Config(
                    "Low-Latency HLS parts (--ll-hls) need fMP4 segments (--hls-format fmp4)"
                        .into(),
                ))
            }
            (Codec::H264, f, None) => f.unwrap_or(HlsFormat::Ts),
            (_, Some(HlsFormat::Ts), None) => {
                return Err(StreamError::Config(format!(
                    "{name} cannot be carried in MPEG-TS HLS segments; use --hls-format fmp4"
                )))
            }
            _ => HlsFormat::Fmp4,
        };
        let seg = match format {
            HlsFormat::Ts => Segmenter::Ts(TsSegmenter::new(fps)),
            HlsFormat::Fmp4 => {
                let part = hls
                    .part_target
                    .map(|s| (s * fringecast_video::CLOCK_HZ as f64).round() as i64);
                let track = TrackConfig::of_encoder(&enc)?;
                Segmenter::Cmaf(Box::new(CmafSegmenter::new(track, part)?))
            }
        };
        let mut out = HlsOutput::default();
        if let Segmenter::Cmaf(c) = &seg {
            out.map = Some((c.init_segment().to_vec(), c.open_sequence()));
        }
        Ok(Self {
            part_target: matches!(seg, Segmenter::Cmaf(_))
                .then_some(hls.part_target)
                .flatten(),
            seg,
            enc,
            cfg,
            aus: Vec::new(),
            hls: out,
            codec_string,
            recorder: None,
        })
    }

    /// Also write every access unit into a crash-safe fragmented-MP4 recording at `path`
    /// (created or replaced, under that name) that carries `header` (the frame parameters and
    /// calibration) in its init segment, finished when the stream stops.
    pub fn record(
        &mut self,
        path: &std::path::Path,
        header: FrameHeader,
    ) -> Result<(), StreamError> {
        let file = std::fs::File::create(path).map_err(|e| {
            StreamError::Config(format!("--record: cannot create {}: {e}", path.display()))
        })?;
        self.record_to(Box::new(file), &path.display().to_string(), header)
    }

    /// [`record`](Self::record) into any sink (`name` for messages).
    pub fn record_to(
        &mut self,
        sink: BoxSink,
        name: &str,
        header: FrameHeader,
    ) -> Result<(), StreamError> {
        let h = fringecast_video::RecordingHeader::new(header, self.cfg.clone());
        let rec = Fmp4Recorder::with_sink(
            DynSink(sink),
            name,
            &h,
            TrackConfig::of_encoder(&self.enc)?,
            record_options(),
        )?;
        let status = Arc::new(RecordingStatus::default());
        status
            .state
            .store(RecordingStatus::RECORDING, Ordering::Relaxed);
        self.recorder = Some(Recorder {
            rec: Some(rec),
            name: name.to_string(),
            status,
        });
        Ok(())
    }

    /// The video configuration.
    pub fn config(&self) -> &fringecast_video::VideoConfig {
        &self.cfg
    }
}

/// The init message's `codec` object for a video stream (live or replayed from a recording):
/// the one place its fields are named.
pub fn describe_codec(
    cfg: &fringecast_video::VideoConfig,
    codec_string: &str,
) -> serde_json::Value {
    serde_json::json!({
        "name": cfg.codec.name(),
        "codec_string": codec_string,
        "bit_depth": cfg.pixel.bit_depth(),
        "sample_bits": cfg.pixel.sample_bits(),
        "range": "full",
        "video": cfg,
    })
}

impl VideoStage for H264Stage {
    fn describe(&self) -> serde_json::Value {
        describe_codec(&self.cfg, &self.codec_string)
    }

    fn encode(
        &mut self,
        img: &EncodedImage,
        index: u64,
        out: &mut Vec<Unit>,
    ) -> Result<(), StreamError> {
        self.aus.clear();
        self.enc
            .encode(img, self.cfg.pts_of(index), &mut self.aus)?;
        for au in self.aus.drain(..) {
            match &mut self.seg {
                Segmenter::Ts(t) => {
                    if let Some(s) = t.push(&au)? {
                        self.hls.segments.push(s);
                    }
                }
                Segmenter::Cmaf(c) => {
                    c.push(&au)?;
                    self.hls.parts.extend(c.take_parts());
                    self.hls.segments.extend(c.take_segments());
                }
            }
            if let Some(r) = self.recorder.as_mut() {
                r.push(&au);
            }
            out.push(Unit {
                data: au.data,
                key: au.key,
                config: false,
            });
        }
        Ok(())
    }

    fn hls_format(&self) -> Option<HlsFormat> {
        match self.seg {
            Segmenter::Ts(_) => Some(HlsFormat::Ts),
            Segmenter::Cmaf(_) => Some(HlsFormat::Fmp4),
        }
    }

    fn hls_part_target(&self) -> Option<f64> {
        self.part_target
    }

    fn take_hls(&mut self) -> HlsOutput {
        std::mem::take(&mut self.hls)
    }

    fn parameter_sets(&self) -> Option<Vec<u8>> {
        // (AV1 key frames carry their sequence header; a bare one is no chunk to decode)
        (self.cfg.codec != fringecast_video::Codec::Av1).then(|| self.enc.extradata().to_vec())
    }

    fn recording(&self) -> Option<Arc<RecordingStatus>> {
        self.recorder.as_ref().map(|r| r.status.clone())
    }

    fn restart(&mut self) -> Result<(), StreamError> {
        let before = self.enc.extradata().to_vec();
        self.enc = fringecast_video::H264Encoder::new(&self.cfg)?;
        self.aus.clear();
        // (the recording's init segment holds the first encoder's parameter sets: frames of
        // an encoder with others would not decode from it)
        if self.enc.extradata() != before.as_slice() {
            if let Some(r) = self.recorder.as_mut() {
                r.close("the restarted video encoder's parameter sets differ from the recording's");
            }
            // fMP4 HLS: the open segment ends, a new init segment starts the next one
            if let Segmenter::Cmaf(c) = &mut self.seg {
                c.restart(TrackConfig::of_encoder(&self.enc)?)?;
                self.hls.parts.extend(c.take_parts());
                self.hls.segments.extend(c.take_segments());
                self.hls.map = Some((c.init_segment().to_vec(), c.open_sequence()));
            }
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<(), StreamError> {
        self.aus.clear();
        self.enc.flush(&mut self.aus)?;
        if let Some(mut r) = self.recorder.take() {
            for au in &self.aus {
                r.push(au);
            }
            r.finish();
        }
        Ok(())
    }
}
