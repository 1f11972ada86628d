//! The codec evaluation harness: every codec under test encodes and decodes the same
//! reconstructed frames; each frame's rate and 3D error are recorded ([`FrameEval`]) and pooled
//! into one [`RunSummary`] per codec.
//!
//! A still codec ([`Container`]: PNG, JPEG) is run here. A video codec is run by the caller
//! through [`VideoCodec`] (this crate does no video coding): it takes the encoded images in
//! order and, after [`VideoCodec::finish`], gives the decoded images back in order.
//!
//! Order of calls per run: for a video run, [`EvalRun::encode_video`] for every frame, then
//! [`EvalRun::finish_video`]; then, for every run, [`EvalRun::evaluate`] for every frame in the
//! same order.
//!
//! Pooling: the 3D error's mean and standard deviation are pooled over frames weighted by the
//! compared pixels ([`pooled`]); bytes are means per frame; the missing fraction is the sum of
//! missing pixels over the sum of eroded reference pixels.

use std::time::{Duration, Instant};

use serde::Serialize;

use fringecast_core::Calibration;
use fringecast_geometry::Frame3d;

use crate::metrics::{compare, ErrorStats, FrameEval, MeanStd, RateStats};
use crate::{
    read, write, CodecError, Container, Decoder, EncodedImage, Encoder, EncoderConfig, FrameHeader,
    Limits,
};

/// The frame rate the Mbps figure is given at (the paper's 30 Hz).
pub const MBPS_FPS: f64 = 30.0;

/// Whether a codec name is a video specification (`h264`, `hevc`, `hevc10`, `av1` or `av110`,
/// alone or followed by `:…`, run through a [`VideoCodec`]) rather than a still container
/// (`png`, `jpeg:Q`).
pub fn is_video_codec(name: &str) -> bool {
    let prefix = name.split(':').next().unwrap_or("");
    matches!(prefix, "h264" | "hevc" | "hevc10" | "av1" | "av110")
}

/// A video codec under evaluation, supplied by the caller.
pub trait VideoCodec {
    /// Encode image `index` (0, 1, 2, … in order).
    fn encode(&mut self, image: &EncodedImage, index: usize) -> Result<(), CodecError>;
    /// Flush the encoder after the last image; `frames` were given.
    fn finish(&mut self, frames: usize) -> Result<(), CodecError>;
    /// Decode image `index` (in order, after [`Self::finish`]) into `out`; returns the bytes
    /// the codec spent on it.
    fn decode_next(&mut self, index: usize, out: &mut EncodedImage) -> Result<usize, CodecError>;
}

enum Kind {
    Still(Container),
    Video(Box<dyn VideoCodec>),
}

/// One codec under evaluation and its per-frame results.
pub struct EvalRun {
    /// The codec's name as given (e.g. `png`, `jpeg:90`, `h264:crf=18`).
    pub name: String,
    enc: Encoder,
    dec: Decoder,
    kind: Kind,
    /// One per evaluated frame.
    pub evals: Vec<FrameEval>,
    /// Time spent encoding (frame encoding, container or video encoding).
    pub enc_time: Duration,
    /// Time spent decoding.
    pub dec_time: Duration,
    img: EncodedImage,
    back: EncodedImage,
    decoded: Frame3d,
}

impl std::fmt::Debug for EvalRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EvalRun")
            .field("name", &self.name)
            .field("video", &self.is_video())
            .field("frames", &self.evals.len())
            .finish()
    }
}

impl EvalRun {
    fn new(
        name: &str,
        calib: &Calibration,
        cfg: &EncoderConfig,
        kind: Kind,
    ) -> Result<Self, CodecError> {
        let enc = Encoder::new(calib, cfg)?;
        let dec = Decoder::new(calib, enc.params())?;
        let (w, h) = (enc.params().width, enc.params().height);
        Ok(Self {
            name: name.to_string(),
            enc,
            dec,
            kind,
            evals: Vec::new(),
            enc_time: Duration::ZERO,
            dec_time: Duration::ZERO,
            img: EncodedImage::default(),
            back: EncodedImage::default(),
            decoded: Frame3d::new(w, h),
        })
    }

    /// A still-image codec.
    pub fn still(
        name: &str,
        calib: &Calibration,
        cfg: &EncoderConfig,
        container: Container,
    ) -> Result<Self, CodecError> {
        Self::new(name, calib, cfg, Kind::Still(container))
    }

