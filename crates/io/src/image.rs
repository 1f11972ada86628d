//! PNG images: grey captures (8/16-bit), RGB textures.

use std::io::Cursor;
use std::path::Path;

use fringecast_core::Plane;

use crate::error::IoError;
use crate::limits::{read_limited, MAX_FILE_BYTES, MAX_IMAGE_BYTES};
use crate::output::write_file;

/// A decoded grey capture.
#[derive(Clone, Debug, PartialEq)]
pub enum GreyImage {
    U8(Plane<u8>),
    U16(Plane<u16>),
}

impl GreyImage {
    /// `(width, height)`.
    pub fn size(&self) -> (usize, usize) {
        match self {
            GreyImage::U8(p) => p.size(),
            GreyImage::U16(p) => p.size(),
        }
    }
    /// Bits per sample.
    pub fn bit_depth(&self) -> u8 {
        match self {
            GreyImage::U8(_) => 8,
            GreyImage::U16(_) => 16,
        }
    }
}

/// A decoded PNG of any colour type: width, height, channels (1–4), bit depth (8 or 16) and the
/// samples (16-bit samples as native `u16` pairs packed big-endian in `data`).
#[derive(Clone, Debug)]
pub struct DecodedPng {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub bit_depth: u8,
    pub data: Vec<u8>,
}

/// Decode PNG bytes, refusing images whose decoded size exceeds `max_bytes`.
pub fn decode_png(path: &Path, bytes: &[u8], max_bytes: u64) -> Result<DecodedPng, IoError> {
    let err = |m: String| IoError::Png {
        path: path.to_path_buf(),
        message: m,
    };
    let mut dec = png::Decoder::new_with_limits(
        Cursor::new(bytes),
        png::Limits {
            bytes: max_bytes as usize,
        },
    );
    dec.set_transformations(png::Transformations::EXPAND);
    let mut reader = dec.read_info().map_err(|e| err(e.to_string()))?;
    let info = reader.info();
    let (w, h) = (info.width as usize, info.height as usize);
    let (color, depth) = reader.output_color_type();
    let channels = color.samples();
    let bit_depth = match depth {
        png::BitDepth::Sixteen => 16,
        _ => 8,
    };
    let need = (w as u64) * (h as u64) * channels as u64 * (bit_depth as u64 / 8);
    if need > max_bytes {
        return Err(err(format!(
            "{w}×{h} image would decode to {need} bytes, above the limit of {max_bytes}"
        )));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| err("image too large for this platform".into()))?;
    let mut data = vec![0u8; size];
    let frame = reader
        .next_frame(&mut data)
        .map_err(|e| err(e.to_string()))?;
    data.truncate(frame.buffer_size());
    Ok(DecodedPng {
        width: w,
        height: h,
        channels,
        bit_depth,
        data,
    })
}

