// Per-pixel maps computed once per init message, in double precision, exactly as the Rust side
// computes them (crates/core camera.rs, crates/geometry maps.rs, crates/codec codec.rs) and then
// rounded to f32 for the GPU:
//
// * the undistorted camera ray (dx, dy) of every pixel centre (Brown model inverted by Newton);
// * the triangulation coefficients z = (n0 + n1·c)/(d0 + d1·c), c measured from c_ref;
// * the decoder's reference Φ̃ref = Φmin(s·T1) ∓ 2π·margin/s (the plane z_min projected into the
//   projector, in encoded-phase units) and whether phase grows or shrinks with depth.

const f32 = Math.fround;

/** Brown–Conrady distortion of undistorted normalised coordinates. */
export function distort(d, x, y) {
  const r2 = x * x + y * y;
  const g = 1 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  return [
    x * g + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x),
    y * g + d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y,
  ];
}

function jacobian(d, x, y) {
  const r2 = x * x + y * y;
  const g = 1 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  const dg = 2 * (d.k1 + r2 * (2 * d.k2 + 3 * d.k3 * r2));
  return [
    g + x * x * dg + 2 * d.p1 * y + 6 * d.p2 * x,
    x * y * dg + 2 * d.p1 * x + 2 * d.p2 * y,
    x * y * dg + 2 * d.p1 * x + 2 * d.p2 * y,
    g + y * y * dg + 6 * d.p1 * y + 2 * d.p2 * x,
  ];
}

function isZero(d) {
  return !d.k1 && !d.k2 && !d.p1 && !d.p2 && !d.k3;
}

function onMonotonicBranch(d, x, y) {
  for (let i = 1; i <= 16; i++) {
    const t = i / 16, xt = x * t, yt = y * t;
    const r2 = xt * xt + yt * yt;
    const g = 1 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
    const j = jacobian(d, xt, yt);
    if (!(g > 0 && j[0] * j[3] - j[1] * j[2] > 0)) return false;
  }
  return true;
}

/** Invert the distortion by Newton's method (as `BrownDistortion::undistort`); null if it fails. */
export function undistort(d, xd, yd) {
  if (isZero(d)) return [xd, yd];
  let x = xd, y = yd;
  for (let it = 0; it < 50; it++) {
    const [fx, fy] = distort(d, x, y);
    const ex = fx - xd, ey = fy - yd;
    if (Math.abs(ex) < 1e-14 && Math.abs(ey) < 1e-14) {
      return onMonotonicBranch(d, x, y) ? [x, y] : null;
    }
    const j = jacobian(d, x, y);
    const det = j[0] * j[3] - j[1] * j[2];
    if (Math.abs(det) < 1e-12 || !Number.isFinite(det)) return null;
    x -= (j[3] * ex - j[1] * ey) / det;
    y -= (-j[2] * ex + j[0] * ey) / det;
  }
  const [fx, fy] = distort(d, x, y);
  return Math.abs(fx - xd) < 1e-10 && Math.abs(fy - yd) < 1e-10 && onMonotonicBranch(d, x, y)
    ? [x, y] : null;
}

const ZERO_DIST = { k1: 0, k2: 0, p1: 0, p2: 0, k3: 0 };

function dist(cam) {
  return { ...ZERO_DIST, ...(cam.distortion || {}) };
}

/** Projector coordinate along `axis` of the point at depth z on camera ray (x, y, 1); null behind. */
export function projectorCoordinate(calib, axis, rx, ry, z) {
  const R = calib.extrinsics.rotation, t = calib.extrinsics.translation;
  const X = rx * z, Y = ry * z, Z = z;
  const px = R[0][0] * X + R[0][1] * Y + R[0][2] * Z + t[0];
  const py = R[1][0] * X + R[1][1] * Y + R[1][2] * Z + t[1];
  const pz = R[2][0] * X + R[2][1] * Y + R[2][2] * Z + t[2];
  if (pz <= 1e-9) return null;
  const p = calib.projector;
  const [xd, yd] = distort(dist(p), px / pz, py / pz);
  return axis === 'x' ? p.fx * xd + p.cx : p.fy * yd + p.cy;
}

