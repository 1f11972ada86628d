//! Import of calibrations made by other tools from plain text matrices and rotation /
//! translation files, with the pose convention stated by the caller (no I/O: callers pass the
//! files' text).
//!
//! # Plain text matrices
//!
//! Numbers separated by white space, commas or semicolons, one matrix row per line; `#` starts
//! a comment; blank lines and `[`/`]` brackets are ignored (so NumPy `savetxt` output, MATLAB
//! `dlmwrite` output and `[a, b, c; d, e, f]` literals all parse). Accepted shapes:
//!
//! * intrinsics: 3×3 `K = [fx s cx; 0 fy cy; 0 0 1]` (pixels; OpenCV's pixel-centre
//!   convention, the centre of the top-left pixel at `(0, 0)`; skew `s` must be 0);
//! * distortion: 1, 2, 4, 5 numbers `k1 [k2 [p1 p2 [k3]]]` (OpenCV order; or more when every
//!   term past `k3` is zero);
//! * rotation: 3×3 matrix or 3 numbers (Rodrigues vector, radians);
//! * translation: 3 numbers (in the file's unit: see [`ImportOptions::unit_mm`]);
//! * extrinsics: 3×4 `[R | t]` (or 4×4 with last row `0 0 0 1`) in one file;
//! * projection matrices: 3×4 `P = λ K [R | t]` per device, world → image (the form many
//!   structured-light tools export, e.g. `Mc`, `Mp`), decomposed by RQ into intrinsics and a
//!   world pose ([`decompose_projection`]); the two world poses are then combined as for
//!   `WorldPoses`. `P` is defined up to scale and sign.
//!
//! # Conventions
//!
//! fringecast stores `X_p = R X_c + t` (camera → projector, millimetres, camera frame with
//! OpenCV axes as the world frame). [`PoseConvention`] says what the given pose means:
//!
//! * `CameraToProjector`: the given `(R, t)` is already `X_p = R X_c + t` (OpenCV
//!   `stereoCalibrate` with the camera first);
//! * `ProjectorToCamera`: the given pose is `X_c = R X_p + t` (the projector first); it is
//!   inverted: `R' = Rᵀ`, `t' = −Rᵀ t`;
//! * `WorldPoses`: two poses `X_c = R_c X_w + t_c` and `X_p = R_p X_w + t_p` (e.g. each
//!   device's `solvePnP` of one board); combined into `R = R_p R_cᵀ`, `t = t_p − R t_c`.

use fringecast_core::{
    mat3_mul, mat3_mul_vec, mat3_transpose, rotation_from_rodrigues, BrownDistortion, Calibration,
    DepthRange, Extrinsics, Mat3, PinholeCamera, Vec3,
};

use crate::error::CalibError;

/// The largest text matrix file accepted.
pub const MAX_MATRIX_BYTES: usize = 64 << 10;

/// A parsed text matrix (row-major).
#[derive(Clone, Debug, PartialEq)]
pub struct TextMatrix {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

fn err(what: &str, msg: impl std::fmt::Display) -> CalibError {
    CalibError::Import(format!("{what}: {msg}"))
}

/// Parse a plain text matrix (see the module docs). `what` names the file in errors.
pub fn parse_text_matrix(what: &str, text: &str) -> Result<TextMatrix, CalibError> {
    if text.len() > MAX_MATRIX_BYTES {
        return Err(err(
            what,
            format!("{} bytes, expected at most {MAX_MATRIX_BYTES}", text.len()),
        ));
    }
    let mut rows: Vec<Vec<f64>> = Vec::new();
    for (ln, line) in text.split(['\n', ';']).enumerate() {
        let line = line.split('#').next().unwrap_or("");
        let mut row = Vec::new();
        for tok in line
            .split(|c: char| c.is_whitespace() || c == ',' || c == '[' || c == ']')
            .filter(|t| !t.is_empty())
        {
            let v: f64 = tok
                .parse()
                .map_err(|_| err(what, format!("row {}: {tok:?} is not a number", ln + 1)))?;
            if !v.is_finite() {
                return Err(err(what, format!("row {}: {tok} is not finite", ln + 1)));
            }
            row.push(v);
        }
        if !row.is_empty() {
            rows.push(row);
        }
    }
    let Some(cols) = rows.first().map(Vec::len) else {
        return Err(err(what, "no numbers, expected a matrix"));
    };
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != cols) {
        return Err(err(
            what,
            format!(
                "row {} has {} numbers, expected {cols} like the first row",
                i + 1,
                r.len()
            ),
        ));
    }
    Ok(TextMatrix {
        rows: rows.len(),
        cols,
        data: rows.concat(),
    })
}

