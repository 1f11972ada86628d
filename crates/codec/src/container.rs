//! Still-image containers: PNG (lossless) and JPEG (any quality), each carrying the
//! [`FrameHeader`] JSON so that a frame is self-describing.
//!
//! * **PNG**: an uncompressed `iTXt` chunk with keyword [`PNG_KEYWORD`], written before the
//!   first `IDAT` (readers look for it there). Integrity: PNG's own chunk CRCs plus the zlib
//!   Adler-32, both verified on read.
//! * **JPEG**: an `APP11` segment (`FF EB`) right after `SOI` (and after a JFIF `APP0`)
//!   holding [`JPEG_APP_ID`], a big-endian CRC-32 and the JSON. The CRC covers the JSON and
//!   every byte of the file after the segment, so truncation or corruption anywhere in the
//!   compressed data is detected (JPEG has no checksum of its own). The file must end in `EOI`.

use std::io::Cursor;

use crate::error::CodecError;
use crate::layout::EncodedImage;
use crate::params::{FrameHeader, Limits};

/// Keyword of the PNG `iTXt` chunk holding the frame header.
pub const PNG_KEYWORD: &str = "fringecast";
/// Identifier at the start of the JPEG `APP11` segment holding the frame header.
pub const JPEG_APP_ID: &[u8] = b"fringecast\0";
/// The JPEG application segment number used (`APP11`, marker `FF EB`).
pub const JPEG_APP_NUMBER: u8 = 11;

const PNG_SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

/// JPEG chroma subsampling for RGB layouts (grey images have none).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ChromaSubsampling {
    /// Full-resolution chroma (the default: the paper layout keeps geometry in R and G).
    S444,
    /// Half-resolution chroma in both directions.
    S420,
}

/// PNG deflate effort.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PngCompression {
    Fast,
    Balanced,
    /// The default: smallest files.
    High,
}

/// A still-image container and its settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(tag = "container", rename_all = "snake_case")]
pub enum Container {
    Png {
        compression: PngCompression,
    },
    /// Quality 1–100 (jpeg-encoder's libjpeg-style scaling of the standard tables), baseline,
    /// optimised Huffman tables (standard tables for 4:2:0, see [`write_jpeg`]).
    Jpeg {
        quality: u8,
        subsampling: ChromaSubsampling,
    },
}

impl Container {
    /// Parse `png`, `jpeg:Q`, `jpeg:Q:444` or `jpeg:Q:420` (Q in 1..=100; default 4:4:4).
    pub fn parse(s: &str) -> Result<Self, CodecError> {
        let bad = || CodecError::ContainerName(s.to_string());
        let parts: Vec<&str> = s.split(':').collect();
        match parts.as_slice() {
            ["png"] => Ok(Container::Png {
                compression: PngCompression::High,
            }),
            ["jpeg", q] | ["jpeg", q, _] => {
                let quality: u8 = q.parse().map_err(|_| bad())?;
                if !(1..=100).contains(&quality) {
                    return Err(bad());
                }
                let subsampling = match parts.get(2) {
                    None | Some(&"444") => ChromaSubsampling::S444,
                    Some(&"420") => ChromaSubsampling::S420,
                    _ => return Err(bad()),
                };
                Ok(Container::Jpeg {
                    quality,
                    subsampling,
                })
            }
            _ => Err(bad()),
        }
    }

    /// True for lossless containers (PNG).
    pub fn is_lossless(&self) -> bool {
        matches!(self, Container::Png { .. })
    }

    /// The conventional file extension.
    pub fn extension(&self) -> &'static str {
        match self {
            Container::Png { .. } => "png",
            Container::Jpeg { .. } => "jpg",
        }
    }
}

/// Which container some bytes are, by signature.
pub fn sniff(bytes: &[u8]) -> Option<&'static str> {
    if bytes.starts_with(&PNG_SIGNATURE) {
        Some("png")
    } else if bytes.starts_with(&[0xff, 0xd8, 0xff]) {
        Some("jpeg")
    } else {
        None
    }
}

