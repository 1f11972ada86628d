// Frame layouts of fringecast-codec (crates/codec/src/layout.rs): where the sin, cos, fine and
// texture samples of camera pixel (x, y) live in the encoded image. The encoded image is handled
// everywhere as bytes (`channels` interleaved samples per pixel, rows tightly packed), so a view
// {offset, step} says: sample (x, y) is byte `offset + y·rowBytes + x·step`. On the GPU the same
// bytes are one R8 texture `rowBytes` texels wide, so the sample is texel (offset + x·step, y).

export const TILE_ALIGN = 16;

/** The layout geometry for a `width × height` camera image (mirror of `FrameLayout::geometry`). */
export function layoutGeometry(layout, width, height) {
  const tw = Math.ceil(width / TILE_ALIGN) * TILE_ALIGN;
  const v = (offset, step) => ({ offset, step });
  switch (layout) {
    case 'paper':
      return {
        layout, width, height, imageWidth: width, imageHeight: height, channels: 3,
        sin: v(0, 3), cos: v(1, 3), fine: null, texture: [v(2, 3)],
      };
    case 'luma_tiles':
      return {
        layout, width, height, imageWidth: 3 * tw, imageHeight: height, channels: 1,
        sin: v(0, 1), cos: v(tw, 1), fine: null, texture: [v(2 * tw, 1)],
      };
    case 'paper_mosaic': {
      const right = 3 * tw;
      return {
        layout, width, height, imageWidth: 2 * tw, imageHeight: height, channels: 3,
        sin: v(0, 3), cos: v(1, 3), fine: null,
        texture: [v(right, 3), v(right + 1, 3), v(right + 2, 3)],
      };
    }
    case 'luma_tiles_dual':
      return {
        layout, width, height, imageWidth: 5 * tw, imageHeight: height, channels: 1,
        sin: v(0, 1), cos: v(tw, 1), fine: [v(2 * tw, 1), v(3 * tw, 1)], texture: [v(4 * tw, 1)],
      };
    default:
      throw new Error(`unknown frame layout ${JSON.stringify(layout)} (this viewer knows paper, luma_tiles, paper_mosaic, luma_tiles_dual)`);
  }
}

/** Bytes of one encoded image row. */
export function rowBytes(g) {
  return g.imageWidth * g.channels;
}

/**
 * Count the pixels whose sin/cos radius (and fine radius) passes the validity test. `bits`: the
 * samples' depth (10: centre 511.5, the radius (8-bit DN) ×4, as crates/codec `decode_rows`).
 */
export function countValid(g, data, minRadius, bits = 8) {
  const rb = rowBytes(g);
  const scale = bits > 8 ? 4 : 1;
  const r2 = minRadius * minRadius * scale * scale;
  const C = bits > 8 ? 511.5 : 127.5;
  let n = 0;
  for (let y = 0; y < g.height; y++) {
    const base = y * rb;
    let s = base + g.sin.offset;
    let c = base + g.cos.offset;
    const st = g.sin.step;
    if (g.fine) {
      let fs = base + g.fine[0].offset;
      let fc = base + g.fine[1].offset;
      for (let x = 0; x < g.width; x++, s += st, c += st, fs += st, fc += st) {
        const a = data[s] - C, b = data[c] - C;
        const fa = data[fs] - C, fb = data[fc] - C;
        if (a * a + b * b >= r2 && fa * fa + fb * fb >= r2) n++;
      }
    } else {
      for (let x = 0; x < g.width; x++, s += st, c += st) {
        const a = data[s] - C, b = data[c] - C;
        if (a * a + b * b >= r2) n++;
      }
    }
  }
  return n;
}
