//! Import and export of calibrations as OpenCV `FileStorage` text (YAML, or XML on import),
//! so that calibrations from other tools can be used and ours elsewhere.
//!
//! # Written keys and conventions
//!
//! ```yaml
//! %YAML:1.0
//! ---
//! camera_width: 640          # image sizes (pixels)
//! camera_height: 480
//! projector_width: 1140
//! projector_height: 912
//! K1: !!opencv-matrix        # camera matrix [fx 0 cx; 0 fy cy; 0 0 1] (pixels)
//! D1: !!opencv-matrix        # camera distortion 1×5 (k1, k2, p1, p2, k3), OpenCV's model
//! K2: !!opencv-matrix        # projector matrix
//! D2: !!opencv-matrix        # projector distortion 1×5
//! R: !!opencv-matrix         # 3×3 rotation, camera → projector: X_p = R X_c + T
//! T: !!opencv-matrix         # 3×1 translation (millimetres)
//! z_min: 600.                # optional working volume (camera z, mm)
//! z_max: 950.
//! ```
//!
//! These are exactly the outputs of OpenCV's `stereoCalibrate(…, K1, D1, K2, D2, …, R, T)`
//! with the camera as the first device and the projector as the second. Pixel coordinates use
//! OpenCV's convention (the centre of the top-left pixel is `(0, 0)`), which is
//! `fringecast-core`'s, so no half-pixel shift is applied either way. Doubles are written with
//! 17 significant digits, so a round trip preserves every parameter exactly.
//!
//! # Accepted on import
//!
//! The keys above, or the common alternatives ([`ROLES`]):
//!
//! | role | keys tried |
//! | --- | --- |
//! | `camera_matrix` | `K1`, `camera_matrix`, `cameraMatrix1`, `M1`, `cam_K`, `Kc` |
//! | `camera_distortion` | `D1`, `dist_coeffs`, `distortion_coefficients`, `distCoeffs1`, `cam_kc`, `kc` |
//! | `projector_matrix` | `K2`, `projector_matrix`, `cameraMatrix2`, `M2`, `proj_K`, `Kp` |
//! | `projector_distortion` | `D2`, `projector_dist_coeffs`, `projector_distortion_coefficients`, `distCoeffs2`, `proj_kc`, `kp` |
//! | `rotation` | `R`, `rotation` (3×3, or a 3-vector: Rodrigues) |
//! | `translation` | `T`, `translation` |
//! | `camera_size` | `camera_width` + `camera_height`, or `image_size`, `imageSize`, `camera_size`, `cam_size` as `[w, h]` |
//! | `projector_size` | `projector_width` + `projector_height`, or `projector_size`, `projectorSize`, `proj_size` |
//!
//! Other spellings (e.g. a rig file with `M4`/`D4` for the projector and `Rlp`/`Tlp` for its
//! pose) are mapped with [`YamlImport::keys`] (the command line's `--keys
//! projector_matrix=M4,projector_distortion=D4,rotation=Rlp,translation=Tlp`); sizes missing
//! from the file come from [`YamlImport::camera_size`]/`projector_size`. A file missing several
//! keys is refused with all of them named.
//! Distortion vectors of 4, 5, 8, 12 or 14 coefficients are accepted when every term past
//! `k3` is zero (the rational and thin-prism models are not supported). Matrices of `float`
//! or `double` are accepted.

use opencv::core::{FileNode, FileStorage, Mat, CV_64F};
use opencv::prelude::*;

use fringecast_core::{BrownDistortion, Calibration, DepthRange, Extrinsics, PinholeCamera};

use crate::error::{cv, CalibError};
use crate::solve::{mat3, mat_from};

/// The largest FileStorage text accepted on import.
pub const MAX_YAML_BYTES: usize = 1 << 20;

/// The calibration as OpenCV FileStorage YAML text (see the module docs).
pub fn to_opencv_yaml(calib: &Calibration) -> Result<String, CalibError> {
    calib.validate()?;
    let mut fs = FileStorage::new(
        ".yml",
        opencv::core::FileStorage_WRITE | opencv::core::FileStorage_MEMORY,
        "",
    )
    .map_err(cv("FileStorage (write)"))?;
    let w = |fs: &mut FileStorage, name: &str, v: usize| {
        fs.write_i32(name, v as i32)
            .map_err(cv("FileStorage::write"))
    };
    w(&mut fs, "camera_width", calib.camera.width)?;
    w(&mut fs, "camera_height", calib.camera.height)?;
    w(&mut fs, "projector_width", calib.projector.width)?;
    w(&mut fs, "projector_height", calib.projector.height)?;
    let wm = |fs: &mut FileStorage, name: &str, m: &Mat| {
        fs.write_mat(name, m).map_err(cv("FileStorage::write"))
    };
    wm(&mut fs, "K1", &mat3(&calib.camera.matrix())?)?;
    wm(
        &mut fs,
        "D1",
        &mat_from(&calib.camera.distortion.to_array(), 1, 5)?,
    )?;
    wm(&mut fs, "K2", &mat3(&calib.projector.matrix())?)?;
    wm(
        &mut fs,
        "D2",
        &mat_from(&calib.projector.distortion.to_array(), 1, 5)?,
    )?;
    wm(&mut fs, "R", &mat3(&calib.extrinsics.rotation)?)?;
    wm(
        &mut fs,
        "T",
        &mat_from(&calib.extrinsics.translation, 3, 1)?,
    )?;
    if let Some(d) = calib.depth_range {
        fs.write_f64("z_min", d.z_min)
            .map_err(cv("FileStorage::write"))?;
        fs.write_f64("z_max", d.z_max)
            .map_err(cv("FileStorage::write"))?;
    }
    fs.release_and_get_string()
        .map_err(cv("FileStorage::releaseAndGetString"))
}

fn node(fs: &FileStorage, names: &[&str]) -> Result<Option<FileNode>, CalibError> {
    for n in names {
        let node = fs.get(n).map_err(cv("FileStorage::operator[]"))?;
        if !node.is_none().map_err(cv("FileNode::isNone"))? {
            return Ok(Some(node));
        }
    }
    Ok(None)
}

