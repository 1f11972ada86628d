//! Phase-error compensation for non-sinusoidal fringes (projector gamma, defocused binary
//! patterns).
//!
//! An `N`-step phase computed from fringes that are not pure sinusoids carries a periodic error
//! `Δφ(φ)` — for three steps and a gamma projector mostly the third harmonic, a ripple three
//! (or six) times per fringe. Following the look-up-table approach of Zhang & Huang
//! ("Phase error compensation for a 3-D shape measurement system based on the phase-shifting
//! method", *Opt. Eng.* 46(6), 063601, 2007) and Zhang & Yau ("Generic nonsinusoidal phase
//! error correction for three-dimensional shape measurement using a digital video projector",
//! *Appl. Opt.* 46(1), 36–43, 2007), the error is removed with a table indexed by the measured
//! wrapped phase. The table is either
//!
//! * **calibrated**: built once with [`PhaseLut::from_phase`] from a capture of a flat board (or
//!   any scene spanning many fringes) and reused ([`Compensation::Lut`]); or
//! * **self-calibrated** per frame ([`Compensation::SelfCalibrated`]): the same construction on
//!   the frame's own phase. It rests on the true phase being uniformly distributed over a
//!   period across the modulated pixels (true when the scene spans many fringes), so that the
//!   measured phase's cumulative distribution `F` gives the correction, `φ' = 2π F(φ) + κ`,
//!   with `κ` making the mean correction zero.
//!
//! The correction is monotonic and periodic, applied to the finest phase-shift group of each
//! axis (the one that sets the accuracy; coarser levels only pick fringe orders).

use std::f32::consts::PI;

const TWO_PI: f32 = 2.0 * PI;

/// Most bins of a phase table.
pub const MAX_BINS: usize = 65536;

/// Largest text form of a phase table accepted by [`PhaseLut::parse`] (bytes).
pub const MAX_TEXT: usize = 4 << 20;

/// A periodic phase correction table over `[0, 2π)`.
#[derive(Clone, Debug, PartialEq)]
pub struct PhaseLut {
    /// Corrected phase at the bin edges `2π k / n`, `k = 0 … n` (the last is the first + 2π).
    table: Vec<f32>,
}

/// Which correction the decoder applies.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum Compensation {
    /// None.
    #[default]
    None,
    /// A table built from each frame's own phase.
    SelfCalibrated,
    /// A calibrated table.
    Lut(PhaseLut),
}

impl PhaseLut {
    /// Build the table from a wrapped phase map (any range; taken modulo 2π) over the pixels
    /// `use_pixel` accepts, with `bins` bins (16 to 65536). `None` with fewer than `50 · bins`
    /// pixels or an empty bin (the phase does not cover the period evenly enough).
    pub fn from_phase(
        phase: &[f32],
        use_pixel: impl Fn(usize) -> bool,
        bins: usize,
    ) -> Option<Self> {
        if !(16..=65536).contains(&bins) {
            return None;
        }
        let mut hist = vec![0u64; bins];
        let mut n = 0u64;
        for (i, &p) in phase.iter().enumerate() {
            if !p.is_finite() || !use_pixel(i) {
                continue;
            }
            let u = p.rem_euclid(TWO_PI);
            let b = ((u / TWO_PI * bins as f32) as usize).min(bins - 1);
            hist[b] += 1;
            n += 1;
        }
        if n < 50 * bins as u64 || hist.contains(&0) {
            return None;
        }
        let mut table = Vec::with_capacity(bins + 1);
        let mut acc = 0u64;
        table.push(0.0f32);
        for h in &hist {
            acc += h;
            table.push((TWO_PI as f64 * acc as f64 / n as f64) as f32);
        }
        // κ: zero mean correction over the period
        let mut mean = 0f64;
        for (k, t) in table[..bins].iter().enumerate() {
            let centre = (k as f64 + 0.5) / bins as f64 * TWO_PI as f64;
            let tc = 0.5 * (*t as f64 + table[k + 1] as f64);
            mean += tc - centre;
        }
        let kappa = (mean / bins as f64) as f32;
        for t in &mut table {
            *t -= kappa;
        }
        Some(Self { table })
    }

    /// The corrected phase of `p` (same 2π branch as `p`).
    #[inline]
    pub fn correct(&self, p: f32) -> f32 {
        if !p.is_finite() {
            return p;
        }
        let n = self.table.len() - 1;
        let u = p.rem_euclid(TWO_PI);
        let base = p - u;
        let x = u / TWO_PI * n as f32;
        let k = (x as usize).min(n - 1);
        let f = x - k as f32;
        base + self.table[k] * (1.0 - f) + self.table[k + 1] * f
    }

    /// Correct a phase map in place.
    pub fn apply(&self, phase: &mut [f32]) {
        for p in phase {
            *p = self.correct(*p);
        }
    }