/// JPEG frames hold 8-bit samples only (10-bit ones, `sample_bits` 10, go in 16-bit grey PNG
/// or 10-bit video).
fn check_eight_bits(header: &FrameHeader) -> Result<(), CodecError> {
    if header.params.sample_bits != 8 {
        return Err(CodecError::Mismatch {
            what: "sample bits of a JPEG frame",
            expected: "8 (10-bit samples: PNG (16-bit grey) or 10-bit video, pix=gray10s or \
                       yuv420p10s)"
                .into(),
            actual: header.params.sample_bits.to_string(),
        });
    }
    Ok(())
}

fn check_image(header: &FrameHeader, img: &EncodedImage) -> Result<(), CodecError> {
    header.params.validate()?;
    if img.bit_depth != header.params.sample_bits {
        return Err(CodecError::Mismatch {
            what: "bit depth of the image to store",
            expected: format!(
                "{}-bit samples (the header's sample_bits)",
                header.params.sample_bits
            ),
            actual: format!("{}-bit samples", img.bit_depth),
        });
    }
    let g = header
        .params
        .layout
        .geometry(header.params.width, header.params.height);
    if (img.width, img.height, img.channels) != (g.image_width, g.image_height, g.channels)
        || img.samples() != g.image_bytes()
    {
        return Err(CodecError::Mismatch {
            what: "image to store",
            expected: format!(
                "{}×{}×{} as the header's layout says",
                g.image_width, g.image_height, g.channels
            ),
            actual: format!(
                "{}×{}×{} ({} bytes)",
                img.width,
                img.height,
                img.channels,
                img.data.len()
            ),
        });
    }
    Ok(())
}

/// Write a frame in a container.
pub fn write(
    header: &FrameHeader,
    img: &EncodedImage,
    container: Container,
) -> Result<Vec<u8>, CodecError> {
    match container {
        Container::Png { compression } => write_png(header, img, compression),
        Container::Jpeg {
            quality,
            subsampling,
        } => write_jpeg(header, img, quality, subsampling),
    }
}

/// Write a frame as PNG (8-bit grey or RGB, adaptive filtering; 16-bit grey, the 10-bit samples'
/// values, for `sample_bits` 10).
pub fn write_png(
    header: &FrameHeader,
    img: &EncodedImage,
    compression: PngCompression,
) -> Result<Vec<u8>, CodecError> {
    check_image(header, img)?;
    let json = String::from_utf8(header.to_json()).map_err(|e| CodecError::Png(e.to_string()))?;
    let mut out = Vec::with_capacity(img.data.len() / 3);
    {
        let mut enc = png::Encoder::new(&mut out, img.width as u32, img.height as u32);
        enc.set_color(if img.channels == 1 {
            png::ColorType::Grayscale
        } else {
            png::ColorType::Rgb
        });
        let ten = img.bit_depth > 8;
        enc.set_depth(if ten {
            png::BitDepth::Sixteen
        } else {
            png::BitDepth::Eight
        });
        enc.set_compression(match compression {
            PngCompression::Fast => png::Compression::Fast,
            PngCompression::Balanced => png::Compression::Balanced,
            PngCompression::High => png::Compression::High,
        });
        enc.set_filter(png::Filter::Adaptive);
        enc.add_itxt_chunk(PNG_KEYWORD.to_string(), json)
            .map_err(|e| CodecError::Png(e.to_string()))?;
        let mut w = enc
            .write_header()
            .map_err(|e| CodecError::Png(e.to_string()))?;
        if ten {
            let be: Vec<u8> = img.data16.iter().flat_map(|v| v.to_be_bytes()).collect();
            w.write_image_data(&be)
        } else {
            w.write_image_data(&img.data)
        }
        .map_err(|e| CodecError::Png(e.to_string()))?;
        w.finish().map_err(|e| CodecError::Png(e.to_string()))?;
    }
    Ok(out)
}

