//! A HAL killed mid-move on the serial backend (`cbrc up --backend serial-emu`) and restarted by
//! the supervisor: the MCU went on executing the queue the dead HAL left (up to its 250 ms
//! watchdog), so the previous HAL's last published step counts are not where the motors
//! stopped. The restarted HAL took them anyway ("assuming the crane is at the previous HAL's
//! last step counts 1200,1200"): 53 to 313 steps off the emulator's truth, unflagged, and the
//! next move ended 16.6 mm from its goal. Now it takes the MCU's own counters (protocol 3: the
//! HAL sets them at its first connection and the MCU says whether it kept them), and where the
//! MCU reset it keeps the previous HAL's counts and states the bound that holds them.
//!
//! Each test runs its own stack under a unique instance name (one at a time); the stack, the
//! `cbrc move` child and the emulator are stopped on every way out.

use cbrc_model::config::CraneConfig;
use cbrc_model::plant::{Axis, PlantParams};
use cbrc_shm_schema::{topic, HalSteps, SimTruth};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{cbrc, json, Stack, ONE_AT_A_TIME};

/// A child killed and reaped on drop (the `cbrc move --wait` running while the HAL is killed).
struct Reaped(Child);

impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Observes `hal/steps` and `sim/truth` (the emulator's plant) of an instance.
struct Observer {
    _node: cbrc_ipc::CbrcNode,
    steps: cbrc_ipc::Sub<HalSteps>,
    truth: cbrc_ipc::Sub<SimTruth>,
    last_steps: Option<HalSteps>,
    last_truth: Option<SimTruth>,
}

impl Observer {
    fn new(instance: &str) -> Observer {
        let node = cbrc_ipc::node(&format!("e2e-restart-observer-{}", std::process::id())).unwrap();
        let steps = cbrc_ipc::subscriber::<HalSteps>(&node, instance, topic::HAL_STEPS).unwrap();
        let truth = cbrc_ipc::subscriber::<SimTruth>(&node, instance, topic::SIM_TRUTH).unwrap();
        Observer { _node: node, steps, truth, last_steps: None, last_truth: None }
    }

    /// Takes what was published for `d`.
    fn drain_for(&mut self, d: Duration) {
        let t0 = Instant::now();
        loop {
            while let Ok(Some(s)) = self.steps.receive() {
                self.last_steps = Some(*s);
            }
            while let Ok(Some(s)) = self.truth.receive() {
                self.last_truth = Some(*s);
            }
            if t0.elapsed() >= d {
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

/// The stderr file's text.
fn text(path: &std::path::Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// Waits (at most `timeout`) for a line of the stack's stderr containing `what`; returns it.
fn wait_line(path: &std::path::Path, what: &str, timeout: Duration) -> String {
    let t0 = Instant::now();
    loop {
        if let Some(l) = text(path).lines().find(|l| l.contains(what)) {
            return l.to_string();
        }
        assert!(t0.elapsed() < timeout, "no line with {what:?} within {timeout:?}:\n{}", text(path));
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The `X,Y` pair right after `key` in `line`.
fn pair_after(line: &str, key: &str) -> [i64; 2] {
    let rest = &line[line.find(key).unwrap_or_else(|| panic!("{key:?} in {line:?}")) + key.len()..];
    let v: Vec<i64> = rest
        .split(|c: char| !(c.is_ascii_digit() || c == '-' || c == ','))
        .next()
        .unwrap()
        .split(',')
        .take(2)
        .map(|x| x.parse().unwrap_or_else(|e| panic!("{x:?} after {key:?} in {line:?}: {e}")))
        .collect();
    [v[0], v[1]]
}

/// The `[X, Y]` list right after `key` in `line`.
fn list_after(line: &str, key: &str) -> [i64; 2] {
    let rest = &line[line.find(key).unwrap_or_else(|| panic!("{key:?} in {line:?}")) + key.len()..];
    let inner = rest.trim_start_matches('[').split(']').next().unwrap();
    let v: Vec<i64> = inner.split(',').map(|x| x.trim().parse().unwrap()).collect();
    [v[0], v[1]]
}

/// The plant's step position from its drum angles (the truth the emulator publishes).
fn truth_steps(plant: &PlantParams, t: &SimTruth) -> [i64; 2] {
    [plant.steps_from_alpha(Axis::X, t.alpha_rad[0]), plant.steps_from_alpha(Axis::Y, t.alpha_rad[1])]
}

/// Starts a serial-emu stack, resets it, starts a move and kills the HAL (SIGKILL) mid-move,
/// once it has published 300 steps of it on both axes (near the move's top speed, so the MCU's
/// queue then holds tens of steps); `after_kill(emulator pid)` runs right after the kill.
/// Returns the stack, its stderr file, the observer and the killed HAL's last published counts.
fn kill_hal_mid_move(
    tag: &str,
    dir: &tempfile::TempDir,
    after_kill: impl FnOnce(u32),
) -> (Stack, std::path::PathBuf, Observer, [i64; 2]) {
    let err = dir.path().join("stack.err");
    let stack = Stack::start_logged(tag, &["--backend", "serial-emu"], &err);
    let mut obs = Observer::new(&stack.instance);
    json(&stack.args(&["reset", "--json"]));
    let (hal, emu) = (stack.pid_of("cbrc-hal"), stack.pid_of("cbrc-mcu-emu"));
    obs.drain_for(Duration::from_millis(100));
    let start = obs.last_steps.expect("hal/steps before the move").steps;
    let mv = Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(stack.args(&["move", "--x", "0.15", "--y", "0.15", "--wait"]))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("cbrc move");
    let mv = Reaped(mv);
    let t0 = Instant::now();
    loop {
        obs.drain_for(Duration::from_millis(1));
        let at = obs.last_steps.unwrap().steps;
        if (0..2).all(|i| (at[i] - start[i]).abs() >= 300) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "the move did not get 300 steps far: {start:?} -> {at:?}");
    }
    // SAFETY: killing the HAL child of the stack under test.
    unsafe { libc::kill(hal as libc::pid_t, libc::SIGKILL) };
    after_kill(emu);
    drop(mv);
    obs.drain_for(Duration::from_millis(100));
    let last = obs.last_steps.expect("hal/steps of the killed HAL").steps;
    (stack, err, obs, last)
}

#[test]
fn a_hal_killed_mid_move_restarts_at_the_mcus_counts_not_the_last_published_ones() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let plant = PlantParams::from_config(&CraneConfig::prototype()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let (mut stack, err, mut obs, last) = kill_hal_mid_move("rsk", &dir, |_| {});
    let line = wait_line(&err, "cbrc-hal: restarted: the MCU has", Duration::from_secs(20));
    // The restarted HAL publishes the crane's counts (the emulator's truth).
    obs.drain_for(Duration::from_millis(400));
    let published = obs.last_steps.expect("hal/steps of the restarted HAL").steps;
    let truth = truth_steps(&plant, &obs.last_truth.expect("sim/truth"));
    eprintln!("previous HAL's last counts {last:?}; restarted HAL {published:?}; emulator's crane {truth:?}");
    for i in 0..2 {
        assert!((published[i] - truth[i]).abs() <= 2, "axis {i}: HAL {published:?}, truth {truth:?}: {line}");
    }
    // ... and says they are the MCU's own, not the previous HAL's last published ones.
    assert!(line.contains("the MCU has not reset"), "{line}");
    assert_eq!(pair_after(&line, "the crane is at the MCU's step counts "), published, "{line}");
    assert_eq!(pair_after(&line, "not at the previous HAL's last published step counts "), last, "{line}");
    let counts = published;
    // The kill fell mid-move: the MCU ran on past the last published counts (what the old
    // restart assumed), so this test tells the two apart.
    assert!((0..2).all(|i| (truth[i] - last[i]).abs() > 10), "killed at rest? last {last:?}, truth {truth:?}");
    // The operator's reset says so; the next move ends where the HAL says (the tester's run:
    // the HAL at 1393,1393, the crane at 1317,1309).
    let r = json(&stack.args(&["reset", "--json"]));
    let said = r["message"].as_str().unwrap();
    assert!(said.contains(&format!("the crane is at the MCU's step counts {},{}", counts[0], counts[1])), "{r}");
    let m = json(&stack.args(&["move", "--x", "0", "--y", "0", "--wait", "--json"]));
    assert_eq!(m["final_state"], "idle", "{m}");
    obs.drain_for(Duration::from_millis(300));
    let end = obs.last_steps.unwrap().steps;
    assert!(cbrc(&["down", "--instance", &stack.instance]).status.success());
    stack.reap_supervisor();
    let exit = wait_line(&err, "cbrc-mcu-emu: stopped", Duration::from_secs(10));
    let motors = list_after(&exit, "motor steps ");
    eprintln!("after the move to (0, 0): HAL {end:?}, emulator's crane {motors:?}");
    assert_eq!(end, motors, "{exit}");
}

#[test]
fn a_hal_restarted_after_an_mcu_reset_assumes_the_last_counts_within_the_bound_it_states() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let plant = PlantParams::from_config(&CraneConfig::prototype()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    // The MCU resets (SIGUSR1: as an UNO whose port is opened) 40 ms after the HAL died,
    // before the supervisor restarts it: its queue ran part of the way, its counters are gone.
    let (stack, err, mut obs, last) = kill_hal_mid_move("rsr", &dir, |emu| {
        std::thread::sleep(Duration::from_millis(40));
        // SAFETY: signalling the emulator child of the stack under test.
        unsafe { libc::kill(emu as libc::pid_t, libc::SIGUSR1) };
    });
    let line = wait_line(&err, "cbrc-hal: restarted: the MCU has", Duration::from_secs(20));
    assert!(line.contains("the MCU has reset since"), "{line}");
    assert_eq!(pair_after(&line, "assuming the previous HAL's last published step counts "), last, "{line}");
    let bound = pair_after(&line, "up to ±");
    obs.drain_for(Duration::from_millis(400));
    let truth = truth_steps(&plant, &obs.last_truth.expect("sim/truth"));
    eprintln!("assumed {last:?} ± {bound:?}; emulator's crane {truth:?}");
    for i in 0..2 {
        assert!((truth[i] - last[i]).abs() <= bound[i] + 2, "axis {i}: truth {truth:?} outside {last:?} ± {bound:?}");
    }
    let r = json(&stack.args(&["reset", "--json"]));
    let said = r["message"].as_str().unwrap();
    assert!(said.contains(&format!("assumed at the last step counts {},{} (MCU reset", last[0], last[1])), "{r}");
}
