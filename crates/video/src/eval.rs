//! H.264 in the frame codec's evaluation harness ([`fringecast_codec::eval`]): the
//! [`VideoCodec`] that `fringecast eval` runs for `h264:…` codecs.

use std::collections::{HashMap, VecDeque};

use fringecast_codec::eval::VideoCodec;
use fringecast_codec::{CodecError, EncodedImage, LayoutGeometry};

use crate::{
    AccessUnit, AccessUnitSource, H264Encoder, VideoConfig, VideoError, VideoReader, CLOCK_HZ,
};

/// Access units held in memory.
struct VecSource(VecDeque<AccessUnit>);

impl AccessUnitSource for VecSource {
    fn next_access_unit(&mut self) -> Result<Option<AccessUnit>, VideoError> {
        Ok(self.0.pop_front())
    }
}

/// An H.264 codec under evaluation: every frame encoded first, then decoded in order from
/// memory; the bytes of each frame are its access unit's.
pub struct H264Codec {
    name: String,
    venc: H264Encoder,
    geometry: LayoutGeometry,
    fps: f64,
    aus: Vec<AccessUnit>,
    bytes_by_pts: HashMap<i64, usize>,
    reader: Option<VideoReader<VecSource>>,
}

impl std::fmt::Debug for H264Codec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("H264Codec")
            .field("name", &self.name)
            .field("fps", &self.fps)
            .field("access_units", &self.aus.len())
            .finish_non_exhaustive()
    }
}

impl H264Codec {
    /// A codec named `name` (for messages) encoding with `cfg` images of `geometry` at `fps`.
    pub fn new(
        name: &str,
        cfg: &VideoConfig,
        geometry: LayoutGeometry,
        fps: f64,
    ) -> Result<Self, VideoError> {
        Ok(Self {
            name: name.to_string(),
            venc: H264Encoder::new(cfg)?,
            geometry,
            fps,
            aus: Vec::new(),
            bytes_by_pts: HashMap::new(),
            reader: None,
        })
    }

    fn pts_of(&self, i: usize) -> i64 {
        (i as f64 * CLOCK_HZ as f64 / self.fps).round() as i64
    }
}

fn other(message: String) -> CodecError {
    CodecError::Video(message)
}

/// A video error as the eval harness's error (the frame codec's own errors pass through).
fn cv(e: VideoError) -> CodecError {
    match e {
        VideoError::Codec(c) => c,
        e => CodecError::Video(e.to_string()),
    }
}

impl VideoCodec for H264Codec {
    fn encode(&mut self, image: &EncodedImage, index: usize) -> Result<(), CodecError> {
        let pts = self.pts_of(index);
        self.venc.encode(image, pts, &mut self.aus).map_err(cv)
    }

    fn finish(&mut self, frames: usize) -> Result<(), CodecError> {
        self.venc.flush(&mut self.aus).map_err(cv)?;
        if self.aus.len() != frames {
            return Err(other(format!(
                "{}: {} access units for {frames} frames",
                self.name,
                self.aus.len()
            )));
        }
        for au in &self.aus {
            self.bytes_by_pts.insert(au.pts, au.data.len());
        }
        let src = VecSource(std::mem::take(&mut self.aus).into());
        let mut reader =
            VideoReader::with_codec(src, &self.geometry, self.venc.config().codec).map_err(cv)?;
        reader
            .set_sample_bits(self.venc.config().pixel.sample_bits())
            .map_err(cv)?;
        self.reader = Some(reader);
        Ok(())
    }

    fn decode_next(&mut self, index: usize, out: &mut EncodedImage) -> Result<usize, CodecError> {
        let want = self.pts_of(index);
        let rd = self.reader.as_mut().ok_or_else(|| {
            other(format!(
                "{}: decoding before the encoder was flushed",
                self.name
            ))
        })?;
        let pts = rd
            .next_image(out)
            .map_err(cv)?
            .ok_or_else(|| other(format!("{}: the video ended at frame {index}", self.name)))?;
        if pts != want {
            return Err(other(format!(
                "{}: frame {index} decoded with pts {pts}",
                self.name
            )));
        }
        Ok(self.bytes_by_pts.get(&pts).copied().unwrap_or(0))
    }
}
