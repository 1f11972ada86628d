//! Scenes for the virtual rig: surfaces with reflectance, in the camera frame (mm).

use std::f64::consts::PI;
use std::sync::Arc;

use fringecast_core::{mat3_mul_vec, mat3_transpose, rotation_from_rodrigues, Mat3, Vec3};

use crate::error::SimError;

/// Reflectance (albedo, 0–1 per RGB channel) as a function of a surface's 2D parameters.
pub type Albedo = Arc<dyn Fn(f64, f64) -> [f32; 3] + Send + Sync>;

/// A ray–surface intersection.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter (distance for unit directions).
    pub t: f64,
    /// Unit normal facing the ray origin's side.
    pub normal: Vec3,
    /// RGB reflectance at the hit.
    pub albedo: [f32; 3],
}

/// Something a ray can hit.
pub trait Surface: Send + Sync {
    /// The nearest hit with `1e-6 < t < t_max` of the ray `o + t·d` (`d` a unit vector).
    fn intersect(&self, o: Vec3, d: Vec3, t_max: f64) -> Option<Hit>;
}

#[inline]
fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
fn add_scaled(a: Vec3, d: Vec3, t: f64) -> Vec3 {
    [a[0] + t * d[0], a[1] + t * d[1], a[2] + t * d[2]]
}
#[inline]
fn normalize(a: Vec3) -> Vec3 {
    let n = dot(a, a).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}
fn facing(n: Vec3, d: Vec3) -> Vec3 {
    if dot(n, d) > 0.0 {
        [-n[0], -n[1], -n[2]]
    } else {
        n
    }
}

/// A rigid local frame: `world = R · local + origin`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Frame {
    pub rotation: Mat3,
    pub origin: Vec3,
}

impl Frame {
    /// A frame at `origin` rotated by the rotation vector `r` (radians).
    pub fn new(origin: Vec3, r: Vec3) -> Self {
        Self {
            rotation: rotation_from_rodrigues(r),
            origin,
        }
    }
    fn to_local(self, p: Vec3) -> Vec3 {
        mat3_mul_vec(&mat3_transpose(&self.rotation), &sub(p, self.origin))
    }
    fn dir_to_local(&self, d: Vec3) -> Vec3 {
        mat3_mul_vec(&mat3_transpose(&self.rotation), &d)
    }
    fn dir_to_world(&self, d: Vec3) -> Vec3 {
        mat3_mul_vec(&self.rotation, &d)
    }
}

/// The plane `z_local = 0` of a frame, optionally bounded to `|x| ≤ hx, |y| ≤ hy`; albedo by
/// local `(x, y)` in mm.
pub struct Plane {
    pub frame: Frame,
    pub half_size: Option<(f64, f64)>,
    pub albedo: Albedo,
}

impl Surface for Plane {
    fn intersect(&self, o: Vec3, d: Vec3, t_max: f64) -> Option<Hit> {
        let ol = self.frame.to_local(o);
        let dl = self.frame.dir_to_local(d);
        if dl[2].abs() < 1e-12 {
            return None;
        }
        let t = -ol[2] / dl[2];
        if !(t > 1e-6 && t < t_max) {
            return None;
        }
        let p = add_scaled(ol, dl, t);
        if let Some((hx, hy)) = self.half_size {
            if p[0].abs() > hx || p[1].abs() > hy {
                return None;
            }
        }
        Some(Hit {
            t,
            normal: facing(self.frame.dir_to_world([0.0, 0.0, 1.0]), d),
            albedo: (self.albedo)(p[0], p[1]),
        })
    }
}

/// A sphere; albedo by longitude/latitude (radians) in its frame.
pub struct Sphere {
    pub frame: Frame,
    pub radius: f64,
    pub albedo: Albedo,
}

