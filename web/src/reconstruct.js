// The per-frame 3D rebuild on the GPU (WebGL2 through three.js), three full-screen passes into
// float render targets the size of the camera image (pixel (x, y) of the camera is fragment
// (x, y) of every target; nothing is flipped):
//
//   pass 1 "decode":   encoded image (R8 texture of the raw bytes) → (Φ̃, φ_fine, texture, valid)
//                      phase from sin/cos (atan2), validity from the sin/cos radius, fringe order
//                      from the reference Φ̃ref (the Φmin map of the scaled phase).
//   pass 2 "geometry": 3×3 median jump fix (whole 2π steps of Φ̃), fine-pair combine, Φ = s·Φ̃,
//                      projector coordinate c = Φ·T1/2π, z = (n0 + n1 c)/(d0 + d1 c) (secant
//                      refinement when the projector has lens distortion), XYZ = z·(dx, dy, 1).
//   pass 3 "colour":   texture samples → RGB (grey, or Malvar–He–Cutler demosaic for Bayer).
//
// The maps (rays, triangulation coefficients, Φ̃ref) are built once per init message in
// calib.js and uploaded as RGBA32F textures.

import * as THREE from 'three';
import { buildMaps } from './calib.js';
import { layoutGeometry, rowBytes } from './layout.js';

const HEAD = `precision highp float;
precision highp int;
precision highp sampler2D;
const float TWO_PI = 6.28318530717958647692;
const float INV_TWO_PI = 0.15915494309189533577;
out vec4 fragColor;
`;

const QUAD_VS = `in vec3 position;
void main() { gl_Position = vec4(position.xy, 0.0, 1.0); }
`;

const DECODE_FS = `${HEAD}
uniform sampler2D uImg;   // the encoded image bytes, R8, rowBytes × H
uniform sampler2D uRays;  // dx, dy, Φ̃ref, ok
uniform vec2 uSin, uCos, uFineS, uFineC; // (offset, step) in bytes of each view
uniform vec2 uTex0, uTex1, uTex2;
uniform float uMinR2;
uniform float uDir;
// SAMPLE10: 10-bit samples (frame header sample_bits 10) in an R32F texture of their values;
// centre 511.5, uMinR2 already ×16, texture ÷4 back to 8-bit DN (crates/codec decode_rows).
#ifdef SAMPLE10
const float CENTRE = 511.5;
const float TEX_SCALE = 0.25;
float samp(vec2 v, ivec2 p) {
  return floor(texelFetch(uImg, ivec2(int(v.x) + p.x * int(v.y), p.y), 0).r + 0.5);
}
#else
const float CENTRE = 127.5;
const float TEX_SCALE = 1.0;
float samp(vec2 v, ivec2 p) {
  return floor(texelFetch(uImg, ivec2(int(v.x) + p.x * int(v.y), p.y), 0).r * 255.0 + 0.5);
}
#endif
void main() {
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec4 r = texelFetch(uRays, p, 0);
  float a = samp(uSin, p) - CENTRE;
  float b = samp(uCos, p) - CENTRE;
  bool ok = a * a + b * b >= uMinR2 && r.w > 0.5;
  float fine = 0.0;
#ifdef HAS_FINE
  float fa = samp(uFineS, p) - CENTRE;
  float fb = samp(uFineC, p) - CENTRE;
  ok = ok && fa * fa + fb * fb >= uMinR2;
  fine = atan(fa, fb);
#endif
#if TEX_N == 3
  float t = (samp(uTex0, p) + samp(uTex1, p) + samp(uTex2, p)) / 3.0 * TEX_SCALE;
#else
  float t = samp(uTex0, p) * TEX_SCALE;
#endif
  float phi = atan(a, b);
  float k = (r.z - phi) * INV_TWO_PI;
  k = uDir > 0.0 ? ceil(k) : floor(k);
  float c = phi + TWO_PI * k;
  fragColor = vec4(ok ? c : 0.0, fine, t, ok ? 1.0 : 0.0);
}
`;

