//! AVX-512F kernels of the fused fast path, sixteen pixels per step: the same arithmetic as
//! their twins in [`super::avx2`] (the same polynomials, the same separate multiplies and adds
//! in the thresholds, so validity decisions agree), with mask registers instead of blends and
//! two-source permutes for the XYZ interleave. Sixteen lanes and one-µop masked selects pay on
//! cores with two 512-bit FMA ports (measured on the 2-vCPU Xeon of BENCHMARKS.md).
//!
//! Safety: `unsafe` only because it needs AVX-512F (and AVX2 + FMA for the tail's
//! neighbours); callers check `is_x86_feature_detected!` first. Loads and stores are unaligned
//! and stay inside the slices (the loop runs over `0..w / 16 * 16`, every slice has at least
//! `w` elements, asserted at entry); the tails (`w mod 16` pixels) go through the AVX2 kernels,
//! so that the results equal the AVX2 results bit for bit (tested).

#![allow(unsafe_code)]

use std::arch::x86_64::*;
use std::f32::consts::{FRAC_PI_2, PI};

use super::avx2::{ATAN_COARSE, ATAN_FINE};
use super::{far_at, FastPlan, RowA, INV_TWO_PI, SQRT3, TWO_PI};

/// Sixteen `atan2(y, x)` in `(−π, π]` with finite inputs, by octant reduction and the
/// polynomial `c` (as `avx2::atan2_8`).
#[inline(always)]
unsafe fn atan2_16<const N: usize>(y: __m512, x: __m512, c: &[f32; N]) -> __m512 {
    let ax = _mm512_abs_ps(x);
    let ay = _mm512_abs_ps(y);
    let mx = _mm512_max_ps(ax, ay);
    let mn = _mm512_min_ps(ax, ay);
    let a = _mm512_div_ps(mn, _mm512_max_ps(mx, _mm512_set1_ps(f32::MIN_POSITIVE)));
    let s = _mm512_mul_ps(a, a);
    let mut p = _mm512_set1_ps(c[N - 1]);
    for &ck in c[..N - 1].iter().rev() {
        p = _mm512_fmadd_ps(p, s, _mm512_set1_ps(ck));
    }
    let r = _mm512_mul_ps(a, p);
    let swap = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(ay, ax);
    let r = _mm512_mask_sub_ps(r, swap, _mm512_set1_ps(FRAC_PI_2), r);
    let xneg = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(x, _mm512_setzero_ps());
    let r = _mm512_mask_sub_ps(r, xneg, _mm512_set1_ps(PI), r);
    // the sign of y (integer ops: AVX-512F has no float `or`)
    let sign = _mm512_set1_epi32(i32::MIN);
    _mm512_castsi512_ps(_mm512_or_si512(
        _mm512_castps_si512(r),
        _mm512_and_si512(_mm512_castps_si512(y), sign),
    ))
}

/// Sixteen bytes at `p` as sixteen `f32`.
#[inline(always)]
unsafe fn load16(p: *const u8) -> __m512 {
    _mm512_cvtepi32_ps(_mm512_cvtepu8_epi32(_mm_loadu_si128(p as *const __m128i)))
}

/// Store a lane mask as sixteen 0/1 bytes.
#[inline(always)]
unsafe fn store_mask16(p: *mut u8, m: __mmask16) {
    let b = _mm512_cvtepi32_epi8(_mm512_maskz_set1_epi32(m, 1));
    _mm_storeu_si128(p as *mut __m128i, b);
}

