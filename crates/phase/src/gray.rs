//! Gray-code decoding and Gray code + phase-shift unwrapping (scalar kernels).
//!
//! A [`GrayCodeGroup`] codes the index `j` of the cell of `W` projector pixels containing the
//! coordinate `c` (cell `j` covers `[jW − ½, (j+1)W − ½)`). Each bit `p` is read from its image
//! `I` against its inverse `I⁻` (or a threshold `θ`: a fixed level or the midpoint of the white
//! and black references) as the signed contrast
//!
//! ```text
//! s_p = ±(I − I⁻)   or   ±(I − θ)          (sign: + when white shows a 1)
//! bit_p = [s_p > 0],   word = Σ bit_p 2^p,   j = decode(word)
//! ```
//!
//! `|s_p|` (DN) is the bit's margin. Next to a cell edge the bit that flips there has a small
//! margin and may be read wrongly, so **code reliability** is judged on every bit *except* the
//! bits that flip at the nearer of the cell's two edges (the weaker edge): a pixel is reliable
//! when all of those are at least `min_code_contrast`.
//!
//! # Fringe order of the coarsest phase group (period `T`, wrapped phase `φ = 2πf`, `f ∈ [0,1)`)
//!
//! * **Cell at most half the period** (`W ≤ T/2`): the cell centre `c₀ = (j + ½)W − ½` is within
//!   `W/2` of the truth, and a misread into the neighbouring cell next to an edge moves it by
//!   little more than `W/2` again — inside the `T/2` that rounding tolerates — so
//!   `n = round(c₀/T − f)`.
//! * **Cell equal to the period** (`W = T`, code edges ½ px before the fringe wraps; the most
//!   common industrial layout): the code alone is ambiguous exactly where the phase wraps.
//!   First the order consistent with a correctly read cell, `n₀ = round(c₀/T − f)` as above,
//!   which puts the pixel at `c = (n₀ + f)·T` inside cell `j` (this resolves the ½ px between
//!   a code edge at `jW − ½` and the wrap at `jT`). Then the **half-period correction** for a
//!   code read across the edge the pixel is next to: a misread moves the cell by one across
//!   the edge whose bit was marginal, and leaves `c` next to the *other* edge of the decoded
//!   cell. So
//!   - `c` within `W/4` of the cell's left edge, and the right edge `j|j+1` weak and weaker
//!     than the left one: the code was read one cell early, `n = n₀ + 1`;
//!   - `c` within `W/4` of the right edge, and the left edge `j−1|j` weak and weaker than the
//!     right one: `n = n₀ − 1`;
//!   - otherwise `n = n₀`;
//!
//!   where an edge's strength is the smallest margin among the bits that flip across it (one bit
//!   for the reflected code), an edge outside the code (the projector border) is as strong as
//!   the pixel's strongest bit, and an edge is weak when its strength is below half of that
//!   strongest bit: a misread can only happen inside the blurred zone of an edge, and away from
//!   every edge both strengths are the full contrast, where comparing them would only compare
//!   noise.
//!
//! The absolute phase of that group is then `Φ = 2π (n + f)`.

use fringecast_core::GrayCodeGroup;

/// Largest number of code bits.
pub const MAX_BITS: usize = 24;

/// The bits of one pixel: signed contrasts by bit position (`s[p] > 0` ⇔ bit `p` is 1).
#[derive(Clone, Copy, Debug)]
pub struct CodeReading {
    pub contrast: [f32; MAX_BITS],
    pub bits: usize,
}

impl CodeReading {
    /// The code word.
    #[inline]
    pub fn word(&self) -> u32 {
        let mut w = 0u32;
        for p in 0..self.bits {
            if self.contrast[p] > 0.0 {
                w |= 1 << p;
            }
        }
        w
    }

    /// The smallest margin among the bits set in `mask`; `+∞` for an empty mask.
    #[inline]
    pub fn margin_of(&self, mask: u32) -> f32 {
        let mut m = f32::INFINITY;
        for p in 0..self.bits {
            if mask >> p & 1 == 1 {
                m = m.min(self.contrast[p].abs());
            }
        }
        m
    }
}

