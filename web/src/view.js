// The 3D view: a W×H grid (every `step`-th camera pixel) whose vertices the vertex shader moves to
// the rebuilt XYZ; drawn as a textured or lit mesh or as points. Orbit, zoom and pan with mouse,
// wheel or touch (three's OrbitControls on pointer events: one finger orbits, two pinch to zoom
// and move together to pan), reset to the real camera's viewpoint (button, R, double-click or
// double-tap).

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const GRID_VS = `precision highp float;
precision highp int;
precision highp sampler2D;
// The surface pass's two targets, copied each frame into vertex buffers (a GPU-side copy):
// vertex attributes are much cheaper than vertex texture fetches on software rasterisers.
in vec4 surf;                // x, y, z (mm), packed RGB or −1 where not drawn
in vec4 norm;                // normal (camera frame)
uniform mat4 modelViewMatrix, projectionMatrix;
uniform mat3 normalMatrix;
uniform float uPointScale;
out vec3 vCol;
out vec3 vN;
out vec3 vV;
out float vOk;
void main() {
  vec4 S = surf;
  vec3 n = norm.xyz;
  vOk = S.w >= 0.0 ? 1.0 : 0.0;
  float packed = max(S.w, 0.0);
  float r = floor(packed / 65536.0);
  float g = floor((packed - r * 65536.0) / 256.0);
  float b = packed - r * 65536.0 - g * 256.0;
  vCol = vec3(r, g, b) / 255.0;
  vN = normalMatrix * n;
  vec4 mv = modelViewMatrix * vec4(S.xyz, 1.0);
  vV = mv.xyz;
  gl_Position = projectionMatrix * mv;
#ifdef POINTS
  gl_PointSize = max(1.0, uPointScale / max(1.0, -mv.z));
  if (vOk < 0.5) gl_Position = vec4(2.0, 2.0, 2.0, 1.0);
#endif
}
`;

const GRID_FS = `precision highp float;
in vec3 vCol;
in vec3 vN;
in vec3 vV;
in float vOk;
uniform int uMode;   // 0 texture, 1 shaded, 2 texture × shading
out vec4 fragColor;
void main() {
  if (vOk < 0.999) discard;
  vec3 n = normalize(vN);
  vec3 v = normalize(-vV);
  float l = abs(dot(n, v));
  float shade = 0.25 + 0.75 * l;
  vec3 col;
  if (uMode == 0) col = vCol;
  else if (uMode == 1) col = vec3(0.86, 0.84, 0.80) * shade;
  else col = vCol * (0.35 + 0.65 * l);
  fragColor = vec4(col, 1.0);
}
`;

export const RENDER_MODES = ['texture', 'shaded', 'lit texture', 'points'];

export class View {
  constructor(canvas) {
    this.canvas = canvas;
    this.renderer = new THREE.WebGLRenderer({
      canvas, antialias: false, alpha: false, powerPreference: 'high-performance',
      preserveDrawingBuffer: true,
    });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.renderer.setClearColor(0x15171c, 1);
    this.scene = new THREE.Scene();
    // OpenCV camera frame (x right, y down, z forward) → three (y up, looking down −z).
    this.world = new THREE.Group();
    this.world.rotation.x = Math.PI;
    this.scene.add(this.world);
    this.camera = new THREE.PerspectiveCamera(40, 1, 5, 50000);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = false;
    this.controls.screenSpacePanning = true;
    this.controls.addEventListener('change', () => { this.dirty = true; });
    // The page must not scroll or zoom under a gesture (OrbitControls sets this too).
    canvas.style.touchAction = 'none';
    this._watchTaps(canvas);
    this.mode = 'texture';
    this.step = 1;
    this.dirty = true;
    this.rec = null;
    this.grid = null;
    this.home = null;
    this.resize();
    window.addEventListener('resize', () => this.resize());
  }

