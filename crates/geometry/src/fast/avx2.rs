//! AVX2 + FMA kernels of the fused fast path, eight pixels per step, written with intrinsics
//! so that the register allocation and the instruction count are ours, not the
//! auto-vectoriser's (whose NaN-exact `max`/`min`, branchy `atan2` sign logic and lack of
//! FMA cost about 1.6× the instructions).
//!
//! Each kernel computes what its portable twin in [`super`] computes, except that `atan2`
//! uses shorter polynomials with fused multiply-adds (stated errors at [`ATAN_FINE`] and
//! [`ATAN_COARSE`], tested here; the portable `atan2_fast` is ≤ 4·10⁻⁷ rad) and
//! `atan2(−0, x)` takes the sign of `−0` (the inputs here are differences of integers, so
//! `−0` never occurs). Thresholds are evaluated with the same
//! separate multiplies and adds as the portable code, so validity decisions are the same.
//! The tails of rows (`w mod 8` pixels) go through the portable code. The tests run both
//! paths against the scalar oracle.
//!
//! Safety: every function here is `unsafe` only because it needs AVX2 and FMA; callers check
//! `is_x86_feature_detected!` first. Loads and stores are unaligned and stay inside the
//! slices (the loops run over `0..w / 8 * 8` and every slice has at least `w` elements,
//! asserted at entry).

#![allow(unsafe_code)]

use std::arch::x86_64::*;
use std::f32::consts::{FRAC_PI_2, PI};

use super::{far_at, FastPlan, RowA, INV_TWO_PI, SQRT3, TWO_PI};

/// Odd minimax-style polynomials `atan(a) ≈ a·Σ c_k a^{2k}` on `[0, 1]` (fitted by iteratively
/// reweighted least squares), lowest power first. Maximum errors of `atan2_8` in `f32`
/// (measured over a dense grid by the tests): [`ATAN_FINE`] 2·10⁻⁶ rad, for the
/// high-frequency phase, whose noise is ~10⁻² rad; [`ATAN_COARSE`] 8.5·10⁻⁵ rad, for the
/// low-frequency phase, which only picks the fringe order (its error, ×T2/T1 ≈ 10.6, stays
/// far below the π that would change it).
pub(super) const ATAN_FINE: [f32; 6] = [
    0.999_977_23,
    -0.332_622_83,
    0.193_540_36,
    -0.116_426_46,
    0.052_647_326,
    -0.011_719_124,
];
pub(super) const ATAN_COARSE: [f32; 4] = [0.999_213_8, -0.321_174_95, 0.146_264_42, -0.038_986_48];

/// Eight `atan2(y, x)` in `(−π, π]` with finite inputs (see the module docs for `−0`), by
/// octant reduction and the polynomial `c`.
#[inline(always)]
unsafe fn atan2_8<const N: usize>(y: __m256, x: __m256, c: &[f32; N]) -> __m256 {
    let sign = _mm256_set1_ps(-0.0);
    let ax = _mm256_andnot_ps(sign, x);
    let ay = _mm256_andnot_ps(sign, y);
    let mx = _mm256_max_ps(ax, ay);
    let mn = _mm256_min_ps(ax, ay);
    let a = _mm256_div_ps(mn, _mm256_max_ps(mx, _mm256_set1_ps(f32::MIN_POSITIVE)));
    let s = _mm256_mul_ps(a, a);
    let mut p = _mm256_set1_ps(c[N - 1]);
    for &ck in c[..N - 1].iter().rev() {
        p = _mm256_fmadd_ps(p, s, _mm256_set1_ps(ck));
    }
    let r = _mm256_mul_ps(a, p);
    let swap = _mm256_cmp_ps::<_CMP_GT_OQ>(ay, ax);
    let r = _mm256_blendv_ps(r, _mm256_sub_ps(_mm256_set1_ps(FRAC_PI_2), r), swap);
    let xneg = _mm256_cmp_ps::<_CMP_LT_OQ>(x, _mm256_setzero_ps());
    let r = _mm256_blendv_ps(r, _mm256_sub_ps(_mm256_set1_ps(PI), r), xneg);
    _mm256_or_ps(r, _mm256_and_ps(y, sign))
}