/// Intrinsics from a 3×3 matrix and an optional distortion vector.
pub fn intrinsics(
    what: &str,
    k: &TextMatrix,
    dist: Option<&TextMatrix>,
    size: (usize, usize),
) -> Result<PinholeCamera, CalibError> {
    if (k.rows, k.cols) != (3, 3) {
        return Err(err(
            what,
            format!(
                "matrix is {}×{}, expected 3×3 [fx 0 cx; 0 fy cy; 0 0 1]",
                k.rows, k.cols
            ),
        ));
    }
    let d = &k.data;
    if d[1].abs() > 1e-9 * d[0].abs() || d[3] != 0.0 || d[6] != 0.0 || d[7] != 0.0 {
        return Err(err(
            what,
            "non-zero skew or lower-triangle terms, expected [fx 0 cx; 0 fy cy; 0 0 1]",
        ));
    }
    if (d[8] - 1.0).abs() > 1e-12 {
        return Err(err(what, format!("K[2][2] is {}, expected 1", d[8])));
    }
    let mut c = [0.0; 5];
    if let Some(dv) = dist {
        let v = &dv.data;
        if dv.rows != 1 && dv.cols != 1 {
            return Err(err(
                what,
                format!("distortion is {}×{}, expected a vector", dv.rows, dv.cols),
            ));
        }
        if !matches!(v.len(), 1 | 2 | 4 | 5) && (v.len() <= 5 || v[5..].iter().any(|&x| x != 0.0)) {
            return Err(err(
                what,
                format!(
                    "{} distortion coefficients, expected k1 [k2 [p1 p2 [k3]]] (terms past k3 must be zero)",
                    v.len()
                ),
            ));
        }
        for (slot, x) in c.iter_mut().zip(v) {
            *slot = *x;
        }
    }
    let cam = PinholeCamera {
        width: size.0,
        height: size.1,
        fx: d[0],
        fy: d[4],
        cx: d[2],
        cy: d[5],
        distortion: BrownDistortion::from_array(c),
    };
    Ok(cam)
}

/// A rotation from a 3×3 matrix or a Rodrigues 3-vector.
pub fn rotation(what: &str, m: &TextMatrix) -> Result<Mat3, CalibError> {
    let d = &m.data;
    match (m.rows, m.cols) {
        (3, 3) => Ok([[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], d[8]]]),
        (1, 3) | (3, 1) => Ok(rotation_from_rodrigues([d[0], d[1], d[2]])),
        (r, c) => Err(err(
            what,
            format!("is {r}×{c}, expected a 3×3 rotation matrix or a Rodrigues 3-vector"),
        )),
    }
}

/// A translation 3-vector.
pub fn translation(what: &str, m: &TextMatrix) -> Result<Vec3, CalibError> {
    if m.data.len() != 3 || !(m.rows == 1 || m.cols == 1) {
        return Err(err(
            what,
            format!("is {}×{}, expected a 3-vector", m.rows, m.cols),
        ));
    }
    Ok([m.data[0], m.data[1], m.data[2]])
}

/// A pose from a 3×4 `[R | t]` or 4×4 homogeneous matrix.
pub fn pose(what: &str, m: &TextMatrix) -> Result<(Mat3, Vec3), CalibError> {
    let d = &m.data;
    match (m.rows, m.cols) {
        (3, 4) | (4, 4) => {
            if m.rows == 4 && (d[12] != 0.0 || d[13] != 0.0 || d[14] != 0.0 || d[15] != 1.0) {
                return Err(err(what, "last row is not 0 0 0 1"));
            }
            Ok((
                [[d[0], d[1], d[2]], [d[4], d[5], d[6]], [d[8], d[9], d[10]]],
                [d[3], d[7], d[11]],
            ))
        }
        (r, c) => Err(err(
            what,
            format!("is {r}×{c}, expected a 3×4 [R | t] or 4×4 pose matrix"),
        )),
    }
}

