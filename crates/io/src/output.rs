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

/// Write the files of one 3D frame into `dir`: `STEM.ply` (the valid points with their
/// colour), `STEM_texture.png` (RGB8, `width × height`) and, when `xyz_npy`, `STEM_xyz.npy`
/// (`H×W×3` float32 mm, NaN where invalid). `xyz` holds 3 floats and `texture` 3 bytes per
/// pixel. The one writer of frame outputs, for `reconstruct` and `decode`.
pub fn write_frame(
    dir: &Path,
    stem: &str,
    width: usize,
    height: usize,
    xyz: &[f32],
    texture: &[u8],
    xyz_npy: bool,
) -> Result<(), IoError> {
    crate::ply::write_ply(&dir.join(format!("{stem}.ply")), xyz, texture)?;
    crate::image::write_rgb8(
        &dir.join(format!("{stem}_texture.png")),
        width,
        height,
        texture,
    )?;
    if xyz_npy {
        crate::npy::write_xyz(&dir.join(format!("{stem}_xyz.npy")), width, height, xyz)?;
    }
    Ok(())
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

    #[test]
    fn frame_outputs_are_ply_texture_and_optional_npy() {
        let dir = tempfile::tempdir().unwrap();
        let xyz = [1.0, 2.0, 300.0, f32::NAN, f32::NAN, f32::NAN];
        let tex = [10, 20, 30, 40, 50, 60];
        write_frame(dir.path(), "frame_000003", 2, 1, &xyz, &tex, false).unwrap();
        assert!(dir.path().join("frame_000003.ply").is_file());
        assert!(dir.path().join("frame_000003_texture.png").is_file());
        assert!(!dir.path().join("frame_000003_xyz.npy").exists());
        write_frame(dir.path(), "f", 2, 1, &xyz, &tex, true).unwrap();
        let (w, h, back) = crate::npy::read_xyz(&dir.path().join("f_xyz.npy")).unwrap();
        assert_eq!((w, h), (2, 1));
        assert_eq!(&back[..3], &xyz[..3]);
        assert!(back[3..].iter().all(|v| v.is_nan()));
        // a texture of the wrong size is refused
        assert!(write_frame(dir.path(), "g", 2, 1, &xyz, &tex[..3], false).is_err());
    }
}
