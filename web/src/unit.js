// The binary access-unit message of the low-latency channel (crates/stream/src/protocol.rs):
// magic "FCAU", version 1, flags (bit 0 key frame, bit 1 parameter sets only, bit 2 PNG
// payload), 2 reserved bytes, u64 LE frame index, u64 LE capture time (µs since the Unix epoch),
// then the payload.

export const AU_HEADER = 24;
export const FLAG_KEY = 1;
export const FLAG_CONFIG = 2;
export const FLAG_PNG = 4;

/** Parse a binary message (ArrayBuffer): {flags, index, captureUs, payload}; null if not a unit. */
export function parseUnit(buf) {
  const b = new Uint8Array(buf);
  if (b.length < AU_HEADER || b[0] !== 0x46 || b[1] !== 0x43 || b[2] !== 0x41 || b[3] !== 0x55 || b[4] !== 1) {
    return null;
  }
  const dv = new DataView(b.buffer, b.byteOffset, b.byteLength);
  const index = Number(dv.getBigUint64(8, true));
  const captureUs = Number(dv.getBigUint64(16, true));
  return { flags: b[5], index, captureUs, payload: b.subarray(AU_HEADER) };
}

/** The video codecs of the init message's `codec.name` (access units on the low-latency channel). */
export const VIDEO_CODECS = ['h264', 'hevc', 'av1'];

/** Whether an init message's stream carries video access units (not PNG frames). */
export function isVideoCodec(init) {
  return !!(init && init.codec && VIDEO_CODECS.includes(init.codec.name));
}