const GEOMETRY_FS = `${HEAD}
// Compiled per stream with JUMP_FIX, HAS_FINE and REFINE defined or not (uniform branches are
// not free on software rasterisers, which run both sides).
uniform sampler2D uA;     // pass 1
uniform sampler2D uRays;  // dx, dy, Φ̃ref, ok
uniform sampler2D uCoef;  // n0, n1, d0, d1
uniform ivec2 uSize;
uniform int uStep;        // fragment (i, j) rebuilds camera pixel (i·step, j·step)
uniform float uScale, uFineK, uT1s, uCRef;
uniform int uAxis;        // 0: x (columns), 1: y (rows)
uniform mat3 uR;          // camera → projector rotation (uR * X = R·X)
uniform vec3 uT;
uniform vec4 uPK;         // projector fx, fy, cx, cy
uniform vec4 uPD;         // projector k1, k2, p1, p2
uniform float uPK3;
const float BIG = 1e30;
float roundAway(float v) { return sign(v) * floor(abs(v) + 0.5); }
#define CX(a, b) { float lo = min(a, b); b = max(a, b); a = lo; }
#ifdef REFINE
float projCoord(vec2 ray, float z) {
  vec3 P = uR * vec3(ray * z, z) + uT;
  float x = P.x / P.z, y = P.y / P.z;
  float r2 = x * x + y * y;
  float g = 1.0 + r2 * (uPD.x + r2 * (uPD.y + r2 * uPK3));
  float xd = x * g + 2.0 * uPD.z * x * y + uPD.w * (r2 + 2.0 * x * x);
  float yd = y * g + uPD.z * (r2 + 2.0 * y * y) + 2.0 * uPD.w * x * y;
  return uAxis == 0 ? uPK.x * xd + uPK.z : uPK.y * yd + uPK.w;
}
float refine(vec2 ray, float c, float z0) {
  float za = z0, zb = z0 + 0.5;
  float ga = projCoord(ray, za) - c, gb = projCoord(ray, zb) - c;
  for (int i = 0; i < 6; i++) {
    float den = gb - ga;
    float zn = abs(den) > 1e-12 ? zb - gb * (zb - za) / den : zb;
    za = zb; ga = gb; zb = zn; gb = projCoord(ray, zb) - c;
  }
  return abs(gb) < 1e-2 ? zb : -1.0;
}
#endif
float nb(ivec2 q, inout int n) {
  bool inside = q.x >= 0 && q.y >= 0 && q.x < uSize.x && q.y < uSize.y;
  vec4 B = texelFetch(uA, clamp(q, ivec2(0), uSize - 1), 0);
  bool ok = inside && B.w > 0.5;
  n += ok ? 1 : 0;
  return ok ? B.x : BIG;
}
void main() {
  ivec2 p = ivec2(gl_FragCoord.xy) * uStep;
  vec4 A = texelFetch(uA, p, 0);
  if (A.w < 0.5) { fragColor = vec4(0.0); return; }
  float c = A.x;
#ifdef JUMP_FIX
  // Lower median of the valid values of the 3×3 neighbourhood (invalid ones sort last), by a
  // sorting network; then remove whole periods of the difference.
  int n = 1;
  float v0 = nb(p + ivec2(-1, -1), n), v1 = nb(p + ivec2(0, -1), n), v2 = nb(p + ivec2(1, -1), n);
  float v3 = nb(p + ivec2(-1, 0), n), v4 = c, v5 = nb(p + ivec2(1, 0), n);
  float v6 = nb(p + ivec2(-1, 1), n), v7 = nb(p + ivec2(0, 1), n), v8 = nb(p + ivec2(1, 1), n);
  CX(v0, v1) CX(v3, v4) CX(v6, v7) CX(v1, v2) CX(v4, v5) CX(v7, v8) CX(v0, v1) CX(v3, v4)
  CX(v6, v7) CX(v0, v3) CX(v3, v6) CX(v0, v3) CX(v1, v4) CX(v4, v7) CX(v1, v4) CX(v2, v5)
  CX(v5, v8) CX(v2, v5) CX(v1, v3) CX(v5, v7) CX(v2, v6) CX(v4, v6) CX(v2, v4) CX(v2, v3)
  CX(v5, v6)
  int k = (n - 1) / 2;
  float m = k <= 2 ? v2 : k == 3 ? v3 : v4;
  if (n >= 5) c = c - TWO_PI * roundAway((c - m) * INV_TWO_PI);
#endif
#ifdef HAS_FINE
  float kf = roundAway((c * uFineK - A.y) * INV_TWO_PI);
  float phase = (uScale / uFineK) * (A.y + TWO_PI * kf);
#else
  float phase = c * uScale;
#endif
  float cc = phase * uT1s - uCRef;
  vec4 k4 = texelFetch(uCoef, p, 0);
  float z = (k4.x + k4.y * cc) / (k4.z + k4.w * cc);
  vec4 r = texelFetch(uRays, p, 0);
#ifdef REFINE
  if (z > 0.0) z = refine(r.xy, phase * uT1s, z);
#endif
  if (!(z > 0.0) || isinf(z) || isnan(z)) { fragColor = vec4(0.0); return; }
  fragColor = vec4(z * r.x, z * r.y, z, 1.0);
}
`;

