//! NPY arrays (NumPy's format) through the `npyz` crate: `H×W×3` float32 point maps.

use std::path::Path;

use crate::error::IoError;
use crate::limits::{read_limited, MAX_FILE_BYTES};
use crate::output::write_file;

/// Encode interleaved `f32` XYZ (`3 · width · height` values) as an `H×W×3` `<f4` NPY.
pub fn encode_xyz(width: usize, height: usize, xyz: &[f32]) -> Result<Vec<u8>, String> {
    use npyz::WriterBuilder;
    if xyz.len() != 3 * width * height {
        return Err(format!("{} values, expected {height}×{width}×3", xyz.len()));
    }
    let mut out = Vec::with_capacity(xyz.len() * 4 + 128);
    {
        let mut w = npyz::WriteOptions::<f32>::new()
            .default_dtype()
            .shape(&[height as u64, width as u64, 3])
            .writer(&mut out)
            .begin_nd()
            .map_err(|e| e.to_string())?;
        w.extend(xyz.iter().copied()).map_err(|e| e.to_string())?;
        w.finish().map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// Encode interleaved `f32` values (`channels · width · height`) as an `H×W×C` `<f4` NPY.
pub fn encode_f32(
    width: usize,
    height: usize,
    channels: usize,
    v: &[f32],
) -> Result<Vec<u8>, String> {
    use npyz::WriterBuilder;
    if v.len() != channels * width * height {
        return Err(format!(
            "{} values, expected {height}×{width}×{channels}",
            v.len()
        ));
    }
    let mut out = Vec::with_capacity(v.len() * 4 + 128);
    {
        let mut w = npyz::WriteOptions::<f32>::new()
            .default_dtype()
            .shape(&[height as u64, width as u64, channels as u64])
            .writer(&mut out)
            .begin_nd()
            .map_err(|e| e.to_string())?;
        w.extend(v.iter().copied()).map_err(|e| e.to_string())?;
        w.finish().map_err(|e| e.to_string())?;
    }
    Ok(out)
}

/// Write an `H×W×C` float32 NPY (`C = 2` for correspondence maps: projector x, y).
pub fn write_f32(
    path: &Path,
    width: usize,
    height: usize,
    channels: usize,
    v: &[f32],
) -> Result<(), IoError> {
    let bytes = encode_f32(width, height, channels, v).map_err(|m| IoError::Npy {
        path: path.to_path_buf(),
        message: m,
    })?;
    write_file(path, &bytes)
}

/// Write an `H×W×3` float32 NPY.
pub fn write_xyz(path: &Path, width: usize, height: usize, xyz: &[f32]) -> Result<(), IoError> {
    let bytes = encode_xyz(width, height, xyz).map_err(|m| IoError::Npy {
        path: path.to_path_buf(),
        message: m,
    })?;
    write_file(path, &bytes)
}

/// Read an `H×W×3` float32 NPY: `(width, height, values)`.
pub fn read_xyz(path: &Path) -> Result<(usize, usize, Vec<f32>), IoError> {
    let err = |m: String| IoError::Npy {
        path: path.to_path_buf(),
        message: m,
    };
    let bytes = read_limited(path, MAX_FILE_BYTES)?;
    let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| err(e.to_string()))?;
    let shape = npy.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(err(format!("shape {shape:?}, expected (H, W, 3)")));
    }
    let n = shape.iter().product::<u64>();
    if n * 4 > bytes.len() as u64 {
        return Err(err(format!(
            "shape {shape:?} needs more data than the file holds"
        )));
    }
    match npy.dtype() {
        npyz::DType::Plain(t) if t.type_char() == npyz::TypeChar::Float && t.size_field() == 4 => {}
        d => return Err(err(format!("dtype {d:?}, expected float32"))),
    }
    let v: Vec<f32> = npy.into_vec().map_err(|e| err(e.to_string()))?;
    Ok((shape[1] as usize, shape[0] as usize, v))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_nan_and_shape() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.npy");
        let v: Vec<f32> = (0..24)
            .map(|i| if i == 5 { f32::NAN } else { i as f32 * 0.5 })
            .collect();
        write_xyz(&p, 4, 2, &v).unwrap();
        let (w, h, back) = read_xyz(&p).unwrap();
        assert_eq!((w, h), (4, 2));
        assert!(back[5].is_nan());
        assert_eq!(back[7], 3.5);
        std::fs::write(&p, b"\x93NUMPY garbage").unwrap();
        assert!(read_xyz(&p).is_err());
    }
}
