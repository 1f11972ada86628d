//! Wavefront OBJ export of a reconstructed frame — the denominator of every compression ratio.
//!
//! Format (ASCII, `\n` line ends):
//!
//! ```text
//! # fringecast OBJ: W×H frame, V vertices, F triangles; mm, camera frame (+x right, +y down, +z forward)
//! mtllib NAME.mtl                      (only when a material file name is given)
//! usemtl fringecast_texture            (idem)
//! v x y z                              one per valid pixel, row-major, 6 decimals ({:.6})
//! vt u v                               one per vertex, same order: u = (x + ½)/W, v = 1 − (y + ½)/H, 6 decimals
//! f a/a b/b c/c                        two per 2×2 cell whose four pixels are valid (1-based)
//! ```
//!
//! A cell with pixels `p00 = (x, y)`, `p10 = (x+1, y)`, `p01 = (x, y+1)`, `p11 = (x+1, y+1)`
//! gives the triangles `(p00, p01, p10)` and `(p10, p01, p11)`, counter-clockwise as seen from
//! the camera (their normals point towards it). Vertex and texture indices are equal, so every
//! face vertex is written `i/i`. The texture image is written separately by the caller
//! ([`texture_png`]), referenced by the material file ([`mtl_bytes`]).

use std::fmt::Write as _;

use fringecast_geometry::Frame3d;

use crate::error::{check_len, CodecError};

/// Name of the material [`obj_bytes`] uses and [`mtl_bytes`] defines.
pub const MATERIAL_NAME: &str = "fringecast_texture";

/// Counts of an OBJ export.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct ObjCounts {
    pub vertices: usize,
    pub faces: usize,
}

fn check_frame(frame: &Frame3d) -> Result<usize, CodecError> {
    let n = frame.width * frame.height;
    check_len("frame XYZ length", 3 * n, frame.xyz.len())?;
    check_len("frame texture length", 3 * n, frame.texture.len())?;
    Ok(n)
}

/// The ASCII OBJ of a frame (see the module docs for the exact format). `mtl_file`: the
/// material file to reference (e.g. `frame_000000.mtl`), or `None` for geometry only.
pub fn obj_bytes(
    frame: &Frame3d,
    mtl_file: Option<&str>,
) -> Result<(Vec<u8>, ObjCounts), CodecError> {
    let n = check_frame(frame)?;
    let (w, h) = (frame.width, frame.height);
    let valid = |i: usize| frame.xyz[3 * i..3 * i + 3].iter().all(|v| v.is_finite());
    let mut index = vec![0u32; n];
    let mut nv = 0u32;
    for (i, slot) in index.iter_mut().enumerate() {
        if valid(i) {
            nv += 1;
            *slot = nv;
        }
    }
    let mut faces = 0usize;
    for y in 0..h.saturating_sub(1) {
        for x in 0..w.saturating_sub(1) {
            let i = y * w + x;
            if index[i] != 0 && index[i + 1] != 0 && index[i + w] != 0 && index[i + w + 1] != 0 {
                faces += 2;
            }
        }
    }
    let mut s = String::with_capacity(nv as usize * 150 + 256);
    // Writing to a String cannot fail.
    let _ = writeln!(
        s,
        "# fringecast OBJ: {w}x{h} frame, {nv} vertices, {faces} triangles; mm, camera frame (+x right, +y down, +z forward)"
    );
    if let Some(m) = mtl_file {
        let _ = writeln!(s, "mtllib {m}\nusemtl {MATERIAL_NAME}");
    }
    for (i, &ix) in index.iter().enumerate() {
        if ix != 0 {
            let p = &frame.xyz[3 * i..3 * i + 3];
            let _ = writeln!(s, "v {:.6} {:.6} {:.6}", p[0], p[1], p[2]);
        }
    }
    for (i, &ix) in index.iter().enumerate() {
        if ix != 0 {
            let (x, y) = (i % w, i / w);
            let u = (x as f64 + 0.5) / w as f64;
            let v = 1.0 - (y as f64 + 0.5) / h as f64;
            let _ = writeln!(s, "vt {u:.6} {v:.6}");
        }
    }
    for y in 0..h.saturating_sub(1) {
        for x in 0..w.saturating_sub(1) {
            let i = y * w + x;
            let (a, b, c, d) = (index[i], index[i + 1], index[i + w], index[i + w + 1]);
            if a != 0 && b != 0 && c != 0 && d != 0 {
                let _ = writeln!(s, "f {a}/{a} {c}/{c} {b}/{b}\nf {b}/{b} {c}/{c} {d}/{d}");
            }
        }
    }
    Ok((
        s.into_bytes(),
        ObjCounts {
            vertices: nv as usize,
            faces,
        },
    ))
}

/// The material file referencing the texture image `texture_file`.
pub fn mtl_bytes(texture_file: &str) -> Vec<u8> {
    format!("newmtl {MATERIAL_NAME}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {texture_file}\n").into_bytes()
}

/// The frame's texture as an RGB PNG (for the OBJ's material).
pub fn texture_png(frame: &Frame3d) -> Result<Vec<u8>, CodecError> {
    check_frame(frame)?;
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, frame.width as u32, frame.height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc
            .write_header()
            .map_err(|e| CodecError::Png(e.to_string()))?;
        w.write_image_data(&frame.texture)
            .map_err(|e| CodecError::Png(e.to_string()))?;
        w.finish().map_err(|e| CodecError::Png(e.to_string()))?;
    }
    Ok(out)
}
