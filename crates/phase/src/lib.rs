//! Phase-shifting profilometry kernels: pattern images, wrapped phase, modulation and texture,
//! absolute phase by the enhanced two-frequency method, the median jump fix, and demosaicing of
//! Bayer textures.
//!
//! Conventions are those of `fringecast-core`. Phase values are `f32` radians. A wrapped phase
//! from a group with period `T` is reported *without* the group's phase offset, so that it is
//! congruent to `2π c / T` modulo `2π`, where `c` is the projector coordinate; the absolute
//! phase is then exactly `Φ = 2π c / T`. Invalid pixels carry `NaN` phase.
//!
//! Every per-pixel kernel here is written as a plain scalar loop over slices (the correctness
//! oracle); the parallel drivers split images into row strips with rayon and call the same
//! kernels, so they give bit-identical results.
//!
//! No function here allocates per call unless its name says so (`*_alloc`/`render_*`), and none
//! does I/O.

pub mod compensate;
pub mod correspondence;
pub mod demosaic;
pub mod error;
pub mod fastmath;
pub mod gray;
pub mod hierarchical;
pub mod pattern;
pub mod thresholds;
pub mod unwrap;
pub mod wrap;

pub use error::PhaseError;
pub use thresholds::Thresholds;

/// A pixel sample type that fringe images may have: 8- or 16-bit integers, or `f32`.
pub trait Sample: Copy + Send + Sync + 'static {
    /// The value as `f32` digital numbers.
    fn to_f32(self) -> f32;

    /// The largest value a sensor of this type reports (255, 65535; 1 for `f32`).
    const FULL_SCALE: f32;

    /// The slice itself when the samples are bytes (lets 8-bit fast paths take over).
    fn as_bytes(slice: &[Self]) -> Option<&[u8]> {
        let _ = slice;
        None
    }
}

impl Sample for u8 {
    const FULL_SCALE: f32 = 255.0;

    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }

    fn as_bytes(slice: &[Self]) -> Option<&[u8]> {
        Some(slice)
    }
}

impl Sample for u16 {
    const FULL_SCALE: f32 = 65535.0;

    #[inline(always)]
    fn to_f32(self) -> f32 {
        self as f32
    }
}

impl Sample for f32 {
    const FULL_SCALE: f32 = 1.0;

    #[inline(always)]
    fn to_f32(self) -> f32 {
        self
    }
}

/// Rows per parallel work item: large enough to amortise scheduling, small enough to balance
/// two to sixteen threads on a 480-row image.
pub(crate) const STRIP_ROWS: usize = 16;
