//! Pattern sets: which fringe images a projector shows, in capture order.
//!
//! A phase-shift group of `N` images with period `T` (projector pixels) along an axis shows
//!
//! ```text
//! I_k(c) = ½ + ½ · cos(2π c / T + φ0 + δ_k),   k = 0 … N−1
//! ```
//!
//! where `c` is the projector coordinate along the axis (`u^p` for [`FringeAxis::X`], `v^p` for
//! [`FringeAxis::Y`]) in the pixel convention of the crate docs, and the shifts `δ_k` are equally
//! spaced by `2π/N`. The default three-step shifts are `δ = (−2π/3, 0, +2π/3)`. The wrapped
//! phase recovered from such a group is `φ = (2π c / T + φ0) mod 2π`, so the absolute phase
//! `Φ` gives back `c = (Φ − φ0) · T / (2π)`.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::error::CoreError;

/// The projector axis along which fringe intensity varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FringeAxis {
    /// Intensity varies with the projector column `u^p` (vertical stripes).
    X,
    /// Intensity varies with the projector row `v^p` (horizontal stripes).
    Y,
}

impl FringeAxis {
    /// The coordinate along this axis of a projector pixel `(u, v)`.
    #[inline]
    pub fn pick(self, u: f64, v: f64) -> f64 {
        match self {
            FringeAxis::X => u,
            FringeAxis::Y => v,
        }
    }

    /// Number of projector pixels along this axis.
    pub fn extent(self, width: usize, height: usize) -> usize {
        match self {
            FringeAxis::X => width,
            FringeAxis::Y => height,
        }
    }
}

/// One phase-shifted set of sinusoidal fringes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseShiftGroup {
    pub axis: FringeAxis,
    /// Fringe period in projector pixels.
    pub period: f64,
    /// Number of images `N` (≥ 3).
    pub steps: usize,
    /// Phase shift `δ_k` of each image in radians, in capture order.
    pub shifts: Vec<f64>,
    /// Constant phase offset `φ0` (radians) of the patterns.
    #[serde(default)]
    pub phase_offset: f64,
}

impl PhaseShiftGroup {
    /// `N` images at `period`, shifts `δ_k = 2π (k − ⌊N/2⌋) / N` (for `N = 3`: −2π/3, 0, 2π/3).
    pub fn new(axis: FringeAxis, period: f64, steps: usize) -> Self {
        let shifts = (0..steps)
            .map(|k| 2.0 * PI * (k as f64 - (steps / 2) as f64) / steps as f64)
            .collect();
        Self {
            axis,
            period,
            steps,
            shifts,
            phase_offset: 0.0,
        }
    }

    /// Check the period, the number of steps and that the shifts are equally spaced by 2π/N.
    pub fn validate(&self) -> Result<(), CoreError> {
        if !(self.period.is_finite() && self.period >= 3.0 && self.period <= 1e6) {
            return Err(CoreError::Pattern(format!(
                "period {} is invalid (expected at least 3 projector pixels)",
                self.period
            )));
        }
        if self.steps < 3 || self.steps > 64 {
            return Err(CoreError::Pattern(format!(
                "a phase-shift group needs 3 to 64 steps, got {}",
                self.steps
            )));
        }
        if self.shifts.len() != self.steps {
            return Err(CoreError::Pattern(format!(
                "{} shifts given for {} steps",
                self.shifts.len(),
                self.steps
            )));
        }
        let n = self.steps as f64;
        for (k, w) in self.shifts.windows(2).enumerate() {
            let d = (w[1] - w[0]).rem_euclid(2.0 * PI);
            if (d - 2.0 * PI / n).abs() > 1e-6 {
                return Err(CoreError::Pattern(format!(
                    "shifts {k} and {} differ by {d:.6} rad, expected 2π/{} = {:.6}",
                    k + 1,
                    self.steps,
                    2.0 * PI / n
                )));
            }
        }
        if !self.phase_offset.is_finite() {
            return Err(CoreError::Pattern("phase_offset is not finite".into()));
        }
        Ok(())
    }