    /// The corrected phases at the bin edges `2πk/n`, `k = 0 … n`.
    pub fn table(&self) -> &[f32] {
        &self.table
    }

    /// A table from its corrected phases at the bin edges `2πk/n`, `k = 0 … n` (`n` from 16 to
    /// 65536): every value finite, non-decreasing, within π of its edge, the last 2π above the
    /// first (to 10⁻³ rad). The message says which value breaks which rule.
    pub fn from_table(table: Vec<f32>) -> Result<Self, String> {
        let n = table.len().saturating_sub(1);
        if !(16..=MAX_BINS).contains(&n) {
            return Err(format!(
                "{} table values, expected bins + 1 with 16 to {MAX_BINS} bins",
                table.len()
            ));
        }
        for (k, &t) in table.iter().enumerate() {
            if !t.is_finite() {
                return Err(format!("value {k} is not a finite number"));
            }
            let edge = TWO_PI * k as f32 / n as f32;
            if (t - edge).abs() > PI {
                return Err(format!(
                    "value {k} is {t}, more than π from its bin edge {edge:.6} (a correction must \
                     be below half a period)"
                ));
            }
            if k > 0 && t < table[k - 1] {
                return Err(format!(
                    "value {k} ({t}) is below value {} ({}): expected a non-decreasing table",
                    k - 1,
                    table[k - 1]
                ));
            }
        }
        if ((table[n] - table[0]) - TWO_PI).abs() > 1e-3 {
            return Err(format!(
                "the last value minus the first is {}, expected 2π (the table is periodic)",
                table[n] - table[0]
            ));
        }
        Ok(Self { table })
    }

    /// Parse the text form ([`Self::to_text`], specified in docs/phase-lut.md): a first line
    /// `fringecast-phase-lut 1`, a line `bins N`, then the `N + 1` corrected phases (radians),
    /// whitespace-separated; `#` starts a comment to the end of its line. At most
    /// [`MAX_TEXT`] bytes; any other content is refused with a message saying what was
    /// expected.
    pub fn parse(text: &str) -> Result<Self, String> {
        if text.len() > MAX_TEXT {
            return Err(format!(
                "{} bytes, expected at most {MAX_TEXT} for a phase table",
                text.len()
            ));
        }
        let mut tokens = text
            .lines()
            .map(|l| l.split('#').next().unwrap_or(""))
            .flat_map(str::split_whitespace);
        match (tokens.next(), tokens.next()) {
            (Some("fringecast-phase-lut"), Some("1")) => {}
            (Some("fringecast-phase-lut"), Some(v)) => {
                return Err(format!("version {v}, expected 1 (fringecast-phase-lut 1)"))
            }
            _ => {
                return Err(
                    "not a phase table: expected the first line \"fringecast-phase-lut 1\"".into(),
                )
            }
        }
        let bins = match (tokens.next(), tokens.next()) {
            (Some("bins"), Some(n)) => n
                .parse::<usize>()
                .ok()
                .filter(|n| (16..=MAX_BINS).contains(n))
                .ok_or_else(|| {
                    format!("bins is {n:?}, expected a whole number from 16 to {MAX_BINS}")
                })?,
            _ => return Err("expected \"bins N\" after the first line".into()),
        };
        let mut table = Vec::with_capacity(bins + 1);
        for t in tokens {
            if table.len() > bins {
                return Err(format!(
                    "more than bins + 1 = {} values, expected exactly that many",
                    bins + 1
                ));
            }
            let v: f32 = t
                .parse()
                .map_err(|_| format!("value {} is {t:?}, expected a number", table.len()))?;
            table.push(v);
        }
        if table.len() != bins + 1 {
            return Err(format!(
                "{} values, expected bins + 1 = {}",
                table.len(),
                bins + 1
            ));
        }
        Self::from_table(table)
    }

    /// The text form read by [`Self::parse`] (values seven decimals: within 10⁻⁷ rad of the table).
    pub fn to_text(&self) -> String {
        let mut s = format!(
            "fringecast-phase-lut 1\n# corrected wrapped phase (rad) at the bin edges 2πk/bins\nbins {}\n",
            self.table.len() - 1
        );
        for t in &self.table {
            s.push_str(&format!("{t:.7}\n"));
        }
        s
    }

