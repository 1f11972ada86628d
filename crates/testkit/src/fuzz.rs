//! The fuzzers' committed inputs (`fuzz/corpus/TARGET`, `fuzz/regressions/TARGET`), for the
//! replay tests of `crates/*/tests/fuzz_regressions.rs` (docs/fuzzing.md).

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

/// The bytes of [`corpus`].
pub fn corpus_bytes(target: &str) -> Vec<Vec<u8>> {
    corpus(target).into_iter().map(|(_, b)| b).collect()
}

/// The inputs of [`corpus`] that are UTF-8 text (targets that read text skip the others too).
pub fn corpus_texts(target: &str) -> Vec<String> {
    corpus(target)
        .into_iter()
        .filter_map(|(_, b)| String::from_utf8(b).ok())
        .collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_committed_corpus_is_found_and_a_missing_one_is_empty() {
        assert!(!super::corpus("video_nal").is_empty());
        assert!(super::inputs("no_such_target").is_empty());
    }
}
