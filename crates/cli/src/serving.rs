//! The live server's glue shared by `serve`, `demo` and `soak` (built with the `video`
//! feature).

use std::sync::Arc;

use anyhow::Result;

use fringecast_codec::FrameLayout;
use fringecast_stream::{ServerConfig, SourceSpec, Stream, StreamConfig};

/// The frame layout `serve` streams without `--layout` (or a `layout=` in the video
/// specification).
pub const DEFAULT_LAYOUT: &str = "luma_tiles";

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// A source: sim:SCENE or sim:SCENE@WxH (the virtual rig: sphere, steps, bust; 640×480 unless
    /// a camera size is given), live:RIG.toml (the live rig a rig file names: docs/live-rig.md),
    /// a capture folder, or a
    /// recording (rec.mp4 from --record or `fringecast encode`, replayed as it is, looped);
    /// give it more than once for several streams.
    #[arg(long, default_values_t = vec!["sim:bust".to_string()])]
    pub source: Vec<String>,
    /// Address to serve on (loopback unless told otherwise).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: String,
    /// Frames the virtual rig pre-renders and loops.
    #[arg(long, default_value_t = 60)]
    pub loop_frames: usize,
    /// Frame layout of the encoded video (paper, luma_tiles, paper_mosaic, luma_tiles_dual).
    #[arg(long, default_value = DEFAULT_LAYOUT)]
    pub layout: String,
    /// Require this token on every endpoint (Authorization: Bearer TOKEN or ?token=TOKEN).
    #[arg(long)]
    pub token: Option<String>,
    /// Most WebSocket connections from one address.
    #[arg(long, default_value_t = 128)]
    pub max_clients_per_ip: usize,
    /// Video codec: an h264:… specification (see `fringecast encode --help`) or `png` (lossless
    /// frames, low-latency channel only).
    #[arg(long, default_value = fringecast_stream::pipeline::DEFAULT_VIDEO)]
    pub video: String,
    /// Video codec by name, at the server's defaults for it (h264, hevc, hevc10, av1, av110:
    /// the table in docs/streaming.md); instead of --video.
    #[arg(long, conflicts_with = "video")]
    pub codec: Option<String>,
    /// Allow WebSocket upgrades only from this Origin (`https://host[:port]`); repeatable.
    /// Without it, any origin may connect (the token, when set, still applies).
    #[arg(long = "allow-origin", value_name = "ORIGIN")]
    pub allow_origin: Vec<String>,
    /// Record the (first) stream to this MP4, finished on Ctrl-C/SIGTERM.
    #[arg(long)]
    pub record: Option<std::path::PathBuf>,
    /// Also publish each stream's live HLS into DIR/ID/ (index.m3u8, seg_N.ts, init.json;
    /// written atomically, old segments removed: docs/hls-publish.md), for any web server.
    #[arg(long, value_name = "DIR")]
    pub hls_dir: Option<std::path::PathBuf>,
    /// Also upload each stream's live HLS to URL/ID/ with HTTP PUT (old segments: DELETE), as
    /// FFmpeg's HLS muxer does; a slow or failing target never stalls the stream.
    #[arg(long, value_name = "URL")]
    pub hls_push: Option<String>,
    #[command(flatten)]
    pub hls: HlsArgs,
    #[command(flatten)]
    pub tls: TlsArgs,
}

/// How HLS is packaged (docs/streaming.md, "HLS").
#[derive(Debug, Default, Clone, clap::Args)]
pub struct HlsArgs {
    /// HLS segments: ts (MPEG-TS, H.264 only) or fmp4 (CMAF fragmented MP4, needed for HEVC
    /// and Low-Latency HLS). Default: ts for H.264, fmp4 for the other codecs.
    #[arg(long, value_name = "ts|fmp4")]
    pub hls_format: Option<String>,
    /// Low-Latency HLS: parts of MS milliseconds (default 200) with blocking playlist reload
    /// and preload hints, for ~1 s latency in hls.js and Safari (fMP4 segments).
    #[arg(long, value_name = "MS", num_args = 0..=1, default_missing_value = "200")]
    pub ll_hls: Option<u32>,
    /// An adaptive HLS ladder: the codec's (--codec, default h264) three renditions from the
    /// defaults table, `main` (the stream's video, also on the low-latency channel), `high` and
    /// `cellular` (docs/streaming.md), listed by /hls/ID/master.m3u8 for hls.js or Safari to
    /// switch between by bandwidth.
    #[arg(long)]
    pub ladder: bool,
    /// One more rendition of the ladder, NAME=SPEC (a video specification with the stream's
    /// codec, layout, fine factor and pixel format, at another rate); repeatable.
    #[arg(long, value_name = "NAME=SPEC")]
    pub rendition: Vec<String>,
}