    /// Pattern value in `[0, 1]` of image `k` at projector coordinate `c` along the axis.
    #[inline]
    pub fn value(&self, k: usize, c: f64) -> f64 {
        0.5 + 0.5 * (2.0 * PI * c / self.period + self.phase_offset + self.shifts[k]).cos()
    }
}

/// A group of consecutive images in a pattern sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PatternGroup {
    /// Sinusoidal phase-shifted fringes.
    PhaseShift(PhaseShiftGroup),
}

impl PatternGroup {
    /// Number of images the group contributes.
    pub fn image_count(&self) -> usize {
        match self {
            PatternGroup::PhaseShift(g) => g.steps,
        }
    }
}

/// The whole sequence of projector images per 3D frame, in capture order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PatternSet {
    pub projector_width: usize,
    pub projector_height: usize,
    pub groups: Vec<PatternGroup>,
}

impl PatternSet {
    /// The paper's set: three steps at `t1` then three steps at `t2`, both along `axis`.
    pub fn two_frequency(
        projector_width: usize,
        projector_height: usize,
        axis: FringeAxis,
        t1: f64,
        t2: f64,
    ) -> Self {
        Self {
            projector_width,
            projector_height,
            groups: vec![
                PatternGroup::PhaseShift(PhaseShiftGroup::new(axis, t1, 3)),
                PatternGroup::PhaseShift(PhaseShiftGroup::new(axis, t2, 3)),
            ],
        }
    }

    /// Total number of images.
    pub fn image_count(&self) -> usize {
        self.groups.iter().map(PatternGroup::image_count).sum()
    }

    /// The first index of each group's images.
    pub fn group_offsets(&self) -> Vec<usize> {
        let mut off = 0;
        self.groups
            .iter()
            .map(|g| {
                let o = off;
                off += g.image_count();
                o
            })
            .collect()
    }

    /// Check every group and the projector size.
    pub fn validate(&self) -> Result<(), CoreError> {
        crate::plane::check_size(self.projector_width, self.projector_height)?;
        if self.groups.is_empty() {
            return Err(CoreError::Pattern("no pattern groups".into()));
        }
        for (i, g) in self.groups.iter().enumerate() {
            match g {
                PatternGroup::PhaseShift(p) => p
                    .validate()
                    .map_err(|e| CoreError::Pattern(format!("group {i}: {e}")))?,
            }
        }
        Ok(())
    }

    /// The phase-shift groups along `axis`, in capture order, with their image offsets.
    pub fn phase_groups(&self, axis: FringeAxis) -> Vec<(usize, &PhaseShiftGroup)> {
        self.group_offsets()
            .into_iter()
            .zip(&self.groups)
            .filter_map(|(o, g)| match g {
                PatternGroup::PhaseShift(p) if p.axis == axis => Some((o, p)),
                _ => None,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_three_step_shifts() {
        let g = PhaseShiftGroup::new(FringeAxis::X, 36.0, 3);
        assert!((g.shifts[0] + 2.0 * PI / 3.0).abs() < 1e-12);
        assert!(g.shifts[1].abs() < 1e-12);
        assert!((g.shifts[2] - 2.0 * PI / 3.0).abs() < 1e-12);
        g.validate().unwrap();
    }

    #[test]
    fn bad_groups_say_what_is_wrong() {
        let mut g = PhaseShiftGroup::new(FringeAxis::X, 36.0, 4);
        g.shifts.swap(1, 2);
        assert!(g.validate().unwrap_err().to_string().contains("differ"));
        let g = PhaseShiftGroup::new(FringeAxis::X, 1.0, 3);
        assert!(g.validate().unwrap_err().to_string().contains("period"));
        let s = PatternSet {
            projector_width: 1140,
            projector_height: 912,
            groups: vec![],
        };
        assert!(s.validate().is_err());
    }

    #[test]
    fn paper_set_has_six_images() {
        let s = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
        assert_eq!(s.image_count(), 6);
        assert_eq!(s.group_offsets(), vec![0, 3]);
        s.validate().unwrap();
    }
}