  /**
   * Double-tap (two taps within 350 ms and 30 px, each a single finger that moved under 10 px
   * and lifted within 300 ms) or double-click: back to the camera's viewpoint.
   */
  _watchTaps(canvas) {
    const down = new Map(); // pointerId → {x, y, t, moved}
    let multi = false;
    let last = null; // the last tap: {x, y, t}
    canvas.addEventListener('pointerdown', (e) => {
      down.set(e.pointerId, { x: e.clientX, y: e.clientY, t: e.timeStamp, moved: false });
      if (down.size > 1) multi = true;
    });
    canvas.addEventListener('pointermove', (e) => {
      const p = down.get(e.pointerId);
      if (p && Math.hypot(e.clientX - p.x, e.clientY - p.y) > 10) p.moved = true;
    });
    const up = (e, cancelled) => {
      const p = down.get(e.pointerId);
      down.delete(e.pointerId);
      if (!p) return;
      const tap = !cancelled && !multi && !p.moved && e.pointerType !== 'mouse' && e.timeStamp - p.t < 300;
      if (down.size === 0) multi = false;
      if (!tap) { last = null; return; }
      if (last && e.timeStamp - last.t < 350 && Math.hypot(e.clientX - last.x, e.clientY - last.y) < 30) {
        last = null;
        this.resetView();
      } else {
        last = { x: e.clientX, y: e.clientY, t: e.timeStamp };
      }
    };
    canvas.addEventListener('pointerup', (e) => up(e, false));
    canvas.addEventListener('pointercancel', (e) => up(e, true));
    canvas.addEventListener('dblclick', () => this.resetView());
  }

  /** The viewing camera: position and target (three's world frame, mm), distance, azimuth
   * and polar angle (rad, OrbitControls' spherical coordinates about the target), vertical
   * field of view (deg), the camera's right and up axes, and the canvas's CSS size (px). */
  cameraState() {
    const c = this.controls;
    this.camera.updateMatrix();
    const col = (i) => new THREE.Vector3().setFromMatrixColumn(this.camera.matrix, i).toArray();
    return {
      position: this.camera.position.toArray(),
      target: c.target.toArray(),
      distance: c.getDistance(),
      azimuth: c.getAzimuthalAngle(),
      polar: c.getPolarAngle(),
      fov: this.camera.fov,
      right: col(0),
      up: col(1),
      width: this.canvas.clientWidth,
      height: this.canvas.clientHeight,
    };
  }

  get gl() {
    return this.renderer.getContext();
  }

  resize() {
    const w = this.canvas.clientWidth || window.innerWidth;
    const h = this.canvas.clientHeight || window.innerHeight;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / Math.max(1, h);
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  /** Attach a Reconstructor (new init message or detail): build the grid, aim at the volume. */
  attach(rec, init, step, keepView = false) {
    this.detach();
    this.rec = rec;
    this.step = step;
    rec.setGrid(step);
    const nx = rec.nx, ny = rec.ny;
    const pos = new Float32Array(3 * nx * ny);
    for (let j = 0; j < ny; j++) {
      for (let i = 0; i < nx; i++) {
        const k = 3 * (j * nx + i);
        pos[k] = i;
        pos[k + 1] = j;
      }
    }
    const idx = new Uint32Array(6 * (nx - 1) * (ny - 1));
    let o = 0;
    for (let j = 0; j + 1 < ny; j++) {
      for (let i = 0; i + 1 < nx; i++) {
        const a = j * nx + i, b = a + 1, c = a + nx, d = c + 1;
        idx[o++] = a; idx[o++] = c; idx[o++] = b;
        idx[o++] = b; idx[o++] = c; idx[o++] = d;
      }
    }
    const gl = this.gl;
    const n = nx * ny;
    this.buffers = [gl.createBuffer(), gl.createBuffer()];
    for (const b of this.buffers) {
      gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, 16 * n, gl.DYNAMIC_COPY);
    }
    gl.bindBuffer(gl.ARRAY_BUFFER, null);
    const makeGeo = (index) => {
      const geo = new THREE.BufferGeometry();
      geo.setAttribute('position', new THREE.BufferAttribute(pos, 3));
      geo.setAttribute('surf', new THREE.GLBufferAttribute(this.buffers[0], gl.FLOAT, 4, 4, n));
      geo.setAttribute('norm', new THREE.GLBufferAttribute(this.buffers[1], gl.FLOAT, 4, 4, n));
      if (index) geo.setIndex(new THREE.BufferAttribute(index, 1));
      return geo;
    };
    const geo = makeGeo(null);
    const meshGeo = makeGeo(idx);
    rec.onSurface = () => this.copySurface();
    const cam = init.calibration.camera;
    const uniforms = {
      uPointScale: { value: 1.0 }, uMode: { value: 0 },
    };
    const material = (points) => new THREE.RawShaderMaterial({
      glslVersion: THREE.GLSL3, vertexShader: GRID_VS, fragmentShader: GRID_FS, uniforms,
      side: THREE.DoubleSide, defines: points ? { POINTS: 1 } : {},
    });
    this.uniforms = uniforms;
    this.mesh = new THREE.Mesh(meshGeo, material(false));
    this.points = new THREE.Points(geo, material(true));
    this.mesh.frustumCulled = this.points.frustumCulled = false;
    this.world.add(this.mesh);
    this.world.add(this.points);
    this.vertexCount = nx * ny;
    // The real camera's field of view (a little wider); home = the camera's own viewpoint.
    this.camera.fov = (2 * Math.atan(cam.height / 2 / cam.fy) * 180) / Math.PI * 1.15;
    const zMid = 0.5 * (rec.zMin + rec.zMax);
    const rx = (cam.width / 2 - cam.cx) / cam.fx, ry = (cam.height / 2 - cam.cy) / cam.fy;
    this.home = { target: new THREE.Vector3(rx * zMid, -ry * zMid, -zMid), zMid };
    this.camera.near = Math.max(1, rec.zMin * 0.02);
    this.camera.far = rec.zMax * 20;
    this.setMode(this.mode);
    if (!keepView) this.resetView();
    this._pointScale();
    if (rec.frames > 0) this.copySurface();
  }

