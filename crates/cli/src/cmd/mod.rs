//! One module per subcommand.

pub mod patterns;
pub mod reconstruct;
pub mod simulate;
