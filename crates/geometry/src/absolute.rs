//! Reconstruction from pattern sets that encode the projector coordinate absolutely without
//! the geometric constraint: Gray code + phase shifting, multi-frequency hierarchical sets (any
//! number of periods), or a Gray code alone (see `fringecast_phase::correspondence`).
//!
//! Per frame: the correspondence decoder gives the absolute projector coordinate `c`
//! (projector pixels) along the triangulation axis per camera pixel; the mask is eroded like
//! the two-frequency pipeline's; each valid pixel's depth comes from the same
//! [`TriangulationMaps`] (mm, camera frame, OpenCV axes), and points outside the
//! calibration's depth range (±2 % of it) are dropped and counted (`FrameStats::out_of_range`).
//!
//! **Triangulation axis.** When the set encodes both axes the coordinate is chosen from the
//! calibration ([`axis_sensitivity`]): the one whose projector coordinate moves more per
//! millimetre of depth (so a pixel of coordinate error moves the point least). A rig whose
//! baseline is vertical triangulates with `y`. `SensorConfig::axis` forces one.
//!
//! **Diamond-pixel projectors.** For a set with `projector_pixels: diamond` the decoder works
//! in native columns and half rows; each decoded coordinate is mapped into the calibration's
//! square frame (`x_s = u + ¼`, `y_s = v/2`, `fringecast_core::PixelGeometry::to_square`)
//! before triangulation, and the axis choice compares the sensitivities per native pixel. A
//! mismatch that survives the size checks (a calibration edited to the native grid) puts most
//! depths outside the calibrated range: they are masked, counted (`out_of_range`) and, above
//! 30 % of the decoded pixels, warned about, naming the pixel geometry.

use std::f64::consts::PI;

use fringecast_core::{Calibration, CfaPattern, FringeAxis, PatternGroup, PatternSet};
use fringecast_phase::correspondence::{Correspondence, DecodeConfig, Decoder, ManifestWarning};
use fringecast_phase::demosaic::{demosaic_mhc, grey_to_rgb};
use fringecast_phase::Sample;

use crate::error::GeometryError;
use crate::maps::TriangulationMaps;
use crate::pipeline::{Frame3d, Frame3dMut, FrameStats, SensorConfig};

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
    /// `[x, y]` projector pixels per mm of depth (0 for an axis the set does not encode).
    sensitivity: [f64; 2],
    /// Depths kept (mm), from the calibration's depth range.
    z_keep: Option<(f32, f32)>,
    /// `(scale, shift)` from the decoded (native) coordinate to the calibration's square frame
    /// (`(1, 0)` for square pixels; see `fringecast_core::PixelGeometry`).
    to_square: (f32, f32),
    warnings: Vec<ManifestWarning>,
}

/// How many projector pixels the coordinate along each axis (`[x, y]`) moves per millimetre
/// of depth, averaged over a 5 × 5 grid of camera pixels at the middle of the calibration's
/// depth range (or at five baselines when it has none). The larger, the better conditioned
/// the triangulation with that coordinate.
pub fn axis_sensitivity(calib: &Calibration) -> [f64; 2] {
    let z = calib
        .depth_range
        .map(|d| 0.5 * (d.z_min + d.z_max))
        .unwrap_or(5.0 * calib.extrinsics.baseline().max(1.0));
    let cam = &calib.camera;
    let mut acc = [0.0f64; 2];
    let mut n = 0;
    for gy in 0..5 {
        for gx in 0..5 {
            let u = (gx as f64 + 0.5) / 5.0 * cam.width as f64 - 0.5;
            let v = (gy as f64 + 0.5) / 5.0 * cam.height as f64 - 0.5;
            let Some((x, y)) = cam.pixel_to_normalized(u, v) else {
                continue;
            };
            let at = |z: f64| {
                calib
                    .projector
                    .project(calib.extrinsics.apply([x * z, y * z, z]))
            };
            if let (Some(a), Some(b)) = (at(z - 0.5), at(z + 0.5)) {
                acc[0] += (b.0 - a.0).abs();
                acc[1] += (b.1 - a.1).abs();
                n += 1;
            }
        }
    }
    if n == 0 {
        return [0.0, 0.0];
    }
    [acc[0] / n as f64, acc[1] / n as f64]
}

