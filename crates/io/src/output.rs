//! Output directories that appear complete or not at all.
//!
//! [`StagedDir`] writes into a hidden sibling `.NAME.partial-PID`; [`StagedDir::commit`] renames
//! it into place (replacing an old output only when asked). Dropping it uncommitted — on any
//! error — removes the staging directory, so a failed run leaves nothing behind.

use std::path::{Path, PathBuf};

use crate::error::IoError;

/// Write a whole file (creating or truncating it).
pub fn write_file(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    std::fs::write(path, bytes).map_err(|e| IoError::os(path, e))
}

/// A staging directory for an output directory.
#[derive(Debug)]
pub struct StagedDir {
    target: PathBuf,
    staging: PathBuf,
    replace: bool,
    committed: bool,
}

impl StagedDir {
    /// Start an output directory at `target`. Fails if `target` exists and `replace` is false.
    pub fn new(target: &Path, replace: bool) -> Result<Self, IoError> {
        if target.exists() && !replace {
            return Err(IoError::Exists {
                path: target.to_path_buf(),
            });
        }
        let name = target
            .file_name()
            .ok_or_else(|| IoError::Invalid {
                path: target.to_path_buf(),
                message: "output path has no final component".into(),
            })?
            .to_string_lossy()
            .into_owned();
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        if !parent.is_dir() {
            return Err(IoError::Invalid {
                path: parent,
                message: "the output's parent directory does not exist".into(),
            });
        }
        let staging = parent.join(format!(".{name}.partial-{}", std::process::id()));
        if staging.exists() {
            std::fs::remove_dir_all(&staging).map_err(|e| IoError::os(&staging, e))?;
        }
        std::fs::create_dir(&staging).map_err(|e| IoError::os(&staging, e))?;
        Ok(Self {
            target: target.to_path_buf(),
            staging,
            replace,
            committed: false,
        })
    }

    /// The directory to write into.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// A path inside the staging directory.
    pub fn join(&self, rel: impl AsRef<Path>) -> PathBuf {
        self.staging.join(rel)
    }

    /// Move the finished output into place.
    pub fn commit(mut self) -> Result<PathBuf, IoError> {
        if self.target.exists() {
            if !self.replace {
                return Err(IoError::Exists {
                    path: self.target.clone(),
                });
            }
            let old = self
                .target
                .with_extension(format!("old-{}", std::process::id()));
            std::fs::rename(&self.target, &old).map_err(|e| IoError::os(&self.target, e))?;
            std::fs::rename(&self.staging, &self.target)
                .map_err(|e| IoError::os(&self.target, e))?;
            let r = if old.is_dir() {
                std::fs::remove_dir_all(&old)
            } else {
                std::fs::remove_file(&old)
            };
            r.map_err(|e| IoError::os(&old, e))?;
        } else {
            std::fs::rename(&self.staging, &self.target)
                .map_err(|e| IoError::os(&self.target, e))?;
        }
        self.committed = true;
        Ok(self.target.clone())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uncommitted_output_leaves_nothing_and_commit_replaces_only_when_asked() {
        let dir = tempfile::tempdir().unwrap();
        let t = dir.path().join("out");
        {
            let s = StagedDir::new(&t, false).unwrap();
            write_file(&s.join("a"), b"x").unwrap();
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        let s = StagedDir::new(&t, false).unwrap();
        write_file(&s.join("a"), b"1").unwrap();
        s.commit().unwrap();
        assert!(matches!(
            StagedDir::new(&t, false),
            Err(IoError::Exists { .. })
        ));
        let s = StagedDir::new(&t, true).unwrap();
        write_file(&s.join("b"), b"2").unwrap();
        s.commit().unwrap();
        assert!(!t.join("a").exists() && t.join("b").exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }
}
