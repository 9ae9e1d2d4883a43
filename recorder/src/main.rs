//! `cbrc-recorder`: records every publish-subscribe topic of a cbrc instance into an MCAP file
//! until SIGINT or SIGTERM, then finishes the file and prints one summary line to stderr.
//!
//! The output is `--out FILE` (refused if it exists, unless `--overwrite`), or with
//! `--out-dir DIR` a new file per start, `DIR/<prefix>-YYYYmmdd-HHMMSS.mcap` (UTC; `-2`, `-3`,
//! ... appended when that name is taken), never replacing one: a service that restarts the
//! recorder keeps the log of the session before.

use std::path::{Path, PathBuf};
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
    /// Output MCAP file (refused if it exists, unless --overwrite).
    #[arg(long, value_name = "FILE.mcap", required_unless_present = "out_dir", conflicts_with = "out_dir")]
    out: Option<PathBuf>,
    /// Record to a new file in this (existing) directory instead, one per start:
    /// `<prefix>-YYYYmmdd-HHMMSS.mcap` (UTC, `-2`, `-3`, ... appended if taken); never
    /// replaces a file.
    #[arg(long, value_name = "DIR", conflicts_with = "overwrite")]
    out_dir: Option<PathBuf>,
    /// With --out-dir: the start of the file names; default `cbrc-<instance>`.
    #[arg(long, value_name = "NAME", requires = "out_dir")]
    prefix: Option<String>,
    /// Longest time between two flushes, in ms: a killed recorder loses at most about this.
    #[arg(long, default_value_t = 100)]
    flush_ms: u64,
    /// Poll period of the subscribers, in µs.
    #[arg(long, default_value_t = 1000)]
    poll_us: u64,
    /// Replace an existing --out file.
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
    let out = match (&args.out, &args.out_dir) {
        (Some(f), _) => f.clone(),
        (None, Some(dir)) => {
            let prefix = args.prefix.clone().unwrap_or_else(|| format!("cbrc-{instance}"));
            new_file_in(dir, &prefix, std::time::SystemTime::now())?
        }
        (None, None) => bail!("give --out FILE.mcap or --out-dir DIR"),
    };
    let mut config = RecorderConfig::new(instance, out);
    config.flush_every = Duration::from_millis(args.flush_ms);
    config.poll_every = Duration::from_micros(args.poll_us);
    config.overwrite = args.overwrite && args.out.is_some();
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

/// `YYYYmmdd-HHMMSS` of a time (UTC).
fn utc_stamp(t: std::time::SystemTime) -> String {
    let secs = t.duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// A file name in `dir` that does not exist yet: `<prefix>-YYYYmmdd-HHMMSS.mcap`, else with
/// `-2`, `-3`, ... appended. The writer creates it refusing an existing file, so a name taken
/// meanwhile is an error, never an overwrite.
fn new_file_in(dir: &Path, prefix: &str, now: std::time::SystemTime) -> Result<PathBuf> {
    if prefix.is_empty() || prefix.contains('/') || prefix.contains('\0') {
        bail!("--prefix {prefix:?} is not allowed: a non-empty file name start without '/'");
    }
    if !dir.is_dir() {
        bail!("--out-dir {}: not an existing directory", dir.display());
    }
    let stamp = utc_stamp(now);
    for k in 1..10_000u32 {
        let name = if k == 1 { format!("{prefix}-{stamp}.mcap") } else { format!("{prefix}-{stamp}-{k}.mcap") };
        let p = dir.join(name);
        if std::fs::symlink_metadata(&p).is_err() {
            return Ok(p);
        }
    }
    bail!("--out-dir {}: every name {prefix}-{stamp}[-N].mcap is taken", dir.display())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, UNIX_EPOCH};

    #[test]
    fn stamps_are_utc_calendar_times() {
        assert_eq!(utc_stamp(UNIX_EPOCH), "19700101-000000");
        // 2024-02-29 23:59:58 UTC (a leap day).
        assert_eq!(utc_stamp(UNIX_EPOCH + Duration::from_secs(1_709_251_198)), "20240229-235958");
        assert_eq!(utc_stamp(UNIX_EPOCH + Duration::from_secs(1_709_251_200)), "20240301-000000");
    }

    #[test]
    fn a_new_file_per_start_never_an_existing_one() {
        let dir = tempfile::tempdir().unwrap();
        let t = UNIX_EPOCH + Duration::from_secs(1_709_251_198);
        let a = new_file_in(dir.path(), "cbrc-crane0", t).unwrap();
        assert_eq!(a, dir.path().join("cbrc-crane0-20240229-235958.mcap"));
        std::fs::write(&a, b"log of the session before").unwrap();
        let b = new_file_in(dir.path(), "cbrc-crane0", t).unwrap();
        assert_eq!(b, dir.path().join("cbrc-crane0-20240229-235958-2.mcap"));
        assert!(new_file_in(&dir.path().join("missing"), "x", t).unwrap_err().to_string().contains("not an existing"));
        assert!(new_file_in(dir.path(), "a/b", t).is_err());
        assert!(new_file_in(dir.path(), "", t).is_err());
    }
}
