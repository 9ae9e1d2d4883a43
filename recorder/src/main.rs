//! `cbrc-recorder`: records every publish-subscribe topic of a cbrc instance into an MCAP file
//! until SIGINT or SIGTERM, then finishes the file and prints one summary line to stderr.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;

use cbrc_recorder::recorder::{run, RecorderConfig};
use cbrc_recorder::signal::{install_stop_handler, stop_requested};

/// Record a cbrc instance's topics to MCAP (zstd chunks, ros2msg schemas, CDR messages).
#[derive(Debug, Parser)]
#[command(name = "cbrc-recorder", version)]
struct Args {
    /// Instance to record (`cbrc/<instance>/<topic>`); default `$CBRC_INSTANCE` or crane0.
    #[arg(long)]
    instance: Option<String>,
    /// Output MCAP file.
    #[arg(long)]
    out: PathBuf,
    /// Longest time between two flushes, in ms: a killed recorder loses at most about this.
    #[arg(long, default_value_t = 100)]
    flush_ms: u64,
    /// Poll period of the subscribers, in µs.
    #[arg(long, default_value_t = 1000)]
    poll_us: u64,
    /// Replace an existing output file.
    #[arg(long)]
    overwrite: bool,
    /// The crane configuration the stack runs with, embedded in the log for replays; default:
    /// the embedded prototype.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Create this (empty) file once subscribed to every topic: a supervisor starts the
    /// publishers after it so the log holds every message from the first.
    #[arg(long, value_name = "FILE")]
    ready_file: Option<PathBuf>,
}

fn main() -> Result<()> {
    let args = Args::parse();
    if args.flush_ms == 0 || args.flush_ms > 60_000 {
        bail!("--flush-ms must be 1 to 60000, got {}", args.flush_ms);
    }
    if args.poll_us < 50 || args.poll_us > 100_000 {
        bail!("--poll-us must be 50 to 100000, got {}", args.poll_us);
    }
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    install_stop_handler().context("installing the SIGINT/SIGTERM handler")?;
    let instance = match args.instance {
        Some(i) => i,
        None => std::env::var("CBRC_INSTANCE").unwrap_or_else(|_| cbrc_shm_schema::DEFAULT_INSTANCE.to_string()),
    };
    cbrc_shm_schema::check_instance(&instance)?;
    let mut config = RecorderConfig::new(instance, args.out);
    config.flush_every = Duration::from_millis(args.flush_ms);
    config.poll_every = Duration::from_micros(args.poll_us);
    config.overwrite = args.overwrite;
    config.crane_config = args.config;
    let out = config.out.clone();
    let instance = config.instance.clone();
    let ready_file = args.ready_file.clone();
    let stats = run(&config, &stop_requested, &mut || {
        eprintln!("cbrc-recorder: recording cbrc/{instance}/* to {}", out.display());
        if let Some(f) = &ready_file {
            if let Err(e) = std::fs::write(f, b"") {
                eprintln!("cbrc-recorder: cannot create the ready file {}: {e}", f.display());
            }
        }
    })
    .with_context(|| format!("recording instance {} to {}", config.instance, config.out.display()))?;
    eprintln!("{} -> {}", stats.summary_line(), config.out.display());
    if let Some(e) = &stats.first_receive_error {
        eprintln!("cbrc-recorder: first receive error: {e}");
    }
    Ok(())
}
