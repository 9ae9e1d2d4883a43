//! `cbrc services install`: systemd unit files for a permanent install — one service per
//! process and a target that groups them, in the order and with the dependencies of the
//! supervisor (`cbrc up`): the recorder first, the HAL, then the estimator and the planner;
//! systemd restarts a process that dies. systemd stops in the reverse order: the planner
//! and the estimator first — a HAL that loses the planner's heartbeat while moving brakes
//! within its limits — then the HAL (which brings the axes to rest on SIGTERM), the
//! recorder last.
//!
//! The recorder unit records to a new file at every start (`cbrc-recorder --out-dir`, named
//! after `--record` with the start time appended): a restart after a crash never replaces the
//! log of the session that crashed. Every unit, the recorder's too, gets the same `--config`,
//! so the log embeds the configuration the stack runs with.
//!
//! An install without `--record` removes the recorder unit of the same instance that an
//! earlier install with `--record` wrote into the directory (and its `.target.wants` link),
//! and says so: the new target no longer wants it, and a unit file left behind would still be
//! started by hand or by an old enablement. A unit of that name that `cbrc services install`
//! did not write is left alone and reported.

use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};

/// Arguments of `cbrc services install`.
#[derive(Debug, Args)]
pub struct InstallArgs {
    /// Install as user units (~/.config/systemd/user) instead of system units (/etc/systemd/system).
    #[arg(long)]
    user: bool,
    /// Write the unit files into this directory instead.
    #[arg(long, value_name = "DIR")]
    dir: Option<PathBuf>,
    /// Instance name of the installed stack; default $CBRC_INSTANCE or crane0.
    #[arg(long)]
    instance: Option<String>,
    /// Crane configuration the processes read (an absolute path; default: the embedded prototype).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Record every topic (adds the recorder unit): an absolute path in an existing directory;
    /// every start of the recorder writes a new file named after it, `/dir/NAME.mcap` giving
    /// `/dir/NAME-YYYYmmdd-HHMMSS.mcap` (UTC), so a restart never replaces a log.
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// The HAL's backend: sim (the simulated crane) or serial (the crane's MCU on --port, the
    /// OpenScale boards on --load-cell).
    #[arg(long, default_value = "sim")]
    backend: String,
    #[command(flatten)]
    serial: crate::stack::SerialArgs,
}

/// One unit: description, command line, units it needs to start after, and lines of its own
/// `[Service]` section before `ExecStart=` (`pre`) and after it (`post`).
fn unit(description: &str, exec: &str, after: &[&str], target: &str, pre: &str, post: &str) -> String {
    let after: Vec<String> = after.iter().map(|a| format!("{a}.service")).collect();
    let after_line = if after.is_empty() {
        String::new()
    } else {
        format!("After={}\nWants={}\n", after.join(" "), after.join(" "))
    };
    format!(
        "{WRITTEN_BY}\n[Unit]\nDescription={description}\nPartOf={target}.target\n{after_line}\n[Service]\n{pre}ExecStart={exec}\n{post}Restart=on-failure\nRestartSec=1\nKillSignal=SIGTERM\nTimeoutStopSec=20\n\n[Install]\nWantedBy={target}.target\n",
    )
}

/// The environment variable of the HAL unit's `ExecStart=` that holds `--restarted` after a HAL
/// that failed (empty at a fresh start).
pub const HAL_RESTART_VAR: &str = "CBRC_HAL_RESTART";

/// The HAL unit's restart marker, `%t/cbrc-<instance>.hal-restart` (`%t`: /run for system
/// units, $XDG_RUNTIME_DIR for user units; cleared at boot).
fn hal_restart_marker(instance: &str) -> String {
    format!("%t/cbrc-{instance}.hal-restart")
}

/// The HAL unit's `[Service]` lines before and after its `ExecStart=`, so that a HAL systemd
/// starts again after a failure (`Restart=on-failure`, or a start after it failed) comes up as
/// the supervisor's restarted HAL does, in fault `POSITION_UNVERIFIED` until a reset, rather than
/// assume a fresh start. `ExecStopPost=` (which systemd runs after every end of the process,
/// with `$SERVICE_RESULT`) writes `CBRC_HAL_RESTART=--restarted` into the marker unless the HAL
/// ended cleanly (`success`: stopped with SIGTERM, it brought the axes to rest), when it removes
/// it; `EnvironmentFile=` reads it before each start (systemd reads it after the previous
/// process's end), and `$CBRC_HAL_RESTART` (empty by default) gives the HAL the argument.
/// Without the supervisor no one reads the last step counts the dead HAL published
/// (`--last-steps`): the restarted HAL assumes `--start`, says so, and its `cbrc reset` reply too.
fn hal_restart_lines(instance: &str) -> (String, String) {
    let marker = hal_restart_marker(instance);
    let pre = format!("Environment={HAL_RESTART_VAR}=\nEnvironmentFile=-{marker}\n");
    let post = format!(
        "ExecStopPost=/bin/sh -c 'if [ \"$$SERVICE_RESULT\" = success ]; then rm -f {marker}; else echo \
         {HAL_RESTART_VAR}=--restarted > {marker}; fi'\n"
    );
    (pre, post)
}

