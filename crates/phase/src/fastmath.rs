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
    let p = p * s + 0.016_165_736_7;
    let p = p * s - 0.042_909_613_8;
    let p = p * s + 0.075_289_640_0;
    let p = p * s - 0.106_562_639_3;
    let p = p * s + 0.142_088_994_4;
    let p = p * s - 0.199_935_508_5;
    let p = p * s + 0.333_331_452_8;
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

    proptest! {
        #[test]
        fn random_inputs_within_bound(y in -1e4f32..1e4, x in -1e4f32..1e4) {
            prop_assume!(x != 0.0 || y != 0.0);
            prop_assert!(err(y, x) <= 4e-7, "{y} {x}: {}", err(y, x));
        }
    }
}