/// `atan2_8` on slices of eight, for the AVX-512 kernel's tests.
#[cfg(test)]
pub(super) fn atan2_8_for_tests(y: &[f32], x: &[f32], fine: bool) -> [f32; 8] {
    assert!(y.len() >= 8 && x.len() >= 8 && super::has_avx2_fma());
    let mut out = [0f32; 8];
    // SAFETY: AVX2 and FMA are present (asserted); the slices hold eight floats.
    unsafe {
        let (yv, xv) = (_mm256_loadu_ps(y.as_ptr()), _mm256_loadu_ps(x.as_ptr()));
        let r = if fine {
            atan2_8(yv, xv, &ATAN_FINE)
        } else {
            atan2_8(yv, xv, &ATAN_COARSE)
        };
        _mm256_storeu_ps(out.as_mut_ptr(), r);
    }
    out
}

/// Eight bytes at `p` as eight `f32`.
#[inline(always)]
unsafe fn load8(p: *const u8) -> __m256 {
    _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_loadl_epi64(p as *const __m128i)))
}

/// Store the lanes of a compare mask as eight 0/1 bytes.
#[inline(always)]
unsafe fn store_mask8(p: *mut u8, m: __m256) {
    let m = _mm256_castps_si256(m);
    let w16 = _mm_packs_epi32(_mm256_castsi256_si128(m), _mm256_extracti128_si256::<1>(m));
    let b = _mm_and_si128(_mm_packs_epi16(w16, w16), _mm_set1_epi8(1));
    _mm_storel_epi64(p as *mut __m128i, b);
}