  /** Copy the surface targets into the vertex buffers (readPixels into a pixel-pack buffer). */
  copySurface() {
    const rec = this.rec;
    if (!rec || !this.buffers) return;
    const gl = this.gl;
    const prev = this.renderer.getRenderTarget();
    this.renderer.setRenderTarget(rec.rtSurf);
    for (let i = 0; i < 2; i++) {
      gl.readBuffer(gl.COLOR_ATTACHMENT0 + i);
      gl.bindBuffer(gl.PIXEL_PACK_BUFFER, this.buffers[i]);
      gl.readPixels(0, 0, rec.nx, rec.ny, gl.RGBA, gl.FLOAT, 0);
    }
    gl.bindBuffer(gl.PIXEL_PACK_BUFFER, null);
    gl.readBuffer(gl.COLOR_ATTACHMENT0);
    this.renderer.setRenderTarget(prev);
  }

  detach() {
    if (this.rec) this.rec.onSurface = null;
    if (this.buffers) {
      for (const b of this.buffers) this.gl.deleteBuffer(b);
      this.buffers = null;
    }
    if (this.mesh) {
      this.world.remove(this.mesh);
      this.world.remove(this.points);
      this.mesh.geometry.dispose();
      this.points.geometry.dispose();
      this.mesh.material.dispose();
      this.points.material.dispose();
      this.mesh = this.points = null;
    }
    this.rec = null;
  }

  setMode(mode) {
    this.mode = mode;
    if (!this.mesh) return;
    const points = mode === 'points';
    this.mesh.visible = !points;
    this.points.visible = points;
    this.uniforms.uMode.value = mode === 'shaded' ? 1 : mode === 'lit texture' ? 2 : 0;
    this._pointScale();
    this.dirty = true;
  }

  _pointScale() {
    if (!this.uniforms || !this.rec) return;
    // About one camera pixel's footprint on screen at each point's depth.
    const hpx = this.renderer.getDrawingBufferSize(new THREE.Vector2()).y;
    const f = hpx / (2 * Math.tan((this.camera.fov * Math.PI) / 360));
    const fy = this.rec.calib.camera.fy;
    // size (px) = uPointScale / distance: `step` camera pixels span step·z/fy mm at depth z ≈ zMid.
    this.uniforms.uPointScale.value = 1.3 * this.step * (f / fy) * this.home.zMid;
  }

  resetView() {
    if (!this.home) return;
    this.camera.position.set(0, 0, 0);
    this.controls.target.copy(this.home.target);
    this.camera.up.set(0, 1, 0);
    this.camera.lookAt(this.home.target);
    this.camera.updateProjectionMatrix();
    this.controls.update();
    this._pointScale();
    this.dirty = true;
  }

  render() {
    this.renderer.setRenderTarget(null);
    this.renderer.render(this.scene, this.camera);
    this.dirty = false;
  }
}
