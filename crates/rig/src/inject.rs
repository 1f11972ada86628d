//! Faults injected into a real camera (`inject = [...]` in the rig file, docs/rig-file.md),
//! to prove on real hardware that a slip is detected and counted, never written as a frame.
//!
//! [`FaultyCamera`] wraps any [`Camera`] and, at the frame given by its index, applies one
//! [`Fault`]. With a software trigger the index counts triggers (the first frame delivered after
//! trigger `at`; sequence `s`, pattern `k` of an `N`-image set is `s·N + k`), so frames drained
//! between sequences do not move a fault; otherwise it counts delivered frames (0 = the first
//! after the camera starts).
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
    /// Software trigger: faults are placed by trigger (the frame answering trigger `at`), so
    /// frames drained between sequences do not move them.
    by_trigger: bool,
    /// The last trigger whose frame was judged for a fault.
    served: Option<u64>,
    /// The faults applied, as (index, fault).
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
    /// `faults` by delivered-frame index, or with `by_trigger` (a software-triggered camera)
    /// by trigger index: the first frame delivered after trigger `at` gets the fault, whatever
    /// was drained before it (sequence `s`, pattern `k` of an `N`-image set is `s·N + k`).
    pub fn new(inner: Box<dyn Camera>, faults: BTreeMap<u64, Fault>, by_trigger: bool) -> Self {
        Self {
            inner,
            faults,
            delivered: 0,
            triggers: 0,
            previous: None,
            again: None,
            by_trigger,
            served: None,
            applied: Vec::new(),
        }
    }

    /// The index the next delivered frame is judged by, if it may get a fault.
    fn fault_index(&mut self) -> Option<u64> {
        if !self.by_trigger {
            return Some(self.delivered);
        }
        let t = self.triggers.checked_sub(1)?;
        if self.served == Some(t) {
            return None;
        }
        self.served = Some(t);
        Some(t)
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
        if let Some(f) = self.again.take() {
            self.delivered += 1;
            // the doubled frame answers this request: its trigger's own fault waits no longer
            let _ = self.fault_index();
            return Ok(f);
        }
        let mut f = self.inner.next_frame(timeout)?;
        let Some(i) = self.fault_index() else {
            self.delivered += 1;
            self.previous = Some(f.clone());
            return Ok(f);
        };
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