/// Split a 3×4 projection matrix `P = λ K [R | t]` (world → pixels) into the intrinsics
/// `K` (3×3, `K[2][2] = 1`, positive focal lengths) and the world pose `X_dev = R X_w + t`
/// (translation in the world's unit), by RQ decomposition of its left 3×3 block `M = λ K R`:
/// `K`'s last row and `R`'s last row from `M`'s last row, then Gram–Schmidt upwards;
/// `t = (λK)⁻¹ p₄`. The overall sign of `P` is chosen so that `det R = +1`. `K` must have no
/// skew (below 10⁻⁴ of `fx`, a rounding residue, which is dropped) since fringecast's
/// pinhole model has none.
pub fn decompose_projection(
    what: &str,
    m: &TextMatrix,
) -> Result<(TextMatrix, (Mat3, Vec3)), CalibError> {
    if (m.rows, m.cols) != (3, 4) {
        return Err(err(
            what,
            format!(
                "is {}×{}, expected a 3×4 projection matrix P = K [R | t]",
                m.rows, m.cols
            ),
        ));
    }
    let d = &m.data;
    let mut mm = [[d[0], d[1], d[2]], [d[4], d[5], d[6]], [d[8], d[9], d[10]]];
    let mut p4 = [d[3], d[7], d[11]];
    let det = mm[0][0] * (mm[1][1] * mm[2][2] - mm[1][2] * mm[2][1])
        - mm[0][1] * (mm[1][0] * mm[2][2] - mm[1][2] * mm[2][0])
        + mm[0][2] * (mm[1][0] * mm[2][1] - mm[1][1] * mm[2][0]);
    let scale = mm.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
    if !det.is_finite() || det.abs() <= 1e-12 * scale.powi(3) {
        return Err(err(
            what,
            "the left 3×3 block is singular, expected P = K [R | t] with an invertible K R",
        ));
    }
    if det < 0.0 {
        for row in mm.iter_mut() {
            for v in row.iter_mut() {
                *v = -*v;
            }
        }
        for v in p4.iter_mut() {
            *v = -*v;
        }
    }
    let dot = |a: &Vec3, b: &Vec3| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let norm = |a: &Vec3| dot(a, a).sqrt();
    let sub = |a: &Vec3, k: f64, b: &Vec3| [a[0] - k * b[0], a[1] - k * b[1], a[2] - k * b[2]];
    let k22 = norm(&mm[2]);
    let r3 = mm[2].map(|v| v / k22);
    let k12 = dot(&mm[1], &r3);
    let u2 = sub(&mm[1], k12, &r3);
    let k11 = norm(&u2);
    let r2 = u2.map(|v| v / k11);
    let k02 = dot(&mm[0], &r3);
    let k01 = dot(&mm[0], &r2);
    let u1 = sub(&sub(&mm[0], k01, &r2), k02, &r3);
    let k00 = norm(&u1);
    let r1 = u1.map(|v| v / k00);
    let r = [r1, r2, r3];
    // t = (λK)⁻¹ p₄ by back substitution (λK upper triangular)
    let t2 = p4[2] / k22;
    let t1 = (p4[1] - k12 * t2) / k11;
    let t0 = (p4[0] - k01 * t1 - k02 * t2) / k00;
    if k01.abs() > 1e-4 * k00 {
        return Err(err(
            what,
            format!(
                "the intrinsics have skew {:.4e} (of fx {:.4}), expected zero skew",
                k01 / k22,
                k00 / k22
            ),
        ));
    }
    let k = TextMatrix {
        rows: 3,
        cols: 3,
        data: vec![
            k00 / k22,
            0.0,
            k02 / k22,
            0.0,
            k11 / k22,
            k12 / k22,
            0.0,
            0.0,
            1.0,
        ],
    };
    Ok((k, (r, [t0, t1, t2])))
}