    /// The largest correction (radians) the table makes.
    pub fn max_correction(&self) -> f32 {
        let n = self.table.len() - 1;
        self.table
            .iter()
            .enumerate()
            .map(|(k, t)| (t - TWO_PI * k as f32 / n as f32).abs())
            .fold(0.0, f32::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_distorted_uniform_phase_is_straightened() {
        // true phase uniform over many periods, measured with a third-harmonic error
        let err = |t: f32| 0.08 * (3.0 * t).sin() + 0.03 * (3.0 * t).cos();
        // exactly 25 periods, so the true phase is uniform over one
        let step = TWO_PI * 25.0 / 200_000.0;
        let truth: Vec<f32> = (0..200_000).map(|i| i as f32 * step - 40.0).collect();
        let measured: Vec<f32> = truth.iter().map(|&t| t + err(t)).collect();
        let lut = PhaseLut::from_phase(&measured, |_| true, 512).unwrap();
        assert!(
            (lut.max_correction() - 0.085).abs() < 0.02,
            "{}",
            lut.max_correction()
        );
        let (mut before, mut after) = (0f64, 0f64);
        for (&t, &m) in truth.iter().zip(&measured) {
            before = before.max((m - t).abs() as f64);
            after = after.max((lut.correct(m) - t).abs() as f64);
        }
        assert!(before > 0.08 && after < 0.01, "{before} → {after}");
        // too few pixels: no table
        assert!(PhaseLut::from_phase(&measured[..1000], |_| true, 512).is_none());
        assert!(PhaseLut::from_phase(&measured, |_| true, 4).is_none());
    }

    #[test]
    fn the_text_form_round_trips_and_bad_tables_are_refused() {
        let err = |t: f32| 0.08 * (3.0 * t).sin();
        let step = TWO_PI * 25.0 / 200_000.0;
        let measured: Vec<f32> = (0..200_000)
            .map(|i| {
                let t = i as f32 * step;
                t + err(t)
            })
            .collect();
        let lut = PhaseLut::from_phase(&measured, |_| true, 256).unwrap();
        let text = lut.to_text();
        let back = PhaseLut::parse(&text).unwrap();
        assert_eq!(back.table().len(), 257);
        for (a, b) in back.table().iter().zip(lut.table()) {
            assert!((a - b).abs() < 1e-6, "{a} {b}");
        }
        // comments and any whitespace
        let spaced = text.replace('\n', "  \n\t# note\n");
        assert_eq!(PhaseLut::parse(&spaced).unwrap().table().len(), 257);
        // an identity table written by hand
        let mut id = String::from("fringecast-phase-lut 1\nbins 16\n");
        for k in 0..=16 {
            id.push_str(&format!("{} ", TWO_PI * k as f32 / 16.0));
        }
        let idl = PhaseLut::parse(&id).unwrap();
        assert!(idl.max_correction() < 1e-5);
        assert!((idl.correct(1.234) - 1.234).abs() < 1e-5);
        // bad input: each is refused with a message naming the rule
        let values = |v: &[f32]| {
            let mut s = String::from("fringecast-phase-lut 1\nbins 16\n");
            for x in v {
                s.push_str(&format!("{x}\n"));
            }
            s
        };
        let good: Vec<f32> = (0..=16).map(|k| TWO_PI * k as f32 / 16.0).collect();
        let mut nan = good.clone();
        nan[3] = f32::NAN;
        let mut down = good.clone();
        down[5] = down[4] - 0.01;
        let mut far = good.clone();
        far[8] += 3.5;
        let mut open = good.clone();
        open[16] += 0.1;
        let cases: Vec<(String, &str)> = vec![
            (String::new(), "first line"),
            ("P5\n16 16\n255\n".into(), "first line"),
            ("fringecast-phase-lut 2\nbins 16\n".into(), "version"),
            ("fringecast-phase-lut 1\n".into(), "bins N"),
            ("fringecast-phase-lut 1\nbins 8\n".into(), "16 to"),
            (
                "fringecast-phase-lut 1\nbins 99999999999999999999\n".into(),
                "16 to",
            ),
            ("fringecast-phase-lut 1\nbins -3\n".into(), "16 to"),
            (values(&good[..16]), "expected bins + 1"),
            (values(&[good.clone(), vec![7.0]].concat()), "more than"),
            (values(&nan), "finite"),
            (values(&down), "non-decreasing"),
            (values(&far), "more than π"),
            (values(&open), "periodic"),
            (values(&good).replace("0.3926", "0.39x26"), "a number"),
            ("x".repeat(MAX_TEXT + 1), "at most"),
        ];
        for (text, want) in cases {
            let e = PhaseLut::parse(&text).unwrap_err();
            assert!(e.contains(want), "{want:?} not in {e:?}");
        }
        // arbitrary bytes never panic
        let mut seed = 0x1234_5678u32;
        for len in 0..400 {
            let mut b = b"fringecast-phase-lut 1\nbins 16\n".to_vec();
            for _ in 0..len {
                seed ^= seed << 13;
                seed ^= seed >> 17;
                seed ^= seed << 5;
                let alphabet = b"0123456789.-e \n#x";
                b.push(alphabet[seed as usize % alphabet.len()]);
            }
            let _ = PhaseLut::parse(&String::from_utf8_lossy(&b));
        }
    }
}
