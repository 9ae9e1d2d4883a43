//! The configuration reader and `cbrc services install` through the real binary: a TOML error
//! numbered on the line where it is; a configuration read up to a cap (16 MiB), an endless
//! one (`/dev/zero`) refused instead of read without limit, `/dev/stdin` still taken; every
//! installed unit, the recorder's too, given the same `--config`; a recorder unit of an earlier
//! install removed when the stack no longer records; `services install` takes its instance as
//! every command does.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The cap of the configuration reader (`cbrc_ipc::MAX_CONFIG_BYTES`).
const MAX_CONFIG_BYTES: usize = 16 * 1024 * 1024;

fn prototype() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/prototype.toml")).unwrap()
}

struct Run {
    code: i32,
    stdout: String,
    stderr: String,
}

/// Runs `bin args` with `stdin` (or nothing) on its standard input, its address space limited
/// to 2 GiB (a reader without a cap fails instead of filling the machine's memory) and killed
/// after 60 s (one that blocks fails instead of hanging the test).
fn run_with(bin: &Path, args: &[&str], stdin: Option<&[u8]>) -> Run {
    use std::os::unix::process::CommandExt;
    let mut cmd = Command::new(bin);
    cmd.args(args).stdin(if stdin.is_some() { Stdio::piped() } else { Stdio::null() });
    cmd.stdout(Stdio::piped()).stderr(Stdio::piped());
    // SAFETY: setrlimit is async-signal-safe and touches no memory of the parent.
    unsafe {
        cmd.pre_exec(|| {
            let limit = libc::rlimit { rlim_cur: 2 << 30, rlim_max: 2 << 30 };
            libc::setrlimit(libc::RLIMIT_AS, &limit);
            Ok(())
        });
    }
    let mut child = cmd.spawn().expect("run cbrc");
    if let (Some(text), Some(mut pipe)) = (stdin, child.stdin.take()) {
        pipe.write_all(text).unwrap();
    }
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("{} {args:?} did not finish within 60 s", bin.display());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    Run {
        code: out.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
    }
}

/// `cbrc design ik --axis x --x 0.1 --config <config>`.
fn ik_with(config: &str, stdin: Option<&[u8]>) -> Run {
    run_with(
        Path::new(env!("CARGO_BIN_EXE_cbrc")),
        &["design", "ik", "--axis", "x", "--x", "0.1", "--config", config],
        stdin,
    )
}

/// The one error line of a refused run, checked to be one line with exit code 2.
fn refused(r: &Run, what: &str) -> String {
    assert_eq!(r.code, 2, "{what}: exit code 2 expected: {}", r.stderr);
    let lines: Vec<&str> = r.stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{what}: one error line: {:?}", r.stderr);
    lines[0].to_string()
}

#[test]
fn toml_errors_name_the_line_they_are_on() {
    let dir = tempfile::tempdir().unwrap();
    let file = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    // A duplicate key on line 6.
    let dup_key = file("dup-key.toml", "[load]\nmass_kg = 0.55\n\n\n\nmass_kg = 0.6\n");
    let line = refused(&ik_with(&dup_key, None), "duplicate key");
    assert_eq!(line, format!("error: {dup_key}: line 6: duplicate key `mass_kg` in table `load`"));
    // An unknown key inserted as line 11 of the prototype.
    let mut lines: Vec<String> = prototype().lines().map(String::from).collect();
    lines.insert(10, "bogus_key = 1".to_string());
    let unknown = file("unknown.toml", &(lines.join("\n") + "\n"));
    let line = refused(&ik_with(&unknown, None), "unknown key");
    assert!(
        line.starts_with(&format!("error: {unknown}: line 11: load.bogus_key: unknown field `bogus_key`")),
        "{line}"
    );
    // A duplicate table on line 3.
    let dup_table = file("dup-table.toml", "[load]\nmass_kg = 0.55\n[load]\nmass_kg = 0.6\n");
    let line = refused(&ik_with(&dup_table, None), "duplicate table");
    assert_eq!(line, format!("error: {dup_table}: line 3: duplicate table `load`"));
    // A syntax error inside a line (numbered right before too) keeps its number, and says what
    // was expected.
    let syntax = file("syntax.toml", "[load]\nmass_kg = = 0.55\n");
    let line = refused(&ik_with(&syntax, None), "syntax error");
    assert!(line.starts_with(&format!("error: {syntax}: line 2: invalid string: expected")), "{line}");
    // A value of the wrong type, within its line: line 10 of the prototype, as before.
    let wrong = file("wrong.toml", &prototype().replace("mass_kg = 0.55", "mass_kg = \"heavy\""));
    let line = refused(&ik_with(&wrong, None), "wrong type");
    assert!(line.contains(&format!("{wrong}: line 10: ")), "{line}");
}