/// The first pass of one row (see `FastPlan::row_a_generic`).
#[target_feature(enable = "avx512f,avx2,fma")]
pub(super) unsafe fn row_a(plan: &FastPlan, images: &[&[u8]], g: usize, out: RowA<'_>) {
    let w = out.raw.len();
    assert!(out.mask.len() >= w && out.near.len() >= w && out.mean.len() >= w);
    let img = |k: usize| images[k][g..g + w].as_ptr();
    let (h1, h2, h3) = (img(plan.hi[0]), img(plan.hi[1]), img(plan.hi[2]));
    let (l1, l2, l3) = (img(plan.lo[0]), img(plan.lo[1]), img(plan.lo[2]));
    let reference = plan.reference[g..g + w].as_ptr();
    let t = &plan.t;
    let amp2 = _mm512_set1_ps(9.0 * t.min_amplitude * t.min_amplitude);
    let gam2 = _mm512_set1_ps(t.min_modulation * t.min_modulation);
    let sat = _mm512_set1_ps(t.saturation);
    let (lo_m, hi_m) = (
        _mm512_set1_ps(t.limit_margin),
        _mm512_set1_ps(1.0 - t.limit_margin),
    );
    let sqrt3 = _mm512_set1_ps(SQRT3);
    let two = _mm512_set1_ps(2.0);
    let (off_h, off_l) = (_mm512_set1_ps(plan.off_h), _mm512_set1_ps(plan.off_l));
    // ceil(u) = −floor(−u): with s = −1 for an increasing reference, k = s·floor(s·u)
    let s = if plan.increasing { -1.0f32 } else { 1.0 };
    let (sv, s_inv) = (_mm512_set1_ps(s), _mm512_set1_ps(s * INV_TWO_PI));
    let inv_2pi = _mm512_set1_ps(INV_TWO_PI);
    let two_pi = _mm512_set1_ps(TWO_PI);
    let ratio = _mm512_set1_ps(plan.ratio);
    let sixth = _mm512_set1_ps(1.0 / 6.0);
    let nan = _mm512_set1_ps(f32::NAN);
    let (raw, mask, near, mean) = (
        out.raw.as_mut_ptr(),
        out.mask.as_mut_ptr(),
        out.near.as_mut_ptr(),
        out.mean.as_mut_ptr(),
    );
    let w16 = w / 16 * 16;
    let mut i = 0;
    while i < w16 {
        let (a1, a2, a3) = (load16(h1.add(i)), load16(h2.add(i)), load16(h3.add(i)));
        let (b1, b2, b3) = (load16(l1.add(i)), load16(l2.add(i)), load16(l3.add(i)));
        let nh = _mm512_mul_ps(sqrt3, _mm512_sub_ps(a1, a3));
        let dh = _mm512_sub_ps(_mm512_sub_ps(_mm512_mul_ps(two, a2), a1), a3);
        let sh = _mm512_add_ps(_mm512_add_ps(a1, a2), a3);
        let nl = _mm512_mul_ps(sqrt3, _mm512_sub_ps(b1, b3));
        let dl = _mm512_sub_ps(_mm512_sub_ps(_mm512_mul_ps(two, b2), b1), b3);
        let sl = _mm512_add_ps(_mm512_add_ps(b1, b2), b3);
        let rh = _mm512_add_ps(_mm512_mul_ps(nh, nh), _mm512_mul_ps(dh, dh));
        let rl = _mm512_add_ps(_mm512_mul_ps(nl, nl), _mm512_mul_ps(dl, dl));
        let mx = _mm512_max_ps(
            _mm512_max_ps(_mm512_max_ps(a1, a2), _mm512_max_ps(a3, b1)),
            _mm512_max_ps(b2, b3),
        );
        let ok = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(rh, amp2)
            & _mm512_cmp_ps_mask::<_CMP_GE_OQ>(rl, amp2)
            & _mm512_cmp_ps_mask::<_CMP_GE_OQ>(rh, _mm512_mul_ps(_mm512_mul_ps(gam2, sh), sh))
            & _mm512_cmp_ps_mask::<_CMP_GE_OQ>(rl, _mm512_mul_ps(_mm512_mul_ps(gam2, sl), sl))
            & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(mx, sat);
        let phi_h = _mm512_sub_ps(atan2_16(nh, dh, &ATAN_FINE), off_h);
        let phi_l = _mm512_sub_ps(atan2_16(nl, dl, &ATAN_COARSE), off_l);
        let r = _mm512_loadu_ps(reference.add(i));
        // k = ceil or floor of (r − φ_l)/2π
        let u = _mm512_mul_ps(_mm512_sub_ps(r, phi_l), s_inv);
        let k = _mm512_mul_ps(
            sv,
            _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(u),
        );
        let abs_l = _mm512_add_ps(phi_l, _mm512_mul_ps(two_pi, k));
        let frac = _mm512_abs_ps(_mm512_mul_ps(_mm512_sub_ps(abs_l, r), inv_2pi));
        let is_near = _mm512_cmp_ps_mask::<_CMP_LT_OQ>(frac, lo_m)
            | _mm512_cmp_ps_mask::<_CMP_GT_OQ>(frac, hi_m);
        let kh = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
            _mm512_mul_ps(_mm512_sub_ps(_mm512_mul_ps(abs_l, ratio), phi_h), inv_2pi),
        );
        let abs_h = _mm512_add_ps(phi_h, _mm512_mul_ps(two_pi, kh));
        _mm512_storeu_ps(raw.add(i), _mm512_mask_blend_ps(ok, nan, abs_h));
        store_mask16(mask.add(i), ok);
        store_mask16(near.add(i), is_near);
        _mm512_storeu_ps(mean.add(i), _mm512_mul_ps(_mm512_add_ps(sh, sl), sixth));
        i += 16;
    }
    if w16 < w {
        // the tail through the AVX2 kernel, so that the result is the AVX2 result bit for bit
        super::avx2::row_a(
            plan,
            images,
            g + w16,
            RowA {
                raw: &mut out.raw[w16..],
                mask: &mut out.mask[w16..w],
                near: &mut out.near[w16..w],
                mean: &mut out.mean[w16..w],
            },
        );
    }
}

