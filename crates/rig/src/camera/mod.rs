//! Real cameras behind the [`Camera`] trait (`docs/cameras.md`):
//!
//! * [`aravis::AravisCamera`]: GenICam cameras (GigE Vision, USB3 Vision) through Aravis 0.8:
//!   chosen by id, pixel format, exposure, gain, ROI, software or hardware (line) trigger or
//!   free running, a stream buffer pool, the device's timestamps and frame ids, lost frames;
//! * [`ffmpeg::FfmpegCamera`]: any FFmpeg input device through libavdevice (V4L2 webcams,
//!   x11grab, …), converted to 8-bit grey. These free-run: a software trigger only notes the
//!   time, and the next frame is the first one taken after it.
//!
//! Every error names the device (vendor, model and id, or the FFmpeg format and URL) and what
//! was expected. A camera that went away gives [`RigError::Disconnected`] (or
//! [`RigError::Timeout`] when it only fell silent); [`Camera::reopen`] opens it again with the
//! same configuration once it is back.

pub mod aravis;
pub mod ffmpeg;

use crate::config::{CameraConfig, CameraKind};
use crate::{Camera, RigError};

/// Open and configure the camera a rig file's `[camera]` section names (not started: call
/// [`Camera::start`]). The emulated camera is built by [`crate::emulated`] from the virtual
/// rig, not here.
pub fn open(config: &CameraConfig) -> Result<Box<dyn Camera>, RigError> {
    match config.kind {
        CameraKind::Aravis => Ok(Box::new(aravis::AravisCamera::open(config)?)),
        CameraKind::Ffmpeg => Ok(Box::new(ffmpeg::FfmpegCamera::open(config)?)),
        CameraKind::Emulated => Err(RigError::Config(
            "camera kind `emulated` is built from the virtual rig (fringecast_rig::emulated), \
             not opened as a device"
                .into(),
        )),
    }
}
