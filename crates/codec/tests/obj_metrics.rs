//! OBJ export parses back; metrics follow their stated rule.

use fringecast_codec::*;
use fringecast_geometry::Frame3d;

fn small_frame() -> Frame3d {
    let (w, h) = (5, 4);
    let mut f = Frame3d::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if (x, y) == (2, 1) || (x == 4 && y == 3) {
                continue; // invalid pixels
            }
            f.xyz[3 * i..3 * i + 3].copy_from_slice(&[
                x as f32 * 1.25 - 3.0,
                y as f32 * 0.5 + 0.123_456_7,
                700.0 + x as f32 * 0.01,
            ]);
            f.texture[3 * i..3 * i + 3].copy_from_slice(&[x as u8 * 40, y as u8 * 50, 9]);
        }
    }
    f
}

#[test]
fn obj_parses_back() {
    let f = small_frame();
    let (bytes, counts) = obj_bytes(&f, Some("frame.mtl")).unwrap();
    let text = String::from_utf8(bytes).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let v: Vec<Vec<f64>> = lines
        .iter()
        .filter(|l| l.starts_with("v "))
        .map(|l| l[2..].split(' ').map(|t| t.parse().unwrap()).collect())
        .collect();
    let vt: Vec<&str> = lines
        .iter()
        .copied()
        .filter(|l| l.starts_with("vt "))
        .collect();
    let faces: Vec<Vec<(usize, usize)>> = lines
        .iter()
        .filter(|l| l.starts_with("f "))
        .map(|l| {
            l[2..]
                .split(' ')
                .map(|t| {
                    let (a, b) = t.split_once('/').unwrap();
                    (a.parse().unwrap(), b.parse().unwrap())
                })
                .collect()
        })
        .collect();
    // 20 pixels, 2 invalid → 18 vertices. Cells (4×3 = 12) touching an invalid pixel: (1,0),(2,0),
    // (1,1),(2,1) around (2,1) and (3,2) around (4,3) → 7 full cells, 14 triangles.
    assert_eq!((v.len(), vt.len(), faces.len()), (18, 18, 14));
    assert_eq!((counts.vertices, counts.faces), (18, 14));
    assert!(lines.contains(&"mtllib frame.mtl") && lines.contains(&"usemtl fringecast_texture"));
    // 6-decimal fixed format, values round-trip to 5e-7.
    assert!(lines
        .iter()
        .filter(|l| l.starts_with("v "))
        .all(|l| l
            .split(' ')
            .skip(1)
            .all(|t| t.split('.').nth(1).map(str::len) == Some(6))));
    assert!((v[0][1] - 0.123_457).abs() < 1e-9, "{:?}", v[0]);
    for f in &faces {
        assert_eq!(f.len(), 3);
        assert!(f.iter().all(|&(a, b)| a == b && (1..=18).contains(&a)));
    }
    // First cell: pixels 0, 1, 5, 6 → vertices 1, 2, 6, 7: triangles (1,6,2) and (2,6,7).
    assert_eq!(faces[0], vec![(1, 1), (6, 6), (2, 2)]);
    assert_eq!(faces[1], vec![(2, 2), (6, 6), (7, 7)]);
    let (geo_only, _) = obj_bytes(&f, None).unwrap();
    assert!(!String::from_utf8(geo_only).unwrap().contains("mtllib"));
    let mtl = String::from_utf8(mtl_bytes("frame.png")).unwrap();
    assert!(mtl.contains("newmtl fringecast_texture") && mtl.contains("map_Kd frame.png"));
    let png = texture_png(&f).unwrap();
    let dec = png::Decoder::new(std::io::Cursor::new(png));
    let mut r = dec.read_info().unwrap();
    let mut buf = vec![0; r.output_buffer_size().unwrap()];
    r.next_frame(&mut buf).unwrap();
    assert_eq!(buf, f.texture);
}

#[test]
fn compare_counts_and_statistics() {
    let (w, h) = (20usize, 12usize);
    let n = w * h;
    let mut reference = vec![f32::NAN; 3 * n];
    for y in 1..11 {
        for x in 1..19 {
            let i = y * w + x;
            reference[3 * i..3 * i + 3].copy_from_slice(&[x as f32, y as f32, 500.0]);
        }
    }
    // Decoded: +0.5 mm in z everywhere valid, one outlier of 3 mm, one missing, one extra.
    let mut decoded = reference.clone();
    for p in decoded.chunks_exact_mut(3) {
        p[2] += 0.5;
    }
    let out = 6 * w + 10;
    decoded[3 * out + 2] = 503.0;
    let miss = 5 * w + 5;
    decoded[3 * miss..3 * miss + 3].fill(f32::NAN);
    decoded[0..3].copy_from_slice(&[0.0, 0.0, 1.0]);
    let e = compare(&reference, &decoded, w, h, 2).unwrap();
    // Valid block 18×10; eroded by 2 (outside invalid) → 14×6 = 84.
    assert_eq!((e.reference_valid, e.eroded_valid), (180, 84));
    assert_eq!((e.compared, e.missing, e.extra, e.outliers), (83, 1, 1, 1));
    let mean = (82.0 * 0.5 + 3.0) / 83.0;
    assert!((e.abs_dz.mean - mean).abs() < 1e-9);
    let var = (82.0 * (0.5f64 - mean).powi(2) + (3.0 - mean).powi(2)) / 83.0;
    assert!((e.abs_dz.std - var.sqrt()).abs() < 1e-9);
    assert!((e.inlier_abs_dz.mean - 0.5).abs() < 1e-9 && e.inlier_abs_dz.std.abs() < 1e-9);
    assert!((e.max_dist - 3.0).abs() < 1e-9);
    let json = serde_json::to_string(&e).unwrap();
    assert!(json.contains("\"outliers\":1"));
    let r = RateStats::new(1000, 112_000, 100);
    assert!((r.ratio - 112.0).abs() < 1e-12 && (r.bits_per_pixel - 80.0).abs() < 1e-12);
    assert!((r.mbps(30.0) - 0.24).abs() < 1e-12);
    assert!(compare(&reference, &decoded[3..], w, h, 2).is_err());
}

#[test]
fn erosion_matches_brute_force() {
    let (w, h) = (13, 9);
    let mask: Vec<u8> = (0..w * h).map(|i| u8::from((i * 7919 % 11) > 1)).collect();
    for r in 0..3usize {
        let got = fringecast_codec::metrics::erode_mask(&mask, w, h, r);
        for y in 0..h {
            for x in 0..w {
                let mut want = 1u8;
                for dy in -(r as isize)..=r as isize {
                    for dx in -(r as isize)..=r as isize {
                        let (xx, yy) = (x as isize + dx, y as isize + dy);
                        let inside = xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h;
                        want &= if inside {
                            mask[yy as usize * w + xx as usize]
                        } else {
                            0
                        };
                    }
                }
                assert_eq!(got[y * w + x], want, "r {r} at ({x},{y})");
            }
        }
    }
}
