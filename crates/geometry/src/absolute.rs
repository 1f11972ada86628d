//! Reconstruction from pattern sets that encode the projector coordinate absolutely without
//! the geometric constraint: Gray code + phase shifting, multi-frequency hierarchical sets (any
//! number of periods), or a Gray code alone (see `fringecast_phase::correspondence`).
//!
//! Per frame: the correspondence decoder gives the absolute projector coordinate `c`
//! (projector pixels) along the triangulation axis (`x` when the set encodes it, else `y`) per
//! camera pixel; the mask is eroded like the two-frequency pipeline's; each valid pixel's
//! depth comes from the same [`TriangulationMaps`] (mm, camera frame, OpenCV axes).

use std::f64::consts::PI;

use fringecast_core::{Calibration, CfaPattern, FringeAxis, PatternGroup, PatternSet};
use fringecast_phase::correspondence::{Correspondence, DecodeConfig, Decoder};
use fringecast_phase::demosaic::{demosaic_mhc, grey_to_rgb};
use fringecast_phase::Sample;

use crate::error::GeometryError;
use crate::maps::TriangulationMaps;
use crate::pipeline::{Frame3d, FrameStats, SensorConfig};

/// The sensing pipeline for a pattern set with absolute coding.
#[derive(Debug)]
pub struct AbsoluteReconstructor {
    width: usize,
    height: usize,
    cfa: Option<CfaPattern>,
    axis: FringeAxis,
    /// The finest period along the axis (the cell width for a code alone): `Frame3d::phase`
    /// is `2π c / period`.
    period: f64,
    decoder: Decoder,
    maps: TriangulationMaps,
    corr: Correspondence,
    erode: usize,
    saturation: f32,
    mask: Vec<u8>,
    mask_tmp: Vec<u8>,
    image_count: usize,
}

impl AbsoluteReconstructor {
    /// Build the decoder and maps. `cfg.min_amplitude`, `min_modulation`, `min_contrast`,
    /// `min_code_contrast`, `saturation`,
    /// `jump_fix` and `erode` apply; `z_min` and `fast` do not (no geometric constraint, no
    /// fused path).
    pub fn new(
        calib: &Calibration,
        patterns: &PatternSet,
        width: usize,
        height: usize,
        cfa: Option<CfaPattern>,
        cfg: SensorConfig,
    ) -> Result<Self, GeometryError> {
        calib.validate()?;
        patterns
            .validate()
            .map_err(|e| GeometryError::Patterns(e.to_string()))?;
        crate::pipeline::check_sizes(calib, patterns, width, height)?;
        let dc = DecodeConfig {
            min_amplitude: cfg.min_amplitude,
            min_modulation: cfg.min_modulation,
            min_contrast: cfg.min_contrast,
            min_code_contrast: cfg.min_code_contrast,
            saturation: cfg.saturation,
            jump_fix: cfg.jump_fix,
            ..DecodeConfig::default()
        };
        let decoder = Decoder::new(patterns, width, height, dc)?;
        let axes = decoder.axes();
        let axis = if axes.contains(&FringeAxis::X) {
            FringeAxis::X
        } else {
            FringeAxis::Y
        };
        let period = patterns
            .phase_groups(axis)
            .iter()
            .map(|(_, g)| g.period)
            .fold(f64::INFINITY, f64::min);
        let period = if period.is_finite() {
            period
        } else {
            patterns
                .groups
                .iter()
                .find_map(|g| match g {
                    PatternGroup::GrayCode(c) if c.axis == axis => Some(c.cell_width),
                    _ => None,
                })
                .unwrap_or(1.0)
        };
        let maps = TriangulationMaps::new(calib, axis)?;
        let n = width * height;
        Ok(Self {
            width,
            height,
            cfa,
            axis,
            period,
            decoder,
            maps,
            corr: Correspondence::default(),
            erode: cfg.erode,
            saturation: cfg.saturation,
            mask: vec![0; n],
            mask_tmp: vec![0; n],
            image_count: patterns.image_count(),
        })
    }

    /// The triangulation axis.
    pub fn axis(&self) -> FringeAxis {
        self.axis
    }

    /// The period behind `Frame3d::phase` (projector pixels).
    pub fn period(&self) -> f64 {
        self.period
    }

    /// The triangulation maps.
    pub fn maps(&self) -> &TriangulationMaps {
        &self.maps
    }

