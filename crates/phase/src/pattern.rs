//! Projector pattern images.

use fringecast_core::{FringeAxis, PatternGroup, PatternSet, Plane};

use crate::error::PhaseError;

/// Render image `k` of a phase-shift group as an 8-bit projector image of `width × height`
/// (`value = round(255 · I_k)`; see `fringecast_core::pattern` for `I_k`).
pub fn render_phase_shift(
    group: &fringecast_core::PhaseShiftGroup,
    k: usize,
    width: usize,
    height: usize,
) -> Result<Plane<u8>, PhaseError> {
    group.validate()?;
    if k >= group.steps {
        return Err(PhaseError::Parameter {
            what: "image index",
            value: k as f64,
            expected: "below the group's step count",
        });
    }
    let mut img = Plane::try_new(width, height, 0u8)?;
    let line: Vec<u8> = (0..group.axis.extent(width, height))
        .map(|c| (255.0 * group.value(k, c as f64)).round().clamp(0.0, 255.0) as u8)
        .collect();
    for y in 0..height {
        let row = img.row_mut(y);
        match group.axis {
            FringeAxis::X => row.copy_from_slice(&line),
            FringeAxis::Y => row.fill(line[y]),
        }
    }
    Ok(img)
}

/// Render every image of a pattern set, in capture order, at the set's projector resolution.
pub fn render_set(set: &PatternSet) -> Result<Vec<Plane<u8>>, PhaseError> {
    set.validate()?;
    let mut out = Vec::with_capacity(set.image_count());
    for g in &set.groups {
        match g {
            PatternGroup::PhaseShift(p) => {
                for k in 0..p.steps {
                    out.push(render_phase_shift(
                        p,
                        k,
                        set.projector_width,
                        set.projector_height,
                    )?);
                }
            }
            other => {
                // binary patterns (Gray code, white, black): 0 or 255 per projector pixel
                for k in 0..other.image_count() {
                    let mut img = Plane::try_new(set.projector_width, set.projector_height, 0u8)?;
                    for y in 0..set.projector_height {
                        for (x, px) in img.row_mut(y).iter_mut().enumerate() {
                            *px = (255.0 * other.value(k, x as f64, y as f64)).round() as u8;
                        }
                    }
                    out.push(img);
                }
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fringecast_core::PhaseShiftGroup;

    #[test]
    fn vertical_fringes_vary_along_columns_only() {
        let g = PhaseShiftGroup::new(FringeAxis::X, 36.0, 3);
        let img = render_phase_shift(&g, 1, 1140, 912).unwrap();
        assert_eq!(img.at(0, 0), 255); // δ = 0 → cos 0 = 1
        assert_eq!(img.at(18, 5), 0); // half a period → cos π = −1
        assert_eq!(img.row(0), img.row(911));
        let h =
            render_phase_shift(&PhaseShiftGroup::new(FringeAxis::Y, 36.0, 3), 1, 100, 100).unwrap();
        assert_eq!(h.at(0, 18), 0);
        assert!(h.row(18).iter().all(|&v| v == 0));
    }

    #[test]
    fn paper_set_renders_six_images() {
        let set = PatternSet::two_frequency(1140, 912, FringeAxis::X, 36.0, 380.0);
        let imgs = render_set(&set).unwrap();
        assert_eq!(imgs.len(), 6);
        assert!(imgs.iter().all(|i| i.size() == (1140, 912)));
        assert!(
            render_phase_shift(&PhaseShiftGroup::new(FringeAxis::X, 36.0, 3), 3, 8, 8).is_err()
        );
    }
}
