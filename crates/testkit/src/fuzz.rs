//! The fuzzers' committed inputs (`fuzz/corpus/TARGET`, `fuzz/regressions/TARGET`), for the
//! replay test of `crates/fuzzing` (docs/fuzzing.md).

use std::path::{Path, PathBuf};

/// The repository's `fuzz/` folder.
pub fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz")
}

/// Every committed input of `target`, corpus and crashers, with its path, sorted by path;
/// empty when there is none.
pub fn inputs(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out = Vec::new();
    for kind in ["corpus", "regressions"] {
        let Ok(rd) = std::fs::read_dir(dir().join(kind).join(target)) else {
            continue;
        };
        for e in rd {
            let p = e.expect("a readable fuzz folder").path();
            let b = std::fs::read(&p).expect("a readable fuzz input");
            out.push((p, b));
        }
    }
    out.sort();
    out
}

/// [`inputs`], which must not be empty: a corpus missing from a checkout would otherwise let
/// its replay test pass having run nothing.
pub fn corpus(target: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let v = inputs(target);
    assert!(!v.is_empty(), "no committed corpus for {target}");
    v
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_committed_corpus_is_found_and_a_missing_one_is_empty() {
        assert!(!super::corpus("video_nal").is_empty());
        assert!(super::inputs("no_such_target").is_empty());
    }
}