    /// Images per 3D frame.
    pub fn image_count(&self) -> usize {
        self.image_count
    }

    /// The correspondences of the last frame processed (both axes where the set has them).
    pub fn correspondence(&self) -> &Correspondence {
        &self.corr
    }

    /// Process one frame: `images` are the captures in pattern-set order.
    pub fn process<T: Sample>(
        &mut self,
        images: &[&[T]],
        out: &mut Frame3d,
    ) -> Result<FrameStats, GeometryError> {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        self.decoder.decode(images, &mut self.corr)?;
        if (out.width, out.height) != (w, h) {
            *out = Frame3d::new(w, h);
        }
        let coord = match self.axis {
            FringeAxis::X => self.corr.x.as_deref(),
            FringeAxis::Y => self.corr.y.as_deref(),
        }
        .ok_or(GeometryError::Patterns(
            "the decoder gave no coordinate along the triangulation axis".into(),
        ))?;
        for (m, c) in self.mask.iter_mut().zip(coord) {
            *m = u8::from(c.is_finite());
        }
        for _ in 0..self.erode {
            crate::pipeline::erode3x3(&self.mask, w, h, &mut self.mask_tmp);
            std::mem::swap(&mut self.mask, &mut self.mask_tmp);
        }
        let k = (2.0 * PI / self.period) as f32;
        let mut valid = 0;
        for i in 0..n {
            out.phase[i] = if self.mask[i] == 1 {
                valid += 1;
                coord[i] * k
            } else {
                f32::NAN
            };
        }
        self.maps
            .phase_to_xyz(&out.phase, (self.period / (2.0 * PI)) as f32, &mut out.xyz)?;
        let tex_scale = 255.0 / self.saturation.max(1.0);
        match self.cfa {
            Some(cfa) => demosaic_mhc(&self.corr.texture, w, h, cfa, tex_scale, &mut out.texture)?,
            None => grey_to_rgb(&self.corr.texture, tex_scale, &mut out.texture)?,
        }
        let jump_fixed = self.corr.stats.iter().flatten().map(|s| s.jump_fixed).sum();
        Ok(FrameStats {
            valid,
            near_limit: 0,
            jump_fixed,
        })
    }
}

/// Either pipeline, chosen from the pattern set: two phase-shift groups along one axis and
/// nothing else take the enhanced two-frequency method (with the geometric constraint);
/// every other set that encodes a coordinate absolutely takes [`AbsoluteReconstructor`].
#[derive(Debug)]
pub enum Sensor {
    TwoFrequency(Box<crate::pipeline::Reconstructor>),
    Absolute(Box<AbsoluteReconstructor>),
}

impl Sensor {
    /// Pick and build the pipeline for `patterns`.
    pub fn new(
        calib: &Calibration,
        patterns: &PatternSet,
        width: usize,
        height: usize,
        cfa: Option<CfaPattern>,
        cfg: SensorConfig,
    ) -> Result<Self, GeometryError> {
        let two = patterns.groups.len() == 2
            && patterns
                .groups
                .iter()
                .all(|g| matches!(g, PatternGroup::PhaseShift(_)))
            && patterns.two_frequency_axis().is_some();
        Ok(if two {
            Self::TwoFrequency(Box::new(crate::pipeline::Reconstructor::new(
                calib, patterns, width, height, cfa, cfg,
            )?))
        } else {
            Self::Absolute(Box::new(AbsoluteReconstructor::new(
                calib, patterns, width, height, cfa, cfg,
            )?))
        })
    }

    /// Process one frame.
    pub fn process<T: Sample>(
        &mut self,
        images: &[&[T]],
        out: &mut Frame3d,
    ) -> Result<FrameStats, GeometryError> {
        match self {
            Self::TwoFrequency(r) => r.process(images, out),
            Self::Absolute(r) => r.process(images, out),
        }
    }

    /// The period behind `Frame3d::phase` (projector pixels).
    pub fn period(&self) -> f64 {
        match self {
            Self::TwoFrequency(r) => r.high_period(),
            Self::Absolute(r) => r.period(),
        }
    }

    /// The triangulation maps.
    pub fn maps(&self) -> &TriangulationMaps {
        match self {
            Self::TwoFrequency(r) => r.maps(),
            Self::Absolute(r) => r.maps(),
        }
    }
}
