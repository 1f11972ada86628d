//! Choosing the monitor the projector window covers, and the checks on it. Plain data, so the
//! rules are tested without a display.

use std::time::Duration;

use crate::config::MonitorChoice;
use crate::RigError;

/// The refresh rate assumed when the display does not report one.
pub const DEFAULT_REFRESH_HZ: f64 = 60.0;

/// One monitor (RandR CRTC) of the display, as the window system reports it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MonitorInfo {
    /// Position in the display's monitor list (0 = first).
    pub index: usize,
    /// The output name (e.g. `HDMI-1`), when known.
    pub name: Option<String>,
    /// Size in pixels (the current video mode).
    pub width: u32,
    pub height: u32,
    /// Top-left corner on the X screen.
    pub x: i32,
    pub y: i32,
    /// The current video mode's refresh rate in mHz, when known.
    pub refresh_millihertz: Option<u32>,
}

impl MonitorInfo {
    /// A name for messages: `HDMI-1 (monitor 1, 1140×912 at +1920+0)`.
    pub fn describe(&self) -> String {
        format!(
            "{} (monitor {}, {}×{} at {:+}{:+})",
            self.name.as_deref().unwrap_or("unnamed"),
            self.index,
            self.width,
            self.height,
            self.x,
            self.y
        )
    }

    /// The refresh period of the current video mode ([`DEFAULT_REFRESH_HZ`] when unknown).
    pub fn refresh_period(&self) -> Duration {
        refresh_period(self.refresh_millihertz)
    }
}

/// The refresh period for a refresh rate in mHz; [`DEFAULT_REFRESH_HZ`] when unknown or zero.
pub fn refresh_period(millihertz: Option<u32>) -> Duration {
    let hz = match millihertz {
        Some(m) if m > 0 => f64::from(m) / 1000.0,
        _ => DEFAULT_REFRESH_HZ,
    };
    Duration::from_secs_f64(1.0 / hz)
}

/// Pick the monitor: by index or by name; by default the last one (a projector is usually the
/// second output). The error lists the monitors there are.
pub fn select<'a>(
    monitors: &'a [MonitorInfo],
    choice: Option<&MonitorChoice>,
) -> Result<&'a MonitorInfo, RigError> {
    let list = || {
        if monitors.is_empty() {
            "the display reports no monitors".to_string()
        } else {
            let all: Vec<String> = monitors.iter().map(MonitorInfo::describe).collect();
            format!("the display has {}", all.join(", "))
        }
    };
    let found = match choice {
        None => monitors.last(),
        Some(MonitorChoice::Index(i)) => monitors.get(*i),
        Some(MonitorChoice::Name(n)) => monitors.iter().find(|m| m.name.as_deref() == Some(n)),
    };
    found.ok_or_else(|| RigError::NotFound {
        device: match choice {
            None => "monitor".to_string(),
            Some(MonitorChoice::Index(i)) => format!("monitor {i}"),
            Some(MonitorChoice::Name(n)) => format!("monitor {n:?}"),
        },
        detail: list(),
    })
}

/// Refuse a monitor whose size is not the projector's: the patterns would be scaled or cut, and
/// the calibration would not hold. Both sizes are in the message.
pub fn check_size(monitor: &MonitorInfo, projector: (usize, usize)) -> Result<(), RigError> {
    let (pw, ph) = projector;
    if (monitor.width as usize, monitor.height as usize) == (pw, ph) {
        return Ok(());
    }
    Err(RigError::Display(format!(
        "{} is {}×{} but the projector (calibration and pattern set) is {pw}×{ph}; set the \
         output's mode to {pw}×{ph} (e.g. `xrandr --output {} --mode {pw}x{ph}`) or choose \
         another monitor",
        monitor.describe(),
        monitor.width,
        monitor.height,
        monitor.name.as_deref().unwrap_or("OUTPUT"),
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mon(index: usize, name: &str, w: u32, h: u32, x: i32) -> MonitorInfo {
        MonitorInfo {
            index,
            name: Some(name.into()),
            width: w,
            height: h,
            x,
            y: 0,
            refresh_millihertz: Some(60_000),
        }
    }

    #[test]
    fn choose_by_default_index_and_name() {
        let ms = [
            mon(0, "eDP-1", 1920, 1080, 0),
            mon(1, "HDMI-1", 1140, 912, 1920),
        ];
        assert_eq!(select(&ms, None).unwrap().index, 1);
        assert_eq!(
            select(&ms, Some(&MonitorChoice::Index(0))).unwrap().index,
            0
        );
        let n = MonitorChoice::Name("HDMI-1".into());
        assert_eq!(select(&ms, Some(&n)).unwrap().index, 1);
    }

    #[test]
    fn a_missing_monitor_lists_the_ones_there_are() {
        let ms = [
            mon(0, "eDP-1", 1920, 1080, 0),
            mon(1, "HDMI-1", 1140, 912, 1920),
        ];
        let e = select(&ms, Some(&MonitorChoice::Index(2)))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("monitor 2") && e.contains("eDP-1") && e.contains("HDMI-1"),
            "{e}"
        );
        let e = select(&ms, Some(&MonitorChoice::Name("DP-3".into())))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("\"DP-3\"") && e.contains("1140×912 at +1920+0"),
            "{e}"
        );
        let e = select(&[], None).unwrap_err().to_string();
        assert!(e.contains("no monitors"), "{e}");
    }

    #[test]
    fn a_monitor_of_another_size_is_refused_with_both_sizes() {
        let m = mon(1, "HDMI-1", 1920, 1080, 1920);
        assert!(check_size(&m, (1920, 1080)).is_ok());
        let e = check_size(&m, (1140, 912)).unwrap_err();
        assert!(matches!(e, RigError::Display(_)));
        let e = e.to_string();
        assert!(e.contains("1920×1080") && e.contains("1140×912"), "{e}");
        assert!(e.contains("xrandr --output HDMI-1 --mode 1140x912"), "{e}");
    }

    #[test]
    fn refresh_period_from_the_mode_or_60_hz() {
        let p = refresh_period(Some(120_000));
        assert!((p.as_secs_f64() - 1.0 / 120.0).abs() < 1e-9);
        for unknown in [None, Some(0)] {
            let p = refresh_period(unknown);
            assert!((p.as_secs_f64() - 1.0 / 60.0).abs() < 1e-9);
        }
    }
}
