//! Frame layouts (where the sin, cos and texture samples of each camera pixel live in the
//! encoded image) and the per-pixel encode/decode kernels.
//!
//! Every kernel has a plain scalar form over a strip of rows (`*_rows`, the oracle). The
//! whole-image decoder runs the same function on row strips in parallel (bit-identical
//! results); the whole-image encoder runs [`encode_rows_fast`] on row strips, which computes
//! sin/cos with [`sin_cos_fast`] (≤ 4·10⁻⁷, i.e. 5·10⁻⁵ DN after scaling) in loops that
//! vectorise, so a sample that sits on a rounding boundary may differ from the oracle's by
//! 1 DN (tested: at most 1 DN, on a tiny fraction of samples).

use std::f32::consts::PI;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use fringecast_phase::fastmath::sin_cos_fast;
use fringecast_phase::unwrap::{constrain, Direction};

use crate::error::CodecError;
use crate::params::TextureMode;

const TWO_PI: f32 = 2.0 * PI;

/// Tiles of multi-tile layouts start on multiples of this many columns, so no 8×8 (JPEG) or
/// 16×16 (H.264 macroblock) block straddles two tiles.
pub const TILE_ALIGN: usize = 16;

/// Rows per parallel work item.
const STRIP_ROWS: usize = 16;

/// How the samples of a frame are arranged in the encoded image. See the crate docs for the
/// full wire format of each layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum FrameLayout {
    /// Bell & Zhang's layout: one `W×H` RGB image, R = sin, G = cos, B = texture.
    Paper,
    /// One grey image of three tiles side by side, `sin | cos | texture`, each `W'×H` with
    /// `W' = ⌈W/16⌉·16` (padding columns repeat the tile's last column).
    LumaTiles,
    /// The paper's 4:2:0 video variant: a `2W'×H` RGB image, left tile R = sin, G = cos,
    /// B = 128; right tile R = G = B = texture (the "mosaic to the right").
    PaperMosaic,
    /// Two scaled phases in one grey image of five tiles, `sin | cos | sin_f | cos_f | texture`
    /// (`5W'×H`): the coarse pair of `Φ/s` carries the fringe order, the fine pair of
    /// `k·Φ/s` (`k` = `fine_factor`) the precision, `k` times finer than one pair.
    LumaTilesDual,
}

impl FrameLayout {
    /// Every layout this crate implements.
    pub const ALL: [FrameLayout; 4] = [
        FrameLayout::Paper,
        FrameLayout::LumaTiles,
        FrameLayout::PaperMosaic,
        FrameLayout::LumaTilesDual,
    ];

