//! End-to-end tests of the supervisor's hang detection (`cbrc up`, `cbrc/src/hang.rs`): a process
//! alive but not running (stopped here with SIGSTOP, which stands for a deadlock: the planner,
//! the HAL and the estimator are judged by the samples they stop publishing, the recorder by its
//! `/proc` state) is shown by `cbrc status` as stopped and not responding, said once on the
//! supervisor's stderr, then killed and restarted as after a death; `cbrc down` then leaves
//! nothing running. Every pid of the stack is continued and killed on drop, so a failing test
//! leaves no stopped process behind. The stack's timeouts are 2 s (not responding) and 5 s
//! (killed); the waits here are generous, for a loaded machine.

use serde_json::Value;
use std::path::Path;
use std::time::{Duration, Instant};

mod common;
use common::{cbrc, json, processes_of, runs_for, PidGuard, Stack, ONE_AT_A_TIME};

/// Process `name`'s entry in a `status --json` object.
fn entry(v: &Value, name: &str) -> Value {
    v["processes"].as_array().unwrap().iter().find(|p| p["name"] == name).cloned().unwrap_or_else(|| panic!("{v}"))
}

/// `cbrc status --json` of `stack`, polled until `done` holds for it (panics after `timeout`).
fn status_until(stack: &Stack, what: &str, timeout: Duration, done: impl Fn(&Value) -> bool) -> Value {
    let t0 = Instant::now();
    loop {
        let v = json(&stack.args(&["status", "--json"]));
        if done(&v) {
            return v;
        }
        assert!(t0.elapsed() < timeout, "{what}: not within {timeout:?}: {v}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Stops `name` of `stack` (SIGSTOP) and follows it: `status` shows it stopped, then not
/// responding (silent at least the supervisor's 2 s), then a new process of it running
/// (restarts 1), the stopped one gone. Returns the old and the new pid.
fn stop_and_follow(stack: &Stack, guard: &mut PidGuard, name: &str) -> (i32, i32) {
    let old = stack.pid_of(name) as i32;
    // SAFETY: stopping a process of this test's stack (continued and killed by the guard).
    assert_eq!(unsafe { libc::kill(old, libc::SIGSTOP) }, 0);
    let stopped = status_until(stack, &format!("{name} shown stopped"), Duration::from_secs(10), |v| {
        let p = entry(v, name);
        p["state"] == "stopped" || p["not_responding"] == true || p["restarts"] == 1
    });
    let p = entry(&stopped, name);
    assert_eq!((p["state"].as_str(), p["alive"].as_bool()), (Some("stopped"), Some(true)), "{stopped}");
    let v = status_until(stack, &format!("{name} shown not responding"), Duration::from_secs(20), |v| {
        let p = entry(v, name);
        p["not_responding"] == true || p["restarts"] == 1
    });
    let p = entry(&v, name);
    assert_eq!(p["not_responding"], true, "the kill came before a status said {name} was not responding: {v}");
    assert_eq!(p["pid"].as_u64(), Some(old as u64), "{v}");
    let silent = p["silent_s"].as_f64().unwrap_or_else(|| panic!("no silent_s: {v}"));
    assert!(silent >= 2.0, "not responding after {silent} s, before the 2 s timeout: {v}");
    // The text form says it too, unless the kill has come meanwhile.
    let text = cbrc(&stack.args(&["status"]));
    let text = String::from_utf8_lossy(&text.stdout).into_owned();
    let line = text.lines().find(|l| l.trim_start().starts_with(name)).unwrap_or_else(|| panic!("{text}"));
    if line.contains(&format!("pid {old} ")) {
        assert!(line.contains("stopped (/proc state T), not responding for "), "{text}");
    }
    let v = status_until(stack, &format!("{name} restarted"), Duration::from_secs(40), |v| {
        let p = entry(v, name);
        p["restarts"] == 1 && p["alive"] == true && p["pid"].as_u64() != Some(old as u64)
    });
    let p = entry(&v, name);
    let new = p["pid"].as_u64().unwrap() as i32;
    guard.pids.push(new);
    assert_eq!((p["state"].as_str(), p["not_responding"].as_bool()), (Some("running"), Some(false)), "{v}");
    assert!(!runs_for(old, &stack.instance), "the stopped {name} (pid {old}) still runs beside pid {new}");
    (old, new)
}

/// `cbrc down` stops everything: nothing of the instance runs afterwards.
fn down_leaves_nothing(stack: &Stack) {
    let v = json(&stack.args(&["down", "--json"]));
    assert_eq!(v["stopped"], true, "{v}");
    let t0 = Instant::now();
    let mut left = processes_of(&stack.instance);
    while !left.is_empty() && t0.elapsed() < Duration::from_secs(15) {
        std::thread::sleep(Duration::from_millis(100));
        left = processes_of(&stack.instance);
    }
    assert!(left.is_empty(), "left running after cbrc down: {left}");
}

/// The supervisor's stderr so far.
fn stderr_of(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// The processes `names` kept their pid, were not restarted and run, against `before` (a
/// `status --json` object from before the test's stop).
fn untouched(stack: &Stack, before: &Value, names: &[&str]) {
    let v = json(&stack.args(&["status", "--json"]));
    for name in names {
        let (p, b) = (entry(&v, name), entry(before, name));
        assert_eq!(
            (p["restarts"].as_u64(), &p["pid"], p["state"].as_str()),
            (Some(0), &b["pid"], Some("running")),
            "{v}"
        );
    }
}

/// The supervisor's stderr (`err_file`), which says exactly once that `name` is not responding.
fn said_once(err_file: &Path, name: &str) -> String {
    let err = stderr_of(err_file);
    let line = format!("cbrc up: {name} not responding for ");
    assert_eq!(err.matches(&line).count(), 1, "said once: {err}");
    err
}

/// A stopped planner (its `planner/status` heartbeat stops) is shown stopped, then not
/// responding, said once on stderr, killed and restarted; the other processes are left alone.
#[test]
fn a_stopped_planner_is_reported_then_killed_and_restarted() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let err_file = dir.path().join("up.err");
    let stack = Stack::start_logged("hangp", &[], &err_file);
    let before = json(&stack.args(&["status", "--json"]));
    let mut guard = PidGuard::of_stack(&stack.instance, &before);
    let (old, _) = stop_and_follow(&stack, &mut guard, "cbrc-planner");
    // The restarted planner serves commands, and nothing else was restarted.
    let t0 = Instant::now();
    while !cbrc(&stack.args(&["param", "get", "swing_max_rad", "--json"])).status.success() {
        assert!(t0.elapsed() < Duration::from_secs(20), "the restarted planner does not answer");
        std::thread::sleep(Duration::from_millis(300));
    }
    untouched(&stack, &before, &["cbrc-hal", "cbrc-estimator"]);
    down_leaves_nothing(&stack);
    let err = said_once(&err_file, "cbrc-planner");
    let said = err.lines().find(|l| l.contains("cbrc up: cbrc-planner not responding for ")).unwrap_or_default();
    assert!(said.contains(&format!("(pid {old})")), "{err}");
    assert!(err.contains(&format!("killing cbrc-planner (pid {old},")), "{err}");
    assert!(err.contains("cbrc-planner exited (signal: 9 (SIGKILL), killed as not responding)"), "{err}");
    assert!(!err.contains("cbrc-hal not responding") && !err.contains("cbrc-estimator not responding"), "{err}");
}

/// A stopped HAL: killed and restarted like a dead one, so it comes up in fault with
/// `POSITION_UNVERIFIED`; the estimator, silent for want of the HAL's steps meanwhile, is not
/// taken for hung.
#[test]
fn a_stopped_hal_is_restarted_unverified_and_the_estimator_is_not_blamed() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let err_file = dir.path().join("up.err");
    let stack = Stack::start_logged("hangh", &[], &err_file);
    let before = json(&stack.args(&["status", "--json"]));
    let mut guard = PidGuard::of_stack(&stack.instance, &before);
    stop_and_follow(&stack, &mut guard, "cbrc-hal");
    let v = status_until(&stack, "the restarted HAL in fault", Duration::from_secs(20), |v| {
        v["hal"]["fault_names"].as_str().is_some_and(|f| f.contains("POSITION_UNVERIFIED"))
    });
    assert_eq!(v["hal"]["state"], "fault", "{v}");
    // Estimates flow again from the new HAL's steps: the estimator is still the first one.
    std::thread::sleep(Duration::from_secs(3));
    untouched(&stack, &before, &["cbrc-estimator", "cbrc-planner"]);
    down_leaves_nothing(&stack);
    let err = said_once(&err_file, "cbrc-hal");
    assert!(!err.contains("cbrc-estimator not responding") && !err.contains("cbrc-planner not responding"), "{err}");
}

/// The recorder publishes nothing: a stopped one is found by its `/proc` state, killed and
/// restarted, and continues the log in `FILE-restart1.mcap`.
#[test]
fn a_stopped_recorder_is_found_by_its_proc_state_and_restarted() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let err_file = dir.path().join("up.err");
    let log = dir.path().join("run.mcap");
    let stack = Stack::start_logged("hangr", &["--record", log.to_str().unwrap()], &err_file);
    let before = json(&stack.args(&["status", "--json"]));
    let mut guard = PidGuard::of_stack(&stack.instance, &before);
    stop_and_follow(&stack, &mut guard, "cbrc-recorder");
    let next = dir.path().join("run-restart1.mcap");
    let t0 = Instant::now();
    while !next.exists() {
        assert!(t0.elapsed() < Duration::from_secs(20), "no {} after the recorder's restart", next.display());
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(1500));
    down_leaves_nothing(&stack);
    let second = json(&["log", "info", next.to_str().unwrap(), "--json"]);
    assert_eq!(second["complete"], true, "{second}");
    let err = said_once(&err_file, "cbrc-recorder");
    assert!(err.contains("; stopped: /proc state T"), "{err}");
}