#[test]
fn a_bad_value_names_its_dotted_key() {
    let dir = tempfile::tempdir().unwrap();
    let file = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    // An unknown variant on line 60, under [axes.x].
    let quarter = file("quarter.toml", &prototype().replacen("step_mode = \"half\"", "step_mode = \"quarter\"", 1));
    let line = refused(&ik_with(&quarter, None), "unknown step mode");
    assert_eq!(
        line,
        format!("error: {quarter}: line 60: axes.x.step_mode: unknown variant `quarter`, expected `full` or `half`")
    );
    // The same under [axes.y] (the second step_mode), and a wrong type in the second load cell.
    let text = prototype();
    let at = text.rfind("step_mode = \"half\"").unwrap();
    let y = file("y.toml", &format!("{}step_mode = 2{}", &text[..at], &text[at + "step_mode = \"half\"".len()..]));
    let line = refused(&ik_with(&y, None), "a number for a step mode");
    assert!(line.contains(": axes.y.step_mode: wanted string or table"), "{line}");
    let at = text.rfind("rate_sps = 80").unwrap();
    let cell = file("cell.toml", &format!("{}rate_sps = \"80\"{}", &text[..at], &text[at + "rate_sps = 80".len()..]));
    let line = refused(&ik_with(&cell, None), "a string for a rate");
    assert!(line.contains(": load_cells[1].rate_sps: invalid type: string \"80\""), "{line}");
    // An unknown field names its table too.
    let colour = file("colour.toml", &prototype().replacen("step_mode = \"half\"", "colour = \"red\"", 1));
    let line = refused(&ik_with(&colour, None), "unknown field");
    assert!(line.contains("line 60: axes.x.colour: unknown field `colour`, expected one of"), "{line}");
}

#[test]
fn a_configuration_is_read_up_to_16_mib() {
    // Endless inputs are refused, naming the file and the cap, without reading them to the end.
    for endless in ["/dev/zero", "/dev/full"] {
        if !Path::new(endless).exists() {
            continue;
        }
        let line = refused(&ik_with(endless, None), endless);
        assert_eq!(line, format!("error: config {endless} is larger than 16 MiB, the most a configuration may be"));
    }
    let dir = tempfile::tempdir().unwrap();
    // The prototype padded with a comment to the cap exactly: taken.
    let base = prototype();
    let mut text = base.clone();
    text.push('#');
    text.push_str(&"x".repeat(MAX_CONFIG_BYTES - base.len() - 2));
    text.push('\n');
    assert_eq!(text.len(), MAX_CONFIG_BYTES);
    let at_cap = dir.path().join("at-cap.toml");
    std::fs::write(&at_cap, &text).unwrap();
    let r = ik_with(at_cap.to_str().unwrap(), None);
    assert_eq!(r.code, 0, "a configuration of 16 MiB is taken: {}", r.stderr);
    assert!(r.stdout.contains("axis x"), "{}", r.stdout);
    // One byte more: refused.
    text.push('\n');
    let over = dir.path().join("over.toml");
    std::fs::write(&over, &text).unwrap();
    let over_s = over.display().to_string();
    let line = refused(&ik_with(&over_s, None), "over the cap");
    assert_eq!(line, format!("error: config {over_s} is larger than 16 MiB, the most a configuration may be"));
    // A pipe is still taken.
    let r = ik_with("/dev/stdin", Some(base.as_bytes()));
    assert_eq!(r.code, 0, "--config /dev/stdin: {}", r.stderr);
    assert!(r.stdout.contains("axis x"), "{}", r.stdout);
    // Not text: refused as input.
    let binary = dir.path().join("binary.toml");
    std::fs::write(&binary, [0xffu8, 0xfe]).unwrap();
    let line = refused(&ik_with(binary.to_str().unwrap(), None), "binary");
    assert!(line.contains("is not UTF-8 text"), "{line}");
    // The HAL and the MCU emulator read theirs the same way (they read /dev/zero to the end).
    let instance = format!("cfgcap-{}", std::process::id());
    for (bin, args) in [
        (env!("CARGO_BIN_EXE_cbrc-hal"), vec!["--instance", &instance, "--config", "/dev/zero"]),
        (env!("CARGO_BIN_EXE_cbrc-mcu-emu"), vec!["--config", "/dev/zero"]),
    ] {
        let line = refused(&run_with(Path::new(bin), &args, None), bin);
        assert!(
            line.ends_with("error: config /dev/zero is larger than 16 MiB, the most a configuration may be"),
            "{line}"
        );
    }
}

