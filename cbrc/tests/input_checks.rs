//! Bad input through the real binaries: one clear error naming what was wrong and what is
//! allowed, and a non-zero exit — a `[planner]` table refused by every command that takes
//! `--config` with the same message, `services install --record` checked and its recorder unit
//! never replacing a log, `cbrc-hal`'s serial ports checked at start-up, `bench replay --keep`
//! never replacing a file, a wrong input path bad input (exit 2) for every command.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn run(bin: &str, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin).args(args).output().expect("run");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn cbrc(args: &[&str]) -> (i32, String, String) {
    run(env!("CARGO_BIN_EXE_cbrc"), args)
}

/// A fresh directory of this test, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(tag: &str) -> Scratch {
        let p = std::env::temp_dir().join(format!("cbrc-input-checks-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Scratch(p)
    }

    fn file(&self, name: &str, text: &str) -> String {
        let p = self.0.join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn prototype_with(extra: &str) -> String {
    let base = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/prototype.toml")).unwrap();
    assert!(!base.lines().any(|l| l.trim() == "[planner]"), "the prototype file has a [planner] table already");
    format!("{base}\n{extra}\n")
}

/// The error line of a failed run (its last non-empty stderr line).
fn error_line(err: &str) -> String {
    err.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or_default().to_string()
}

#[test]
fn a_bad_planner_table_is_refused_by_every_command_with_the_same_message() {
    let s = Scratch::new("planner");
    let bad_value = s.file("bad-value.toml", &prototype_with("[planner]\ngrid_steps = 5"));
    let bad_key = s.file("bad-key.toml", &prototype_with("[planner]\ngrid_stepz = 40"));
    let good = s.file("good.toml", &prototype_with("[planner]\ngrid_steps = 40"));
    // Commands that do not plan, and ones that do.
    let commands: Vec<Vec<&str>> = vec![
        vec!["design", "ik", "--x", "0"],
        vec!["design", "fk", "--alpha", "20"],
        vec!["sim", "--from", "0,0", "--to", "0.1,0"],
        vec!["eval", "estimator"],
        vec!["bench", "sim"],
        vec!["plan", "--from", "0,0", "--to", "0.1,0.1"],
        vec!["design", "taut"],
    ];
    for (file, want) in [
        (&bad_value, format!("{bad_value}: planner.grid_steps = 5 is out of range: allowed [10, 1000]")),
        (&bad_key, format!("{bad_key}: unknown key planner.grid_stepz: allowed grid_steps, search_grid_steps")),
    ] {
        for c in &commands {
            let mut args = c.clone();
            args.extend(["--config", file.as_str()]);
            let (code, _, err) = cbrc(&args);
            assert_ne!(code, 0, "cbrc {args:?} accepted {file}: {err}");
            let line = error_line(&err);
            assert!(line.contains(&want), "cbrc {args:?}: {line:?}, wanted {want:?}");
            assert!(line.matches("search_grid_steps").count() <= 1, "the keys listed once: {line}");
        }
    }
    // A good table is accepted (the check is not a refusal of every [planner] table).
    let (code, _, err) = cbrc(&["design", "ik", "--x", "0", "--config", &good]);
    assert_eq!(code, 0, "{err}");
}

/// A huge number given on the command line or in a configuration is shown short (at most ~10
/// significant digits, exponent form when huge), still naming the value and what is allowed.
#[test]
fn huge_numbers_are_shown_short_naming_value_and_range() {
    let s = Scratch::new("huge");
    let mass = s.file("mass.toml", &prototype_with("").replacen("mass_kg = 0.55", "mass_kg = 1e300", 1));
    let tol = s.file("tol.toml", &prototype_with("[planner]\ntime_tol_s = 1e300"));
    let steps = s.file("steps.toml", &prototype_with("[planner]\ngrid_steps = 1e300"));
    let cases: Vec<(Vec<&str>, String)> = vec![
        (
            vec!["design", "ik", "--x", "0", "--config", &mass],
            format!("{mass}: load.mass_kg = 1e300 is out of range: allowed (0, 1000] kg"),
        ),
        (
            vec!["design", "ik", "--x", "0", "--config", &tol],
            format!("{tol}: planner.time_tol_s = 1e300 is out of range: allowed [0.0001, 1]"),
        ),
        (
            vec!["design", "ik", "--x", "0", "--config", &steps],
            format!("{steps}: planner.grid_steps = 1e300 is not allowed: grid_steps is a whole number in [10, 1000]"),
        ),
        (
            vec!["sim", "--from", "1e300,0", "--to", "0,0"],
            "--from 1e300,0: x = 1e300 m is outside the simulator's span [-0.45, 0.45] m".into(),
        ),
        (
            vec!["sim", "--from", "0,0", "--to", "0.1,0", "--push", "load,1e300,1,0,0,0"],
            "--push load,1e300,1,0,0,0: starts at T = 1e300 s".into(),
        ),
        (
            vec!["sim", "--from", "0,0", "--to", "0.1,0", "--push", "load,1,1,2e300,0,0"],
            "force 2e300 N in \"load,1,1,2e300,0,0\": allowed [-10000, 10000] N".into(),
        ),
        (
            vec!["sim", "--from", "0,0", "--to", "0.1,0", "--observe-s", "1e300"],
            "--observe-s 1e300: allowed (0, 3600] s".into(),
        ),
        (
            vec!["sim", "--from", "0,0", "--to", "0.1,0", "--v-max", "1e300"],
            "--v-max 1e300: the naive move's largest drum speed".into(),
        ),
        (
            vec!["tune", "--param", "swing_max_rad=0.1:1e300"],
            "swing_max_rad must lie in (0, 0.6] (got 0.1:1e300)".into(),
        ),
    ];
    for (args, want) in &cases {
        let (code, _, err) = cbrc(args);
        let line = error_line(&err);
        assert_eq!(code, 2, "cbrc {args:?}: {err}");
        assert!(line.contains(want.as_str()), "cbrc {args:?}: {line:?} should contain {want:?}");
        // Short: under 200 characters with the scratch directory's path left out, except the
        // simulator's span, whose fixed words alone say more.
        let shown = line.replace(&s.0.display().to_string(), "DIR");
        let most = if args.contains(&"1e300,0") { 400 } else { 200 };
        assert!(shown.len() < most, "cbrc {args:?}: short: {line}");
        assert!(!line.contains("0000000000"), "cbrc {args:?}: no long digits: {line}");
    }
}

#[test]
fn services_install_records_to_a_new_file_per_start_and_checks_record() {
    let s = Scratch::new("services");
    let units = s.0.join("units");
    let units_s = units.display().to_string();
    let logs = s.0.join("logs");
    std::fs::create_dir_all(&logs).unwrap();
    let record = logs.join("crane.mcap").display().to_string();
    let instance = format!("svc{}", std::process::id());
    // The recorder binary is another package's: built with the workspace, not always with this one
    // (the unit text itself is also checked by the unit tests of `services`).
    let recorder = Path::new(env!("CARGO_BIN_EXE_cbrc")).with_file_name("cbrc-recorder");
    if !recorder.exists() {
        eprintln!("{} not built: the written unit is not checked here", recorder.display());
    }
    let (code, out, err) =
        cbrc(&["services", "install", "--dir", &units_s, "--instance", &instance, "--record", &record]);
    if recorder.exists() {
        assert_eq!(code, 0, "{err}");
        assert!(out.contains("wrote"), "{out}");
        let unit = std::fs::read_to_string(units.join(format!("cbrc-recorder-{instance}.service"))).unwrap();
        let exec = unit.lines().find(|l| l.starts_with("ExecStart=")).expect("an ExecStart line");
        assert!(exec.contains(&format!("--out-dir {} --prefix crane", logs.display())), "{exec}");
        assert!(!exec.contains("--overwrite") && !exec.contains("--out "), "a restart must not replace a log: {exec}");
        assert!(unit.contains("Restart=on-failure"), "{unit}");
    } else {
        assert!(code != 0 && err.contains("cannot find cbrc-recorder"), "{err}");
    }

    // Bad --record values: nothing is written.
    let missing_dir = s.0.join("nope/x.mcap").display().to_string();
    let a_dir = logs.display().to_string();
    for (record, want) in [
        ("rel/x.mcap", "must be an absolute path".to_string()),
        (missing_dir.as_str(), format!("the directory {} does not exist", s.0.join("nope").display())),
        (a_dir.as_str(), "is a directory".to_string()),
    ] {
        let dir = s.0.join("bad-units");
        let (code, _, err) = cbrc(&[
            "services",
            "install",
            "--dir",
            &dir.display().to_string(),
            "--instance",
            &instance,
            "--record",
            record,
        ]);
        assert_ne!(code, 0, "--record {record} accepted");
        assert!(err.contains(&format!("--record {record}")) && err.contains(&want), "--record {record}: {err}");
        assert!(!dir.exists(), "units written despite the bad --record {record}");
    }
}

#[test]
fn hal_serial_ports_and_rates_are_checked_at_start_up() {
    let hal = env!("CARGO_BIN_EXE_cbrc-hal");
    let s = Scratch::new("hal");
    let regular = s.file("not-a-tty", "");
    let id = std::process::id();
    let cases: Vec<(Vec<String>, String)> = vec![
        (vec!["--port".into(), "/nonexistent/tty".into()], "cannot open the MCU port /nonexistent/tty: ".into()),
        (vec!["--port".into(), regular.clone()], format!("cannot open the MCU port {regular}: it is a regular file")),
        (vec!["--port".into(), "/dev/null".into()], "cannot open the MCU port /dev/null: ".into()),
        (
            vec!["--port".into(), "/dev/null".into(), "--baud".into(), "0".into()],
            "--baud 0 is out of range: allowed 300 to 2000000".into(),
        ),
        (
            vec![
                "--port".into(),
                "/dev/null".into(),
                "--load-cell".into(),
                "/nonexistent/scale".into(),
                "--load-cell".into(),
                "/dev/null".into(),
            ],
            "cannot open the load-cell port /nonexistent/scale: ".into(),
        ),
    ];
    for (k, (args, want)) in cases.into_iter().enumerate() {
        let instance = format!("hwchk{id}n{k}");
        let mut cmd = Command::new(hal);
        cmd.args(["--backend", "serial", "--instance", &instance, "--rt-priority", "0"]).args(&args);
        let t0 = Instant::now();
        let out = cmd.output().expect("run cbrc-hal");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(t0.elapsed() < Duration::from_secs(10), "{args:?}: took {:?}", t0.elapsed());
        assert!(err.contains(&want), "{args:?}: {err}");
        assert!(!err.contains("SCHED_FIFO") && !err.contains("fault"), "{args:?}: validated first: {err}");
    }
    let (code, _, err) = run(hal, &["--start", "5,5", "--instance", &format!("hwchk{id}s"), "--rt-priority", "0"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("x = 5 m is out of range: allowed [-0.35, 0.35] m"), "{err}");
}

/// A reader that goes away (`cbrc ... | head`) ends the command quietly with status 0: no
/// panic message. Both a reader gone before the first line and one gone after a few bytes of
/// a large output (several MB: the pipe fills, and the next write fails).
#[test]
fn a_closed_stdout_ends_the_command_quietly() {
    use std::io::Read;
    use std::process::Stdio;
    let spawn = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_cbrc"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("run cbrc")
    };
    let finish = |mut child: std::process::Child| {
        let mut err = String::new();
        child.stderr.take().unwrap().read_to_string(&mut err).unwrap();
        (child.wait().unwrap().code(), err)
    };
    let mut before = spawn(&["design", "ik", "--x", "0.1"]);
    drop(before.stdout.take());
    let (code, err) = finish(before);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.is_empty(), "{err}");
    let mut after = spawn(&["design", "tension", "--points", "200000", "--json"]);
    let mut head = [0u8; 16];
    after.stdout.as_mut().unwrap().read_exact(&mut head).unwrap();
    assert!(head.starts_with(b"{"));
    drop(after.stdout.take());
    let (code, err) = finish(after);
    assert_eq!(code, Some(0), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    // An output file that is the closed pipe (tester: `log export -o /dev/stdout | head` said
    // "Broken pipe", exit 1): the same.
    let mut output =
        spawn(&["plan", "--from", "0,0", "--to", "0.3,0.3", "--dt", "0.0001", "--trajectory-out", "/dev/stdout"]);
    output.stdout.as_mut().unwrap().read_exact(&mut head).unwrap();
    drop(output.stdout.take());
    let (code, err) = finish(output);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.is_empty(), "{err}");
}

/// An input path that does not exist, is a directory or cannot be read for lack of permission
/// is bad input (exit 2) for every command, naming the path; the log readers said exit 1 (a
/// failure of the machine), the configuration and moves readers 2.
#[test]
fn a_wrong_input_path_is_bad_input_for_every_command() {
    let s = Scratch::new("wrong-paths");
    let missing = s.0.join("missing.mcap").display().to_string();
    let recovered = s.0.join("recovered.mcap").display().to_string();
    let dir = s.0.display().to_string();
    let cases: Vec<Vec<&str>> = vec![
        vec!["log", "info", &missing],
        vec!["log", "info", &dir],
        vec!["log", "export", &missing, "--topic", "hal/steps", "-o", "/dev/null"],
        vec!["log", "recover", &missing, "-o", &recovered],
        vec!["replay", &missing],
        vec!["sim", &missing],
        vec!["plan", "--from", "0,0", "--to", "0.1,0.1", "--config", &missing],
    ];
    for args in cases {
        let (code, _, err) = cbrc(&args);
        assert_eq!(code, 2, "cbrc {args:?}: {err}");
        let line = error_line(&err);
        assert!(line.contains(&*s.0.display().to_string()), "cbrc {args:?}: names the path: {line}");
    }
}

/// Tester's finding (2026-12-24): `cbrc sim /dev/zero` read without end and was killed by the
/// kernel at 24 GB; `tune --moves /dev/zero` likewise. Trajectories and moves files are read up
/// to a cap now, and refused as bad input beyond it.
#[test]
fn endless_trajectory_and_moves_files_are_refused() {
    if !Path::new("/dev/zero").exists() {
        return;
    }
    for (args, line) in [
        (vec!["sim", "/dev/zero"], "error: trajectory /dev/zero is larger than 256 MiB, the most a trajectory may be"),
        (
            vec!["tune", "--moves", "/dev/zero", "--budget", "1"],
            "error: moves file /dev/zero is larger than 16 MiB, the most a moves file may be",
        ),
    ] {
        let (code, _, err) = cbrc(&args);
        assert_eq!(code, 2, "cbrc {args:?}: {err}");
        assert_eq!(error_line(&err), line, "cbrc {args:?}");
    }
}

/// Live tester's finding (2026-12-24): `cbrc up --record EXISTING` passed on the recorder's
/// message, which names options `cbrc up` does not have (`--out`, `--overwrite`).
#[test]
fn up_checks_its_record_file_in_its_own_words() {
    let s = Scratch::new("up-record");
    let existing = s.file("old.mcap", "a log\n");
    let instance = format!("uprec{}", std::process::id());
    for (record, want) in [
        (existing.clone(), format!("--record {existing} exists: give a new file name (a log is never replaced)")),
        ("/nonexistent-cbrc/x.mcap".to_string(), "the directory /nonexistent-cbrc does not exist".to_string()),
    ] {
        let (code, _, err) = cbrc(&["up", "--instance", &instance, "--record", &record]);
        assert_eq!(code, 2, "--record {record}: {err}");
        let line = error_line(&err);
        assert!(line.contains(&want) && !line.contains("--out") && !line.contains("--overwrite"), "{line}");
    }
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "a log\n");
}

/// Live tester's finding (2026-12-24): `cbrc move --y -inf` was read as a flag (`unexpected
/// argument '-i'`); it is a value, refused for not being finite.
#[test]
fn move_takes_negative_non_numbers_as_values() {
    let (code, _, err) = cbrc(&["move", "--x", "0", "--y", "-inf", "--instance", "nostackhere"]);
    assert_eq!(code, 2, "{err}");
    assert!(error_line(&err).contains("must be finite"), "{err}");
    let (code, _, err) = cbrc(&["move", "--x", "-0.1", "--y", "-0.2", "--instance", "nostackhere"]);
    assert_eq!(code, 2, "{err}");
    assert!(error_line(&err).contains("no stack is running for instance nostackhere"), "{err}");
}
