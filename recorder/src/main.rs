//! `cbrc-recorder`: records every publish-subscribe topic of a cbrc instance into an MCAP file
//! until SIGINT or SIGTERM, then finishes the file and prints one summary line to stderr.
//!
//! A stop signal from a live parent (the supervisor, which stops the HAL first and the recorder
//! last, or a shell) finishes the file at once. A stop signal when the parent that started the
//! recorder is gone ([`Parent`]: a killed `cbrc up`, whose children all got SIGTERM at once
//! through `PR_SET_PDEATHSIG`) keeps recording until the HAL has exited (no `hal/*` topic has a
//! publisher) or [`ORPHAN_GRACE`] has passed, so the log holds the HAL's braking; a second
//! signal ends the recorder at once, as always.
//!
//! The output is `--out FILE` (refused if it exists, unless `--overwrite`), or with
//! `--out-dir DIR` a new file per start, `DIR/<prefix>-YYYYmmdd-HHMMSS.mcap` (UTC; `-2`, `-3`,
//! ... appended when that name is taken), never replacing one: a service that restarts the
//! recorder keeps the log of the session before.
//!
//! `--ready-file` is removed at start (one a killed recorder left is stale), created once every
//! topic is subscribed, and removed when the recording ends.
//!
//! Every argument is checked before anything is subscribed or created, the `--config` file
//! too (readable, a regular file of at most [`MAX_CONFIG_BYTES`], UTF-8 text: it is embedded
//! in the log as it is, read when the recording starts). Errors leave through one place
//! ([`main`]), as `cbrc`'s do: one line `error: ...` (the error chain joined with ": ") on
//! stderr, exit code 2 for bad arguments or input, 1 for failures of the machine (I/O,
//! iceoryx2, a service another process created differently).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Result};
use clap::Parser;

use cbrc_recorder::recorder::{run, RecordError, RecorderConfig, StopRequest};
use cbrc_recorder::signal::{install_stop_handler, stop_requested, Parent};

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

/// The largest `--config` file, in bytes: 16 MiB, the cap of `cbrc`'s configuration reader.
const MAX_CONFIG_BYTES: u64 = 16 * 1024 * 1024;

/// How long a stop signal waits to tell whether the supervisor is dying: its threads end one
/// after the other when it is killed, the first one's end already sends the parent-death SIGTERM,
/// and `getppid()` changes only after the last (seen with strace: two SIGTERMs from the dead
/// supervisor's pid, the recorder reparented after the second).
/// An orderly stop by a live supervisor ends this much later.
const PARENT_DEATH_SETTLE: Duration = Duration::from_millis(100);

/// The longest a recorder whose supervisor is gone records on after its stop signal, waiting for
/// the HAL to exit: 10 s. The HAL brakes the axes to rest within the jerk and acceleration
/// limits on SIGTERM, a few seconds at most from full speed, then exits; the grace period is
/// over twice that, and bounded so that a HAL that cannot exit (stopped, hung) does not keep the
/// recorder, and its unfinished file, for ever.
const ORPHAN_GRACE: Duration = Duration::from_secs(10);

/// A failure of the machine rather than of the input (exit code 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct SystemError(String);

/// 1 for failures of the machine (I/O, iceoryx2, the writer), 2 for bad arguments or input.
fn exit_code_of(err: &anyhow::Error) -> u8 {
    let system = err.chain().any(|e| {
        e.is::<std::io::Error>()
            || e.is::<SystemError>()
            || e.downcast_ref::<RecordError>().is_some_and(|r| !matches!(r, RecordError::Config(_)))
    });
    if system {
        1
    } else {
        2
    }
}