/// The first pass of one row (see `FastPlan::row_a_generic`): eight pixels per step, the
/// tail through the portable code.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn row_a(plan: &FastPlan, images: &[&[u8]], g: usize, out: RowA<'_>) {
    let w = out.raw.len();
    assert!(out.mask.len() >= w && out.near.len() >= w && out.mean.len() >= w);
    let img = |k: usize| images[k][g..g + w].as_ptr();
    let (h1, h2, h3) = (img(plan.hi[0]), img(plan.hi[1]), img(plan.hi[2]));
    let (l1, l2, l3) = (img(plan.lo[0]), img(plan.lo[1]), img(plan.lo[2]));
    let reference = plan.reference[g..g + w].as_ptr();
    let t = &plan.t;
    let amp2 = _mm256_set1_ps(9.0 * t.min_amplitude * t.min_amplitude);
    let gam2 = _mm256_set1_ps(t.min_modulation * t.min_modulation);
    let sat = _mm256_set1_ps(t.saturation);
    let (lo_m, hi_m) = (
        _mm256_set1_ps(t.limit_margin),
        _mm256_set1_ps(1.0 - t.limit_margin),
    );
    let sqrt3 = _mm256_set1_ps(SQRT3);
    let two = _mm256_set1_ps(2.0);
    let (off_h, off_l) = (_mm256_set1_ps(plan.off_h), _mm256_set1_ps(plan.off_l));
    // ceil(u) = −floor(−u): with s = −1 for an increasing reference, k = s·floor(s·u)
    let s = if plan.increasing { -1.0f32 } else { 1.0 };
    let (sv, s_inv) = (_mm256_set1_ps(s), _mm256_set1_ps(s * INV_TWO_PI));
    let inv_2pi = _mm256_set1_ps(INV_TWO_PI);
    let two_pi = _mm256_set1_ps(TWO_PI);
    let ratio = _mm256_set1_ps(plan.ratio);
    let sixth = _mm256_set1_ps(1.0 / 6.0);
    let abs_mask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
    let nan = _mm256_set1_ps(f32::NAN);
    let (raw, mask, near, mean) = (
        out.raw.as_mut_ptr(),
        out.mask.as_mut_ptr(),
        out.near.as_mut_ptr(),
        out.mean.as_mut_ptr(),
    );
    let w8 = w / 8 * 8;
    let mut i = 0;
    while i < w8 {
        let (a1, a2, a3) = (load8(h1.add(i)), load8(h2.add(i)), load8(h3.add(i)));
        let (b1, b2, b3) = (load8(l1.add(i)), load8(l2.add(i)), load8(l3.add(i)));
        let nh = _mm256_mul_ps(sqrt3, _mm256_sub_ps(a1, a3));
        let dh = _mm256_sub_ps(_mm256_sub_ps(_mm256_mul_ps(two, a2), a1), a3);
        let sh = _mm256_add_ps(_mm256_add_ps(a1, a2), a3);
        let nl = _mm256_mul_ps(sqrt3, _mm256_sub_ps(b1, b3));
        let dl = _mm256_sub_ps(_mm256_sub_ps(_mm256_mul_ps(two, b2), b1), b3);
        let sl = _mm256_add_ps(_mm256_add_ps(b1, b2), b3);
        let rh = _mm256_add_ps(_mm256_mul_ps(nh, nh), _mm256_mul_ps(dh, dh));
        let rl = _mm256_add_ps(_mm256_mul_ps(nl, nl), _mm256_mul_ps(dl, dl));
        let mx = _mm256_max_ps(
            _mm256_max_ps(_mm256_max_ps(a1, a2), _mm256_max_ps(a3, b1)),
            _mm256_max_ps(b2, b3),
        );
        let ok = _mm256_and_ps(
            _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GE_OQ>(rh, amp2),
                _mm256_cmp_ps::<_CMP_GE_OQ>(rl, amp2),
            ),
            _mm256_and_ps(
                _mm256_and_ps(
                    _mm256_cmp_ps::<_CMP_GE_OQ>(rh, _mm256_mul_ps(_mm256_mul_ps(gam2, sh), sh)),
                    _mm256_cmp_ps::<_CMP_GE_OQ>(rl, _mm256_mul_ps(_mm256_mul_ps(gam2, sl), sl)),
                ),
                _mm256_cmp_ps::<_CMP_LT_OQ>(mx, sat),
            ),
        );
        let phi_h = _mm256_sub_ps(atan2_8(nh, dh, &ATAN_FINE), off_h);
        let phi_l = _mm256_sub_ps(atan2_8(nl, dl, &ATAN_COARSE), off_l);
        let r = _mm256_loadu_ps(reference.add(i));
        // k = ceil or floor of (r − φ_l)/2π
        let u = _mm256_mul_ps(_mm256_sub_ps(r, phi_l), s_inv);
        let k = _mm256_mul_ps(sv, _mm256_floor_ps(u));
        let abs_l = _mm256_add_ps(phi_l, _mm256_mul_ps(two_pi, k));
        let frac = _mm256_and_ps(_mm256_mul_ps(_mm256_sub_ps(abs_l, r), inv_2pi), abs_mask);
        let is_near = _mm256_or_ps(
            _mm256_cmp_ps::<_CMP_LT_OQ>(frac, lo_m),
            _mm256_cmp_ps::<_CMP_GT_OQ>(frac, hi_m),
        );
        let kh = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
            _mm256_mul_ps(_mm256_sub_ps(_mm256_mul_ps(abs_l, ratio), phi_h), inv_2pi),
        );
        let abs_h = _mm256_add_ps(phi_h, _mm256_mul_ps(two_pi, kh));
        _mm256_storeu_ps(raw.add(i), _mm256_blendv_ps(nan, abs_h, ok));
        store_mask8(mask.add(i), ok);
        store_mask8(near.add(i), is_near);
        _mm256_storeu_ps(mean.add(i), _mm256_mul_ps(_mm256_add_ps(sh, sl), sixth));
        i += 8;
    }
    if w8 < w {
        plan.row_a_generic(
            images,
            g + w8,
            RowA {
                raw: &mut out.raw[w8..],
                mask: &mut out.mask[w8..w],
                near: &mut out.near[w8..w],
                mean: &mut out.mean[w8..w],
            },
        );
    }
}

