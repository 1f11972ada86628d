//! The `fringecast` command line: glue over the library crates.

mod cmd;
mod common;
mod progress;
#[cfg(feature = "video")]
mod serving;

use clap::{Parser, Subcommand};

/// fringecast — digital fringe projection 3D sensing, compression and streaming.
#[derive(Debug, Parser)]
#[command(name = "fringecast", version, about, long_about = None)]
struct Cli {
    /// Log more (repeat for more detail); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Worker threads for the compute stages (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Render a capture folder with the virtual rig (exact ground truth included).
    Simulate(cmd::simulate::Args),
    /// Reconstruct every frame of a capture folder: PLY per frame, optional NPY and texture.
    Reconstruct(cmd::reconstruct::Args),
    /// Calibrate camera + projector from board captures (Zhang & Huang): calibration.json.
    #[cfg(feature = "calibration")]
    Calibrate(cmd::calibrate::Args),
    /// Camera → projector correspondences (NPY + visualisation) from any absolute pattern set.
    DecodeCorrespondence(cmd::decode_correspondence::Args),
    /// Import a calibration from another tool (OpenCV YAML/XML, text matrices): calibration.json.
    #[cfg(feature = "calibration")]
    ImportCalibration(cmd::import_calibration::Args),
    /// Write the projector images of a pattern set, for a real rig.
    Patterns(cmd::patterns::Args),
    /// Serve live 3D video streams over HTTP, WebSocket and HLS.
    #[cfg(feature = "video")]
    Serve(cmd::serve::Args),
    /// The virtual rig end to end, served on 127.0.0.1 (prints the URL).
    #[cfg(feature = "video")]
    Demo(cmd::demo::Args),
    /// Load/soak run: N low-latency clients on loopback for M seconds; frames, latency, memory, CPU.
    #[cfg(feature = "video")]
    Soak(cmd::soak::Args),
    /// Per-stage and whole-path speed on in-memory virtual-rig frames.
    #[cfg(feature = "video")]
    Bench(cmd::bench::Args),
    /// Show the rig's projector window: a still (white to focus) or the pattern sequence.
    #[cfg(feature = "rig")]
    Project(cmd::project::Args),
    /// Capture N pattern sequences from a live rig into a capture folder (with sync.json).
    #[cfg(feature = "rig")]
    Capture(cmd::capture::Args),
    /// Measure a live rig's pattern-to-frame latency and suggest [sync] settle_ms.
    #[cfg(feature = "rig")]
    SyncTest(cmd::sync_test::Args),
    /// Read a recording cut at any byte: complete fragments, frames, torn tail (--repair cuts it off).
    #[cfg(feature = "video")]
    Recover(cmd::recover::Args),
    /// Reconstruct a capture and encode every frame as a phase-encoded PNG or JPEG.
    Encode(cmd::encode::Args),
    /// Decode phase-encoded frames back to PLY (+ NPY) and texture.
    Decode(cmd::decode::Args),
    /// Compression ratio versus OBJ and 3D error of each codec on a capture.
    Eval(cmd::eval::Args),
}

fn main() -> std::process::ExitCode {
    // SVT-AV1 prints its configuration banner on every encoder start unless told otherwise:
    // errors only (before any thread starts; SVT_LOG set by the user wins).
    if std::env::var_os("SVT_LOG").is_none() {
        std::env::set_var("SVT_LOG", "1");
    }
    let cli = Cli::parse();
    init_logging(cli.verbose);
    if let Some(n) = cli.threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build_global()
        {
            eprintln!("error: cannot start {n} threads: {e}");
            return std::process::ExitCode::FAILURE;
        }
    }
    let result = match cli.command {
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Reconstruct(a) => cmd::reconstruct::run(a),
        #[cfg(feature = "calibration")]
        Command::Calibrate(a) => cmd::calibrate::run(a),
        Command::Patterns(a) => cmd::patterns::run(a),
        Command::DecodeCorrespondence(a) => cmd::decode_correspondence::run(a),
        #[cfg(feature = "calibration")]
        Command::ImportCalibration(a) => cmd::import_calibration::run(a),
        #[cfg(feature = "video")]
        Command::Serve(a) => cmd::serve::run(a),
        #[cfg(feature = "video")]
        Command::Demo(a) => cmd::demo::run(a),
        #[cfg(feature = "video")]
        Command::Soak(a) => cmd::soak::run(a),
        #[cfg(feature = "video")]
        Command::Bench(a) => cmd::bench::run(a),
        #[cfg(feature = "rig")]
        Command::Project(a) => cmd::project::run(a),
        #[cfg(feature = "rig")]
        Command::Capture(a) => cmd::capture::run(a),
        #[cfg(feature = "rig")]
        Command::SyncTest(a) => cmd::sync_test::run(a),
        #[cfg(feature = "video")]
        Command::Recover(a) => cmd::recover::run(a),
        Command::Encode(a) => cmd::encode::run(a),
        Command::Decode(a) => cmd::decode::run(a),
        Command::Eval(a) => cmd::eval::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn init_logging(verbose: u8) {
    use tracing_subscriber::EnvFilter;
    let level = match verbose {
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(level));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // colour codes only for a terminal: a log written to a file or a pipe stays plain text
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
}
