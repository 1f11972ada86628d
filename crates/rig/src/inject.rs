//! Faults injected into a real camera (`inject = [...]` in the rig file, docs/rig-file.md),
//! to prove on real hardware that a slip is detected and counted, never written as a frame.
//!
//! [`FaultyCamera`] wraps any [`Camera`] and, at the frame given by its delivery index (0 = the
//! first frame delivered after the camera starts), applies one [`Fault`]:
//!
//! * `drop`: the frame is thrown away and the next one delivered in its place;
//! * `miss_trigger`: the software trigger of that request is not passed on;
//! * `double`: the frame is delivered, then delivered again for the next request (same id);
//! * `previous_pattern`: the previous frame's image is delivered with this frame's id and
//!   timestamp (a camera that exposed too early: only the image check can see it).

use std::collections::BTreeMap;
use std::time::Duration;

use crate::emulated::Fault;
use crate::{Camera, CameraFrame, RigError};

/// A camera with injected faults (see the module docs).
pub struct FaultyCamera {
    inner: Box<dyn Camera>,
    faults: BTreeMap<u64, Fault>,
    /// Frames delivered so far (the index of the next one).
    delivered: u64,
    /// Triggers asked for so far.
    triggers: u64,
    previous: Option<CameraFrame>,
    again: Option<CameraFrame>,
    /// The faults applied, as (delivery index, fault).
    pub applied: Vec<(u64, Fault)>,
}

impl std::fmt::Debug for FaultyCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaultyCamera")
            .field("camera", &self.inner.name())
            .field("faults", &self.faults)
            .field("delivered", &self.delivered)
            .field("applied", &self.applied)
            .finish()
    }
}

impl FaultyCamera {
    pub fn new(inner: Box<dyn Camera>, faults: BTreeMap<u64, Fault>) -> Self {
        Self {
            inner,
            faults,
            delivered: 0,
            triggers: 0,
            previous: None,
            again: None,
            applied: Vec::new(),
        }
    }
}

impl Camera for FaultyCamera {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn size(&self) -> (usize, usize) {
        self.inner.size()
    }
    fn start(&mut self) -> Result<(), RigError> {
        self.inner.start()
    }
    fn stop(&mut self) -> Result<(), RigError> {
        self.inner.stop()
    }
    fn trigger(&mut self) -> Result<(), RigError> {
        let i = self.triggers;
        self.triggers += 1;
        if self.faults.get(&i) == Some(&Fault::MissTrigger) {
            self.applied.push((i, Fault::MissTrigger));
            tracing::info!("injected fault: trigger {i} not passed on");
            return Ok(());
        }
        self.inner.trigger()
    }
    fn next_frame(&mut self, timeout: Duration) -> Result<CameraFrame, RigError> {
        let i = self.delivered;
        if let Some(f) = self.again.take() {
            self.delivered += 1;
            return Ok(f);
        }
        let mut f = self.inner.next_frame(timeout)?;
        match self.faults.get(&i) {
            Some(Fault::Drop) => {
                self.applied.push((i, Fault::Drop));
                tracing::info!("injected fault: frame {i} dropped");
                f = self.inner.next_frame(timeout)?;
            }
            Some(Fault::Double) => {
                self.applied.push((i, Fault::Double));
                tracing::info!("injected fault: frame {i} delivered twice");
                self.again = Some(f.clone());
            }
            Some(Fault::PreviousPattern) => {
                if let Some(p) = &self.previous {
                    self.applied.push((i, Fault::PreviousPattern));
                    tracing::info!("injected fault: frame {i} shows the previous image");
                    f.data = p.data.clone();
                }
            }
            _ => {}
        }
        self.delivered += 1;
        self.previous = Some(f.clone());
        Ok(f)
    }
    fn lost_frames(&self) -> u64 {
        self.inner.lost_frames()
    }
    fn reopen(&mut self) -> Result<(), RigError> {
        self.again = None;
        self.previous = None;
        self.inner.reopen()
    }
}