impl Surface for Sphere {
    fn intersect(&self, o: Vec3, d: Vec3, t_max: f64) -> Option<Hit> {
        let oc = sub(o, self.frame.origin);
        let b = dot(oc, d);
        let c = dot(oc, oc) - self.radius * self.radius;
        let disc = b * b - c;
        if disc < 0.0 {
            return None;
        }
        let s = disc.sqrt();
        let t = [-b - s, -b + s]
            .into_iter()
            .find(|&t| t > 1e-6 && t < t_max)?;
        let p = add_scaled(o, d, t);
        let n = normalize(sub(p, self.frame.origin));
        let l = self.frame.dir_to_local(n);
        Some(Hit {
            t,
            normal: facing(n, d),
            albedo: (self.albedo)(l[0].atan2(-l[2]), l[1].asin()),
        })
    }
}

/// A box `|x| ≤ hx, |y| ≤ hy, |z| ≤ hz` in its frame; albedo by the local `(x, y)`.
pub struct Cuboid {
    pub frame: Frame,
    pub half: Vec3,
    pub albedo: Albedo,
}

impl Surface for Cuboid {
    fn intersect(&self, o: Vec3, d: Vec3, t_max: f64) -> Option<Hit> {
        let ol = self.frame.to_local(o);
        let dl = self.frame.dir_to_local(d);
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        let (mut n0, mut n1) = (0usize, 0usize);
        for a in 0..3 {
            if dl[a].abs() < 1e-15 {
                if ol[a].abs() > self.half[a] {
                    return None;
                }
                continue;
            }
            let ta = (-self.half[a] - ol[a]) / dl[a];
            let tb = (self.half[a] - ol[a]) / dl[a];
            let (lo, hi) = if ta < tb { (ta, tb) } else { (tb, ta) };
            if lo > t0 {
                t0 = lo;
                n0 = a;
            }
            if hi < t1 {
                t1 = hi;
                n1 = a;
            }
        }
        if t0 > t1 {
            return None;
        }
        let (t, axis) = if t0 > 1e-6 { (t0, n0) } else { (t1, n1) };
        if !(t > 1e-6 && t < t_max) {
            return None;
        }
        let p = add_scaled(ol, dl, t);
        let mut nl = [0.0; 3];
        nl[axis] = p[axis].signum();
        Some(Hit {
            t,
            normal: facing(self.frame.dir_to_world(nl), d),
            albedo: (self.albedo)(p[0], p[1]),
        })
    }
}

/// A height field over the plane `z_local = 0` of a frame: the surface `z_local = −h(x, y)`
/// (`h ≥ 0` rises toward the camera, which looks along `+z_local`), with `h ≤ h_max`.
pub struct HeightField {
    pub frame: Frame,
    pub h_max: f64,
    pub height: Arc<dyn Fn(f64, f64) -> f64 + Send + Sync>,
    pub albedo: Albedo,
}

impl HeightField {
    fn gap(&self, p: Vec3) -> f64 {
        // > 0: in front of the surface (camera side)
        -(p[2] + (self.height)(p[0], p[1]))
    }
}

impl Surface for HeightField {
    fn intersect(&self, o: Vec3, d: Vec3, t_max: f64) -> Option<Hit> {
        let ol = self.frame.to_local(o);
        let dl = self.frame.dir_to_local(d);
        // Parameter range where the ray is inside the slab −h_max−1 ≤ z ≤ 0.
        let (mut ta, tb) = if dl[2].abs() < 1e-12 {
            if ol[2] > 0.0 || ol[2] < -self.h_max - 1.0 {
                return None;
            }
            (0.0, t_max)
        } else {
            let t_front = (-self.h_max - 1.0 - ol[2]) / dl[2];
            let t_back = -ol[2] / dl[2];
            let (a, b) = if t_front < t_back {
                (t_front, t_back)
            } else {
                (t_back, t_front)
            };
            (a.max(1e-6), b.min(t_max))
        };
        if ta >= tb {
            return None;
        }
        let mut ga = self.gap(add_scaled(ol, dl, ta));
        if ga <= 0.0 {
            // starts inside (a shadow ray leaving the surface): step off first
            ta += 0.05;
            ga = self.gap(add_scaled(ol, dl, ta));
            if ga <= 0.0 {
                return None;
            }
        }
        let mut t = ta;
        let mut g = ga;
        let hit_t = loop {
            let step = (0.4 * g).max(0.05);
            let tn = (t + step).min(tb);
            let gn = self.gap(add_scaled(ol, dl, tn));
            if gn <= 0.0 {
                // bisection between t (outside) and tn (inside)
                let (mut lo, mut hi) = (t, tn);
                for _ in 0..40 {
                    let mid = 0.5 * (lo + hi);
                    if self.gap(add_scaled(ol, dl, mid)) > 0.0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                break 0.5 * (lo + hi);
            }
            if tn >= tb {
                return None;
            }
            t = tn;
            g = gn;
        };
        let p = add_scaled(ol, dl, hit_t);
        let e = 0.01;
        let hx = ((self.height)(p[0] + e, p[1]) - (self.height)(p[0] - e, p[1])) / (2.0 * e);
        let hy = ((self.height)(p[0], p[1] + e) - (self.height)(p[0], p[1] - e)) / (2.0 * e);
        let nl = normalize([hx, hy, 1.0]);
        Some(Hit {
            t: hit_t,
            normal: facing(self.frame.dir_to_world(nl), d),
            albedo: (self.albedo)(p[0], p[1]),
        })
    }
}

macro_rules! opaque_debug {
    ($($t:ident),*) => {$(
        impl std::fmt::Debug for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.debug_struct(stringify!($t)).field("frame", &self.frame).finish_non_exhaustive()
            }
        }
    )*};
}
opaque_debug!(Plane, Sphere, Cuboid, HeightField);

