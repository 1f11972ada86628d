//! The projector's images, prepared once when a sequence is loaded: gamma pre-compensation (a
//! 256-entry table) and conversion to the window's pixel format, so that showing an image is a
//! copy and nothing is allocated per frame.

use fringecast_core::Plane;

use crate::{RigError, Still};

/// The table that pre-compensates a projector gamma: `lut[v] = round(255 · (v / 255)^(1/γ))`.
/// `None` (or γ = 1) gives the identity. γ must be finite and positive.
pub fn gamma_lut(gamma: Option<f64>) -> Result<[u8; 256], RigError> {
    output_lut(gamma, [0, 255])
}

/// The projector's output table: gamma pre-compensation into the output range `levels = [lo,
/// hi]`, `lut[v] = lo + round((hi − lo) · (v / 255)^(1/γ))`. A range below full scale keeps
/// the brightest pattern samples under a camera's clipping level (a clipped sample makes its
/// pixel invalid) and the darkest above a projector's black floor. `lo < hi` is required.
pub fn output_lut(gamma: Option<f64>, levels: [u8; 2]) -> Result<[u8; 256], RigError> {
    let [lo, hi] = levels;
    if lo >= hi {
        return Err(RigError::Config(format!(
            "projector levels are [{lo}, {hi}], expected [low, high] with low < high (0–255)"
        )));
    }
    let g = match gamma {
        None => 1.0,
        Some(g) if g.is_finite() && g > 0.0 => g,
        Some(g) => {
            return Err(RigError::Config(format!(
                "projector gamma is {g}, expected a finite number above 0 (typically 1.8–2.6)"
            )))
        }
    };
    let mut lut = [0u8; 256];
    let span = f64::from(hi - lo);
    for (v, out) in lut.iter_mut().enumerate() {
        let x = v as f64 / 255.0;
        let y = if g == 1.0 { x } else { x.powf(1.0 / g) };
        *out = (f64::from(lo) + span * y).round().clamp(0.0, 255.0) as u8;
    }
    Ok(lut)
}

/// One grey level as a window pixel: softbuffer's `0x00RRGGBB` with R = G = B.
#[inline]
pub fn grey_pixel(v: u8) -> u32 {
    let v = u32::from(v);
    (v << 16) | (v << 8) | v
}

/// The images a window projector can show, in the window's pixel format, all of one size.
#[derive(Clone, Debug, PartialEq)]
pub struct Frames {
    width: usize,
    height: usize,
    patterns: Vec<Vec<u32>>,
    white: Vec<u32>,
    black: Vec<u32>,
}

impl Frames {
    /// Prepare `patterns` (all `width × height`, in sequence order) through the gamma table.
    pub fn new(
        width: usize,
        height: usize,
        patterns: &[Plane<u8>],
        lut: &[u8; 256],
    ) -> Result<Self, RigError> {
        let n = width * height;
        let mut out = Vec::with_capacity(patterns.len());
        for (k, p) in patterns.iter().enumerate() {
            if p.size() != (width, height) {
                return Err(RigError::Config(format!(
                    "pattern {k} is {}×{}, expected the projector size {width}×{height}",
                    p.width(),
                    p.height()
                )));
            }
            out.push(
                p.as_slice()
                    .iter()
                    .map(|&v| grey_pixel(lut[usize::from(v)]))
                    .collect::<Vec<u32>>(),
            );
        }
        Ok(Self {
            width,
            height,
            patterns: out,
            white: vec![grey_pixel(lut[255]); n],
            black: vec![grey_pixel(lut[0]); n],
        })
    }

    /// The image size (width, height).
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The number of patterns.
    pub fn pattern_count(&self) -> usize {
        self.patterns.len()
    }

    /// The pixels of a still (row-major, `width × height`), or an error naming the valid range.
    pub fn get(&self, what: Still) -> Result<&[u32], RigError> {
        match what {
            Still::White => Ok(&self.white),
            Still::Black => Ok(&self.black),
            Still::Pattern(k) => self.patterns.get(k).map(Vec::as_slice).ok_or_else(|| {
                RigError::Config(format!(
                    "pattern {k} asked for; the sequence has {} patterns (0 to {})",
                    self.patterns.len(),
                    self.patterns.len().saturating_sub(1)
                ))
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_gamma_and_gamma_one_are_the_identity() {
        for g in [None, Some(1.0)] {
            let lut = gamma_lut(g).unwrap();
            assert!(lut.iter().enumerate().all(|(v, &o)| usize::from(o) == v));
        }
    }

    #[test]
    fn gamma_table_matches_the_formula_and_keeps_the_ends() {
        let lut = gamma_lut(Some(2.2)).unwrap();
        assert_eq!(lut[0], 0);
        assert_eq!(lut[255], 255);
        // 255 · (128/255)^(1/2.2) = 186.08
        assert_eq!(lut[128], 186);
        assert!(lut.windows(2).all(|w| w[0] <= w[1]), "monotone");
        // pre-compensation brightens the mid-tones of a γ > 1 projector
        assert!(lut[1..255].iter().enumerate().all(|(i, &o)| o as usize > i));
    }

    #[test]
    fn bad_gamma_is_refused_with_the_value() {
        for g in [0.0, -2.0, f64::NAN, f64::INFINITY] {
            let e = gamma_lut(Some(g)).unwrap_err().to_string();
            assert!(e.contains("gamma") && e.contains("above 0"), "{e}");
        }
    }

    #[test]
    fn frames_are_grey_pixels_through_the_table() {
        let lut = gamma_lut(Some(2.0)).unwrap();
        let p = Plane::from_vec(3, 1, vec![0u8, 64, 255]).unwrap();
        let f = Frames::new(3, 1, &[p], &lut).unwrap();
        let px = f.get(Still::Pattern(0)).unwrap();
        assert_eq!(px[0], 0);
        let v = u32::from(lut[64]);
        assert_eq!(px[1], v << 16 | v << 8 | v);
        assert_eq!(px[2], 0x00ff_ffff);
        assert_eq!(f.get(Still::White).unwrap(), &[0x00ff_ffff; 3]);
        assert_eq!(f.get(Still::Black).unwrap(), &[0; 3]);
        let e = f.get(Still::Pattern(1)).unwrap_err().to_string();
        assert!(e.contains("pattern 1") && e.contains("1 patterns"), "{e}");
    }

    #[test]
    fn a_pattern_of_another_size_is_refused() {
        let lut = gamma_lut(None).unwrap();
        let p = Plane::new(4, 2, 0u8);
        let e = Frames::new(3, 2, &[p], &lut).unwrap_err().to_string();
        assert!(e.contains("4×2") && e.contains("3×2"), "{e}");
    }

    #[test]
    fn output_levels_map_the_ends_and_refuse_an_empty_range() {
        let lut = output_lut(None, [16, 240]).unwrap();
        assert_eq!((lut[0], lut[255]), (16, 240));
        assert!(lut.windows(2).all(|w| w[0] <= w[1]));
        assert_eq!(lut[128], (16.0f64 + 224.0 * 128.0 / 255.0).round() as u8);
        let g = output_lut(Some(2.2), [10, 200]).unwrap();
        assert_eq!((g[0], g[255]), (10, 200));
        assert_eq!(
            output_lut(None, [0, 255]).unwrap(),
            gamma_lut(None).unwrap()
        );
        for bad in [[200, 200], [201, 200]] {
            let e = output_lut(None, bad).unwrap_err().to_string();
            assert!(e.contains("levels") && e.contains("low < high"), "{e}");
        }
    }
}