    /// The name used in JSON and on command lines.
    pub fn name(self) -> &'static str {
        match self {
            FrameLayout::Paper => "paper",
            FrameLayout::LumaTiles => "luma_tiles",
            FrameLayout::PaperMosaic => "paper_mosaic",
            FrameLayout::LumaTilesDual => "luma_tiles_dual",
        }
    }

    /// Parse a [`name`](Self::name).
    pub fn parse(s: &str) -> Result<Self, CodecError> {
        Self::ALL
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| CodecError::Mismatch {
                what: "frame layout name",
                expected: "paper, luma_tiles, paper_mosaic or luma_tiles_dual".into(),
                actual: format!("{s:?}"),
            })
    }

    /// Where everything lives for a `width × height` camera image.
    pub fn geometry(self, width: usize, height: usize) -> LayoutGeometry {
        let tw = width.div_ceil(TILE_ALIGN) * TILE_ALIGN;
        match self {
            FrameLayout::Paper => {
                let row = 3 * width;
                LayoutGeometry {
                    layout: self,
                    width,
                    height,
                    image_width: width,
                    image_height: height,
                    channels: 3,
                    tile_width: width,
                    sin: View {
                        offset: 0,
                        step: 3,
                        row,
                    },
                    cos: View {
                        offset: 1,
                        step: 3,
                        row,
                    },
                    fine: None,
                    texture: vec![View {
                        offset: 2,
                        step: 3,
                        row,
                    }],
                    constant: vec![],
                }
            }
            FrameLayout::LumaTiles => {
                let row = 3 * tw;
                LayoutGeometry {
                    layout: self,
                    width,
                    height,
                    image_width: 3 * tw,
                    image_height: height,
                    channels: 1,
                    tile_width: tw,
                    sin: View {
                        offset: 0,
                        step: 1,
                        row,
                    },
                    cos: View {
                        offset: tw,
                        step: 1,
                        row,
                    },
                    fine: None,
                    texture: vec![View {
                        offset: 2 * tw,
                        step: 1,
                        row,
                    }],
                    constant: vec![],
                }
            }
            FrameLayout::PaperMosaic => {
                let row = 3 * 2 * tw;
                let right = 3 * tw;
                LayoutGeometry {
                    layout: self,
                    width,
                    height,
                    image_width: 2 * tw,
                    image_height: height,
                    channels: 3,
                    tile_width: tw,
                    sin: View {
                        offset: 0,
                        step: 3,
                        row,
                    },
                    cos: View {
                        offset: 1,
                        step: 3,
                        row,
                    },
                    fine: None,
                    texture: (0..3)
                        .map(|c| View {
                            offset: right + c,
                            step: 3,
                            row,
                        })
                        .collect(),
                    constant: vec![(
                        View {
                            offset: 2,
                            step: 3,
                            row,
                        },
                        128,
                    )],
                }
            }
            FrameLayout::LumaTilesDual => {
                let row = 5 * tw;
                LayoutGeometry {
                    layout: self,
                    width,
                    height,
                    image_width: 5 * tw,
                    image_height: height,
                    channels: 1,
                    tile_width: tw,
                    sin: View {
                        offset: 0,
                        step: 1,
                        row,
                    },
                    cos: View {
                        offset: tw,
                        step: 1,
                        row,
                    },
                    fine: Some((
                        View {
                            offset: 2 * tw,
                            step: 1,
                            row,
                        },
                        View {
                            offset: 3 * tw,
                            step: 1,
                            row,
                        },
                    )),
                    texture: vec![View {
                        offset: 4 * tw,
                        step: 1,
                        row,
                    }],
                    constant: vec![],
                }
            }
        }
    }
}

/// Where one kind of sample lives: sample `(x, y)` is byte `offset + y·row + x·step`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct View {
    pub offset: usize,
    pub step: usize,
    pub row: usize,
}

impl View {
    /// Byte index of sample `(x, y)` counted from the start of row `y0`.
    #[inline(always)]
    fn at(&self, x: usize, y_rel: usize) -> usize {
        self.offset + y_rel * self.row + x * self.step
    }
}

/// The encoded image geometry of a layout for one camera size.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LayoutGeometry {
    pub layout: FrameLayout,
    /// Camera image size.
    pub width: usize,
    pub height: usize,
    /// Encoded image size and samples per pixel (1 grey, 3 RGB).
    pub image_width: usize,
    pub image_height: usize,
    pub channels: usize,
    /// Columns per tile including padding (`width` when there is a single tile).
    pub tile_width: usize,
    pub sin: View,
    pub cos: View,
    /// The fine `(sin, cos)` pair of `k·Φ/s`, for layouts that have one.
    pub fine: Option<(View, View)>,
    /// Every copy of the texture sample (the decoder averages them).
    pub texture: Vec<View>,
    /// Samples that hold a constant.
    pub constant: Vec<(View, u8)>,
}

impl LayoutGeometry {
    /// Bytes of one encoded image row.
    pub fn row_bytes(&self) -> usize {
        self.image_width * self.channels
    }

    /// Bytes of the whole encoded image.
    pub fn image_bytes(&self) -> usize {
        self.row_bytes() * self.image_height
    }
}

/// An image buffer: `channels` interleaved samples per pixel, rows tightly packed. 8-bit
/// images (`bit_depth` 8, every layout) keep their samples in `data`; deeper ones (`bit_depth`
/// 10, grey layouts with [`CodecParams::sample_bits`](crate::CodecParams) 10) in `data16`
/// (values `0 ..= 2^bit_depth − 1`), `data` then empty.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EncodedImage {
    pub width: usize,
    pub height: usize,
    /// 1 (grey) or 3 (RGB).
    pub channels: usize,
    pub data: Vec<u8>,
    /// Bits per sample: 8 (samples in `data`) or 10 (samples in `data16`).
    pub bit_depth: u8,
    /// The samples of a deeper-than-8-bit image (empty for 8-bit ones).
    pub data16: Vec<u16>,
}

