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

/// Read an `H×W×3` float32 NPY file: `(width, height, values)`, at most
/// [`MAX_FILE_BYTES`] (see [`decode_xyz`]).
pub fn read_xyz(path: &Path) -> Result<(usize, usize, Vec<f32>), IoError> {
    let bytes = read_limited(path, MAX_FILE_BYTES)?;
    decode_xyz(&bytes).map_err(|message| IoError::Npy {
        path: path.to_path_buf(),
        message,
    })
}

/// Decode the bytes of an `H×W×3` float32 NPY (`<f4` or `>f4`, C or Fortran order):
/// `(width, height, values)` with the values interleaved XYZ in row-major order, as
/// [`encode_xyz`] takes them. The header is checked before `npyz` parses it (see
/// [`MAX_HEADER_BYTES`], [`MAX_HEADER_DEPTH`]), and a shape whose data the bytes do not hold
/// is refused before anything is allocated for it.
pub fn decode_xyz(bytes: &[u8]) -> Result<(usize, usize, Vec<f32>), String> {
    check_header(bytes)?;
    let npy = npyz::NpyFile::new(bytes).map_err(|e| e.to_string())?;
    let shape = npy.shape().to_vec();
    if shape.len() != 3 || shape[2] != 3 {
        return Err(format!("shape {shape:?}, expected (H, W, 3)"));
    }
    let n = shape
        .iter()
        .try_fold(1u64, |a, &d| a.checked_mul(d))
        .filter(|&n| n <= bytes.len() as u64 / 4)
        .ok_or_else(|| format!("shape {shape:?} needs more data than the file holds"))?;
    match npy.dtype() {
        npyz::DType::Plain(t) if t.type_char() == npyz::TypeChar::Float && t.size_field() == 4 => {}
        d => return Err(format!("dtype {d:?}, expected float32")),
    }
    let (h, w) = (shape[0] as usize, shape[1] as usize);
    let fortran = npy.order() == npyz::Order::Fortran;
    let v: Vec<f32> = npy.into_vec().map_err(|e| e.to_string())?;
    if v.len() as u64 != n {
        return Err(format!(
            "{} values for shape {shape:?}, expected {n}",
            v.len()
        ));
    }
    if !fortran {
        return Ok((w, h, v));
    }
    // Fortran order (what `np.save` writes for a transposed array): element (y, x, c) lies at
    // y + h·(x + w·c); reorder it to the row-major interleaved layout every reader here expects
    let mut c_order = vec![0f32; v.len()];
    for (i, out) in c_order.iter_mut().enumerate() {
        let (y, x, c) = (i / (3 * w), (i / 3) % w, i % 3);
        *out = v[y + h * (x + w * c)];
    }
    Ok((w, h, c_order))
}

/// NumPy's own bound on an NPY header (`numpy.lib.format`'s `max_header_size`).
pub const MAX_HEADER_BYTES: usize = 10_000;
/// Brackets a header may nest: its dict, the shape tuple, and a structured dtype's list of
/// tuples inside the dict.
pub const MAX_HEADER_DEPTH: usize = 3;

/// Check the NPY preamble and header text before `npyz` parses it: the magic, a version of 1,
/// 2 or 3, a header of at most [`MAX_HEADER_BYTES`] inside the file, and brackets nested at
/// most [`MAX_HEADER_DEPTH`] deep (npyz's parser of the header's Python literal takes time
/// exponential in the nesting: a fuzzer's 200-byte file with 13 `{` took 46 s); then a
/// `descr` of float32 and a `shape` whose data the file can hold (npyz multiplies the shape
/// unchecked: a shape of 2³² × 2³² overflowed in it).
fn check_header(bytes: &[u8]) -> Result<(), String> {
    let magic = b"\x93NUMPY";
    if bytes.len() < 10 || &bytes[..6] != magic {
        return Err("not an NPY file (expected the magic \\x93NUMPY)".into());
    }
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("NPY version {v}.{}, expected 1, 2 or 3", bytes[7])),
    };
    if len > MAX_HEADER_BYTES {
        return Err(format!(
            "NPY header of {len} bytes, expected at most {MAX_HEADER_BYTES} (NumPy's limit)"
        ));
    }
    let header = bytes
        .get(start..start + len)
        .ok_or_else(|| format!("NPY header of {len} bytes, but the file ends before it does"))?;
    let mut depth = 0usize;
    for &b in header {
        match b {
            b'{' | b'[' | b'(' => {
                depth += 1;
                if depth > MAX_HEADER_DEPTH {
                    return Err(format!(
                        "NPY header nests brackets more than {MAX_HEADER_DEPTH} deep, expected \
                         a dict such as {{'descr': '<f4', 'fortran_order': False, 'shape': (H, W, 3)}}"
                    ));
                }
            }
            b'}' | b']' | b')' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    let header = std::str::from_utf8(header)
        .map_err(|_| "NPY header is not text (expected a Python dict literal)".to_string())?;
    let descr = header_value(header, "descr")
        .ok_or("NPY header has no 'descr' (expected 'descr': '<f4')")?;
    descr
        .strip_prefix(['\'', '"'])
        .and_then(|d| d.split(['\'', '"']).next())
        .filter(|d| matches!(*d, "<f4" | ">f4" | "=f4"))
        .ok_or_else(|| {
            format!(
                "NPY dtype {}, expected float32 ('<f4' or '>f4')",
                cut(descr)
            )
        })?;
    let shape = header_value(header, "shape")
        .and_then(|v| v.strip_prefix('('))
        .and_then(|v| v.split(')').next())
        .ok_or("NPY header has no 'shape' tuple (expected 'shape': (H, W, 3))")?;
    let mut n = 1u64;
    for d in shape.split(',').map(str::trim).filter(|d| !d.is_empty()) {
        let d: u64 = d
            .parse()
            .map_err(|_| format!("NPY shape ({shape}), expected whole numbers (H, W, 3)"))?;
        n = n.saturating_mul(d);
    }
    if n > bytes.len() as u64 / 4 {
        return Err(format!(
            "shape ({shape}) needs more data than the file holds"
        ));
    }
    Ok(())
}

/// The text after `'key':` (or `"key":`) in an NPY header, spaces trimmed.
fn header_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    ["'", "\""].iter().find_map(|q| {
        let at = header.find(&format!("{q}{key}{q}"))? + key.len() + 2;
        header[at..]
            .trim_start()
            .strip_prefix(':')
            .map(str::trim_start)
    })
}