/// XYZ and grey texture of one row (see `FastPlan::row_xyz_tex_generic`).
#[target_feature(enable = "avx2,fma")]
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
    let (va0, vax, vay) = (_mm256_set1_ps(a0), _mm256_set1_ps(ax), _mm256_set1_ps(ay));
    let (vb0, vbx, vby) = (_mm256_set1_ps(b0), _mm256_set1_ps(bx), _mm256_set1_ps(by));
    let (n0, n1) = (_mm256_set1_ps(plan.n0), _mm256_set1_ps(plan.n1));
    let (scale, c_ref) = (_mm256_set1_ps(plan.scale), _mm256_set1_ps(plan.c_ref));
    let (zero, inf, nan) = (
        _mm256_setzero_ps(),
        _mm256_set1_ps(f32::INFINITY),
        _mm256_set1_ps(f32::NAN),
    );
    let (ts, v255) = (_mm256_set1_ps(tex_scale), _mm256_set1_ps(255.0));
    // lanes of the AoS transpose: out0 = x0 y0 z0 x1 y1 z1 x2 y2, out1 = z2 x3 y3 z3 x4 y4 z4
    // x5, out2 = y5 z5 x6 y6 z6 x7 y7 z7
    let px = _mm256_setr_epi32(0, 3, 6, 1, 4, 7, 2, 5);
    let py = _mm256_setr_epi32(5, 0, 3, 6, 1, 4, 7, 2);
    let pz = _mm256_setr_epi32(2, 5, 0, 3, 6, 1, 4, 7);
    let rep0 = _mm_setr_epi8(0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4, 5);
    let rep1 = _mm_setr_epi8(5, 5, 6, 6, 6, 7, 7, 7, -1, -1, -1, -1, -1, -1, -1, -1);
    let (ph, me, o, t) = (
        phase.as_ptr(),
        mean.as_ptr(),
        xyz.as_mut_ptr(),
        tex.as_mut_ptr(),
    );
    let w8 = w / 8 * 8;
    let mut i = 0;
    while i < w8 {
        let ex = _mm256_loadu_ps(dx.add(i));
        let ey = _mm256_loadu_ps(dy.add(i));
        let c = _mm256_sub_ps(_mm256_mul_ps(_mm256_loadu_ps(ph.add(i)), scale), c_ref);
        let d0 = _mm256_fmadd_ps(vay, ey, _mm256_fmadd_ps(vax, ex, va0));
        let d1 = _mm256_fmadd_ps(vby, ey, _mm256_fmadd_ps(vbx, ex, vb0));
        let z = _mm256_div_ps(_mm256_fmadd_ps(n1, c, n0), _mm256_fmadd_ps(d1, c, d0));
        let ok = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GT_OQ>(z, zero),
            _mm256_cmp_ps::<_CMP_LT_OQ>(z, inf),
        );
        let z = _mm256_blendv_ps(nan, z, ok);
        let (x, y) = (_mm256_mul_ps(z, ex), _mm256_mul_ps(z, ey));
        let (x, y, z) = (
            _mm256_permutevar8x32_ps(x, px),
            _mm256_permutevar8x32_ps(y, py),
            _mm256_permutevar8x32_ps(z, pz),
        );
        let p = o.add(3 * i);
        _mm256_storeu_ps(p, _mm256_blend_ps::<0x92>(_mm256_blend_ps::<0x49>(z, x), y));
        _mm256_storeu_ps(
            p.add(8),
            _mm256_blend_ps::<0x24>(_mm256_blend_ps::<0x92>(z, x), y),
        );
        _mm256_storeu_ps(
            p.add(16),
            _mm256_blend_ps::<0x49>(_mm256_blend_ps::<0x24>(z, x), y),
        );
        // texture: round half to even (the default MXCSR mode), saturate to 0..=255, ×3
        let v = _mm256_min_ps(_mm256_mul_ps(_mm256_loadu_ps(me.add(i)), ts), v255);
        let v = _mm256_cvtps_epi32(v);
        let v16 = _mm_packs_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v));
        let v8 = _mm_packus_epi16(v16, v16);
        let q = t.add(3 * i);
        _mm_storeu_si128(q as *mut __m128i, _mm_shuffle_epi8(v8, rep0));
        _mm_storel_epi64(q.add(16) as *mut __m128i, _mm_shuffle_epi8(v8, rep1));
        i += 8;
    }
    if w8 < w {
        plan.row_xyz_tex_generic(
            g + w8,
            &phase[w8..],
            &mean[w8..w],
            tex_scale,
            &mut xyz[3 * w8..3 * w],
            &mut tex[3 * w8..3 * w],
        );
    }
}