impl Default for EncodedImage {
    fn default() -> Self {
        Self {
            width: 0,
            height: 0,
            channels: 0,
            data: Vec::new(),
            bit_depth: 8,
            data16: Vec::new(),
        }
    }
}

impl EncodedImage {
    /// Resize (reusing the allocation) to hold an 8-bit `width × height × channels` image.
    pub fn reshape(&mut self, width: usize, height: usize, channels: usize) {
        self.width = width;
        self.height = height;
        self.channels = channels;
        self.bit_depth = 8;
        self.data16.clear();
        self.data.resize(width * height * channels, 0);
    }

    /// Resize (reusing the allocation) to hold a `bits`-bit `width × height × channels` image
    /// (`bits` 8 is [`reshape`](Self::reshape)).
    pub fn reshape_bits(&mut self, width: usize, height: usize, channels: usize, bits: u8) {
        if bits <= 8 {
            return self.reshape(width, height, channels);
        }
        self.width = width;
        self.height = height;
        self.channels = channels;
        self.bit_depth = bits;
        self.data.clear();
        self.data16.resize(width * height * channels, 0);
    }

    /// The number of samples the image holds (in `data` or `data16`).
    pub fn samples(&self) -> usize {
        if self.bit_depth > 8 {
            self.data16.len()
        } else {
            self.data.len()
        }
    }
}

/// A sample type of the kernels: `u8` (8-bit samples) or `u16` (10-bit samples, `0 ..= 1023`).
/// The 10-bit forms of the quantities are the 8-bit ones times [`SCALE`](Self::SCALE) = 4:
/// sin/cos `round(511.5 + 511.5·v)`, texture and constants `4·v`, the centre 511.5.
pub trait Sample: Copy + Default + PartialEq + Send + Sync + 'static {
    /// Bits per sample.
    const BITS: u8;
    /// The centre of the sin/cos circle, `(2^BITS − 1)/2`.
    const CENTRE: f32;
    /// `2^(BITS − 8)`: one 8-bit DN in sample units.
    const SCALE: f32;
    /// `round(CENTRE + CENTRE·v)`, clamped (NaN gives 0).
    fn quantise(v: f32) -> Self;
    /// [`quantise`](Self::quantise) by the vectorising 2²³ trick (ties to even).
    fn quantise_fast(v: f32) -> Self;
    /// An 8-bit value (texture, sentinel, constant) in this depth: `v·SCALE`.
    fn from_u8(v: u8) -> Self;
    fn to_u32(self) -> u32;
}

impl Sample for u8 {
    const BITS: u8 = 8;
    const CENTRE: f32 = 127.5;
    const SCALE: f32 = 1.0;
    #[inline(always)]
    fn quantise(v: f32) -> Self {
        quantise(v)
    }
    #[inline(always)]
    fn quantise_fast(v: f32) -> Self {
        quantise_fast(v)
    }
    #[inline(always)]
    fn from_u8(v: u8) -> Self {
        v
    }
    #[inline(always)]
    fn to_u32(self) -> u32 {
        self as u32
    }
}

impl Sample for u16 {
    const BITS: u8 = 10;
    const CENTRE: f32 = 511.5;
    const SCALE: f32 = 4.0;
    #[inline(always)]
    fn quantise(v: f32) -> Self {
        quantise10(v)
    }
    #[inline(always)]
    fn quantise_fast(v: f32) -> Self {
        quantise10_fast(v)
    }
    #[inline(always)]
    fn from_u8(v: u8) -> Self {
        4 * v as u16
    }
    #[inline(always)]
    fn to_u32(self) -> u32 {
        self as u32
    }
}

/// Quantise `sin` or `cos` to 10 bits: `round(511.5 + 511.5·v)`.
#[inline(always)]
pub fn quantise10(v: f32) -> u16 {
    (511.5 + 511.5 * v).round().clamp(0.0, 1023.0) as u16
}

/// [`quantise10`] in the vectorising form of [`quantise_fast`] (ties to even, NaN gives 0).
#[inline(always)]
#[allow(clippy::manual_clamp)] // clamp keeps NaN; max/min turns it into 0, as documented
pub fn quantise10_fast(v: f32) -> u16 {
    let x = (511.5 + 511.5 * v).max(0.0).min(1023.0);
    (x + 8_388_608.0).to_bits() as u16
}