// The surface the grid draws, at grid resolution (every `step`-th camera pixel), into two
// targets: (x, y, z, packed RGB or −1 where not drawn) and the normal. Invalid pixels are moved
// onto a valid 4-neighbour (or their camera ray at mid depth), so that the triangles around them
// collapse near the surface and are discarded instead of stretching across the view; pixels
// next to a depth jump are not drawn.
const SURFACE_FS = `precision highp float;
precision highp int;
precision highp sampler2D;
layout(location = 0) out vec4 outSurf;
layout(location = 1) out vec4 outNorm;
uniform sampler2D uXYZ, uRays, uTexSrc;
uniform ivec2 uGrid;      // uXYZ holds the grid: texel (i, j) = camera pixel (i·step, j·step)
uniform int uStep;
uniform float uEdge, uZMid;
vec4 P(ivec2 q) {
  bool inside = q.x >= 0 && q.y >= 0 && q.x < uGrid.x && q.y < uGrid.y;
  vec4 v = texelFetch(uXYZ, clamp(q, ivec2(0), uGrid - 1), 0);
  return inside ? v : vec4(0.0);
}
void main() {
  ivec2 g = ivec2(gl_FragCoord.xy);
  ivec2 p = g * uStep;
  vec4 c = P(g);
  vec4 xr = P(g + ivec2(1, 0)), xl = P(g - ivec2(1, 0));
  vec4 yd = P(g + ivec2(0, 1)), yu = P(g - ivec2(0, 1));
  float lim = uEdge * max(c.z, 1.0) * float(uStep);
  bool edge = (xr.w > 0.5 && abs(xr.z - c.z) > lim) || (xl.w > 0.5 && abs(xl.z - c.z) > lim)
           || (yd.w > 0.5 && abs(yd.z - c.z) > lim) || (yu.w > 0.5 && abs(yu.z - c.z) > lim);
  bool ok = c.w > 0.5 && !edge;
  vec3 ray = vec3(texelFetch(uRays, p, 0).xy, 1.0) * uZMid;
  vec3 pos = c.w > 0.5 ? c.xyz : xr.w > 0.5 ? xr.xyz : yd.w > 0.5 ? yd.xyz : xl.w > 0.5 ? xl.xyz : yu.w > 0.5 ? yu.xyz : ray;
  vec3 dx = (xr.w > 0.5 ? xr.xyz : pos) - (xl.w > 0.5 ? xl.xyz : pos);
  vec3 dy = (yd.w > 0.5 ? yd.xyz : pos) - (yu.w > 0.5 ? yu.xyz : pos);
  vec3 n = -cross(dx, dy);
  n = dot(n, n) > 0.0 ? normalize(n) : vec3(0.0, 0.0, -1.0);
#ifdef BAYER
  vec3 rgb = floor(texelFetch(uTexSrc, p, 0).rgb * 255.0 + 0.5);
#else
  vec3 rgb = vec3(floor(clamp(texelFetch(uTexSrc, p, 0).z, 0.0, 255.0) + 0.5));
#endif
  float packed = (rgb.r * 256.0 + rgb.g) * 256.0 + rgb.b;
  outSurf = vec4(pos, ok ? packed : -1.0);
  outNorm = vec4(n, 0.0);
}
`;

