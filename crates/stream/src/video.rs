//! The video stage of a stream: encoded frame images → access units.
//!
//! [`PngStage`] (every frame a lossless PNG with its fringecast header, every unit a key
//! frame) is the fallback that needs no video codec; it serves the low-latency channel but not
//! HLS. The H.264 stage plugs in behind the same trait.

use fringecast_codec::{container, Container, EncodedImage, FrameHeader, PngCompression};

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
    /// True when the units are H.264 that HLS segments can carry.
    fn is_h264(&self) -> bool;
    /// HLS segments finished since the last call.
    fn take_segments(&mut self) -> Vec<fringecast_video::TsSegment> {
        Vec::new()
    }
    /// The codec's parameter sets, sent first to new low-latency subscribers.
    fn parameter_sets(&self) -> Option<Vec<u8>> {
        None
    }
    /// End of stream: flush and close any recording.
    fn finish(&mut self) -> Result<(), StreamError> {
        Ok(())
    }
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

    fn is_h264(&self) -> bool {
        false
    }
}

/// H.264 through x264 (the codec crate's video module), cut into MPEG-TS segments for HLS
/// at every key frame.
pub struct H264Stage {
    enc: fringecast_video::H264Encoder,
    cfg: fringecast_video::VideoConfig,
    seg: fringecast_video::TsSegmenter,
    aus: Vec<fringecast_video::AccessUnit>,
    segments: Vec<fringecast_video::TsSegment>,
    codec_string: String,
    recorder: Option<Recorder>,
}

/// An MP4 recording being written: to a hidden temporary file beside the target, renamed to
/// the target only when it is finished, removed when the stream ends without finishing it
/// (an error on the way): a half-written recording never appears under the target's name.
struct Recorder {
    writer: Option<fringecast_video::Mp4Writer>,
    tmp: std::path::PathBuf,
    path: std::path::PathBuf,
}

impl Recorder {
    fn finish(mut self) -> Result<(), StreamError> {
        if let Some(w) = self.writer.take() {
            w.finish()?;
            std::fs::rename(&self.tmp, &self.path).map_err(|e| {
                StreamError::Config(format!(
                    "cannot move the recording {} to {}: {e}",
                    self.tmp.display(),
                    self.path.display()
                ))
            })?;
            tracing::info!("recording {} finished", self.path.display());
        }
        Ok(())
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.writer.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
            tracing::error!(
                "recording {} not finished; nothing was written",
                self.path.display()
            );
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

impl H264Stage {
    /// An encoder for the images of `geometry` at `fps` with an `h264:…` specification.
    pub fn new(
        spec: &str,
        geometry: &fringecast_codec::LayoutGeometry,
        fps: f64,
    ) -> Result<Self, StreamError> {
        let vs = fringecast_video::VideoSpec::parse(spec)?;
        let cfg = vs.config(geometry, fps);
        let enc = fringecast_video::H264Encoder::new(&cfg)?;
        let codec_string = codec_string(enc.extradata());
        Ok(Self {
            seg: fringecast_video::TsSegmenter::new(fps),
            enc,
            cfg,
            aus: Vec::new(),
            segments: Vec::new(),
            codec_string,
            recorder: None,
        })
    }

    /// Also write every access unit into an MP4 recording that carries `header` (the frame
    /// parameters and calibration), finished when the stream stops.
    pub fn record(
        &mut self,
        path: &std::path::Path,
        header: FrameHeader,
    ) -> Result<(), StreamError> {
        let h = fringecast_video::RecordingHeader::new(header, self.cfg.clone());
        let name = path
            .file_name()
            .ok_or_else(|| {
                StreamError::Config(format!("--record {}: not a file name", path.display()))
            })?
            .to_string_lossy()
            .into_owned();
        let tmp = path.with_file_name(format!(".{name}.{}.part", std::process::id()));
        let writer = fringecast_video::Mp4Writer::create(&tmp, &self.enc, &h)?;
        self.recorder = Some(Recorder {
            writer: Some(writer),
            tmp,
            path: path.to_path_buf(),
        });
        Ok(())
    }

    /// The video configuration.
    pub fn config(&self) -> &fringecast_video::VideoConfig {
        &self.cfg
    }
}

impl VideoStage for H264Stage {
    fn describe(&self) -> serde_json::Value {
        serde_json::json!({
            "name": "h264",
            "codec_string": self.codec_string,
            "video": self.cfg,
        })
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
            if let Some(s) = self.seg.push(&au)? {
                self.segments.push(s);
            }
            if let Some(w) = self.recorder.as_mut().and_then(|r| r.writer.as_mut()) {
                w.write(&au)?;
            }
            out.push(Unit {
                data: au.data,
                key: au.key,
                config: false,
            });
        }
        Ok(())
    }

    fn is_h264(&self) -> bool {
        true
    }

    fn take_segments(&mut self) -> Vec<fringecast_video::TsSegment> {
        std::mem::take(&mut self.segments)
    }

    fn parameter_sets(&self) -> Option<Vec<u8>> {
        Some(self.enc.extradata().to_vec())
    }

    fn finish(&mut self) -> Result<(), StreamError> {
        self.aus.clear();
        self.enc.flush(&mut self.aus)?;
        if let Some(mut r) = self.recorder.take() {
            if let Some(w) = r.writer.as_mut() {
                for au in &self.aus {
                    w.write(au)?;
                }
            }
            r.finish()?;
        }
        Ok(())
    }
}
