//! End-to-end tests of stacks `cbrc up` did not start: the processes run as the units of `cbrc
//! services install` run them (their `ExecStart=` lines, started here by hand, without systemd),
//! and `cbrc status`, `estop`, `reset`, `move`, `param` work on them without the supervisor's
//! state file; `down` says how to stop them; `cbrc up` refuses to start beside them. The HAL
//! unit's restart marker is exercised by running its `ExecStopPost=` line as systemd would (with
//! `$SERVICE_RESULT`, `%t` and `$$` substituted here: no systemd runs in this test). And `cbrc up
//! --backend serial` checks its options, and drives `cbrc-mcu-emu`'s pty.
//!
//! Every process a test starts is stopped when its guard drops, panic or not (SIGTERM in the
//! units' stop order, SIGKILL after a timeout).

use serde_json::Value;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{cbrc, json, ONE_AT_A_TIME};

fn instance_name(tag: &str) -> String {
    format!("un{}{tag}", std::process::id())
}

/// Processes started by hand; stopped on drop: the planner and the estimator, then the HAL (it
/// brings the axes to rest), the recorder last, as systemd stops the units; each SIGKILLed if it
/// has not exited in time.
struct Procs {
    children: Vec<(String, Child)>,
}

impl Procs {
    fn new() -> Procs {
        Procs { children: Vec::new() }
    }

    /// Starts `argv` (its program first), its stderr to `log`.
    fn spawn(&mut self, name: &str, argv: &[String], log: &Path) {
        let child = Command::new(&argv[0])
            .args(&argv[1..])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(log).unwrap())
            .spawn()
            .unwrap_or_else(|e| panic!("start {argv:?}: {e}"));
        self.children.push((name.to_string(), child));
    }

    fn pid_of(&self, name: &str) -> u32 {
        self.children.iter().find(|(n, _)| n == name).map(|(_, c)| c.id()).unwrap()
    }

    /// Stops every child in the units' stop order; returns those that had to be killed.
    fn stop(&mut self) -> Vec<String> {
        let mut killed = Vec::new();
        for group in [&["cbrc-planner", "cbrc-estimator"][..], &["cbrc-hal"], &["cbrc-recorder"]] {
            for (n, c) in self.children.iter_mut().filter(|(n, _)| group.contains(&n.as_str())) {
                if let Ok(None) = c.try_wait() {
                    // SAFETY: signalling this test's own child.
                    unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
                    let t0 = Instant::now();
                    while t0.elapsed() < Duration::from_secs(15) && matches!(c.try_wait(), Ok(None)) {
                        std::thread::sleep(Duration::from_millis(20));
                    }
                    if let Ok(None) = c.try_wait() {
                        killed.push(n.clone());
                        let _ = c.kill();
                    }
                }
                let _ = c.wait();
            }
        }
        // Anything else (a name not in the groups).
        for (_, c) in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.children.clear();
        killed
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        self.stop();
    }
}

/// `cbrc services install --dir DIR --instance I extra...`; the units' text by file name.
fn install_units(dir: &Path, instance: &str, extra: &[&str]) -> Vec<(String, String)> {
    let d = dir.display().to_string();
    let mut args = vec!["services", "install", "--dir", &d, "--instance", instance];
    args.extend(extra);
    let out = cbrc(&args);
    assert!(out.status.success(), "services install: {}", String::from_utf8_lossy(&out.stderr));
    let mut v: Vec<(String, String)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_file())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), std::fs::read_to_string(e.path()).unwrap()))
        .collect();
    v.sort();
    v
}

/// The value of `key=` in a unit's text.
fn unit_line<'a>(unit: &'a str, key: &str) -> &'a str {
    unit.lines().find_map(|l| l.strip_prefix(key)).unwrap_or_else(|| panic!("no {key} in {unit}"))
}

/// A unit's `ExecStart=` as systemd runs it, `$CBRC_HAL_RESTART` given `restart` (empty: no
/// argument).
fn exec_argv(unit: &str, restart: &str) -> Vec<String> {
    unit_line(unit, "ExecStart=")
        .split_whitespace()
        .flat_map(|w| if w == "$CBRC_HAL_RESTART" { restart.split_whitespace().collect() } else { vec![w] })
        .map(String::from)
        .collect()
}