const COLOUR_FS = `${HEAD}
uniform sampler2D uA;     // pass 1 (texture samples in .z, DN)
uniform ivec2 uSize;
uniform ivec4 uCfaMap;    // the CFA layout: channel at (x&1, y&1) = uCfaMap[(y&1)*2 + (x&1)]
int mirror(int i, int n) {
  if (i < 0) i = -i;
  if (i >= n) i = 2 * (n - 1) - i;
  return clamp(i, 0, n - 1);
}
float T(ivec2 p, int dx, int dy) {
  return texelFetch(uA, ivec2(mirror(p.x + dx, uSize.x), mirror(p.y + dy, uSize.y)), 0).z;
}
int chAt(int x, int y) {
  int i = (y & 1) * 2 + (x & 1);
  return i == 0 ? uCfaMap.x : i == 1 ? uCfaMap.y : i == 2 ? uCfaMap.z : uCfaMap.w;
}
vec3 q(vec3 v) { return floor(clamp(v, 0.0, 255.0) + 0.5) / 255.0; }
void main() {
  ivec2 p = ivec2(gl_FragCoord.xy);
  float c = T(p, 0, 0);
  float n4 = T(p, -1, 0) + T(p, 1, 0) + T(p, 0, -1) + T(p, 0, 1);
  float far4 = T(p, -2, 0) + T(p, 2, 0) + T(p, 0, -2) + T(p, 0, 2);
  float diag = T(p, -1, -1) + T(p, 1, -1) + T(p, -1, 1) + T(p, 1, 1);
  float h2 = T(p, -1, 0) + T(p, 1, 0);
  float v2 = T(p, 0, -1) + T(p, 0, 1);
  float hfar = T(p, -2, 0) + T(p, 2, 0);
  float vfar = T(p, 0, -2) + T(p, 0, 2);
  int ch = chAt(p.x, p.y);
  vec3 rgb = vec3(0.0);
  if (ch == 1) {
    int hch = chAt(p.x + 1, p.y);
    float rowK = (5.0 * c + 4.0 * h2 - diag - hfar + 0.5 * vfar) / 8.0;
    float colK = (5.0 * c + 4.0 * v2 - diag - vfar + 0.5 * hfar) / 8.0;
    rgb.g = c;
    if (hch == 0) { rgb.r = rowK; rgb.b = colK; } else { rgb.b = rowK; rgb.r = colK; }
  } else {
    float g = (4.0 * c + 2.0 * n4 - far4) / 8.0;
    float other = (6.0 * c + 2.0 * diag - 1.5 * far4) / 8.0;
    rgb.g = g;
    if (ch == 0) { rgb.r = c; rgb.b = other; } else { rgb.b = c; rgb.r = other; }
  }
  fragColor = vec4(q(rgb), 1.0);
}
`;

const CFA = {
  rggb: [0, 1, 1, 2], bggr: [2, 1, 1, 0], grbg: [1, 0, 2, 1], gbrg: [1, 2, 0, 1],
};

function floatTexture(data, w, h) {
  const t = new THREE.DataTexture(data, w, h, THREE.RGBAFormat, THREE.FloatType);
  t.minFilter = t.magFilter = THREE.NearestFilter;
  t.generateMipmaps = false;
  t.needsUpdate = true;
  return t;
}

function target(w, h, type) {
  return new THREE.WebGLRenderTarget(w, h, {
    type, format: THREE.RGBAFormat, minFilter: THREE.NearestFilter, magFilter: THREE.NearestFilter,
    depthBuffer: false, stencilBuffer: false, generateMipmaps: false,
  });
}