/// What a given pose means (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseConvention {
    CameraToProjector,
    ProjectorToCamera,
}

/// Options of an import.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImportOptions {
    /// What the pose means.
    pub convention: PoseConvention,
    /// Millimetres per unit of the given translations (1 for mm, 1000 for metres).
    pub unit_mm: f64,
    /// Working volume to record (camera z, mm).
    pub depth_range: Option<DepthRange>,
}

impl Default for ImportOptions {
    fn default() -> Self {
        Self {
            convention: PoseConvention::CameraToProjector,
            unit_mm: 1.0,
            depth_range: None,
        }
    }
}

/// The camera → projector pose from two world poses `X_c = R_c X_w + t_c`,
/// `X_p = R_p X_w + t_p`.
pub fn from_world_poses(camera: (Mat3, Vec3), projector: (Mat3, Vec3)) -> (Mat3, Vec3) {
    let r = mat3_mul(&projector.0, &mat3_transpose(&camera.0));
    let rt = mat3_mul_vec(&r, &camera.1);
    (
        r,
        [
            projector.1[0] - rt[0],
            projector.1[1] - rt[1],
            projector.1[2] - rt[2],
        ],
    )
}

/// Assemble and validate a calibration from imported parts.
pub fn assemble(
    camera: PinholeCamera,
    projector: PinholeCamera,
    pose: (Mat3, Vec3),
    opts: ImportOptions,
) -> Result<Calibration, CalibError> {
    if !(opts.unit_mm.is_finite() && opts.unit_mm > 0.0) {
        return Err(CalibError::Option {
            what: "translation unit (mm per unit)",
            value: opts.unit_mm,
            expected: "a positive number (1 for mm, 1000 for m)",
        });
    }
    let (r, t) = pose;
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    let rrt = mat3_mul(&r, &mat3_transpose(&r));
    let ortho = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| (rrt[i][j] - f64::from(u8::from(i == j))).abs())
        .fold(0.0, f64::max);
    if ortho > 1e-6 || (det - 1.0).abs() > 1e-6 {
        return Err(CalibError::Import(format!(
            "rotation is not a rotation (|R Rᵀ − I| = {ortho:.2e}, det R = {det:.6}), expected an orthonormal matrix with determinant 1"
        )));
    }
    let t = [
        t[0] * opts.unit_mm,
        t[1] * opts.unit_mm,
        t[2] * opts.unit_mm,
    ];
    let (rotation, translation) = match opts.convention {
        PoseConvention::CameraToProjector => (r, t),
        PoseConvention::ProjectorToCamera => {
            let rt = mat3_transpose(&r);
            let c = mat3_mul_vec(&rt, &t);
            (rt, [-c[0], -c[1], -c[2]])
        }
    };
    let calib = Calibration {
        camera,
        projector,
        extrinsics: Extrinsics {
            rotation,
            translation,
        },
        depth_range: opts.depth_range,
        projector_pixels: fringecast_core::PixelGeometry::Square,
    };
    calib.validate()?;
    Ok(calib)
}

