//! The projector output (`docs/projector.md`): a pattern sequence in a borderless fullscreen
//! window on one monitor of an X display, one pattern per refresh or per N refreshes, with the
//! time each was presented; stills (white, black, one pattern) for focusing and calibration;
//! projector gamma pre-compensation.
//!
//! * [`WindowProjector`]: the [`crate::Projector`] of `[projector] kind = "window"` (winit +
//!   softbuffer on X11).
//! * [`run_project`]: what `fringecast project` does (hold a still, or cycle the sequence).
//!
//! A DLP projector that stores its sequence (`kind = "dlp"`) needs no window: `fringecast
//! patterns` writes its images, and its trigger output drives the camera (see the doc).

pub mod frames;
pub mod monitor;
pub mod window;

pub use frames::{gamma_lut, output_lut, Frames};
pub use monitor::{MonitorInfo, DEFAULT_REFRESH_HZ};
pub use window::{display_name, shutdown_window_system, WindowProjector};

use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use fringecast_core::PatternSet;

use crate::config::ProjectorKind;
use crate::{Projector, ProjectorConfig, RigError, Still};

/// `white`, `black` or a pattern index (`0`, `1`, …), as `fringecast project --still` takes it.
impl FromStr for Still {
    type Err = RigError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "white" => Ok(Still::White),
            "black" => Ok(Still::Black),
            t => t.parse::<usize>().map(Still::Pattern).map_err(|_| {
                RigError::Config(format!(
                    "still {s:?}: expected white, black or a pattern index (0, 1, …)"
                ))
            }),
        }
    }
}

/// What `fringecast project` shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProjectMode {
    /// Hold one image (focusing, calibration boards, checking one pattern).
    Hold(Still),
    /// Show the sequence in order, again and again, at the configured rate.
    Cycle,
}

impl ProjectMode {
    /// From the command line's `--still` and `--cycle` (at most one; neither holds white).
    pub fn from_args(still: Option<Still>, cycle: bool) -> Result<Self, RigError> {
        match (still, cycle) {
            (Some(_), true) => Err(RigError::Config(
                "--still and --cycle exclude each other: hold one image or cycle the sequence"
                    .into(),
            )),
            (Some(s), false) => Ok(ProjectMode::Hold(s)),
            (None, true) => Ok(ProjectMode::Cycle),
            (None, false) => Ok(ProjectMode::Hold(Still::White)),
        }
    }
}

/// `fringecast project`: open the projector window for `set` and hold a still or cycle the
/// sequence until `stop` is set or someone presses Escape/Q on the window (or closes it).
/// Cycling logs the presented rate every few seconds.
pub fn run_project(
    cfg: &ProjectorConfig,
    set: &PatternSet,
    mode: ProjectMode,
    stop: &AtomicBool,
) -> Result<(), RigError> {
    match cfg.kind {
        ProjectorKind::Window => {}
        ProjectorKind::Dlp => {
            return Err(RigError::Config(
                "[projector] kind = \"dlp\": the projector shows its stored sequence itself; \
                 write its images with `fringecast patterns` and load them with the \
                 projector's own tool (docs/projector.md)"
                    .into(),
            ))
        }
        ProjectorKind::Emulated => {
            return Err(RigError::Config(
                "[projector] kind = \"emulated\" has no screen to show; use kind = \"window\""
                    .into(),
            ))
        }
    }
    let mut p = WindowProjector::open(cfg, set)?;
    let running = |p: &WindowProjector| !stop.load(Ordering::Relaxed) && !p.user_quit();
    match mode {
        ProjectMode::Hold(still) => {
            p.show(still)?;
            tracing::info!("holding {still:?}; Escape or Q on the window ends");
            while running(&p) {
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        ProjectMode::Cycle => {
            let n = p.pattern_count();
            if n == 0 {
                return Err(RigError::Config("the pattern set has no patterns".into()));
            }
            tracing::info!("cycling {n} patterns; Escape or Q on the window ends");
            let mut k = 0;
            let mut since = Instant::now();
            let mut shown = 0u64;
            while running(&p) {
                p.show(Still::Pattern(k))?;
                k = (k + 1) % n;
                shown += 1;
                let dt = since.elapsed();
                if dt >= Duration::from_secs(5) {
                    let rate = shown as f64 / dt.as_secs_f64();
                    tracing::info!(
                        "{rate:.2} patterns/s ({:.2} 3D frames/s at {n} patterns)",
                        rate / n as f64
                    );
                    since = Instant::now();
                    shown = 0;
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stills_parse_from_the_command_line() {
        assert_eq!("white".parse::<Still>().unwrap(), Still::White);
        assert_eq!("Black".parse::<Still>().unwrap(), Still::Black);
        assert_eq!("4".parse::<Still>().unwrap(), Still::Pattern(4));
        let e = "grey".parse::<Still>().unwrap_err().to_string();
        assert!(e.contains("\"grey\"") && e.contains("white, black"), "{e}");
        assert!("-1".parse::<Still>().is_err());
    }

    #[test]
    fn still_parse_errors_fit_clap() {
        // clap's FromStr value parser needs an error that converts into
        // Box<dyn Error + Send + Sync>
        fn boxed<E: Into<Box<dyn std::error::Error + Send + Sync + 'static>>>(e: E) -> String {
            e.into().to_string()
        }
        let e = "x".parse::<Still>().unwrap_err();
        assert!(boxed(e).contains("white, black"));
    }

    #[test]
    fn modes_from_the_command_line() {
        assert_eq!(
            ProjectMode::from_args(None, false).unwrap(),
            ProjectMode::Hold(Still::White)
        );
        assert_eq!(
            ProjectMode::from_args(Some(Still::Pattern(2)), false).unwrap(),
            ProjectMode::Hold(Still::Pattern(2))
        );
        assert_eq!(
            ProjectMode::from_args(None, true).unwrap(),
            ProjectMode::Cycle
        );
        let e = ProjectMode::from_args(Some(Still::Black), true).unwrap_err();
        assert!(e.to_string().contains("exclude each other"), "{e}");
    }

    #[test]
    fn project_refuses_kinds_without_a_window() {
        let set = PatternSet::two_frequency(64, 48, fringecast_core::FringeAxis::X, 16.0, 64.0);
        let stop = AtomicBool::new(true);
        for (kind, want) in [
            (ProjectorKind::Dlp, "fringecast patterns"),
            (ProjectorKind::Emulated, "no screen"),
        ] {
            let cfg = ProjectorConfig {
                kind,
                display: None,
                monitor: None,
                refreshes_per_pattern: 1,
                gamma: None,
                levels: [0, 255],
            };
            let e = run_project(&cfg, &set, ProjectMode::Cycle, &stop).unwrap_err();
            assert!(e.to_string().contains(want), "{e}");
        }
    }
}