/// XYZ and grey texture of one row (see `FastPlan::row_xyz_tex_generic`).
#[target_feature(enable = "avx512f,avx2,fma")]
pub(super) unsafe fn row_xyz_tex(
    plan: &FastPlan,
    g: usize,
    phase: &[f32],
    mean: &[f32],
    tex_scale: f32,
    xyz: &mut [f32],
    tex: &mut [u8],
) {
    let w = phase.len();
    assert!(mean.len() >= w && xyz.len() >= 3 * w && tex.len() >= 3 * w);
    let (dx, dy) = (plan.dx[g..g + w].as_ptr(), plan.dy[g..g + w].as_ptr());
    let [a0, ax, ay] = plan.a;
    let [b0, bx, by] = plan.b;
    let (va0, vax, vay) = (_mm512_set1_ps(a0), _mm512_set1_ps(ax), _mm512_set1_ps(ay));
    let (vb0, vbx, vby) = (_mm512_set1_ps(b0), _mm512_set1_ps(bx), _mm512_set1_ps(by));
    let (n0, n1) = (_mm512_set1_ps(plan.n0), _mm512_set1_ps(plan.n1));
    let (scale, c_ref) = (_mm512_set1_ps(plan.scale), _mm512_set1_ps(plan.c_ref));
    let (zero, inf, nan) = (
        _mm512_setzero_ps(),
        _mm512_set1_ps(f32::INFINITY),
        _mm512_set1_ps(f32::NAN),
    );
    let (ts, v255) = (_mm512_set1_ps(tex_scale), _mm512_set1_ps(255.0));
    // Interleave x, y, z (16 each) into 48 floats: output j holds element e = 16·j + l at
    // lane l, from coordinate e mod 3 of pixel e / 3. First x and y (indices 0–15: x,
    // 16–31: y) with z's lanes as placeholders, then z (16–31 of the second permute).
    let (mut i_xy, mut i_z) = ([[0i32; 16]; 3], [[0i32; 16]; 3]);
    for j in 0..3 {
        for l in 0..16 {
            let e = 16 * j + l;
            let (p, k) = ((e / 3) as i32, e % 3);
            i_xy[j][l] = match k {
                0 => p,
                1 => 16 + p,
                _ => l as i32, // kept, replaced below
            };
            i_z[j][l] = if k == 2 { 16 + p } else { l as i32 };
        }
    }
    let idx = |a: &[i32; 16]| _mm512_loadu_si512(a.as_ptr() as *const __m512i);
    let (xy0, xy1, xy2) = (idx(&i_xy[0]), idx(&i_xy[1]), idx(&i_xy[2]));
    let (z0, z1, z2) = (idx(&i_z[0]), idx(&i_z[1]), idx(&i_z[2]));
    // texture bytes v0 … v15 → v0 v0 v0 v1 v1 v1 …: three 16-byte shuffles of one register
    let rep = |j: i8| {
        let mut b = [0i8; 16];
        for (l, v) in b.iter_mut().enumerate() {
            *v = (16 * j as usize + l) as i8 / 3;
        }
        _mm_loadu_si128(b.as_ptr() as *const __m128i)
    };
    let (r0, r1, r2) = (rep(0), rep(1), rep(2));
    let (ph, me, o, t) = (
        phase.as_ptr(),
        mean.as_ptr(),
        xyz.as_mut_ptr(),
        tex.as_mut_ptr(),
    );
    let w16 = w / 16 * 16;
    let mut i = 0;
    while i < w16 {
        let ex = _mm512_loadu_ps(dx.add(i));
        let ey = _mm512_loadu_ps(dy.add(i));
        let c = _mm512_sub_ps(_mm512_mul_ps(_mm512_loadu_ps(ph.add(i)), scale), c_ref);
        let d0 = _mm512_fmadd_ps(vay, ey, _mm512_fmadd_ps(vax, ex, va0));
        let d1 = _mm512_fmadd_ps(vby, ey, _mm512_fmadd_ps(vbx, ex, vb0));
        let z = _mm512_div_ps(_mm512_fmadd_ps(n1, c, n0), _mm512_fmadd_ps(d1, c, d0));
        let ok =
            _mm512_cmp_ps_mask::<_CMP_GT_OQ>(z, zero) & _mm512_cmp_ps_mask::<_CMP_LT_OQ>(z, inf);
        let z = _mm512_mask_blend_ps(ok, nan, z);
        let (x, y) = (_mm512_mul_ps(z, ex), _mm512_mul_ps(z, ey));
        let p = o.add(3 * i);
        for (j, (ixy, iz)) in [(xy0, z0), (xy1, z1), (xy2, z2)].into_iter().enumerate() {
            let v = _mm512_permutex2var_ps(x, ixy, y);
            let v = _mm512_permutex2var_ps(v, iz, z);
            _mm512_storeu_ps(p.add(16 * j), v);
        }
        // texture: round half to even (the default MXCSR mode), saturate to 0..=255, ×3
        let v = _mm512_min_ps(_mm512_mul_ps(_mm512_loadu_ps(me.add(i)), ts), v255);
        let v = _mm512_max_epi32(_mm512_cvtps_epi32(v), _mm512_setzero_si512());
        let v8 = _mm512_cvtusepi32_epi8(v);
        let q = t.add(3 * i) as *mut __m128i;
        _mm_storeu_si128(q, _mm_shuffle_epi8(v8, r0));
        _mm_storeu_si128(q.add(1), _mm_shuffle_epi8(v8, r1));
        _mm_storeu_si128(q.add(2), _mm_shuffle_epi8(v8, r2));
        i += 16;
    }
    if w16 < w {
        super::avx2::row_xyz_tex(
            plan,
            g + w16,
            &phase[w16..],
            &mean[w16..w],
            tex_scale,
            &mut xyz[3 * w16..3 * w],
            &mut tex[3 * w16..3 * w],
        );
    }
}

