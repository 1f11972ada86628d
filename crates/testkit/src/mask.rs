//! Masks of ground-truth images.

/// Pixels within `band` of a depth edge (a neighbour differing by more than 3 mm in z) or of
/// no-surface pixels.
pub fn near_depth_edge(truth: &[f32], w: usize, h: usize, band: usize) -> Vec<bool> {
    let mut edge = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let z = truth[3 * (y * w + x) + 2];
            let mut e = !z.is_finite();
            for (dx, dy) in [(1i64, 0i64), (0, 1), (-1, 0), (0, -1)] {
                let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                    let zn = truth[3 * (yy as usize * w + xx as usize) + 2];
                    e |= !zn.is_finite() || (zn - z).abs() > 3.0;
                }
            }
            edge[y * w + x] = e;
        }
    }
    let mut out = edge.clone();
    for y in 0..h {
        for x in 0..w {
            if edge[y * w + x] {
                for yy in y.saturating_sub(band)..=(y + band).min(h - 1) {
                    for xx in x.saturating_sub(band)..=(x + band).min(w - 1) {
                        out[yy * w + xx] = true;
                    }
                }
            }
        }
    }
    out
}
