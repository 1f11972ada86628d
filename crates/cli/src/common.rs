//! What several commands share: the capture and sensing arguments (one set of defaults, from
//! [`fringecast_phase::Thresholds`]), and a capture folder sensed frame by frame through the
//! one sensing entry point, [`fringecast_geometry::Sensor`].
//!
//! No command module imports another; they all use this module and the library crates.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};

use fringecast_codec::{EncoderConfig, FrameLayout, TextureMode};
use fringecast_core::{Calibration, FringeAxis};
use fringecast_geometry::{Frame3d, FrameStats, Sensor, SensorConfig};
use fringecast_io::{CaptureFolder, FrameBuffers, FrameSlices};
use fringecast_phase::compensate::Compensation;
use fringecast_phase::correspondence::{DecodeConfig, ManifestCheck};
use fringecast_phase::Thresholds;
#[cfg(feature = "video")]
use fringecast_video::VideoSpec;

/// A capture folder and how to read it: `DIR` with `DIR/capture.json`, or `--manifest FILE`.
#[derive(Debug, Args)]
pub struct CaptureArgs {
    /// Capture folder (with capture.json, or described by --manifest).
    pub dir: PathBuf,
    /// The manifest (default: DIR/capture.json), for folders made by other tools.
    #[arg(long)]
    pub manifest: Option<PathBuf>,
}

impl CaptureArgs {
    /// Open the capture folder.
    pub fn open(&self) -> Result<CaptureFolder> {
        Ok(CaptureFolder::open_any(
            &self.dir,
            self.manifest.as_deref(),
        )?)
    }
}

/// The mask thresholds of 3D sensing, on the 8-bit scale (scaled by 257 for 16-bit
/// captures). The defaults are [`Thresholds::SENSING`].
#[derive(Clone, Debug, Args)]
pub struct SensingArgs {
    /// Smallest fringe amplitude I'' (DN, 8-bit scale) for a valid pixel.
    #[arg(long, default_value_t = Thresholds::SENSING.min_amplitude)]
    pub min_amplitude: f32,
    /// Smallest data modulation I''/I' for a valid pixel.
    #[arg(long, default_value_t = Thresholds::SENSING.min_modulation)]
    pub min_modulation: f32,
    /// Smallest white − black difference (DN, 8-bit scale; sets with both references).
    #[arg(long, default_value_t = Thresholds::SENSING.min_contrast)]
    pub min_contrast: f32,
    /// Smallest Gray-code bit margin (DN, 8-bit scale; sets with a Gray code).
    #[arg(long, default_value_t = Thresholds::SENSING.min_code_contrast)]
    pub min_code_contrast: f32,
    /// Erode the valid mask by this many pixels (removes mixed pixels at edges).
    #[arg(long, default_value_t = 1)]
    pub erode: usize,
    /// Sets with both axes coded: the coordinate to triangulate with (auto: the one the
    /// calibration conditions better).
    #[arg(long, value_enum, default_value_t = AxisArg::Auto)]
    pub axis: AxisArg,
    #[command(flatten)]
    pub decoder: DecoderArgs,
}

/// `--axis`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum AxisArg {
    /// The better-conditioned coordinate, from the calibration.
    Auto,
    /// The projector column (vertical fringes).
    X,
    /// The projector row (horizontal fringes).
    Y,
}

/// `--manifest-check` ([`ManifestCheck`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ManifestCheckArg {
    /// Warn above 30 % disagreeing code edges (20 % of pixels), fail above 60 % (40 %).
    Auto,
    /// Warn, never fail.
    Warn,
    /// Fail above 30 % (20 %).
    Fail,
    /// No verdict (inconsistent pixels are still masked).
    Off,
}

/// Decoder options of absolute-coded sets (Gray code, multi-frequency), shared by 3D sensing
/// and correspondence decoding; `--saturation` applies to every set.
#[derive(Clone, Debug, Args)]
pub struct DecoderArgs {
    /// Sample value at which the sensor clips, in the capture's own DN (default: 255 for
    /// 8-bit captures, 65535 for 16-bit ones; e.g. 4095 for 12-bit data in 16-bit files).
    /// Clipped samples are dropped where the phase-shift group has more than three steps.
    #[arg(long, value_name = "DN")]
    pub saturation: Option<f32>,
    /// What a decode that disagrees with its manifest does (see docs/capture-manifest.md).
    #[arg(long, value_enum, default_value_t = ManifestCheckArg::Auto)]
    pub manifest_check: ManifestCheckArg,
    /// Phase-error compensation of the finest phase-shift group (non-sinusoidal fringes:
    /// projector gamma, defocused binary patterns): `none`, `self` (a look-up table built from
    /// each frame's own phase) or the path of a calibrated phase table (docs/phase-lut.md).
    /// Default: the manifest's `phase_correction`, else none.
    #[arg(long, value_name = "none|self|FILE")]
    pub phase_correction: Option<String>,
}