    /// A video codec run by `video`.
    pub fn video(
        name: &str,
        calib: &Calibration,
        cfg: &EncoderConfig,
        video: Box<dyn VideoCodec>,
    ) -> Result<Self, CodecError> {
        Self::new(name, calib, cfg, Kind::Video(video))
    }

    /// Whether this run is a video codec (needs the encoding pass first).
    pub fn is_video(&self) -> bool {
        matches!(self.kind, Kind::Video(_))
    }

    /// The frame encoder (its parameters: layout, scale, …).
    pub fn encoder(&self) -> &Encoder {
        &self.enc
    }

    /// Video runs: encode frame `index` (no-op for still codecs).
    pub fn encode_video(&mut self, frame: &Frame3d, index: usize) -> Result<(), CodecError> {
        if let Kind::Video(v) = &mut self.kind {
            let t = Instant::now();
            self.enc.encode_frame(frame, &mut self.img)?;
            v.encode(&self.img, index)?;
            self.enc_time += t.elapsed();
        }
        Ok(())
    }

    /// Video runs: flush the encoder after `frames` frames (no-op for still codecs).
    pub fn finish_video(&mut self, frames: usize) -> Result<(), CodecError> {
        if let Kind::Video(v) = &mut self.kind {
            let t = Instant::now();
            v.finish(frames)?;
            self.enc_time += t.elapsed();
        }
        Ok(())
    }

    /// Encode (still) or take the next decoded image (video) of frame `index`, decode it and
    /// compare it with the reconstruction `frame` (and with `truth` when given, an `H×W×3`
    /// map). `obj_bytes` is the OBJ size of `frame`; `reconstruction_vs_truth` is recorded as
    /// given; `erosion` is the boundary erosion of the reference mask.
    pub fn evaluate(
        &mut self,
        frame: &Frame3d,
        index: usize,
        obj_bytes: usize,
        truth: Option<&[f32]>,
        reconstruction_vs_truth: Option<ErrorStats>,
        erosion: usize,
    ) -> Result<(), CodecError> {
        let (w, h) = (frame.width, frame.height);
        let bytes = match &mut self.kind {
            Kind::Still(c) => {
                let t = Instant::now();
                self.enc.encode_frame(frame, &mut self.img)?;
                let header = FrameHeader {
                    params: self.enc.params().clone(),
                    calibration: None,
                };
                let bytes = write(&header, &self.img, *c)?;
                self.enc_time += t.elapsed();
                let t = Instant::now();
                let (_, im) = read(&bytes, &Limits::default())?;
                self.dec.decode(&im, &mut self.decoded)?;
                self.dec_time += t.elapsed();
                bytes.len()
            }
            Kind::Video(v) => {
                let t = Instant::now();
                let n = v.decode_next(index, &mut self.back)?;
                self.dec.decode(&self.back, &mut self.decoded)?;
                self.dec_time += t.elapsed();
                n
            }
        };
        self.evals.push(FrameEval {
            rate: RateStats::new(bytes, obj_bytes, w * h),
            vs_reconstruction: compare(&frame.xyz, &self.decoded.xyz, w, h, erosion)?,
            vs_truth: truth
                .map(|t| compare(t, &self.decoded.xyz, w, h, erosion))
                .transpose()?,
            reconstruction_vs_truth,
        });
        Ok(())
    }

    /// The pooled figures of the frames evaluated so far.
    pub fn summary(&self) -> RunSummary {
        RunSummary::new(&self.evals, self.enc_time, self.dec_time)
    }
}

/// The pooled figures of one codec over the evaluated frames.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RunSummary {
    pub bytes_per_frame: f64,
    pub obj_bytes_per_frame: f64,
    /// OBJ bytes / encoded bytes (of the means).
    pub ratio: f64,
    /// Encoded megabits per second at [`MBPS_FPS`].
    pub mbps_at_30hz: f64,
    pub mean_3d_mm: f64,
    pub std_3d_mm: f64,
    pub mean_abs_dz_mm: f64,
    pub std_abs_dz_mm: f64,
    /// Pixels the decoder dropped, percent of the eroded reference pixels.
    pub missing_percent: f64,
    /// Mean 3D error against the ground truth (frame mean), when every frame had one.
    pub vs_truth_mean_3d_mm: Option<f64>,
    pub encode_fps: f64,
    pub decode_fps: f64,
}