export class Reconstructor {
  /** `renderer`: a THREE.WebGLRenderer (WebGL2); `init`: the init message. */
  constructor(renderer, init) {
    this.renderer = renderer;
    const enc = init.encoding;
    const calib = init.calibration;
    this.enc = enc;
    this.calib = calib;
    this.geometry = layoutGeometry(enc.layout, enc.width, enc.height);
    const g = this.geometry;
    const maxTex = renderer.capabilities.maxTextureSize;
    if (rowBytes(g) > maxTex || g.height > maxTex) {
      throw new Error(`the encoded image (${rowBytes(g)}×${g.height} bytes) exceeds this GPU's texture size limit ${maxTex}`);
    }
    const t0 = performance.now();
    this.maps = buildMaps(calib, enc);
    this.mapsMs = performance.now() - t0;
    const { width: W, height: H } = this.maps;
    this.width = W;
    this.height = H;
    const dr = calib.depth_range;
    this.zMin = enc.z_min;
    this.zMax = dr && dr.z_max > enc.z_min ? dr.z_max : enc.z_min * 1.4;
    this.raysTex = floatTexture(this.maps.rays, W, H);
    this.coefTex = floatTexture(this.maps.coef, W, H);
    this.rtA = target(W, H, THREE.FloatType);
    this.rtXYZ = target(W, H, THREE.FloatType);
    const texMode = enc.texture && enc.texture.mode;
    const cfa = texMode === 'bayer' ? CFA[String(enc.texture.cfa).toLowerCase()] : null;
    if (texMode === 'bayer' && !cfa) throw new Error(`unknown Bayer layout ${JSON.stringify(enc.texture.cfa)}`);
    this.bayer = !!cfa;
    this.rtColour = this.bayer ? target(W, H, THREE.UnsignedByteType) : null;
    this.imgTex = null;
    // 10-bit samples (grey layouts, pix=gray10s / yuv420p10s): uploaded as R32F values
    this.sampleBits = enc.sample_bits || 8;
    if (this.sampleBits !== 8 && !(this.sampleBits === 10 && g.channels === 1)) {
      throw new Error(`sample_bits ${this.sampleBits} with the ${g.layout} layout (this viewer knows 8, and 10 for grey layouts)`);
    }
    const view = (v) => new THREE.Vector2(v.offset, v.step);
    const tex = g.texture;
    const pass = (fragmentShader, uniforms, defines = {}) => new THREE.RawShaderMaterial({
      glslVersion: THREE.GLSL3, vertexShader: QUAD_VS, fragmentShader, uniforms, defines,
      depthTest: false, depthWrite: false,
    });
    this.decodeMat = pass(DECODE_FS, {
      uImg: { value: null }, uRays: { value: this.raysTex },
      uSin: { value: view(g.sin) }, uCos: { value: view(g.cos) },
      uFineS: { value: view(g.fine ? g.fine[0] : g.sin) }, uFineC: { value: view(g.fine ? g.fine[1] : g.cos) },
      uTex0: { value: view(tex[0]) }, uTex1: { value: view(tex[1] || tex[0]) }, uTex2: { value: view(tex[2] || tex[0]) },
      uMinR2: { value: Math.fround(Math.fround(enc.sentinel.min_radius) ** 2 * (this.sampleBits > 8 ? 16 : 1)) },
      uDir: { value: this.maps.direction },
    }, { ...(g.fine ? { HAS_FINE: 1 } : {}), ...(this.sampleBits > 8 ? { SAMPLE10: 1 } : {}), TEX_N: tex.length });
    if (tex.length !== 1 && tex.length !== 3) throw new Error(`a layout with ${tex.length} texture copies`);
    const R = calib.extrinsics.rotation;
    const pd = { k1: 0, k2: 0, p1: 0, p2: 0, k3: 0, ...(calib.projector.distortion || {}) };
    const defines = {};
    if (enc.jump_fix) defines.JUMP_FIX = 1;
    if (g.fine) defines.HAS_FINE = 1;
    if (this.maps.projectorDistorted) defines.REFINE = 1;
    this.geometryMat = pass(GEOMETRY_FS, {
      uA: { value: this.rtA.texture }, uRays: { value: this.raysTex }, uCoef: { value: this.coefTex },
      uSize: { value: new THREE.Vector2(W, H) }, uStep: { value: 1 },
      uScale: { value: Math.fround(enc.scale) }, uFineK: { value: Math.fround(enc.fine_factor || 4) },
      uT1s: { value: Math.fround(enc.t1 / (2 * Math.PI)) }, uCRef: { value: this.maps.cRef },
      uAxis: { value: this.maps.axis === 'x' ? 0 : 1 },
      // Matrix3.set takes row-major arguments.
      uR: { value: new THREE.Matrix3().set(R[0][0], R[0][1], R[0][2], R[1][0], R[1][1], R[1][2], R[2][0], R[2][1], R[2][2]) },
      uT: { value: new THREE.Vector3(...calib.extrinsics.translation) },
      uPK: { value: new THREE.Vector4(calib.projector.fx, calib.projector.fy, calib.projector.cx, calib.projector.cy) },
      uPD: { value: new THREE.Vector4(pd.k1, pd.k2, pd.p1, pd.p2) },
      uPK3: { value: pd.k3 },
    }, defines);
    this.colourMat = this.bayer ? pass(COLOUR_FS, {
      uA: { value: this.rtA.texture }, uSize: { value: new THREE.Vector2(W, H) },
      uCfaMap: { value: new THREE.Vector4(...cfa) },
    }) : null;
    this.surfaceMat = pass(SURFACE_FS, {
      uXYZ: { value: this.rtXYZ.texture }, uRays: { value: this.raysTex },
      uTexSrc: { value: this.bayer ? this.rtColour.texture : this.rtA.texture },
      uGrid: { value: new THREE.Vector2(W, H) }, uStep: { value: 1 },
      uEdge: { value: 0.02 }, uZMid: { value: 0.5 * (this.zMin + this.zMax) },
    }, this.bayer ? { BAYER: 1 } : {});
    this.quad = new THREE.Mesh(new THREE.PlaneGeometry(2, 2), this.decodeMat);
    this.quad.frustumCulled = false;
    this.quadScene = new THREE.Scene();
    this.quadScene.add(this.quad);
    this.quadCam = new THREE.OrthographicCamera(-1, 1, 1, -1, 0, 1);
    this.rtSurf = null;
    this.onSurface = null;
    this.setGrid(1);
    this.frames = 0;
  }

