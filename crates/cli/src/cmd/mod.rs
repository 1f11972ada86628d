//! One module per subcommand.

pub mod bench;
pub mod calibrate;
pub mod codec;
pub mod correspondence;
pub mod demo;
pub mod import_calib;
pub mod patterns;
pub mod reconstruct;
pub mod simulate;