fn main() -> ExitCode {
    // First: the parent to compare with when a stop comes (see `Parent`).
    let parent = Parent::at_start();
    let args = match Args::try_parse() {
        Ok(a) => a,
        Err(e) if matches!(e.kind(), clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion) => {
            e.exit()
        }
        Err(e) => {
            // One line: clap's first lines name the argument and the value; the rest is a hint.
            let text = e.render().to_string();
            let first: Vec<&str> = text.lines().map(str::trim).take_while(|l| !l.is_empty()).collect();
            eprintln!("{} (see --help)", first.join(" "));
            return ExitCode::from(2);
        }
    };
    match record(args, parent) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let msg = err.chain().map(|e| e.to_string()).collect::<Vec<_>>().join(": ");
            eprintln!("error: {}", msg.replace('\n', " "));
            ExitCode::from(exit_code_of(&err))
        }
    }
}

/// Checks `--config`: a readable regular file of at most [`MAX_CONFIG_BYTES`] holding UTF-8
/// text. Not a pipe or a device: the recorder reads it when the recording starts, after the
/// checks, and a stream would be read without end (`/dev/zero`) or be gone by then.
fn check_config(p: &Path) -> Result<()> {
    let shown = p.display();
    let meta = std::fs::metadata(p).map_err(|e| anyhow::anyhow!("--config {shown}: cannot read it: {e}"))?;
    if meta.is_dir() {
        bail!("--config {shown} is a directory: give the crane configuration file (TOML) the stack runs with");
    }
    if !meta.is_file() {
        bail!("--config {shown} is not a regular file (a pipe or a device): give the crane configuration file (TOML) the stack runs with");
    }
    if meta.len() > MAX_CONFIG_BYTES {
        bail!("--config {shown} is larger than {} MiB, the most a configuration may be", MAX_CONFIG_BYTES >> 20);
    }
    let bytes = std::fs::read(p).map_err(|e| anyhow::anyhow!("--config {shown}: cannot read it: {e}"))?;
    if let Err(e) = std::str::from_utf8(&bytes) {
        bail!("--config {shown} is not UTF-8 text (byte {}): a configuration is a TOML file", e.valid_up_to());
    }
    Ok(())
}

/// Checks `--out FILE`: refused if it exists (unless `--overwrite`; never a directory), and its
/// directory must exist.
fn check_out(f: &Path, overwrite: bool) -> Result<()> {
    let shown = f.display();
    match std::fs::symlink_metadata(f) {
        Ok(m) if m.is_dir() => bail!("--out {shown} is a directory: give a file name, or use --out-dir"),
        Ok(_) if !overwrite => bail!("--out {shown} exists: give a new file name, or --overwrite to replace it"),
        _ => {}
    }
    let dir = match f.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => bail!("--out {shown}: {} is not a directory", dir.display()),
        Err(e) => bail!("--out {shown}: the directory {} cannot be used: {e}", dir.display()),
    }
}

/// Checks `--ready-file FILE`: its directory must exist (the supervisor waits for the file).
fn check_ready_file(f: &Path) -> Result<()> {
    let dir = match f.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if std::fs::metadata(f).is_ok_and(|m| m.is_dir()) {
        bail!("--ready-file {} is a directory: give a file name", f.display());
    }
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(()),
        _ => bail!("--ready-file {}: the directory {} does not exist", f.display(), dir.display()),
    }
}

/// Removes a stale `--ready-file` (none there is fine).
fn remove_ready_file(f: &Path) -> Result<()> {
    match std::fs::remove_file(f) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(SystemError(format!("--ready-file {}: cannot remove the stale one: {e}", f.display())).into()),
    }
}

