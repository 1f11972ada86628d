//! `fringecast soak`: N low-latency clients on loopback for M seconds (plus HLS, stalled and
//! churning clients, and optionally a recording that is checked at the end).

use anyhow::Result;
use clap::Parser;

use fringecast_codec::FrameLayout;
use fringecast_stream::{SourceSpec, Stream};

use crate::serving::stream_config;

#[derive(Debug, Parser)]
pub struct Args {
    #[command(flatten)]
    hls: crate::serving::HlsArgs,
    /// The source to stream.
    #[arg(long, default_value = "sim:bust")]
    source: String,
    /// Low-latency WebSocket clients that read everything.
    #[arg(long, default_value_t = 100)]
    clients: usize,
    /// HLS clients (poll the live playlist every 0.5 s, download every new segment).
    #[arg(long, default_value_t = 0)]
    hls_clients: usize,
    /// Extra clients that subscribe and never read.
    #[arg(long, default_value_t = 1)]
    stalled: usize,
    /// Churning WebSocket clients (connect, read 0.2–2 s, leave, half of them without a close
    /// handshake, come back) for the whole run.
    #[arg(long, default_value_t = 0)]
    churn: usize,
    /// Record the stream to this MP4 while soaking; at the end the file is read back and its
    /// frames are compared with the frames the stream encoded.
    #[arg(long)]
    record: Option<std::path::PathBuf>,
    /// How long to run, in seconds.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// How long to run, in minutes (instead of --seconds).
    #[arg(long)]
    minutes: Option<f64>,
    /// Frames the virtual rig pre-renders and loops.
    #[arg(long, default_value_t = 30)]
    loop_frames: usize,
    /// Frame layout.
    #[arg(long, default_value = "luma_tiles")]
    layout: String,
    /// Video codec (h264:… or png).
    #[arg(long, default_value = fringecast_stream::pipeline::DEFAULT_VIDEO)]
    video: String,
    /// Print JSON.
    #[arg(long)]
    json: bool,
    /// Point the HLS clients at this base URL instead (http://HOST:PORT/PATH/, the folder of
    /// index.m3u8: a fringecast server, a cache in front of it, a published --hls-dir); no
    /// stream and no WebSocket clients are started here.
    #[arg(long, value_name = "URL")]
    hls_base: Option<String>,
    /// With --hls-base: the origin fringecast server (http://HOST:PORT), whose /metrics are
    /// read before and after to report the requests that reached it per segment.
    #[arg(long, value_name = "URL")]
    origin: Option<String>,
}

/// The origin's HLS counters from its /metrics: (playlist requests, segment requests,
/// segments made), summed over streams.
fn origin_counts(origin: &str) -> Result<[u64; 3]> {
    let (addr, _) = fringecast_stream::soak::parse_base(origin)?;
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr)?;
    s.write_all(b"GET /metrics HTTP/1.1\r\nHost: soak\r\nConnection: close\r\n\r\n")?;
    let mut text = String::new();
    s.read_to_string(&mut text)?;
    let mut c = [0u64; 3];
    for l in text.lines() {
        let v = || {
            l.rsplit(' ')
                .next()
                .and_then(|v| v.parse::<u64>().ok())
                .unwrap_or(0)
        };
        if l.starts_with("fringecast_hls_requests_total{") && l.contains("kind=\"playlist\"") {
            c[0] += v();
        } else if l.starts_with("fringecast_hls_requests_total{") && l.contains("kind=\"segment\"")
        {
            c[1] += v();
        } else if l.starts_with("fringecast_hls_segments_total{") {
            c[2] += v();
        }
    }
    Ok(c)
}

/// `--hls-base`: HLS clients only, against any URL.
fn run_remote(a: &Args, base: &str) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let before = a.origin.as_deref().map(origin_counts).transpose()?;
    let r = rt.block_on(fringecast_stream::soak::run_hls_at(
        base,
        a.hls_clients,
        std::time::Duration::from_secs_f64(a.seconds),
    ))?;
    let after = a.origin.as_deref().map(origin_counts).transpose()?;
    let origin = before.zip(after).map(|(b, e)| {
        let d = [e[0] - b[0], e[1] - b[1], e[2] - b[2]];
        serde_json::json!({
            "playlist_requests": d[0], "segment_requests": d[1], "segments_made": d[2],
            "segment_requests_per_segment": d[1] as f64 / d[2].max(1) as f64,
            "playlist_requests_per_second": d[0] as f64 / a.seconds,
            "client_requests_per_origin_request": (r.hls_segments_total as f64 + a.seconds * 2.0 * a.hls_clients as f64)
                / (d[0] + d[1]).max(1) as f64,
        })
    });
    let mut v = serde_json::to_value(&r)?;
    v["origin"] = origin.unwrap_or(serde_json::Value::Null);
    println!("{}", serde_json::to_string_pretty(&v)?);
    Ok(())
}