impl HlsArgs {
    /// The stream's HLS options. Errors: an unknown format, a part outside 50–1000 ms.
    pub fn options(&self) -> Result<fringecast_stream::HlsOptions> {
        let format = match self.hls_format.as_deref() {
            None => None,
            Some(f) => Some(
                fringecast_stream::HlsFormat::parse(f)
                    .ok_or_else(|| anyhow::anyhow!("--hls-format {f:?}: expected ts or fmp4"))?,
            ),
        };
        if let Some(ms) = self.ll_hls {
            anyhow::ensure!(
                (50..=1000).contains(&ms),
                "--ll-hls {ms}: expected a part duration of 50 to 1000 ms"
            );
        }
        Ok(fringecast_stream::HlsOptions {
            format: format.or(self.ll_hls.map(|_| fringecast_stream::HlsFormat::Fmp4)),
            part_target: self.ll_hls.map(|ms| f64::from(ms) / 1e3),
        })
    }

    /// The stream's video and the ladder's other renditions: with `--ladder`, the table's
    /// ladder for `codec` (the `--codec` name; `None`: the default video, whose ladder is
    /// h264's), whose first rendition replaces `video`; then each `--rendition`.
    pub fn ladder(
        &self,
        codec: Option<&str>,
        video: &str,
    ) -> Result<(String, Vec<fringecast_stream::pipeline::RenditionSpec>)> {
        use fringecast_stream::pipeline::{ladder, RenditionSpec, DEFAULT_VIDEO};
        let (mut video, mut out) = (video.to_string(), Vec::new());
        if self.ladder {
            let codec = match codec {
                Some(c) => c,
                None if video == DEFAULT_VIDEO => "h264",
                None => anyhow::bail!(
                    "--ladder takes a codec's whole ladder from the defaults table (--codec \
                     NAME); with --video SPEC, give the other renditions with --rendition \
                     NAME=SPEC"
                ),
            };
            (video, out) = ladder(codec)?;
        }
        for r in &self.rendition {
            out.push(RenditionSpec::parse(r)?);
        }
        Ok((video, out))
    }
}

/// HTTPS and WSS (docs/tls.md); plain HTTP without these.
#[derive(Debug, Default, clap::Args)]
pub struct TlsArgs {
    /// Serve HTTPS/WSS with this PEM certificate chain (end-entity certificate first).
    #[arg(
        long,
        value_name = "PEM",
        requires = "tls_key",
        conflicts_with = "tls_self_signed"
    )]
    pub tls_cert: Option<std::path::PathBuf>,
    /// The PEM private key of --tls-cert (PKCS#8, RSA or EC).
    #[arg(long, value_name = "PEM", requires = "tls_cert")]
    pub tls_key: Option<std::path::PathBuf>,
    /// Serve HTTPS/WSS with a certificate made at start for this machine's host name,
    /// localhost, 127.0.0.1, ::1 and the listening (or, on 0.0.0.0, every interface's)
    /// addresses; prints its SHA-256 fingerprint.
    #[arg(long)]
    pub tls_self_signed: bool,
    /// With --tls-self-signed: also write its certificate (PEM, no key) here, for a client to
    /// trust.
    #[arg(long, value_name = "FILE", requires = "tls_self_signed")]
    pub tls_cert_out: Option<std::path::PathBuf>,
}

/// The TLS identity the flags ask for (printing a self-signed certificate's fingerprint).
pub fn tls_identity(t: &TlsArgs, listen: &str) -> Result<Option<fringecast_stream::TlsIdentity>> {
    use fringecast_stream::TlsIdentity;
    if let (Some(c), Some(k)) = (&t.tls_cert, &t.tls_key) {
        let id = TlsIdentity::from_pem_files(c, k)?;
        println!(
            "fringecast: TLS certificate {} (SHA-256 {})",
            c.display(),
            id.fingerprint_sha256
        );
        return Ok(Some(id));
    }
    if !t.tls_self_signed {
        return Ok(None);
    }
    let addr = listen.parse::<std::net::SocketAddr>().ok();
    let id = TlsIdentity::from_self_signed(addr)?;
    println!(
        "fringecast: self-signed TLS certificate for {}",
        id.names.join(", ")
    );
    println!("fringecast: SHA-256 fingerprint {}", id.fingerprint_sha256);
    if let Some(out) = &t.tls_cert_out {
        std::fs::write(out, &id.cert_pem).map_err(|e| {
            anyhow::anyhow!("cannot write the certificate to {}: {e}", out.display())
        })?;
        println!("fringecast: certificate saved to {}", out.display());
    }
    Ok(Some(id))
}