/// A set of surfaces; rays hit the nearest.
#[derive(Default)]
pub struct Scene {
    pub surfaces: Vec<Box<dyn Surface>>,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Scene({} surfaces)", self.surfaces.len())
    }
}

impl Scene {
    /// The nearest hit over all surfaces.
    pub fn intersect(&self, o: Vec3, d: Vec3, t_max: f64) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut tm = t_max;
        for s in &self.surfaces {
            if let Some(h) = s.intersect(o, d, tm) {
                tm = h.t;
                best = Some(h);
            }
        }
        best
    }

    /// True when anything lies on the segment from `o` along `d` shorter than `t_max`.
    pub fn occluded(&self, o: Vec3, d: Vec3, t_max: f64) -> bool {
        self.surfaces
            .iter()
            .any(|s| s.intersect(o, d, t_max).is_some())
    }
}

/// The named scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SceneKind {
    /// A sphere (r = 70 mm, centre near 700 mm) in front of a tilted textured plane at 780 mm;
    /// moves with time.
    Sphere,
    /// A five-step gauge (15 mm steps, 50 mm wide, 725–800 mm) on a flat base; static.
    Steps,
    /// A smooth textured head-and-shoulders height field (670–790 mm); turns its head with time.
    Bust,
}

/// Names accepted by [`SceneKind::parse`].
pub const SCENE_NAMES: &str = "sphere, steps, bust";

impl SceneKind {
    /// Parse a scene name.
    pub fn parse(name: &str) -> Result<Self, SimError> {
        match name {
            "sphere" => Ok(Self::Sphere),
            "steps" => Ok(Self::Steps),
            "bust" => Ok(Self::Bust),
            _ => Err(SimError::UnknownScene(name.to_string(), SCENE_NAMES)),
        }
    }

    /// The scene's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Sphere => "sphere",
            Self::Steps => "steps",
            Self::Bust => "bust",
        }
    }

    /// The scene at time `t` seconds (frame `i` of a sequence is at `t = i / 30`).
    pub fn build(self, t: f64) -> Scene {
        match self {
            Self::Sphere => sphere_scene(t),
            Self::Steps => steps_scene(),
            Self::Bust => bust_scene(t),
        }
    }
}

fn smooth_noise(x: f64, y: f64) -> f64 {
    // a few incommensurate sinusoids: smooth, deterministic "texture" in [−1, 1]
    ((0.031 * x + 0.017 * y).sin() * 0.5
        + (0.053 * x - 0.041 * y + 1.3).sin() * 0.3
        + (0.11 * x + 0.07 * y + 0.4).sin() * 0.2)
        .clamp(-1.0, 1.0)
}