pub fn run(mut a: Args) -> Result<()> {
    if let Some(m) = a.minutes {
        a.seconds = m * 60.0;
    }
    anyhow::ensure!(
        a.seconds > 0.0 && a.seconds <= 86_400.0,
        "--seconds is {}, expected 0 to 86400",
        a.seconds
    );
    anyhow::ensure!(
        a.clients <= 2000 && a.hls_clients <= 2000 && a.churn <= 2000,
        "--clients {} / --hls-clients {} / --churn {}: expected at most 2000 each",
        a.clients,
        a.hls_clients,
        a.churn
    );
    if let Some(base) = a.hls_base.clone() {
        return run_remote(&a, &base);
    }
    if let Some(r) = &a.record {
        anyhow::ensure!(
            !r.exists(),
            "--record {}: the file exists; expected a new path (nothing is overwritten)",
            r.display()
        );
    }
    let layout = FrameLayout::parse(&a.layout)?;
    let spec = SourceSpec::parse(&a.source, a.loop_frames)?;
    let (video, renditions) = a.hls.ladder(None, &a.video)?;
    let stream = Stream::start(
        &spec,
        &stream_config(
            layout,
            &video,
            a.record.clone(),
            a.hls.options()?,
            renditions,
        ),
    )?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let cfg = fringecast_stream::soak::SoakConfig {
        clients: a.clients,
        stalled: a.stalled,
        hls_clients: a.hls_clients,
        churn: a.churn,
        duration: std::time::Duration::from_secs_f64(a.seconds),
    };
    tracing::info!(
        "soak: {} WebSocket clients (+{} stalled, {} churning) and {} HLS clients for {} s on \
         127.0.0.1",
        a.clients,
        a.stalled,
        a.churn,
        a.hls_clients,
        a.seconds
    );
    let r = rt.block_on(fringecast_stream::soak::run(stream.hub.clone(), cfg))?;
    let hub = stream.hub.clone();
    drop(stream); // stops the pipeline and finishes the recording
    let encoded_total = hub
        .metrics
        .frames_encoded
        .load(std::sync::atomic::Ordering::Relaxed);
    let recording_errors = hub
        .metrics
        .recording
        .errors
        .load(std::sync::atomic::Ordering::Relaxed);
    let recording = match &a.record {
        Some(path) => Some(check_recording(path, encoded_total, recording_errors)?),
        None => None,
    };
    if a.json {
        let mut v = serde_json::to_value(&r)?;
        if let (Some(rec), Some(o)) = (&recording, v.as_object_mut()) {
            o.insert("recording".into(), serde_json::to_value(rec)?);
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "soak {:.0} s, {} WebSocket clients + {} stalled, {} HLS clients\n\
             pipeline: captured {} / encoded {} frames ({} dropped)\n\
             WebSocket: {} units received ({:.1} per client per second), {} reported lost, {} missing from healthy clients, {} clients failed\n\
             churn: {} clients, {} connections, {} failed\n\
             latency capture → published: p50 {:.1} ms, p95 {:.1} ms (stages: queue {:.1}, sensing {:.1}, frame encoding {:.1}, video encoding {:.1} ms)\n\
             latency capture → client: p50 {:.1} ms, p95 {:.1} ms, max {:.1} ms\n\
             HLS: {} segments ({:.1} per client per minute), {:.1} MB, {} errors, {:.2} segments behind live at the end\n\
             memory: RSS {:.0} → {:.0} (warm) → {:.0} MiB (max {:.0}); CPU {:.1} s ({:.2} cores)",
            r.seconds, r.clients, r.stalled, r.hls_clients,
            r.frames_captured, r.frames_encoded, r.frames_dropped_pipeline,
            r.units_received_total, r.units_per_client_per_second, r.units_dropped_reported, r.units_lost_healthy, r.clients_failed,
            r.churn_clients, r.churn_connects, r.churn_failures,
            r.publish_latency_ms_p50, r.publish_latency_ms_p95,
            r.stage_ms_mean[0], r.stage_ms_mean[1], r.stage_ms_mean[2], r.stage_ms_mean[3],
            r.latency_ms_p50, r.latency_ms_p95, r.latency_ms_max,
            r.hls_segments_total, r.hls_segments_per_client_per_minute, r.hls_bytes_total as f64 / 1e6, r.hls_errors, r.hls_lag_segments,
            r.rss_mib_start, r.rss_mib_warm, r.rss_mib_end, r.rss_mib_max, r.cpu_seconds, r.cpu_cores_used
        );
    }
    Ok(())
}

/// What the recording made during a soak holds, read back after the stream stopped.
#[derive(Debug, serde::Serialize)]
struct RecordingCheck {
    path: String,
    bytes: u64,
    complete_fragments: usize,
    frames: usize,
    /// Frames the stream encoded over its whole life (the recording starts with the first).
    frames_encoded: u64,
    torn_tail_bytes: u64,
    write_errors: u64,
    complete: bool,
}

fn check_recording(
    path: &std::path::Path,
    frames_encoded: u64,
    write_errors: u64,
) -> Result<RecordingCheck> {
    use anyhow::Context;
    use fringecast_video::AccessUnitSource;
    let limits = fringecast_video::Fmp4Limits::default();
    let name = path.display().to_string();
    // Counted one unit at a time: a long soak's recording is larger than it is wise to hold.
    let mut f = fringecast_video::fmp4::Fmp4File::open(path, &limits)
        .with_context(|| format!("{name}: the soak's recording cannot be read"))?;
    let mut frames = 0usize;
    while f
        .next_access_unit()
        .with_context(|| format!("{name}: reading the soak's recording"))?
        .is_some()
    {
        frames += 1;
    }
    let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    let torn_tail_bytes = bytes.saturating_sub(f.good_bytes());
    let c = RecordingCheck {
        path: name,
        bytes,
        complete_fragments: f.fragments(),
        frames,
        frames_encoded,
        torn_tail_bytes,
        write_errors,
        complete: torn_tail_bytes == 0 && write_errors == 0 && frames as u64 == frames_encoded,
    };
    println!(
        "recording {}: {} frames in {} fragments of {} encoded, {} byte(s) torn, {} write errors: {}",
        c.path,
        c.frames,
        c.complete_fragments,
        c.frames_encoded,
        c.torn_tail_bytes,
        c.write_errors,
        if c.complete { "complete" } else { "INCOMPLETE" }
    );
    Ok(c)
}
