//! `calibration.json`: a [`Calibration`] plus what reconstruction and streaming need to know
//! about the measurement patterns, and the fit report.
//!
//! The calibration's fields (`camera`, `projector`, `extrinsics`, `depth_range`) sit at the top
//! level of the JSON object, exactly as in a plain calibration file such as `rig.json`, so any
//! reader of a plain [`Calibration`] also reads `calibration.json` (the extra keys are
//! ignored), and [`CalibrationFile`] reads a plain calibration (the extra keys are optional).

use serde::{Deserialize, Serialize};

use fringecast_core::{Calibration, FringeAxis};

use crate::solve::CalibrationReport;

/// Format name written in `calibration.json`.
pub const FILE_FORMAT: &str = "fringecast-calibration";

/// The measurement fringes a calibration is meant for (the `z_min` of the geometric
/// unwrapping constraint is the calibration's `depth_range.z_min`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FringeInfo {
    /// Fringe axis of the measurement patterns.
    pub axis: FringeAxis,
    /// Periods (projector pixels), high frequency first.
    pub periods: Vec<f64>,
    /// Pattern phase offset `φ0` (radians).
    #[serde(default)]
    pub phase_offset: f64,
}

impl Default for FringeInfo {
    /// The paper's: vertical fringes, `T1 = 36`, `T2 = 380`.
    fn default() -> Self {
        Self {
            axis: FringeAxis::X,
            periods: vec![36.0, 380.0],
            phase_offset: 0.0,
        }
    }
}

/// The contents of `calibration.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationFile {
    /// [`FILE_FORMAT`] when written by fringecast.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub format: Option<String>,
    #[serde(flatten)]
    pub calibration: Calibration,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fringe: Option<FringeInfo>,
    /// How the calibration was fitted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub report: Option<CalibrationReport>,
}

impl CalibrationFile {
    /// A file for a calibration.
    pub fn new(
        calibration: Calibration,
        fringe: Option<FringeInfo>,
        report: Option<CalibrationReport>,
    ) -> Self {
        Self {
            format: Some(FILE_FORMAT.into()),
            calibration,
            fringe,
            report,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn calib() -> Calibration {
        let text = r#"{"camera":{"width":640,"height":480,"fx":1500.0,"fy":1500.0,"cx":319.3,"cy":240.6,
            "distortion":{"k1":-0.08,"k2":0.05,"p1":0.0005,"p2":-0.0003,"k3":0.0}},
            "projector":{"width":1140,"height":912,"fx":2100.0,"fy":2100.0,"cx":569.5,"cy":455.5},
            "extrinsics":{"rotation":[[0.95,0.0,0.31],[0.0,1.0,0.0],[-0.31,0.0,0.95]],"translation":[-216.3,0.0,70.3]},
            "depth_range":{"z_min":600.0,"z_max":950.0}}"#;
        serde_json::from_str(text).unwrap()
    }

    #[test]
    fn a_plain_calibration_reader_reads_the_file_and_the_file_reads_a_plain_calibration() {
        let c = calib();
        let f = CalibrationFile::new(c.clone(), Some(FringeInfo::default()), None);
        let text = serde_json::to_string_pretty(&f).unwrap();
        let plain: Calibration = serde_json::from_str(&text).unwrap();
        assert_eq!(plain, c);
        let back: CalibrationFile = serde_json::from_str(&text).unwrap();
        assert_eq!(back, f);
        let from_plain: CalibrationFile =
            serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(from_plain.calibration, c);
        assert_eq!(from_plain.fringe, None);
    }
}