/// The compensation named `spec` (`none`, `self` or a phase-table path, resolved against
/// `base` when relative).
pub fn compensation_from(spec: &str, base: &Path) -> Result<Compensation> {
    Ok(match spec {
        "none" => Compensation::None,
        "self" => Compensation::SelfCalibrated,
        path => {
            let p = base.join(path);
            let bytes = fringecast_io::limits::read_limited(
                &p,
                fringecast_phase::compensate::MAX_TEXT as u64,
            )
            .with_context(|| format!("phase table {}", p.display()))?;
            let text = std::str::from_utf8(&bytes).map_err(|_| {
                anyhow::anyhow!(
                    "phase table {}: not UTF-8 text (docs/phase-lut.md)",
                    p.display()
                )
            })?;
            let lut = fringecast_phase::compensate::PhaseLut::parse(text).map_err(|e| {
                anyhow::anyhow!("phase table {}: {e} (docs/phase-lut.md)", p.display())
            })?;
            Compensation::Lut(lut)
        }
    })
}

impl DecoderArgs {
    /// The clipping value for a capture of `bit_depth` bits.
    pub fn saturation(&self, bit_depth: u8) -> Result<f32> {
        let max = if bit_depth > 8 { 65535.0 } else { 255.0 };
        match self.saturation {
            None => Ok(Thresholds::saturation(bit_depth)),
            Some(s) if s.is_finite() && s >= 1.0 && s <= max => Ok(s),
            Some(s) => anyhow::bail!(
                "--saturation {s}: expected a sample value from 1 to {max} for a {bit_depth}-bit \
                 capture"
            ),
        }
    }

    /// The manifest check.
    pub fn manifest_check(&self) -> ManifestCheck {
        match self.manifest_check {
            ManifestCheckArg::Auto => ManifestCheck::Auto,
            ManifestCheckArg::Warn => ManifestCheck::Warn,
            ManifestCheckArg::Fail => ManifestCheck::Fail,
            ManifestCheckArg::Off => ManifestCheck::Off,
        }
    }

    /// The phase-error compensation: `--phase-correction` (a path relative to the working
    /// directory), else the manifest's `phase_correction` (relative to the capture folder
    /// `root`), else none.
    pub fn compensation(&self, manifest: Option<&str>, root: &Path) -> Result<Compensation> {
        match (&self.phase_correction, manifest) {
            (Some(s), _) => compensation_from(s, Path::new(".")),
            (None, Some(s)) => compensation_from(s, root),
            (None, None) => Ok(Compensation::None),
        }
    }
}

impl SensingArgs {
    /// The thresholds given (8-bit scale).
    pub fn thresholds(&self) -> Thresholds {
        Thresholds {
            min_amplitude: self.min_amplitude,
            min_modulation: self.min_modulation,
            min_contrast: self.min_contrast,
            min_code_contrast: self.min_code_contrast,
        }
    }

    /// The sensor configuration for a capture of `bit_depth` bits.
    pub fn sensor_config(
        &self,
        bit_depth: u8,
        z_min: Option<f64>,
        compensation: Compensation,
    ) -> Result<SensorConfig> {
        Ok(SensorConfig {
            z_min,
            erode: self.erode,
            axis: match self.axis {
                AxisArg::Auto => None,
                AxisArg::X => Some(FringeAxis::X),
                AxisArg::Y => Some(FringeAxis::Y),
            },
            saturation: self.decoder.saturation(bit_depth)?,
            manifest_check: self.decoder.manifest_check(),
            compensation,
            ..SensorConfig::for_capture(self.thresholds(), bit_depth)
        })
    }
}