fn sphere_scene(t: f64) -> Scene {
    let back = Plane {
        frame: Frame::new([0.0, 0.0, 780.0], [-8f64.to_radians(), 0.0, 0.0]),
        half_size: None,
        albedo: Arc::new(|x, y| {
            let v = (0.8 + 0.08 * smooth_noise(x, y)) as f32;
            [v, v * 0.97, v * 0.93]
        }),
    };
    let centre = [
        50.0 * (2.0 * PI * 0.25 * t).sin(),
        10.0 * (2.0 * PI * 0.15 * t).sin(),
        700.0 + 20.0 * (2.0 * PI * 0.4 * t).sin(),
    ];
    let ball = Sphere {
        frame: Frame::new(centre, [0.0, 0.6 * t, 0.0]),
        radius: 70.0,
        albedo: Arc::new(|lon, lat| {
            let band = 0.5 + 0.5 * (6.0 * lon).sin() * (4.0 * lat).cos();
            [
                (0.9 - 0.2 * band) as f32,
                (0.75 + 0.1 * band) as f32,
                (0.55 + 0.2 * band) as f32,
            ]
        }),
    };
    Scene {
        surfaces: vec![Box::new(back), Box::new(ball)],
    }
}

fn steps_scene() -> Scene {
    let base_z = 800.0;
    let mut surfaces: Vec<Box<dyn Surface>> = vec![Box::new(Plane {
        frame: Frame::new([0.0, 0.0, base_z], [0.0, 0.0, 0.0]),
        half_size: None,
        albedo: Arc::new(|x, y| {
            let v = (0.7 + 0.05 * smooth_noise(x, y)) as f32;
            [v, v, v]
        }),
    })];
    for i in 0..5 {
        let h = 15.0 * (i + 1) as f64;
        let x0 = -125.0 + 50.0 * i as f64;
        surfaces.push(Box::new(Cuboid {
            frame: Frame::new([x0 + 25.0, 0.0, base_z - h / 2.0], [0.0, 0.0, 0.0]),
            half: [25.0, 90.0, h / 2.0],
            albedo: Arc::new(move |x, y| {
                let v = (0.82 + 0.04 * smooth_noise(x + 40.0 * i as f64, y)) as f32;
                [v, v * 0.98, v * 0.95]
            }),
        }));
    }
    Scene { surfaces }
}

/// Height of the bust (mm toward the camera) at local `(x, y)` (mm; `y` down).
pub fn bust_height(x: f64, y: f64) -> f64 {
    let g = |dx: f64, dy: f64, sx: f64, sy: f64| {
        (-(dx * dx) / (2.0 * sx * sx) - (dy * dy) / (2.0 * sy * sy)).exp()
    };
    let q = (x / 70.0).powi(2) + ((y + 20.0) / 92.0).powi(2);
    let head = if q < 1.0 {
        let inside = (1.0 - q).sqrt();
        95.0 * inside
            + inside.min(0.3) / 0.3
                * (24.0 * g(x, y + 12.0, 8.5, 15.0) // nose
                    - 7.0 * g(x - 27.0, y + 36.0, 10.0, 7.0) // eye sockets
                    - 7.0 * g(x + 27.0, y + 36.0, 10.0, 7.0)
                    + 5.0 * g(x, y - 28.0, 14.0, 4.5) // lips
                    + 4.0 * g(x - 48.0, y + 5.0, 10.0, 14.0) // cheeks
                    + 4.0 * g(x + 48.0, y + 5.0, 10.0, 14.0)
                    + 6.0 * g(x, y - 58.0, 22.0, 10.0)) // chin
    } else {
        0.0
    };
    let qs = (x / 165.0).powi(2) + ((y - 175.0) / 95.0).powi(2);
    let shoulders = if qs < 1.0 {
        48.0 * (1.0 - qs).sqrt()
    } else {
        0.0
    };
    let neck_q = (x / 38.0).powi(2);
    let neck = if neck_q < 1.0 && y > 40.0 && y < 130.0 {
        55.0 * (1.0 - neck_q).sqrt()
    } else {
        0.0
    };
    head.max(shoulders).max(neck)
}