/// Read a grey PNG capture (8- or 16-bit); if `expect` is given the size must match.
pub fn read_grey(path: &Path, expect: Option<(usize, usize)>) -> Result<GreyImage, IoError> {
    let bytes = read_limited(path, MAX_FILE_BYTES)?;
    let d = decode_png(path, &bytes, MAX_IMAGE_BYTES)?;
    if let Some((w, h)) = expect {
        if (d.width, d.height) != (w, h) {
            return Err(IoError::ImageMismatch {
                path: path.to_path_buf(),
                expected: format!("{w}×{h} pixels (from capture.json)"),
                actual: format!("{}×{} pixels", d.width, d.height),
            });
        }
    }
    if d.channels != 1 {
        return Err(IoError::ImageMismatch {
            path: path.to_path_buf(),
            expected: "a single-channel (grey or raw Bayer) image".into(),
            actual: format!("{} channels", d.channels),
        });
    }
    let invalid = |e: fringecast_core::CoreError| IoError::Invalid {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    Ok(match d.bit_depth {
        16 => GreyImage::U16(
            Plane::from_vec(
                d.width,
                d.height,
                d.data
                    .chunks_exact(2)
                    .map(|b| u16::from_be_bytes([b[0], b[1]]))
                    .collect(),
            )
            .map_err(invalid)?,
        ),
        _ => GreyImage::U8(Plane::from_vec(d.width, d.height, d.data).map_err(invalid)?),
    })
}

/// Read an 8-bit grey PNG of exactly `w × h` into `out` (reusing its buffer).
pub fn read_grey8_into(path: &Path, w: usize, h: usize, out: &mut Vec<u8>) -> Result<(), IoError> {
    match read_grey(path, Some((w, h)))? {
        GreyImage::U8(p) => {
            *out = p.into_vec();
            Ok(())
        }
        GreyImage::U16(_) => Err(IoError::ImageMismatch {
            path: path.to_path_buf(),
            expected: "8-bit samples (capture.json says bit_depth 8)".into(),
            actual: "16-bit samples".into(),
        }),
    }
}

/// Read an RGB8 PNG (grey images are expanded to RGB).
pub fn read_rgb8(path: &Path) -> Result<(usize, usize, Vec<u8>), IoError> {
    let bytes = read_limited(path, MAX_FILE_BYTES)?;
    let d = decode_png(path, &bytes, MAX_IMAGE_BYTES)?;
    if d.bit_depth != 8 {
        return Err(IoError::ImageMismatch {
            path: path.to_path_buf(),
            expected: "8-bit samples".into(),
            actual: format!("{}-bit", d.bit_depth),
        });
    }
    let rgb = match d.channels {
        1 => d.data.iter().flat_map(|&v| [v, v, v]).collect(),
        2 => d
            .data
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        3 => d.data,
        _ => d
            .data
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
    };
    Ok((d.width, d.height, rgb))
}

/// Encode an 8-bit PNG (`channels` 1 = grey, 3 = RGB).
pub fn encode_png8(
    width: usize,
    height: usize,
    channels: usize,
    data: &[u8],
    fast: bool,
) -> Result<Vec<u8>, String> {
    if data.len() != width * height * channels {
        return Err(format!(
            "buffer has {} bytes, expected {width}×{height}×{channels}",
            data.len()
        ));
    }
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width as u32, height as u32);
    enc.set_color(match channels {
        1 => png::ColorType::Grayscale,
        3 => png::ColorType::Rgb,
        _ => return Err(format!("unsupported channel count {channels}")),
    });
    enc.set_depth(png::BitDepth::Eight);
    if fast {
        enc.set_compression(png::Compression::Fast);
    }
    let mut w = enc.write_header().map_err(|e| e.to_string())?;
    w.write_image_data(data).map_err(|e| e.to_string())?;
    w.finish().map_err(|e| e.to_string())?;
    Ok(out)
}

/// Write an 8-bit grey PNG.
pub fn write_grey8(path: &Path, img: &Plane<u8>) -> Result<(), IoError> {
    let bytes = encode_png8(img.width(), img.height(), 1, img.as_slice(), true).map_err(|m| {
        IoError::Png {
            path: path.to_path_buf(),
            message: m,
        }
    })?;
    write_file(path, &bytes)
}

/// Write an interleaved RGB8 PNG.
pub fn write_rgb8(path: &Path, width: usize, height: usize, rgb: &[u8]) -> Result<(), IoError> {
    let bytes = encode_png8(width, height, 3, rgb, true).map_err(|m| IoError::Png {
        path: path.to_path_buf(),
        message: m,
    })?;
    write_file(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grey_and_rgb_round_trip_and_bad_bytes_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.png");
        let img = Plane::from_vec(5, 3, (0..15u8).collect()).unwrap();
        write_grey8(&p, &img).unwrap();
        assert_eq!(
            read_grey(&p, Some((5, 3))).unwrap(),
            GreyImage::U8(img.clone())
        );
        let e = read_grey(&p, Some((6, 3))).unwrap_err().to_string();
        assert!(e.contains("expected 6×3"), "{e}");
        let rgb: Vec<u8> = (0..45u8).collect();
        let q = dir.path().join("b.png");
        write_rgb8(&q, 5, 3, &rgb).unwrap();
        assert_eq!(read_rgb8(&q).unwrap(), (5, 3, rgb));
        assert!(read_grey(&q, None)
            .unwrap_err()
            .to_string()
            .contains("single-channel"));
        // truncated file
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        assert!(read_grey(&p, None).is_err());
        std::fs::write(&p, b"not a png").unwrap();
        assert!(read_grey(&p, None)
            .unwrap_err()
            .to_string()
            .contains("cannot decode PNG"));
    }

    #[test]
    fn oversized_images_are_refused_before_decoding() {
        let bytes = encode_png8(4000, 4000, 1, &vec![0u8; 16_000_000], true).unwrap();
        let e = decode_png(Path::new("big.png"), &bytes, 1 << 20)
            .unwrap_err()
            .to_string();
        assert!(e.contains("big.png"), "{e}");
    }
}