/// Write a frame as baseline JPEG.
pub fn write_jpeg(
    header: &FrameHeader,
    img: &EncodedImage,
    quality: u8,
    subsampling: ChromaSubsampling,
) -> Result<Vec<u8>, CodecError> {
    check_eight_bits(header)?;
    check_image(header, img)?;
    if !(1..=100).contains(&quality) {
        return Err(CodecError::Parameter {
            what: "JPEG quality",
            value: quality as f64,
            expected: "1 to 100",
        });
    }
    if img.width > u16::MAX as usize || img.height > u16::MAX as usize {
        return Err(CodecError::TooLarge {
            what: "JPEG image side",
            value: img.width.max(img.height) as u64,
            limit: u16::MAX as u64,
        });
    }
    let json = header.to_json();
    let seg_len = 2 + JPEG_APP_ID.len() + 4 + json.len();
    if seg_len > u16::MAX as usize {
        return Err(CodecError::TooLarge {
            what: "JPEG header segment (bytes)",
            value: seg_len as u64,
            limit: u16::MAX as u64,
        });
    }
    let mut body = Vec::with_capacity(img.data.len() / 8);
    {
        let mut enc = jpeg_encoder::Encoder::new(&mut body, quality);
        // Optimised Huffman tables for grey and 4:4:4. Not for 4:2:0: zune-jpeg 0.5.15
        // misdecodes jpeg-encoder 0.6.1's optimised-table 4:2:0 files (other decoders read
        // them), so those use the standard tables.
        enc.set_optimized_huffman_tables(
            img.channels == 1 || subsampling == ChromaSubsampling::S444,
        );
        enc.set_sampling_factor(match subsampling {
            ChromaSubsampling::S444 => jpeg_encoder::SamplingFactor::R_4_4_4,
            ChromaSubsampling::S420 => jpeg_encoder::SamplingFactor::R_4_2_0,
        });
        let ct = if img.channels == 1 {
            jpeg_encoder::ColorType::Luma
        } else {
            jpeg_encoder::ColorType::Rgb
        };
        enc.encode(&img.data, img.width as u16, img.height as u16, ct)
            .map_err(|e| CodecError::Jpeg(e.to_string()))?;
    }
    // Insert our segment after SOI and a leading APP0 (JFIF), if any.
    if body.len() < 4 || body[0..2] != [0xff, 0xd8] {
        return Err(CodecError::Jpeg(
            "the encoder produced no SOI marker".into(),
        ));
    }
    let mut at = 2;
    if body[2..4] == [0xff, 0xe0] && body.len() >= 6 {
        at = 4 + u16::from_be_bytes([body[4], body[5]]) as usize;
    }
    if at > body.len() {
        return Err(CodecError::Jpeg(
            "the encoder produced a malformed APP0 segment".into(),
        ));
    }
    let mut crc = crc32fast::Hasher::new();
    crc.update(&json);
    crc.update(&body[at..]);
    let crc = crc.finalize();
    let mut out = Vec::with_capacity(body.len() + seg_len + 2);
    out.extend_from_slice(&body[..at]);
    out.extend_from_slice(&[0xff, 0xe0 + JPEG_APP_NUMBER]);
    out.extend_from_slice(&(seg_len as u16).to_be_bytes());
    out.extend_from_slice(JPEG_APP_ID);
    out.extend_from_slice(&crc.to_be_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&body[at..]);
    Ok(out)
}

/// Read a PNG or JPEG frame (by signature). See [`read_into`].
pub fn read(bytes: &[u8], limits: &Limits) -> Result<(FrameHeader, EncodedImage), CodecError> {
    let mut img = EncodedImage::default();
    let h = read_into(bytes, limits, &mut img)?;
    Ok((h, img))
}