/// The jump fix's shortcut flags (see `far_flags_generic`) in one pass: eight columns per
/// step, the largest and smallest of the nine neighbours (`max`/`min` return their second
/// operand when either is NaN, so a NaN neighbour is skipped and a NaN centre stays NaN and
/// flags nothing, like the portable compares) against the centre ± π; the first and last
/// columns and the tail through `far_at`.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn far_flags(up: &[f32], cur: &[f32], dn: &[f32], far: &mut [u8]) {
    let w = cur.len();
    assert!(up.len() >= w && dn.len() >= w && far.len() >= w);
    let pi = _mm256_set1_ps(PI);
    let rows = [up.as_ptr(), cur.as_ptr(), dn.as_ptr()];
    let f = far.as_mut_ptr();
    let mut x = 1;
    // columns x − 1 ..= x + 8 must exist
    while x + 9 <= w {
        let c = _mm256_loadu_ps(cur.as_ptr().add(x));
        let (mut hi, mut lo) = (c, c);
        for r in rows {
            for v in [
                _mm256_loadu_ps(r.add(x - 1)),
                _mm256_loadu_ps(r.add(x)),
                _mm256_loadu_ps(r.add(x + 1)),
            ] {
                hi = _mm256_max_ps(v, hi);
                lo = _mm256_min_ps(v, lo);
            }
        }
        // max − c and c − min are the largest differences, rounded like each |v − c|
        let m = _mm256_or_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(_mm256_sub_ps(hi, c), pi),
            _mm256_cmp_ps::<_CMP_GE_OQ>(_mm256_sub_ps(c, lo), pi),
        );
        store_mask8(f.add(x), m);
        x += 8;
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

    fn worst<const N: usize>(c: &[f32; N]) -> f64 {
        if !super::super::has_avx2_fma() {
            eprintln!("no AVX2 + FMA on this CPU: skipped");
            return 0.0;
        }
        let mut worst = 0f64;
        let mut ys = Vec::new();
        let mut xs = Vec::new();
        for i in 0..80_000 {
            let t = (i as f64 / 80_000.0) * 2.0 * std::f64::consts::PI - std::f64::consts::PI;
            for r in [0.7f64, 1.0, 150.0, 3e4] {
                ys.push((r * t.sin()) as f32);
                xs.push((r * t.cos()) as f32);
            }
        }
        // the axes, the diagonals and integer inputs like the kernels see
        for (y, x) in [
            (0.0f32, 1.0f32),
            (1.0, 0.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
        ] {
            ys.push(y);
            xs.push(x);
        }
        for a in -40i32..=40 {
            for b in -40i32..=40 {
                ys.push(SQRT3 * a as f32);
                xs.push(b as f32);
            }
        }
        let mut out = [0f32; 8];
        for (yc, xc) in ys.chunks_exact(8).zip(xs.chunks_exact(8)) {
            // SAFETY: AVX2 and FMA are present (checked above); the chunks hold 8 floats.
            unsafe {
                let r = atan2_8(
                    _mm256_loadu_ps(yc.as_ptr()),
                    _mm256_loadu_ps(xc.as_ptr()),
                    c,
                );
                _mm256_storeu_ps(out.as_mut_ptr(), r);
            }
            for k in 0..8 {
                let want = (yc[k] as f64).atan2(xc[k] as f64);
                let d = (out[k] as f64 - want).abs();
                worst = worst.max(d.min((d - 2.0 * std::f64::consts::PI).abs()));
            }
        }
        worst
    }

    #[test]
    fn simd_far_flags_equal_the_portable_ones() {
        if !super::super::has_avx2_fma() {
            eprintln!("no AVX2 + FMA on this CPU: skipped");
            return;
        }
        // phase-like rows with NaNs, whole-period jumps, values exactly π apart and ±0
        let mut state = 0x1234_5678_9abc_def0u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for w in [1usize, 2, 3, 8, 9, 10, 17, 64, 641] {
            for _ in 0..50 {
                let mut row = || -> Vec<f32> {
                    (0..w)
                        .map(|x| match next() % 16 {
                            0 => f32::NAN,
                            1 => x as f32 * 0.1 + TWO_PI,
                            2 => x as f32 * 0.1 + PI,
                            3 => -0.0,
                            4 => 0.0,
                            _ => x as f32 * 0.1 + (next() % 1000) as f32 * 1e-3,
                        })
                        .collect()
                };
                let (up, cur, dn) = (row(), row(), row());
                let (mut a, mut b) = (vec![7u8; w], vec![7u8; w]);
                // SAFETY: AVX2 and FMA are present (checked above); the rows have w floats.
                unsafe { far_flags(&up, &cur, &dn, &mut a) };
                super::super::far_flags_generic(&up, &cur, &dn, &mut b);
                assert_eq!(a, b, "w = {w}\nup {up:?}\ncur {cur:?}\ndn {dn:?}");
            }
        }
    }

    #[test]
    fn simd_atan2_errors_are_below_the_stated_bounds() {
        let (fine, coarse) = (worst(&ATAN_FINE), worst(&ATAN_COARSE));
        eprintln!("atan2_8 worst error: fine {fine:e} rad, coarse {coarse:e} rad");
        assert!(fine <= 2e-6, "fine: {fine:e} rad");
        assert!(coarse <= 8.5e-5, "coarse: {coarse:e} rad");
    }
}