  /** The grid the view draws: every `step`-th camera pixel (nx × ny vertices). */
  setGrid(step) {
    this.step = step;
    this.nx = Math.floor((this.width - 1) / step) + 1;
    this.ny = Math.floor((this.height - 1) / step) + 1;
    if (this.rtSurf) this.rtSurf.dispose();
    if (this.rtGrid && this.rtGrid !== this.rtXYZ) this.rtGrid.dispose();
    this.rtGrid = step === 1 ? this.rtXYZ : target(this.nx, this.ny, THREE.FloatType);
    this.surfaceMat.uniforms.uXYZ.value = this.rtGrid.texture;
    this.surfaceMat.uniforms.uGrid.value.set(this.nx, this.ny);
    this.rtSurf = new THREE.WebGLRenderTarget(this.nx, this.ny, {
      count: 2, type: THREE.FloatType, format: THREE.RGBAFormat, minFilter: THREE.NearestFilter,
      magFilter: THREE.NearestFilter, depthBuffer: false, stencilBuffer: false, generateMipmaps: false,
    });
    this.surfaceMat.uniforms.uStep.value = step;
    if (this.frames > 0) this._display();
  }

  _pass(material, rt) {
    this.quad.material = material;
    this.renderer.setRenderTarget(rt);
    this.renderer.render(this.quadScene, this.quadCam);
  }

  /** XYZ at grid resolution and the surface the view draws. */
  _display() {
    const prev = this.renderer.getRenderTarget();
    this.geometryMat.uniforms.uStep.value = this.step;
    this._pass(this.geometryMat, this.rtGrid);
    this._pass(this.surfaceMat, this.rtSurf);
    this.renderer.setRenderTarget(prev);
    if (this.onSurface) this.onSurface();
    this.fullDirty = this.rtGrid !== this.rtXYZ;
  }