/// The mask thresholds of correspondence decoding, on the 8-bit scale. The defaults are
/// [`Thresholds::CORRESPONDENCE`] (lower amplitude and modulation than 3D sensing, for
/// coverage; the contrast thresholds are the same).
#[derive(Clone, Debug, Args)]
pub struct DecodeThresholdArgs {
    /// Smallest fringe amplitude I'' (DN, 8-bit scale).
    #[arg(long, default_value_t = Thresholds::CORRESPONDENCE.min_amplitude)]
    pub min_amplitude: f32,
    /// Smallest data modulation I''/I'.
    #[arg(long, default_value_t = Thresholds::CORRESPONDENCE.min_modulation)]
    pub min_modulation: f32,
    /// Smallest white − black difference (DN, 8-bit scale).
    #[arg(long, default_value_t = Thresholds::CORRESPONDENCE.min_contrast)]
    pub min_contrast: f32,
    /// Smallest Gray-code bit margin (DN, 8-bit scale).
    #[arg(long, default_value_t = Thresholds::CORRESPONDENCE.min_code_contrast)]
    pub min_code_contrast: f32,
    #[command(flatten)]
    pub decoder: DecoderArgs,
}

impl DecodeThresholdArgs {
    /// The decoder configuration for a capture of `bit_depth` bits.
    pub fn decode_config(&self, bit_depth: u8, compensation: Compensation) -> Result<DecodeConfig> {
        Ok(DecodeConfig {
            saturation: self.decoder.saturation(bit_depth)?,
            manifest_check: self.decoder.manifest_check(),
            compensation,
            ..DecodeConfig::with_thresholds(
                Thresholds {
                    min_amplitude: self.min_amplitude,
                    min_modulation: self.min_modulation,
                    min_contrast: self.min_contrast,
                    min_code_contrast: self.min_code_contrast,
                },
                bit_depth,
            )
        })
    }
}

/// The calibration of a capture: `--calib FILE` (any format), else `DIR/rig.json`.
pub fn load_calibration(dir: &Path, calib: Option<&Path>) -> Result<(PathBuf, Calibration)> {
    let path = fringecast_io::capture_calibration_path(dir, calib)?;
    let c = read_calibration(&path)?;
    Ok((path, c))
}

/// Read a calibration file in any format: fringecast JSON, or OpenCV YAML/XML (with the
/// `calibration` feature).
pub fn read_calibration(path: &Path) -> Result<Calibration> {
    #[cfg(feature = "calibration")]
    {
        Ok(fringecast_calib::read_any_calibration(path)?)
    }
    #[cfg(not(feature = "calibration"))]
    {
        anyhow::ensure!(
            !fringecast_io::is_opencv_calibration(path),
            "{}: reading OpenCV YAML/XML calibrations needs OpenCV, and this fringecast was \
             built without its `calibration` feature; convert it with a full build \
             (`fringecast import-calibration --opencv`) or give calibration.json",
            path.display()
        );
        Ok(fringecast_io::read_calibration(path)?)
    }
}

/// A capture folder sensed frame by frame into one reused [`Frame3d`].
pub struct SensedCapture {
    pub cap: CaptureFolder,
    pub calib_path: PathBuf,
    pub calib: Calibration,
    pub sensor: Sensor,
    pub frame: Frame3d,
    bufs: FrameBuffers,
}

impl SensedCapture {
    /// Open the capture, read its calibration (`calib`, else `DIR/rig.json`), build the
    /// sensor for its pattern set and check that every image file exists.
    pub fn open(
        capture: &CaptureArgs,
        calib: Option<&Path>,
        sensing: &SensingArgs,
        z_min: Option<f64>,
    ) -> Result<Self> {
        let cap = capture.open()?;
        let m = &cap.manifest;
        let (calib_path, calib) = load_calibration(&capture.dir, calib)?;
        let comp = sensing
            .decoder
            .compensation(m.phase_correction.as_deref(), &cap.root)?;
        let cfg = sensing.sensor_config(m.bit_depth, z_min, comp)?;
        let sensor = Sensor::new(&calib, &m.patterns, m.width, m.height, m.bayer, cfg)
            .with_context(|| {
                format!(
                    "calibration {} does not fit capture {}",
                    calib_path.display(),
                    capture.dir.display()
                )
            })?;
        cap.check_files()?;
        Ok(Self {
            frame: Frame3d::new(m.width, m.height),
            bufs: cap.frame_buffers(),
            cap,
            calib_path,
            calib,
            sensor,
        })
    }