fn matrix(fs: &FileStorage, names: &[&str]) -> Result<(Vec<f64>, i32, i32), CalibError> {
    let n = node(fs, names)?.ok_or_else(|| {
        CalibError::Yaml(format!(
            "missing {} (expected an opencv-matrix)",
            names.join(" / ")
        ))
    })?;
    let m = n
        .mat()
        .map_err(|e| CalibError::Yaml(format!("{}: not a matrix ({})", names[0], e.message)))?;
    if m.empty() {
        return Err(CalibError::Yaml(format!(
            "{}: empty or not a matrix",
            names[0]
        )));
    }
    if m.channels() != 1 {
        return Err(CalibError::Yaml(format!(
            "{}: {} channels, expected a single-channel matrix",
            names[0],
            m.channels()
        )));
    }
    let mut d = Mat::default();
    m.convert_to_def(&mut d, CV_64F)
        .map_err(cv("Mat::convertTo"))?;
    let d = if d.is_continuous() {
        d
    } else {
        d.try_clone().map_err(cv("Mat::clone"))?
    };
    let v = d
        .data_typed::<f64>()
        .map_err(cv("Mat::data_typed"))?
        .to_vec();
    if v.iter().any(|x| !x.is_finite()) {
        return Err(CalibError::Yaml(format!("{}: non-finite values", names[0])));
    }
    Ok((v, d.rows(), d.cols()))
}

fn integer(fs: &FileStorage, names: &[&str]) -> Result<Option<usize>, CalibError> {
    let Some(n) = node(fs, names)? else {
        return Ok(None);
    };
    let v = n.real().map_err(cv("FileNode::real"))?;
    if !(v.is_finite() && (1.0..=16_384.0).contains(&v) && v.fract() == 0.0) {
        return Err(CalibError::Yaml(format!(
            "{}: {v} (expected an image size of 1 to 16384 pixels)",
            names[0]
        )));
    }
    Ok(Some(v as usize))
}

fn size(
    fs: &FileStorage,
    wh: [&str; 2],
    seq: &[&str],
    what: &str,
) -> Result<(usize, usize), CalibError> {
    if let (Some(w), Some(h)) = (integer(fs, &[wh[0]])?, integer(fs, &[wh[1]])?) {
        return Ok((w, h));
    }
    if let Some(n) = node(fs, seq)? {
        let bad = || CalibError::Yaml(format!("{}: expected a sequence [width, height]", seq[0]));
        if !n.is_seq().map_err(cv("FileNode::isSeq"))?
            || n.size().map_err(cv("FileNode::size"))? != 2
        {
            return Err(bad());
        }
        let get = |i: i32| -> Result<usize, CalibError> {
            let v = n
                .at(i)
                .map_err(cv("FileNode::at"))?
                .real()
                .map_err(cv("FileNode::real"))?;
            if v.is_finite() && (1.0..=16_384.0).contains(&v) && v.fract() == 0.0 {
                Ok(v as usize)
            } else {
                Err(bad())
            }
        };
        return Ok((get(0)?, get(1)?));
    }
    Err(CalibError::Yaml(format!(
        "missing the {what} image size (expected {} and {}, or {} as [width, height])",
        wh[0], wh[1], seq[0]
    )))
}

fn camera(
    k: (Vec<f64>, i32, i32),
    d: (Vec<f64>, i32, i32),
    size: (usize, usize),
    what: &str,
) -> Result<PinholeCamera, CalibError> {
    let (k, kr, kc) = k;
    if (kr, kc) != (3, 3) {
        return Err(CalibError::Yaml(format!(
            "{what} matrix is {kr}×{kc}, expected 3×3"
        )));
    }
    if k[1].abs() > 1e-9 * k[0].abs()
        || k[3] != 0.0
        || k[6] != 0.0
        || k[7] != 0.0
        || (k[8] - 1.0).abs() > 1e-12
    {
        return Err(CalibError::Yaml(format!(
            "{what} matrix {k:?} is not [fx 0 cx; 0 fy cy; 0 0 1] (skew is not supported)"
        )));
    }
    let (d, dr, dc) = d;
    let n = d.len();
    if !(dr == 1 || dc == 1) || ![4, 5, 8, 12, 14].contains(&n) {
        return Err(CalibError::Yaml(format!(
            "{what} distortion is {dr}×{dc}, expected a vector of 4, 5, 8, 12 or 14 coefficients"
        )));
    }
    if d.iter().skip(5).any(|&x| x != 0.0) {
        return Err(CalibError::Yaml(format!(
            "{what} distortion uses rational or thin-prism terms (coefficients past k3 are {:?}); only k1, k2, p1, p2, k3 are supported",
            &d[5..]
        )));
    }
    let g = |i: usize| d.get(i).copied().unwrap_or(0.0);
    Ok(PinholeCamera {
        width: size.0,
        height: size.1,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion: BrownDistortion::from_array([g(0), g(1), g(2), g(3), g(4)]),
    })
}

/// Which FileStorage key names each role of a calibration, beyond the built-in spellings
/// (tried first), and the image sizes to use when the file has none.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct YamlImport {
    /// `(role, key)` pairs; roles are those of [`ROLES`].
    pub keys: Vec<(String, String)>,
    /// Camera image size when the file has none.
    pub camera_size: Option<(usize, usize)>,
    /// Projector image size when the file has none.
    pub projector_size: Option<(usize, usize)>,
}