/**
 * Build every per-pixel map of one init message. Returns
 * { width, height, cRef, direction (+1 increasing, −1 decreasing), rays: Float32Array(4·n)
 *   (dx, dy, ref, ok), coef: Float32Array(4·n) (n0, n1, d0, d1), projectorDistorted }.
 * Throws an Error with a clear message when the calibration cannot be used.
 */
export function buildMaps(calib, enc) {
  const cam = calib.camera, proj = calib.projector;
  const W = cam.width, H = cam.height, n = W * H;
  if (W !== enc.width || H !== enc.height) {
    throw new Error(`calibration camera ${W}×${H} differs from the stream's ${enc.width}×${enc.height}`);
  }
  const axis = String(enc.axis).toLowerCase();
  if (axis !== 'x' && axis !== 'y') throw new Error(`unknown fringe axis ${JSON.stringify(enc.axis)}`);
  const R = calib.extrinsics.rotation, t = calib.extrinsics.translation;
  const cRef = axis === 'x' ? proj.width / 2 : proj.height / 2;
  const f = axis === 'x' ? proj.fx : proj.fy;
  const c0 = axis === 'x' ? proj.cx : proj.cy;
  const ai = axis === 'x' ? 0 : 1;
  const period = enc.scale * enc.t1;
  const zMin = enc.z_min;
  const cd = dist(cam);
  const rays = new Float32Array(4 * n);
  const coef = new Float32Array(4 * n);
  const refD = new Float64Array(n);
  let inc = 0, dec = 0, bad = 0;
  for (let v = 0; v < H; v++) {
    for (let u = 0; u < W; u++) {
      const i = v * W + u;
      const r = undistort(cd, (u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy);
      if (!r) { bad++; continue; }
      const [x, y] = r;
      // RayCoefficients::new
      const r0 = R[0][0] * x + R[0][1] * y + R[0][2];
      const r1 = R[1][0] * x + R[1][1] * y + R[1][2];
      const r2 = R[2][0] * x + R[2][1] * y + R[2][2];
      const ra = ai === 0 ? r0 : r1, ta = t[ai];
      const n0 = f * ta + c0 * t[2], n1 = -t[2];
      const d0 = -(c0 * r2 + f * ra), d1 = r2;
      coef[4 * i] = f32(n0 + n1 * cRef);
      coef[4 * i + 1] = f32(n1);
      coef[4 * i + 2] = f32(d0 + d1 * cRef);
      coef[4 * i + 3] = f32(d1);
      // ReferencePhase::new for the encoded period
      const ca = projectorCoordinate(calib, axis, x, y, zMin);
      const cb = projectorCoordinate(calib, axis, x, y, zMin + 1);
      if (ca === null || cb === null) {
        throw new Error(`the plane z_min = ${zMin} mm is behind the projector for some camera pixels`);
      }
      if (cb - ca > 0) inc++; else dec++;
      refD[i] = ca;
      rays[4 * i] = f32(x);
      rays[4 * i + 1] = f32(y);
      rays[4 * i + 3] = 1;
    }
  }
  if (inc > 0 && dec > 0) {
    throw new Error(`projector coordinate grows with depth at ${inc} pixels and shrinks at ${dec}: the geometric constraint cannot be used`);
  }
  const direction = inc > 0 ? 1 : -1;
  const off = f32(2 * Math.PI * enc.margin_periods / enc.scale);
  const shift = direction > 0 ? -off : off;
  for (let i = 0; i < n; i++) {
    if (rays[4 * i + 3] === 0) continue;
    rays[4 * i + 2] = f32(f32(2 * Math.PI * refD[i] / period) + shift);
  }
  const pd = dist(proj);
  return {
    width: W, height: H, cRef: f32(cRef), direction, rays, coef, axis,
    undistortFailures: bad,
    projectorDistorted: !isZero(pd),
  };
}

/** A view looking from the real camera at the middle of the working volume (mm, camera frame). */
export function homeView(calib, enc) {
  const dr = calib.depth_range;
  const zMin = enc.z_min;
  const zMax = dr && dr.z_max > zMin ? dr.z_max : zMin * 1.4;
  return { target: [0, 0, 0.5 * (zMin + zMax)], zMin, zMax };
}
