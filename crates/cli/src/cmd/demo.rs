//! `fringecast demo`: the virtual rig end to end, served on 127.0.0.1.

use std::sync::Arc;

use anyhow::Result;
use clap::Parser;

use fringecast_sim::SceneKind;
use fringecast_stream::{LiveConfig, LivePipeline};

#[derive(Debug, Parser)]
pub struct Args {
    /// Address to serve on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: String,
    /// Scene of the virtual rig.
    #[arg(long, default_value = "bust")]
    scene: String,
    /// Frames in the pre-rendered loop (rendering takes a fraction of a second per frame).
    #[arg(long, default_value_t = 30)]
    loop_frames: usize,
}

pub fn run(a: Args) -> Result<()> {
    let scene = SceneKind::parse(&a.scene)?;
    tracing::info!(
        "rendering a {}-frame loop of {:?} with the virtual rig…",
        a.loop_frames,
        scene.name()
    );
    let live = Arc::new(LivePipeline::start(LiveConfig {
        scene,
        loop_frames: a.loop_frames,
        fps: 30.0,
    })?);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(fringecast_stream::serve(&a.listen, live, |addr| {
        println!("fringecast demo: open http://{addr}/ (Ctrl-C to stop)");
    }))?;
    Ok(())
}