/// The texture given to the encoder.
#[derive(Clone, Copy, Debug)]
pub enum Texture<'a> {
    /// Interleaved RGB8 (e.g. [`Frame3d::texture`](fringecast_geometry::Frame3d)). Grey mode
    /// stores its BT.601 luma `(77R + 150G + 29B + 128) >> 8` (exact for R = G = B); Bayer
    /// mode stores the channel the colour filter has at each pixel, which for a
    /// Malvar–He–Cutler-demosaiced texture is the raw value itself.
    Rgb(&'a [u8]),
    /// One 8-bit sample per pixel, stored as is (grey level, or raw Bayer value).
    Plane(&'a [u8]),
    /// One `f32` sample per pixel in DN (e.g. the mean of the fringe images), rounded and
    /// clamped to 0–255.
    PlaneF32(&'a [f32]),
}

impl Texture<'_> {
    pub(crate) fn check(&self, n: usize) -> Result<(), CodecError> {
        let (what, expected, actual) = match self {
            Texture::Rgb(t) => ("RGB texture length", 3 * n, t.len()),
            Texture::Plane(t) => ("texture plane length", n, t.len()),
            Texture::PlaneF32(t) => ("texture plane length", n, t.len()),
        };
        crate::error::check_len(what, expected, actual)
    }

    #[inline(always)]
    fn value(&self, mode: TextureMode, i: usize, x: usize, y: usize) -> u8 {
        match *self {
            Texture::Rgb(t) => match mode {
                TextureMode::Grey => {
                    let (r, g, b) = (t[3 * i] as u32, t[3 * i + 1] as u32, t[3 * i + 2] as u32);
                    ((77 * r + 150 * g + 29 * b + 128) >> 8) as u8
                }
                TextureMode::Bayer { cfa } => t[3 * i + cfa.channel_at(x, y)],
            },
            Texture::Plane(t) => t[i],
            // NaN → 0 by the saturating cast
            Texture::PlaneF32(t) => t[i].round().clamp(0.0, 255.0) as u8,
        }
    }
}

/// Quantise `sin` or `cos` to 8 bits: `round(127.5 + 127.5·v)`.
#[inline(always)]
pub fn quantise(v: f32) -> u8 {
    (127.5 + 127.5 * v).round().clamp(0.0, 255.0) as u8
}

/// [`quantise`] in a form that vectorises (float → int casts saturate lane by lane, which
/// compilers leave scalar): clamp, then round to nearest by adding 2²³ (the low mantissa bits
/// then hold the integer). Equal to [`quantise`] except at exact ties `k + ½`, which round to
/// even instead of away from zero (at most 1 DN apart). NaN gives 0, as the cast does.
#[inline(always)]
#[allow(clippy::manual_clamp)] // clamp keeps NaN; max/min turns it into 0, as documented
pub fn quantise_fast(v: f32) -> u8 {
    let x = (127.5 + 127.5 * v).max(0.0).min(255.0);
    (x + 8_388_608.0).to_bits() as u8
}

/// The per-pixel constants of the encoder.
#[derive(Clone, Copy, Debug)]
pub struct EncodeKernel<'a> {
    pub geometry: &'a LayoutGeometry,
    /// `1/s`.
    pub inv_scale: f32,
    /// The decoder's reference `Φ̃ref` per camera pixel (encoded-phase units, margin applied).
    pub reference: &'a [f32],
    pub direction: Direction,
    /// Mark pixels whose encoded phase lies within `guard` rad of the edges of the decodable
    /// range (or outside it) as invalid instead of encoding them.
    pub drop_out_of_range: bool,
    pub guard: f32,
    pub sentinel: u8,
    pub texture_mode: TextureMode,
    /// `k` of the fine pair (used only by layouts with one).
    pub fine_factor: f32,
}

impl EncodeKernel<'_> {
    /// `+1` where the encoded phase increases away from the reference, `−1` where it decreases.
    #[inline(always)]
    fn sign(&self) -> f32 {
        match self.direction {
            Direction::Increasing => 1.0,
            Direction::Decreasing => -1.0,
        }
    }
}

/// Counters of one encoded frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct EncodeStats {
    /// Pixels encoded as valid.
    pub valid: usize,
    /// Pixels with a finite phase outside the decodable range (written as invalid when
    /// `drop_out_of_range`, else encoded anyway and counted here).
    pub out_of_range: usize,
}

