//! A live rig → a capture folder like the virtual rig's (`fringecast capture`,
//! docs/live-rig.md), so that `reconstruct`, `decode-correspondence`, `encode` and `eval` read
//! it unchanged.
//!
//! [`capture_folder`] writes `capture.json` (the rig's pattern set, the camera size, bit depth
//! 8 or 16, the measured 3D frame rate), `frame_NNNNNN/img_KK.png`, `rig.json` (the rig's
//! calibration) and `sync.json`: one entry per attempted sequence (good ones with the frame
//! they became, dropped ones with the reason, stalls with the camera error) and the run's
//! counters. Dropped and stalled sequences are retried until the frames asked for are written,
//! at most [`CaptureOptions::max_attempts`] sequences. Everything goes into a staging folder
//! that is renamed into place only on success: a failed or interrupted capture leaves nothing.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use fringecast_io::{CaptureFolder, CaptureManifest, StagedDir};

use crate::{FrameData, LiveRig, RigError, RigFile, SequenceOutcome, SyncReport, SyncStats};

/// Settings of [`capture_folder`].
#[derive(Clone, Debug)]
pub struct CaptureOptions {
    /// Good 3D frames (pattern sequences) to write (at least 1).
    pub frames: usize,
    /// Most sequences to try, good or not (`None`: 2 × frames + 20).
    pub max_attempts: Option<usize>,
    /// Replace the output folder if it exists.
    pub replace: bool,
}

/// What a finished capture wrote.
#[derive(Clone, Debug)]
pub struct CaptureSummary {
    /// The folder, in place.
    pub path: PathBuf,
    /// Frames written.
    pub frames: usize,
    /// Sequences tried.
    pub attempts: usize,
    /// The good 3D frames per second, first to last.
    pub frame_rate: f64,
    /// The synchroniser's counters over the run.
    pub stats: SyncStats,
}

fn io(path: &Path, e: impl std::fmt::Display) -> RigError {
    RigError::Io {
        path: path.display().to_string(),
        source: std::io::Error::other(e.to_string()),
    }
}

/// Capture `opts.frames` good sequences from the rig of `rig_path` into `out`. `stop` ends the
/// run early (an error; nothing written); `progress` is called with the frames written so far.
pub fn capture_folder(
    rig_path: &Path,
    out: &Path,
    opts: &CaptureOptions,
    stop: &AtomicBool,
    progress: &mut dyn FnMut(usize),
) -> Result<CaptureSummary, RigError> {
    if opts.frames == 0 {
        return Err(RigError::Config(
            "capture: 0 frames asked for, expected at least one".into(),
        ));
    }
    let rig = RigFile::load(rig_path)?;
    let max_attempts = opts.max_attempts.unwrap_or(2 * opts.frames + 20);
    let staged = StagedDir::new(out, opts.replace)?;
    let mut live = LiveRig::open(&rig)?;
    let (w, h) = live.camera.size();
    let mut manifest = CaptureManifest::new(w, h, None, opts.frames, 0.0, rig.patterns.clone());
    let mut folder = CaptureFolder {
        root: staged.path().to_path_buf(),
        manifest: manifest.clone(),
    };
    let mut images: Vec<FrameData> = Vec::new();
    let mut entries = Vec::new();
    let mut bit_depth: Option<u8> = None;
    let (mut attempts, mut written) = (0usize, 0usize);
    let mut first_good: Option<Instant> = None;
    let mut last_good = Instant::now();
    while written < opts.frames {
        if stop.load(Ordering::Relaxed) {
            return Err(RigError::Config(format!(
                "capture interrupted after {written} of {} frames; nothing written",
                opts.frames
            )));
        }
        if attempts == max_attempts {
            return Err(RigError::Config(format!(
                "{attempts} sequences tried and only {written} of {} were good ({}); nothing \
                 written. Check the camera, `fringecast sync-test` for settle_ms, or allow \
                 more attempts",
                opts.frames,
                stats_line(live.stats())
            )));
        }
        attempts += 1;
        match live.next_sequence(&mut images)? {
            SequenceOutcome::Good(rep) => {
                let depth = match images.first() {
                    Some(FrameData::U16(_)) => 16,
                    _ => 8,
                };
                if *bit_depth.get_or_insert(depth) != depth {
                    return Err(RigError::Unexpected {
                        device: live.camera.name().to_string(),
                        detail: format!(
                            "the sample depth changed mid-capture to {depth} bits, expected {}",
                            bit_depth.unwrap_or(8)
                        ),
                    });
                }
                write_sequence(&folder, written, &images)?;
                entries.push(report_json(&rep, "good", None, Some(written)));
                let now = Instant::now();
                first_good.get_or_insert(now);
                last_good = now;
                written += 1;
                progress(written);
            }
            SequenceOutcome::Dropped(rep, why) => {
                tracing::warn!("sequence {} dropped: {why}", rep.sequence);
                entries.push(report_json(&rep, "dropped", Some(&why), None));
            }
            SequenceOutcome::Stalled(e) => {
                tracing::warn!("camera stalled: {e}");
                entries.push(serde_json::json!({ "outcome": "stalled", "error": e.to_string() }));
            }
        }
    }
    let stats = live.stats().clone();
    drop(live);
    // the rate of good 3D frames, first to last (one frame: 1)
    let span = first_good.map(|t| last_good - t).unwrap_or_default();
    manifest.frame_rate = if written > 1 && !span.is_zero() {
        (written - 1) as f64 / span.as_secs_f64()
    } else {
        1.0
    };
    manifest.bit_depth = bit_depth.unwrap_or(8);
    manifest.source = serde_json::json!({
        "kind": "live-rig",
        "rig": rig_path,
        "projector": format!("{:?}", rig.projector.kind).to_lowercase(),
        "camera": format!("{:?}", rig.camera.kind).to_lowercase(),
        "sync": format!("{:?}", rig.sync.mode).to_lowercase(),
        "settle_ms": rig.sync.settle_ms,
    });
    manifest
        .validate()
        .map_err(|e| RigError::Config(format!("the capture manifest: {e}")))?;
    folder.manifest = manifest;
    let root = staged.path().to_path_buf();
    CaptureFolder::write_manifest(&root, &folder.manifest)?;
    let rig_json = root.join("rig.json");
    fringecast_io::write_calibration(&rig_json, &rig.calibration)?;
    let sync = serde_json::json!({
        "frames": written,
        "attempts": attempts,
        "stats": stats_json(&stats),
        "sequences": entries,
    });
    let sync_json = root.join("sync.json");
    let text = serde_json::to_string_pretty(&sync).map_err(|e| io(&sync_json, e))?;
    fringecast_io::output::write_file(&sync_json, text.as_bytes())?;
    let path = staged.commit()?;
    Ok(CaptureSummary {
        path,
        frames: written,
        attempts,
        frame_rate: folder.manifest.frame_rate,
        stats,
    })
}

