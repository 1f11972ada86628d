//! `fringecast import-calibration`: the virtual rig written the ways other tools write a
//! calibration — OpenCV FileStorage YAML, 3×3 intrinsics with a 3×4 `[R | t]` pose, a
//! Rodrigues vector and a translation in metres for the opposite convention, two world poses,
//! two 3×4 projection matrices — must each come back as the rig; bad input fails with a
//! message and writes nothing.

mod common;
use common::fc;

use std::ffi::OsString;
use std::path::Path;

use fringecast_core::{
    mat3_mul, mat3_mul_vec, mat3_transpose, rotation_from_rodrigues, Calibration, Mat3,
    PinholeCamera, Vec3,
};

fn rows(m: &[Vec<f64>]) -> String {
    m.iter()
        .map(|r| {
            r.iter()
                .map(|v| format!("{v:.15e}"))
                .collect::<Vec<_>>()
                .join(" ")
                + "\n"
        })
        .collect()
}

fn k_rows(c: &PinholeCamera) -> Vec<Vec<f64>> {
    vec![
        vec![c.fx, 0.0, c.cx],
        vec![0.0, c.fy, c.cy],
        vec![0.0, 0.0, 1.0],
    ]
}

fn rt_rows(r: &Mat3, t: &Vec3) -> Vec<Vec<f64>> {
    (0..3)
        .map(|i| vec![r[i][0], r[i][1], r[i][2], t[i]])
        .collect()
}

