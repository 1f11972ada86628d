//! The wire protocol (also in `docs/streaming.md`).
//!
//! # WebSocket `/ws/{id}`
//!
//! 1. The server's first message is the **init message**, a JSON text frame ([`InitMessage`]).
//! 2. The client may then send `{"type": "subscribe", "channel": "lowlatency"}`. From then on
//!    the server sends one binary message per encoded access unit, starting at the next key
//!    frame (a parameter-set unit first when the codec has one). A client that falls behind
//!    loses units: the server sends `{"type": "dropped", "frames": N}` and resumes at the next
//!    key frame. `{"type": "unsubscribe"}` stops the units.
//! 3. Messages from the client are at most [`MAX_CLIENT_MESSAGE`] bytes; one the server
//!    cannot take is answered with `{"type": "error", "message": …}`.
//! 4. When the stream stalls, recovers or goes down, the server sends
//!    `{"type": "state", "state": "stalled" | "live" | "down", "reason": …}` (also right after
//!    the init message when the stream is not live then). Every server→client text message
//!    after the init message is a [`ServerMessage`].
//!
//! # Binary access-unit message
//!
//! | offset | size | field |
//! | --- | --- | --- |
//! | 0 | 4 | magic `FCAU` |
//! | 4 | 1 | version, 1 |
//! | 5 | 1 | flags: bit 0 key frame, bit 1 parameter sets only, bit 2 payload is a PNG frame (`png` codec) |
//! | 6 | 2 | reserved, 0 |
//! | 8 | 8 | frame index (u64, little endian) |
//! | 16 | 8 | capture time, microseconds since the Unix epoch (u64 LE; latency = now − this) |
//! | 24 | … | payload: H.264 Annex-B access unit, or a PNG frame with its fringecast header |

use serde::{Deserialize, Serialize};

/// Protocol version of the init message and the binary messages.
pub const PROTOCOL_VERSION: u32 = 1;
/// Largest message a client may send.
pub const MAX_CLIENT_MESSAGE: usize = 4096;
/// Size of the binary access-unit header.
pub const AU_HEADER: usize = 24;

/// Flags of a binary access unit.
pub const FLAG_KEY: u8 = 1;
pub const FLAG_CONFIG: u8 = 2;
pub const FLAG_PNG: u8 = 4;

/// The first WebSocket message: everything a client needs to rebuild 3D.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct InitMessage {
    /// Always `"init"`.
    #[serde(rename = "type")]
    pub kind: String,
    pub protocol: u32,
    pub stream: String,
    /// Camera resolution.
    pub width: usize,
    pub height: usize,
    /// Bayer layout of the texture samples (`null`: grey).
    pub bayer: Option<fringecast_core::CfaPattern>,
    /// 3D frames per second.
    pub fps: f64,
    /// Video codec: `{"name": "h264", "codec_string": …, "mode": …}` or `{"name": "png"}`.
    pub codec: serde_json::Value,
    /// Frame layout and phase-encoding parameters (the codec crate's `CodecParams`: layout,
    /// scale `s`, `t1`, axis, `z_min`, sentinel, texture mode, fine factor, …).
    pub encoding: fringecast_codec::CodecParams,
    /// The calibration (camera, projector, camera→projector pose, mm).
    pub calibration: fringecast_core::Calibration,
    /// The live HLS playlist, when the codec allows HLS.
    pub hls: Option<String>,
    /// How its segments are packaged (`ts` or `fmp4`), when there is HLS.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hls_format: Option<crate::hub::HlsFormat>,
    /// Low-Latency HLS: `{"part_target": seconds}` when the playlist has parts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ll_hls: Option<serde_json::Value>,
    /// How to ask for the low-latency channel.
    pub lowlatency: serde_json::Value,
    /// An adaptive HLS ladder: its renditions (`{"name", "playlist", "codec"}`), the first the
    /// stream's own video (the low-latency channel's); `hls` then names the master playlist.
    /// Every rendition carries the same frames with the same `encoding`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ladder: Option<Vec<serde_json::Value>>,
}

