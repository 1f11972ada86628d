//! Live board capture: collect calibration poses from a running rig (`fringecast calibrate
//! --live`, `docs/calibration-live.md`).
//!
//! [`collect_poses`] repeatedly takes an image under full white light from a [`BoardSource`]
//! and looks for the board in it ([`crate::detect::detect`], without sub-pixel refinement).
//! A pose is taken when the board has been found in [`LiveOptions::still_frames`] consecutive
//! images with the corners moving less than [`LiveOptions::still_rms_px`] (RMS over all
//! corners) from one image to the next ("held still"). Then the whole pattern sequence is
//! captured ([`BoardSource::sequence`]: the white image and the fringe images, through the
//! rig's synchroniser, so that a sequence with a slip is dropped), and the board is checked
//! again, both in the sequence's own white image and in one more image after it: if it moved
//! by more than the threshold from where it was held, the pose is discarded. A pose whose
//! corners are within [`LiveOptions::min_change_px`] (RMS) of a pose already taken is refused
//! as too similar (it adds nothing to the calibration).
//!
//! The source is a trait so that this crate stays free of device code: the CLI implements it
//! over `fringecast-rig`'s `LiveRig`, tests over the virtual rig.

use fringecast_core::Plane;

use crate::capture::BoardGeometry;
use crate::detect::{detect, CornerRefinement};
use crate::error::CalibError;

/// Where live board images come from.
pub trait BoardSource {
    /// One 8-bit image of the board lit by full white, or `None` when no frame came this time
    /// (a stall the source recovers from on a later call). `Err` ends the collection.
    fn white(&mut self) -> Result<Option<Plane<u8>>, String>;
    /// The pose's full sequence: the white image, then the fringe images in pattern-set order.
    /// `Dropped(reason)` when the sequence failed the synchroniser's checks.
    fn sequence(&mut self) -> Result<Sequence, String>;
}

/// The result of [`BoardSource::sequence`].
#[derive(Clone, Debug)]
pub enum Sequence {
    Images {
        white: Plane<u8>,
        fringes: Vec<Plane<u8>>,
    },
    Dropped(String),
}

/// Settings of [`collect_poses`].
#[derive(Clone, Debug, PartialEq)]
pub struct LiveOptions {
    /// Poses to collect.
    pub poses: usize,
    /// Consecutive white images in which the board must be found, held still, before its
    /// sequence is captured (at least 2: stillness is measured between images).
    pub still_frames: usize,
    /// Largest RMS corner motion (camera px) between consecutive images that counts as still;
    /// also the largest motion from the held position to the sequence's white image and to
    /// the image after the sequence.
    pub still_rms_px: f64,
    /// Smallest RMS corner distance (camera px) from every pose already taken; 0 takes every
    /// held pose.
    pub min_change_px: f64,
    /// Give up after this many white images (`None`: never).
    pub max_frames: Option<usize>,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            poses: 15,
            still_frames: 5,
            still_rms_px: 0.5,
            min_change_px: 20.0,
            max_frames: None,
        }
    }
}

impl LiveOptions {
    /// Check the options.
    pub fn validate(&self) -> Result<(), CalibError> {
        if !(1..=1000).contains(&self.poses) {
            return Err(CalibError::Option {
                what: "number of poses",
                value: self.poses as f64,
                expected: "1 to 1000",
            });
        }
        if !(2..=1000).contains(&self.still_frames) {
            return Err(CalibError::Option {
                what: "still frames",
                value: self.still_frames as f64,
                expected: "2 to 1000",
            });
        }
        if !(self.still_rms_px.is_finite() && self.still_rms_px > 0.0) {
            return Err(CalibError::Option {
                what: "still threshold (px)",
                value: self.still_rms_px,
                expected: "a positive number of pixels",
            });
        }
        if !(self.min_change_px.is_finite() && self.min_change_px >= 0.0) {
            return Err(CalibError::Option {
                what: "smallest pose change (px)",
                value: self.min_change_px,
                expected: "0 or more pixels",
            });
        }
        Ok(())
    }
}

/// What the collector is doing, for a progress display. `pose` counts from 1 (the pose being
/// collected), `of` is [`LiveOptions::poses`].
#[derive(Clone, Debug, PartialEq)]
pub enum Progress {
    /// No board in the last image.
    Searching { pose: usize, of: usize },
    /// The board is found; `still` of `needed` consecutive images held still so far.
    Holding {
        pose: usize,
        of: usize,
        still: usize,
        needed: usize,
    },
    /// The board is held still; its sequence is being captured.
    Capturing { pose: usize, of: usize },
    /// The pose was taken (`pose` of `of` done).
    Taken { pose: usize, of: usize },
    /// The board moved during the sequence (RMS px from the held position); discarded.
    Moved { pose: usize, of: usize, rms_px: f64 },
    /// The synchroniser dropped the sequence.
    Dropped {
        pose: usize,
        of: usize,
        reason: String,
    },
    /// Too close to pose `like` (1-based) already taken (RMS px); move the board.
    TooSimilar {
        pose: usize,
        of: usize,
        like: usize,
        rms_px: f64,
    },
}