/// Checks every argument, then records until SIGINT or SIGTERM (with the parent `parent` gone:
/// until the HAL has exited too, at most [`ORPHAN_GRACE`] longer).
fn record(args: Args, parent: Parent) -> Result<()> {
    if args.flush_ms == 0 || args.flush_ms > 60_000 {
        bail!("--flush-ms must be 1 to 60000, got {}", args.flush_ms);
    }
    if args.poll_us < 50 || args.poll_us > 100_000 {
        bail!("--poll-us must be 50 to 100000, got {}", args.poll_us);
    }
    let instance = match args.instance {
        Some(i) => i,
        None => std::env::var("CBRC_INSTANCE").unwrap_or_else(|_| cbrc_shm_schema::DEFAULT_INSTANCE.to_string()),
    };
    cbrc_shm_schema::check_instance(&instance)?;
    if let Some(c) = &args.config {
        check_config(c)?;
    }
    if let Some(f) = &args.ready_file {
        check_ready_file(f)?;
    }
    let out = match (&args.out, &args.out_dir) {
        (Some(f), _) => {
            check_out(f, args.overwrite)?;
            f.clone()
        }
        (None, Some(dir)) => {
            let prefix = args.prefix.clone().unwrap_or_else(|| format!("cbrc-{instance}"));
            new_file_in(dir, &prefix, std::time::SystemTime::now())?
        }
        (None, None) => bail!("give --out FILE.mcap or --out-dir DIR"),
    };
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    install_stop_handler(&parent).map_err(|e| SystemError(format!("installing the SIGINT/SIGTERM handler: {e}")))?;
    let mut config = RecorderConfig::new(instance, out);
    config.flush_every = Duration::from_millis(args.flush_ms);
    config.poll_every = Duration::from_micros(args.poll_us);
    config.overwrite = args.overwrite && args.out.is_some();
    config.crane_config = args.config;
    let out = config.out.clone();
    let instance = config.instance.clone();
    let ready_file = args.ready_file.clone();
    // A ready file from before this start (a recorder that was killed) would say this one is
    // subscribed before it is: removed first, created once every subscriber exists, removed
    // again when the recording ends.
    if let Some(f) = &ready_file {
        remove_ready_file(f)?;
    }
    let announced = std::cell::Cell::new(false);
    let first_stop: std::cell::Cell<Option<std::time::Instant>> = std::cell::Cell::new(None);
    let stop = || {
        if !stop_requested() {
            return StopRequest::Run;
        }
        let since = first_stop.get().unwrap_or_else(std::time::Instant::now);
        first_stop.set(Some(since));
        match parent.gone() {
            // A killed supervisor's threads end one after the other, and the recorder is
            // reparented (getppid changes) only after the last: give it that moment.
            None if since.elapsed() < PARENT_DEATH_SETTLE => StopRequest::Run,
            None => StopRequest::Now,
            Some(now) => {
                if !announced.replace(true) {
                    eprintln!(
                        "cbrc-recorder: stop signal with the supervisor gone (parent pid {} is now {now}): \
                         recording until the HAL exits, at most {} s",
                        parent.pid_at_start(),
                        ORPHAN_GRACE.as_secs()
                    );
                }
                StopRequest::WhenHalGone { grace: ORPHAN_GRACE }
            }
        }
    };
    let result = run(&config, &stop, &mut || {
        eprintln!("cbrc-recorder: recording cbrc/{instance}/* to {}", out.display());
        if let Some(f) = &ready_file {
            if let Err(e) = std::fs::write(f, b"") {
                eprintln!("cbrc-recorder: cannot create the ready file {}: {e}", f.display());
            }
        }
    });
    if let Some(f) = &ready_file {
        let _ = std::fs::remove_file(f);
    }
    let stats = result.map_err(|e| {
        // A configuration that went away after the checks is named as such, not as the log.
        let about_config = matches!(&e, RecordError::Io { path, .. } if Some(path) == config.crane_config.as_ref());
        let what = if about_config {
            "--config".to_string()
        } else {
            format!("cannot record instance {} to {}", config.instance, config.out.display())
        };
        anyhow::Error::new(e).context(what)
    })?;
    if let Some(w) = &stats.hal_wait {
        if w.hal_exited {
            eprintln!("cbrc-recorder: the HAL exited {:.2} s after the stop signal", w.waited.as_secs_f64());
        } else {
            eprintln!(
                "cbrc-recorder: the HAL still had publishers {:.2} s after the stop signal; finishing the file anyway",
                w.waited.as_secs_f64()
            );
        }
    }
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