/// Rodrigues vector of a rotation (angle below π).
fn rodrigues(r: &Mat3) -> Vec3 {
    let c = ((r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    let a = c.acos();
    let s = a.sin();
    let k = if s.abs() < 1e-12 { 0.5 } else { a / (2.0 * s) };
    [
        k * (r[2][1] - r[1][2]),
        k * (r[0][2] - r[2][0]),
        k * (r[1][0] - r[0][1]),
    ]
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// The command line: `words` as given, then each `(flag, file)` pair.
fn cmd_args(words: &[&str], files: &[(&str, &Path)]) -> Vec<OsString> {
    let mut a: Vec<OsString> = words.iter().map(OsString::from).collect();
    for (flag, p) in files {
        a.push(flag.into());
        a.push(p.into());
    }
    a
}

fn run_ok(args: &[OsString], out: &Path) -> Calibration {
    let o = fc()
        .arg("import-calibration")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    fringecast_io::read_calibration(out).unwrap()
}

/// The command fails with `needle` in its message and writes no `out`.
fn fails(args: &[OsString], out: &Path, needle: &str) {
    let o = fc()
        .arg("import-calibration")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains(needle), "expected {needle:?} in\n{e}");
    assert!(!out.exists(), "wrote {}", out.display());
}

fn assert_rig(c: &Calibration, rig: &Calibration, what: &str) {
    for (a, b) in [(&c.camera, &rig.camera), (&c.projector, &rig.projector)] {
        assert_eq!((a.width, a.height), (b.width, b.height), "{what}");
        for (x, y) in [(a.fx, b.fx), (a.fy, b.fy), (a.cx, b.cx), (a.cy, b.cy)] {
            assert!((x - y).abs() < 1e-6 * y.abs(), "{what}: {x} vs {y}");
        }
        for (x, y) in a.distortion.to_array().iter().zip(b.distortion.to_array()) {
            assert!((x - y).abs() < 1e-9, "{what}: distortion {x} vs {y}");
        }
    }
    for i in 0..3 {
        for j in 0..3 {
            let (x, y) = (c.extrinsics.rotation[i][j], rig.extrinsics.rotation[i][j]);
            assert!((x - y).abs() < 1e-9, "{what}: R {x} vs {y}");
        }
        let (x, y) = (c.extrinsics.translation[i], rig.extrinsics.translation[i]);
        assert!((x - y).abs() < 1e-6, "{what}: t {x} vs {y}");
    }
}

#[test]
fn every_import_form_gives_back_the_rig_and_bad_input_fails_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let rig = fringecast_sim::default_rig();
    let (cam, proj, e) = (&rig.camera, &rig.projector, &rig.extrinsics);
    let sizes = ["--camera-size", "640x480", "--projector-size", "1140x912"];
    let kc = write(d, "Kc.txt", &rows(&k_rows(cam)));
    let kp = write(
        d,
        "Kp.txt",
        &format!("[{}]", {
            let k = k_rows(proj);
            k.iter()
                .map(|r| {
                    r.iter()
                        .map(|v| format!("{v:.15e}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                })
                .collect::<Vec<_>>()
                .join("; ")
        }),
    );
    let dist = |c: &PinholeCamera| {
        c.distortion
            .to_array()
            .iter()
            .map(|v| format!("{v:.17e}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let dc = write(d, "Dc.txt", &format!("# k1 k2 p1 p2 k3\n{}\n", dist(cam)));
    let dp = write(d, "Dp.txt", &dist(proj));

    // 1. OpenCV FileStorage YAML
    let yml = write(
        d,
        "rig.yml",
        &fringecast_calib::to_opencv_yaml(&rig).unwrap(),
    );
    let c = run_ok(&cmd_args(&[], &[("--opencv", &yml)]), &d.join("c1.json"));
    assert_rig(&c, &rig, "OpenCV YAML");

    // the four intrinsics files of forms 2–4
    let intrinsics: [(&str, &Path); 4] = [
        ("--camera-matrix", &kc),
        ("--camera-dist", &dc),
        ("--projector-matrix", &kp),
        ("--projector-dist", &dp),
    ];

    // 2. intrinsics + one 3×4 [R | t] (camera → projector, mm)
    let pose = write(d, "pose.txt", &rows(&rt_rows(&e.rotation, &e.translation)));
    let args = cmd_args(&sizes, &[&intrinsics[..], &[("--pose", &*pose)]].concat());
    let c = run_ok(&args, &d.join("c2.json"));
    assert_rig(&c, &rig, "K + [R | t]");

    // 3. the inverse pose (projector → camera) as a Rodrigues vector and metres
    let ri = mat3_transpose(&e.rotation);
    let ti = mat3_mul_vec(&ri, &e.translation).map(|v| -v / 1000.0);
    let rv = write(d, "rvec.txt", &rows(&[rodrigues(&ri).to_vec()]));
    let tv = write(d, "tvec.txt", &rows(&[ti.to_vec()]));
    let args = cmd_args(
        &[
            &sizes[..],
            &["--convention", "projector-to-camera", "--unit-mm", "1000"],
        ]
        .concat(),
        &[
            &intrinsics[..],
            &[("--rotation", &*rv), ("--translation", &*tv)],
        ]
        .concat(),
    );
    let c = run_ok(&args, &d.join("c3.json"));
    assert_rig(&c, &rig, "Rodrigues + metres, projector → camera");

    // 4. two world poses, and 5. two projection matrices, of a board frame
    let rc = rotation_from_rodrigues([0.3, -0.2, 0.05]);
    let tc = [-60.0, 30.0, 700.0];
    let rp = mat3_mul(&e.rotation, &rc);
    let t = mat3_mul_vec(&e.rotation, &tc);
    let tp = [
        t[0] + e.translation[0],
        t[1] + e.translation[1],
        t[2] + e.translation[2],
    ];
    let cpose = write(d, "cam_pose.txt", &rows(&rt_rows(&rc, &tc)));
    let ppose = write(d, "proj_pose.txt", &rows(&rt_rows(&rp, &tp)));
    let args = cmd_args(
        &sizes,
        &[
            &intrinsics[..],
            &[("--camera-pose", &*cpose), ("--projector-pose", &*ppose)],
        ]
        .concat(),
    );
    let c = run_ok(&args, &d.join("c4.json"));
    assert_rig(&c, &rig, "world poses");

    let projection = |c: &PinholeCamera, r: &Mat3, t: &Vec3, lambda: f64| {
        let k = k_rows(c);
        let k = [
            [k[0][0], k[0][1], k[0][2]],
            [k[1][0], k[1][1], k[1][2]],
            [k[2][0], k[2][1], k[2][2]],
        ];
        let kr = mat3_mul(&k, r);
        let kt = mat3_mul_vec(&k, t);
        let m: Vec<Vec<f64>> = (0..3)
            .map(|i| {
                vec![kr[i][0], kr[i][1], kr[i][2], kt[i]]
                    .into_iter()
                    .map(|v| v * lambda)
                    .collect()
            })
            .collect();
        rows(&m)
    };
    // scaled and sign-flipped, as tools that normalise P[2][3] or ‖P‖ write them
    let pc = write(d, "Pc.txt", &projection(cam, &rc, &tc, -1.0 / 700.0));
    let pp = write(d, "Pp.txt", &projection(proj, &rp, &tp, 3.5));
    let args = cmd_args(
        &sizes,
        &[
            ("--camera-projection", &*pc),
            ("--camera-dist", &*dc),
            ("--projector-projection", &*pp),
            ("--projector-dist", &*dp),
        ],
    );
    let c = run_ok(&args, &d.join("c5.json"));
    assert_rig(&c, &rig, "projection matrices");

    // bad input: a message naming the problem, no output file
    let bad_k = write(d, "bad_k.txt", "1500 0\n0 1500\n");
    let bad_p = write(d, "bad_p.txt", "1 2 3 4\n2 4 6 8\n0 0 1 5\n");
    let not_r = write(d, "not_r.txt", "1 0 0 10\n0 2 0 0\n0 0 1 0\n");
    let files = |camera: &Path, pose_file: &Path| {
        cmd_args(
            &sizes,
            &[
                ("--camera-matrix", camera),
                ("--projector-matrix", &kp),
                ("--pose", pose_file),
            ],
        )
    };
    fails(&files(&bad_k, &pose), &d.join("x1.json"), "expected 3×3");
    fails(
        &files(&kc, &not_r),
        &d.join("x2.json"),
        "rotation is not a rotation",
    );
    let projections = |words: &[&str], camera: &Path| {
        cmd_args(
            words,
            &[
                ("--camera-projection", camera),
                ("--projector-projection", &pp),
            ],
        )
    };
    fails(&projections(&sizes, &bad_p), &d.join("x3.json"), "singular");
    fails(
        &projections(&[], &pc),
        &d.join("x4.json"),
        "--camera-size WxH is needed",
    );
    // an existing output is kept without --force
    let keep = d.join("keep.json");
    std::fs::write(&keep, b"keep").unwrap();
    let o2 = fc()
        .arg("import-calibration")
        .arg("--opencv")
        .arg(&yml)
        .arg("--out")
        .arg(&keep)
        .output()
        .unwrap();
    assert!(!o2.status.success());
    assert!(String::from_utf8_lossy(&o2.stderr).contains("--force"));
    assert_eq!(std::fs::read(&keep).unwrap(), b"keep");
}

/// An OpenCV file with another tool's key names and no image sizes (`M1`/`D1` for the camera,
/// `M4`/`D4` and `Rlp`/`Tlp` for the projector): without a mapping every missing key is named
/// at once; with `--keys` and `--camera-size`/`--projector-size` it gives back the rig.
#[test]
fn opencv_import_takes_key_mappings_and_sizes_when_the_file_has_none() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let rig = fringecast_sim::default_rig();
    let text = fringecast_calib::to_opencv_yaml(&rig).unwrap();
    let mut other = String::new();
    for line in text.lines() {
        if [
            "camera_width:",
            "camera_height:",
            "projector_width:",
            "projector_height:",
        ]
        .iter()
        .any(|k| line.starts_with(k))
        {
            continue;
        }
        let line = [
            ("K1:", "M1:"),
            ("K2:", "M4:"),
            ("D2:", "D4:"),
            ("R:", "Rlp:"),
            ("T:", "Tlp:"),
        ]
        .iter()
        .find(|(a, _)| line.starts_with(a))
        .map(|(a, b)| line.replacen(a, b, 1))
        .unwrap_or_else(|| line.to_string());
        other.push_str(&line);
        other.push('\n');
    }
    assert!(other.contains("M4:") && !other.contains("camera_width"));
    let yml = write(d, "other.yml", &other);
    let opencv = [("--opencv", yml.as_path())];
    // every missing key in one message, and the option that fixes it
    let o = fc()
        .arg("import-calibration")
        .args(cmd_args(&[], &opencv))
        .arg("--out")
        .arg(d.join("x.json"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    for needle in [
        "(projector_matrix)",
        "(projector_distortion)",
        "(rotation)",
        "(translation)",
        "camera image size",
        "projector image size",
        "--keys",
    ] {
        assert!(e.contains(needle), "expected {needle:?} in\n{e}");
    }
    assert!(
        !e.contains("(camera_matrix)"),
        "M1 is a built-in spelling:\n{e}"
    );
    assert!(!d.join("x.json").exists());
    // the mapping alone: the sizes are still missing, and named
    let keys = "projector_matrix=M4,projector_distortion=D4,rotation=Rlp,translation=Tlp";
    fails(
        &cmd_args(&["--keys", keys], &opencv),
        &d.join("x2.json"),
        "--camera-size",
    );
    // an unknown role is refused, naming the roles
    fails(
        &cmd_args(&["--keys", "projector=M4"], &opencv),
        &d.join("x3.json"),
        "projector_distortion",
    );
    // mapping and sizes: the rig
    let c = run_ok(
        &cmd_args(
            &[
                "--keys",
                keys,
                "--camera-size",
                "640x480",
                "--projector-size",
                "1140x912",
            ],
            &opencv,
        ),
        &d.join("c.json"),
    );
    assert_rig(&c, &rig, "OpenCV YAML with --keys and sizes");
    // sizes in the file win over the options
    let full = write(d, "rig.yml", &text);
    let c = run_ok(
        &cmd_args(
            &["--camera-size", "320x240"],
            &[("--opencv", full.as_path())],
        ),
        &d.join("c2.json"),
    );
    assert_eq!((c.camera.width, c.camera.height), (640, 480));
}
