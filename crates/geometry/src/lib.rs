//! Geometry of a camera + projector rig: per-pixel camera rays, the Φmin reference maps of the
//! geometric unwrapping constraint, per-pixel triangulation maps (phase → XYZ), and the
//! per-frame reconstruction pipeline ([`Reconstructor`]) from fringe images to absolute phase,
//! XYZ and texture.
//!
//! Conventions are those of `fringecast-core`: millimetres, the camera frame with OpenCV axes
//! as the world frame, pixel centres at integer coordinates.
//!
//! # Triangulation maps (reference/methods.md §3.1)
//!
//! A camera pixel with undistorted ray `d = (d_x, d_y, 1)` sees the point `X = z·d`. With
//! `X_p = R X + t` and the projector coordinate along the fringe axis
//! `c = f (X_p.a / X_p.z) + c_0` (`a` = x for vertical fringes, y for horizontal), solving for
//! `z` gives a ratio of affine functions of `c`:
//!
//! ```text
//! z = (n0 + n1·c) / (d0 + d1·c),   x = z·d_x,   y = z·d_y
//! n0 = f t_a + c_0 t_z,  n1 = −t_z,  d0 = −(c_0 r_z + f r_a),  d1 = r_z,   r = R d
//! ```
//!
//! so each pixel stores four coefficients and its ray; reconstruction costs one division and a
//! handful of multiply-adds. The coefficients are stored relative to a map-wide coordinate
//! `c_ref` to keep `f32` cancellation small. This is exact for a projector without lens
//! distortion; when the projector has distortion, [`TriangulationMaps`] refines each pixel's
//! depth by a few secant steps on the exact (distorted) projection (the slow path).

pub mod absolute;
pub mod error;
mod fast;
pub mod maps;
pub mod pipeline;

pub use absolute::{axis_sensitivity, AbsoluteReconstructor, Sensor};
pub use error::GeometryError;
pub use maps::{camera_rays, DepthRangeReport, ReferencePhase, TriangulationMaps};
pub use pipeline::{Frame3d, Frame3dMut, FrameStats, Reconstructor, SensorConfig};