/// The unit files (file name, text) of a stack; `hal_backend`: the HAL's `--backend` and its
/// options (`--backend sim`, or `--backend serial --port ...`).
pub fn units(
    bin_dir: &Path,
    instance: &str,
    config: Option<&Path>,
    record: Option<&Path>,
    hal_backend: &[String],
) -> Vec<(String, String)> {
    let target = format!("cbrc-{instance}");
    let config_arg = config.map_or(String::new(), |c| format!(" --config {}", c.display()));
    let common = format!(" --instance {instance}{config_arg}");
    let bin = |n: &str| bin_dir.join(n).display().to_string();
    let mut out = Vec::new();
    let mut hal_after: Vec<String> = Vec::new();
    if let Some(r) = record {
        let name = recorder_unit_name(instance);
        let (dir, prefix) = record_series(r);
        let exec = format!(
            "{} --instance {instance} --out-dir {} --prefix {prefix}{config_arg}",
            bin("cbrc-recorder"),
            dir.display()
        );
        let d = "cbrc recorder (MCAP log of every topic)";
        out.push((format!("{name}.service"), unit(d, &exec, &[], &target, "", "")));
        hal_after.push(name);
    }
    let hal = format!("cbrc-hal-{instance}");
    let refs: Vec<&str> = hal_after.iter().map(String::as_str).collect();
    let (pre, post) = hal_restart_lines(instance);
    out.push((
        format!("{hal}.service"),
        unit(
            "cbrc HAL (control loop, safety, backend)",
            &format!("{}{common} {} ${HAL_RESTART_VAR}", bin("cbrc-hal"), hal_backend.join(" ")),
            &refs,
            &target,
            &pre,
            &post,
        ),
    ));
    for (n, d) in [("cbrc-estimator", "cbrc estimator"), ("cbrc-planner", "cbrc planner")] {
        let name = format!("{n}-{instance}");
        let exec = format!("{}{common}", bin(n));
        out.push((format!("{name}.service"), unit(d, &exec, &[hal.as_str()], &target, "", "")));
    }
    let wants: Vec<String> = out.iter().map(|(f, _)| f.clone()).collect();
    out.push((
        format!("{target}.target"),
        format!("{WRITTEN_BY}\n[Unit]\nDescription=cbrc crane control stack, instance {instance}\nWants={}\n\n[Install]\nWantedBy=multi-user.target\n", wants.join(" ")),
    ));
    out
}

/// The recorder's unit of an instance, without `.service`.
fn recorder_unit_name(instance: &str) -> String {
    format!("cbrc-recorder-{instance}")
}

/// The first line of every unit file this command writes.
const WRITTEN_BY: &str = "# Written by `cbrc services install`.";

/// The directory and the file-name start of the recorder's files for `--record FILE`:
/// FILE's directory, and its name without a trailing `.mcap`.
fn record_series(record: &Path) -> (PathBuf, String) {
    let dir = record.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("/"));
    let name = record.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let prefix = name.strip_suffix(".mcap").unwrap_or(&name).to_string();
    (dir, prefix)
}

/// Checks that the path given to `option` is made of characters a unit's command line keeps as
/// they are (no spaces, quotes, `%` specifiers, `$` variables, ...).
fn check_unit_path(option: &str, p: &Path) -> Result<()> {
    check_unit_chars(option, p, "/._-+@")
}

/// [`check_unit_path`] with `allowed` punctuation (a serial port's `/dev/serial/by-path/` name
/// has `:` too).
fn check_unit_chars(option: &str, p: &Path, allowed: &str) -> Result<()> {
    let shown = p.display();
    let text = p.to_str().with_context(|| format!("{option} {shown}: the path is not valid UTF-8"))?;
    if let Some(c) = text.chars().find(|c| !(c.is_alphanumeric() || allowed.contains(*c))) {
        let shown_allowed: Vec<String> = allowed.chars().map(String::from).collect();
        bail!(
            "{option} {shown}: character {c:?} is not allowed in a unit's command line: allowed letters, digits and {}",
            shown_allowed.join(" ")
        );
    }
    Ok(())
}

