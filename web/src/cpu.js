// A CPU decode of single pixels, written after the Rust decoder (crates/codec layout.rs
// decode_rows → crates/phase unwrap.rs jump_fix_rows → combine → crates/geometry maps.rs
// phase_to_xyz_scalar). It is the cross-check of the shaders (`fringecast.sampleXYZ(x, y,
// {cpu: true})`), not the display path.

import { projectorCoordinate } from './calib.js';
import { rowBytes } from './layout.js';

const f32 = Math.fround;
const TWO_PI = f32(2 * Math.PI);
const INV_TWO_PI = f32(1 / (2 * Math.PI));

// Rust's f32::round: half away from zero.
const roundAway = (v) => Math.sign(v) * Math.floor(Math.abs(v) + 0.5);

function coarse(ctx, data, x, y) {
  const { g, maps, enc } = ctx;
  const rb = rowBytes(g);
  const at = (view) => data[view.offset + y * rb + x * view.step];
  // 10-bit samples (`sample_bits` 10): centre 511.5, radius ×4 (crates/codec `decode_rows`)
  const ten = enc.sample_bits === 10;
  const C = ten ? 511.5 : 127.5;
  const a = at(g.sin) - C, b = at(g.cos) - C;
  const r2 = f32(f32(enc.sentinel.min_radius) ** 2 * (ten ? 16 : 1));
  let ok = a * a + b * b >= r2;
  let fine = NaN;
  if (g.fine) {
    const fa = at(g.fine[0]) - C, fb = at(g.fine[1]) - C;
    ok = ok && fa * fa + fb * fb >= r2;
    if (ok) fine = f32(Math.atan2(fa, fb));
  }
  if (!ok) return [NaN, NaN];
  const i = y * g.width + x;
  const phi = f32(Math.atan2(a, b));
  const ref = maps.rays[4 * i + 2];
  let k = f32(f32(ref - phi) * INV_TWO_PI);
  k = maps.direction > 0 ? Math.ceil(k) : Math.floor(k);
  return [f32(phi + f32(TWO_PI * k)), fine];
}

/** Decode pixel (x, y): {phase, xyz: [x, y, z] | null}. `ctx` = {g, maps, enc, calib}. */
export function decodePixelCpu(ctx, data, x, y) {
  const { g, maps, enc, calib } = ctx;
  const W = g.width, H = g.height;
  let [c, fine] = coarse(ctx, data, x, y);
  if (!Number.isFinite(c)) return { phase: NaN, xyz: null };
  if (enc.jump_fix) {
    const vals = [];
    for (let yy = Math.max(0, y - 1); yy <= Math.min(H - 1, y + 1); yy++) {
      for (let xx = Math.max(0, x - 1); xx <= Math.min(W - 1, x + 1); xx++) {
        const v = xx === x && yy === y ? c : coarse(ctx, data, xx, yy)[0];
        if (Number.isFinite(v)) vals.push(v);
      }
    }
    if (vals.length >= 5) {
      vals.sort((p, q) => p - q);
      const m = vals[(vals.length - 1) >> 1];
      c = f32(c - f32(TWO_PI * roundAway(f32(f32(c - m) * INV_TWO_PI))));
    }
  }
  const s = f32(enc.scale);
  let phase;
  if (g.fine) {
    const kf = f32(enc.fine_factor);
    const sf = f32(s / kf);
    const k = roundAway(f32(f32(f32(c * kf) - fine) * INV_TWO_PI));
    phase = f32(sf * f32(fine + f32(TWO_PI * k)));
  } else {
    phase = f32(c * s);
  }
  const i = y * W + x;
  const scale = f32(enc.t1 / (2 * Math.PI));
  const cc = f32(f32(phase * scale) - maps.cRef);
  const [n0, n1, d0, d1] = maps.coef.subarray(4 * i, 4 * i + 4);
  let z = f32(f32(n0 + f32(n1 * cc)) / f32(d0 + f32(d1 * cc)));
  const dx = maps.rays[4 * i], dy = maps.rays[4 * i + 1];
  if (maps.projectorDistorted && Number.isFinite(z)) {
    z = refineDepth(calib, maps.axis, dx, dy, f32(phase * scale), z);
  }
  if (!(Number.isFinite(z) && z > 0)) return { phase, xyz: null };
  return { phase, xyz: [f32(z * dx), f32(z * dy), z] };
}

/** Secant solve of projectorCoordinate(z) = c from z0 (as `refine_depth`); NaN when it fails. */
export function refineDepth(calib, axis, rx, ry, c, z0) {
  const gf = (z) => {
    const v = projectorCoordinate(calib, axis, rx, ry, z);
    return v === null ? NaN : v - c;
  };
  let za = z0, zb = z0 + 0.5;
  let ga = gf(za), gb = gf(zb);
  for (let it = 0; it < 20; it++) {
    if (!Number.isFinite(ga) || !Number.isFinite(gb)) return NaN;
    if (Math.abs(gb) < 1e-9) return zb;
    const den = gb - ga;
    if (Math.abs(den) < 1e-300) return NaN;
    const zn = zb - gb * (zb - za) / den;
    za = zb; ga = gb; zb = zn; gb = gf(zb);
  }
  return Math.abs(gb) < 1e-6 ? zb : NaN;
}