/// The jump fix's shortcut flags (see `avx2::far_flags`), sixteen columns per step.
#[target_feature(enable = "avx512f,avx2,fma")]
pub(super) unsafe fn far_flags(up: &[f32], cur: &[f32], dn: &[f32], far: &mut [u8]) {
    let w = cur.len();
    assert!(up.len() >= w && dn.len() >= w && far.len() >= w);
    let pi = _mm512_set1_ps(PI);
    let rows = [up.as_ptr(), cur.as_ptr(), dn.as_ptr()];
    let f = far.as_mut_ptr();
    let mut x = 1;
    // columns x − 1 ..= x + 16 must exist
    while x + 17 <= w {
        let c = _mm512_loadu_ps(cur.as_ptr().add(x));
        let (mut hi, mut lo) = (c, c);
        for r in rows {
            for v in [
                _mm512_loadu_ps(r.add(x - 1)),
                _mm512_loadu_ps(r.add(x)),
                _mm512_loadu_ps(r.add(x + 1)),
            ] {
                // NaN-skipping operand order, as in `avx2::far_flags`
                hi = _mm512_max_ps(v, hi);
                lo = _mm512_min_ps(v, lo);
            }
        }
        let m = _mm512_cmp_ps_mask::<_CMP_GE_OQ>(_mm512_sub_ps(hi, c), pi)
            | _mm512_cmp_ps_mask::<_CMP_GE_OQ>(_mm512_sub_ps(c, lo), pi);
        store_mask16(f.add(x), m);
        x += 16;
    }
    if w > 0 {
        far[0] = far_at(up, cur, dn, 0);
    }
    for (xx, fl) in far.iter_mut().enumerate().take(w).skip(x.max(1)) {
        *fl = far_at(up, cur, dn, xx);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 16-lane `atan2` equals the 8-lane one lane for lane (same polynomial, same
    /// operations), so the 8-lane error bounds hold for it.
    #[test]
    fn atan2_16_equals_atan2_8() {
        if !super::super::has_avx512() {
            eprintln!("no AVX-512F on this CPU: skipped");
            return;
        }
        let mut ys = Vec::new();
        let mut xs = Vec::new();
        for i in 0..20_000 {
            let t = (i as f64 / 20_000.0) * 2.0 * std::f64::consts::PI - std::f64::consts::PI;
            for r in [0.7f64, 150.0, 3e4] {
                ys.push((r * t.sin()) as f32);
                xs.push((r * t.cos()) as f32);
            }
        }
        for a in -40i32..=40 {
            for b in -40i32..=40 {
                ys.push(SQRT3 * a as f32);
                xs.push(b as f32);
            }
        }
        let n = ys.len() / 16 * 16;
        let (mut o16, mut o8) = ([0f32; 16], [0f32; 16]);
        for k in (0..n).step_by(16) {
            for fine in [true, false] {
                let (y, x) = (ys[k..].as_ptr(), xs[k..].as_ptr());
                // SAFETY: AVX-512F is present (checked above); 16 floats at k.
                unsafe {
                    let (y, x) = (_mm512_loadu_ps(y), _mm512_loadu_ps(x));
                    let r = if fine {
                        atan2_16(y, x, &ATAN_FINE)
                    } else {
                        atan2_16(y, x, &ATAN_COARSE)
                    };
                    _mm512_storeu_ps(o16.as_mut_ptr(), r);
                }
                for h in 0..2 {
                    let lanes = k + 8 * h..k + 8 * h + 8;
                    let r8 =
                        super::super::avx2::atan2_8_for_tests(&ys[lanes.clone()], &xs[lanes], fine);
                    o8[8 * h..8 * h + 8].copy_from_slice(&r8);
                }
                for j in 0..16 {
                    assert_eq!(
                        o16[j].to_bits(),
                        o8[j].to_bits(),
                        "atan2({}, {}), fine {fine}",
                        ys[k + j],
                        xs[k + j]
                    );
                }
            }
        }
    }
}
