//! Helpers of the end-to-end tests: the `cbrc` binary, its JSON output, and a running stack
//! under a unique instance name that is stopped and checked clean on drop.

#![allow(dead_code)]

use serde_json::Value;
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

pub static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

pub fn cbrc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cbrc")).args(args).output().expect("run cbrc")
}

pub fn json(args: &[&str]) -> Value {
    let out = cbrc(args);
    assert!(out.status.success(), "cbrc {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("cbrc {args:?}: not JSON: {e}"))
}

/// The instance of [`Stack::start`]`(tag)` in this test process.
pub fn instance_name(tag: &str) -> String {
    format!("e2e{}{tag}", std::process::id())
}

/// A per-instance file beside the supervisor's state file: `<runtime dir>/cbrc-<instance>.<ext>`
/// (`XDG_RUNTIME_DIR`, else the temporary directory), e.g. `planner.json`, `recorder-ready`.
pub fn runtime_file(instance: &str, ext: &str) -> std::path::PathBuf {
    std::env::var_os("XDG_RUNTIME_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(std::env::temp_dir)
        .join(format!("cbrc-{instance}.{ext}"))
}

/// A running stack; stopped (and checked clean) on drop.
pub struct Stack {
    pub instance: String,
    up: Option<Child>,
}

impl Stack {
    pub fn start(tag: &str) -> Stack {
        Self::start_with(tag, &[])
    }

    /// A stack started with extra `cbrc up` arguments (e.g. `--record FILE`).
    pub fn start_with(tag: &str, extra: &[&str]) -> Stack {
        Self::start_inner(tag, extra, Stdio::null())
    }

    /// A stack whose supervisor's and processes' stderr goes to the file `stderr`.
    pub fn start_logged(tag: &str, extra: &[&str], stderr: &std::path::Path) -> Stack {
        Self::start_inner(tag, extra, std::fs::File::create(stderr).expect("create the stderr file").into())
    }

    fn start_inner(tag: &str, extra: &[&str], stderr: Stdio) -> Stack {
        let instance = instance_name(tag);
        let up = Command::new(env!("CARGO_BIN_EXE_cbrc"))
            .args(["up", "--quiet", "--instance", &instance])
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(stderr)
            .spawn()
            .expect("start cbrc up");
        let s = Stack { instance, up: Some(up) };
        let t0 = Instant::now();
        loop {
            let out = cbrc(&["status", "--json", "--instance", &s.instance]);
            if out.status.success() {
                let v: Value = serde_json::from_slice(&out.stdout).unwrap();
                if v["hal"].is_object() {
                    break;
                }
            }
            assert!(t0.elapsed() < Duration::from_secs(30), "stack {} did not come up", s.instance);
            std::thread::sleep(Duration::from_millis(200));
        }
        std::thread::sleep(Duration::from_millis(500)); // first estimates
        s
    }

    pub fn args<'a>(&'a self, a: &[&'a str]) -> Vec<&'a str> {
        let mut v = a.to_vec();
        v.extend(["--instance", &self.instance]);
        v
    }

    /// Waits for the supervisor (`cbrc up`) this stack started to end (after a kill).
    pub fn reap_supervisor(&mut self) {
        if let Some(mut c) = self.up.take() {
            let _ = c.wait();
        }
    }

    #[allow(dead_code)]
    pub fn pid_of(&self, name: &str) -> u32 {
        let v = json(&self.args(&["status", "--json"]));
        v["processes"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap()["pid"].as_u64().unwrap() as u32
    }
}

impl Drop for Stack {
    fn drop(&mut self) {
        let _ = cbrc(&["down", "--instance", &self.instance]);
        if let Some(mut c) = self.up.take() {
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(30) {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        if !std::thread::panicking() {
            assert!(cbrc_ipc::services_of(&self.instance).is_empty(), "services of {} left", self.instance);
        }
    }
}

/// Pids a test must not leave running, panic or not: on drop each one that is still a process
/// of the test's instance (its command line names the instance, so a recycled pid is spared) is
/// resumed (SIGCONT, it may have been stopped) and killed (SIGKILL). Declared after the
/// [`Stack`], it is dropped before it, whose `cbrc down` then finds a dead supervisor's state
/// and clears it.
pub struct PidGuard {
    instance: String,
    /// The pids (supervisor and processes).
    pub pids: Vec<i32>,
}

impl PidGuard {
    /// The supervisor and the processes of a `cbrc status --json` object.
    pub fn of_stack(instance: &str, status: &Value) -> PidGuard {
        let mut pids: Vec<i32> =
            status["processes"].as_array().unwrap().iter().map(|p| p["pid"].as_u64().unwrap() as i32).collect();
        pids.push(status["supervisor_pid"].as_u64().unwrap() as i32);
        PidGuard { instance: instance.to_string(), pids }
    }
}

/// The one-letter state of `pid` (`/proc/<pid>/stat`: `R`, `S`, `T` stopped, `Z` zombie, ...).
pub fn proc_state(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit_once(')').and_then(|(_, r)| r.trim_start().chars().next())
}

/// Whether `pid` runs (a zombie does not) with `instance` in its command line.
pub fn runs_for(pid: i32, instance: &str) -> bool {
    if matches!(proc_state(pid), None | Some('Z') | Some('X')) {
        return false;
    }
    let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
    String::from_utf8_lossy(&cmdline).contains(instance)
}

impl Drop for PidGuard {
    fn drop(&mut self) {
        for &pid in &self.pids {
            if runs_for(pid, &self.instance) {
                // SAFETY: signalling a process of this test's instance.
                unsafe {
                    libc::kill(pid, libc::SIGCONT);
                    libc::kill(pid, libc::SIGKILL);
                }
            }
        }
    }
}

/// The running processes (not zombies) whose arguments hold `--instance <instance>`, one line
/// each: pid and command line.
pub fn processes_of(instance: &str) -> String {
    let mut lines = String::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = entry.file_name().to_str().and_then(|n| n.parse::<i32>().ok()) else { continue };
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
        if args.windows(2).any(|w| w[0] == b"--instance" && w[1] == instance.as_bytes()) && runs_for(pid, instance) {
            lines.push_str(&format!("{pid} {}\n", String::from_utf8_lossy(&cmdline).replace('\0', " ")));
        }
    }
    lines
}
