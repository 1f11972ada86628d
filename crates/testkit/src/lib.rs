//! Test scaffolding shared by fringecast's test suites, so that no test file carries its own
//! copy. Not published; a dev-dependency only.
//!
//! * [`rig`](mod@rig): the virtual rig's calibration at any scale and exact phase maps of simple scenes;
//! * [`mask`]: masks of ground-truth images (pixels near depth edges);
//! * [`fuzz`]: the fuzzers' committed inputs, for the replay tests;
//! * [`http`]: raw HTTP requests for server tests;
//! * [`serve`]: `fringecast serve` as a child process, with the address it prints;
//! * [`x11`]: X virtual framebuffers (Xvfb) and program checks for the live-rig tests.

pub mod fuzz;
pub mod http;
pub mod mask;
pub mod rig;
pub mod serve;
pub mod x11;

pub use mask::near_depth_edge;
pub use rig::*;