/// A `cbrc` of its own in `dir/bin` (a hard link, else a copy) with stand-ins for the process
/// binaries beside it: `services install` only checks that they exist and names them in the
/// units, so the test needs neither the recorder's package built nor systemd.
fn cbrc_in(dir: &Path) -> PathBuf {
    let bin = dir.join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let cbrc = bin.join("cbrc");
    if std::fs::hard_link(env!("CARGO_BIN_EXE_cbrc"), &cbrc).is_err() {
        std::fs::copy(env!("CARGO_BIN_EXE_cbrc"), &cbrc).unwrap();
    }
    for n in ["cbrc-hal", "cbrc-estimator", "cbrc-planner", "cbrc-recorder"] {
        std::fs::write(bin.join(n), b"").unwrap();
    }
    cbrc
}

fn exec_line(unit: &str) -> String {
    unit.lines().find_map(|l| l.strip_prefix("ExecStart=")).expect("an ExecStart line").to_string()
}

#[test]
fn every_unit_gets_the_config_and_a_stale_recorder_unit_is_removed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cbrc = cbrc_in(d);
    let units = d.join("units");
    let logs = d.join("recd");
    std::fs::create_dir_all(&logs).unwrap();
    let config = d.join("proto.toml");
    std::fs::write(&config, prototype()).unwrap();
    let (units_s, config_s) = (units.display().to_string(), config.display().to_string());
    let record = logs.join("x.mcap").display().to_string();
    let instance = "xf6";
    let install = |extra: &[&str]| {
        let mut args = vec!["services", "install", "--dir", &units_s, "--instance", instance, "--config", &config_s];
        args.extend(extra);
        run_with(&cbrc, &args, None)
    };
    let r = install(&["--record", &record]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let unit = |n: &str| std::fs::read_to_string(units.join(format!("{n}-{instance}.service")));
    let rec = exec_line(&unit("cbrc-recorder").unwrap());
    assert_eq!(
        rec,
        format!(
            "{} --instance xf6 --out-dir {} --prefix x --config {config_s}",
            d.join("bin/cbrc-recorder").display(),
            logs.display()
        )
    );
    for n in ["cbrc-hal", "cbrc-estimator", "cbrc-planner"] {
        let exec = exec_line(&unit(n).unwrap());
        assert!(exec.contains(&format!(" --instance xf6 --config {config_s}")), "{n}: {exec}");
    }
    assert!(std::fs::read_to_string(units.join("cbrc-xf6.target")).unwrap().contains("cbrc-recorder-xf6.service"));

    // Enabled (what `systemctl enable` links for WantedBy=cbrc-xf6.target), then installed
    // again without --record: the recorder unit and its link go, and the output says so.
    let wants = units.join("cbrc-xf6.target.wants");
    std::fs::create_dir_all(&wants).unwrap();
    std::os::unix::fs::symlink("../cbrc-recorder-xf6.service", wants.join("cbrc-recorder-xf6.service")).unwrap();
    let r = install(&[]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let stale = units.join("cbrc-recorder-xf6.service");
    assert!(!stale.exists(), "the recorder unit of the earlier install is left");
    assert!(std::fs::symlink_metadata(wants.join("cbrc-recorder-xf6.service")).is_err(), "its link is left");
    assert!(r.stdout.contains(&format!("removed {}", stale.display())), "{}", r.stdout);
    assert!(r.stdout.contains("no --record"), "{}", r.stdout);
    let target = std::fs::read_to_string(units.join("cbrc-xf6.target")).unwrap();
    assert!(!target.contains("recorder"), "{target}");
    let hal = unit("cbrc-hal").unwrap();
    assert!(!hal.contains("recorder"), "{hal}");
    assert!(exec_line(&hal).contains(&format!("--config {config_s}")), "{hal}");

    // Nothing to remove: nothing said.
    let r = install(&[]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(!r.stdout.contains("removed"), "{}", r.stdout);

    // A unit of that name that this command did not write is kept, and reported.
    std::fs::write(&stale, "[Service]\nExecStart=/usr/local/bin/my-recorder\n").unwrap();
    let r = install(&[]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(stale.exists());
    assert!(r.stdout.contains(&format!("kept {}", stale.display())), "{}", r.stdout);

    // Without --config no unit gets one.
    let r =
        run_with(&cbrc, &["services", "install", "--dir", &units_s, "--instance", "xf7", "--record", &record], None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rec = std::fs::read_to_string(units.join("cbrc-recorder-xf7.service")).unwrap();
    assert!(!rec.contains("--config"), "{rec}");
}

#[test]
fn a_config_path_a_unit_cannot_hold_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cbrc = cbrc_in(dir.path());
    let config = dir.path().join("my crane.toml");
    std::fs::write(&config, prototype()).unwrap();
    let units = dir.path().join("units");
    let r = run_with(
        &cbrc,
        &["services", "install", "--dir", units.to_str().unwrap(), "--config", config.to_str().unwrap()],
        None,
    );
    let line = refused(&r, "a space in --config");
    assert!(line.contains("character ' ' is not allowed in a unit's command line"), "{line}");
    assert!(!units.exists(), "nothing written");
}

/// `cbrc services install --dir units` with `CBRC_INSTANCE` set to `env` (or unset).
fn install_with_env(cbrc: &Path, units: &Path, env: Option<&str>, extra: &[&str]) -> std::process::Output {
    let mut cmd = Command::new(cbrc);
    cmd.args(["services", "install", "--dir", units.to_str().unwrap()]).args(extra);
    match env {
        Some(i) => cmd.env("CBRC_INSTANCE", i),
        None => cmd.env_remove("CBRC_INSTANCE"),
    };
    cmd.output().unwrap()
}

/// `cbrc services install` takes its instance as every other command does: `--instance`, else
/// `$CBRC_INSTANCE`, else `crane0` (README walk-through tester, 2026-12-24: it defaulted to
/// `crane0` whatever `CBRC_INSTANCE` said).
#[test]
fn services_install_follows_cbrc_instance_like_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let cbrc = cbrc_in(dir.path());
    let units = dir.path().join("units");
    let ok = |o: &std::process::Output| assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = install_with_env(&cbrc, &units, Some("crane9"), &[]);
    ok(&out);
    assert!(units.join("cbrc-crane9.target").exists(), "{}", String::from_utf8_lossy(&out.stdout));
    assert!(!units.join("cbrc-crane0.target").exists());
    let hal = std::fs::read_to_string(units.join("cbrc-hal-crane9.service")).unwrap();
    assert!(hal.contains(" --instance crane9"), "{hal}");
    // --instance wins over the environment; without either, crane0.
    ok(&install_with_env(&cbrc, &units, Some("crane9"), &["--instance", "crane5"]));
    assert!(units.join("cbrc-crane5.target").exists());
    ok(&install_with_env(&cbrc, &units, None, &[]));
    assert!(units.join("cbrc-crane0.target").exists());
    // A bad name from the environment is refused as one from --instance is (bad input, 2).
    let out = install_with_env(&cbrc, &units, Some("no/slash"), &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("\"no/slash\" is not allowed"), "{out:?}");
}

/// `cbrc up` with a configuration that is a valid crane but one a process of the stack cannot
/// run (three load cells: the estimator takes two) refuses at once, naming the process and the
/// field, and starts nothing (it started the processes and restarted the estimator forever).
#[test]
fn up_refuses_a_configuration_a_process_cannot_run() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("three-cells.toml");
    let text = format!("{}\n[[load_cells]]\ncable = \"hmcm2.cable1\"\nrate_sps = 80\naveraging = 1\n", prototype());
    std::fs::write(&cfg, text).unwrap();
    let instance = format!("cfgup{}", std::process::id());
    let cbrc = Path::new(env!("CARGO_BIN_EXE_cbrc"));
    let r = run_with(cbrc, &["up", "--instance", &instance, "--config", cfg.to_str().unwrap()], None);
    let line = refused(&r, "cbrc up with three load cells");
    assert!(line.contains("cbrc-estimator") && line.contains("cells"), "{line}");
    assert!(!r.stderr.contains("restarting"), "{}", r.stderr);
    // The design tools still take it (a valid crane).
    let ok = run_with(cbrc, &["design", "ik", "--axis", "x", "--x", "0.1", "--config", cfg.to_str().unwrap()], None);
    assert_eq!(ok.code, 0, "{}", ok.stderr);
}

/// `cbrc plan` says when the plant does not do what the plan promises: a 1.57 rad motor step
/// (x gear 0.01) leaves centimetres of swing after a swing-free plan; it printed the figure
/// with no word (tester). The prototype's plan gives no such warning.
#[test]
fn plan_warns_when_the_plant_swings_after_a_swing_free_plan() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("coarse-steps.toml");
    std::fs::write(&cfg, prototype().replacen("gear_ratio = 1.0", "gear_ratio = 0.01", 1)).unwrap();
    let cbrc = Path::new(env!("CARGO_BIN_EXE_cbrc"));
    let plan = |config: Option<&Path>| {
        let mut args = vec!["plan", "--from", "0,0", "--to", "0.1,0.1"];
        if let Some(c) = config {
            args.extend(["--config", c.to_str().unwrap()]);
        }
        run_with(cbrc, &args, None)
    };
    let r = plan(Some(&cfg));
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(r.stderr.contains("warning: on the plant, the load still swings"), "{}", r.stderr);
    let r = plan(None);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(!r.stderr.contains("still swings") && !r.stderr.contains("lost steps"), "{}", r.stderr);
}
