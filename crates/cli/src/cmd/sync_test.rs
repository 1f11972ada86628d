//! `fringecast sync-test`: measure the rig's pattern-to-frame latency (black → white steps) and
//! suggest `[sync] settle_ms` (docs/synchronisation.md).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use clap::Parser;

use fringecast_rig::sync::{measure_latency, LatencyOptions};
use fringecast_rig::{LiveRig, RigFile};

#[derive(Debug, Parser)]
pub struct Args {
    /// The rig file (docs/rig-file.md).
    #[arg(long)]
    rig: PathBuf,
    /// Black → white steps to time.
    #[arg(long, default_value_t = 50)]
    rounds: usize,
    /// How long black and white are each held, in ms (longer than the latency).
    #[arg(long, default_value_t = 300)]
    hold_ms: u64,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let rig = RigFile::load(&a.rig)?;
    let mut live = LiveRig::open(&rig)?;
    let opts = LatencyOptions {
        rounds: a.rounds,
        trigger: rig.camera.trigger,
        hold: Duration::from_millis(a.hold_ms),
        timeout: Duration::from_secs_f64(rig.sync.timeout_ms / 1e3),
        exposure: Duration::from_secs_f64(rig.camera.exposure_us.unwrap_or(0.0) / 1e6),
    };
    tracing::info!("timing {} black → white steps…", a.rounds);
    let r = measure_latency(live.projector.as_mut(), live.camera.as_mut(), &opts)?;
    println!(
        "pattern-to-frame latency over {} rounds ({} failed): p50 {:.1} ms, p95 {:.1} ms, \
         p99 {:.1} ms, max {:.1} ms",
        r.samples_ms.len(),
        r.failed_rounds,
        r.p50_ms,
        r.p95_ms,
        r.p99_ms,
        r.max_ms
    );
    println!(
        "levels: black {:.1} DN, white {:.1} DN",
        r.dark_level, r.bright_level
    );
    println!(
        "suggested [sync] settle_ms = {:.1}   (now {:.1} in {})",
        r.suggested_settle_ms,
        rig.sync.settle_ms,
        a.rig.display()
    );
    if let Some(p) = &a.json {
        let j = serde_json::json!({
            "rounds": a.rounds,
            "samples_ms": r.samples_ms,
            "p50_ms": r.p50_ms,
            "p95_ms": r.p95_ms,
            "p99_ms": r.p99_ms,
            "max_ms": r.max_ms,
            "suggested_settle_ms": r.suggested_settle_ms,
            "dark_level": r.dark_level,
            "bright_level": r.bright_level,
            "failed_rounds": r.failed_rounds,
        });
        fringecast_io::output::write_file(p, serde_json::to_string_pretty(&j)?.as_bytes())?;
    }
    Ok(())
}
