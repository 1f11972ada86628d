//! The fused fast path of the sensing pipeline for two three-step groups (the paper's six
//! images): one pass per row strip computes both wrapped phases (branch-free `atan2`),
//! the mask, the absolute phase and the texture into strip-local buffers, then the mask
//! erosion, the jump fix and XYZ, with a halo of `erode + 1` rows so that strips are
//! independent. Strip scratch is allocated once with the plan.
//!
//! It gives the same result as the scalar oracle ([`crate::pipeline`] with
//! `SensorConfig::fast = false`) up to the fast `atan2` error (≤ 4·10⁻⁷ rad) and float
//! reassociation; the tests compare them pixel by pixel.
//!
//! Triangulation needs only the pixel's undistorted ray `(d_x, d_y)`: the coefficients of
//! `z = (n0 + n1 c') / (D0 + D1 c')` are global constants except `D0, D1`, which are affine in
//! `(d_x, d_y)` (`r = R·(d_x, d_y, 1)`), so the per-pixel maps are two floats plus the Φmin
//! reference. Used only when the projector has no lens distortion.

#![allow(unsafe_code)]

use std::f32::consts::PI;

use rayon::prelude::*;

use fringecast_core::{mat3_mul_vec, Calibration, FringeAxis, PhaseShiftGroup};
use fringecast_phase::fastmath::atan2_fast;
use fringecast_phase::unwrap::Direction;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

const TWO_PI: f32 = 2.0 * PI;
const INV_TWO_PI: f32 = 1.0 / (2.0 * PI);
const SQRT3: f32 = 1.732_050_8;
const STRIP: usize = 60;

/// `n` chunks of `len` of an optional slice, or `n` times `None`.
fn optional_chunks<T: Send>(
    o: Option<&mut [T]>,
    len: usize,
    n: usize,
) -> impl IndexedParallelIterator<Item = Option<&mut [T]>> {
    match o {
        Some(m) => rayon::iter::Either::Left(m.par_chunks_mut(len).map(Some)),
        None => rayon::iter::Either::Right(rayon::iter::repeat_n((), n).map(|_| None)),
    }
}

/// Per-strip scratch: `rows` halo-extended rows of absolute phase, mask and mean intensity.
#[derive(Debug)]
struct StripScratch {
    raw: Vec<f32>,
    /// 1 where the pixel passes the thresholds (then eroded)
    mask: Vec<u8>,
    /// 1 where the low-frequency phase is near the depth-range limits
    near: Vec<u8>,
    tmp: Vec<u8>,
    mean: Vec<f32>,
    /// per-row flags of the jump-fix shortcut
    far: Vec<u8>,
}

/// Per-frame counts from the fast path.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct FastCounts {
    pub valid: usize,
    pub near_limit: usize,
    pub jump_fixed: usize,
}

/// Thresholds of the fast path (squared forms of the oracle's tests).
#[derive(Clone, Copy, Debug)]
pub(crate) struct FastThresholds {
    pub min_amplitude: f32,
    pub min_modulation: f32,
    pub saturation: f32,
    pub erode: usize,
    pub jump_fix: bool,
    pub limit_margin: f32,
    /// Use the AVX2 + FMA kernels when the CPU has them.
    pub simd: bool,
    /// With `simd`, also the AVX-512F first pass when the CPU has it.
    pub avx512: bool,
}

/// The precomputed plan of the fast path.
#[derive(Debug)]
pub(crate) struct FastPlan {
    w: usize,
    h: usize,
    /// image indices (I1, I2, I3) of the high and low groups, and their total phase offsets
    hi: [usize; 3],
    lo: [usize; 3],
    off_h: f32,
    off_l: f32,
    ratio: f32,
    increasing: bool,
    scale: f32,
    c_ref: f32,
    n0: f32,
    n1: f32,
    a: [f32; 3],
    b: [f32; 3],
    dx: Vec<f32>,
    dy: Vec<f32>,
    reference: Vec<f32>,
    t: FastThresholds,
    /// The AVX2 + FMA kernels are used (asked for and supported by the CPU).
    avx2: bool,
    /// The AVX-512F first pass is used (with `avx2`).
    avx512: bool,
    strips: Vec<StripScratch>,
}

