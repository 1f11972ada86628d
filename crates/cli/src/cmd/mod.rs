//! One module per subcommand.

pub mod demo;
pub mod codec;
pub mod patterns;
pub mod reconstruct;
pub mod simulate;