/// The HAL's `--backend` arguments of the units: `--backend sim`, or `--backend serial` with its
/// options (checked as `cbrc up` checks them, but the ports need not be there yet; each an
/// absolute path a unit's command line keeps as it is).
fn hal_backend_args(a: &InstallArgs) -> Result<Vec<String>> {
    match a.backend.as_str() {
        "sim" | "serial" => {}
        b => bail!("--backend {b:?} is not available for the units: allowed sim or serial"),
    }
    let cells = crate::design::load_config(a.config.as_deref())?.load_cells.len();
    a.serial.check(&a.backend, cells, false)?;
    if a.backend == "sim" {
        return Ok(vec!["--backend".into(), "sim".into()]);
    }
    for (option, p) in
        a.serial.port.iter().map(|p| ("--port", p)).chain(a.serial.load_cells.iter().map(|p| ("--load-cell", p)))
    {
        if !p.is_absolute() {
            bail!("{option} {} must be an absolute path (e.g. /dev/ttyACM0)", p.display());
        }
        check_unit_chars(option, p, "/._-+@:")?;
    }
    Ok(a.serial.hal_args())
}

/// Checks `--record`: absolute, a file name (not an existing directory) made of characters a
/// unit's command line keeps as they are, in an existing directory.
fn check_record(r: &Path) -> Result<()> {
    let shown = r.display();
    if !r.is_absolute() {
        bail!("--record {shown} must be an absolute path (systemd starts the recorder elsewhere)");
    }
    if r.is_dir() {
        bail!("--record {shown} is a directory: give a file name in it, e.g. {}", r.join("crane.mcap").display());
    }
    let text = r.to_str().with_context(|| format!("--record {shown}: the path is not valid UTF-8"))?;
    let (dir, prefix) = record_series(r);
    if prefix.is_empty() || text.ends_with('/') {
        bail!("--record {shown}: the file name is missing: give /dir/NAME.mcap");
    }
    check_unit_path("--record", r)?;
    match std::fs::metadata(&dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => bail!("--record {shown}: {} is not a directory", dir.display()),
        Err(e) => bail!("--record {shown}: the directory {} does not exist or cannot be read: {e}", dir.display()),
    }
}

/// Writes the unit files and says how to start them.
pub fn install(a: &InstallArgs) -> Result<()> {
    // Resolved as every other command resolves it.
    let instance = cbrc_ipc::instance(a.instance.as_deref())?;
    if let Some(c) = &a.config {
        if !c.is_absolute() {
            bail!("--config {} must be an absolute path (systemd starts the processes elsewhere)", c.display());
        }
        check_unit_path("--config", c)?;
        crate::design::load_config(Some(c))?;
    }
    if let Some(r) = &a.record {
        check_record(r)?;
    }
    let hal_backend = hal_backend_args(a)?;
    let dir = match (&a.dir, a.user) {
        (Some(d), _) => d.clone(),
        (None, true) => {
            let home = std::env::var_os("HOME").context("HOME is not set: use --dir")?;
            PathBuf::from(home).join(".config/systemd/user")
        }
        (None, false) => PathBuf::from("/etc/systemd/system"),
    };
    let exe = std::env::current_exe().context("cannot locate the cbrc executable")?;
    let bin_dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    for n in ["cbrc-hal", "cbrc-estimator", "cbrc-planner"] {
        crate::stack::sibling_binary(n)?;
    }
    if a.record.is_some() {
        crate::stack::sibling_binary("cbrc-recorder")?;
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let files = units(&bin_dir, &instance, a.config.as_deref(), a.record.as_deref(), &hal_backend);
    for (name, text) in &files {
        let p = dir.join(name);
        std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))?;
        println!("wrote {}", p.display());
    }
    if a.record.is_none() {
        remove_stale_recorder(&dir, &instance, a.user)?;
    }
    let user = if a.user { " --user" } else { "" };
    println!("start with: systemctl{user} daemon-reload && systemctl{user} enable --now cbrc-{instance}.target");
    Ok(())
}