/// True when a group can use the fast path (three steps).
pub(crate) fn eligible(g: &PhaseShiftGroup) -> bool {
    g.steps == 3
}

impl FastPlan {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        calib: &Calibration,
        axis: FringeAxis,
        rays: (&[f32], &[f32]),
        reference: &[f32],
        direction: Direction,
        high: (usize, &PhaseShiftGroup),
        low: (usize, &PhaseShiftGroup),
        t: FastThresholds,
    ) -> Self {
        let (w, h) = (calib.camera.width, calib.camera.height);
        let p = &calib.projector;
        let r = &calib.extrinsics.rotation;
        let tr = calib.extrinsics.translation;
        let (f, c0, ra, ta) = match axis {
            FringeAxis::X => (p.fx, p.cx, 0usize, tr[0]),
            FringeAxis::Y => (p.fy, p.cy, 1usize, tr[1]),
        };
        let c_ref = axis.extent(p.width, p.height) as f64 / 2.0;
        // d0 = −(c0 r_z + f r_a), d1 = r_z, with r = R (dx, dy, 1); relative to c_ref:
        // D0 = d0 + d1 c_ref, D1 = d1.
        let col = |j: usize| {
            mat3_mul_vec(
                r,
                &[
                    (j == 0) as u8 as f64,
                    (j == 1) as u8 as f64,
                    (j == 2) as u8 as f64,
                ],
            )
        };
        let (e0, e1, e2) = (col(0), col(1), col(2));
        let d0 = |e: [f64; 3]| -(c0 * e[2] + f * e[ra]);
        let a = [
            (d0(e2) + e2[2] * c_ref) as f32,
            (d0(e0) + e0[2] * c_ref) as f32,
            (d0(e1) + e1[2] * c_ref) as f32,
        ];
        let b = [e2[2] as f32, e0[2] as f32, e1[2] as f32];
        let n0 = f * ta + c0 * tr[2];
        let n1 = -tr[2];
        let halo = t.erode + 1;
        let rows = STRIP + 2 * halo;
        let nstrips = h.div_ceil(STRIP);
        let strips = (0..nstrips)
            .map(|_| StripScratch {
                raw: vec![0.0; rows * w],
                mask: vec![0; rows * w],
                near: vec![0; rows * w],
                tmp: vec![0; rows * w],
                mean: vec![0.0; rows * w],
                far: vec![0; w],
            })
            .collect();
        let offset = |g: &PhaseShiftGroup| (g.phase_offset + g.shifts[1]) as f32;
        Self {
            w,
            h,
            hi: [high.0, high.0 + 1, high.0 + 2],
            lo: [low.0, low.0 + 1, low.0 + 2],
            off_h: offset(high.1),
            off_l: offset(low.1),
            ratio: (low.1.period / high.1.period) as f32,
            increasing: direction == Direction::Increasing,
            scale: (high.1.period / (2.0 * std::f64::consts::PI)) as f32,
            c_ref: c_ref as f32,
            n0: (n0 + n1 * c_ref) as f32,
            n1: n1 as f32,
            a,
            b,
            dx: rays.0.to_vec(),
            dy: rays.1.to_vec(),
            reference: reference.to_vec(),
            avx2: t.simd && has_avx2_fma(),
            avx512: t.simd && t.avx512 && has_avx2_fma() && has_avx512(),
            t,
            strips,
        }
    }

    /// Run the fast path. `mean_out` receives the mean intensity for demosaicing when `Some`;
    /// otherwise the texture is written as grey. `mask_out`, when `Some`, receives per pixel
    /// whether it has a 3D point (z finite), written per strip while its XYZ is in cache.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn run(
        &mut self,
        images: &[&[u8]],
        phase: &mut [f32],
        xyz: &mut [f32],
        texture: &mut [u8],
        mean_out: Option<&mut [f32]>,
        mask_out: Option<&mut [bool]>,
        tex_scale: f32,
    ) -> FastCounts {
        let w = self.w;
        let mut strips = std::mem::take(&mut self.strips);
        let plan = &*self;
        type Item<'a> = (
            usize,
            (
                (
                    (
                        ((&'a mut [f32], &'a mut [f32]), &'a mut [u8]),
                        &'a mut StripScratch,
                    ),
                    Option<&'a mut [f32]>,
                ),
                Option<&'a mut [bool]>,
            ),
        );
        let work = |(j, (((((ph, xy), tex), scratch), mean), mask)): Item<'_>| {
            let c = plan.strip(
                j * STRIP,
                images,
                scratch,
                ph,
                &mut *xy,
                tex,
                mean,
                tex_scale,
            );
            if let Some(m) = mask {
                crate::pipeline::fill_mask(xy, m);
            }
            c
        };
        let sum = |a: FastCounts, b: FastCounts| FastCounts {
            valid: a.valid + b.valid,
            near_limit: a.near_limit + b.near_limit,
            jump_fixed: a.jump_fixed + b.jump_fixed,
        };
        let n = plan.h.div_ceil(STRIP);
        // (optional chunks as `Either`, not a per-frame Vec of them: nothing is allocated)
        let counts = phase
            .par_chunks_mut(STRIP * w)
            .zip(xyz.par_chunks_mut(3 * STRIP * w))
            .zip(texture.par_chunks_mut(3 * STRIP * w))
            .zip(strips.par_iter_mut())
            .zip(optional_chunks(mean_out, STRIP * w, n))
            .zip(optional_chunks(mask_out, STRIP * w, n))
            .enumerate()
            .map(work)
            .reduce(FastCounts::default, sum);
        self.strips = strips;
        counts
    }

    /// One strip (see `strip_impl`), its plain loops (erosion, masking, counts, copies)
    /// compiled for AVX2 when the kernels are.
    #[allow(clippy::too_many_arguments)]
    fn strip(
        &self,
        y0: usize,
        images: &[&[u8]],
        s: &mut StripScratch,
        phase: &mut [f32],
        xyz: &mut [f32],
        texture: &mut [u8],
        mean_out: Option<&mut [f32]>,
        tex_scale: f32,
    ) -> FastCounts {
        #[cfg(target_arch = "x86_64")]
        {
            if self.avx2 {
                // SAFETY: `avx2` is set only when the CPU supports AVX2 and FMA.
                return unsafe {
                    self.strip_avx2(y0, images, s, phase, xyz, texture, mean_out, tex_scale)
                };
            }
        }
        self.strip_impl(y0, images, s, phase, xyz, texture, mean_out, tex_scale)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn strip_avx2(
        &self,
        y0: usize,
        images: &[&[u8]],
        s: &mut StripScratch,
        phase: &mut [f32],
        xyz: &mut [f32],
        texture: &mut [u8],
        mean_out: Option<&mut [f32]>,
        tex_scale: f32,
    ) -> FastCounts {
        self.strip_impl(y0, images, s, phase, xyz, texture, mean_out, tex_scale)
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn strip_impl(
        &self,
        y0: usize,
        images: &[&[u8]],
        s: &mut StripScratch,
        phase: &mut [f32],
        xyz: &mut [f32],
        texture: &mut [u8],
        mean_out: Option<&mut [f32]>,
        tex_scale: f32,
    ) -> FastCounts {
        let (w, h) = (self.w, self.h);
        let y1 = y0 + phase.len() / w;
        let halo = self.t.erode + 1;
        let ya = y0.saturating_sub(halo);
        let yb = (y1 + halo).min(h);
        // A: wrapped phases, mask, absolute phase, mean — rows [ya, yb)
        for y in ya..yb {
            let o = (y - ya) * w;
            self.row_a(
                images,
                y * w,
                RowA {
                    raw: &mut s.raw[o..o + w],
                    mask: &mut s.mask[o..o + w],
                    near: &mut s.near[o..o + w],
                    mean: &mut s.mean[o..o + w],
                },
            );
        }
        // B: erosion (clipped at the buffer; the rows that are used are exact)
        let rows = yb - ya;
        for _ in 0..self.t.erode {
            erode(&mut s.mask[..rows * w], w, rows, &mut s.tmp[..rows * w]);
        }
        // C: apply the mask to rows [y0−1, y1+1) ∩ image
        let (yc0, yc1) = (y0.saturating_sub(1), (y1 + 1).min(h));
        let range = (yc0 - ya) * w..(yc1 - ya) * w;
        for (r, &m) in s.raw[range.clone()].iter_mut().zip(&s.mask[range]) {
            *r = if m != 0 { *r } else { f32::NAN };
        }
        // D: jump fix + XYZ + texture for rows [y0, y1)
        let mut c = FastCounts::default();
        for y in y0..y1 {
            let lo = (y - ya) * w;
            let out = (y - y0) * w;
            let (m, nr) = (&s.mask[lo..lo + w], &s.near[lo..lo + w]);
            // (u32 sums vectorise; a row has far fewer than 2³² pixels)
            c.valid += m.iter().map(|&v| v as u32).sum::<u32>() as usize;
            c.near_limit += m.iter().zip(nr).map(|(&a, &b)| (a & b) as u32).sum::<u32>() as usize;
            c.jump_fixed += self.row_d(&s.raw, ya, y, &mut phase[out..out + w], &mut s.far);
            self.row_xyz_tex(
                y * w,
                &phase[out..out + w],
                &s.mean[lo..lo + w],
                tex_scale,
                &mut xyz[3 * out..3 * out + 3 * w],
                &mut texture[3 * out..3 * out + 3 * w],
            );
        }
        if let Some(mo) = mean_out {
            let n = (y1 - y0) * w;
            mo[..n].copy_from_slice(&s.mean[(y0 - ya) * w..(y0 - ya) * w + n]);
        }
        c
    }

    fn row_a(&self, images: &[&[u8]], g: usize, out: RowA<'_>) {
        #[cfg(target_arch = "x86_64")]
        {
            if self.avx512 {
                // SAFETY: `avx512` is set only when the CPU supports AVX-512F, AVX2 and FMA.
                unsafe { avx512::row_a(self, images, g, out) };
                return;
            }
            if self.avx2 {
                // SAFETY: `avx2` is set only when the CPU supports AVX2 and FMA.
                unsafe { avx2::row_a(self, images, g, out) };
                return;
            }
        }
        self.row_a_generic(images, g, out);
    }

    #[inline(always)]
    fn row_a_generic(&self, images: &[&[u8]], g: usize, out: RowA<'_>) {
        let RowA {
            raw,
            mask,
            near,
            mean,
        } = out;
        let w = raw.len();
        let sl = |k: usize| &images[k][g..g + w];
        let (h1, h2, h3) = (sl(self.hi[0]), sl(self.hi[1]), sl(self.hi[2]));
        let (l1, l2, l3) = (sl(self.lo[0]), sl(self.lo[1]), sl(self.lo[2]));
        let reference = &self.reference[g..g + w];
        let (mask, near, mean) = (&mut mask[..w], &mut near[..w], &mut mean[..w]);
        let amp2 = 9.0 * self.t.min_amplitude * self.t.min_amplitude;
        let gam2 = self.t.min_modulation * self.t.min_modulation;
        let sat = self.t.saturation;
        let (lo_m, hi_m) = (self.t.limit_margin, 1.0 - self.t.limit_margin);
        for i in 0..w {
            let (a1, a2, a3) = (h1[i] as f32, h2[i] as f32, h3[i] as f32);
            let (b1, b2, b3) = (l1[i] as f32, l2[i] as f32, l3[i] as f32);
            let nh = SQRT3 * (a1 - a3);
            let dh = 2.0 * a2 - a1 - a3;
            let sh = a1 + a2 + a3;
            let nl = SQRT3 * (b1 - b3);
            let dl = 2.0 * b2 - b1 - b3;
            let sl = b1 + b2 + b3;
            let rh = nh * nh + dh * dh;
            let rl = nl * nl + dl * dl;
            let mx = a1.max(a2).max(a3).max(b1).max(b2).max(b3);
            let ok = rh >= amp2
                && rl >= amp2
                && rh >= gam2 * sh * sh
                && rl >= gam2 * sl * sl
                && mx < sat;
            let phi_h = atan2_fast(nh, dh) - self.off_h;
            let phi_l = atan2_fast(nl, dl) - self.off_l;
            let r = reference[i];
            let k = (r - phi_l) * INV_TWO_PI;
            let k = if self.increasing { k.ceil() } else { k.floor() };
            let abs_l = phi_l + TWO_PI * k;
            let frac = ((abs_l - r) * INV_TWO_PI).abs();
            let is_near = frac < lo_m || frac > hi_m;
            let kh = ((abs_l * self.ratio - phi_h) * INV_TWO_PI).round_ties_even();
            let abs_h = phi_h + TWO_PI * kh;
            raw[i] = if ok { abs_h } else { f32::NAN };
            mask[i] = ok as u8;
            near[i] = is_near as u8;
            mean[i] = (sh + sl) * (1.0 / 6.0);
        }
    }

    fn far_flags(&self, up: &[f32], cur: &[f32], dn: &[f32], far: &mut [u8]) {
        #[cfg(target_arch = "x86_64")]
        {
            if self.avx512 {
                // SAFETY: `avx512` is set only when the CPU supports AVX-512F, AVX2 and FMA.
                unsafe { avx512::far_flags(up, cur, dn, far) };
                return;
            }
            if self.avx2 {
                // SAFETY: `avx2` is set only when the CPU supports AVX2 and FMA.
                unsafe { avx2::far_flags(up, cur, dn, far) };
                return;
            }
        }
        far_flags_generic(up, cur, dn, far);
    }

    /// Jump fix of image row `y` from the strip buffer (whose first row is image row `ya`).
    #[inline(always)]
    fn row_d(&self, raw: &[f32], ya: usize, y: usize, out: &mut [f32], far: &mut [u8]) -> usize {
        let (w, h) = (self.w, self.h);
        let row = |yy: usize| &raw[(yy - ya) * w..(yy - ya) * w + w];
        let cur = row(y);
        out.copy_from_slice(cur);
        if !self.t.jump_fix {
            return 0;
        }
        let up = if y > 0 { row(y - 1) } else { cur };
        let dn = if y + 1 < h { row(y + 1) } else { cur };
        // Exact shortcut: if every finite neighbour is within π of the pixel, so is the median,
        // and round((c − median)/2π) = 0. NaN compares false, so invalid neighbours never set
        // the flag; a row outside the image is replaced by the pixel's own row (never far).
        self.far_flags(up, cur, dn, far);
        let mut changed = 0;
        // eight flags at a time: most of a row is clear
        for (x0, f8) in far[..w].chunks(8).enumerate().map(|(j, f)| (8 * j, f)) {
            let clear = match <[u8; 8]>::try_from(f8) {
                Ok(b) => u64::from_ne_bytes(b) == 0,
                Err(_) => f8.iter().all(|&v| v == 0),
            };
            if clear {
                continue;
            }
            for x in x0..x0 + f8.len() {
                if far[x] == 0 || !cur[x].is_finite() {
                    continue;
                }
                let c = cur[x];
                let (xa, xb) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let mut vals = [0f32; 9];
                let mut n = 0;
                let rows: [Option<&[f32]>; 3] =
                    [(y > 0).then_some(up), Some(cur), (y + 1 < h).then_some(dn)];
                for r in rows.into_iter().flatten() {
                    for &v in &r[xa..=xb] {
                        if v.is_finite() {
                            vals[n] = v;
                            n += 1;
                        }
                    }
                }
                if n < 5 {
                    continue;
                }
                let v = &mut vals[..n];
                v.sort_unstable_by(|a, b| a.total_cmp(b));
                let med = v[(n - 1) / 2];
                let fixed = c - TWO_PI * ((c - med) * INV_TWO_PI).round();
                if fixed.to_bits() != c.to_bits() {
                    out[x] = fixed;
                    changed += 1;
                }
            }
        }
        changed
    }

    fn row_xyz_tex(
        &self,
        g: usize,
        phase: &[f32],
        mean: &[f32],
        tex_scale: f32,
        xyz: &mut [f32],
        tex: &mut [u8],
    ) {
        #[cfg(target_arch = "x86_64")]
        {
            if self.avx512 {
                // SAFETY: `avx512` is set only when the CPU supports AVX-512F, AVX2 and FMA.
                unsafe { avx512::row_xyz_tex(self, g, phase, mean, tex_scale, xyz, tex) };
                return;
            }
            if self.avx2 {
                // SAFETY: `avx2` is set only when the CPU supports AVX2 and FMA.
                unsafe { avx2::row_xyz_tex(self, g, phase, mean, tex_scale, xyz, tex) };
                return;
            }
        }
        self.row_xyz_tex_generic(g, phase, mean, tex_scale, xyz, tex);
    }

    #[inline(always)]
    fn row_xyz_tex_generic(
        &self,
        g: usize,
        phase: &[f32],
        mean: &[f32],
        tex_scale: f32,
        xyz: &mut [f32],
        tex: &mut [u8],
    ) {
        let w = phase.len();
        let (dx, dy) = (&self.dx[g..g + w], &self.dy[g..g + w]);
        let [a0, ax, ay] = self.a;
        let [b0, bx, by] = self.b;
        for ((o, &p), (&ex, &ey)) in xyz.chunks_exact_mut(3).zip(phase).zip(dx.iter().zip(dy)) {
            let c = p * self.scale - self.c_ref;
            let d0 = a0 + ax * ex + ay * ey;
            let d1 = b0 + bx * ex + by * ey;
            let z = (self.n0 + self.n1 * c) / (d0 + d1 * c);
            let ok = z > 0.0 && z.is_finite();
            let z = if ok { z } else { f32::NAN };
            o[0] = z * ex;
            o[1] = z * ey;
            o[2] = z;
        }
        for (t, &m) in tex.chunks_exact_mut(3).zip(mean) {
            let v = (m * tex_scale).round_ties_even().clamp(0.0, 255.0) as u8;
            t[0] = v;
            t[1] = v;
            t[2] = v;
        }
    }
}

/// The outputs of the first pass for one row.
struct RowA<'a> {
    raw: &'a mut [f32],
    mask: &'a mut [u8],
    near: &'a mut [u8],
    mean: &'a mut [f32],
}

fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// 1 where some pixel of the 3×3 neighbourhood of column `x` (rows `up`, `cur`, `dn`,
/// columns clipped) differs from `cur[x]` by π or more.
#[inline(always)]
fn far_at(up: &[f32], cur: &[f32], dn: &[f32], x: usize) -> u8 {
    let w = cur.len();
    let (xa, xb) = (x.saturating_sub(1), (x + 1).min(w - 1));
    [up, cur, dn]
        .iter()
        .any(|r| r[xa..=xb].iter().any(|&v| (v - cur[x]).abs() >= PI)) as u8
}

/// `far[x] = 1` where some pixel of the 3×3 neighbourhood (rows `up`, `cur`, `dn`, columns
/// clipped) differs from `cur[x]` by π or more.
fn far_flags_generic(up: &[f32], cur: &[f32], dn: &[f32], far: &mut [u8]) {
    let w = cur.len();
    far.fill(0);
    if w < 3 {
        #[allow(clippy::needless_range_loop)] // far_at reads the rows at x
        for x in 0..w {
            far[x] = far_at(up, cur, dn, x);
        }
        return;
    }
    for r in [up, cur, dn] {
        for ((f, &v), &c) in far.iter_mut().zip(r).zip(cur) {
            *f |= ((v - c).abs() >= PI) as u8;
        }
        // left neighbour (x − 1) for x ≥ 1, right neighbour (x + 1) for x ≤ w − 2
        for ((f, &v), &c) in far[1..].iter_mut().zip(&r[..w - 1]).zip(&cur[1..]) {
            *f |= ((v - c).abs() >= PI) as u8;
        }
        for ((f, &v), &c) in far[..w - 1].iter_mut().zip(&r[1..]).zip(&cur[..w - 1]) {
            *f |= ((v - c).abs() >= PI) as u8;
        }
    }
}

/// 3×3 erosion of a 0/1 mask in place (separable: rows, then columns), clipping at the
/// buffer's edges. `tmp` is scratch of the same size.
#[inline(always)]
fn erode(mask: &mut [u8], w: usize, h: usize, tmp: &mut [u8]) {
    for (t, m) in tmp.chunks_exact_mut(w).zip(mask.chunks_exact(w)) {
        t.copy_from_slice(m);
        if w >= 2 {
            for (tt, (&a, &b)) in t[1..w - 1].iter_mut().zip(m[..w - 2].iter().zip(&m[2..])) {
                *tt &= a & b;
            }
            t[0] &= m[1];
            t[w - 1] &= m[w - 2];
        }
    }
    for y in 0..h {
        let (ya, yb) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let out = &mut mask[y * w..(y + 1) * w];
        out.copy_from_slice(&tmp[y * w..(y + 1) * w]);
        for yy in [ya, yb] {
            for (o, &v) in out.iter_mut().zip(&tmp[yy * w..(yy + 1) * w]) {
                *o &= v;
            }
        }
    }
}