fn unit_of<'a>(units: &'a [(String, String)], process: &str, instance: &str) -> &'a str {
    let name = format!("{process}-{instance}.service");
    &units.iter().find(|(n, _)| *n == name).unwrap_or_else(|| panic!("no {name}")).1
}

/// `cbrc status --json` of `instance` once it succeeds with a HAL status and `n` processes alive.
fn status_when_up(instance: &str, n: usize) -> Value {
    let t0 = Instant::now();
    loop {
        let out = cbrc(&["status", "--json", "--instance", instance]);
        if out.status.success() {
            let v: Value = serde_json::from_slice(&out.stdout).unwrap();
            let alive = v["processes"].as_array().map_or(0, |p| p.iter().filter(|p| p["alive"] == true).count());
            if v["hal"].is_object() && alive == n {
                return v;
            }
            assert!(t0.elapsed() < Duration::from_secs(30), "not up: {v}");
        } else {
            assert!(t0.elapsed() < Duration::from_secs(30), "status: {}", String::from_utf8_lossy(&out.stderr));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn stderr_of(args: &[&str]) -> (Option<i32>, String) {
    let out = cbrc(args);
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// The four processes started as their units start them: every command works without the
/// supervisor, `down` says how to stop them, `cbrc up` refuses beside them; once they are gone
/// the commands say that no stack runs, as before.
#[test]
fn commands_work_on_a_stack_started_as_its_units_start_it() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let instance = instance_name("u");
    let inst = instance.as_str();
    let rec = tmp.path().join("rec");
    std::fs::create_dir_all(&rec).unwrap();
    let record = rec.join("log.mcap").display().to_string();
    let units = install_units(&tmp.path().join("units"), inst, &["--record", &record]);
    let mut procs = Procs::new();
    for p in ["cbrc-recorder", "cbrc-hal", "cbrc-estimator", "cbrc-planner"] {
        let argv = exec_argv(unit_of(&units, p, inst), "");
        procs.spawn(p, &argv, &tmp.path().join(format!("{p}.log")));
        if p == "cbrc-recorder" {
            std::thread::sleep(Duration::from_millis(500));
        }
    }
    let v = status_when_up(inst, 4);
    assert_eq!(v["supervised"], false, "{v}");
    assert!(v["supervisor_pid"].is_null(), "{v}");
    assert!(v["not_supervised"]["stop_with"].as_str().unwrap().contains(&format!("cbrc-{inst}.target")), "{v}");
    let names: Vec<&str> = v["processes"].as_array().unwrap().iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["cbrc-recorder", "cbrc-hal", "cbrc-estimator", "cbrc-planner"], "{v}");
    let hal_pid = v["processes"][1]["pid"].as_u64().unwrap();
    assert_eq!(hal_pid, procs.pid_of("cbrc-hal") as u64);
    assert_eq!(v["hal"]["state"], "disabled", "{v}");
    let text = cbrc(&["status", "--instance", inst]);
    assert!(text.status.success());
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("not supervised by `cbrc up`") && text.contains("cbrc-planner"), "{text}");

    let r = json(&["reset", "--json", "--instance", inst]);
    assert_eq!(r["accepted"], true, "{r}");
    std::thread::sleep(Duration::from_millis(500)); // estimates after the reset
    let m = json(&["move", "--x", "0.1", "--y", "0", "--wait", "--json", "--instance", inst]);
    assert_eq!((m["accepted"].clone(), m["final_state"].clone()), (Value::from(true), Value::from("idle")), "{m}");
    let params = json(&["param", "list", "--json", "--instance", inst]);
    assert!(params["planner"]["swing_max_rad"].is_number(), "{params}");
    let set = json(&["param", "set", "swing_max_rad", "0.15", "--json", "--instance", inst]);
    assert_eq!(set["value"], 0.15, "{set}");
    let e = json(&["estop", "--json", "--instance", inst]);
    assert_eq!(e["accepted"], true, "{e}");
    let t0 = Instant::now();
    loop {
        let v = json(&["status", "--json", "--instance", inst]);
        if v["hal"]["state"] == "estop" {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(5), "the HAL is not e-stopped: {v}");
        std::thread::sleep(Duration::from_millis(100));
    }
    let r = json(&["reset", "--json", "--instance", inst]);
    assert_eq!(r["accepted"], true, "{r}");
    json(&["stop", "--json", "--instance", inst]);

    // `down` does not stop what it did not start: it says how to.
    let (code, err) = stderr_of(&["down", "--instance", inst]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("not supervised by `cbrc up`"), "{err}");
    assert!(err.contains(&format!("systemctl stop cbrc-{inst}.target")), "{err}");
    assert!(err.contains(&format!("kill -TERM {hal_pid}")), "{err}");
    let v = json(&["status", "--json", "--instance", inst]);
    assert_eq!(v["processes"].as_array().unwrap().len(), 4, "down stopped nothing: {v}");
    // Nor does a second stack start beside it.
    let (code, err) = stderr_of(&["up", "--quiet", "--instance", inst]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("without a supervisor") && err.contains("cbrc-hal (pid"), "{err}");

    let killed = procs.stop();
    assert!(killed.is_empty(), "had to be killed: {killed:?}");
    // Nothing of the instance runs: the old messages.
    for args in [&["status"][..], &["estop"], &["reset"], &["down"], &["param", "list"]] {
        let mut a = args.to_vec();
        a.extend(["--instance", inst]);
        let (code, err) = stderr_of(&a);
        assert_eq!(code, Some(2), "{a:?}: {err}");
        assert!(err.contains(&format!("no stack is running for instance {inst}")), "{a:?}: {err}");
    }
    assert!(cbrc_ipc::services_of(inst).is_empty(), "services left: {:?}", cbrc_ipc::services_of(inst));
    assert!(std::fs::read_dir(&rec).unwrap().count() >= 1, "the recorder unit's log");
}

/// The HAL unit's restart marker: after a failed HAL (`$SERVICE_RESULT` not `success`) its
/// `ExecStopPost=` writes `CBRC_HAL_RESTART=--restarted`, and the HAL its `ExecStart=` then
/// starts comes up in fault POSITION_UNVERIFIED (at --start: no step counts are kept without the
/// supervisor), answers an e-stop while it is the only process, and a reset says what it
/// assumes; after a clean stop the marker is removed. systemd's part (the substitutions, reading
/// `EnvironmentFile=`) is done here by hand.
#[test]
fn a_hal_its_unit_restarts_after_a_failure_comes_up_unverified() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = tempfile::tempdir().unwrap();
    let instance = instance_name("r");
    let inst = instance.as_str();
    let units = install_units(&tmp.path().join("units"), inst, &[]);
    let hal = unit_of(&units, "cbrc-hal", inst);
    let runtime = tmp.path().join("run");
    std::fs::create_dir_all(&runtime).unwrap();
    let marker_path =
        |u: &str| PathBuf::from(unit_line(u, "EnvironmentFile=-").replace("%t", runtime.to_str().unwrap()));
    let marker = marker_path(hal);
    // systemd's ExecStopPost: `$$` is a `$` for the shell, `%t` the runtime directory.
    let stop_post = |result: &str| {
        let line = unit_line(hal, "ExecStopPost=");
        let script = line.strip_prefix("/bin/sh -c '").and_then(|s| s.strip_suffix('\'')).expect("/bin/sh -c '...'");
        let script = script.replace("$$", "$").replace("%t", runtime.to_str().unwrap());
        let st = Command::new("/bin/sh").args(["-c", &script]).env("SERVICE_RESULT", result).status().unwrap();
        assert!(st.success());
    };
    stop_post("exit-code");
    let env = std::fs::read_to_string(&marker).unwrap();
    let restart = env.trim().strip_prefix("CBRC_HAL_RESTART=").unwrap_or_else(|| panic!("{env}"));
    assert_eq!(restart, "--restarted");
    let mut procs = Procs::new();
    procs.spawn("cbrc-hal", &exec_argv(hal, restart), &tmp.path().join("hal.log"));
    let v = status_when_up(inst, 1);
    assert_eq!(v["hal"]["state"], "fault", "{v}");
    assert!(v["hal"]["fault_names"].as_str().unwrap().contains("POSITION_UNVERIFIED"), "{v}");
    let e = json(&["estop", "--json", "--instance", inst]);
    assert_eq!(e["accepted"], true, "{e}");
    let r = json(&["reset", "--json", "--instance", inst]);
    assert!(r["message"].as_str().unwrap().contains("assumed at --start"), "{r}");
    assert!(procs.stop().is_empty());
    // A clean end (SIGTERM, the axes brought to rest): the next start is a fresh one.
    stop_post("success");
    assert!(!marker.exists(), "the marker is left after a clean stop");
    assert!(exec_argv(hal, "").iter().all(|a| a != "--restarted"));
}

