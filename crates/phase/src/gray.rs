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
//! The candidates are `c_n = (n + f)·T`; the decoded cell `j` covers `[L_j, R_j)` with
//! `L_j = jW − ½ + o` (`o` the code's `offset`) and centre `c₀`.
//!
//! * **Cell at most half the period** (`W ≤ T/2`, e.g. the complementary Gray code: one more
//!   bit than the fringes need): `n = round(c₀/T − f)`, the candidate nearest the centre, which
//!   is within `T/2`; a misread into the neighbouring cell next to an edge moves the centre by
//!   `W ≤ T/2`, still inside rounding. The code is **redundant** here: a correctly read pixel
//!   has `|c − c₀| ≤ W/2`, so a pixel with `|c − c₀|` beyond `W/2` plus a tolerance is
//!   *inconsistent* ([`CodeTable::consistent`]).
//! * **Cell equal to the period** (`W = T`, the usual industrial layout, with `o = 0` the code
//!   edges ½ px before the phase wraps, with `o = −T/2` half a period from them): the one
//!   candidate inside the decoded cell, `n₀ = round(c₀/T − f)` moved by ±1 when `c_{n₀}` falls
//!   outside `[L_j, R_j)` (which resolves the ½ px between a code edge and a wrap). The code is
//!   not redundant: a misread cell next to an edge gives a whole-period error, which no rule on
//!   one pixel's bit margins can see reliably (dark and bright stripes have unequal margins on
//!   real captures, so "the weaker edge" is often the wrong one). Those pixels are fixed by the
//!   **spatial order check** of [`crate::correspondence`]: a pixel within `W/8` of an edge of
//!   its cell takes the order that is continuous with the nearest pixels away from the edges
//!   (unless one of them agrees with its own).
//!
//! The absolute phase of that group is then `Φ = 2π (n + f)`.

use fringecast_core::GrayCodeGroup;

/// Largest number of code bits.
pub const MAX_BITS: usize = 24;

/// The bits (digits) of one pixel. Binary code: signed contrasts by bit position
/// (`contrast[p] > 0` ⇔ bit `p` is 1). N-ary code: the digit read at each position and its
/// margin (DN, ≥ 0) to the nearest decision level.
#[derive(Clone, Copy, Debug)]
pub struct CodeReading {
    pub contrast: [f32; MAX_BITS],
    /// N-ary digits (unused for a binary code).
    pub digit: [u8; MAX_BITS],
    pub bits: usize,
    /// Levels per digit (2 for a binary code).
    pub levels: u32,
}

