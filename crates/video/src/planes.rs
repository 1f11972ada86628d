//! Encoded images ↔ H.264 picture planes (see the [module docs](super) for the mapping).

use ffmpeg_next::format::Pixel;
use ffmpeg_next::util::color;
use ffmpeg_next::util::frame;

use super::PixelMode;
use crate::error::VideoError;
use fringecast_codec::layout::EncodedImage;

/// The FFmpeg pixel format of a mode.
pub(crate) fn pixel_format(p: PixelMode) -> Pixel {
    match p {
        PixelMode::Gbr => Pixel::YUV444P,
        PixelMode::Yuv420p => Pixel::YUV420P,
        PixelMode::Yuv420p10 | PixelMode::Yuv420p10s => Pixel::YUV420P10LE,
        PixelMode::Gray => Pixel::GRAY8,
        PixelMode::Gray10 | PixelMode::Gray10s => Pixel::GRAY10LE,
    }
}

#[inline(always)]
fn put(data: &mut [u8], stride: usize, x: usize, y: usize, v: u16, hi: bool) {
    if hi {
        let o = y * stride + 2 * x;
        data[o..o + 2].copy_from_slice(&v.to_le_bytes());
    } else {
        data[y * stride + x] = v as u8;
    }
}

#[inline(always)]
fn get(data: &[u8], stride: usize, x: usize, y: usize, hi: bool) -> u16 {
    if hi {
        let o = y * stride + 2 * x;
        u16::from_le_bytes([data[o], data[o + 1]])
    } else {
        data[y * stride + x] as u16
    }
}

/// Quantise an 8-bit-scale value to the stream's bit depth (×4 for 10 bits).
#[inline(always)]
fn q(v: f32, hi: bool) -> u16 {
    if hi {
        (4.0 * v).round().clamp(0.0, 1023.0) as u16
    } else {
        v.round().clamp(0.0, 255.0) as u16
    }
}

/// Write `img` into `frame` (allocated with [`pixel_format`]`(pixel)` and the image size).
/// With a `…10s` mode `img` holds 10-bit grey samples (checked by the caller), written as they
/// are.
pub(crate) fn fill_frame(img: &EncodedImage, pixel: PixelMode, frame: &mut frame::Video) {
    let (w, h) = (img.width, img.height);
    let hi = pixel.bit_depth() == 10;
    if pixel.sample_bits() > 8 {
        fill_samples10(img, pixel, frame);
        return;
    }
    let d = &img.data;
    let c = img.channels;
    match (c, pixel) {
        (3, PixelMode::Gbr) => {
            // Y = G, U = B, V = R (libx264rgb's plane order, signalled as matrix 0).
            for (p, ch) in [(0usize, 1usize), (1, 2), (2, 0)] {
                let stride = frame.stride(p);
                let plane = frame.data_mut(p);
                for y in 0..h {
                    let row = &d[y * w * 3..(y + 1) * w * 3];
                    for x in 0..w {
                        put(plane, stride, x, y, row[3 * x + ch] as u16, hi);
                    }
                }
            }
        }
        (3, _) => {
            // BT.601 full range; chroma from the 2×2 mean of R, G, B.
            {
                let stride = frame.stride(0);
                let plane = frame.data_mut(0);
                for y in 0..h {
                    for x in 0..w {
                        let i = 3 * (y * w + x);
                        let (r, g, b) = (d[i] as f32, d[i + 1] as f32, d[i + 2] as f32);
                        put(
                            plane,
                            stride,
                            x,
                            y,
                            q(0.299 * r + 0.587 * g + 0.114 * b, hi),
                            hi,
                        );
                    }
                }
            }
            let (cw, chh) = (w / 2, h / 2);
            let mut cb = vec![0u16; cw * chh];
            let mut cr = vec![0u16; cw * chh];
            for y in 0..chh {
                for x in 0..cw {
                    let (mut r, mut g, mut b) = (0.0f32, 0.0f32, 0.0f32);
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let i = 3 * ((2 * y + dy) * w + 2 * x + dx);
                        r += d[i] as f32;
                        g += d[i + 1] as f32;
                        b += d[i + 2] as f32;
                    }
                    let (r, g, b) = (r * 0.25, g * 0.25, b * 0.25);
                    cb[y * cw + x] = q(128.0 - 0.168_736 * r - 0.331_264 * g + 0.5 * b, hi);
                    cr[y * cw + x] = q(128.0 + 0.5 * r - 0.418_688 * g - 0.081_312 * b, hi);
                }
            }
            for (p, src) in [(1usize, &cb), (2, &cr)] {
                let stride = frame.stride(p);
                let plane = frame.data_mut(p);
                for y in 0..chh {
                    for x in 0..cw {
                        put(plane, stride, x, y, src[y * cw + x], hi);
                    }
                }
            }
        }
        (_, _) => {
            // Grey layouts: the samples are luma.
            {
                let stride = frame.stride(0);
                let plane = frame.data_mut(0);
                for y in 0..h {
                    let row = &d[y * w..(y + 1) * w];
                    for (x, &v) in row.iter().enumerate() {
                        put(
                            plane,
                            stride,
                            x,
                            y,
                            if hi { 4 * v as u16 } else { v as u16 },
                            hi,
                        );
                    }
                }
            }
            if matches!(pixel, PixelMode::Yuv420p | PixelMode::Yuv420p10) {
                let mid = if hi { 512 } else { 128 };
                for p in 1..3 {
                    let stride = frame.stride(p);
                    let plane = frame.data_mut(p);
                    for y in 0..h / 2 {
                        for x in 0..w / 2 {
                            put(plane, stride, x, y, mid, hi);
                        }
                    }
                }
            }
        }
    }
}

