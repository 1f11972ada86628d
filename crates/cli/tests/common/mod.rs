//! Scaffolding shared by the CLI's integration tests.

use assert_cmd::Command;

/// The `fringecast` binary built for these tests.
pub fn fc() -> Command {
    Command::cargo_bin("fringecast").expect("binary built")
}