/// Without `--record`: removes the recorder unit of `instance` that an earlier install with
/// `--record` wrote into `dir`, and its link in `cbrc-<instance>.target.wants` (where `systemctl
/// enable` put it), saying so. A file of that name not written by this command is reported and
/// kept.
fn remove_stale_recorder(dir: &Path, instance: &str, user: bool) -> Result<()> {
    let name = format!("{}.service", recorder_unit_name(instance));
    let p = dir.join(&name);
    let text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", p.display())),
    };
    if !text.starts_with(WRITTEN_BY) {
        println!(
            "kept {}: not written by `cbrc services install`, and this install records nothing (no --record)",
            p.display()
        );
        return Ok(());
    }
    std::fs::remove_file(&p).with_context(|| format!("cannot remove {}", p.display()))?;
    println!("removed {} of an earlier install: this install records nothing (no --record)", p.display());
    let link = dir.join(format!("cbrc-{instance}.target.wants")).join(&name);
    if std::fs::symlink_metadata(&link).is_ok_and(|m| m.file_type().is_symlink()) {
        std::fs::remove_file(&link).with_context(|| format!("cannot remove {}", link.display()))?;
        println!("removed {}", link.display());
    }
    let user = if user { " --user" } else { "" };
    println!("a recorder still running keeps running until: systemctl{user} stop {name}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_unit_per_process_and_a_target() {
        let sim = ["--backend".to_string(), "sim".to_string()];
        let u = units(
            Path::new("/opt/cbrc"),
            "crane7",
            Some(Path::new("/etc/cbrc/crane.toml")),
            Some(Path::new("/var/log/c.mcap")),
            &sim,
        );
        let names: Vec<&str> = u.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "cbrc-recorder-crane7.service",
                "cbrc-hal-crane7.service",
                "cbrc-estimator-crane7.service",
                "cbrc-planner-crane7.service",
                "cbrc-crane7.target"
            ]
        );
        let hal = &u[1].1;
        assert!(hal.contains(
            "ExecStart=/opt/cbrc/cbrc-hal --instance crane7 --config /etc/cbrc/crane.toml --backend sim $CBRC_HAL_RESTART\n"
        ));
        // A HAL systemd starts again after a failure is told it is a restart.
        assert!(hal.contains("Environment=CBRC_HAL_RESTART=\nEnvironmentFile=-%t/cbrc-crane7.hal-restart\n"), "{hal}");
        assert!(hal.contains("ExecStopPost=/bin/sh -c 'if [ \"$$SERVICE_RESULT\" = success ]; then rm -f"), "{hal}");
        assert!(!u[2].1.contains("ExecStopPost") && !u[2].1.contains("EnvironmentFile"), "only the HAL's unit");
        assert!(hal.contains("After=cbrc-recorder-crane7.service") && hal.contains("PartOf=cbrc-crane7.target"));
        assert!(u[2].1.contains("After=cbrc-hal-crane7.service") && u[2].1.contains("Restart=on-failure"));
        assert!(u[4].1.contains("Wants=cbrc-recorder-crane7.service cbrc-hal-crane7.service"));
        // A restart (Restart=on-failure) records to a new file: never --overwrite.
        let rec = &u[0].1;
        assert!(
            rec.contains(
                "ExecStart=/opt/cbrc/cbrc-recorder --instance crane7 --out-dir /var/log --prefix c --config /etc/cbrc/crane.toml\n"
            ),
            "{rec}"
        );
        assert!(!rec.contains("--overwrite") && !rec.contains("--out "), "{rec}");
    }

    #[test]
    fn the_record_path_is_checked() {
        let dir = std::env::temp_dir();
        let ok = dir.join("cbrc-services-test.mcap");
        check_record(&ok).unwrap();
        let e = |p: &Path| check_record(p).unwrap_err().to_string();
        assert!(e(Path::new("x.mcap")).contains("must be an absolute path"));
        assert!(e(&dir).contains("is a directory"), "{}", e(&dir));
        let missing = dir.join("cbrc-no-such-dir-7f3a/x.mcap");
        assert!(e(&missing).contains("does not exist"), "{}", e(&missing));
        assert!(e(Path::new("/tmp/a b.mcap")).contains("' ' is not allowed"));
        assert!(e(Path::new("/tmp/.mcap")).contains("file name is missing"));
        assert_eq!(record_series(Path::new("/var/log/crane.mcap")), (PathBuf::from("/var/log"), "crane".into()));
        assert_eq!(record_series(Path::new("/var/log/crane")), (PathBuf::from("/var/log"), "crane".into()));
    }
}
