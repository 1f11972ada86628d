//! The virtual rig: renders what a real camera + projector would capture, with exact ground
//! truth, so that nothing in fringecast needs hardware to run or be tested.
//!
//! * [`rig`] — the default rig (camera 640×480 with Brown distortion, projector 1140×912 as an
//!   inverse camera about 227 mm to the camera's right, toed in for an 18° triangulation angle
//!   at 700 mm), as a [`fringecast_core::Calibration`].
//! * [`scene`] — surfaces (planes, spheres, boxes, height fields) with per-point reflectance,
//!   and the named scenes `sphere`, `steps` and `bust`, each a function of time so that
//!   `--frames N` gives motion.
//! * [`render`] — ray casting: for every camera pixel, the first surface hit, whether the
//!   projector lights it (inside the projector image, facing it, not shadowed), and the
//!   intensity of every pattern image: `DN = ρ · (ambient + gain · cos θ_i · P(c))` with the
//!   projector pattern `P` (after projector gamma and defocus blur), Gaussian noise and 8-bit
//!   quantisation; mono or Bayer colour. Ground truth is the hit point (mm, camera frame) and
//!   the noise-free mean intensity.
//!
//! Deterministic: the same options and seed give the same bytes, whatever the thread count
//! (noise is drawn from a ChaCha8 stream per frame, image and row).
//!
//! The projector is modelled as showing the continuous pattern (its pixel grid is not
//! rendered), which is what a slightly defocused real projector shows.

pub mod board;
pub mod error;
pub mod render;
pub mod rig;
pub mod scene;

pub use error::SimError;
pub use render::{render_frame, RenderOptions, RenderedFrame};
pub use rig::{default_rig, diamond_rig, rig_with_camera, vertical_baseline_rig};
pub use scene::{Scene, SceneKind};