impl std::ops::Add for EncodeStats {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self {
            valid: self.valid + o.valid,
            out_of_range: self.out_of_range + o.out_of_range,
        }
    }
}

/// Scalar oracle: encode camera rows `y0 .. y0 + out.len()/row_bytes` into `out` (those rows of
/// the encoded image). `phase` and `texture` cover the whole camera image.
pub fn encode_rows<S: Sample>(
    k: &EncodeKernel<'_>,
    phase: &[f32],
    texture: Texture<'_>,
    y0: usize,
    out: &mut [S],
) -> EncodeStats {
    let g = k.geometry;
    let w = g.width;
    let rows = out.len() / g.row_bytes();
    let sign = k.sign();
    let hi = TWO_PI - k.guard;
    let sentinel = S::from_u8(k.sentinel);
    let mut st = EncodeStats::default();
    for r in 0..rows {
        let y = y0 + r;
        for x in 0..w {
            let i = y * w + x;
            let phi = phase[i];
            let (s, c) = if phi.is_finite() {
                let t = phi * k.inv_scale;
                let d = (t - k.reference[i]) * sign;
                let inside = d >= k.guard && d <= hi;
                if !inside {
                    st.out_of_range += 1;
                }
                if inside || !k.drop_out_of_range {
                    st.valid += 1;
                    let (sn, cs) = t.sin_cos();
                    if let Some((fs, fc)) = g.fine {
                        let (sn, cs) = (t * k.fine_factor).sin_cos();
                        out[fs.at(x, r)] = S::quantise(sn);
                        out[fc.at(x, r)] = S::quantise(cs);
                    }
                    (S::quantise(sn), S::quantise(cs))
                } else {
                    (sentinel, sentinel)
                }
            } else {
                (sentinel, sentinel)
            };
            out[g.sin.at(x, r)] = s;
            out[g.cos.at(x, r)] = c;
            if let (Some((fs, fc)), true) = (g.fine, s == sentinel && c == sentinel) {
                out[fs.at(x, r)] = sentinel;
                out[fc.at(x, r)] = sentinel;
            }
            let tv = S::from_u8(texture.value(k.texture_mode, i, x, y));
            for v in &g.texture {
                out[v.at(x, r)] = tv;
            }
            for (v, c) in &g.constant {
                out[v.at(x, r)] = S::from_u8(*c);
            }
        }
        repeat_padding(g, r, out);
    }
    st
}

/// Padding columns (`width .. tile_width`) of encoded row `r` repeat the last column of their
/// tile.
fn repeat_padding<S: Sample>(g: &LayoutGeometry, r: usize, out: &mut [S]) {
    let w = g.width;
    let fine = g.fine.map(|(a, b)| [a, b]);
    for x in w..g.tile_width {
        for v in [g.sin, g.cos]
            .iter()
            .chain(fine.iter().flatten())
            .chain(&g.texture)
            .chain(g.constant.iter().map(|(v, _)| v))
        {
            out[v.at(x, r)] = out[v.at(w - 1, r)];
        }
    }
}

/// Pixels per chunk of [`encode_rows_fast`]'s row buffers (on the stack).
const CHUNK: usize = 64;

/// A compiled form of the fast encoder: the same loops, compiled for one instruction set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeIsa {
    /// AVX-512F/BW + AVX2 + FMA (sixteen lanes).
    Avx512,
    /// AVX2 + FMA (eight lanes).
    Avx2,
    /// The target's baseline.
    Portable,
}

