//! `fringecast serve` and `fringecast demo`: live streams over HTTP, WebSocket and HLS.

use std::sync::Arc;

use anyhow::Result;
use clap::Parser;

use fringecast_codec::FrameLayout;
use fringecast_stream::{ServerConfig, SourceSpec, Stream, StreamConfig};

#[derive(Debug, Parser)]
pub struct ServeArgs {
    /// A source: sim:SCENE (the virtual rig: sphere, steps, bust) or a capture folder; give
    /// it more than once for several streams.
    #[arg(long, default_values_t = vec!["sim:bust".to_string()])]
    source: Vec<String>,
    /// Address to serve on (loopback unless told otherwise).
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: String,
    /// Frames the virtual rig pre-renders and loops.
    #[arg(long, default_value_t = 60)]
    loop_frames: usize,
    /// Frame layout of the encoded video (paper, luma_tiles, paper_mosaic, luma_tiles_dual).
    #[arg(long, default_value = "luma_tiles")]
    layout: String,
    /// Require this token on every endpoint (Authorization: Bearer TOKEN or ?token=TOKEN).
    #[arg(long)]
    token: Option<String>,
    /// Most WebSocket connections from one address.
    #[arg(long, default_value_t = 128)]
    max_clients_per_ip: usize,
}

#[derive(Debug, Parser)]
pub struct DemoArgs {
    /// Address to serve on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: String,
}

pub fn serve(a: ServeArgs) -> Result<()> {
    let layout = FrameLayout::parse(&a.layout)?;
    let mut streams = Vec::new();
    for s in &a.source {
        let spec = SourceSpec::parse(s, a.loop_frames)?;
        tracing::info!("loading source {s}…");
        let st = Stream::start(
            &spec,
            &StreamConfig {
                layout,
                ..Default::default()
            },
        )?;
        anyhow::ensure!(
            streams.iter().all(|o: &Stream| o.hub.id != st.hub.id),
            "two sources have the id {:?}",
            st.hub.id
        );
        streams.push(st);
    }
    let hubs: Vec<_> = streams.iter().map(|s| s.hub.clone()).collect();
    let cfg = ServerConfig {
        token: a.token.clone(),
        max_ws_per_ip: a.max_clients_per_ip,
        ..Default::default()
    };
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
            "fringecast: serving {} stream(s) at http://{addr}/{q} (Ctrl-C to stop)",
            a.source.len()
        );
    }))?;
    drop(Arc::new(streams));
    Ok(())
}

pub fn demo(a: DemoArgs) -> Result<()> {
    serve(ServeArgs {
        source: vec!["sim:bust".into()],
        listen: a.listen,
        loop_frames: 60,
        layout: "luma_tiles".into(),
        token: None,
        max_clients_per_ip: 128,
    })
}
