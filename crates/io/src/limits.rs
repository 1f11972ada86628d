//! Size limits for untrusted files, checked before allocating.

use std::io::Read;
use std::path::Path;

use crate::error::IoError;

/// Largest manifest or calibration JSON accepted.
pub const MAX_JSON_BYTES: u64 = 4 << 20;
/// Largest image (decoded bytes) accepted.
pub const MAX_IMAGE_BYTES: u64 = 256 << 20;
/// Largest encoded file accepted by readers of images and arrays.
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// Read a whole file if it is at most `limit` bytes.
pub fn read_limited(path: &Path, limit: u64) -> Result<Vec<u8>, IoError> {
    let f = std::fs::File::open(path).map_err(|e| IoError::os(path, e))?;
    let size = f.metadata().map_err(|e| IoError::os(path, e))?.len();
    if size > limit {
        return Err(IoError::TooLarge {
            path: path.to_path_buf(),
            size,
            limit,
        });
    }
    let mut buf = Vec::with_capacity(size as usize);
    f.take(limit + 1)
        .read_to_end(&mut buf)
        .map_err(|e| IoError::os(path, e))?;
    if buf.len() as u64 > limit {
        return Err(IoError::TooLarge {
            path: path.to_path_buf(),
            size: buf.len() as u64,
            limit,
        });
    }
    Ok(buf)
}
