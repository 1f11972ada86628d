//! One module per subcommand.

pub mod bench;
pub mod calibrate;
pub mod codec;
pub mod demo;
pub mod patterns;
pub mod reconstruct;
pub mod simulate;