/// The `…10s` modes: Y = the 10-bit samples (clamped to 1023), U = V = 512 for 4:2:0.
fn fill_samples10(img: &EncodedImage, pixel: PixelMode, frame: &mut frame::Video) {
    let (w, h) = (img.width, img.height);
    {
        let stride = frame.stride(0);
        let plane = frame.data_mut(0);
        for y in 0..h {
            let row = &img.data16[y * w..(y + 1) * w];
            for (x, &v) in row.iter().enumerate() {
                put(plane, stride, x, y, v.min(1023), true);
            }
        }
    }
    if pixel == PixelMode::Yuv420p10s {
        for p in 1..3 {
            let stride = frame.stride(p);
            let plane = frame.data_mut(p);
            for y in 0..h / 2 {
                for x in 0..w / 2 {
                    put(plane, stride, x, y, 512, true);
                }
            }
        }
    }
}

/// Read a decoded 10-bit grey picture's luma into `out` as 10-bit samples, as they are.
pub(crate) fn read_samples10(
    frame: &frame::Video,
    out: &mut EncodedImage,
) -> Result<(), VideoError> {
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    match structure(frame.format()) {
        Some((Structure::S420 | Structure::Gray, true)) => {}
        _ => {
            return Err(VideoError::Mismatch {
                what: "decoded picture of 10-bit samples",
                expected: "a 10-bit 4:2:0 or 4:0:0 picture (pix=yuv420p10s or gray10s)".into(),
                actual: format!("{:?}", frame.format()),
            })
        }
    }
    if frame.color_range() == color::Range::MPEG {
        return Err(VideoError::Mismatch {
            what: "range of a picture of 10-bit samples",
            expected: "full range".into(),
            actual: "limited (MPEG) range".into(),
        });
    }
    out.reshape_bits(w, h, 1, 10);
    let (s0, p0) = (frame.stride(0), frame.data(0));
    for y in 0..h {
        for x in 0..w {
            // (FFmpeg's 10-bit formats hold 0 ..= 1023; mask stray high bits all the same)
            out.data16[y * w + x] = get(p0, s0, x, y, true) & 0x3ff;
        }
    }
    Ok(())
}

/// Plane structure of a decoded picture.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Structure {
    S444,
    S420,
    Gray,
    /// Planar G, B, R (FFmpeg's output for matrix-0 4:4:4 streams).
    Gbr,
}

fn structure(fmt: Pixel) -> Option<(Structure, bool)> {
    Some(match fmt {
        Pixel::YUV444P | Pixel::YUVJ444P => (Structure::S444, false),
        Pixel::YUV444P10LE => (Structure::S444, true),
        Pixel::YUV420P | Pixel::YUVJ420P => (Structure::S420, false),
        Pixel::YUV420P10LE => (Structure::S420, true),
        Pixel::GBRP => (Structure::Gbr, false),
        Pixel::GBRP10LE => (Structure::Gbr, true),
        Pixel::GRAY8 => (Structure::Gray, false),
        Pixel::GRAY10LE => (Structure::Gray, true),
        _ => return None,
    })
}