/// `cbrc up --backend serial` needs `--port`, `--port` needs `--backend serial`, and the units
/// of `cbrc services install --backend serial --port ...` run the HAL on that port.
#[test]
fn serial_options_are_checked_and_written_into_the_hal_unit() {
    let inst = instance_name("s");
    let up = |extra: &[&str]| {
        let mut a = vec!["up", "--quiet", "--instance", inst.as_str()];
        a.extend(extra);
        stderr_of(&a)
    };
    let (code, err) = up(&["--backend", "serial"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--backend serial needs --port"), "{err}");
    let (code, err) = up(&["--port", "/dev/ttyACM0"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--port is only for --backend serial"), "{err}");
    let (code, err) = up(&["--backend", "serial-emu", "--load-cell", "/dev/ttyUSB0"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--load-cell is only for --backend serial"), "{err}");
    let (code, err) = up(&["--backend", "serial", "--port", "/nonexistent/ttyACM0"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("/nonexistent/ttyACM0"), "{err}");
    let (code, err) = up(&["--backend", "serial", "--port", "/dev/null", "--load-cell", "/dev/null"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("--load-cell given 1 time: the configuration has 2 load cells"), "{err}");
    assert!(!common::runtime_file(&inst, "json").exists(), "nothing started");

    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("units");
    let units = install_units(
        &dir,
        &inst,
        &[
            "--backend",
            "serial",
            "--port",
            "/dev/ttyACM0",
            "--load-cell",
            "/dev/ttyUSB0",
            "--load-cell",
            "/dev/ttyUSB1",
        ],
    );
    let exec = unit_line(unit_of(&units, "cbrc-hal", &inst), "ExecStart=");
    assert!(
        exec.ends_with(&format!(
            " --instance {inst} --backend serial --port /dev/ttyACM0 --load-cell /dev/ttyUSB0 --load-cell /dev/ttyUSB1 \
             $CBRC_HAL_RESTART"
        )),
        "{exec}"
    );
    // systemd's own check of the unit, where it is installed (it needs no running systemd).
    if let Ok(out) =
        Command::new("systemd-analyze").arg("verify").arg(dir.join(format!("cbrc-hal-{inst}.service"))).output()
    {
        assert!(out.status.success() && out.stderr.is_empty(), "{}", String::from_utf8_lossy(&out.stderr));
    }
    let d = dir.display().to_string();
    for (args, says) in [
        (&["--backend", "serial"][..], "--backend serial needs --port"),
        (&["--port", "/dev/ttyACM0"], "--port is only for --backend serial"),
        (&["--backend", "serial", "--port", "ttyACM0"], "must be an absolute path"),
        (&["--backend", "serial-emu"], "allowed sim or serial"),
    ] {
        let mut a = vec!["services", "install", "--dir", &d, "--instance", &inst];
        a.extend(args);
        let (code, err) = stderr_of(&a);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
}

/// `cbrc-mcu-emu` started by hand, killed on drop.
struct Emu {
    child: Child,
    mcu: String,
    scales: Vec<String>,
}

impl Emu {
    fn start(instance: &str) -> Emu {
        let mut child = Command::new(env!("CARGO_BIN_EXE_cbrc-mcu-emu"))
            .args(["--instance", instance])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start cbrc-mcu-emu");
        let out = child.stdout.take().unwrap();
        let mut emu = Emu { child, mcu: String::new(), scales: Vec::new() };
        for line in std::io::BufReader::new(out).lines() {
            let line = line.unwrap();
            if let Some(p) = line.strip_prefix("MCU ") {
                emu.mcu = p.trim().to_string();
            } else if let Some(rest) = line.strip_prefix("SCALE ") {
                emu.scales.push(rest.split_whitespace().nth(1).unwrap().to_string());
            } else if line.trim() == "READY" {
                break;
            }
        }
        assert!(!emu.mcu.is_empty(), "the emulator's MCU port");
        emu
    }
}

impl Drop for Emu {
    fn drop(&mut self) {
        // SAFETY: signalling this test's own child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(3) && matches!(self.child.try_wait(), Ok(None)) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `cbrc up` running, stopped with `cbrc down` on drop (then killed, as its processes are by
/// their parent-death signal).
struct Up {
    instance: String,
    child: Option<Child>,
}

impl Drop for Up {
    fn drop(&mut self) {
        let _ = cbrc(&["down", "--instance", &self.instance]);
        if let Some(mut c) = self.child.take() {
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(30) && matches!(c.try_wait(), Ok(None)) {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `cbrc up --backend serial --port <the emulator's pty>`: the supervised HAL runs the serial
/// backend on the given ports and a move completes; killed, the HAL is restarted on the same
/// ports, in fault POSITION_UNVERIFIED.
#[test]
fn up_drives_the_serial_backend_on_the_given_port() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let instance = instance_name("p");
    let inst = instance.as_str();
    let emu = Emu::start(inst);
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("up.log");
    let mut args = vec!["up", "--quiet", "--instance", inst, "--backend", "serial", "--port", &emu.mcu];
    args.extend(["--open-delay-ms", "0"]);
    for s in &emu.scales {
        args.extend(["--load-cell", s.as_str()]);
    }
    let child = Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(&args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap())
        .spawn()
        .unwrap();
    let _up = Up { instance: instance.clone(), child: Some(child) };
    let v = status_when_up(inst, 3);
    assert_eq!(v["supervised"], true, "{v}");
    let hal_pid = v["processes"][0]["pid"].as_u64().unwrap() as u32;
    let cmdline = std::fs::read(format!("/proc/{hal_pid}/cmdline")).unwrap();
    let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
    assert!(
        cmdline.contains(&format!("--backend serial --port {} --open-delay-ms 0 --load-cell", emu.mcu)),
        "{cmdline}"
    );
    json(&["reset", "--json", "--instance", inst]);
    std::thread::sleep(Duration::from_millis(500));
    let m = json(&["move", "--x", "0.1", "--y", "0.05", "--wait", "--json", "--instance", inst]);
    assert_eq!(m["final_state"], "idle", "{m}");
    // SAFETY: killing the HAL of this test's stack.
    unsafe { libc::kill(hal_pid as i32, libc::SIGKILL) };
    let t0 = Instant::now();
    let restarted = loop {
        let v = json(&["status", "--json", "--instance", inst]);
        let p = &v["processes"][0];
        if p["restarts"] == 1
            && p["alive"] == true
            && v["hal"]["fault_names"].as_str().is_some_and(|f| f.contains("POSITION_UNVERIFIED"))
        {
            break p["pid"].as_u64().unwrap() as u32;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "the HAL was not restarted unverified: {v}");
        std::thread::sleep(Duration::from_millis(200));
    };
    let cmdline =
        String::from_utf8_lossy(&std::fs::read(format!("/proc/{restarted}/cmdline")).unwrap()).replace('\0', " ");
    assert!(cmdline.contains(&format!("--port {}", emu.mcu)) && cmdline.contains("--restarted"), "{cmdline}");
    let out = cbrc(&["down", "--instance", inst]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}