impl std::fmt::Display for Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Progress::Searching { pose, of } => write!(f, "pose {pose}/{of}: looking for the board"),
            Progress::Holding {
                pose,
                of,
                still,
                needed,
            } => write!(
                f,
                "pose {pose}/{of}: board found, hold still… ({still}/{needed})"
            ),
            Progress::Capturing { pose, of } => {
                write!(f, "pose {pose}/{of}: capturing, keep holding still")
            }
            Progress::Taken { pose, of } => write!(f, "pose {pose}/{of}: taken, move the board"),
            Progress::Moved { pose, of, rms_px } => write!(
                f,
                "pose {pose}/{of}: the board moved during the capture ({rms_px:.2} px), discarded"
            ),
            Progress::Dropped { pose, of, reason } => {
                write!(f, "pose {pose}/{of}: sequence dropped ({reason})")
            }
            Progress::TooSimilar {
                pose,
                of,
                like,
                rms_px,
            } => write!(
                f,
                "pose {pose}/{of}: too close to pose {like} ({rms_px:.1} px), move or tilt the board"
            ),
        }
    }
}

/// One collected pose.
#[derive(Clone, Debug)]
pub struct LivePose {
    /// The white image of the sequence.
    pub white: Plane<u8>,
    /// The fringe images in pattern-set order.
    pub fringes: Vec<Plane<u8>>,
    /// The corners found in the sequence's white image (no sub-pixel refinement).
    pub corners: Vec<[f64; 2]>,
}

/// RMS distance between two corner lists of the same board: the smaller of the distance in
/// order and in reverse order (the detector may number a board turned by 180° from the other
/// end).
pub fn corner_rms(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    if a.len() != b.len() || a.is_empty() {
        return f64::INFINITY;
    }
    let d = |it: &mut dyn Iterator<Item = (&[f64; 2], &[f64; 2])>| {
        let s: f64 = it
            .map(|(p, q)| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
            .sum();
        (s / a.len() as f64).sqrt()
    };
    d(&mut a.iter().zip(b)).min(d(&mut a.iter().zip(b.iter().rev())))
}

fn find(img: &Plane<u8>, board: &BoardGeometry) -> Result<Option<Vec<[f64; 2]>>, CalibError> {
    detect(img, None, board, CornerRefinement::SectorBased)
}

/// Collect [`LiveOptions::poses`] held-still board poses from `source`, handing each to `sink`
/// as it is taken (0-based index, pose) and telling `progress` what happens. Returns the
/// number of white images looked at.
pub fn collect_poses(
    source: &mut dyn BoardSource,
    board: &BoardGeometry,
    opts: &LiveOptions,
    sink: &mut dyn FnMut(usize, LivePose) -> Result<(), CalibError>,
    progress: &mut dyn FnMut(&Progress),
) -> Result<usize, CalibError> {
    opts.validate()?;
    board.validate()?;
    let of = opts.poses;
    let mut taken: Vec<Vec<[f64; 2]>> = Vec::with_capacity(of);
    let mut prev: Option<Vec<[f64; 2]>> = None;
    let mut still = 0usize;
    let mut frames = 0usize;
    while taken.len() < of {
        let pose = taken.len() + 1;
        if opts.max_frames.is_some_and(|m| frames >= m) {
            return Err(CalibError::Live(format!(
                "{} of {of} poses taken in {frames} images (expected the {}×{} board held still \
                 in view; see docs/calibration-live.md)",
                taken.len(),
                board.pattern_size().0,
                board.pattern_size().1
            )));
        }
        let img = source.white().map_err(CalibError::Live)?;
        frames += 1;
        let Some(img) = img else {
            prev = None;
            still = 0;
            continue;
        };
        let Some(c) = find(&img, board)? else {
            prev = None;
            still = 0;
            progress(&Progress::Searching { pose, of });
            continue;
        };
        still = match &prev {
            Some(p) if corner_rms(p, &c) < opts.still_rms_px => still + 1,
            _ => 1,
        };
        prev = Some(c);
        progress(&Progress::Holding {
            pose,
            of,
            still: still.min(opts.still_frames),
            needed: opts.still_frames,
        });
        if still < opts.still_frames {
            continue;
        }
        let held = prev.take().unwrap_or_default();
        still = 0;
        if opts.min_change_px > 0.0 {
            let near = taken
                .iter()
                .enumerate()
                .map(|(i, t)| (i, corner_rms(t, &held)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((i, d)) = near.filter(|(_, d)| *d < opts.min_change_px) {
                progress(&Progress::TooSimilar {
                    pose,
                    of,
                    like: i + 1,
                    rms_px: d,
                });
                continue;
            }
        }
        progress(&Progress::Capturing { pose, of });
        let (white, fringes) = match source.sequence().map_err(CalibError::Live)? {
            Sequence::Images { white, fringes } => (white, fringes),
            Sequence::Dropped(reason) => {
                progress(&Progress::Dropped { pose, of, reason });
                continue;
            }
        };
        // the board must be where it was held: in the sequence's white image and after it
        let found = find(&white, board)?;
        let during = found
            .as_ref()
            .map_or(f64::INFINITY, |c| corner_rms(&held, c));
        let after = match source.white().map_err(CalibError::Live)? {
            Some(img) => {
                frames += 1;
                find(&img, board)?.map_or(f64::INFINITY, |c| corner_rms(&held, &c))
            }
            None => f64::INFINITY,
        };
        let moved = during.max(after);
        if moved >= opts.still_rms_px {
            progress(&Progress::Moved {
                pose,
                of,
                rms_px: moved,
            });
            continue;
        }
        let corners = found.unwrap_or_default();
        sink(
            taken.len(),
            LivePose {
                white,
                fringes,
                corners,
            },
        )?;
        taken.push(held);
        progress(&Progress::Taken { pose, of });
    }
    Ok(frames)
}