/// The stream options of `serve`, `demo` and `soak`.
pub fn stream_config(
    layout: FrameLayout,
    video: &str,
    record: Option<std::path::PathBuf>,
    hls: fringecast_stream::HlsOptions,
    renditions: Vec<fringecast_stream::pipeline::RenditionSpec>,
) -> StreamConfig {
    StreamConfig {
        layout,
        video: (video != "png").then(|| video.to_string()),
        record,
        hls,
        renditions,
        ..Default::default()
    }
}

/// Serve the sources of `a` until stopped (`serve` and `demo`).
pub fn serve(a: ServeArgs) -> Result<()> {
    let layout = FrameLayout::parse(&a.layout)?;
    // The certificate first: bad TLS files fail before any source loads.
    let tls = tls_identity(&a.tls, &a.listen)?;
    let video = match &a.codec {
        Some(c) => fringecast_stream::pipeline::codec_preset(c)?.to_string(),
        None => a.video.clone(),
    };
    let hls = a.hls.options()?;
    let (video, renditions) = a.hls.ladder(a.codec.as_deref(), &video)?;
    let mut streams = Vec::new();
    for s in &a.source {
        tracing::info!("loading source {s}…");
        let record = if streams.is_empty() {
            a.record.clone()
        } else {
            None
        };
        let cfg = stream_config(layout, &video, record, hls, renditions.clone());
        #[cfg(feature = "rig")]
        let st = match s.strip_prefix("live:") {
            Some(path) => fringecast_rig::source::start(std::path::Path::new(path), &cfg)?,
            None => Stream::start(&SourceSpec::parse(s, a.loop_frames)?, &cfg)?,
        };
        #[cfg(not(feature = "rig"))]
        let st = Stream::start(&SourceSpec::parse(s, a.loop_frames)?, &cfg)?;
        anyhow::ensure!(
            streams.iter().all(|o: &Stream| o.hub.id != st.hub.id),
            "two sources have the id {:?}",
            st.hub.id
        );
        streams.push(st);
    }
    let hubs: Vec<_> = streams.iter().map(|s| s.hub.clone()).collect();
    for h in hubs.iter().filter(|h| h.hls_enabled) {
        use fringecast_stream::publish::{start, Target};
        let window = fringecast_stream::StreamConfig::default().hls_window;
        if let Some(d) = &a.hls_dir {
            start(h, Target::Dir(d.join(&h.id)), window)?;
        }
        if let Some(u) = &a.hls_push {
            start(
                h,
                Target::Push(format!("{}/{}/", u.trim_end_matches('/'), h.id)),
                window,
            )?;
        }
    }
    let cfg = ServerConfig {
        token: a.token.clone(),
        max_ws_per_ip: a.max_clients_per_ip,
        allowed_origins: a.allow_origin.clone(),
        tls,
        ..Default::default()
    };
    let scheme = cfg.scheme();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let token = a.token.clone();
    rt.block_on(fringecast_stream::serve(&a.listen, hubs, cfg, |addr| {
        let q = token
            .as_deref()
            .map(|t| format!("?token={t}"))
            .unwrap_or_default();
        println!(
            "fringecast: serving {} stream(s) at {scheme}://{addr}/{q} (Ctrl-C to stop)",
            a.source.len()
        );
    }))?;
    drop(Arc::new(streams));
    Ok(())
}

#[cfg(feature = "rig")]
/// A flag set on the first Ctrl-C (SIGINT) or SIGTERM, for commands that run until stopped.
pub fn stop_on_signal() -> Result<Arc<std::sync::atomic::AtomicBool>> {
    let flag = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let set = flag.clone();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            rt.block_on(async {
                let mut term =
                    match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    {
                        Ok(t) => t,
                        Err(_) => {
                            let _ = tokio::signal::ctrl_c().await;
                            return;
                        }
                    };
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {},
                    _ = term.recv() => {},
                }
            });
            set.store(true, std::sync::atomic::Ordering::Relaxed);
            tracing::info!("stopping…");
        })?;
    Ok(flag)
}
