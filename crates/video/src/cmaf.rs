//! CMAF segments for HLS: access units → one fMP4 init segment, media segments of one GOP
//! each and, for Low-Latency HLS, the parts of each segment (docs/streaming.md, "fMP4 HLS").
//!
//! ```text
//! AccessUnit ──CmafSegmenter──► init segment (ftyp moov)                  once: EXT-X-MAP
//!                               ├► CmafPart (moof mdat) …                   EXT-X-PART
//!                               └► MediaSegment = its parts, concatenated   #EXTINF
//! ```
//!
//! Every part is one [`Fragment`] of an [`Fmp4Muxer`]: cut when its
//! samples span the part target, and at every key frame. A media segment is the bytes of its
//! parts in order, so a client that fetched the parts holds the segment, and a cache may serve
//! either. The first part of every segment starts with a key frame (`INDEPENDENT=YES`); a
//! segment ends where the next key frame starts.

use super::fmp4::{Fmp4Muxer, Fragment, MuxOptions, TrackConfig};
use super::hls::MediaSegment;
use super::AccessUnit;
use crate::error::VideoError;

/// One part of a media segment (LL-HLS `EXT-X-PART`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CmafPart {
    /// The segment it belongs to (the segmenter's sequence: 0, 1, 2 …).
    pub segment: u64,
    /// Its index in that segment: 0, 1, 2 …
    pub index: u32,
    /// `moof mdat` bytes.
    pub data: Vec<u8>,
    /// Presentation time of its first frame (the access units' clock, ticks).
    pub first_pts: i64,
    /// Duration (ticks).
    pub duration_ticks: i64,
    /// It starts with a key frame (`INDEPENDENT=YES`).
    pub independent: bool,
    pub frames: usize,
}

impl CmafPart {
    /// Duration in seconds.
    pub fn duration(&self) -> f64 {
        self.duration_ticks as f64 / super::CLOCK_HZ as f64
    }
}

#[derive(Debug)]
struct Open {
    sequence: u64,
    data: Vec<u8>,
    first_pts: i64,
    duration_ticks: i64,
    frames: usize,
    parts: u32,
}

/// Cuts access units into CMAF media segments (one per GOP) and their parts.
#[derive(Debug)]
pub struct CmafSegmenter {
    mux: Fmp4Muxer,
    init: Vec<u8>,
    part_ticks: Option<i64>,
    next_sequence: u64,
    open: Option<Open>,
    parts: Vec<CmafPart>,
    segments: Vec<MediaSegment>,
}

impl CmafSegmenter {
    /// A segmenter for `track`. `part_ticks`: the LL-HLS part target (e.g. 18 000 = 200 ms);
    /// `None`: one part per segment (plain fMP4 HLS). Errors: those of
    /// [`Fmp4Muxer::with_options`], a part target under one frame.
    pub fn new(track: TrackConfig, part_ticks: Option<i64>) -> Result<Self, VideoError> {
        if let Some(p) = part_ticks {
            if p < track.frame_ticks {
                return Err(VideoError::Mismatch {
                    what: "LL-HLS part target",
                    expected: format!("at least one frame ({} ticks)", track.frame_ticks),
                    actual: format!("{p} ticks"),
                });
            }
        }
        let mux = Fmp4Muxer::with_options(
            track,
            MuxOptions {
                part_ticks,
                styp: false,
                bounded_parts: true,
            },
        )?;
        let init = mux.init_segment(None);
        Ok(Self {
            mux,
            init,
            part_ticks,
            next_sequence: 0,
            open: None,
            parts: Vec::new(),
            segments: Vec::new(),
        })
    }

    /// The init segment (`EXT-X-MAP`).
    pub fn init_segment(&self) -> &[u8] {
        &self.init
    }

    /// The part target in ticks, when cutting parts.
    pub fn part_ticks(&self) -> Option<i64> {
        self.part_ticks
    }

    /// The sequence of the segment being built, or of the next one to start.
    pub fn open_sequence(&self) -> u64 {
        self.open
            .as_ref()
            .map_or(self.next_sequence, |o| o.sequence)
    }

    /// Add one access unit (decoding order). Parts and segments it completes are taken with
    /// [`take_parts`](Self::take_parts) and [`take_segments`](Self::take_segments). Errors:
    /// those of [`Fmp4Muxer::push`] (the first unit not a key frame, bad units).
    pub fn push(&mut self, au: &AccessUnit) -> Result<(), VideoError> {
        self.mux.push(au)?;
        let mut own_fragment = false;
        while let Some(f) = self.mux.fragment() {
            if f.key {
                self.close_segment();
                own_fragment |= au.key && f.first_dts == au.dts;
            }
            self.add(f);
        }
        // a key frame ends the segment before it: its last part came out just now
        if au.key && !own_fragment {
            self.close_segment();
        }
        Ok(())
    }

    /// End of stream: the pending part and the open segment.
    pub fn finish(&mut self) -> Result<(), VideoError> {
        for f in self.mux.finish()? {
            if f.key {
                self.close_segment();
            }
            self.add(f);
        }
        self.close_segment();
        Ok(())
    }

    /// Go on with a new track (a restarted encoder with other parameter sets): the open
    /// segment is closed, the next one starts a new init segment ([`init_segment`](Self::init_segment))
    /// and the segment sequence goes on. Errors: those of [`new`](Self::new).
    pub fn restart(&mut self, track: TrackConfig) -> Result<(), VideoError> {
        let mut next = Self::new(track, self.part_ticks)?;
        self.finish()?;
        next.next_sequence = self.next_sequence;
        next.parts = std::mem::take(&mut self.parts);
        next.segments = std::mem::take(&mut self.segments);
        *self = next;
        Ok(())
    }

    /// Parts completed since the last call, in order.
    pub fn take_parts(&mut self) -> Vec<CmafPart> {
        std::mem::take(&mut self.parts)
    }

    /// Segments completed since the last call, in order.
    pub fn take_segments(&mut self) -> Vec<MediaSegment> {
        std::mem::take(&mut self.segments)
    }

    fn add(&mut self, f: Fragment) {
        let open = self.open.get_or_insert_with(|| {
            let sequence = self.next_sequence;
            self.next_sequence += 1;
            Open {
                sequence,
                data: Vec::new(),
                first_pts: f.first_pts,
                duration_ticks: 0,
                frames: 0,
                parts: 0,
            }
        });
        open.data.extend_from_slice(&f.bytes);
        open.duration_ticks += f.duration;
        open.frames += f.frames;
        self.parts.push(CmafPart {
            segment: open.sequence,
            index: open.parts,
            first_pts: f.first_pts,
            duration_ticks: f.duration,
            independent: f.key,
            frames: f.frames,
            data: f.bytes,
        });
        open.parts += 1;
    }

    fn close_segment(&mut self) {
        if let Some(o) = self.open.take() {
            self.segments.push(MediaSegment {
                sequence: o.sequence,
                data: o.data,
                first_pts: o.first_pts,
                duration_ticks: o.duration_ticks,
                frames: o.frames,
            });
        }
    }
}