fn bust_albedo(x: f64, y: f64) -> [f32; 3] {
    let q = (x / 70.0).powi(2) + ((y + 20.0) / 92.0).powi(2);
    let n = smooth_noise(3.0 * x, 3.0 * y);
    let rgb: [f64; 3] = if q < 1.0 {
        if y < -62.0 + 8.0 * (x / 20.0).sin() {
            [0.62, 0.48, 0.36] // hair
        } else if ((x / 14.0).powi(2) + ((y - 28.0) / 4.5).powi(2)) < 1.0 {
            [0.78, 0.36, 0.36] // lips
        } else if ((x.abs() - 27.0) / 6.0).powi(2) + ((y + 36.0) / 3.5).powi(2) < 1.0 {
            [0.9, 0.9, 0.88] // eyes
        } else {
            [0.86 + 0.04 * n, 0.66 + 0.04 * n, 0.55 + 0.03 * n] // skin
        }
    } else if y > 40.0 {
        let stripe = if ((x + 0.3 * y) / 12.0).sin() > 0.0 {
            1.0
        } else {
            0.85
        };
        [0.58 * stripe, 0.7 * stripe, 0.92 * stripe] // shirt
    } else {
        let grid = if (x / 25.0).sin().abs() < 0.05 || (y / 25.0).sin().abs() < 0.05 {
            0.85
        } else {
            1.0
        };
        [0.8 * grid, 0.8 * grid, 0.82 * grid] // backdrop
    };
    [rgb[0] as f32, rgb[1] as f32, rgb[2] as f32]
}

fn bust_scene(t: f64) -> Scene {
    let yaw = 20f64.to_radians() * (2.0 * PI * 0.3 * t).sin();
    let nod = 5f64.to_radians() * (2.0 * PI * 0.2 * t).sin();
    let frame = Frame::new(
        [6.0 * (2.0 * PI * 0.1 * t).sin(), 10.0, 790.0],
        [nod, yaw, 0.0],
    );
    Scene {
        surfaces: vec![Box::new(HeightField {
            frame,
            h_max: 130.0,
            height: Arc::new(bust_height),
            albedo: Arc::new(bust_albedo),
        })],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_hit_where_expected() {
        let s = Sphere {
            frame: Frame::new([0.0, 0.0, 700.0], [0.0; 3]),
            radius: 50.0,
            albedo: Arc::new(|_, _| [1.0; 3]),
        };
        let h = s.intersect([0.0; 3], [0.0, 0.0, 1.0], 1e4).unwrap();
        assert!((h.t - 650.0).abs() < 1e-9);
        assert!((h.normal[2] + 1.0).abs() < 1e-9);
        let b = Cuboid {
            frame: Frame::new([0.0, 0.0, 800.0], [0.0; 3]),
            half: [10.0, 10.0, 5.0],
            albedo: Arc::new(|_, _| [1.0; 3]),
        };
        assert!((b.intersect([0.0; 3], [0.0, 0.0, 1.0], 1e4).unwrap().t - 795.0).abs() < 1e-9);
        assert!(b
            .intersect([0.0; 3], normalize([0.1, 0.0, 1.0]), 1e4)
            .is_none());
    }

    #[test]
    fn height_field_hit_is_on_the_surface() {
        let scene = SceneKind::Bust.build(0.0);
        for (x, y) in [(0.0, 0.0), (0.05, -0.03), (-0.1, 0.1), (0.18, 0.12)] {
            let d = normalize([x, y, 1.0]);
            let h = scene.intersect([0.0; 3], d, 1e4).unwrap();
            let p = add_scaled([0.0; 3], d, h.t);
            let local = [p[0], p[1] - 10.0, p[2] - 790.0];
            let gap = -(local[2] + bust_height(local[0], local[1]));
            assert!(gap.abs() < 1e-6, "gap {gap} at {x},{y}");
        }
    }

    #[test]
    fn scene_names_parse() {
        for n in ["sphere", "steps", "bust"] {
            assert_eq!(SceneKind::parse(n).unwrap().name(), n);
        }
        let e = SceneKind::parse("teapot").unwrap_err().to_string();
        assert!(e.contains("sphere, steps, bust"), "{e}");
    }
}