/// Read a PNG or JPEG frame into `img` (reusing its allocation). Every size is checked against
/// `limits` before anything is allocated; on error `img` holds no meaningful data.
pub fn read_into(
    bytes: &[u8],
    limits: &Limits,
    img: &mut EncodedImage,
) -> Result<FrameHeader, CodecError> {
    match sniff(bytes) {
        Some("png") => read_png_into(bytes, limits, img),
        Some(_) => {
            let header = read_jpeg_into(bytes, limits, img)?;
            check_eight_bits(&header)?;
            Ok(header)
        }
        None => Err(CodecError::UnknownContainer {
            head: bytes.iter().take(8).copied().collect(),
        }),
    }
}

fn check_pixels(w: u64, h: u64, limits: &Limits) -> Result<(), CodecError> {
    let px = w.saturating_mul(h);
    if px > limits.max_pixels {
        return Err(CodecError::TooLarge {
            what: "image pixels",
            value: px,
            limit: limits.max_pixels,
        });
    }
    if w == 0 || h == 0 {
        return Err(CodecError::Mismatch {
            what: "image size",
            expected: "at least 1×1".into(),
            actual: format!("{w}×{h}"),
        });
    }
    Ok(())
}

/// The header's layout must describe exactly the stored image.
fn check_header_image(
    h: &FrameHeader,
    w: usize,
    ht: usize,
    channels: usize,
) -> Result<(), CodecError> {
    let g = h.params.layout.geometry(h.params.width, h.params.height);
    if (g.image_width, g.image_height, g.channels) != (w, ht, channels) {
        return Err(CodecError::Mismatch {
            what: "stored image",
            expected: format!(
                "{}×{}×{} (layout {} of a {}×{} frame, from the header)",
                g.image_width,
                g.image_height,
                g.channels,
                g.layout.name(),
                h.params.width,
                h.params.height
            ),
            actual: format!("{w}×{ht}×{channels}"),
        });
    }
    Ok(())
}