/// The roles of an imported calibration and their built-in key spellings (the table of
/// `docs/calibration-import.md`): OpenCV `stereoCalibrate` names, fringecast's own, the
/// `camera_matrix`/`distortion_coefficients` of OpenCV's calibration sample, `M1`/`D1`/`M2`/`D2`
/// of the stereo sample, and `cam_K`/`cam_kc`/`proj_K`/`proj_kc` of Moreno & Taubin's
/// scan3d-capture.
pub const ROLES: &[(&str, &[&str])] = &[
    (
        "camera_matrix",
        &["K1", "camera_matrix", "cameraMatrix1", "M1", "cam_K", "Kc"],
    ),
    (
        "camera_distortion",
        &[
            "D1",
            "dist_coeffs",
            "distortion_coefficients",
            "distCoeffs1",
            "cam_kc",
            "kc",
        ],
    ),
    (
        "projector_matrix",
        &[
            "K2",
            "projector_matrix",
            "cameraMatrix2",
            "M2",
            "proj_K",
            "Kp",
        ],
    ),
    (
        "projector_distortion",
        &[
            "D2",
            "projector_dist_coeffs",
            "projector_distortion_coefficients",
            "distCoeffs2",
            "proj_kc",
            "kp",
        ],
    ),
    ("rotation", &["R", "rotation"]),
    ("translation", &["T", "translation"]),
    (
        "camera_size",
        &["image_size", "imageSize", "camera_size", "cam_size"],
    ),
    (
        "projector_size",
        &["projector_size", "projectorSize", "proj_size"],
    ),
];

impl YamlImport {
    /// Parse a `role=key,role=key` mapping (the command line's `--keys`); unknown roles are
    /// errors naming the roles.
    pub fn parse_keys(text: &str) -> Result<Vec<(String, String)>, CalibError> {
        let mut out = Vec::new();
        for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let Some((role, key)) = part.split_once('=') else {
                return Err(CalibError::Yaml(format!(
                    "--keys: {part:?} is not role=key"
                )));
            };
            let (role, key) = (role.trim(), key.trim());
            if !ROLES.iter().any(|(r, _)| *r == role) || key.is_empty() {
                return Err(CalibError::Yaml(format!(
                    "--keys: unknown role {role:?} (expected one of {})",
                    ROLES.iter().map(|(r, _)| *r).collect::<Vec<_>>().join(", ")
                )));
            }
            out.push((role.to_string(), key.to_string()));
        }
        Ok(out)
    }

    fn names(&self, role: &str) -> Vec<String> {
        let mut v: Vec<String> = self
            .keys
            .iter()
            .filter(|(r, _)| r == role)
            .map(|(_, k)| k.clone())
            .collect();
        if let Some((_, b)) = ROLES.iter().find(|(r, _)| *r == role) {
            v.extend(b.iter().map(|s| s.to_string()));
        }
        v
    }
}

/// Refuse XML that is not framed as OpenCV writes it: an optional prolog `<?xml …?>` of
/// `name="value"` attributes only, then `<opencv_storage>` … `</opencv_storage>` at the end.
/// (OpenCV 4.6's FileStorage crashes, SIGSEGV, on `<?xml veht=`, an unterminated prolog;
/// found by the `calib_opencv_yaml` fuzz target.)
fn check_xml_frame(text: &str) -> Result<(), CalibError> {
    let bad = |what: &str| CalibError::Yaml(format!("XML: {what} (OpenCV FileStorage XML)"));
    let mut rest = text;
    if let Some(prolog) = rest.strip_prefix("<?xml") {
        let (attrs, after) = prolog
            .split_once("?>")
            .ok_or_else(|| bad("the <?xml prolog is not closed by ?>"))?;
        let mut a = attrs.trim();
        while !a.is_empty() {
            let (name, value) = a
                .split_once('=')
                .ok_or_else(|| bad("expected name=\"value\" attributes in the <?xml prolog"))?;
            let name = name.trim();
            let value = value.trim_start();
            let q = value.chars().next().filter(|c| matches!(c, '"' | '\''));
            let (Some(q), true) = (
                q,
                !name.is_empty()
                    && name
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | ':')),
            ) else {
                return Err(bad(
                    "expected name=\"value\" attributes in the <?xml prolog",
                ));
            };
            let (_, tail) = value[1..]
                .split_once(q)
                .ok_or_else(|| bad("an unterminated attribute value in the <?xml prolog"))?;
            a = tail.trim_start();
        }
        rest = after.trim_start();
    }
    if !rest.starts_with("<opencv_storage>") || !rest.trim_end().ends_with("</opencv_storage>") {
        return Err(bad("expected <opencv_storage> … </opencv_storage>"));
    }
    Ok(())
}

