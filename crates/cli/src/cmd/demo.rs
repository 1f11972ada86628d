//! `fringecast demo`: the virtual rig end to end, served on 127.0.0.1.

use anyhow::Result;
use clap::Parser;

use crate::serving::ServeArgs;

#[derive(Debug, Parser)]
pub struct Args {
    /// Address to serve on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    listen: String,
}

pub fn run(a: Args) -> Result<()> {
    crate::serving::serve(ServeArgs {
        source: vec!["sim:bust".into()],
        listen: a.listen,
        loop_frames: 60,
        layout: "luma_tiles".into(),
        token: None,
        max_clients_per_ip: 128,
        video: fringecast_stream::pipeline::DEFAULT_VIDEO.into(),
        codec: None,
        allow_origin: Vec::new(),
        hls_dir: None,
        hls_push: None,
        record: None,
        hls: Default::default(),
        tls: Default::default(),
    })
}
