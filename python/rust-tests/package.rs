//! The Python package's metadata against the crate's, as part of `cargo test --workspace`.
//!
//! Being a test target of this package also puts its dependencies (pyo3, numpy, and the
//! features python/Cargo.toml aligns) into the workspace's test build, so that build makes the
//! same units as maturin's build of this package afterwards: scripts/test-python.sh then
//! compiles only the extension module itself. The module's behaviour is tested from Python
//! (python/tests, scripts/test-python.sh).

#[test]
fn pyproject_version_is_the_crate_version() {
    let text = include_str!("../pyproject.toml");
    let version = text
        .lines()
        .skip_while(|l| l.trim() != "[project]")
        .find_map(|l| l.trim().strip_prefix("version = "))
        .map(|v| v.trim_matches('"'));
    assert_eq!(
        version,
        Some(env!("CARGO_PKG_VERSION")),
        "python/pyproject.toml's [project] version must be the workspace version"
    );
}