/// Read a decoded picture back into an encoded image of `channels` samples per pixel.
pub(crate) fn read_frame(
    frame: &frame::Video,
    channels: usize,
    out: &mut EncodedImage,
) -> Result<(), VideoError> {
    let (w, h) = (frame.width() as usize, frame.height() as usize);
    let (st, hi) = structure(frame.format()).ok_or_else(|| {
        VideoError::Video(format!(
            "decoded pixel format {:?} is not one fringecast writes (expected 8/10-bit 4:2:0, \
             4:4:4 or 4:0:0)",
            frame.format()
        ))
    })?;
    out.reshape(w, h, channels);
    let scale = if hi { 0.25f32 } else { 1.0 };
    let limited = frame.color_range() == color::Range::MPEG;
    // 8-bit-scale luma and chroma (limited range expanded).
    let yv = |v: u16| {
        let v = v as f32 * scale;
        if limited {
            (v - 16.0) * (255.0 / 219.0)
        } else {
            v
        }
    };
    let cv = |v: u16| {
        let v = v as f32 * scale - 128.0;
        if limited {
            v * (255.0 / 224.0)
        } else {
            v
        }
    };
    let r8 = |v: f32| v.round().clamp(0.0, 255.0) as u8;
    let (s0, p0) = (frame.stride(0), frame.data(0));
    if channels == 1 {
        for y in 0..h {
            for x in 0..w {
                let v = get(p0, s0, x, y, hi);
                out.data[y * w + x] = if hi && !limited {
                    ((v + 2) >> 2).min(255) as u8
                } else if !limited {
                    v as u8
                } else {
                    r8(yv(v))
                };
            }
        }
        return Ok(());
    }
    if st == Structure::Gray {
        return Err(VideoError::Video(
            "a 4:0:0 (grey) stream cannot hold an RGB layout".into(),
        ));
    }
    let (s1, p1, s2, p2) = (
        frame.stride(1),
        frame.data(1),
        frame.stride(2),
        frame.data(2),
    );
    if st == Structure::Gbr || (st == Structure::S444 && frame.color_space() == color::Space::RGB) {
        for y in 0..h {
            for x in 0..w {
                let i = 3 * (y * w + x);
                let g = get(p0, s0, x, y, hi);
                let b = get(p1, s1, x, y, hi);
                let r = get(p2, s2, x, y, hi);
                let f = |v: u16| {
                    if hi {
                        ((v + 2) >> 2).min(255) as u8
                    } else {
                        v as u8
                    }
                };
                out.data[i] = f(r);
                out.data[i + 1] = f(g);
                out.data[i + 2] = f(b);
            }
        }
        return Ok(());
    }
    // BT.601 Y′CbCr → RGB; 4:2:0 chroma bilinearly upsampled (centre-sited).
    let (cw, ch) = if st == Structure::S420 {
        (w.div_ceil(2), h.div_ceil(2))
    } else {
        (w, h)
    };
    let chroma = |p: &[u8], s: usize| -> Vec<f32> {
        let mut c = vec![0.0f32; cw * ch];
        for y in 0..ch {
            for x in 0..cw {
                c[y * cw + x] = cv(get(p, s, x, y, hi));
            }
        }
        c
    };
    let cb = chroma(p1, s1);
    let cr = chroma(p2, s2);
    let sample = |c: &[f32], x: usize, y: usize| -> f32 {
        if st == Structure::S444 {
            return c[y * cw + x];
        }
        // Luma x ↦ chroma coordinate x/2 − 1/4: taps (i0, i1) and the weight of i1.
        let tap = |i: usize, n: usize| -> (usize, usize, f32) {
            let k = i / 2;
            if i.is_multiple_of(2) {
                (k.saturating_sub(1), k, 0.75)
            } else {
                (k, (k + 1).min(n - 1), 0.25)
            }
        };
        let (x0, x1, fx) = tap(x, cw);
        let (y0, y1, fy) = tap(y, ch);
        let row = |yy: usize| c[yy * cw + x0] * (1.0 - fx) + c[yy * cw + x1] * fx;
        row(y0) * (1.0 - fy) + row(y1) * fy
    };
    for y in 0..h {
        for x in 0..w {
            let yy = yv(get(p0, s0, x, y, hi));
            let b_ = sample(&cb, x, y);
            let r_ = sample(&cr, x, y);
            let i = 3 * (y * w + x);
            out.data[i] = r8(yy + 1.402 * r_);
            out.data[i + 1] = r8(yy - 0.344_136 * b_ - 0.714_136 * r_);
            out.data[i + 2] = r8(yy + 1.772 * b_);
        }
    }
    Ok(())
}
