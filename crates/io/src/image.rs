//! Images: captures in PNG, BMP or TIFF (8- or 16-bit, grey or RGB(A)), RGB textures (PNG).
//!
//! [`read_capture`] takes any of those formats (recognised by their first bytes, not by the
//! file name) and returns a grey image: grey stays as it is, colour is converted as
//! [`ColorMode`] says (Rec. 601 luma by default, or one channel). BMP: uncompressed
//! (`BI_RGB`/`BI_BITFIELDS` with the standard masks) 8-bit paletted, 24- and 32-bit. TIFF:
//! uncompressed, LZW or Deflate, 8- or 16-bit, grey or RGB(A), first image of the file. Every
//! decoder refuses images whose decoded size would exceed the limit before allocating.

use std::io::Cursor;

use serde::{Deserialize, Serialize};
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

/// Encode a 16-bit grey PNG (for tests and tools; PNG stores samples big-endian).
pub fn encode_png_grey16(width: usize, height: usize, grey: &[u16]) -> Result<Vec<u8>, String> {
    if grey.len() != width * height {
        return Err(format!(
            "buffer has {} samples, expected {width}×{height}",
            grey.len()
        ));
    }
    let data: Vec<u8> = grey.iter().flat_map(|v| v.to_be_bytes()).collect();
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, width as u32, height as u32);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    enc.set_compression(png::Compression::Fast);
    let mut w = enc.write_header().map_err(|e| e.to_string())?;
    w.write_image_data(&data).map_err(|e| e.to_string())?;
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

/// How colour captures become grey samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ColorMode {
    /// Rec. 601 luma, `0.299 R + 0.587 G + 0.114 B` (rounded).
    #[default]
    Luma,
    /// The red channel.
    Red,
    /// The green channel.
    Green,
    /// The blue channel.
    Blue,
}

impl ColorMode {
    #[inline]
    fn pick(self, r: u32, g: u32, b: u32) -> u32 {
        match self {
            ColorMode::Luma => (299 * r + 587 * g + 114 * b + 500) / 1000,
            ColorMode::Red => r,
            ColorMode::Green => g,
            ColorMode::Blue => b,
        }
    }
}

/// Interleaved samples of any channel count → grey.
fn to_grey<T: Copy + Into<u32>>(
    data: &[T],
    channels: usize,
    mode: ColorMode,
    out: impl Fn(u32) -> T,
) -> Vec<T> {
    match channels {
        1 => data.to_vec(),
        2 => data.chunks_exact(2).map(|p| p[0]).collect(),
        _ => data
            .chunks_exact(channels)
            .map(|p| out(mode.pick(p[0].into(), p[1].into(), p[2].into())))
            .collect(),
    }
}

