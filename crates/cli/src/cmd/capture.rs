//! `fringecast capture`: a live rig (docs/live-rig.md) → a capture folder like the virtual
//! rig's, so `reconstruct`, `decode-correspondence`, `encode` and `eval` read it unchanged.
//!
//! Writes `capture.json` (the rig's pattern set, the camera size, bit depth 8 or 16, the
//! measured 3D frame rate), `frame_NNNNNN/img_KK.png`, `rig.json` (the rig's calibration) and
//! `sync.json`: one entry per attempted sequence (good ones with the frame they became,
//! dropped ones with the reason, stalls with the camera error) and the run's counters. Dropped
//! and stalled sequences are retried until `--frames` good ones are written, at most
//! `--max-attempts` sequences. Everything goes through a staging folder: a failed or
//! interrupted capture leaves nothing.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Parser;

use fringecast_io::{CaptureFolder, CaptureManifest, StagedDir};
use fringecast_rig::{FrameData, LiveRig, RigFile, SequenceOutcome, SyncReport, SyncStats};

#[derive(Debug, Parser)]
pub struct Args {
    /// The rig file (docs/rig-file.md).
    #[arg(long)]
    rig: PathBuf,
    /// Good 3D frames (pattern sequences) to write.
    #[arg(long)]
    frames: usize,
    /// Output capture folder.
    #[arg(long)]
    out: PathBuf,
    /// Most sequences to try, good or not (default: 2 × frames + 20).
    #[arg(long)]
    max_attempts: Option<usize>,
    /// Replace the output folder if it exists.
    #[arg(long)]
    force: bool,
}

pub fn run(a: Args) -> Result<()> {
    anyhow::ensure!(a.frames > 0, "--frames 0: expected at least one frame");
    let rig = RigFile::load(&a.rig)?;
    let max_attempts = a.max_attempts.unwrap_or(2 * a.frames + 20);
    let out = StagedDir::new(&a.out, a.force)?;
    let stop = crate::serving::stop_on_signal()?;
    let mut live = LiveRig::open(&rig).with_context(|| format!("opening {}", a.rig.display()))?;
    let (w, h) = live.camera.size();
    let mut manifest = CaptureManifest::new(w, h, None, a.frames, 0.0, rig.patterns.clone());
    let mut folder = CaptureFolder {
        root: out.path().to_path_buf(),
        manifest: manifest.clone(),
    };
    let mut images: Vec<FrameData> = Vec::new();
    let mut entries = Vec::new();
    let mut bit_depth: Option<u8> = None;
    let (mut attempts, mut written) = (0usize, 0usize);
    let mut first_good: Option<Instant> = None;
    let mut last_good = Instant::now();
    let pb = crate::progress::bar(a.frames as u64, "capture");
    while written < a.frames {
        if stop.load(Ordering::Relaxed) {
            bail!(
                "interrupted after {written} of {} frames; nothing written",
                a.frames
            );
        }
        if attempts == max_attempts {
            bail!(
                "{attempts} sequences tried and only {written} of {} were good ({}); nothing \
                 written. Check the camera, `fringecast sync-test` for settle_ms, or raise \
                 --max-attempts",
                a.frames,
                stats_line(live.stats())
            );
        }
        attempts += 1;
        match live.next_sequence(&mut images)? {
            SequenceOutcome::Good(rep) => {
                let depth = match images.first() {
                    Some(FrameData::U16(_)) => 16,
                    _ => 8,
                };
                if *bit_depth.get_or_insert(depth) != depth {
                    bail!("the camera changed its sample depth mid-capture ({depth}-bit)");
                }
                let dir = folder.frame_dir(written);
                std::fs::create_dir(&dir).with_context(|| format!("creating {}", dir.display()))?;
                for (k, img) in images.iter().enumerate() {
                    let path = folder.image_path(written, k);
                    match img {
                        FrameData::U8(p) => fringecast_io::image::write_grey8(&path, p)?,
                        FrameData::U16(p) => {
                            let png = fringecast_io::image::encode_png_grey16(
                                p.width(),
                                p.height(),
                                p.as_slice(),
                            )
                            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
                            fringecast_io::output::write_file(&path, &png)?;
                        }
                    }
                }
                entries.push(report_json(&rep, "good", None, Some(written)));
                let now = Instant::now();
                first_good.get_or_insert(now);
                last_good = now;
                written += 1;
                pb.inc(1);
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
    pb.finish_and_clear();
    let stats = live.stats().clone();
    drop(live);
    // the rate of good 3D frames, first to last (one frame: the attempt time)
    let span = first_good.map(|t| last_good - t).unwrap_or_default();
    manifest.frame_rate = if written > 1 && !span.is_zero() {
        (written - 1) as f64 / span.as_secs_f64()
    } else {
        1.0
    };
    manifest.bit_depth = bit_depth.unwrap_or(8);
    manifest.source = serde_json::json!({
        "kind": "live-rig",
        "rig": a.rig,
        "projector": format!("{:?}", rig.projector.kind).to_lowercase(),
        "camera": format!("{:?}", rig.camera.kind).to_lowercase(),
        "sync": format!("{:?}", rig.sync.mode).to_lowercase(),
        "settle_ms": rig.sync.settle_ms,
    });
    manifest
        .validate()
        .map_err(|e| anyhow::anyhow!("the capture manifest: {e}"))?;
    folder.manifest = manifest;
    CaptureFolder::write_manifest(out.path(), &folder.manifest)?;
    fringecast_io::write_calibration(&out.join("rig.json"), &rig.calibration)?;
    let sync = serde_json::json!({
        "frames": written,
        "attempts": attempts,
        "stats": stats_json(&stats),
        "sequences": entries,
    });
    fringecast_io::output::write_file(
        &out.join("sync.json"),
        serde_json::to_string_pretty(&sync)?.as_bytes(),
    )?;
    let path = out.commit()?;
    println!(
        "wrote {written} frames into {} at {:.2} 3D frames/s ({})",
        path.display(),
        folder.manifest.frame_rate,
        stats_line(&stats)
    );
    Ok(())
}

fn stats_line(s: &SyncStats) -> String {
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