impl InitMessage {
    /// The init message of stream `stream`: the camera size and Bayer layout are the frame
    /// codec's (`encoding`); the HLS playlist is named when `hls` is true.
    pub fn new(
        stream: &str,
        encoding: fringecast_codec::CodecParams,
        calibration: fringecast_core::Calibration,
        fps: f64,
        codec: serde_json::Value,
        hls: Option<crate::hub::HlsFormat>,
        low_latency: Option<crate::hub::LowLatency>,
    ) -> Self {
        let bayer = match encoding.texture {
            fringecast_codec::TextureMode::Bayer { cfa } => Some(cfa),
            _ => None,
        };
        Self {
            kind: "init".into(),
            protocol: PROTOCOL_VERSION,
            stream: stream.to_string(),
            width: encoding.width,
            height: encoding.height,
            bayer,
            fps,
            codec,
            encoding,
            calibration,
            hls: hls.map(|_| format!("/hls/{stream}/index.m3u8")),
            hls_format: hls,
            ll_hls: low_latency.map(|l| serde_json::json!({ "part_target": l.part_target })),
            lowlatency: serde_json::json!({
                "subscribe": { "type": "subscribe", "channel": "lowlatency" },
                "header_bytes": AU_HEADER,
            }),
            ladder: None,
        }
    }

    /// The message as JSON text.
    pub fn to_json(&self) -> Result<String, serde_json::Error> {
        serde_json::to_string(self)
    }
}

/// Text messages the server sends after the init message.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum ServerMessage {
    /// The client fell behind and lost `frames` access units; units resume at the next key
    /// frame.
    Dropped { frames: u64 },
    /// A client message the server cannot take, and what it expected.
    Error { message: String },
    /// The stream's state changed: `live`, `stalled` or `down`, with the reason for the last
    /// two (see `crate::state`).
    State {
        state: String,
        reason: Option<String>,
    },
}

impl ServerMessage {
    /// The message as JSON text.
    pub fn to_json(&self) -> String {
        // (strings and numbers only: serialising cannot fail)
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// Messages a client sends.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum ClientMessage {
    Subscribe { channel: String },
    Unsubscribe,
}

/// The 24-byte header of a binary access unit.
pub fn au_header(flags: u8, index: u64, capture_us: u64) -> [u8; AU_HEADER] {
    let mut h = [0u8; AU_HEADER];
    h[..4].copy_from_slice(b"FCAU");
    h[4] = 1;
    h[5] = flags;
    h[8..16].copy_from_slice(&index.to_le_bytes());
    h[16..24].copy_from_slice(&capture_us.to_le_bytes());
    h
}

/// Parse a binary access-unit header: `(flags, index, capture_us)`.
pub fn parse_au_header(b: &[u8]) -> Option<(u8, u64, u64)> {
    if b.len() < AU_HEADER || &b[..4] != b"FCAU" || b[4] != 1 {
        return None;
    }
    let index = u64::from_le_bytes(b[8..16].try_into().ok()?);
    let cap = u64::from_le_bytes(b[16..24].try_into().ok()?);
    Some((b[5], index, cap))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_round_trip_and_client_messages() {
        let h = au_header(FLAG_KEY, 42, 1_700_000_000_000_000);
        assert_eq!(
            parse_au_header(&h),
            Some((FLAG_KEY, 42, 1_700_000_000_000_000))
        );
        assert_eq!(parse_au_header(&h[..10]), None);
        let m: ClientMessage =
            serde_json::from_str(r#"{"type":"subscribe","channel":"lowlatency"}"#).unwrap();
        assert_eq!(
            m,
            ClientMessage::Subscribe {
                channel: "lowlatency".into()
            }
        );
        assert!(serde_json::from_str::<ClientMessage>(r#"{"type":"reboot"}"#).is_err());
        // server messages as the protocol names them
        let v: serde_json::Value =
            serde_json::from_str(&ServerMessage::Dropped { frames: 7 }.to_json()).unwrap();
        assert_eq!(v, serde_json::json!({"type": "dropped", "frames": 7}));
        let v: serde_json::Value = serde_json::from_str(
            &ServerMessage::State {
                state: "stalled".into(),
                reason: Some("no trigger".into()),
            }
            .to_json(),
        )
        .unwrap();
        assert_eq!(
            v,
            serde_json::json!({"type": "state", "state": "stalled", "reason": "no trigger"})
        );
        let v: serde_json::Value = serde_json::from_str(
            &ServerMessage::Error {
                message: "expected x".into(),
            }
            .to_json(),
        )
        .unwrap();
        assert_eq!(v["type"], "error");
    }
}