impl RunSummary {
    /// Pool `evals` (see the module documentation); the times give the frame rates.
    pub fn new(evals: &[FrameEval], enc_time: Duration, dec_time: Duration) -> Self {
        let e = evals;
        let nf = e.len().max(1) as f64;
        let bytes: f64 = e.iter().map(|e| e.rate.encoded_bytes as f64).sum::<f64>() / nf;
        let obj: f64 = e.iter().map(|e| e.rate.obj_bytes as f64).sum::<f64>() / nf;
        let (m3, s3) = pooled(e, |s| s.dist);
        let (mz, sz) = pooled(e, |s| s.abs_dz);
        let missing: f64 = e
            .iter()
            .map(|e| e.vs_reconstruction.missing as f64)
            .sum::<f64>()
            / e.iter()
                .map(|e| e.vs_reconstruction.eroded_valid as f64)
                .sum::<f64>()
                .max(1.0)
            * 100.0;
        let truth = (e.iter().all(|e| e.vs_truth.is_some()) && !e.is_empty()).then(|| {
            e.iter()
                .map(|e| e.vs_truth.map_or(0.0, |t| t.dist.mean))
                .sum::<f64>()
                / nf
        });
        Self {
            bytes_per_frame: bytes,
            obj_bytes_per_frame: obj,
            ratio: obj / bytes.max(1.0),
            mbps_at_30hz: bytes * 8.0 * MBPS_FPS / 1e6,
            mean_3d_mm: m3,
            std_3d_mm: s3,
            mean_abs_dz_mm: mz,
            std_abs_dz_mm: sz,
            missing_percent: missing,
            vs_truth_mean_3d_mm: truth,
            encode_fps: nf / enc_time.as_secs_f64().max(1e-9),
            decode_fps: nf / dec_time.as_secs_f64().max(1e-9),
        }
    }
}

/// Pooled mean and standard deviation over frames of the statistic `f` of the error against
/// the reconstruction, weighted by the compared pixels; `NaN` when no pixel was compared.
pub fn pooled(evals: &[FrameEval], f: impl Fn(&ErrorStats) -> MeanStd) -> (f64, f64) {
    let (mut n, mut s1, mut s2) = (0f64, 0f64, 0f64);
    for e in evals {
        let st = &e.vs_reconstruction;
        let m = f(st);
        let k = st.compared as f64;
        if k > 0.0 {
            n += k;
            s1 += k * m.mean;
            s2 += k * (m.std * m.std + m.mean * m.mean);
        }
    }
    if n == 0.0 {
        return (f64::NAN, f64::NAN);
    }
    let mean = s1 / n;
    (mean, (s2 / n - mean * mean).max(0.0).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(compared: usize, mean: f64, std: f64, missing: usize, eroded: usize) -> FrameEval {
        let mut st = compare(&[0.0; 3], &[0.0; 3], 1, 1, 0).unwrap();
        st.compared = compared;
        st.dist = MeanStd { mean, std };
        st.abs_dz = MeanStd { mean, std };
        st.missing = missing;
        st.eroded_valid = eroded;
        FrameEval {
            rate: RateStats::new(100, 1000, 1),
            vs_reconstruction: st,
            vs_truth: None,
            reconstruction_vs_truth: None,
        }
    }

    #[test]
    fn pooling_weights_frames_by_compared_pixels() {
        // frame a: 1 pixel at 1 mm; frame b: 3 pixels at 3 mm (each with std 0) → pooled mean
        // (1 + 9) / 4 = 2.5, variance ((1 + 27) / 4) − 2.5² = 0.75
        let e = [eval(1, 1.0, 0.0, 0, 10), eval(3, 3.0, 0.0, 5, 10)];
        let (m, s) = pooled(&e, |s| s.dist);
        assert!((m - 2.5).abs() < 1e-12, "{m}");
        assert!((s - 0.75f64.sqrt()).abs() < 1e-12, "{s}");
        let r = RunSummary::new(&e, Duration::from_secs(1), Duration::from_secs(2));
        assert_eq!(r.bytes_per_frame, 100.0);
        assert!((r.ratio - 10.0).abs() < 1e-12);
        assert!((r.missing_percent - 25.0).abs() < 1e-12);
        assert!((r.encode_fps - 2.0).abs() < 1e-12 && (r.decode_fps - 1.0).abs() < 1e-12);
        assert_eq!(r.vs_truth_mean_3d_mm, None);
        assert!((r.mbps_at_30hz - 100.0 * 8.0 * 30.0 / 1e6).abs() < 1e-12);
        // nothing compared: NaN, not 0
        let (m, s) = pooled(&[eval(0, 1.0, 1.0, 0, 0)], |s| s.dist);
        assert!(m.is_nan() && s.is_nan());
    }
}