/// Refuse YAML whose lines OpenCV's reader cannot be trusted with. Outside a flow collection
/// (`[…]`, `{…}` opened where a value begins, which may span lines) every line after the
/// `%YAML` header must be blank, a comment, `---`/`...` alone on their line, a `key: value` or
/// a `- item`, indented by spaces to the column of an enclosing key or deeper; after a `...`
/// only another `---`. Flow collections must close in order, at most 8 deep, with nothing but
/// a comment after them; quoted strings must end on their line.
///
/// Why: OpenCV 4.6's `YAMLParser::parse` (modules/core/src/persistence_yml.cpp), once its
/// first document has ended, steps over three characters and from then on loops forever on a
/// `-` that does not begin `---`. A document ends at a `...` in column 1 or at a line less
/// indented than its first key, so each shape that gets there is refused: an indented first
/// key followed by a less indented one (`" a: 1\nb: -3\n"`), a key on the marker's line
/// (`"---t: 1\nT:\n-"`), anything but `---` after `...` (`"-A\n...\n-"`). All were found by the
/// `calib_opencv_yaml` fuzz target (sessions 12–15). To know which lines are block lines this
/// follows OpenCV in opening a flow collection only where a value begins (`a: x[` is the
/// string `x[`, `a: [` a sequence).
fn check_yaml_lines(text: &str) -> Result<(), CalibError> {
    let bad = |n: usize, line: &str, what: &str| {
        CalibError::Yaml(format!(
            "line {}: {:?}: {what} (OpenCV FileStorage YAML)",
            n + 1,
            line.trim().chars().take(40).collect::<String>()
        ))
    };
    // OpenCV ends a line at `\0` and `\r` and refuses other control characters: `\r` alone
    // would hide the rest of a line from OpenCV but not from this check
    if let Some((n, c)) = text
        .replace("\r\n", "\n")
        .lines()
        .enumerate()
        .find_map(|(n, l)| l.chars().find(|c| c.is_control()).map(|c| (n, c)))
    {
        return Err(CalibError::Yaml(format!(
            "line {}: the control character {c:?}, expected printable text{} (OpenCV FileStorage \
             YAML)",
            n + 1,
            if c == '\t' { " indented by spaces" } else { "" }
        )));
    }
    let mut flow = Flow::default();
    // the columns of the enclosing keys
    let mut levels: Vec<usize> = Vec::new();
    // after a `...` (document end) line
    let mut ended = false;
    for (n, line) in text.lines().enumerate().skip(1) {
        if !flow.closers.is_empty() {
            flow.scan(line).map_err(|e| bad(n, line, &e))?;
            continue;
        }
        let body = line.trim_matches(' ');
        if body.is_empty() || body.starts_with('#') {
            continue;
        }
        if let Some((marker, rest)) = ["---", "..."]
            .iter()
            .find_map(|m| line.strip_prefix(m).map(|r| (m, r.trim_matches(' '))))
        {
            if !rest.is_empty() && !rest.starts_with('#') {
                return Err(bad(
                    n,
                    line,
                    &format!(
                        "{:?} after the document marker `{marker}`, expected the marker on a \
                         line of its own",
                        rest.chars().take(20).collect::<String>()
                    ),
                ));
            }
        }
        let start = line.starts_with("---");
        if ended && !start {
            return Err(bad(
                n,
                line,
                "expected `---` (another document) or nothing after the document end `...`",
            ));
        }
        if start {
            ended = false;
            levels.clear();
            continue;
        }
        if line.starts_with("...") {
            ended = true;
            continue;
        }
        let indent = line.len() - line.trim_start_matches(' ').len();
        match levels.last() {
            Some(&top) if indent <= top => {
                while levels.last().is_some_and(|&t| indent < t) {
                    levels.pop();
                }
                if levels.last() != Some(&indent) {
                    return Err(bad(
                        n,
                        line,
                        &format!("indented by {indent}, expected the column of an enclosing key"),
                    ));
                }
            }
            _ => levels.push(indent),
        }
        let rest = line[indent..].trim_end_matches(' ');
        let value = if rest == "-" || rest.starts_with("- ") {
            rest[1..].trim_start_matches(' ')
        } else if rest.starts_with('-') {
            return Err(bad(n, line, "expected `- item` (a space after the dash)"));
        } else {
            match rest.split_once(':') {
                Some((key, v)) if v.is_empty() || v.starts_with(' ') => {
                    if key.trim_matches(' ').is_empty() {
                        return Err(bad(n, line, "an empty key, expected `key: value`"));
                    }
                    v.trim_start_matches(' ')
                }
                Some(_) => return Err(bad(n, line, "expected a space after `key:`")),
                None => {
                    return Err(bad(n, line, "expected `key: value`, `- item` or a comment"));
                }
            }
        };
        block_value(value, &mut flow).map_err(|e| bad(n, line, &e))?;
    }
    if !flow.closers.is_empty() {
        return Err(CalibError::Yaml(format!(
            "a flow collection not closed at the end (expected {:?}) (OpenCV FileStorage YAML)",
            flow.closers
                .iter()
                .rev()
                .map(|&c| c as char)
                .collect::<String>()
        )));
    }
    Ok(())
}

/// Flow collections (`[…]`, `{…}`) open across lines, as OpenCV's reader follows them.
#[derive(Default)]
struct Flow {
    /// The closing bracket of each open collection, innermost last.
    closers: Vec<u8>,
    /// At the start of an element (after `[`, `{`, `,` or a flow map's `key:`): a bracket or
    /// a quote here opens a collection or a string.
    at_start: bool,
    /// In a flow map, before an element's `key:`.
    at_key: bool,
}

impl Flow {
    /// (OpenCV writes one level, a matrix's `data: [ … ]`; 328 bytes nesting `{` some 80 deep
    /// kept OpenCV 4.6's reader busy for over 30 s: found by the fuzz target in session 14)
    const MAX_DEPTH: usize = 8;

    fn open(&mut self, c: u8) -> Result<(), String> {
        self.closers.push(if c == b'[' { b']' } else { b'}' });
        if self.closers.len() > Self::MAX_DEPTH {
            return Err(format!(
                "flow collections ([…], {{…}}) nested more than {} deep",
                Self::MAX_DEPTH
            ));
        }
        self.at_start = true;
        self.at_key = c == b'{';
        Ok(())
    }

    /// Follow `s` (a value starting with `[`/`{`, or a line inside a collection) to its end
    /// or to where the outermost collection closes, after which only a comment may follow.
    fn scan(&mut self, s: &str) -> Result<(), String> {
        let b = s.as_bytes();
        let mut i = 0;
        while i < b.len() {
            let c = b[i];
            if c == b' ' {
                i += 1;
                continue;
            }
            if c == b'#' && (self.at_start || i == 0 || b[i - 1] == b' ') {
                return Ok(()); // a comment to the end of the line
            }
            if self.at_key && !matches!(c, b'}' | b',') {
                // OpenCV's key: everything up to the `:`
                let colon = s[i..]
                    .find(':')
                    .ok_or_else(|| "expected `key: value` in a flow map `{…}`".to_string())?;
                i += colon + 1;
                self.at_key = false;
                self.at_start = true;
                continue;
            }
            match c {
                b'[' | b'{' if self.at_start => self.open(c)?,
                b'"' | b'\'' if self.at_start => {
                    i = quoted_end(s, i).ok_or("a quoted string that does not end on its line")?;
                    self.at_start = false;
                    continue;
                }
                b'!' if self.at_start => {
                    // a tag (`!!str`): the element's value follows it
                    i += s[i..].find(' ').unwrap_or(s.len() - i);
                    continue;
                }
                b']' | b'}' => {
                    if self.closers.pop() != Some(c) {
                        return Err(format!(
                            "a `{}` that closes nothing or the wrong bracket",
                            c as char
                        ));
                    }
                    self.at_start = false;
                    self.at_key = false;
                    if self.closers.is_empty() {
                        let rest = s[i + 1..].trim_matches(' ');
                        if !rest.is_empty() && !rest.starts_with('#') {
                            return Err(format!(
                                "{:?} after the closing `{}`, expected the end of the line",
                                rest.chars().take(20).collect::<String>(),
                                c as char
                            ));
                        }
                        return Ok(());
                    }
                }
                b',' => {
                    self.at_start = true;
                    self.at_key = self.closers.last() == Some(&b'}');
                }
                _ => self.at_start = false,
            }
            i += 1;
        }
        Ok(())
    }
}