impl EncodeIsa {
    /// True when this CPU can run it.
    pub fn supported(self) -> bool {
        match self {
            EncodeIsa::Portable => true,
            #[cfg(target_arch = "x86_64")]
            EncodeIsa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            EncodeIsa::Avx512 => {
                EncodeIsa::Avx2.supported()
                    && std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// The fastest form this CPU supports (what [`encode_rows_fast`] runs).
    pub fn best() -> Self {
        [EncodeIsa::Avx512, EncodeIsa::Avx2]
            .into_iter()
            .find(|i| i.supported())
            .unwrap_or(EncodeIsa::Portable)
    }
}

/// The fast twin of [`encode_rows`] (same arguments and result up to 1 DN at rounding
/// boundaries, see the module docs): per chunk of a row, the phase → sin/cos → 8-bit math in
/// branch-free loops over stack buffers (compiled for AVX-512 or AVX2 + FMA when the CPU has
/// them), then the layout's stores.
pub fn encode_rows_fast<S: Sample>(
    k: &EncodeKernel<'_>,
    phase: &[f32],
    texture: Texture<'_>,
    y0: usize,
    out: &mut [S],
) -> EncodeStats {
    // (`best` is always supported)
    encode_rows_isa(EncodeIsa::best(), k, phase, texture, y0, out).unwrap_or_default()
}

/// [`encode_rows_fast`] compiled for `isa`; `None` when this CPU cannot run it (the tests
/// compare every supported form with the oracle).
pub fn encode_rows_isa<S: Sample>(
    isa: EncodeIsa,
    k: &EncodeKernel<'_>,
    phase: &[f32],
    texture: Texture<'_>,
    y0: usize,
    out: &mut [S],
) -> Option<EncodeStats> {
    if !isa.supported() {
        return None;
    }
    #[cfg(target_arch = "x86_64")]
    {
        match isa {
            #[allow(unsafe_code)]
            EncodeIsa::Avx512 => {
                // SAFETY: the CPU supports AVX-512F/BW, AVX2 and FMA (`supported`, checked
                // above); the function is otherwise safe code.
                return Some(unsafe { encode_rows_avx512(k, phase, texture, y0, out) });
            }
            #[allow(unsafe_code)]
            EncodeIsa::Avx2 => {
                // SAFETY: the CPU supports AVX2 and FMA (checked above); otherwise safe code.
                return Some(unsafe { encode_rows_avx2(k, phase, texture, y0, out) });
            }
            EncodeIsa::Portable => {}
        }
    }
    Some(encode_rows_portable(k, phase, texture, y0, out))
}

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[target_feature(enable = "avx2,fma")]
unsafe fn encode_rows_avx2<S: Sample>(
    k: &EncodeKernel<'_>,
    phase: &[f32],
    texture: Texture<'_>,
    y0: usize,
    out: &mut [S],
) -> EncodeStats {
    encode_rows_portable(k, phase, texture, y0, out)
}

/// The same loops compiled for sixteen lanes.
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
#[target_feature(enable = "avx512f,avx512bw,avx2,fma")]
unsafe fn encode_rows_avx512<S: Sample>(
    k: &EncodeKernel<'_>,
    phase: &[f32],
    texture: Texture<'_>,
    y0: usize,
    out: &mut [S],
) -> EncodeStats {
    encode_rows_portable(k, phase, texture, y0, out)
}

#[inline(always)]
fn encode_rows_portable<S: Sample>(
    k: &EncodeKernel<'_>,
    phase: &[f32],
    texture: Texture<'_>,
    y0: usize,
    out: &mut [S],
) -> EncodeStats {
    let g = k.geometry;
    let w = g.width;
    let rows = out.len() / g.row_bytes();
    let sign = k.sign();
    let hi = TWO_PI - k.guard;
    let sentinel = S::from_u8(k.sentinel);
    let mut st = EncodeStats::default();
    let (mut qs, mut qc, mut qfs, mut qfc, mut tv8, mut tv) = (
        [S::default(); CHUNK],
        [S::default(); CHUNK],
        [S::default(); CHUNK],
        [S::default(); CHUNK],
        [0u8; CHUNK],
        [S::default(); CHUNK],
    );
    for r in 0..rows {
        let y = y0 + r;
        for x0 in (0..w).step_by(CHUNK) {
            let n = CHUNK.min(w - x0);
            let i0 = y * w + x0;
            let ph = &phase[i0..i0 + n];
            let rf = &k.reference[i0..i0 + n];
            let (mut valid, mut oor) = (0u32, 0u32);
            for j in 0..n {
                let phi = ph[j];
                let finite = phi.is_finite();
                let t = phi * k.inv_scale;
                let d = (t - rf[j]) * sign;
                let inside = d >= k.guard && d <= hi;
                let keep = finite && (inside || !k.drop_out_of_range);
                oor += (finite && !inside) as u32;
                valid += keep as u32;
                let (sn, cs) = sin_cos_fast(t);
                qs[j] = if keep { S::quantise_fast(sn) } else { sentinel };
                qc[j] = if keep { S::quantise_fast(cs) } else { sentinel };
            }
            st.valid += valid as usize;
            st.out_of_range += oor as usize;
            if g.fine.is_some() {
                for j in 0..n {
                    let (sn, cs) = sin_cos_fast(ph[j] * k.inv_scale * k.fine_factor);
                    let invalid = qs[j] == sentinel && qc[j] == sentinel;
                    qfs[j] = if invalid {
                        sentinel
                    } else {
                        S::quantise_fast(sn)
                    };
                    qfc[j] = if invalid {
                        sentinel
                    } else {
                        S::quantise_fast(cs)
                    };
                }
            }
            // the texture: one match per chunk, plain loops inside
            match (texture, k.texture_mode) {
                (Texture::Plane(t), _) => tv8[..n].copy_from_slice(&t[i0..i0 + n]),
                (Texture::Rgb(t), TextureMode::Grey) => {
                    let rgb = &t[3 * i0..3 * (i0 + n)];
                    for (v, p) in tv8[..n].iter_mut().zip(rgb.chunks_exact(3)) {
                        let (r, g, b) = (p[0] as u32, p[1] as u32, p[2] as u32);
                        *v = ((77 * r + 150 * g + 29 * b + 128) >> 8) as u8;
                    }
                }
                (Texture::PlaneF32(t), _) => {
                    #[allow(clippy::manual_clamp)] // NaN → 0: clamp would keep NaN
                    for (v, &f) in tv8[..n].iter_mut().zip(&t[i0..i0 + n]) {
                        // (the 2²³ rounding of `quantise_fast`; NaN → 0 as the cast does)
                        *v = (f.max(0.0).min(255.0) + 8_388_608.0).to_bits() as u8;
                    }
                }
                _ => {
                    for (j, v) in tv8[..n].iter_mut().enumerate() {
                        *v = texture.value(k.texture_mode, i0 + j, x0 + j, y);
                    }
                }
            }
            for (d, &v) in tv[..n].iter_mut().zip(&tv8[..n]) {
                *d = S::from_u8(v);
            }
            // the layout's stores: tiles are contiguous runs, interleaved views strided loops
            let mut put = |v: &View, src: &[S]| {
                let start = r * v.row + v.offset + x0 * v.step;
                if v.step == 1 {
                    out[start..start + n].copy_from_slice(&src[..n]);
                } else {
                    for (d, &b) in out[start..].iter_mut().step_by(v.step).zip(&src[..n]) {
                        *d = b;
                    }
                }
            };
            put(&g.sin, &qs);
            put(&g.cos, &qc);
            if let Some((fs, fc)) = &g.fine {
                put(fs, &qfs);
                put(fc, &qfc);
            }
            for v in &g.texture {
                put(v, &tv);
            }
            for (v, c) in &g.constant {
                let start = r * v.row + v.offset + x0 * v.step;
                let c = S::from_u8(*c);
                for d in out[start..].iter_mut().step_by(v.step).take(n) {
                    *d = c;
                }
            }
        }
        repeat_padding(g, r, out);
    }
    st
}

/// [`encode_rows_fast`] over the whole image in parallel row strips. `out` must hold
/// [`LayoutGeometry::image_bytes`].
pub fn encode_image<S: Sample>(
    k: &EncodeKernel<'_>,
    phase: &[f32],
    texture: Texture<'_>,
    out: &mut [S],
) -> EncodeStats {
    let rb = k.geometry.row_bytes();
    out.par_chunks_mut(rb * STRIP_ROWS)
        .enumerate()
        .map(|(j, o)| encode_rows_fast(k, phase, texture, j * STRIP_ROWS, o))
        .reduce(EncodeStats::default, |a, b| a + b)
}

/// The per-pixel constants of the decoder.
#[derive(Clone, Copy, Debug)]
pub struct DecodeKernel<'a> {
    pub geometry: &'a LayoutGeometry,
    pub reference: &'a [f32],
    pub direction: Direction,
    /// Squared minimum sin/cos radius (8-bit DN²; the kernels scale it by
    /// [`Sample::SCALE`]² for deeper samples).
    pub min_radius_sq: f32,
}

/// Scalar oracle: decode camera rows `y0 .. y0 + phase.len()/width` of `image` (the whole
/// encoded image) into the encoded-phase units `Φ̃ = Φ/s` (NaN where invalid), the wrapped
/// fine phase `k·Φ/s` (layouts with a fine pair; NaN otherwise) and the texture sample (DN).
/// Returns the number of valid pixels.
pub fn decode_rows<S: Sample>(
    k: &DecodeKernel<'_>,
    image: &[S],
    y0: usize,
    phase: &mut [f32],
    fine: &mut [f32],
    texture: &mut [f32],
) -> usize {
    let g = k.geometry;
    let w = g.width;
    let rows = phase.len() / w;
    let base = y0 * g.row_bytes();
    let img = &image[base..];
    let inv_tex = 1.0 / (g.texture.len() as f32 * S::SCALE);
    let min_radius_sq = k.min_radius_sq * (S::SCALE * S::SCALE);
    let mut valid = 0;
    for r in 0..rows {
        let y = y0 + r;
        for x in 0..w {
            let i = y * w + x;
            let a = img[g.sin.at(x, r)].to_u32() as f32 - S::CENTRE;
            let b = img[g.cos.at(x, r)].to_u32() as f32 - S::CENTRE;
            let o = r * w + x;
            let mut ok = a * a + b * b >= min_radius_sq;
            fine[o] = f32::NAN;
            if let Some((fs, fc)) = g.fine {
                let fa = img[fs.at(x, r)].to_u32() as f32 - S::CENTRE;
                let fb = img[fc.at(x, r)].to_u32() as f32 - S::CENTRE;
                ok &= fa * fa + fb * fb >= min_radius_sq;
                if ok {
                    fine[o] = fa.atan2(fb);
                }
            }
            phase[o] = if ok {
                valid += 1;
                constrain(a.atan2(b), k.reference[i], k.direction)
            } else {
                f32::NAN
            };
            let mut t = 0u32;
            for v in &g.texture {
                t += img[v.at(x, r)].to_u32();
            }
            texture[o] = t as f32 * inv_tex;
        }
    }
    valid
}

/// [`decode_rows`] over the whole image in parallel row strips.
pub fn decode_image<S: Sample>(
    k: &DecodeKernel<'_>,
    image: &[S],
    phase: &mut [f32],
    fine: &mut [f32],
    texture: &mut [f32],
) -> usize {
    let w = k.geometry.width;
    phase
        .par_chunks_mut(w * STRIP_ROWS)
        .zip(fine.par_chunks_mut(w * STRIP_ROWS))
        .zip(texture.par_chunks_mut(w * STRIP_ROWS))
        .enumerate()
        .map(|(j, ((p, f), t))| decode_rows(k, image, j * STRIP_ROWS, p, f, t))
        .sum()
}

/// Scalar: absolute phase `Φ` from the (jump-fixed) coarse encoded phase `Φ̃` and, for layouts
/// with a fine pair, the wrapped fine phase `φ_f`:
/// `Φ = (s/k)·(φ_f + 2π·round((k·Φ̃ − φ_f)/2π))`; without one `Φ = s·Φ̃`.
pub fn combine(
    coarse: &[f32],
    fine: Option<&[f32]>,
    scale: f32,
    fine_factor: f32,
    out: &mut [f32],
) {
    match fine {
        None => {
            for (o, &c) in out.iter_mut().zip(coarse) {
                *o = c * scale;
            }
        }
        Some(f) => {
            let s_f = scale / fine_factor;
            for ((o, &c), &pf) in out.iter_mut().zip(coarse).zip(f) {
                let kf = ((c * fine_factor - pf) * (1.0 / TWO_PI)).round();
                *o = s_f * (pf + TWO_PI * kf);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantise_fast_equals_quantise_except_at_ties() {
        let mut ties = 0;
        for i in -2_100_000..=2_100_000 {
            let v = i as f32 * 5e-7;
            let (a, b) = (quantise(v), quantise_fast(v));
            let x = 127.5 + 127.5 * v;
            if x.fract() == 0.5 {
                ties += 1;
                assert!((a as i32 - b as i32).abs() <= 1, "{v}: {a} vs {b}");
            } else {
                assert_eq!(a, b, "{v} (x = {x})");
            }
        }
        assert!(ties < 100, "{ties} ties");
        for v in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -3.0, 3.0] {
            assert_eq!(quantise(v), quantise_fast(v), "{v}");
        }
    }
}