impl AbsoluteReconstructor {
    /// Build the decoder and maps. `cfg.min_amplitude`, `min_modulation`, `min_contrast`,
    /// `min_code_contrast`, `saturation`, `jump_fix`, `erode`, `axis`, `manifest_check` and
    /// `compensation` apply; `z_min` and `fast` do not (no geometric constraint, no fused
    /// path).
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
            manifest_check: cfg.manifest_check,
            compensation: cfg.compensation.clone(),
            ..DecodeConfig::default()
        };
        let decoder = Decoder::new(patterns, width, height, dc)?;
        let axes = decoder.axes();
        let mut sensitivity = axis_sensitivity(calib);
        for (k, a) in [FringeAxis::X, FringeAxis::Y].into_iter().enumerate() {
            if !axes.contains(&a) {
                sensitivity[k] = 0.0;
            }
            // per native pixel (the decoder's unit): a diamond array's half rows move twice as
            // far per mm as the square frame's rows
            sensitivity[k] /= patterns.projector_pixels.to_square(a).0;
        }
        let axis = match cfg.axis {
            Some(a) if axes.contains(&a) => a,
            Some(a) => {
                return Err(GeometryError::Patterns(format!(
                    "the triangulation axis {} was asked for, but the pattern set does not \
                     encode it",
                    match a {
                        FringeAxis::X => "x",
                        FringeAxis::Y => "y",
                    }
                )))
            }
            None if axes.len() == 2 => {
                if sensitivity[1] > sensitivity[0] {
                    FringeAxis::Y
                } else {
                    FringeAxis::X
                }
            }
            None => axes[0],
        };
        let z_keep = calib.depth_range.map(|d| {
            let m = 0.02 * (d.z_max - d.z_min).abs();
            ((d.z_min - m) as f32, (d.z_max + m) as f32)
        });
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
        let to_square = patterns.projector_pixels.to_square(axis);
        let period = period * to_square.0;
        Ok(Self {
            to_square: (to_square.0 as f32, to_square.1 as f32),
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
            sensitivity,
            z_keep,
            warnings: Vec::new(),
        })
    }

    /// Projector pixels per mm of depth along `[x, y]` (0 for an axis not in the set): the
    /// conditioning behind the axis choice.
    pub fn sensitivity(&self) -> [f64; 2] {
        self.sensitivity
    }

    /// Disagreements with the manifest, and depths outside the calibrated range, found in the
    /// last frame (with `ManifestCheck::Warn`, or `Auto` below its failure share; when the
    /// check fails, the frame fails instead).
    pub fn warnings(&self) -> &[ManifestWarning] {
        &self.warnings
    }

    /// The triangulation axis.
    pub fn axis(&self) -> FringeAxis {
        self.axis
    }

    /// The period behind `Frame3d::phase` (projector pixels of the calibration's square
    /// frame: for a diamond-pixel projector along `y`, half the native period).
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

    /// Process one frame: `images` are the captures in pattern-set order. `out` is resized
    /// to the pipeline's frame size when it has another.
    pub fn process<T: Sample>(
        &mut self,
        images: &[&[T]],
        out: &mut Frame3d,
    ) -> Result<FrameStats, GeometryError> {
        if (out.width, out.height) != (self.width, self.height) {
            *out = Frame3d::new(self.width, self.height);
        }
        self.process_into(images, out.as_mut())
    }

    /// [`AbsoluteReconstructor::process`] into caller-owned buffers of exactly the frame's
    /// size (every element is written).
    pub fn process_into<T: Sample>(
        &mut self,
        images: &[&[T]],
        out: Frame3dMut<'_>,
    ) -> Result<FrameStats, GeometryError> {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        out.check(w, h)?;
        self.decoder.decode(images, &mut self.corr)?;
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
        let (a, b) = self.to_square;
        let mut decoded = 0;
        #[allow(clippy::needless_range_loop)] // three arrays read at i, one written
        for i in 0..n {
            out.phase[i] = if self.mask[i] == 1 {
                decoded += 1;
                (a * coord[i] + b) * k
            } else {
                f32::NAN
            };
        }
        self.maps
            .phase_to_xyz(out.phase, (self.period / (2.0 * PI)) as f32, out.xyz)?;
        let mut valid = 0;
        for (ph, p) in out.phase.iter_mut().zip(out.xyz.chunks_exact_mut(3)) {
            if !ph.is_finite() {
                continue;
            }
            let keep =
                p[2].is_finite() && self.z_keep.is_none_or(|(lo, hi)| (lo..=hi).contains(&p[2]));
            if keep {
                valid += 1;
            } else {
                p.fill(f32::NAN);
                *ph = f32::NAN;
            }
        }
        let out_of_range = decoded - valid;
        self.warnings.clear();
        self.warnings.extend(self.corr.warnings.iter().cloned());
        if decoded >= 500 && out_of_range * 10 > decoded * 3 {
            self.warnings.push(ManifestWarning {
                axis: self.axis,
                share: out_of_range as f32 / decoded as f32,
                checked: decoded,
                likely: "the projector's pixel geometry (a diamond-pixel DMD described with its \
                         native grid?), the projector size, or the calibration",
                message: format!(
                    "{:.0} % of the {decoded} decoded pixels triangulate outside the \
                     calibration's depth range and were dropped; likely cause: the projector's \
                     pixel geometry (a diamond-pixel DMD described with its native grid?), the \
                     projector size or the calibration do not match the capture",
                    100.0 * out_of_range as f32 / decoded as f32
                ),
            });
        }
        let tex_scale = 255.0 / self.saturation.max(1.0);
        match self.cfa {
            Some(cfa) => demosaic_mhc(&self.corr.texture, w, h, cfa, tex_scale, out.texture)?,
            None => grey_to_rgb(&self.corr.texture, tex_scale, out.texture)?,
        }
        if let Some(m) = out.mask {
            crate::pipeline::fill_mask(out.xyz, m);
        }
        let jump_fixed = self.corr.stats.iter().flatten().map(|s| s.jump_fixed).sum();
        Ok(FrameStats {
            valid,
            decoded,
            out_of_range,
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

    /// Process one frame into caller-owned buffers of exactly the frame's size.
    pub fn process_into<T: Sample>(
        &mut self,
        images: &[&[T]],
        out: Frame3dMut<'_>,
    ) -> Result<FrameStats, GeometryError> {
        match self {
            Self::TwoFrequency(r) => r.process_into(images, out),
            Self::Absolute(r) => r.process_into(images, out),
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

    /// The coordinate triangulated with.
    pub fn axis(&self) -> FringeAxis {
        self.maps().axis()
    }

    /// Warnings of the last frame (absolute-coded sets; none for the two-frequency pipeline).
    pub fn warnings(&self) -> &[ManifestWarning] {
        match self {
            Self::TwoFrequency(_) => &[],
            Self::Absolute(r) => r.warnings(),
        }
    }
}