    /// Read frame `i` and sense it into `self.frame`; the sensor's warnings (a manifest that
    /// disagrees with the capture, depths outside the calibrated range) are logged.
    pub fn sense(&mut self, i: usize) -> Result<FrameStats> {
        self.cap.read_frame(i, &mut self.bufs)?;
        let st = match self.bufs.as_slices() {
            FrameSlices::U8(s) => self.sensor.process(&s, &mut self.frame),
            FrameSlices::U16(s) => self.sensor.process(&s, &mut self.frame),
        }
        .with_context(|| format!("frame {i}"))?;
        for w in self.sensor.warnings() {
            tracing::warn!("frame {i}: {w}");
        }
        Ok(st)
    }

    /// Pixels of the last frame with a clipped sample that the phase-shift method could not
    /// do without, along the triangulation axis (`None` for the two-frequency pipeline, which
    /// counts them as low modulation).
    pub fn saturated(&self) -> Option<usize> {
        match &self.sensor {
            Sensor::TwoFrequency(_) => None,
            Sensor::Absolute(r) => {
                let slot = match r.axis() {
                    FringeAxis::X => 0,
                    FringeAxis::Y => 1,
                };
                r.correspondence().stats[slot].map(|s| s.saturated)
            }
        }
    }
}

/// Write a whole file through a hidden sibling and a rename, refusing to replace `target`
/// unless `force`.
pub fn write_staged_file(target: &Path, bytes: &[u8], force: bool) -> Result<()> {
    anyhow::ensure!(
        force || !target.exists(),
        "{} already exists (pass --force to replace it)",
        target.display()
    );
    let name = target
        .file_name()
        .with_context(|| format!("{}: output path has no file name", target.display()))?
        .to_string_lossy()
        .into_owned();
    let parent = match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    anyhow::ensure!(
        parent.is_dir(),
        "{}: the output's parent directory does not exist",
        parent.display()
    );
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let r = fringecast_io::output::write_file(&tmp, bytes)
        .map_err(anyhow::Error::from)
        .and_then(|()| {
            std::fs::rename(&tmp, target)
                .with_context(|| format!("renaming to {}", target.display()))
        });
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

// ---- the frame codec (encode, eval) ----

/// Codec options shared by `encode` and `eval`.
#[derive(Debug, Args)]
pub struct CodecOpts {
    /// Frame layout: paper, luma_tiles, luma_tiles_dual or paper_mosaic.
    #[arg(long, default_value = "paper")]
    pub layout: String,
    /// Scale s (default T2/T1 + 1.1).
    #[arg(long)]
    pub scale: Option<f64>,
    /// Store the raw Bayer value (colour captures) instead of grey texture.
    #[arg(long)]
    pub grey_texture: bool,
    /// Fine factor k of luma_tiles_dual (default 4).
    #[arg(long)]
    pub fine: Option<f64>,
}

/// The frame encoder configuration for a sensed capture: the fringe axis and periods of its
/// pattern set, the texture of its camera, and the options.
pub fn encoder_config(sc: &SensedCapture, o: &CodecOpts) -> Result<EncoderConfig> {
    let m = &sc.cap.manifest;
    let periods: Vec<(FringeAxis, f64)> = m
        .patterns
        .groups
        .iter()
        .filter_map(|g| g.as_phase_shift().map(|p| (p.axis, p.period)))
        .collect();
    let axis = periods.first().map(|p| p.0).unwrap_or(FringeAxis::X);
    let t1 = sc.sensor.period();
    let t2 = periods.iter().map(|p| p.1).fold(t1, f64::max);
    let layout = FrameLayout::parse(&o.layout)?;
    let texture = match (m.bayer, o.grey_texture) {
        (Some(cfa), false) => TextureMode::Bayer { cfa },
        _ => TextureMode::Grey,
    };
    let mut cfg = EncoderConfig {
        scale: o.scale,
        texture,
        ..EncoderConfig::new(layout, axis, t1, t2)
    };
    if let Some(k) = o.fine {
        cfg.fine_factor = k;
    }
    Ok(cfg)
}

/// `base` with the layout and fine factor a video specification overrides.
#[cfg(feature = "video")]
pub fn encoder_config_for(base: &EncoderConfig, spec: Option<&VideoSpec>) -> EncoderConfig {
    let mut c = base.clone();
    if let Some(s) = spec {
        if let Some(l) = s.layout {
            c.layout = l;
        }
        if let Some(k) = s.fine_factor {
            c.fine_factor = k;
        }
        if let Some(p) = s.pixel {
            c.sample_bits = p.sample_bits();
        }
    }
    c
}