/// The largest margin among the pixel's bits (its full code contrast).
#[inline]
fn strongest(r: &CodeReading) -> f32 {
    r.contrast[..r.bits].iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// Per-group constants for reading codes.
#[derive(Clone, Debug)]
pub struct CodeTable {
    pub group: GrayCodeGroup,
    /// For each bit position: (image index of the bit, image index of its inverse).
    slots: Vec<(usize, Option<usize>)>,
    /// +1 when white shows a 1 in the non-inverse image, else −1.
    sign: f32,
}

impl CodeTable {
    /// The table of a validated group.
    pub fn new(group: &GrayCodeGroup) -> Self {
        let mut slots = vec![(0, None); group.bits];
        for k in 0..group.image_count() {
            let (p, inv) = group.image_bit(k);
            if inv {
                slots[p].1 = Some(k);
            } else {
                slots[p].0 = k;
            }
        }
        let sign = if group.polarity == fringecast_core::Polarity::WhiteIsZero {
            -1.0
        } else {
            1.0
        };
        Self {
            group: group.clone(),
            slots,
            sign,
        }
    }

    /// Read the bits of one pixel: `value(k)` is image `k` of the group at the pixel and
    /// `threshold` the decision level when the group has no inverse images.
    #[inline]
    pub fn read(&self, value: impl Fn(usize) -> f32, threshold: f32) -> CodeReading {
        let mut contrast = [0f32; MAX_BITS];
        for (p, &(k, inv)) in self.slots.iter().enumerate() {
            let d = match inv {
                Some(ki) => value(k) - value(ki),
                None => value(k) - threshold,
            };
            contrast[p] = self.sign * d;
        }
        CodeReading {
            contrast,
            bits: self.group.bits,
        }
    }

    /// The bits that flip between cells `a` and `a + 1`.
    #[inline]
    pub fn edge_bits(&self, a: u32) -> u32 {
        self.group.encode(a) ^ self.group.encode(a + 1)
    }

    /// Strength of the edge between cells `a` and `a + 1`; an edge outside the code (the
    /// projector border) counts as strong as the strongest bit.
    #[inline]
    fn edge_strength(&self, r: &CodeReading, a: i64) -> f32 {
        if a < 0 || a + 1 >= self.group.cells() as i64 {
            strongest(r)
        } else {
            r.margin_of(self.edge_bits(a as u32))
        }
    }

    /// The decoded cell and its reliability: the smallest margin among the bits that do not
    /// flip at the cell's weaker edge.
    #[inline]
    pub fn cell(&self, r: &CodeReading) -> (u32, f32) {
        let j = self.group.decode(r.word());
        let j = j.min((self.group.cells() - 1) as u32);
        let left = self.edge_strength(r, j as i64 - 1);
        let right = self.edge_strength(r, j as i64);
        let all = if self.group.bits >= 32 {
            u32::MAX
        } else {
            (1u32 << self.group.bits) - 1
        };
        let skip = if left <= right {
            if j == 0 {
                0
            } else {
                self.edge_bits(j - 1)
            }
        } else if (j as u64) + 1 < self.group.cells() {
            self.edge_bits(j)
        } else {
            0
        };
        (j, r.margin_of(all & !skip))
    }

    /// The fringe order `n` of a phase group of period `period` at a pixel with fraction
    /// `f = φ/2π ∈ [0, 1)` and the code reading `r` decoded to cell `j`; `aligned` when the
    /// cell width equals the period (see the module docs).
    #[inline]
    pub fn fringe_order(&self, r: &CodeReading, j: u32, f: f32, period: f64, aligned: bool) -> i64 {
        let w = self.group.cell_width;
        let c0 = self.cell_centre(j);
        let n0 = (c0 / period - f as f64).round() as i64;
        if !aligned {
            return n0;
        }
        let j = j as i64;
        let c = (n0 as f64 + f as f64) * period;
        let (left, right) = (j as f64 * w - 0.5, (j + 1) as f64 * w - 0.5);
        let weak = 0.5 * strongest(r);
        let (sl, sr) = (self.edge_strength(r, j - 1), self.edge_strength(r, j));
        if c - left < 0.25 * w && sr < weak && sr < sl {
            n0 + 1
        } else if right - c < 0.25 * w && sl < weak && sl < sr {
            n0 - 1
        } else {
            n0
        }
    }

    /// The coordinate of the centre of cell `j`.
    #[inline]
    pub fn cell_centre(&self, j: u32) -> f64 {
        (j as f64 + 0.5) * self.group.cell_width - 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fringecast_core::{BitOrder, CodeKind, FringeAxis, InverseLayout, Polarity};

    fn read_at(t: &CodeTable, c: f64, blur_bit: Option<(usize, f32)>) -> CodeReading {
        let g = &t.group;
        let mut r = t.read(|k| g.value(k, c) as f32 * 200.0, 100.0);
        if let Some((p, v)) = blur_bit {
            r.contrast[p] = v;
        }
        r
    }

    #[test]
    fn every_layout_decodes_every_cell() {
        for code in [CodeKind::Reflected, CodeKind::Binary] {
            for order in [BitOrder::MsbFirst, BitOrder::LsbFirst] {
                for inverse in [
                    InverseLayout::None,
                    InverseLayout::Interleaved,
                    InverseLayout::Block,
                ] {
                    for polarity in [Polarity::WhiteIsOne, Polarity::WhiteIsZero] {
                        let g = fringecast_core::GrayCodeGroup {
                            code,
                            bit_order: order,
                            inverse,
                            polarity,
                            threshold: None,
                            ..fringecast_core::GrayCodeGroup::new(FringeAxis::X, 5, 7.0)
                        };
                        let t = CodeTable::new(&g);
                        for j in 0..32u32 {
                            let c = j as f64 * 7.0 + 3.0;
                            let r = read_at(&t, c, None);
                            let (cell, rel) = t.cell(&r);
                            assert_eq!(cell, j, "{code:?} {order:?} {inverse:?} {polarity:?}");
                            assert!(rel >= 99.0);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn half_period_correction_fixes_misreads_at_edges() {
        // cell = period = 10 px; a pixel just after the wrap at c = 50 whose flipping bit was
        // read on the wrong side (cell 4 instead of 5) comes back as order 5.
        let g = fringecast_core::GrayCodeGroup::new(FringeAxis::X, 4, 10.0);
        let t = CodeTable::new(&g);
        for (c, want) in [(50.2f64, 5i64), (49.6, 4), (55.0, 5), (44.0, 4)] {
            let f = (c / 10.0).rem_euclid(1.0) as f32;
            // the nearest code edge lies between cells b − 1 and b
            let b = ((c + 0.5) / 10.0).round() as u32;
            let p = t.edge_bits(b - 1).trailing_zeros() as usize;
            for wrong in [false, true] {
                let mut r = read_at(&t, c, None);
                // the flipping bit is marginal, and maybe on the wrong side
                let s = r.contrast[p].signum() * 2.0;
                r.contrast[p] = if wrong { -s } else { s };
                let (j, rel) = t.cell(&r);
                assert!(rel >= 99.0, "reliability ignores the edge bit");
                let n = t.fringe_order(&r, j, f, 10.0, true);
                if (0.25..=0.75).contains(&f) {
                    if !wrong {
                        assert_eq!(n, want);
                    }
                } else {
                    assert_eq!(n, want, "c = {c}, misread {wrong}: cell {j}");
                }
            }
        }
        // away from every edge both edges are at full contrast: noise that makes one of them
        // a little weaker must not move the order (the virtual rig's 12 % regression)
        for (c, want) in [(51.5f64, 5i64), (52.4, 5), (47.6, 4), (57.9, 5), (41.9, 4)] {
            let f = (c / 10.0).rem_euclid(1.0) as f32;
            let j = ((c + 0.5) / 10.0).floor() as u32;
            for (dp, dn) in [(0.0f32, -3.0f32), (-3.0, 0.0)] {
                let mut r = read_at(&t, c, None);
                let (pp, pn) = (
                    t.edge_bits(j - 1).trailing_zeros() as usize,
                    t.edge_bits(j).trailing_zeros() as usize,
                );
                r.contrast[pp] += dp * r.contrast[pp].signum();
                r.contrast[pn] += dn * r.contrast[pn].signum();
                let (jj, _) = t.cell(&r);
                assert_eq!(jj, j);
                assert_eq!(t.fringe_order(&r, jj, f, 10.0, true), want, "c = {c}");
            }
        }
        // half-width cells: plain rounding
        let g = fringecast_core::GrayCodeGroup::new(FringeAxis::X, 5, 5.0);
        let t = CodeTable::new(&g);
        for c in [0.0f64, 4.4, 4.6, 9.9, 10.1, 77.3, 149.0] {
            let f = (c / 10.0).rem_euclid(1.0) as f32;
            let r = read_at(&t, c, None);
            let (j, _) = t.cell(&r);
            assert_eq!(
                t.fringe_order(&r, j, f, 10.0, false),
                (c / 10.0).floor() as i64
            );
            // a misread into the neighbouring cell still rounds right
            for jj in [j.saturating_sub(1), j + 1] {
                if (t.cell_centre(jj) - c).abs() < 4.9 {
                    assert_eq!(
                        t.fringe_order(&r, jj, f, 10.0, false),
                        (c / 10.0).floor() as i64
                    );
                }
            }
        }
    }
}