/// Apply a convention to an already assembled calibration (e.g. one read from OpenCV YAML
/// whose `R`, `T` map projector → camera).
pub fn reinterpret(mut calib: Calibration, opts: ImportOptions) -> Result<Calibration, CalibError> {
    let e = calib.extrinsics;
    let depth = opts.depth_range.or(calib.depth_range);
    let t = e.translation;
    calib = assemble(
        calib.camera,
        calib.projector,
        (e.rotation, t),
        ImportOptions {
            depth_range: depth,
            ..opts
        },
    )?;
    Ok(calib)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `λ K [R | t]` as text with 12 significant digits.
    fn projection_text(cam: &PinholeCamera, r: &Mat3, t: &Vec3, lambda: f64) -> String {
        let k = [
            [cam.fx, 0.0, cam.cx],
            [0.0, cam.fy, cam.cy],
            [0.0, 0.0, 1.0],
        ];
        let kr = mat3_mul(&k, r);
        let kt = mat3_mul_vec(&k, t);
        (0..3)
            .map(|i| {
                let row =
                    [kr[i][0], kr[i][1], kr[i][2], kt[i]].map(|v| format!("{:.12e}", lambda * v));
                row.join(" ") + "\n"
            })
            .collect()
    }

    #[test]
    fn projection_matrices_decompose_into_the_rig() {
        let rig = fringecast_sim::default_rig();
        // a world frame (a board, say) seen by both devices
        let rc = rotation_from_rodrigues([0.2, -0.35, 0.1]);
        let tc = [-80.0, 45.0, 720.0];
        let e = &rig.extrinsics;
        let rp = mat3_mul(&e.rotation, &rc);
        let rtc = mat3_mul_vec(&e.rotation, &tc);
        let tp = [
            rtc[0] + e.translation[0],
            rtc[1] + e.translation[1],
            rtc[2] + e.translation[2],
        ];
        for (lc, lp) in [(1.0, 1.0), (-0.0137, 2.5e3)] {
            let pc = parse_text_matrix("Pc", &projection_text(&rig.camera, &rc, &tc, lc)).unwrap();
            let pp =
                parse_text_matrix("Pp", &projection_text(&rig.projector, &rp, &tp, lp)).unwrap();
            let (kc, posec) = decompose_projection("camera", &pc).unwrap();
            let (kp, posep) = decompose_projection("projector", &pp).unwrap();
            let cam = intrinsics("camera", &kc, None, (640, 480)).unwrap();
            let proj = intrinsics("projector", &kp, None, (1140, 912)).unwrap();
            for (a, b) in [(&cam, &rig.camera), (&proj, &rig.projector)] {
                for (x, y) in [(a.fx, b.fx), (a.fy, b.fy), (a.cx, b.cx), (a.cy, b.cy)] {
                    assert!((x - y).abs() < 1e-6 * y.abs().max(1.0), "{x} vs {y}");
                }
            }
            for i in 0..3 {
                #[allow(clippy::needless_range_loop)] // two matrices compared entry by entry
                for j in 0..3 {
                    assert!((posec.0[i][j] - rc[i][j]).abs() < 1e-9);
                }
                assert!((posec.1[i] - tc[i]).abs() < 1e-6);
            }
            let c = assemble(
                cam,
                proj,
                from_world_poses(posec, posep),
                ImportOptions::default(),
            )
            .unwrap();
            for i in 0..3 {
                for j in 0..3 {
                    assert!((c.extrinsics.rotation[i][j] - e.rotation[i][j]).abs() < 1e-9);
                }
                assert!((c.extrinsics.translation[i] - e.translation[i]).abs() < 1e-6);
            }
        }
        // bad projection matrices
        let bad = |text: &str, needle: &str| {
            let m = parse_text_matrix("P", text).unwrap();
            let e = decompose_projection("P", &m).unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        };
        bad("1 0 0\n0 1 0\n0 0 1\n", "expected a 3×4 projection matrix");
        bad("1 2 3 4\n2 4 6 8\n0 0 1 5\n", "singular");
        bad("1000 50 320 0\n0 1000 240 0\n0 0 1 700\n", "skew");
    }

    fn cams() -> (PinholeCamera, PinholeCamera) {
        let k = parse_text_matrix("K", "1500 0 319.5\n0 1500 239.5\n0 0 1\n").unwrap();
        let d = parse_text_matrix("D", "-0.1, 0.05, 0, 0, 0").unwrap();
        let kp = parse_text_matrix("Kp", "[2000, 0, 570; 0, 2000, 456; 0, 0, 1]").unwrap();
        (
            intrinsics("camera", &k, Some(&d), (640, 480)).unwrap(),
            intrinsics("projector", &kp, None, (1140, 912)).unwrap(),
        )
    }

    #[test]
    fn text_matrices_in_common_layouts() {
        let m = parse_text_matrix("a", "# numpy\n1.0 2.0 3.0\n4 5 6\n").unwrap();
        assert_eq!((m.rows, m.cols), (2, 3));
        assert_eq!(m.data, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let m = parse_text_matrix("a", "[1, 2; 3, 4]").unwrap();
        assert_eq!((m.rows, m.cols, m.data), (2, 2, vec![1.0, 2.0, 3.0, 4.0]));
        let (c, p) = cams();
        assert_eq!(
            (c.fx, c.cx, c.distortion.to_array()[0]),
            (1500.0, 319.5, -0.1)
        );
        assert_eq!((p.fy, p.cy), (2000.0, 456.0));
    }

    #[test]
    fn bad_matrices_say_what_is_wrong() {
        let e = parse_text_matrix("K.txt", "1 2 3\n4 5\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("K.txt") && e.contains("row 2 has 2 numbers"),
            "{e}"
        );
        let e = parse_text_matrix("K.txt", "1 x 3").unwrap_err().to_string();
        assert!(e.contains("\"x\" is not a number"), "{e}");
        let e = parse_text_matrix("K.txt", "# nothing\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("no numbers"), "{e}");
        let k = parse_text_matrix("K", "1 0 1\n0 1 1").unwrap();
        let e = intrinsics("camera", &k, None, (10, 10))
            .unwrap_err()
            .to_string();
        assert!(e.contains("2×3, expected 3×3"), "{e}");
        let r = parse_text_matrix("R", "1 0 0\n0 1 0\n0 0 2").unwrap();
        let (c, p) = cams();
        let e = assemble(
            c,
            p,
            (rotation("R", &r).unwrap(), [0.0; 3]),
            ImportOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("not a rotation"), "{e}");
        let t = parse_text_matrix("t", "1 2").unwrap();
        assert!(translation("t", &t)
            .unwrap_err()
            .to_string()
            .contains("1×2, expected a 3-vector"));
    }

    #[test]
    fn conventions_agree_on_the_projector_centre() {
        let (c, p) = cams();
        let r = rotation_from_rodrigues([0.02, -0.3, 0.01]);
        let t = [120.0, -5.0, 30.0];
        let a = assemble(c, p, (r, t), ImportOptions::default()).unwrap();
        // the same rig stated projector → camera, in metres
        let rt = mat3_transpose(&r);
        let ct = mat3_mul_vec(&rt, &t);
        let b = assemble(
            c,
            p,
            (rt, [-ct[0] / 1000.0, -ct[1] / 1000.0, -ct[2] / 1000.0]),
            ImportOptions {
                convention: PoseConvention::ProjectorToCamera,
                unit_mm: 1000.0,
                depth_range: None,
            },
        )
        .unwrap();
        for i in 0..3 {
            assert!((a.extrinsics.translation[i] - b.extrinsics.translation[i]).abs() < 1e-9);
            for j in 0..3 {
                assert!((a.extrinsics.rotation[i][j] - b.extrinsics.rotation[i][j]).abs() < 1e-12);
            }
        }
        // the same rig from two world poses of a board
        let rc = rotation_from_rodrigues([0.3, 0.1, -0.2]);
        let tc = [10.0, 20.0, 700.0];
        let rp = mat3_mul(&r, &rc);
        let rtc = mat3_mul_vec(&r, &tc);
        let tp = [rtc[0] + t[0], rtc[1] + t[1], rtc[2] + t[2]];
        let (r2, t2) = from_world_poses((rc, tc), (rp, tp));
        for i in 0..3 {
            assert!((t2[i] - t[i]).abs() < 1e-9);
            for j in 0..3 {
                assert!((r2[i][j] - r[i][j]).abs() < 1e-12);
            }
        }
        // a 3×4 [R | t] file
        let text = format!(
            "{} {} {} {}\n{} {} {} {}\n{} {} {} {}\n",
            r[0][0],
            r[0][1],
            r[0][2],
            t[0],
            r[1][0],
            r[1][1],
            r[1][2],
            t[1],
            r[2][0],
            r[2][1],
            r[2][2],
            t[2]
        );
        let (r3, t3) = pose("Rt", &parse_text_matrix("Rt", &text).unwrap()).unwrap();
        assert_eq!((r3, t3), (r, t));
    }
}
