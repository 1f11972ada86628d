//! The error type of `fringecast-io`.

use std::path::PathBuf;

/// Errors reading or writing fringecast files. Every variant names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IoError {
    #[error("{path}: {source}")]
    Os {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: file is {size} bytes, larger than the limit of {limit} bytes for this kind of file")]
    TooLarge {
        path: PathBuf,
        size: u64,
        limit: u64,
    },
    #[error("{path}: not valid JSON for this file: {message}")]
    Json { path: PathBuf, message: String },
    #[error("{path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error("{path}: cannot decode PNG: {message}")]
    Png { path: PathBuf, message: String },
    #[error("{path}: image is {actual}, expected {expected}")]
    ImageMismatch {
        path: PathBuf,
        expected: String,
        actual: String,
    },
    #[error("{path}: NPY: {message}")]
    Npy { path: PathBuf, message: String },
    #[error("{path} already exists (pass --force to replace it)")]
    Exists { path: PathBuf },
}

impl IoError {
    pub(crate) fn os(path: &std::path::Path, source: std::io::Error) -> Self {
        IoError::Os {
            path: path.to_path_buf(),
            source,
        }
    }
}