/// The value after a block `key:` or `- `: empty, a comment, a tag, a quoted string, a flow
/// collection (which `flow` then follows across lines), or a plain scalar, in which a `:`
/// makes the rest a nested `key: value` (as OpenCV reads `a: b: 1`).
fn block_value(mut v: &str, flow: &mut Flow) -> Result<(), String> {
    loop {
        if let Some(t) = v.strip_prefix('!') {
            v = t
                .split_once(' ')
                .map_or("", |(_, r)| r.trim_start_matches(' '));
            continue;
        }
        let Some(&c) = v.as_bytes().first() else {
            return Ok(());
        };
        match c {
            b'#' => return Ok(()),
            b'[' | b'{' => {
                flow.open(c)?;
                return flow.scan(&v[1..]);
            }
            b'"' | b'\'' => {
                let end =
                    quoted_end(v, 0).ok_or("a quoted string that does not end on its line")?;
                let rest = v[end..].trim_matches(' ');
                if !rest.is_empty() && !rest.starts_with('#') {
                    return Err(format!(
                        "{:?} after a quoted string, expected the end of the line",
                        rest.chars().take(20).collect::<String>()
                    ));
                }
                return Ok(());
            }
            b'-' if v == "-" || v.starts_with("- ") => v = v[1..].trim_start_matches(' '),
            _ => match v.split_once(':') {
                Some((key, rest)) => {
                    if key.trim_matches(' ').is_empty() {
                        return Err("an empty key, expected `key: value`".into());
                    }
                    v = rest.trim_start_matches(' ');
                }
                None => return Ok(()),
            },
        }
    }
}

/// The index after the quoted string starting at `s[at]` (`'…'` with `''` for a quote, `"…"`
/// with backslash escapes), or `None` when it does not end in `s`.
fn quoted_end(s: &str, at: usize) -> Option<usize> {
    let b = s.as_bytes();
    let q = b[at];
    let mut i = at + 1;
    while i < b.len() {
        match b[i] {
            b'\\' if q == b'"' => i += 1,
            c if c == q => {
                if q == b'\'' && b.get(i + 1) == Some(&b'\'') {
                    i += 1;
                } else {
                    return Some(i + 1);
                }
            }
            _ => {}
        }
        i += 1;
    }
    None
}

/// Read a calibration from OpenCV FileStorage text (YAML or XML; see the module docs).
pub fn from_opencv_yaml(text: &str) -> Result<Calibration, CalibError> {
    from_opencv_yaml_with(text, &YamlImport::default())
}