/// Read a PNG frame. The `iTXt` header must precede the image data.
pub fn read_png_into(
    bytes: &[u8],
    limits: &Limits,
    img: &mut EncodedImage,
) -> Result<FrameHeader, CodecError> {
    let perr = |e: png::DecodingError| CodecError::Png(e.to_string());
    if !bytes.starts_with(&PNG_SIGNATURE) {
        return Err(CodecError::Png("missing PNG signature".into()));
    }
    let mut opts = png::DecodeOptions::default();
    opts.set_ignore_adler32(false);
    opts.set_ignore_crc(false);
    let mut dec = png::Decoder::new_with_options(Cursor::new(bytes), opts);
    // The decoder's own allocations (rows, text chunks) are bounded too.
    let budget = (limits.max_pixels.saturating_mul(8)).min(usize::MAX as u64) as usize;
    dec.set_limits(png::Limits {
        bytes: budget
            .saturating_add(limits.max_header_bytes)
            .saturating_add(1 << 20),
    });
    {
        let info = dec.read_header_info().map_err(perr)?;
        check_pixels(info.width as u64, info.height as u64, limits)?;
    }
    let mut reader = dec.read_info().map_err(perr)?;
    let info = reader.info();
    let (w, h) = (info.width as usize, info.height as usize);
    let (channels, sixteen) = match (info.color_type, info.bit_depth) {
        (png::ColorType::Grayscale, png::BitDepth::Eight) => (1, false),
        (png::ColorType::Rgb, png::BitDepth::Eight) => (3, false),
        (png::ColorType::Grayscale, png::BitDepth::Sixteen) => (1, true),
        (c, d) => {
            return Err(CodecError::Mismatch {
                what: "PNG colour type",
                expected: "8-bit grey, 8-bit RGB or 16-bit grey (10-bit samples)".into(),
                actual: format!("{c:?} {d:?}"),
            })
        }
    };
    let chunk = info.utf8_text.iter().find(|t| t.keyword == PNG_KEYWORD);
    let text = match chunk {
        None => {
            return Err(CodecError::MissingParams {
                container: "PNG",
                where_: "an iTXt chunk with keyword \"fringecast\" before the image data",
            })
        }
        Some(t) if t.compressed => {
            return Err(CodecError::ForeignParams(
                "the fringecast iTXt chunk is compressed; expected uncompressed JSON".into(),
            ))
        }
        Some(t) => t.get_text().map_err(perr)?,
    };
    let header = FrameHeader::from_json(text.as_bytes(), limits.max_header_bytes)?;
    check_header_image(&header, w, h, channels)?;
    let bits = header.params.sample_bits;
    if sixteen != (bits > 8) {
        return Err(CodecError::Mismatch {
            what: "PNG bit depth",
            expected: format!(
                "{} (the header's sample_bits is {bits})",
                if bits > 8 { "16-bit grey" } else { "8-bit" }
            ),
            actual: if sixteen { "16-bit" } else { "8-bit" }.into(),
        });
    }
    let need = reader
        .output_buffer_size()
        .ok_or_else(|| CodecError::Png("image too large for this platform".into()))?;
    let want = w * h * channels * if sixteen { 2 } else { 1 };
    if need != want {
        return Err(CodecError::Png(format!(
            "decoder wants {need} bytes for a {w}×{h}×{channels} image"
        )));
    }
    if sixteen {
        let mut raw = vec![0u8; need];
        reader.next_frame(&mut raw).map_err(perr)?;
        reader.finish().map_err(perr)?;
        let max = (1u32 << bits) - 1;
        img.reshape_bits(w, h, channels, bits);
        for (d, b) in img.data16.iter_mut().zip(raw.chunks_exact(2)) {
            let v = u16::from_be_bytes([b[0], b[1]]);
            if v as u32 > max {
                return Err(CodecError::Mismatch {
                    what: "PNG sample",
                    expected: format!("0 to {max} ({bits}-bit samples)"),
                    actual: v.to_string(),
                });
            }
            *d = v;
        }
        return Ok(header);
    }
    img.reshape(w, h, channels);
    reader.next_frame(&mut img.data).map_err(perr)?;
    reader.finish().map_err(perr)?;
    Ok(header)
}

/// Segments of a JPEG up to its first scan.
struct JpegLayout<'a> {
    app: Option<(&'a [u8], usize)>, // (payload after our id, end offset of the segment)
    sof: Option<(u16, u16, u8)>,    // (width, height, components)
}

fn scan_jpeg(bytes: &[u8]) -> Result<JpegLayout<'_>, CodecError> {
    let err = |m: String| CodecError::Jpeg(m);
    if bytes.len() < 4 || bytes[0..2] != [0xff, 0xd8] {
        return Err(err("missing SOI marker".into()));
    }
    let mut at = 2;
    let mut out = JpegLayout {
        app: None,
        sof: None,
    };
    loop {
        if at + 4 > bytes.len() {
            return Err(err(format!(
                "truncated: the file ends at byte {} before the first scan",
                bytes.len()
            )));
        }
        if bytes[at] != 0xff {
            return Err(err(format!(
                "expected a marker at byte {at}, found {:#04x}",
                bytes[at]
            )));
        }
        let m = bytes[at + 1];
        if m == 0xff {
            at += 1; // fill byte
            continue;
        }
        if m == 0xd8 || m == 0xd9 || (0xd0..=0xd7).contains(&m) || m == 0x01 {
            return Err(err(format!(
                "unexpected marker FF{m:02X} before the first scan"
            )));
        }
        let len = u16::from_be_bytes([bytes[at + 2], bytes[at + 3]]) as usize;
        if len < 2 || at + 2 + len > bytes.len() {
            return Err(err(format!(
                "segment FF{m:02X} at byte {at} has length {len}, beyond the end of the data"
            )));
        }
        let payload = &bytes[at + 4..at + 2 + len];
        let end = at + 2 + len;
        match m {
            0xda => return Ok(out), // SOS
            0xc0..=0xcf if m != 0xc4 && m != 0xc8 && m != 0xcc => {
                if payload.len() < 6 {
                    return Err(err("SOF segment too short".into()));
                }
                let h = u16::from_be_bytes([payload[1], payload[2]]);
                let w = u16::from_be_bytes([payload[3], payload[4]]);
                out.sof = Some((w, h, payload[5]));
            }
            _ if m == 0xe0 + JPEG_APP_NUMBER
                && payload.starts_with(JPEG_APP_ID)
                && out.app.is_none() =>
            {
                out.app = Some((&payload[JPEG_APP_ID.len()..], end));
            }
            _ => {}
        }
        at = end;
    }
}