/// One good sequence as `frame_NNNNNN/img_KK.png` (8-bit or 16-bit grey PNG).
fn write_sequence(
    folder: &CaptureFolder,
    index: usize,
    images: &[FrameData],
) -> Result<(), RigError> {
    let dir = folder.frame_dir(index);
    std::fs::create_dir(&dir).map_err(|e| io(&dir, e))?;
    for (k, img) in images.iter().enumerate() {
        let path = folder.image_path(index, k);
        match img {
            FrameData::U8(p) => fringecast_io::image::write_grey8(&path, p)?,
            FrameData::U16(p) => {
                let png =
                    fringecast_io::image::encode_png_grey16(p.width(), p.height(), p.as_slice())
                        .map_err(|e| io(&path, e))?;
                fringecast_io::output::write_file(&path, &png)?;
            }
        }
    }
    Ok(())
}

/// The counters in one line, for logs and messages.
pub fn stats_line(s: &SyncStats) -> String {
    format!(
        "{} sequences: {} good, {} slips, {} failed the image check, {} frames lost, {} stalls",
        s.sequences, s.good, s.dropped_slip, s.dropped_quality, s.lost_frames, s.stalls
    )
}

fn stats_json(s: &SyncStats) -> serde_json::Value {
    serde_json::json!({
        "sequences": s.sequences,
        "good": s.good,
        "dropped_slip": s.dropped_slip,
        "dropped_quality": s.dropped_quality,
        "lost_frames": s.lost_frames,
        "extra_frames": s.extra_frames,
        "stalls": s.stalls,
        "reopens": s.reopens,
    })
}

fn report_json(
    r: &SyncReport,
    outcome: &str,
    reason: Option<&str>,
    frame: Option<usize>,
) -> serde_json::Value {
    serde_json::json!({
        "outcome": outcome,
        "reason": reason,
        "frame": frame,
        "sequence": r.sequence,
        "patterns": r.patterns,
        "frame_ids": r.frame_ids,
        "device_timestamps_ns": r.device_timestamps_ns,
        "latency_ms": r.latency.iter().map(|d| d.as_secs_f64() * 1e3).collect::<Vec<_>>(),
        "quality": r.quality.as_ref().and_then(|q| q.value()),
        "lost_frames": r.lost_frames,
        "extra_frames": r.extra_frames,
    })
}