/// [`from_opencv_yaml`] with extra key names and fallback sizes. Every missing key is named
/// in one error.
pub fn from_opencv_yaml_with(text: &str, opts: &YamlImport) -> Result<Calibration, CalibError> {
    if text.len() > MAX_YAML_BYTES {
        return Err(CalibError::Yaml(format!(
            "{} bytes, expected at most {MAX_YAML_BYTES}",
            text.len()
        )));
    }
    if text.contains('\0') {
        return Err(CalibError::Yaml("text contains a NUL byte".into()));
    }
    let trimmed = text.trim_start();
    if !(trimmed.starts_with("%YAML")
        || trimmed.starts_with("<?xml")
        || trimmed.starts_with("<opencv_storage"))
    {
        return Err(CalibError::Yaml(
            "not OpenCV FileStorage text (expected a %YAML:1.0 or <?xml header)".into(),
        ));
    }
    if trimmed.starts_with("%YAML") {
        check_yaml_lines(trimmed)?;
    } else {
        check_xml_frame(trimmed)?;
    }
    let fs = FileStorage::new(
        text,
        opencv::core::FileStorage_READ | opencv::core::FileStorage_MEMORY,
        "",
    )
    .map_err(|e| CalibError::Yaml(format!("cannot parse: {}", e.message)))?;
    if !fs.is_opened().map_err(cv("FileStorage::isOpened"))? {
        return Err(CalibError::Yaml("cannot parse the text".into()));
    }
    let names = |role: &str| opts.names(role);
    fn refs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    // every missing key at once
    let mut missing = Vec::new();
    for role in [
        "camera_matrix",
        "camera_distortion",
        "projector_matrix",
        "projector_distortion",
        "rotation",
        "translation",
    ] {
        let n = names(role);
        if node(&fs, &refs(&n))?.is_none() {
            missing.push(format!("{} ({role})", n.join(" / ")));
        }
    }
    let sized = |wh: [&str; 2], role: &str, fallback: Option<(usize, usize)>, what: &str| {
        let n = names(role);
        match size(&fs, wh, &refs(&n), what) {
            Ok(s) => Ok(Some(s)),
            Err(e) => match fallback {
                Some(s) => Ok(Some(s)),
                None if node(&fs, &refs(&n)).ok().flatten().is_some() => Err(e),
                None => Ok(None),
            },
        }
    };
    let cam_size = sized(
        ["camera_width", "camera_height"],
        "camera_size",
        opts.camera_size,
        "camera",
    )?;
    let proj_size = sized(
        ["projector_width", "projector_height"],
        "projector_size",
        opts.projector_size,
        "projector",
    )?;
    if cam_size.is_none() {
        missing.push(format!(
            "the camera image size (camera_width and camera_height, or {} as [width, height]; \
             or give --camera-size)",
            names("camera_size").join(" / ")
        ));
    }
    if proj_size.is_none() {
        missing.push(format!(
            "the projector image size (projector_width and projector_height, or {} as [width, \
             height]; or give --projector-size)",
            names("projector_size").join(" / ")
        ));
    }
    // a camera that is there is checked first (its own errors are more specific)
    let cam_here = !missing
        .iter()
        .any(|m| m.ends_with("(camera_matrix)") || m.ends_with("(camera_distortion)"));
    let cam = match cam_size {
        Some(size) if cam_here => {
            let k1 = matrix(&fs, &refs(&names("camera_matrix")))?;
            let d1 = matrix(&fs, &refs(&names("camera_distortion")))?;
            Some(camera(k1, d1, size, "camera (K1)")?)
        }
        _ => None,
    };
    if !missing.is_empty() {
        return Err(CalibError::Yaml(format!(
            "missing {} (name other keys with --keys role=key,…)",
            missing.join("; ")
        )));
    }
    let Some(cam) = cam else {
        return Err(CalibError::Yaml("missing the camera".into()));
    };
    let proj_size = proj_size.unwrap_or((0, 0));
    let k2 = matrix(&fs, &refs(&names("projector_matrix")))?;
    let d2 = matrix(&fs, &refs(&names("projector_distortion")))?;
    let proj = camera(k2, d2, proj_size, "projector (K2)")?;
    let (r, rr, rc) = matrix(&fs, &refs(&names("rotation")))?;
    let rotation = match (rr, rc) {
        (3, 3) => [[r[0], r[1], r[2]], [r[3], r[4], r[5]], [r[6], r[7], r[8]]],
        (3, 1) | (1, 3) => fringecast_core::rotation_from_rodrigues([r[0], r[1], r[2]]),
        _ => {
            return Err(CalibError::Yaml(format!(
                "R is {rr}×{rc}, expected a 3×3 matrix or a 3-vector"
            )))
        }
    };
    let (t, tr, tc) = matrix(&fs, &refs(&names("translation")))?;
    if t.len() != 3 || !(tr == 1 || tc == 1) {
        return Err(CalibError::Yaml(format!(
            "T is {tr}×{tc}, expected a 3-vector"
        )));
    }
    let depth_range = match (node(&fs, &["z_min"])?, node(&fs, &["z_max"])?) {
        (Some(a), Some(b)) => Some(DepthRange {
            z_min: a.real().map_err(cv("FileNode::real"))?,
            z_max: b.real().map_err(cv("FileNode::real"))?,
        }),
        (None, None) => None,
        _ => {
            return Err(CalibError::Yaml(
                "z_min and z_max must be given together".into(),
            ))
        }
    };
    let calib = Calibration {
        camera: cam,
        projector: proj,
        extrinsics: Extrinsics {
            rotation,
            translation: [t[0], t[1], t[2]],
        },
        depth_range,
        projector_pixels: fringecast_core::PixelGeometry::Square,
    };
    calib.validate()?;
    Ok(calib)
}

#[cfg(test)]
mod tests {
    use super::*;
    use fringecast_core::rotation_from_rodrigues;

    fn calib() -> Calibration {
        Calibration {
            camera: PinholeCamera {
                width: 640,
                height: 480,
                fx: 1499.7941403335808,
                fy: 1499.7770700898611,
                cx: 319.0099863879417,
                cy: 240.93053631419383,
                distortion: BrownDistortion {
                    k1: -0.08114107001332772,
                    k2: 0.0895866913060408,
                    p1: 0.000572386992802094,
                    p2: -0.00037266609472751865,
                    k3: 1.2345678901234567e-3,
                },
            },
            projector: PinholeCamera {
                width: 1140,
                height: 912,
                fx: 2099.6806837543545,
                fy: 2099.562018756791,
                cx: 569.0854169457409,
                cy: 456.1186770632854,
                distortion: BrownDistortion {
                    k1: -3.403963813353425e-4,
                    k2: 0.020578021192059315,
                    p1: 1.0277707106468939e-4,
                    p2: -1.1411485154055603e-4,
                    k3: 0.0,
                },
            },
            extrinsics: Extrinsics {
                rotation: rotation_from_rodrigues([0.0012345, -0.3141592653589793, 0.0009876]),
                translation: [-216.29473490838257, -0.021296548756062097, 70.29791381209],
            },
            depth_range: Some(DepthRange {
                z_min: 580.0,
                z_max: 930.5,
            }),
            projector_pixels: fringecast_core::PixelGeometry::Square,
        }
    }

    #[test]
    fn round_trip_preserves_every_parameter_exactly() {
        let c = calib();
        let text = to_opencv_yaml(&c).unwrap();
        assert!(text.starts_with("%YAML:1.0"), "{text}");
        for key in [
            "K1:",
            "D1:",
            "K2:",
            "D2:",
            "R:",
            "T:",
            "camera_width: 640",
            "projector_height: 912",
            "z_min:",
        ] {
            assert!(text.contains(key), "{key} missing in\n{text}");
        }
        let back = from_opencv_yaml(&text).unwrap();
        assert_eq!(back, c, "\n{text}");
        // without a depth range too
        let mut c2 = c.clone();
        c2.depth_range = None;
        assert_eq!(from_opencv_yaml(&to_opencv_yaml(&c2).unwrap()).unwrap(), c2);
    }

