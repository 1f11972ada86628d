//! Binary PLY point clouds: `x y z` float32 (mm, camera frame) and `red green blue` uchar per
//! valid point; invalid (NaN) points are dropped.

use std::path::Path;

use crate::error::IoError;
use crate::output::write_file;

/// Encode the valid points of an organised cloud (interleaved XYZ and RGB8) as binary PLY.
pub fn encode_ply(xyz: &[f32], rgb: &[u8]) -> Result<Vec<u8>, String> {
    if xyz.len() != rgb.len() {
        return Err(format!(
            "{} XYZ values but {} RGB values",
            xyz.len(),
            rgb.len()
        ));
    }
    let valid = xyz
        .chunks_exact(3)
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .count();
    let header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment fringecast: mm, camera frame (OpenCV axes)\n\
         element vertex {valid}\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    );
    let mut out = Vec::with_capacity(header.len() + valid * 15);
    out.extend_from_slice(header.as_bytes());
    for (p, c) in xyz.chunks_exact(3).zip(rgb.chunks_exact(3)) {
        if p.iter().all(|v| v.is_finite()) {
            for v in p {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.extend_from_slice(c);
        }
    }
    Ok(out)
}

/// Write a binary PLY.
pub fn write_ply(path: &Path, xyz: &[f32], rgb: &[u8]) -> Result<(), IoError> {
    let bytes = encode_ply(xyz, rgb).map_err(|m| IoError::Invalid {
        path: path.to_path_buf(),
        message: m,
    })?;
    write_file(path, &bytes)
}

/// Parse a binary PLY written by [`encode_ply`] back into points and colours (for tests and
/// tools).
pub fn decode_ply(bytes: &[u8]) -> Result<(Vec<[f32; 3]>, Vec<[u8; 3]>), String> {
    let end = b"end_header\n";
    let pos = bytes
        .windows(end.len())
        .position(|w| w == end)
        .ok_or("no end_header")?;
    let header = std::str::from_utf8(&bytes[..pos]).map_err(|e| e.to_string())?;
    if !header.starts_with("ply\nformat binary_little_endian 1.0") {
        return Err("not a binary little-endian PLY".into());
    }
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .ok_or("no vertex element")?
        .trim()
        .parse()
        .map_err(|e: std::num::ParseIntError| e.to_string())?;
    let body = &bytes[pos + end.len()..];
    if n.checked_mul(15) != Some(body.len()) {
        return Err(format!(
            "body has {} bytes, expected 15 bytes for each of the {n} vertices",
            body.len(),
        ));
    }
    let mut pts = Vec::with_capacity(n);
    let mut cols = Vec::with_capacity(n);
    for r in body.chunks_exact(15) {
        let f = |i: usize| f32::from_le_bytes([r[i], r[i + 1], r[i + 2], r[i + 3]]);
        pts.push([f(0), f(4), f(8)]);
        cols.push([r[12], r[13], r[14]]);
    }
    Ok((pts, cols))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_points_are_dropped_and_the_rest_round_trip() {
        let xyz = [1.0, 2.0, 3.0, f32::NAN, 0.0, 0.0, -4.0, 5.5, 700.25];
        let rgb = [10, 20, 30, 1, 1, 1, 200, 100, 0];
        let b = encode_ply(&xyz, &rgb).unwrap();
        let (p, c) = decode_ply(&b).unwrap();
        assert_eq!(p, vec![[1.0, 2.0, 3.0], [-4.0, 5.5, 700.25]]);
        assert_eq!(c, vec![[10, 20, 30], [200, 100, 0]]);
        assert!(encode_ply(&xyz, &rgb[..3]).is_err());
    }

    #[test]
    fn a_vertex_count_whose_size_overflows_is_refused_not_a_panic() {
        let n = usize::MAX / 15 + 2;
        let b = format!(
            "ply\nformat binary_little_endian 1.0\nelement vertex {n}\nend_header\n0123456789abcde"
        );
        let e = decode_ply(b.as_bytes()).unwrap_err();
        assert!(
            e.contains("expected 15 bytes for each") && e.contains(&n.to_string()),
            "{e}"
        );
    }
}