impl CodeReading {
    /// The code word.
    #[inline]
    pub fn word(&self) -> u32 {
        if self.levels != 2 {
            let mut w = 0u32;
            let mut weight = 1u32;
            for p in 0..self.bits {
                w += self.digit[p] as u32 * weight;
                weight = weight.saturating_mul(self.levels);
            }
            return w;
        }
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
    /// `threshold` the decision level when the group has no inverse images. N-ary codes read
    /// each digit from `v = (value − threshold)/span + ½` (0 at the pixel's black level, 1 at its
    /// white level, `span` = white − black), the nearest of the levels `d/(N − 1)`; its margin is
    /// the distance (DN) to the nearest decision level between two digits.
    #[inline]
    pub fn read(&self, value: impl Fn(usize) -> f32, threshold: f32, span: f32) -> CodeReading {
        let mut contrast = [0f32; MAX_BITS];
        let mut digit = [0u8; MAX_BITS];
        let levels = self.group.levels as u32;
        if levels != 2 {
            let top = (levels - 1) as f32;
            for (p, &(k, _)) in self.slots.iter().enumerate() {
                let mut x = ((value(k) - threshold) / span + 0.5) * top;
                if self.sign < 0.0 {
                    x = top - x;
                }
                if !(span > 0.0 && x.is_finite()) {
                    // no decision possible: digit 0 with no margin (unreliable)
                    continue;
                }
                let d = x.round().clamp(0.0, top);
                let margin = if d == 0.0 {
                    0.5 - x
                } else if d == top {
                    x - (top - 0.5)
                } else {
                    0.5 - (x - d).abs()
                };
                digit[p] = d as u8;
                contrast[p] = margin.max(0.0) * span / top;
            }
            return CodeReading {
                contrast,
                digit,
                bits: self.group.bits,
                levels,
            };
        }
        for (p, &(k, inv)) in self.slots.iter().enumerate() {
            let d = match inv {
                Some(ki) => value(k) - value(ki),
                None => value(k) - threshold,
            };
            contrast[p] = self.sign * d;
        }
        CodeReading {
            contrast,
            digit,
            bits: self.group.bits,
            levels,
        }
    }

    /// The bits (digit positions) that change between cells `a` and `a + 1`.
    #[inline]
    pub fn edge_bits(&self, a: u32) -> u32 {
        let (x, y) = (self.group.encode(a), self.group.encode(a + 1));
        if self.group.levels == 2 {
            return x ^ y;
        }
        let mut m = 0u32;
        for p in 0..self.group.bits {
            if self.group.digit(x, p) != self.group.digit(y, p) {
                m |= 1 << p;
            }
        }
        m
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
    /// `f = φ/2π ∈ [0, 1)` whose code decoded to cell `j`; `aligned` when the cell width equals
    /// the period (see the module docs).
    #[inline]
    pub fn fringe_order(&self, j: u32, f: f32, period: f64, aligned: bool) -> i64 {
        let c0 = self.cell_centre(j);
        let n0 = (c0 / period - f as f64).round() as i64;
        if !aligned {
            return n0;
        }
        let c = (n0 as f64 + f as f64) * period;
        let (left, right) = (self.cell_start(j), self.cell_start(j + 1));
        if c < left {
            n0 + 1
        } else if c >= right {
            n0 - 1
        } else {
            n0
        }
    }

    /// Whether coordinate `c` agrees with decoded cell `j` when the code is redundant (cell at
    /// most half the period): within `W/2 + tol` of the cell centre, `tol` a quarter cell (less
    /// when the period leaves less room: misreads next to an edge stay inside it).
    #[inline]
    pub fn consistent(&self, j: u32, c: f64, period: f64) -> bool {
        let w = self.group.cell_width;
        let tol = (0.25 * w).min(0.9 * (period / 2.0 - w / 2.0)).max(0.5);
        (c - self.cell_centre(j)).abs() <= w / 2.0 + tol
    }

    /// The coordinate of the centre of cell `j`.
    #[inline]
    pub fn cell_centre(&self, j: u32) -> f64 {
        self.group.cell_centre(j)
    }

    /// The left (top) edge of cell `j`.
    #[inline]
    pub fn cell_start(&self, j: u32) -> f64 {
        self.group.cell_start(j as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fringecast_core::{BitOrder, CodeKind, FringeAxis, InverseLayout, Polarity};

    fn read_at(t: &CodeTable, c: f64, blur_bit: Option<(usize, f32)>) -> CodeReading {
        let g = &t.group;
        let mut r = t.read(|k| g.value(k, c) as f32 * 200.0, 100.0, 200.0);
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
    fn orders_are_the_candidate_inside_the_cell_and_redundant_codes_are_checked() {
        // cell = period = 10 px: the order puts the coordinate inside the decoded cell,
        // including the ½ px between a code edge (49.5) and the wrap (50)
        let g = fringecast_core::GrayCodeGroup::new(FringeAxis::X, 4, 10.0);
        let t = CodeTable::new(&g);
        for c in [49.6f64, 49.9, 50.2, 55.0, 44.0, 0.0, 159.4] {
            let f = (c / 10.0).rem_euclid(1.0) as f32;
            let r = read_at(&t, c, None);
            let (j, rel) = t.cell(&r);
            assert!(rel >= 99.0);
            assert_eq!(
                t.fringe_order(j, f, 10.0, true),
                (c / 10.0).floor() as i64,
                "{c}"
            );
            // a misread into the neighbouring cell moves the order by one: the spatial check
            // of the decoder, not this rule, repairs it
            if j > 0 {
                assert_eq!(
                    t.fringe_order(j - 1, f, 10.0, true),
                    (c / 10.0).floor() as i64 - 1,
                    "{c}"
                );
            }
        }
        // a shifted code (offset −T/2): cell j covers [10j − 5.5, 10j + 4.5)
        let g = fringecast_core::GrayCodeGroup {
            offset: -5.0,
            ..fringecast_core::GrayCodeGroup::new(FringeAxis::X, 5, 10.0)
        };
        let t = CodeTable::new(&g);
        for c in [0.0f64, 4.4, 4.6, 9.9, 10.1, 77.3, 149.0] {
            let f = (c / 10.0).rem_euclid(1.0) as f32;
            let r = read_at(&t, c, None);
            let (j, _) = t.cell(&r);
            assert_eq!(j, ((c + 5.5) / 10.0).floor() as u32, "{c}");
            assert_eq!(
                t.fringe_order(j, f, 10.0, true),
                (c / 10.0).floor() as i64,
                "{c}"
            );
        }
        // half-width cells: plain rounding, and the redundancy check
        let g = fringecast_core::GrayCodeGroup::new(FringeAxis::X, 5, 5.0);
        let t = CodeTable::new(&g);
        for c in [0.0f64, 4.4, 4.6, 9.9, 10.1, 77.3, 149.0] {
            let f = (c / 10.0).rem_euclid(1.0) as f32;
            let r = read_at(&t, c, None);
            let (j, _) = t.cell(&r);
            let n = t.fringe_order(j, f, 10.0, false);
            assert_eq!(n, (c / 10.0).floor() as i64);
            assert!(t.consistent(j, (n as f64 + f as f64) * 10.0, 10.0));
            // a misread into the neighbouring cell still rounds right
            for jj in [j.saturating_sub(1), j + 1] {
                if (t.cell_centre(jj) - c).abs() < 4.9 {
                    assert_eq!(
                        t.fringe_order(jj, f, 10.0, false),
                        (c / 10.0).floor() as i64
                    );
                }
            }
            // a neighbouring cell read away from its edge (a wrong offset, bit order…) is
            // inconsistent: the redundant half of the code disagrees with the phase
            if (t.cell_centre(j) - c).abs() < 1.0 {
                let m = t.fringe_order(j + 1, f, 10.0, false);
                assert!(
                    !t.consistent(j + 1, (m as f64 + f as f64) * 10.0, 10.0),
                    "{c}"
                );
            }
        }
    }

    #[test]
    fn nary_codes_decode_every_cell_and_neighbours_differ_in_one_digit() {
        for levels in [3usize, 4, 5] {
            for code in [CodeKind::Reflected, CodeKind::Binary] {
                for polarity in [Polarity::WhiteIsOne, Polarity::WhiteIsZero] {
                    let g = fringecast_core::GrayCodeGroup {
                        code,
                        polarity,
                        ..fringecast_core::GrayCodeGroup::nary(FringeAxis::X, levels, 3, 7.0)
                    };
                    g.validate().unwrap();
                    let cells = g.cells() as u32;
                    assert_eq!(cells as usize, levels.pow(3));
                    let t = CodeTable::new(&g);
                    for j in 0..cells {
                        // round trip of the code itself
                        assert_eq!(g.decode(g.encode(j)), j, "{levels} {code:?}");
                        if code == CodeKind::Reflected && j + 1 < cells {
                            // one digit changes, by one level
                            let m = t.edge_bits(j);
                            assert_eq!(m.count_ones(), 1, "{levels}: cells {j}, {}", j + 1);
                            let p = m.trailing_zeros() as usize;
                            let (a, b) = (g.digit(g.encode(j), p), g.digit(g.encode(j + 1), p));
                            assert_eq!(a.abs_diff(b), 1);
                        }
                        // read from images: black 20 DN, white 220 DN, threshold the midpoint
                        let c = j as f64 * 7.0 + 3.0;
                        let r = t.read(|k| 20.0 + g.value(k, c) as f32 * 200.0, 120.0, 200.0);
                        let (cell, rel) = t.cell(&r);
                        assert_eq!(cell, j, "{levels} {code:?} {polarity:?}");
                        // every digit sits on its level: the margin is half a level step
                        // (a plain base-N carry changes several digits at once, and with all
                        // of them skipped as the weaker edge's the reliability is unbounded)
                        let half = 100.0 / (levels - 1) as f32;
                        if code == CodeKind::Reflected {
                            assert!((rel - half).abs() < 1e-3, "{rel} vs {half}");
                        } else {
                            assert!(rel >= half - 1e-3, "{rel} vs {half}");
                        }
                    }
                }
            }
        }
        // a digit read halfway between two levels has no margin; no span, no decision
        let g = fringecast_core::GrayCodeGroup::nary(FringeAxis::X, 3, 2, 10.0);
        let t = CodeTable::new(&g);
        let r = t.read(|_| 70.0, 120.0, 200.0); // v = 0.25: between levels 0 and ½
        assert!(r.contrast[0] < 1e-3 && r.contrast[1] < 1e-3);
        let r = t.read(|_| 70.0, 120.0, 0.0);
        assert_eq!(r.contrast[..2], [0.0, 0.0]);
        // N-ary codes refuse inverse images and fixed thresholds
        let bad = fringecast_core::GrayCodeGroup {
            levels: 3,
            ..fringecast_core::GrayCodeGroup::new(FringeAxis::X, 4, 10.0)
        };
        assert!(bad.validate().unwrap_err().to_string().contains("N-ary"));
        let bad = fringecast_core::GrayCodeGroup {
            levels: 9,
            ..fringecast_core::GrayCodeGroup::nary(FringeAxis::X, 3, 4, 10.0)
        };
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("levels is 9"));
        let bad = fringecast_core::GrayCodeGroup::nary(FringeAxis::X, 8, 24, 10.0);
        assert!(bad.validate().unwrap_err().to_string().contains("2^24"));
    }
}