    #[test]
    fn reads_other_tools_key_names_rotation_vectors_and_float_matrices() {
        let text = "%YAML:1.0\n---\nimage_size: [ 640, 480 ]\nprojector_size: [ 1140, 912 ]\n\
cameraMatrix1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: f\n   data: [ 1500., 0., 319.5, 0., 1500., 239.5, 0., 0., 1. ]\n\
distCoeffs1: !!opencv-matrix\n   rows: 1\n   cols: 4\n   dt: d\n   data: [ -0.1, 0.05, 0., 0. ]\n\
cameraMatrix2: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 2100., 0., 569.5, 0., 2100., 455.5, 0., 0., 1. ]\n\
distCoeffs2: !!opencv-matrix\n   rows: 8\n   cols: 1\n   dt: d\n   data: [ 0., 0., 0., 0., 0., 0., 0., 0. ]\n\
R: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0., -0.3, 0. ]\n\
T: !!opencv-matrix\n   rows: 1\n   cols: 3\n   dt: d\n   data: [ -200., 0., 60. ]\n";
        let c = from_opencv_yaml(text).unwrap();
        assert_eq!(
            (
                c.camera.width,
                c.camera.height,
                c.projector.width,
                c.projector.height
            ),
            (640, 480, 1140, 912)
        );
        assert_eq!(c.camera.distortion.k1, -0.1f64);
        assert_eq!(c.camera.cx, 319.5);
        assert_eq!(
            c.extrinsics.rotation,
            rotation_from_rodrigues([0.0, -0.3, 0.0])
        );
        assert_eq!(c.extrinsics.translation, [-200.0, 0.0, 60.0]);
        assert_eq!(c.depth_range, None);
    }

    #[test]
    fn other_key_spellings_are_mapped_all_missing_keys_named_and_sizes_given() {
        let m = |name: &str, r: i32, c: i32, data: &str| {
            format!("{name}: !!opencv-matrix\n   rows: {r}\n   cols: {c}\n   dt: d\n   data: [ {data} ]\n")
        };
        let text = format!(
            "%YAML:1.0\n---\n{}{}{}{}{}{}",
            m("M1", 3, 3, "1500., 0., 319.5, 0., 1500., 239.5, 0., 0., 1."),
            m("D1", 1, 5, "-0.1, 0.05, 0., 0., 0."),
            m("M4", 3, 3, "2100., 0., 569.5, 0., 2100., 455.5, 0., 0., 1."),
            m("D4", 1, 5, "0., 0., 0., 0., 0."),
            m("Rlp", 3, 1, "0., -0.3, 0."),
            m("Tlp", 3, 1, "-200., 0., 60."),
        );
        // without a mapping: every missing role at once, and both sizes
        let e = from_opencv_yaml(&text).unwrap_err().to_string();
        for want in [
            "(projector_matrix)",
            "(projector_distortion)",
            "(rotation)",
            "(translation)",
            "camera image size",
            "--camera-size",
            "--keys",
        ] {
            assert!(e.contains(want), "{want} not in {e}");
        }
        assert!(!e.contains("(camera_matrix)"), "{e}");
        let opts = YamlImport {
            keys: YamlImport::parse_keys(
                "projector_matrix=M4, projector_distortion=D4,rotation=Rlp,translation=Tlp",
            )
            .unwrap(),
            camera_size: Some((640, 480)),
            projector_size: Some((1140, 912)),
        };
        let c = from_opencv_yaml_with(&text, &opts).unwrap();
        assert_eq!((c.camera.width, c.camera.height), (640, 480));
        assert_eq!((c.projector.width, c.projector.height), (1140, 912));
        assert_eq!(c.projector.fx, 2100.0);
        assert_eq!(c.extrinsics.translation, [-200.0, 0.0, 60.0]);
        // sizes in the file win over the fallback
        let sized = format!("{text}camera_width: 320\ncamera_height: 240\n");
        let c = from_opencv_yaml_with(&sized, &opts).unwrap();
        assert_eq!((c.camera.width, c.camera.height), (320, 240));
        let e = YamlImport::parse_keys("lens=M4").unwrap_err().to_string();
        assert!(
            e.contains("unknown role") && e.contains("projector_matrix"),
            "{e}"
        );
    }