  /** XYZ of every camera pixel (only computed when asked for, unless the grid is full). */
  _full() {
    if (!this.fullDirty) return;
    const prev = this.renderer.getRenderTarget();
    this.geometryMat.uniforms.uStep.value = 1;
    this._pass(this.geometryMat, this.rtXYZ);
    this.renderer.setRenderTarget(prev);
    this.fullDirty = false;
  }

  /**
   * Rebuild 3D from one encoded image {width, height, channels, data} (its bytes as the server
   * encoded them).
   */
  update(image) {
    const g = this.geometry;
    if (image.width !== g.imageWidth || image.height !== g.imageHeight || image.channels !== g.channels) {
      throw new Error(`decoded image is ${image.width}×${image.height}×${image.channels}, the ${g.layout} layout needs ${g.imageWidth}×${g.imageHeight}×${g.channels}`);
    }
    const rb = rowBytes(g);
    const ten = this.sampleBits > 8;
    if ((image.bits || 8) !== this.sampleBits) {
      throw new Error(`decoded image has ${image.bits || 8}-bit samples, the stream's header says ${this.sampleBits}`);
    }
    let data = image.data;
    if (ten) {
      if (!this.f32 || this.f32.length !== data.length) this.f32 = new Float32Array(data.length);
      this.f32.set(data);
      data = this.f32;
    }
    if (!this.imgTex) {
      this.imgTex = ten
        ? new THREE.DataTexture(data, rb, g.height, THREE.RedFormat, THREE.FloatType)
        : new THREE.DataTexture(data, rb, g.height, THREE.RedFormat, THREE.UnsignedByteType);
      this.imgTex.minFilter = this.imgTex.magFilter = THREE.NearestFilter;
      this.imgTex.generateMipmaps = false;
      this.imgTex.unpackAlignment = 1;
      this.decodeMat.uniforms.uImg.value = this.imgTex;
    } else {
      this.imgTex.image.data = data;
    }
    this.imgTex.needsUpdate = true;
    const prev = this.renderer.getRenderTarget();
    this._pass(this.decodeMat, this.rtA);
    if (this.bayer) this._pass(this.colourMat, this.rtColour);
    this.renderer.setRenderTarget(prev);
    this._display();
    this.frames++;
  }

  /** XYZ (mm, camera frame) at camera pixel (x, y) of the last frame, or null where invalid. */
  sample(x, y) {
    x = Math.floor(x);
    y = Math.floor(y);
    if (!(x >= 0 && y >= 0 && x < this.width && y < this.height)) return null;
    this._full();
    const px = new Float32Array(4);
    this.renderer.readRenderTargetPixels(this.rtXYZ, x, y, 1, 1, px);
    return px[3] > 0.5 ? [px[0], px[1], px[2]] : null;
  }

  /** The whole XYZ target (Float32Array of W·H·4: x, y, z, valid), rows from camera row 0. */
  readXYZ() {
    this._full();
    const px = new Float32Array(4 * this.width * this.height);
    this.renderer.readRenderTargetPixels(this.rtXYZ, 0, 0, this.width, this.height, px);
    return px;
  }

  /** RGB8 texture at camera pixel (x, y) of the last frame. */
  sampleColour(x, y) {
    x = Math.floor(x);
    y = Math.floor(y);
    if (this.bayer) {
      const px = new Uint8Array(4);
      this.renderer.readRenderTargetPixels(this.rtColour, x, y, 1, 1, px);
      return [px[0], px[1], px[2]];
    }
    const px = new Float32Array(4);
    this.renderer.readRenderTargetPixels(this.rtA, x, y, 1, 1, px);
    const v = Math.min(255, Math.max(0, Math.round(px[2])));
    return [v, v, v];
  }

  dispose() {
    for (const t of [this.raysTex, this.coefTex, this.imgTex]) if (t) t.dispose();
    if (this.rtGrid && this.rtGrid !== this.rtXYZ) this.rtGrid.dispose();
    for (const r of [this.rtA, this.rtXYZ, this.rtColour, this.rtSurf]) if (r) r.dispose();
    for (const m of [this.decodeMat, this.geometryMat, this.colourMat, this.surfaceMat]) if (m) m.dispose();
    this.quad.geometry.dispose();
  }
}
