//! One module per subcommand, named as the command. No module here imports another: what
//! several commands share lives in the library crates or in [`crate::common`].

pub mod bench;
pub mod calibrate;
pub mod decode;
pub mod decode_correspondence;
pub mod demo;
pub mod encode;
pub mod eval;
pub mod import_calibration;
pub mod patterns;
pub mod reconstruct;
pub mod serve;
pub mod simulate;
pub mod soak;
