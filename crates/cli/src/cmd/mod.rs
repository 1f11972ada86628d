//! One module per subcommand, named as the command. No module here imports another: what
//! several commands share lives in the library crates or in [`crate::common`].

#[cfg(feature = "video")]
pub mod bench;
#[cfg(feature = "calibration")]
pub mod calibrate;
#[cfg(feature = "rig")]
pub mod capture;
pub mod decode;
pub mod decode_correspondence;
#[cfg(feature = "video")]
pub mod demo;
pub mod encode;
pub mod eval;
#[cfg(feature = "calibration")]
pub mod import_calibration;
pub mod patterns;
#[cfg(feature = "rig")]
pub mod project;
pub mod reconstruct;
#[cfg(feature = "video")]
pub mod recover;
#[cfg(feature = "video")]
pub mod serve;
pub mod simulate;
#[cfg(feature = "video")]
pub mod soak;
#[cfg(feature = "rig")]
pub mod sync_test;
