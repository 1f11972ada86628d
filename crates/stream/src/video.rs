//! The video stage of a stream: encoded frame images → access units.
//!
//! [`PngStage`] (every frame a lossless PNG with its fringecast header, every unit a key
//! frame) is the fallback that needs no video codec; it serves the low-latency channel but not
//! HLS. The H.264 stage plugs in behind the same trait.

use fringecast_codec::{container, Container, EncodedImage, FrameHeader};

use crate::StreamError;

/// One encoded unit.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Unit {
    pub data: Vec<u8>,
    pub key: bool,
    /// Parameter sets only (sent to new low-latency subscribers first).
    pub config: bool,
}

/// Encoded frame images → access units.
pub trait VideoStage: Send {
    /// The `codec` object of the init message.
    fn describe(&self) -> serde_json::Value;
    /// Encode one frame image; appends zero or more units.
    fn encode(
        &mut self,
        img: &EncodedImage,
        index: u64,
        out: &mut Vec<Unit>,
    ) -> Result<(), StreamError>;
    /// True when the units are H.264 that HLS segments can carry.
    fn is_h264(&self) -> bool;
}

/// Every frame as a PNG with its fringecast header.
#[derive(Debug)]
pub struct PngStage {
    header: FrameHeader,
}

impl PngStage {
    pub fn new(header: FrameHeader) -> Self {
        Self { header }
    }
}

impl VideoStage for PngStage {
    fn describe(&self) -> serde_json::Value {
        serde_json::json!({ "name": "png" })
    }

    fn encode(
        &mut self,
        img: &EncodedImage,
        _index: u64,
        out: &mut Vec<Unit>,
    ) -> Result<(), StreamError> {
        let bytes = container::write(
            &self.header,
            img,
            Container::Png {
                compression: fringecast_codec::PngCompression::Fast,
            },
        )?;
        out.push(Unit {
            data: bytes,
            key: true,
            config: false,
        });
        Ok(())
    }

    fn is_h264(&self) -> bool {
        false
    }
}