/// At most 40 characters of `s`, for an error message.
fn cut(s: &str) -> String {
    s.chars().take(40).collect()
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

    /// A version-1 NPY with `header` (padded as NumPy pads it) and no data.
    fn npy_with(header: &str) -> Vec<u8> {
        let mut h = header.to_string();
        while !(10 + h.len() + 1).is_multiple_of(64) {
            h.push(' ');
        }
        h.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend_from_slice(&(h.len() as u16).to_le_bytes());
        b.extend_from_slice(h.as_bytes());
        b
    }

    #[test]
    fn fortran_order_and_big_endian_files_read_as_the_same_row_major_xyz() {
        use npyz::WriterBuilder;
        let (w, h) = (4usize, 2usize);
        let v: Vec<f32> = (0..w * h * 3).map(|i| i as f32 * 0.25 - 1.0).collect();
        let c = encode_xyz(w, h, &v).unwrap();
        assert_eq!(decode_xyz(&c).unwrap(), (w, h, v.clone()));
        // the same array written column-major, as NumPy saves `a.T.copy().T`
        let mut f_values = vec![0f32; v.len()];
        for y in 0..h {
            for x in 0..w {
                for k in 0..3 {
                    f_values[y + h * (x + w * k)] = v[(y * w + x) * 3 + k];
                }
            }
        }
        for big in [false, true] {
            let mut f = Vec::new();
            let opts = npyz::WriteOptions::<f32>::new()
                .dtype(npyz::DType::new_scalar(
                    if big { ">f4" } else { "<f4" }.parse().unwrap(),
                ))
                .shape(&[h as u64, w as u64, 3])
                .order(npyz::Order::Fortran)
                .writer(&mut f);
            let mut wr = opts.begin_nd().unwrap();
            wr.extend(f_values.iter().copied()).unwrap();
            wr.finish().unwrap();
            assert_eq!(
                decode_xyz(&f).unwrap(),
                (w, h, v.clone()),
                "big-endian {big}"
            );
        }
        // a shape the data does not hold, and one whose product overflows, are refused
        let mut short = c.clone();
        short.truncate(c.len() - 8);
        assert!(decode_xyz(&short).is_err());
        let huge = npy_with(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296, 3), }",
        );
        assert!(decode_xyz(&huge).unwrap_err().contains("more data than"));
    }

    #[test]
    fn headers_nested_too_deep_too_long_or_cut_are_refused_before_npyz_parses_them() {
        let ok = "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 1, 3), }";
        assert!(check_header(&npy_with(ok)).is_ok());
        // what is not an (H, W, 3) float32 array is refused before npyz sees it
        let structured = "{'descr': [('x', '<f4')], 'fortran_order': False, 'shape': (1,), }";
        let e = check_header(&npy_with(structured)).unwrap_err();
        assert!(e.contains("expected float32"), "{e}");
        let int = "{'descr': '<i4', 'fortran_order': False, 'shape': (1, 1, 3), }";
        assert!(check_header(&npy_with(int))
            .unwrap_err()
            .contains("NPY dtype '<i4"));
        let text = "{'descr': '<f4', 'fortran_order': False, 'shape': (1, x, 3), }";
        assert!(check_header(&npy_with(text))
            .unwrap_err()
            .contains("whole numbers"));
        assert!(check_header(&npy_with("{'descr': '<f4'}"))
            .unwrap_err()
            .contains("no 'shape'"));
        // the fuzzer's shape: nesting that npyz's literal parser takes exponential time over
        // (the whole file is fuzz/regressions/io_npy/timeout-730f…, replayed by the io tests)
        let deep = format!(
            "{{'descr': '<f4', 'shape': (1, 3, 3,), {} }}",
            "{".repeat(13)
        );
        let e = check_header(&npy_with(&deep)).unwrap_err();
        assert!(e.contains("more than 3 deep"), "{e}");
        let long = format!(
            "{{'descr': '<f4', 'x': '{}'}}",
            "a".repeat(MAX_HEADER_BYTES)
        );
        let e = check_header(&npy_with(&long)).unwrap_err();
        assert!(e.contains("at most 10000"), "{e}");
        let mut cut = npy_with(ok);
        cut.truncate(40);
        assert!(check_header(&cut).unwrap_err().contains("ends before"));
        let mut v4 = npy_with(ok);
        v4[6] = 4;
        assert!(check_header(&v4).unwrap_err().contains("version 4.0"));
        assert!(check_header(b"\x93NUMP").is_err());
    }
}