    #[test]
    fn bad_files_say_what_is_missing_or_wrong() {
        let good = to_opencv_yaml(&calib()).unwrap();
        let e = from_opencv_yaml("camera: 1").unwrap_err().to_string();
        assert!(e.contains("%YAML"), "{e}");
        let no_t: String = {
            let i = good.find("T: !!opencv-matrix").unwrap();
            let j = good[i..].find("]").unwrap() + i + 1;
            format!("{}{}", &good[..i], &good[j..])
        };
        let e = from_opencv_yaml(&no_t).unwrap_err().to_string();
        assert!(e.contains("missing T"), "{e}");
        let no_size = good.replace("camera_width: 640\n", "");
        let e = from_opencv_yaml(&no_size).unwrap_err().to_string();
        assert!(e.contains("camera image size"), "{e}");
        let rational = "%YAML:1.0\n---\ncamera_width: 640\ncamera_height: 480\nprojector_width: 1140\nprojector_height: 912\n\
K1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 1500., 0., 319.5, 0., 1500., 239.5, 0., 0., 1. ]\n\
D1: !!opencv-matrix\n   rows: 1\n   cols: 8\n   dt: d\n   data: [ 0., 0., 0., 0., 0., 0.1, 0., 0. ]\n";
        let e = from_opencv_yaml(rational).unwrap_err().to_string();
        assert!(e.contains("rational or thin-prism"), "{e}");
        let e = from_opencv_yaml("%YAML:1.0\n---\nK1: [ unclosed\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("OpenCV calibration file"), "{e}");
    }

    #[test]
    fn flow_collections_nested_deeper_than_eight_are_refused() {
        let ok = format!("%YAML:1.0\n---\nK1: {}1{}\n", "[".repeat(8), "]".repeat(8));
        assert!(check_yaml_lines(&ok).is_ok());
        for deep in [
            format!("%YAML:1.0\n---\nK1: {}1{}\n", "[".repeat(9), "]".repeat(9)),
            format!(
                "%YAML:1.0\n---\nK1: {}1{}\n",
                "{a: ".repeat(9),
                "}".repeat(9)
            ),
            format!(
                "%YAML:1.0\n---\nK1: [\n{}1{}\n",
                "[".repeat(8),
                "]".repeat(9)
            ),
        ] {
            let e = check_yaml_lines(&deep).unwrap_err().to_string();
            assert!(
                (e.contains("line 3") || e.contains("line 4"))
                    && e.contains("nested more than 8 deep"),
                "{e}"
            );
        }
        // a bracket inside a plain string opens nothing (OpenCV reads `x[[` as a string), nor
        // one inside a flow map's key
        assert!(check_yaml_lines(&format!(
            "%YAML:1.0\nK1: x{}\nK2: {{ {}: 1 }}\n",
            "[".repeat(9),
            "{".repeat(9)
        ))
        .is_ok());
    }

    #[test]
    fn yaml_lines_opencv_loops_on_are_refused() {
        // found by the calib_opencv_yaml fuzz target: OpenCV 4.6 never returns on these
        for (bad, want) in [
            (
                "%YAML:1.0\n a: 1\nncv-\n ",
                "line 3: \"ncv-\": indented by 0",
            ),
            (
                "%YAML:1.0\n a:]\nncv-\n ",
                "line 2: \"a:]\": expected a space after `key:`",
            ),
            (
                "%YAML:1.0\na: 1\nncv-\nx: 2\n",
                "line 3: \"ncv-\": expected `key: value`",
            ),
            (
                "%YAML:1.0\n a: 1\nb: -3\n",
                "line 3: \"b: -3\": indented by 0",
            ),
            ("%YAML:1.0\na: 1\n: 2\n", "line 3: \": 2\": an empty key"),
            (
                "%YAML:1.0\na: 1\n-x\n",
                "expected `- item` (a space after the dash)",
            ),
            // session 15: `,oc[` is a string, not a sequence, so `...#ag` ends the document
            // and the `-` after it would loop OpenCV
            (
                "%YAML:1.0\n- ,oc[\n...#ag\n-#a.:\n",
                "line 4: \"-#a.:\": expected `---` (another document)",
            ),
            (
                "%YAML:1.0\n-,oc[\n...#ag\n-#a.:\n",
                "line 2: \"-,oc[\": expected `- item` (a space after the dash)",
            ),
        ] {
            let e = from_opencv_yaml(bad).unwrap_err().to_string();
            assert!(e.contains(want), "{bad:?}: {e}");
        }
        // control characters (OpenCV ends a line at a lone `\r`, which would hide `[` from it)
        for (bad, want) in [
            (
                "%YAML:1.0\n a: \r[\n...\n-\n",
                "line 2: the control character '\\r'",
            ),
            (
                "%YAML:1.0\na: 1\n\tb: 2\n",
                "line 3: the control character '\\t', expected printable text indented by spaces",
            ),
            ("%YAML:1.0\na: 1\0\n", "'\\0'"),
        ] {
            let e = check_yaml_lines(bad).unwrap_err().to_string();
            assert!(e.contains(want), "{bad:?}: {e}");
        }
        assert!(check_yaml_lines("%YAML:1.0\r\na: 1\r\nb: [ 1,\r\n 2 ]\r\n").is_ok());
        // only spaces are spaces: OpenCV reads U+3000 as text in column 1
        let e = check_yaml_lines("%YAML:1.0\n  a: 1\n\u{3000}\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3") && e.contains("indented by 0"), "{e}");
        // a comment at the start of a flow's continuation line
        assert!(check_yaml_lines("%YAML:1.0\nK1: [ 1\n# c\n, 2 ]\n").is_ok());
        // flow collections: closed in order, nothing after them, strings ended on their line
        for (bad, want) in [
            (
                "%YAML:1.0\nK1: [ 1, 2 }\n",
                "closes nothing or the wrong bracket",
            ),
            ("%YAML:1.0\nK1: [ 1, 2 ]1\n", "after the closing `]`"),
            (
                "%YAML:1.0\nK1: [ 1,\n 2 ]] \n",
                "\"]\" after the closing `]`",
            ),
            (
                "%YAML:1.0\nK1: [ 1,\n 2 } \n",
                "closes nothing or the wrong bracket",
            ),
            ("%YAML:1.0\nK1: [ \"a, 2 ]\n", "does not end on its line"),
            ("%YAML:1.0\nK1: 'a'b\n", "after a quoted string"),
            (
                "%YAML:1.0\nK1: { a }\n",
                "expected `key: value` in a flow map",
            ),
            ("%YAML:1.0\nK1: [ 1,\n", "not closed at the end"),
        ] {
            let e = check_yaml_lines(bad).unwrap_err().to_string();
            assert!(e.contains(want), "{bad:?}: {e}");
        }
        // a key on the document marker's line (OpenCV reads it in column 4)
        for (bad, marker) in [
            ("%YAML:1.\n---t:]\nT:\n-", "---"),
            ("%YAML:1.0\n--- t: 1\nT:\n- 1\n", "---"),
            ("%YAML:1.0\n---\nt: 1\n... x\n", "..."),
        ] {
            let e = from_opencv_yaml(bad).unwrap_err().to_string();
            assert!(
                e.contains("after the document marker") && e.contains(&format!("`{marker}`")),
                "{e}"
            );
        }
        assert!(check_yaml_lines("%YAML:1.0\n--- # c\nt: 1\n...  \n").is_ok());
        // after the document end, only another document (session 15's fuzzer: a 691-byte
        // calibration with `...` and `--` lines in it, minimised to the first of these)
        for bad in [
            "%YAML:1.\n- A\n...\n-",
            "%YAML:1.0\n---\na: 1\n...\n\n--\nb: 2\n",
            "%YAML:1.0\na: 1\n...\nb: 2\n",
        ] {
            let e = from_opencv_yaml(bad).unwrap_err().to_string();
            assert!(e.contains("after the document end `...`"), "{bad:?}: {e}");
        }
        assert!(check_yaml_lines("%YAML:1.0\n---\na: 1\n...\n# c\n\n---\nb: 2\n...\n").is_ok());
        // flow sequences may span lines, comments and strings may hold anything
        let ok = "%YAML:1.0\n---\nK1: !!opencv-matrix\n   rows: 1\n   cols: 3\n   dt: d\n   \
                  data: [ 1., 2.,\n       3. ]\n# a comment [\nname: \"a [ b\"\nl:\n  - 1\n  \
                  - { a: 1 }\nm:\n- 2\n...\n";
        assert!(check_yaml_lines(ok).is_ok());
    }
}
