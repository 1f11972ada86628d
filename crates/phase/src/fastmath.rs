//! Branch-free `f32` math that compilers vectorise, each with a stated error bound checked
//! against `std` in the tests.

use std::f32::consts::{FRAC_PI_2, PI};

/// `atan2(y, x)` in `(−π, π]` by an odd minimax polynomial on `[0, 1]` (Abramowitz & Stegun
/// 4.4.49, |ε| ≤ 2·10⁻⁸ in exact arithmetic) and octant reduction, written without branches so
/// that loops over it vectorise.
///
/// **Maximum error: 4·10⁻⁷ rad** against `f64::atan2` (tested over a dense grid including
/// the axes and the diagonals). `atan2_fast(0, 0)` is 0; NaN inputs give NaN.
#[inline(always)]
pub fn atan2_fast(y: f32, x: f32) -> f32 {
    let ax = x.abs();
    let ay = y.abs();
    let mx = ax.max(ay);
    let mn = ax.min(ay);
    // mx == 0 → 0/0: guard with a tiny denominator (result then 0)
    let a = mn / mx.max(f32::MIN_POSITIVE);
    let s = a * a;
    // plain multiply-adds (no `mul_add`): identical results with and without FMA hardware
    let p = -0.002_866_225_7_f32;
    let p = p * s + 0.016_165_737;
    let p = p * s - 0.042_909_615;
    let p = p * s + 0.075_289_64;
    let p = p * s - 0.106_562_64;
    let p = p * s + 0.142_089;
    let p = p * s - 0.199_935_51;
    let p = p * s + 0.333_331_47;
    // atan(a) = a − a·s·p
    let r = a - a * s * p;
    let r = if ay > ax { FRAC_PI_2 - r } else { r };
    let r = if x < 0.0 { PI - r } else { r };
    let r = if y.is_sign_negative() && !(y == 0.0 && x >= 0.0) {
        -r
    } else {
        r
    };
    // keep NaN
    if y.is_nan() || x.is_nan() {
        f32::NAN
    } else {
        r
    }
}

/// `(sin x, cos x)` for `|x| ≤ 10⁴` by quadrant reduction (three-part Cody–Waite `π/2`) and
/// the Cephes minimax polynomials on `[−π/4, π/4]`, written without branches so that loops
/// over it vectorise.
///
/// **Maximum error: 4·10⁻⁷** against `f64` (tested over `[−100, 100]`, where the codec uses
/// it, and at random points up to 10⁴, where the reduction's error grows to ~10⁻⁶). NaN gives
/// NaN.
#[inline(always)]
pub fn sin_cos_fast(x: f32) -> (f32, f32) {
    const TWO_OVER_PI: f32 = std::f32::consts::FRAC_2_PI;
    // π/2 = A + B + C with A exact in 8 bits, so q·A is exact for |q| < 2¹⁵
    const A: f32 = 1.570_312_5;
    const B: f32 = 4.837_513e-4;
    const C: f32 = 7.549_79e-8;
    let q = (x * TWO_OVER_PI).round_ties_even();
    let r = ((x - q * A) - q * B) - q * C;
    let r2 = r * r;
    let sin_r = r + r * r2 * (-1.666_665_5e-1 + r2 * (8.332_161e-3 + r2 * -1.951_529_6e-4));
    let cos_r =
        1.0 - 0.5 * r2 + r2 * r2 * (4.166_664_6e-2 + r2 * (-1.388_731_6e-3 + r2 * 2.443_315_7e-5));
    // The quadrant's low bits without a float → int cast (a saturating cast stays scalar in
    // vectorised loops): q is an integer with |q| < 2²², so q + 1.5·2²³ is exact and its low
    // mantissa bits are 2²² + q, which has q's low two bits. A NaN or ∞ gives some bits, but
    // then r is NaN and so are both results.
    let qi = (q + 12_582_912.0).to_bits() as i32;
    let swap = qi & 1 != 0;
    let (s, c) = if swap { (cos_r, sin_r) } else { (sin_r, cos_r) };
    let s = if qi & 2 != 0 { -s } else { s };
    let c = if (qi + 1) & 2 != 0 { -c } else { c };
    (s, c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn err(y: f32, x: f32) -> f64 {
        let want = (y as f64).atan2(x as f64);
        let got = atan2_fast(y, x) as f64;
        let d = (got - want).abs();
        // −π and π are the same angle
        d.min((d - 2.0 * std::f64::consts::PI).abs())
    }

    #[test]
    fn dense_grid_error_is_below_the_stated_bound() {
        let mut worst = 0f64;
        for i in 0..20_000 {
            let t = (i as f64 / 20_000.0) * 2.0 * std::f64::consts::PI - std::f64::consts::PI;
            for r in [1e-3f64, 0.7, 1.0, 150.0, 3e4] {
                worst = worst.max(err((r * t.sin()) as f32, (r * t.cos()) as f32));
            }
        }
        for (y, x) in [
            (0.0, 1.0),
            (1.0, 0.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
            (1.0, -1.0),
            (-3.0, 3.0),
        ] {
            worst = worst.max(err(y, x));
        }
        assert!(worst <= 4e-7, "max error {worst:e} rad");
        assert_eq!(atan2_fast(0.0, 0.0), 0.0);
        assert!(atan2_fast(f32::NAN, 1.0).is_nan());
    }

    fn sc_err(x: f32) -> f64 {
        let (s, c) = sin_cos_fast(x);
        let (ws, wc) = (x as f64).sin_cos();
        (s as f64 - ws).abs().max((c as f64 - wc).abs())
    }

    #[test]
    fn sin_cos_dense_grid_error_is_below_the_stated_bound() {
        let mut worst = 0f64;
        for i in -2_000_000..=2_000_000 {
            worst = worst.max(sc_err(i as f32 * 5e-5));
        }
        for k in -64..=64 {
            // the quadrant boundaries
            let x = (k as f64 * std::f64::consts::FRAC_PI_2) as f32;
            for d in [-1e-6f32, 0.0, 1e-6] {
                worst = worst.max(sc_err(x + d));
            }
        }
        assert!(worst <= 4e-7, "max error {worst:e}");
        for x in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            let (s, c) = sin_cos_fast(x);
            assert!(s.is_nan() && c.is_nan(), "{x}: {s} {c}");
        }
    }

    proptest! {
        #[test]
        fn sin_cos_random_inputs_within_bound(x in -1e4f32..1e4) {
            prop_assert!(sc_err(x) <= 2e-6, "{x}: {}", sc_err(x));
        }

        #[test]
        fn random_inputs_within_bound(y in -1e4f32..1e4, x in -1e4f32..1e4) {
            prop_assume!(x != 0.0 || y != 0.0);
            prop_assert!(err(y, x) <= 4e-7, "{y} {x}: {}", err(y, x));
        }
    }
}