/// Read a JPEG frame.
pub fn read_jpeg_into(
    bytes: &[u8],
    limits: &Limits,
    img: &mut EncodedImage,
) -> Result<FrameHeader, CodecError> {
    let layout = scan_jpeg(bytes)?;
    let (payload, seg_end) = layout.app.ok_or(CodecError::MissingParams {
        container: "JPEG",
        where_: "an APP11 segment starting with \"fringecast\\0\" before the first scan",
    })?;
    if payload.len() < 4 {
        return Err(CodecError::ForeignParams(
            "the fringecast APP11 segment is too short".into(),
        ));
    }
    let stored = u32::from_be_bytes([payload[0], payload[1], payload[2], payload[3]]);
    let json = &payload[4..];
    if json.len() > limits.max_header_bytes {
        return Err(CodecError::TooLarge {
            what: "codec parameter block (bytes)",
            value: json.len() as u64,
            limit: limits.max_header_bytes as u64,
        });
    }
    let mut crc = crc32fast::Hasher::new();
    crc.update(json);
    crc.update(&bytes[seg_end..]);
    let computed = crc.finalize();
    if computed != stored {
        return Err(CodecError::Checksum {
            container: "JPEG",
            stored,
            computed,
        });
    }
    if !bytes.ends_with(&[0xff, 0xd9]) {
        return Err(CodecError::Jpeg(
            "the file does not end with an EOI marker (truncated?)".into(),
        ));
    }
    let header = FrameHeader::from_json(json, limits.max_header_bytes)?;
    let (w, h, comps) = layout
        .sof
        .ok_or_else(|| CodecError::Jpeg("no frame header (SOF) before the first scan".into()))?;
    check_pixels(w as u64, h as u64, limits)?;
    let channels = match comps {
        1 => 1,
        3 => 3,
        c => {
            return Err(CodecError::Mismatch {
                what: "JPEG components",
                expected: "1 (grey) or 3 (YCbCr)".into(),
                actual: c.to_string(),
            })
        }
    };
    check_header_image(&header, w as usize, h as usize, channels)?;
    let cs = if channels == 1 {
        zune_jpeg::zune_core::colorspace::ColorSpace::Luma
    } else {
        zune_jpeg::zune_core::colorspace::ColorSpace::RGB
    };
    let opts = zune_jpeg::zune_core::options::DecoderOptions::new_safe()
        .set_strict_mode(true)
        .set_max_width(w as usize)
        .set_max_height(h as usize)
        .jpeg_set_out_colorspace(cs);
    let mut dec = zune_jpeg::JpegDecoder::new_with_options(
        zune_jpeg::zune_core::bytestream::ZCursor::new(bytes),
        opts,
    );
    dec.decode_headers()
        .map_err(|e| CodecError::Jpeg(format!("{e:?}")))?;
    img.reshape(w as usize, h as usize, channels);
    let need = dec.output_buffer_size().unwrap_or(0);
    if need != img.data.len() {
        return Err(CodecError::Jpeg(format!(
            "decoder output is {need} bytes, expected {}",
            img.data.len()
        )));
    }
    dec.decode_into(&mut img.data)
        .map_err(|e| CodecError::Jpeg(format!("{e:?}")))?;
    Ok(header)
}