/// Read a capture image in PNG, BMP or TIFF; `expect` checks the size. Colour images are
/// converted to grey with `mode`.
pub fn read_capture(
    path: &Path,
    expect: Option<(usize, usize)>,
    mode: ColorMode,
) -> Result<GreyImage, IoError> {
    let bytes = read_limited(path, MAX_FILE_BYTES)?;
    let d = decode_any(path, &bytes, MAX_IMAGE_BYTES)?;
    if let Some((w, h)) = expect {
        if (d.width, d.height) != (w, h) {
            return Err(IoError::ImageMismatch {
                path: path.to_path_buf(),
                expected: format!("{w}×{h} pixels (from capture.json)"),
                actual: format!("{}×{} pixels", d.width, d.height),
            });
        }
    }
    let invalid = |e: fringecast_core::CoreError| IoError::Invalid {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    Ok(match d.bit_depth {
        16 => {
            let v: Vec<u16> = d
                .data
                .chunks_exact(2)
                .map(|b| u16::from_be_bytes([b[0], b[1]]))
                .collect();
            let g = to_grey(&v, d.channels, mode, |x| x.min(65535) as u16);
            GreyImage::U16(Plane::from_vec(d.width, d.height, g).map_err(invalid)?)
        }
        _ => {
            let g = to_grey(&d.data, d.channels, mode, |x| x.min(255) as u8);
            GreyImage::U8(Plane::from_vec(d.width, d.height, g).map_err(invalid)?)
        }
    })
}

/// Decode PNG, BMP or TIFF bytes (by their signature) into interleaved samples (16-bit ones
/// big-endian, as [`decode_png`] gives them).
pub fn decode_any(path: &Path, bytes: &[u8], max_bytes: u64) -> Result<DecodedPng, IoError> {
    if bytes.starts_with(b"\x89PNG") {
        decode_png(path, bytes, max_bytes)
    } else if bytes.starts_with(b"BM") {
        decode_bmp(path, bytes, max_bytes)
    } else if bytes.starts_with(b"II*\0") || bytes.starts_with(b"MM\0*") {
        decode_tiff(path, bytes, max_bytes)
    } else {
        Err(IoError::Invalid {
            path: path.to_path_buf(),
            message: "not a PNG, BMP or TIFF image (unrecognised first bytes)".into(),
        })
    }
}

fn decode_bmp(path: &Path, b: &[u8], max_bytes: u64) -> Result<DecodedPng, IoError> {
    let err = |m: &str| IoError::Invalid {
        path: path.to_path_buf(),
        message: format!("BMP: {m}"),
    };
    let u32_at = |o: usize| -> Result<u32, IoError> {
        b.get(o..o + 4)
            .map(|s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
            .ok_or_else(|| err("truncated header"))
    };
    let u16_at = |o: usize| -> Result<u16, IoError> {
        b.get(o..o + 2)
            .map(|s| u16::from_le_bytes([s[0], s[1]]))
            .ok_or_else(|| err("truncated header"))
    };
    let data_off = u32_at(10)? as usize;
    let header = u32_at(14)? as usize;
    if header < 40 {
        return Err(err("only BITMAPINFOHEADER (or later) files are supported"));
    }
    let width = u32_at(18)? as i32;
    let height = u32_at(22)? as i32;
    let bpp = u16_at(28)?;
    let compression = u32_at(30)?;
    if width <= 0 || height == 0 || height == i32::MIN {
        return Err(err("invalid size"));
    }
    let (w, h) = (width as usize, height.unsigned_abs() as usize);
    let top_down = height < 0;
    if !(compression == 0 || compression == 3 && (bpp == 32 || bpp == 16)) {
        return Err(err(&format!(
            "compression {compression} is not supported (expected uncompressed)"
        )));
    }
    let channels = match bpp {
        8 => 3,
        24 => 3,
        32 => 3,
        _ => {
            return Err(err(&format!(
                "{bpp} bits per pixel is not supported (expected 8, 24 or 32)"
            )))
        }
    };
    let need = w as u64 * h as u64 * channels as u64;
    if need > max_bytes {
        return Err(err(&format!(
            "{w}×{h} image would decode to {need} bytes, above the limit of {max_bytes}"
        )));
    }
    let stride = (w * bpp as usize).div_ceil(32) * 4;
    if data_off.checked_add(stride * h).is_none_or(|e| e > b.len()) {
        return Err(err("pixel data is truncated"));
    }
    let palette: Vec<[u8; 3]> = if bpp == 8 {
        let n = match u32_at(46)? {
            0 => 256,
            n => (n as usize).min(256),
        };
        let start = 14 + header;
        (0..n)
            .map(|i| {
                b.get(start + 4 * i..start + 4 * i + 3)
                    .map(|p| [p[2], p[1], p[0]])
                    .ok_or_else(|| err("truncated palette"))
            })
            .collect::<Result<_, _>>()?
    } else {
        Vec::new()
    };
    let grey_palette = bpp == 8 && palette.iter().enumerate().all(|(i, p)| p == &[i as u8; 3]);
    let out_channels = if grey_palette { 1 } else { 3 };
    let mut data = Vec::with_capacity(w * h * out_channels);
    for y in 0..h {
        let src_row = if top_down { y } else { h - 1 - y };
        let row = &b[data_off + src_row * stride..data_off + src_row * stride + stride];
        for x in 0..w {
            match bpp {
                8 => {
                    let i = row[x] as usize;
                    if grey_palette {
                        data.push(i as u8);
                    } else {
                        let p = palette
                            .get(i)
                            .ok_or_else(|| err("palette index out of range"))?;
                        data.extend_from_slice(p);
                    }
                }
                24 => data.extend_from_slice(&[row[3 * x + 2], row[3 * x + 1], row[3 * x]]),
                _ => data.extend_from_slice(&[row[4 * x + 2], row[4 * x + 1], row[4 * x]]),
            }
        }
    }
    Ok(DecodedPng {
        width: w,
        height: h,
        channels: out_channels,
        bit_depth: 8,
        data,
    })
}

fn decode_tiff(path: &Path, bytes: &[u8], max_bytes: u64) -> Result<DecodedPng, IoError> {
    use tiff::decoder::{Decoder, DecodingResult, Limits};
    let err = |m: String| IoError::Invalid {
        path: path.to_path_buf(),
        message: format!("TIFF: {m}"),
    };
    let mut limits = Limits::default();
    limits.decoding_buffer_size = max_bytes as usize;
    limits.intermediate_buffer_size = max_bytes as usize;
    let mut dec = Decoder::new(Cursor::new(bytes))
        .map_err(|e| err(e.to_string()))?
        .with_limits(limits);
    let (w, h) = dec.dimensions().map_err(|e| err(e.to_string()))?;
    let channels = match dec.colortype().map_err(|e| err(e.to_string()))? {
        tiff::ColorType::Gray(_) => 1,
        tiff::ColorType::GrayA(_) => 2,
        tiff::ColorType::RGB(_) => 3,
        tiff::ColorType::RGBA(_) => 4,
        c => {
            return Err(err(format!(
                "colour type {c:?} is not supported (expected grey or RGB)"
            )))
        }
    };
    let (w, h) = (w as usize, h as usize);
    let need = w as u64 * h as u64 * channels as u64 * 2;
    if need > 2 * max_bytes {
        return Err(err(format!(
            "{w}×{h} image would decode to {need} bytes, above the limit of {max_bytes}"
        )));
    }
    let (bit_depth, data) = match dec.read_image().map_err(|e| err(e.to_string()))? {
        DecodingResult::U8(v) => (8, v),
        DecodingResult::U16(v) => (16, v.iter().flat_map(|x| x.to_be_bytes()).collect()),
        _ => {
            return Err(err(
                "sample format is not supported (expected 8- or 16-bit integers)".into(),
            ))
        }
    };
    if data.len() != w * h * channels * (bit_depth / 8) {
        return Err(err(format!(
            "decoded {} bytes, expected {w}×{h}×{channels} samples",
            data.len()
        )));
    }
    Ok(DecodedPng {
        width: w,
        height: h,
        channels,
        bit_depth: bit_depth as u8,
        data,
    })
}

/// Encode a 16-bit grey TIFF (LZW-compressed; for tests and tools). `grey` is row-major
/// `width × height`.
pub fn encode_tiff_grey16(width: usize, height: usize, grey: &[u16]) -> Result<Vec<u8>, IoError> {
    let invalid = |e: tiff::TiffError| IoError::Invalid {
        path: "(16-bit TIFF being encoded)".into(),
        message: e.to_string(),
    };
    if grey.len() != width * height {
        return Err(IoError::Invalid {
            path: "(16-bit TIFF being encoded)".into(),
            message: format!(
                "{} samples, expected {width}×{height} = {}",
                grey.len(),
                width * height
            ),
        });
    }
    let mut buf = Cursor::new(Vec::new());
    {
        let mut enc = tiff::encoder::TiffEncoder::new(&mut buf)
            .map_err(invalid)?
            .with_compression(tiff::encoder::Compression::Lzw);
        enc.write_image::<tiff::encoder::colortype::Gray16>(width as u32, height as u32, grey)
            .map_err(invalid)?;
    }
    Ok(buf.into_inner())
}

/// Encode an uncompressed 24-bit BMP (for tests and tools).
pub fn encode_bmp24(width: usize, height: usize, rgb: &[u8]) -> Vec<u8> {
    let stride = (width * 3).div_ceil(4) * 4;
    let size = 54 + stride * height;
    let mut b = Vec::with_capacity(size);
    b.extend_from_slice(b"BM");
    b.extend_from_slice(&(size as u32).to_le_bytes());
    b.extend_from_slice(&[0; 4]);
    b.extend_from_slice(&54u32.to_le_bytes());
    b.extend_from_slice(&40u32.to_le_bytes());
    b.extend_from_slice(&(width as i32).to_le_bytes());
    b.extend_from_slice(&(height as i32).to_le_bytes());
    b.extend_from_slice(&1u16.to_le_bytes());
    b.extend_from_slice(&24u16.to_le_bytes());
    b.extend_from_slice(&[0; 24]);
    for y in (0..height).rev() {
        let row = &rgb[y * width * 3..(y + 1) * width * 3];
        for p in row.chunks_exact(3) {
            b.extend_from_slice(&[p[2], p[1], p[0]]);
        }
        b.resize(b.len() + stride - width * 3, 0);
    }
    b
}

#[cfg(test)]
mod format_tests {
    use super::*;

    #[test]
    fn bmp_and_tiff_captures_read_as_grey() {
        let dir = tempfile::tempdir().unwrap();
        let (w, h) = (5, 3);
        let rgb: Vec<u8> = (0..(w * h * 3) as u32)
            .map(|i| (i * 7 % 251) as u8)
            .collect();
        let p = dir.path().join("a.bmp");
        std::fs::write(&p, encode_bmp24(w, h, &rgb)).unwrap();
        let GreyImage::U8(g) = read_capture(&p, Some((w, h)), ColorMode::Green).unwrap() else {
            panic!("8-bit")
        };
        let want: Vec<u8> = rgb.chunks_exact(3).map(|p| p[1]).collect();
        assert_eq!(g.as_slice(), &want[..]);
        let GreyImage::U8(l) = read_capture(&p, None, ColorMode::Luma).unwrap() else {
            panic!("8-bit")
        };
        let (r, gg, b) = (rgb[0] as u32, rgb[1] as u32, rgb[2] as u32);
        assert_eq!(
            l.as_slice()[0] as u32,
            (299 * r + 587 * gg + 114 * b + 500) / 1000
        );
        // 16-bit grey TIFF
        let v: Vec<u16> = (0..(w * h) as u16).map(|i| i * 3000).collect();
        let mut buf = Cursor::new(Vec::new());
        {
            let mut enc = tiff::encoder::TiffEncoder::new(&mut buf).unwrap();
            enc.write_image::<tiff::encoder::colortype::Gray16>(w as u32, h as u32, &v)
                .unwrap();
        }
        let q = dir.path().join("b.tif");
        std::fs::write(&q, buf.into_inner()).unwrap();
        let GreyImage::U16(t) = read_capture(&q, Some((w, h)), ColorMode::Luma).unwrap() else {
            panic!("16-bit")
        };
        assert_eq!(t.as_slice(), &v[..]);
        // truncated / unknown bytes
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..60]).unwrap();
        assert!(read_capture(&p, None, ColorMode::Luma)
            .unwrap_err()
            .to_string()
            .contains("truncated"));
        std::fs::write(&p, b"GIF89a").unwrap();
        assert!(read_capture(&p, None, ColorMode::Luma)
            .unwrap_err()
            .to_string()
            .contains("not a PNG, BMP or TIFF"));
    }
}
