//! End-to-end tests of the stack: the real binaries (`cbrc up` and the four processes it
//! starts) under a unique instance name, commanded through the real CLI, observed through
//! iceoryx2 from this test process. Each test stops its stack and checks that nothing of
//! its instance is left. They run one at a time (a lock): several 1 kHz stacks at once
//! would only measure the machine's load.

use cbrc_planner::PlannerParams;
use cbrc_shm_schema::{get_text, topic, EstimatorState, HalState, HalStatus, HalSteps, ParamRecord, SimTruth};
use std::time::{Duration, Instant};

mod common;
use common::{cbrc, json, proc_state, processes_of, runs_for, PidGuard, Stack, ONE_AT_A_TIME};

/// Waits until the supervisor has restarted `name` (restarts 1, alive, a pid other than `old`).
fn wait_restarted(stack: &Stack, name: &str, old: u32) {
    let t0 = Instant::now();
    loop {
        let v = json(&stack.args(&["status", "--json"]));
        let p = v["processes"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap().clone();
        if p["restarts"].as_u64() == Some(1) && p["alive"] == true && p["pid"].as_u64() != Some(old as u64) {
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "{name} not restarted: {v}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// `cbrc args...` retried until it succeeds (a process just restarted), as JSON.
fn json_when_up(args: &[&str]) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        let out = cbrc(args);
        if out.status.success() {
            return serde_json::from_slice(&out.stdout).unwrap();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "cbrc {args:?} still fails: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(300));
    }
}

/// Observes `sim/truth` and `hal/steps` of an instance from this process.
struct Observer {
    _node: cbrc_ipc::CbrcNode,
    truth: cbrc_ipc::Sub<SimTruth>,
    steps: cbrc_ipc::Sub<HalSteps>,
    status: cbrc_ipc::Sub<HalStatus>,
}

impl Observer {
    fn new(instance: &str) -> Observer {
        let node = cbrc_ipc::node(&format!("e2e-observer-{}", std::process::id())).unwrap();
        let truth = cbrc_ipc::subscriber::<SimTruth>(&node, instance, topic::SIM_TRUTH).unwrap();
        let steps = cbrc_ipc::subscriber::<HalSteps>(&node, instance, topic::HAL_STEPS).unwrap();
        let status = cbrc_ipc::subscriber::<HalStatus>(&node, instance, topic::HAL_STATUS).unwrap();
        Observer { _node: node, truth, steps, status }
    }

    fn truth_for(&self, d: Duration) -> Vec<SimTruth> {
        let t0 = Instant::now();
        let mut v = Vec::new();
        while t0.elapsed() < d {
            while let Ok(Some(s)) = self.truth.receive() {
                v.push(*s);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        v
    }
}

#[test]
fn moves_complete_swing_free_through_separate_processes() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = Stack::start("mv");
    let v = json(&stack.args(&["status", "--json"]));
    let pids: Vec<u64> = v["processes"].as_array().unwrap().iter().map(|p| p["pid"].as_u64().unwrap()).collect();
    assert_eq!(pids.len(), 3, "hal, estimator, planner: {v}");
    let mut uniq = pids.clone();
    uniq.sort();
    uniq.dedup();
    assert_eq!(uniq.len(), 3, "separate processes");
    assert!(!pids.contains(&v["supervisor_pid"].as_u64().unwrap()));
    json(&stack.args(&["reset", "--json"]));
    // Live planner parameters: typed, validated, refused values name the range.
    let set = json(&stack.args(&["param", "set", "tension_margin_n", "0.06", "--json"]));
    assert_eq!(set["value"], 0.06);
    let got = json(&stack.args(&["param", "get", "planner.tension_margin_n", "--json"]));
    assert_eq!(got["value"], 0.06);
    let bad = cbrc(&stack.args(&["param", "set", "swing_max_rad", "5"]));
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("(0, 0.6]"));
    let obs = Observer::new(&stack.instance);
    // Short moves and long diagonals. This VM loses its CPU for tens to hundreds of ms now
    // and then, SCHED_FIFO or not; the sim backend then executes the missed periods at their
    // own times (as an MCU executes its queue), so every move is judged, stalls or not. The
    // longest loop period of each move is printed.
    for goal in [[0.2, -0.15], [-0.3, 0.3], [0.25, 0.2], [-0.2, -0.25]] {
        let (x, y) = (goal[0].to_string(), goal[1].to_string());
        while let Ok(Some(_)) = obs.status.receive() {}
        let m = json(&stack.args(&["move", "--x", &x, "--y", &y, "--wait", "--json"]));
        assert_eq!(m["accepted"], true);
        assert_eq!(m["final_state"], "idle");
        // The longest HAL loop period during the move (its status every 100 ms).
        let mut stall_ns = 0u64;
        while let Ok(Some(st)) = obs.status.receive() {
            stall_ns = stall_ns.max(st.jitter_max_ns);
        }
        // The 5 s after the motion: residual swing and position error on the simulator's truth
        // (what arrived during the motion is dropped first).
        while let Ok(Some(_)) = obs.truth.receive() {}
        let window = obs.truth_for(Duration::from_secs(5));
        assert!(window.len() > 3000, "truth at the control rate: {}", window.len());
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for s in &window {
            for k in 0..2 {
                lo[k] = lo[k].min(s.load_pos_m[k]);
                hi[k] = hi[k].max(s.load_pos_m[k]);
            }
        }
        let rest = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
        let residual =
            window.iter().map(|s| (s.load_pos_m[0] - rest[0]).hypot(s.load_pos_m[1] - rest[1])).fold(0.0, f64::max);
        let pos_error = (rest[0] - goal[0]).hypot(rest[1] - goal[1]);
        eprintln!(
            "move to {goal:?}: residual swing {:.3} mm, position error {:.3} mm, longest loop deviation {:.1} ms",
            residual * 1e3,
            pos_error * 1e3,
            stall_ns as f64 * 1e-6
        );
        // The stack's targets.
        assert!(residual <= 2e-3, "residual swing {residual} m");
        assert!(pos_error <= 1e-3, "position error {pos_error} m");
        assert_eq!(window.last().unwrap().lost_steps, [0, 0]);
    }
}

#[test]
fn estop_is_honoured_within_one_control_period() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = Stack::start("es");
    json(&stack.args(&["reset", "--json"]));
    let obs = Observer::new(&stack.instance);
    let m = json(&stack.args(&["move", "--x", "-0.3", "--y", "0.3", "--json"]));
    assert_eq!(m["accepted"], true);
    std::thread::sleep(Duration::from_millis(700));
    while let Ok(Some(_)) = obs.steps.receive() {}
    let sent = Instant::now();
    json(&stack.args(&["estop", "--json"]));
    let took = sent.elapsed();
    // Every steps message from the first one in EStop on has the same step position.
    let mut after: Vec<HalSteps> = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(300) {
        while let Ok(Some(s)) = obs.steps.receive() {
            if s.hal_state == HalState::EStop as u64 || !after.is_empty() {
                after.push(*s);
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    assert!(after.len() > 100, "steps after the e-stop: {}", after.len());
    assert!(after.iter().all(|s| s.steps == after[0].steps && s.hal_state == HalState::EStop as u64));
    eprintln!("e-stop command round trip {:?}", took);
    let refused = cbrc(&stack.args(&["move", "--x", "0", "--y", "0"]));
    assert_eq!(refused.status.code(), Some(2), "a move after an e-stop is refused");
    // Halted at speed, steppers can slip: the reset says so, once.
    let r = json(&stack.args(&["reset", "--json"]));
    assert!(r.to_string().contains("e-stopped in motion: steps may be lost"), "{r}");
    let r = json(&stack.args(&["reset", "--json"]));
    assert!(!r.to_string().contains("e-stopped in motion"), "{r}");
}

#[test]
fn a_killed_planner_brings_the_load_to_rest_and_is_restarted() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = Stack::start("pk");
    json(&stack.args(&["reset", "--json"]));
    let obs = Observer::new(&stack.instance);
    let planner = stack.pid_of("cbrc-planner");
    json(&stack.args(&["move", "--x", "0.3", "--y", "0.3", "--json"]));
    std::thread::sleep(Duration::from_millis(500));
    // SAFETY: killing the planner child of the stack under test.
    unsafe { libc::kill(planner as libc::pid_t, libc::SIGKILL) };
    while let Ok(Some(_)) = obs.truth.receive() {}
    let truth = obs.truth_for(Duration::from_secs(4));
    // The HAL braked within its limits and holds: its commanded steps no longer change.
    let mut steps = Vec::new();
    while let Ok(Some(s)) = obs.steps.receive() {
        steps.push(*s);
    }
    let tail = &steps[steps.len().saturating_sub(200)..];
    assert!(tail.iter().all(|s| s.steps == tail[0].steps && s.hal_state == HalState::Idle as u64), "at rest and idle");
    let last = truth.last().unwrap();
    assert!(last.omega_rad_s.iter().all(|w| w.abs() < 0.05), "drums at rest: {:?}", last.omega_rad_s);
    let max_swing = truth.iter().map(|s| s.swing_rad[0].hypot(s.swing_rad[1])).fold(0.0, f64::max);
    let min_tension = truth.iter().flat_map(|s| s.tensions_n).fold(f64::INFINITY, f64::min);
    eprintln!("planner killed: max swing {max_swing:.4} rad, min tension {min_tension:.3} N while braking");
    assert!(max_swing < 0.3, "swing bounded: {max_swing}");
    wait_restarted(&stack, "cbrc-planner", planner);
}

/// Tester's findings (2026-12-28): a live change (`cbrc param set swing_max_rad 0.1`) was lost
/// when the supervisor restarted a dead planner (it planned with the configuration's limits
/// again, and nothing said so); the restarted planner's plan ids began at 1 again; and `status
/// --json` showed the HAL's `plan_id` 0 right after plan 1 had run. Now the planner resumes its
/// run's state (`cbrc-<instance>.planner.json`) and says so, plan ids go on, a stale state of an
/// earlier run is not resumed, `cbrc down` leaves none, and the HAL's field is
/// `running_plan_id` (0 when no plan runs).
#[test]
fn live_parameters_and_plan_ids_survive_a_planner_restart() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let tag = "ps";
    let instance = common::instance_name(tag);
    let state = common::runtime_file(&instance, "planner.json");
    // What an earlier run of this instance left (its supervisor killed): not resumed.
    std::fs::write(
        &state,
        format!(r#"{{"instance":"{instance}","revision":7,"last_plan_id":41,"params":{{"swing_max_rad":"0.05"}}}}"#),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let err_file = dir.path().join("up.err");
    let stack = Stack::start_logged(tag, &[], &err_file);
    let default = PlannerParams::default().swing_max_rad;
    assert_eq!(json(&stack.args(&["param", "get", "swing_max_rad", "--json"]))["value"], default);
    json(&stack.args(&["reset", "--json"]));
    json(&stack.args(&["param", "set", "swing_max_rad", "0.1", "--json"]));
    assert!(state.exists(), "no {}", state.display());
    let m = json(&stack.args(&["move", "--x", "0.1", "--y", "0.1", "--wait", "--json"]));
    assert_eq!(m["plan_id"], 1, "{m}");
    let v = json(&stack.args(&["status", "--json"]));
    assert_eq!(v["last_plan"]["plan_id"], 1, "{v}");
    assert_eq!(v["hal"]["running_plan_id"], 0, "idle after the plan: {v}");
    assert!(v["hal"].get("plan_id").is_none(), "{v}");

    let planner = stack.pid_of("cbrc-planner");
    // SAFETY: killing the planner child of the stack under test.
    unsafe { libc::kill(planner as libc::pid_t, libc::SIGKILL) };
    wait_restarted(&stack, "cbrc-planner", planner);
    let got = json_when_up(&stack.args(&["param", "get", "swing_max_rad", "--json"]));
    assert_eq!(got["value"], 0.1, "the operator's value after the restart: {got}");
    let m = json_when_up(&stack.args(&["move", "--x", "-0.1", "--y", "0.05", "--wait", "--json"]));
    assert_eq!(m["plan_id"], 2, "plan ids go on after a restart: {m}");
    drop(stack);
    let err = std::fs::read_to_string(&err_file).unwrap();
    let resumed: Vec<&str> =
        err.lines().filter(|l| l.contains("cbrc-planner: instance") && l.contains("ready")).collect();
    assert_eq!(resumed.len(), 2, "{err}");
    assert!(!resumed[0].contains("resumed"), "a fresh start resumes nothing: {}", resumed[0]);
    assert!(
        resumed[1].contains("resumed the saved parameters")
            && resumed[1].contains("swing_max_rad = 0.1")
            && resumed[1].contains("plan ids continue after 1"),
        "{}",
        resumed[1]
    );
    assert!(!state.exists(), "{} left after cbrc down", state.display());
}

#[test]
fn commands_without_a_stack_fail_clearly() {
    for args in [&["status"][..], &["move", "--x", "0", "--y", "0"], &["estop"], &["down"]] {
        let mut a = args.to_vec();
        a.extend(["--instance", "e2enostack"]);
        let out = cbrc(&a);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{a:?}: {err}");
        assert!(err.contains("no stack is running for instance e2enostack"), "{a:?}: {err}");
    }
    let out = cbrc(&["move", "--x", "0", "--y", "0", "--mode", "fast", "--instance", "e2enostack"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("allowed swing-free"));
}

#[test]
fn a_killed_estimator_blocks_moves_until_it_is_back_and_a_killed_hal_restarts_where_it_was_unverified() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = Stack::start("ek");
    json(&stack.args(&["reset", "--json"]));
    // Estimator killed: a move right after is refused for want of estimates ...
    let est = stack.pid_of("cbrc-estimator");
    // SAFETY: killing the estimator child of the stack under test.
    unsafe { libc::kill(est as libc::pid_t, libc::SIGKILL) };
    std::thread::sleep(Duration::from_millis(350));
    let out = cbrc(&stack.args(&["move", "--x", "0.1", "--y", "0.1"]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("estimate"), "{err}");
    // ... and accepted once the supervisor has restarted it and estimates flow again.
    let t0 = Instant::now();
    loop {
        let out = cbrc(&stack.args(&["move", "--x", "0.1", "--y", "0.1", "--wait", "--json"]));
        if out.status.success() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(15),
            "moves still refused: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(300));
    }
    // HAL killed at (0.1, 0.1): restarted by the supervisor at the counts the previous HAL
    // published (the simulated crane where it was, not at the origin), in fault
    // POSITION_UNVERIFIED; moves refused until a reset, whose reply says what it assumes.
    let obs = Observer::new(&stack.instance);
    let before = kill_hal_and_wait_unverified(&stack, &obs, Duration::from_secs(15));
    while let Ok(Some(_)) = obs.truth.receive() {}
    let truth = obs.truth_for(Duration::from_millis(200));
    let at = truth.last().expect("sim/truth of the restarted HAL").load_pos_m;
    assert!((at[0] - 0.1).abs() < 0.01 && (at[1] - 0.1).abs() < 0.01, "the simulated crane restarted at {at:?}");
    let out = cbrc(&stack.args(&["move", "--x", "0", "--y", "0"]));
    assert_eq!(out.status.code(), Some(2), "a HAL in fault refuses: {}", String::from_utf8_lossy(&out.stderr));
    let r = json(&stack.args(&["reset", "--json"]));
    let said = r["message"].as_str().unwrap();
    assert!(said.contains(&format!("assumed at the last step counts {},{}", before[0], before[1])), "{r}");
    let m = json(&stack.args(&["move", "--x", "0", "--y", "0", "--wait", "--json"]));
    assert_eq!(m["final_state"], "idle");
}

/// A HAL stopped for 2.5 s (SIGSTOP; a tester's stack) resumes with `hal/steps` about 1.5 s
/// after its last (it runs at most 1 s of the missed periods), more than the filter
/// integrates. The estimator refused that step and, its time left before the gap, every later
/// one: no estimate again, every move refused ("state estimate is 2125 ms old", growing) until
/// the estimator was killed. Now the same estimator process starts its filter again there,
/// says so once on stderr, and a move is accepted within seconds; the log's replay makes the
/// same restart and reproduces every recorded estimate.
#[test]
fn a_stalled_hal_does_not_stop_the_estimator_for_good() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("stall.mcap");
    let err_file = dir.path().join("up.err");
    let stack = Stack::start_logged("gap", &["--record", log.to_str().unwrap()], &err_file);
    json(&stack.args(&["reset", "--json"]));
    let m = json(&stack.args(&["move", "--x", "0.1", "--y", "0.05", "--wait", "--json"]));
    assert_eq!(m["final_state"], "idle", "{m}");
    let (hal, est) = (stack.pid_of("cbrc-hal") as libc::pid_t, stack.pid_of("cbrc-estimator"));
    /// Continues the stopped HAL however the test ends (a stopped HAL ignores `cbrc down`).
    struct Continue(libc::pid_t);
    impl Drop for Continue {
        fn drop(&mut self) {
            // SAFETY: continuing the HAL child of the stack under test.
            unsafe { libc::kill(self.0, libc::SIGCONT) };
        }
    }
    {
        let _cont = Continue(hal);
        // SAFETY: stopping the HAL child of the stack under test (continued on drop).
        assert_eq!(unsafe { libc::kill(hal, libc::SIGSTOP) }, 0);
        std::thread::sleep(Duration::from_millis(2500));
    }
    // Estimates flow again, as fresh as the HAL's steps (a move right after the stall can be
    // accepted either way, from the estimates of the periods the HAL ran first on resuming).
    let node = cbrc_ipc::node(&format!("e2e-gap-{}", std::process::id())).unwrap();
    let states = cbrc_ipc::subscriber::<EstimatorState>(&node, &stack.instance, topic::ESTIMATOR_STATE).unwrap();
    let steps = cbrc_ipc::subscriber::<HalSteps>(&node, &stack.instance, topic::HAL_STEPS).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let t0 = Instant::now();
    loop {
        let (mut state_t, mut steps_t) = (0u64, 0u64);
        let t1 = Instant::now();
        while t1.elapsed() < Duration::from_millis(300) {
            while let Ok(Some(s)) = states.receive() {
                state_t = state_t.max(s.t_ns);
            }
            while let Ok(Some(s)) = steps.receive() {
                steps_t = steps_t.max(s.t_ns);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        if steps_t > 0 && state_t + 250_000_000 >= steps_t {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no fresh estimate 10 s after the stall: {}",
            if state_t == 0 {
                "none at all".to_string()
            } else {
                format!("the last is {} ms older than the HAL's steps", steps_t.saturating_sub(state_t) / 1_000_000)
            }
        );
    }
    // This process's ports go before the stack's check that nothing of it is left.
    drop((states, steps, node));
    let t0 = Instant::now();
    let mut last_err = String::new();
    loop {
        let out = cbrc(&stack.args(&["move", "--x", "0", "--y", "0", "--wait", "--json"]));
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            assert_eq!(v["final_state"], "idle", "{v}");
            break;
        }
        last_err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(t0.elapsed() < Duration::from_secs(20), "moves still refused 20 s after the stall: {last_err}");
        std::thread::sleep(Duration::from_millis(300));
    }
    eprintln!("a move done {:.1} s after fresh estimates (last refusal: {last_err:?})", t0.elapsed().as_secs_f64());
    let status = json(&stack.args(&["status", "--json"]));
    let e = status["processes"].as_array().unwrap().iter().find(|p| p["name"] == "cbrc-estimator").unwrap().clone();
    assert_eq!((e["pid"].as_u64(), e["restarts"].as_u64()), (Some(est as u64), Some(0)), "not restarted: {status}");
    drop(stack);
    let err = std::fs::read_to_string(&err_file).unwrap();
    assert_eq!(err.matches("cbrc-estimator: hal/steps resumed").count(), 1, "said once: {err}");
    let r = json(&["replay", log.to_str().unwrap(), "--json"]);
    assert_eq!(r["gap_resets"], 1, "{r}");
    let vs = &r["vs_recorded"];
    assert!(vs["compared"].as_u64().unwrap() > 1000, "{r}");
    assert_eq!(vs["identical"], vs["compared"], "the replay reproduces the online estimates: {r}");
}

/// `cbrc bench ipc` without the stack run (`--jitter-s 0`): the latency of both modes and the
/// machine's floor under them, as JSON with ordered percentiles; bad arguments refused.
#[test]
fn bench_ipc_reports_latency_and_the_machine_floor() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let v = json(&["bench", "ipc", "--messages", "300", "--jitter-s", "0", "--json"]);
    for mode in ["busy", "event"] {
        let l = &v["latency_us"][mode];
        let (p50, p99, p999) = (l["p50"].as_f64().unwrap(), l["p99"].as_f64().unwrap(), l["p999"].as_f64().unwrap());
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= p999, "{mode}: {l}");
    }
    let m = &v["machine"];
    let w = &m["timer_wake_us"];
    let (p50, p99, max) = (w["p50"].as_f64().unwrap(), w["p99"].as_f64().unwrap(), w["max"].as_f64().unwrap());
    assert!(p50 > 0.0 && p50 <= p99 && p99 <= max, "{w}");
    let share = m["spin_windows_gap_over_50us_percent"].as_f64().unwrap();
    assert!((0.0..=100.0).contains(&share), "{m}");
    assert!(!m["kernel"].as_str().unwrap().is_empty(), "{m}");
    assert!(v["loop_jitter_us"].is_null());
    let bad = cbrc(&["bench", "ipc", "--messages", "5"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--messages must be 100 to 1000000"));
}

/// Ctrl-C in a terminal signals the whole foreground process group. The supervisor's
/// processes have groups of their own, so it reaches `cbrc up` alone, which stops them in
/// order during a move: the HAL brakes to rest before the recorder finishes, so the log ends
/// idle (signalled together, the recorder used to finish first and the log ended mid-brake).
/// Nothing is restarted or left.
#[test]
fn ctrl_c_to_the_process_group_stops_the_stack_in_order() {
    use std::io::Read;
    use std::os::unix::process::CommandExt;
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let instance = format!("e2e{}ctrlc", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("ctrlc.mcap");
    let mut up = std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["up", "--instance", &instance, "--record", log.to_str().unwrap()])
        .process_group(0)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start cbrc up");
    let t0 = Instant::now();
    while !cbrc(&["status", "--json", "--instance", &instance]).status.success() {
        assert!(t0.elapsed() < Duration::from_secs(30), "stack {instance} did not come up");
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_millis(1500));
    assert!(cbrc(&["reset", "--instance", &instance]).status.success());
    assert!(cbrc(&["move", "--instance", &instance, "--x", "0.15", "--y", "0.1"]).status.success());
    std::thread::sleep(Duration::from_millis(700));
    // SAFETY: signalling the process group of our own child (it leads it).
    unsafe { libc::kill(-(up.id() as libc::pid_t), libc::SIGINT) };
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = up.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "cbrc up still running after Ctrl-C");
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut err = String::new();
    up.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert!(status.success(), "{status}: {err}");
    assert!(!err.contains("restarting"), "{err}");
    assert!(err.contains("cbrc up: stopped"), "{err}");
    assert!(err.contains("moving -> stopping") && err.contains("stopping -> idle"), "{err}");
    assert!(cbrc_ipc::services_of(&instance).is_empty(), "services of {instance} left");
    // The log holds the braking: its last HAL status is idle.
    let csv = dir.path().join("status.csv");
    let out = cbrc(&["log", "export", log.to_str().unwrap(), "--topic", "hal/status", "-o", csv.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let state = header.iter().position(|h| *h == "state").unwrap();
    let last: Vec<&str> = text.lines().last().unwrap().split(',').collect();
    assert_eq!(last[state], (HalState::Idle as u64).to_string(), "last hal/status: {text}");
}

/// Two `cbrc up` of one instance started together: one runs the stack, the other refuses
/// (exit 2, naming the instance); one HAL on the instance's topics, not two. `cbrc down` then
/// leaves nothing, not even the lock file.
#[test]
fn two_supervisors_of_one_instance_started_together_run_one_stack() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let instance = format!("e2e{}twice", std::process::id());
    // Each one's stderr to a file (the winner's processes write there for as long as they run).
    let dir = tempfile::tempdir().unwrap();
    let spawn = |i: usize| {
        std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
            .args(["up", "--quiet", "--instance", &instance])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(dir.path().join(format!("up{i}.err"))).unwrap())
            .spawn()
            .expect("start cbrc up")
    };
    let mut ups = [spawn(0), spawn(1)];
    // The loser exits at once; the winner runs until `cbrc down`.
    let t0 = Instant::now();
    let loser = loop {
        if let Some(i) = (0..2).find(|&i| ups[i].try_wait().unwrap().is_some()) {
            break i;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "neither cbrc up refused");
        std::thread::sleep(Duration::from_millis(20));
    };
    let code = ups[loser].wait().unwrap().code();
    let err = std::fs::read_to_string(dir.path().join(format!("up{loser}.err"))).unwrap();
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("already running") && err.contains(&instance), "{err}");
    let winner = 1 - loser;
    let t0 = Instant::now();
    loop {
        let out = cbrc(&["status", "--json", "--instance", &instance]);
        if out.status.success() && serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()["hal"].is_object()
        {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "the stack did not come up");
        std::thread::sleep(Duration::from_millis(200));
    }
    let hals = std::process::Command::new("pgrep").args(["-f", &format!("cbrc-hal --instance {instance}")]).output();
    let hals = String::from_utf8_lossy(&hals.unwrap().stdout).lines().count();
    assert_eq!(hals, 1, "HAL processes on {instance}");
    // `cbrc down` waits for the supervisor to be gone, so this process reaps it meanwhile.
    let down = std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["down", "--instance", &instance])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    assert!(ups[winner].wait().unwrap().success());
    let down = down.wait_with_output().unwrap();
    assert!(down.status.success(), "{}", String::from_utf8_lossy(&down.stderr));
    assert!(cbrc_ipc::services_of(&instance).is_empty(), "services of {instance} left");
    let lock = std::env::var_os("XDG_RUNTIME_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(std::env::temp_dir)
        .join(format!("cbrc-{instance}.lock"));
    assert!(!lock.exists(), "{} left", lock.display());
}

/// A recorder that dies under `cbrc up --record FILE` is restarted into `STEM-restart1.mcap`
/// beside FILE (FILE exists, and a log is never replaced): recording goes on, and both files
/// read back (the first unfinished, as a killed recorder leaves it). Tester's findings
/// (2026-12-28): the second file had no `planner/params` (published only at the planner's
/// start), and the recorder's ready file was left after `cbrc down`. The planner now publishes
/// every parameter again for a new subscriber; no ready file is left.
#[test]
fn a_killed_recorder_continues_the_log_in_a_new_file() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.mcap");
    let stack = Stack::start_with("rec", &["--record", log.to_str().unwrap()]);
    let ready = common::runtime_file(&stack.instance, "recorder-ready");
    json(&stack.args(&["param", "set", "tension_margin_n", "0.06", "--json"]));
    let status = json(&["status", "--json", "--instance", &stack.instance]);
    let pid = status["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "cbrc-recorder")
        .and_then(|p| p["pid"].as_u64())
        .unwrap_or_else(|| panic!("no recorder in {status}"));
    // SAFETY: killing a process of this test's stack.
    unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
    let next = dir.path().join("run-restart1.mcap");
    let t0 = Instant::now();
    while !next.exists() {
        assert!(t0.elapsed() < Duration::from_secs(20), "no {} after the recorder was killed", next.display());
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(1500));
    drop(stack); // `cbrc down`: the restarted recorder finishes its file
    let first = cbrc(&["log", "info", log.to_str().unwrap(), "--json"]);
    let first: serde_json::Value = serde_json::from_slice(&first.stdout).unwrap();
    assert_eq!(first["complete"], false, "{first}");
    let second = json(&["log", "info", next.to_str().unwrap(), "--json"]);
    assert_eq!(second["complete"], true, "{second}");
    assert!(second["messages"].as_u64().unwrap() > 1000, "{second}");
    assert!(!ready.exists(), "{} left after cbrc down", ready.display());
    // The restarted recorder's log has every parameter, the live change's value last.
    let mut params = std::collections::BTreeMap::new();
    cbrc_recorder::for_each_message(&next, |m| {
        if m.topic.ends_with("/planner/params") {
            let p: ParamRecord = cbrc_recorder::decode(m.data).map_err(|e| e.to_string())?;
            params.insert(get_text(&p.name), (p.value, p.revision));
        }
        Ok(())
    })
    .unwrap();
    let names: Vec<&str> = params.keys().map(String::as_str).collect();
    let mut all = PlannerParams::NAMES.to_vec();
    all.sort();
    assert_eq!(names, all, "planner/params in {}", next.display());
    assert_eq!(params["tension_margin_n"], (0.06, 1), "{params:?}");
}

/// SIGTERM to `cbrc demo` alone (as `kill` or a service manager sends it) also stops the
/// stack it started: its `cbrc up` gets SIGTERM when the demo dies (it kept running, with
/// its four processes, adopted by init).
#[test]
fn a_terminated_demo_leaves_no_stack_behind() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut demo = std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .arg("demo")
        .current_dir(dir.path())
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start cbrc demo");
    let instance = format!("demo{}", demo.id());
    let t0 = Instant::now();
    while cbrc_ipc::services_of(&instance).is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(30), "the demo's stack did not come up");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(1000));
    // SAFETY: signalling our own child.
    unsafe { libc::kill(demo.id() as libc::pid_t, libc::SIGTERM) };
    let _ = demo.wait();
    let t0 = Instant::now();
    while !cbrc_ipc::services_of(&instance).is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(30), "the demo's stack {instance} still runs");
        std::thread::sleep(Duration::from_millis(100));
    }
    // (This asked `pgrep -f "--instance X"`, which took the pattern for an option and matched
    // nothing, whatever ran.) A process may still be on its way out when its services are gone
    // (its ports are dropped before it flushes its stderr logger, up to 2 s): it must be gone
    // within 15 s, not at once (a check at once failed once in five full runs under load).
    let t0 = Instant::now();
    let mut left = processes_of(&instance);
    while !left.is_empty() && t0.elapsed() < Duration::from_secs(15) {
        std::thread::sleep(Duration::from_millis(100));
        left = processes_of(&instance);
    }
    assert!(left.is_empty(), "processes left 15 s after the demo's services: {left}");
}

/// Tester's finding (2026-12-24): with `--backend serial-emu` the supervisor did not watch the
/// emulator: killed, it left the HAL faulted for ever and `status` listed everything running.
/// The emulator is listed now, and its end stops the stack, saying so, exit 1.
#[test]
fn a_dead_emulated_mcu_stops_the_stack() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let instance = format!("e2e{}emu", std::process::id());
    let mut up = std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["up", "--quiet", "--backend", "serial-emu", "--instance", &instance])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let pids = loop {
        let out = cbrc(&["status", "--json", "--instance", &instance]);
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            if v["hal"].is_object() {
                break v["processes"].as_array().unwrap().clone();
            }
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "stack {instance} did not come up");
        std::thread::sleep(Duration::from_millis(200));
    };
    let emu = pids.iter().find(|p| p["name"] == "cbrc-mcu-emu").expect("the emulator is listed");
    assert_eq!(emu["alive"], true);
    // SAFETY: killing a process of this test's stack.
    unsafe { libc::kill(emu["pid"].as_u64().unwrap() as i32, libc::SIGKILL) };
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = up.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(20) {
            let _ = cbrc(&["down", "--instance", &instance]);
            let _ = up.kill();
            panic!("cbrc up went on without its MCU");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut err = String::new();
    std::io::Read::read_to_string(&mut up.stderr.take().unwrap(), &mut err).unwrap();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains("cbrc-mcu-emu exited") && err.contains("the emulated MCU is gone; stopping the stack"),
        "{err}"
    );
    for p in &pids {
        let pid = p["pid"].as_u64().unwrap() as i32;
        // SAFETY: probing a pid.
        assert!(unsafe { libc::kill(pid, 0) } != 0, "{} (pid {pid}) left running", p["name"]);
    }
    assert!(cbrc_ipc::services_of(&instance).is_empty(), "services of {instance} left");
}

/// Live tester's findings (2026-12-24): two moves sent together were both accepted and only the
/// second ran; `move --wait` said "done", exit 0, for a move a `stop` cut short; a refused plan
/// left `status` showing the previous plan as infeasible. Now the second move is refused, a
/// stopped move is a failure (exit 1), and status says the last request was refused.
#[test]
fn moves_sent_together_stopped_moves_and_refused_plans_are_reported_as_they_are() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = Stack::start("mt");
    json(&stack.args(&["reset", "--json"]));
    let spawn = |x: &str, y: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
            .args(stack.args(&["move", "--x", x, "--y", y, "--json"]))
            .output()
    };
    let (a, b) = std::thread::scope(|s| {
        let a = s.spawn(|| spawn("0.15", "0.1").unwrap());
        let b = s.spawn(|| spawn("-0.15", "-0.1").unwrap());
        (a.join().unwrap(), b.join().unwrap())
    });
    let accepted = [&a, &b].iter().filter(|o| o.status.success()).count();
    assert_eq!(accepted, 1, "one of two moves sent together runs:\n{a:?}\n{b:?}");
    let refused = if a.status.success() { &b } else { &a };
    assert_eq!(refused.status.code(), Some(2), "{refused:?}");
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("has not started yet") || err.contains("the HAL is in state moving"), "{err}");
    // Back at rest, then a move cut short by a stop.
    let t0 = Instant::now();
    while json(&stack.args(&["status", "--json"]))["hal"]["state"] != "idle" {
        assert!(t0.elapsed() < Duration::from_secs(20), "the first move never ended");
        std::thread::sleep(Duration::from_millis(100));
    }
    let mv = std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(stack.args(&["move", "--x", "-0.25", "--y", "-0.25", "--wait"]))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(900));
    json(&stack.args(&["stop", "--json"]));
    let out = mv.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("was stopped before its goal"), "{err}");
    // A move the planner refuses: status shows no plan for it, and keeps the last plan made
    // (the one stopped above).
    json(&stack.args(&["param", "set", "swing_max_rad", "1e-9", "--json"]));
    let out = cbrc(&stack.args(&["move", "--x", "0.2", "--y", "0.2"]));
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    // Refused by the planning itself, not for the plan before it (which ran and was stopped:
    // a plan the HAL has taken is not pending, however soon the next request comes).
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("has not started yet"), "{err}");
    let v = json(&stack.args(&["status", "--json"]));
    assert_eq!(v["last_plan"]["last_request_refused"], true, "{v}");
    assert_eq!(v["last_plan"]["feasible"], true, "{v}");
    assert_eq!(v["last_plan"]["plan_id"], 2, "{v}");
    let text = String::from_utf8_lossy(&cbrc(&stack.args(&["status"])).stdout).into_owned();
    assert!(text.contains("last move request: refused by the planner"), "{text}");
}

/// Live tester's finding (2026-12-24): after `kill -9` of `cbrc up` its processes stopped, but
/// `status` and `down` only said to remove the state file by hand. `down` removes it now.
#[test]
fn down_clears_the_state_of_a_killed_supervisor() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut stack = Stack::start("kd");
    let v = json(&stack.args(&["status", "--json"]));
    let supervisor = v["supervisor_pid"].as_u64().unwrap() as i32;
    let pids: Vec<i32> = v["processes"].as_array().unwrap().iter().map(|p| p["pid"].as_u64().unwrap() as i32).collect();
    // SAFETY: killing the supervisor this test started.
    unsafe { libc::kill(supervisor, libc::SIGKILL) };
    stack.reap_supervisor();
    let t0 = Instant::now();
    // SAFETY: probing pids.
    while pids.iter().any(|&p| unsafe { libc::kill(p, 0) } == 0) {
        assert!(t0.elapsed() < Duration::from_secs(10), "the stack's processes outlived their supervisor");
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = cbrc(&stack.args(&["status"]));
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("`cbrc down` removes"), "{out:?}");
    let v = json(&stack.args(&["down", "--json"]));
    assert_eq!(v["supervisor_had_died"], true, "{v}");
    // Nothing of the killed run is left beside the state file, its lock neither.
    for ext in ["lock", "planner.json", "recorder-ready"] {
        let f = common::runtime_file(&stack.instance, ext);
        assert!(!f.exists(), "{} left", f.display());
    }
    let out = cbrc(&stack.args(&["status"]));
    assert!(String::from_utf8_lossy(&out.stderr).contains("start one with cbrc up"), "{out:?}");
}

/// A `cbrc-planner` alone, fed by this test's `hal/steps` and `estimator/state`: stopped (SIGTERM,
/// then SIGKILL) on drop, panic or not.
struct LonePlanner(std::process::Child);

impl Drop for LonePlanner {
    fn drop(&mut self) {
        // SAFETY: signalling the child this test started.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Tester's finding: with the estimator's position NaN and OUT_OF_RANGE flagged, `cbrc move`
/// was planned and answered `done` (a NaN swing failed the significance test and was taken as
/// "no swing"). The planner now refuses, naming why, while the estimate cannot be trusted; and
/// plans again once it can.
#[test]
fn the_planner_refuses_moves_while_the_estimate_cannot_be_trusted() {
    use cbrc_shm_schema::{command, Command, CommandReply, EstimatorState};
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let instance = common::instance_name("pe");
    let node = cbrc_ipc::node(&format!("e2e-planner-feed-{}", std::process::id())).unwrap();
    let pub_steps = cbrc_ipc::publisher::<HalSteps>(&node, &instance, topic::HAL_STEPS).unwrap();
    let pub_est = cbrc_ipc::publisher::<EstimatorState>(&node, &instance, topic::ESTIMATOR_STATE).unwrap();
    let planner = LonePlanner(
        std::process::Command::new(env!("CARGO_BIN_EXE_cbrc-planner"))
            .args(["--instance", &instance])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap(),
    );
    let p =
        cbrc_planner::Planner::new(&cbrc_model::config::CraneConfig::prototype(), PlannerParams::default()).unwrap();
    let alpha = [cbrc_model::config::Axis::X, cbrc_model::config::Axis::Y]
        .map(|a| p.model().axis(a).alpha_of(0.0, "start").unwrap());
    let steps = HalSteps { commanded_alpha_rad: alpha, hal_state: HalState::Idle as u64, ..Default::default() };
    // Sends a move to (0.1, 0.05) with the estimate `est`, fed every 5 ms until the reply.
    let ask = |est: EstimatorState, id: u64| -> CommandReply {
        let t0 = Instant::now();
        let mut client = None;
        let mut pending = None;
        loop {
            let _ = pub_steps.send_copy(HalSteps { t_ns: cbrc_hal::timing::monotonic_ns(), ..steps });
            let _ = pub_est.send_copy(EstimatorState { t_ns: cbrc_hal::timing::monotonic_ns(), ..est });
            if client.is_none() && t0.elapsed() > Duration::from_millis(300) {
                client = cbrc_ipc::command_client(&node, &instance, topic::CMD_PLANNER).ok();
            }
            if let (Some(c), None) = (&client, &pending) {
                let cmd = Command { kind: command::MOVE, request_id: id, x_m: 0.1, y_m: 0.05, ..Default::default() };
                pending = c.send_copy(cmd).ok();
            }
            if let Some(Ok(Some(r))) = pending.as_ref().map(|p| p.receive()) {
                return *r;
            }
            assert!(t0.elapsed() < Duration::from_secs(30), "no reply from the planner");
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    let good = EstimatorState { alpha_rad: alpha, ..Default::default() };
    let flagged = EstimatorState { flags: cbrc_estimator::stream::flag::OUT_OF_RANGE, ..good };
    let r = ask(flagged, 1);
    assert_eq!(r.accepted, 0, "{}", get_text(&r.text));
    assert!(get_text(&r.text).contains("OUT_OF_RANGE"), "{}", get_text(&r.text));
    let mut nan = EstimatorState { flags: cbrc_estimator::stream::flag::OUT_OF_RANGE, ..good };
    nan.load_pos_m = [f64::NAN; 2];
    nan.swing_rad = [f64::NAN; 2];
    let r = ask(nan, 2);
    assert_eq!(r.accepted, 0, "{}", get_text(&r.text));
    assert!(get_text(&r.text).contains("not valid (load_pos_m is NaN)"), "{}", get_text(&r.text));
    // NaN swing alone (flags clear): never read as "no swing".
    let mut swing = good;
    swing.swing_rate_rad_s[1] = f64::NAN;
    let r = ask(swing, 3);
    assert_eq!(r.accepted, 0, "{}", get_text(&r.text));
    assert!(get_text(&r.text).contains("swing_rate_rad_s is NaN"), "{}", get_text(&r.text));
    let r = ask(EstimatorState { flags: cbrc_estimator::stream::flag::STEP_LOSS_SUSPECTED_X, ..good }, 4);
    assert_eq!(r.accepted, 0, "{}", get_text(&r.text));
    assert!(get_text(&r.text).contains("step loss on axis x"), "{}", get_text(&r.text));
    // A valid estimate plans.
    let r = ask(good, 5);
    assert_eq!(r.accepted, 1, "{}", get_text(&r.text));
    drop(planner);
    drop((pub_steps, pub_est, node));
    assert!(cbrc_ipc::services_of(&instance).is_empty(), "services of {instance} left");
}

/// Tester's finding: with the serial backend, a HAL killed at (0.15, 0.15) was restarted with
/// its step counts at the origin while the crane stood at 0.15, 0.15, with no fault; the
/// estimator diverged and every later move was refused. The restarted HAL now counts from
/// the last counts the previous one published, in fault POSITION_UNVERIFIED until a reset
/// that says so, and moves again afterwards.
#[test]
fn a_killed_serial_hal_restarts_at_its_last_counts_unverified() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = Stack::start_with("sh", &["--backend", "serial-emu"]);
    std::thread::sleep(Duration::from_millis(1000));
    json_when_up(&stack.args(&["reset", "--json"]));
    let m = json_when_up(&stack.args(&["move", "--x", "0.15", "--y", "0.15", "--wait", "--json"]));
    assert_eq!(m["final_state"], "idle", "{m}");
    let obs = Observer::new(&stack.instance);
    let before = kill_hal_and_wait_unverified(&stack, &obs, Duration::from_secs(20));
    assert!(before[0] != 0 && before[1] != 0, "{before:?}");
    let r = json(&stack.args(&["reset", "--json"]));
    let said = r["message"].as_str().unwrap();
    assert!(said.contains(&format!("assumed at the last step counts {},{}", before[0], before[1])), "{r}");
    let m = json_when_up(&stack.args(&["move", "--x", "0", "--y", "0", "--wait", "--json"]));
    assert_eq!(m["final_state"], "idle", "{m}");
}

/// Kills the stack's HAL and waits (up to `timeout`) until the supervisor has it back in fault
/// `POSITION_UNVERIFIED`; checks that it counts from the step counts the killed HAL last
/// published, and returns them.
fn kill_hal_and_wait_unverified(stack: &Stack, obs: &Observer, timeout: Duration) -> [i64; 2] {
    std::thread::sleep(Duration::from_millis(300));
    let mut before = None;
    while let Ok(Some(s)) = obs.steps.receive() {
        before = Some(s.steps);
    }
    let before = before.expect("hal/steps of the running HAL");
    let hal = stack.pid_of("cbrc-hal");
    // SAFETY: killing the HAL child of the stack under test.
    unsafe { libc::kill(hal as libc::pid_t, libc::SIGKILL) };
    let t0 = Instant::now();
    loop {
        let v = json(&stack.args(&["status", "--json"]));
        let p = v["processes"].as_array().unwrap().iter().find(|p| p["name"] == "cbrc-hal").unwrap().clone();
        let names = v["hal"]["fault_names"].as_str().unwrap_or_default().to_string();
        if p["restarts"].as_u64() == Some(1) && p["alive"] == true && names.contains("POSITION_UNVERIFIED") {
            assert_eq!(v["hal"]["state"], "fault", "{v}");
            break;
        }
        assert!(t0.elapsed() < timeout, "HAL not back in fault POSITION_UNVERIFIED: {v}");
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_millis(500));
    let mut after = None;
    while let Ok(Some(s)) = obs.steps.receive() {
        after = Some(s.steps);
    }
    assert_eq!(after, Some(before), "the restarted HAL counts from where the previous one was");
    before
}

/// Tester's finding (2026-12-24): `cbrc up` killed (SIGKILL) during a move, every process got
/// SIGTERM at once (`PR_SET_PDEATHSIG`) and the recorder finished its file at once, while the
/// HAL was still braking: the log lost the braking. The recorder, its supervisor gone, now
/// records until the HAL has exited: the log ends where the HAL did (its last `hal/steps` and
/// `hal/status` are the last this test received live), at rest, the file complete, and nothing of
/// the instance is left running.
#[test]
fn a_killed_supervisor_s_log_holds_the_hal_s_braking_to_its_exit() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("killed.mcap");
    let err_file = dir.path().join("up.err");
    let mut stack = Stack::start_logged("ks", &["--record", log.to_str().unwrap()], &err_file);
    let status = json(&stack.args(&["status", "--json"]));
    let _guard = PidGuard::of_stack(&stack.instance, &status);
    let pid = |name: &str| {
        status["processes"].as_array().unwrap().iter().find(|p| p["name"] == name).unwrap()["pid"].as_u64().unwrap()
            as i32
    };
    let (hal, recorder) = (pid("cbrc-hal"), pid("cbrc-recorder"));
    let obs = Observer::new(&stack.instance);
    json(&stack.args(&["reset", "--json"]));
    let out = cbrc(&stack.args(&["move", "--x", "0.15", "--y", "0.1"]));
    assert!(out.status.success(), "{out:?}");
    // Moving (the planner's plan taken), then the supervisor is killed.
    let t0 = Instant::now();
    let mut last_status: Option<HalStatus> = None;
    let mut last_steps: Option<HalSteps> = None;
    loop {
        while let Ok(Some(s)) = obs.status.receive() {
            last_status = Some(*s);
        }
        if last_status.is_some_and(|s| s.state == HalState::Moving as u64) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "the HAL did not start moving: {last_status:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(400));
    let supervisor = status["supervisor_pid"].as_u64().unwrap() as i32;
    // SAFETY: killing the supervisor this test started.
    unsafe { libc::kill(supervisor, libc::SIGKILL) };
    let killed = Instant::now();
    stack.reap_supervisor();
    // Everything the HAL sends until it exits, as this process receives it.
    let mut states = Vec::new();
    while runs_for(hal, &stack.instance) {
        while let Ok(Some(s)) = obs.status.receive() {
            if states.last() != Some(&s.state) {
                states.push(s.state);
            }
            last_status = Some(*s);
        }
        while let Ok(Some(s)) = obs.steps.receive() {
            last_steps = Some(*s);
        }
        assert!(killed.elapsed() < Duration::from_secs(20), "the HAL still runs 20 s after its supervisor was killed");
        std::thread::sleep(Duration::from_millis(2));
    }
    let hal_gone = killed.elapsed();
    while let Ok(Some(s)) = obs.status.receive() {
        last_status = Some(*s);
    }
    while let Ok(Some(s)) = obs.steps.receive() {
        last_steps = Some(*s);
    }
    while runs_for(recorder, &stack.instance) {
        assert!(
            killed.elapsed() < Duration::from_secs(20),
            "the recorder still runs 20 s after its supervisor was killed"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let recorder_gone = killed.elapsed();
    eprintln!(
        "after the kill: the HAL exited in {:.3} s (states {states:?}), the recorder in {:.3} s",
        hal_gone.as_secs_f64(),
        recorder_gone.as_secs_f64()
    );
    drop(obs);
    let (last_status, last_steps) = (last_status.unwrap(), last_steps.unwrap());
    assert_eq!(last_status.state, HalState::Idle as u64, "the HAL exited at rest: states seen {states:?}");
    // Nothing of the instance runs any more.
    let t0 = Instant::now();
    while !processes_of(&stack.instance).is_empty() {
        assert!(t0.elapsed() < Duration::from_secs(10), "left running: {}", processes_of(&stack.instance));
        std::thread::sleep(Duration::from_millis(50));
    }
    // The log is complete and ends where the HAL did: at rest, with the last message it sent.
    let info = json(&["log", "info", log.to_str().unwrap(), "--json"]);
    assert_eq!(info["complete"], true, "{info}");
    let (mut log_status, mut log_steps): (Vec<HalStatus>, Option<HalSteps>) = (Vec::new(), None);
    cbrc_recorder::for_each_message(&log, |m| {
        if m.topic.ends_with("/hal/status") {
            log_status.push(cbrc_recorder::decode(m.data).map_err(|e| e.to_string())?);
        } else if m.topic.ends_with("/hal/steps") {
            let s: HalSteps = cbrc_recorder::decode(m.data).map_err(|e| e.to_string())?;
            if log_steps.is_none_or(|l| s.t_ns > l.t_ns) {
                log_steps = Some(s);
            }
        }
        Ok(())
    })
    .unwrap();
    let log_last = log_status.iter().max_by_key(|s| s.t_ns).unwrap();
    assert_eq!(log_last.state, HalState::Idle as u64, "last hal/status in the log: {log_last:?}");
    assert!(log_status.iter().any(|s| s.state == HalState::Stopping as u64), "no braking in the log");
    assert!(
        log_last.t_ns + 300_000_000 >= last_status.t_ns,
        "the log's last hal/status is {:.3} s before the HAL's last",
        (last_status.t_ns - log_last.t_ns) as f64 * 1e-9
    );
    let log_steps = log_steps.unwrap();
    assert!(
        log_steps.t_ns + 300_000_000 >= last_steps.t_ns,
        "the log's last hal/steps is {:.3} s before the HAL's last",
        (last_steps.t_ns - log_steps.t_ns) as f64 * 1e-9
    );
    let err = std::fs::read_to_string(&err_file).unwrap();
    assert!(err.contains("recording until the HAL exits"), "{err}");
    let waited: f64 = err
        .lines()
        .find_map(|l| l.strip_prefix("cbrc-recorder: the HAL exited ")?.split(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("the recorder did not see the HAL exit: {err}"));
    eprintln!("the recorder waited {waited:.2} s for the HAL");
    let v = json(&stack.args(&["down", "--json"]));
    assert_eq!(v["supervisor_had_died"], true, "{v}");
    assert_eq!(v["orphans"].as_array().map(Vec::len), Some(0), "{v}");
}

/// Tester's finding (2026-12-24): after `cbrc up` was killed, a new `cbrc up` of the instance
/// started while a process of the killed one still ran (the HAL braking, or one that cannot
/// exit): two HALs on the same services. The new one now waits for them and, with one left (a
/// HAL stopped with SIGSTOP here, so that it cannot exit), refuses, naming it and its pid; `cbrc
/// down` then stops it (SIGTERM and SIGCONT, it brakes and exits), and nothing is left.
#[test]
fn a_new_up_refuses_while_a_killed_supervisor_s_hal_runs_and_down_stops_it() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut stack = Stack::start("ko");
    let status = json(&stack.args(&["status", "--json"]));
    let _guard = PidGuard::of_stack(&stack.instance, &status);
    let hal = stack.pid_of("cbrc-hal") as i32;
    let others: Vec<i32> = status["processes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["name"] != "cbrc-hal")
        .map(|p| p["pid"].as_u64().unwrap() as i32)
        .collect();
    // The supervisor is killed during a move and the HAL stopped (SIGSTOP) while it brakes. In
    // that order, after the supervisor is reaped: a group with a stopped process that becomes
    // orphaned (the supervisor's death) gets SIGHUP and SIGCONT from the kernel, and SIGHUP
    // would end the HAL at once.
    let obs = Observer::new(&stack.instance);
    json(&stack.args(&["reset", "--json"]));
    let out = cbrc(&stack.args(&["move", "--x", "0.15", "--y", "0.1"]));
    assert!(out.status.success(), "{out:?}");
    let t0 = Instant::now();
    loop {
        let moving = std::iter::from_fn(|| obs.status.receive().ok().flatten().map(|s| s.state))
            .any(|s| s == HalState::Moving as u64);
        if moving {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "the HAL did not start moving");
        std::thread::sleep(Duration::from_millis(10));
    }
    drop(obs);
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: killing the supervisor this test started, then stopping its HAL.
    unsafe { libc::kill(status["supervisor_pid"].as_u64().unwrap() as i32, libc::SIGKILL) };
    stack.reap_supervisor();
    // SAFETY: as above.
    unsafe { libc::kill(hal, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(proc_state(hal), Some('T'), "the HAL (pid {hal}) had exited before it was stopped");
    let t0 = Instant::now();
    while others.iter().any(|&p| runs_for(p, &stack.instance)) {
        assert!(t0.elapsed() < Duration::from_secs(10), "the estimator or planner outlived the supervisor");
        std::thread::sleep(Duration::from_millis(50));
    }
    // A new `cbrc up` waits, then refuses (stopped here if it does not).
    let dir = tempfile::tempdir().unwrap();
    let err_file = dir.path().join("up2.err");
    let mut up = std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["up", "--quiet", "--instance", &stack.instance])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&err_file).unwrap())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let code = loop {
        if let Some(s) = up.try_wait().unwrap() {
            break s.code();
        }
        if t0.elapsed() > Duration::from_secs(40) {
            let _ = up.kill();
            let _ = up.wait();
            panic!("the second cbrc up neither refused nor ended: {}", processes_of(&stack.instance));
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let refused_after = t0.elapsed();
    let err = std::fs::read_to_string(&err_file).unwrap();
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains(&format!("cbrc-hal (pid {hal})")) && err.contains("still runs"), "{err}");
    assert!(err.contains(&format!("cbrc down --instance {}", stack.instance)), "{err}");
    assert!(refused_after >= Duration::from_secs(14), "refused after {refused_after:?}, without waiting");
    assert!(runs_for(hal, &stack.instance), "the stopped HAL is gone");
    let lines = processes_of(&stack.instance);
    assert_eq!(lines.lines().count(), 1, "only the old HAL runs: {lines}");
    // `cbrc down` stops it.
    let t0 = Instant::now();
    let v = json(&stack.args(&["down", "--json"]));
    let down_took = t0.elapsed();
    assert_eq!(v["supervisor_had_died"], true, "{v}");
    let orphans = v["orphans"].as_array().unwrap();
    assert_eq!(orphans.len(), 1, "{v}");
    assert_eq!(orphans[0]["name"], "cbrc-hal", "{v}");
    assert_eq!(orphans[0]["pid"].as_i64(), Some(hal as i64), "{v}");
    assert_eq!(orphans[0]["outcome"], "stopped", "{v}");
    assert_eq!(v["processes_left"].as_array().map(Vec::len), Some(0), "{v}");
    assert!(!runs_for(hal, &stack.instance), "the HAL runs after cbrc down");
    assert!(processes_of(&stack.instance).is_empty(), "left: {}", processes_of(&stack.instance));
    eprintln!(
        "second up refused after {:.2} s; down stopped the HAL in {:.2} s",
        refused_after.as_secs_f64(),
        down_took.as_secs_f64()
    );
}

/// Tester's finding (2026-12-24): a `cbrc up` that failed at start (`--record /proc/x.mcap`: the
/// recorder exits before it is ready) left its state file, so `status` then said its supervisor
/// "is gone" and `down` that it "had died". A supervisor that fails to start now stops what it
/// started and removes its state file: here once where the recorder fails, and once where the
/// recorder and the HAL run and the estimator cannot be started (a directory holding `cbrc`,
/// the recorder and the HAL but no estimator).
#[test]
fn an_up_that_fails_at_start_leaves_nothing() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let bin = std::path::Path::new(env!("CARGO_BIN_EXE_cbrc")).parent().unwrap().to_path_buf();
    for name in ["cbrc", "cbrc-recorder", "cbrc-hal"] {
        std::fs::copy(bin.join(name), dir.path().join(name)).unwrap_or_else(|e| panic!("copy {name}: {e}"));
    }
    let partial_cbrc = dir.path().join("cbrc");
    let log = dir.path().join("run.mcap");
    let cases: [(&str, &std::path::Path, &str, &str); 2] = [
        ("failrec", std::path::Path::new(env!("CARGO_BIN_EXE_cbrc")), "/proc/x.mcap", "cbrc-recorder exited before"),
        ("failest", &partial_cbrc, log.to_str().unwrap(), "cannot find cbrc-estimator"),
    ];
    for (tag, exe, record, says) in cases {
        let instance = common::instance_name(tag);
        let out = std::process::Command::new(exe)
            .args(["up", "--quiet", "--instance", &instance, "--record", record])
            .stdin(std::process::Stdio::null())
            .output()
            .expect("run cbrc up");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{tag}: {err}");
        assert!(err.contains(says), "{tag}: {err}");
        let state = common::runtime_file(&instance, "json");
        assert!(!state.exists(), "{tag}: {} left: {}", state.display(), std::fs::read_to_string(&state).unwrap());
        for ext in ["lock", "recorder-ready", "planner.json"] {
            assert!(!common::runtime_file(&instance, ext).exists(), "{tag}: {ext} left");
        }
        // Nothing of the instance runs (the children were stopped, not left to their
        // parent-death signal), and `status` says that no stack runs, not that one died.
        assert_eq!(processes_of(&instance), "", "{tag}: processes left");
        assert!(cbrc_ipc::services_of(&instance).is_empty(), "{tag}: services left");
        let st = cbrc(&["status", "--instance", &instance]);
        let st_err = String::from_utf8_lossy(&st.stderr);
        assert!(st_err.contains("no stack is running") && !st_err.contains("gone"), "{tag}: {st_err}");
    }
}

/// The planner's last plan as `status --json` reports it, once a planner status has arrived.
fn last_plan(stack: &Stack) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        let v = json(&stack.args(&["status", "--json"]));
        if v["last_plan"].is_object() || t0.elapsed() > Duration::from_secs(10) {
            return v["last_plan"].clone();
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Tester's finding (2026-12-24): after a refused move (`--y 0.9`) or a restart of the planner,
/// `status` reported plan 0, infeasible, and its text lost the "last plan N" line. The last plan
/// made is now kept through refusals (the refusal is reported as the last request) and, through
/// the planner's state file, through its restarts.
#[test]
fn the_last_plan_survives_a_refused_move_and_a_planner_restart() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = Stack::start("lp");
    json(&stack.args(&["reset", "--json"]));
    let m = json(&stack.args(&["move", "--x", "0.1", "--y", "0.1", "--wait", "--json"]));
    assert_eq!(m["plan_id"], 1, "{m}");
    let plan = last_plan(&stack);
    assert_eq!((plan["plan_id"].as_u64(), plan["feasible"].as_bool()), (Some(1), Some(true)), "{plan}");
    assert_ne!(plan["last_request_refused"], true, "{plan}");
    let duration = plan["duration_s"].as_f64().unwrap();
    assert!(duration > 0.0, "{plan}");

    let refused = cbrc(&stack.args(&["move", "--x", "0.1", "--y", "0.9"]));
    assert_eq!(refused.status.code(), Some(2), "{}", String::from_utf8_lossy(&refused.stderr));
    std::thread::sleep(Duration::from_millis(300)); // the next planner status
    let plan = last_plan(&stack);
    assert_eq!(plan["plan_id"], 1, "a refusal keeps the last plan: {plan}");
    assert_eq!((plan["feasible"].as_bool(), plan["duration_s"].as_f64()), (Some(true), Some(duration)), "{plan}");
    assert_eq!(plan["last_request_refused"], true, "{plan}");
    let text = String::from_utf8_lossy(&cbrc(&stack.args(&["status"])).stdout).into_owned();
    assert!(text.contains("last plan 1:"), "{text}");
    assert!(text.contains("last move request: refused by the planner"), "{text}");

    let planner = stack.pid_of("cbrc-planner");
    // SAFETY: killing the planner child of the stack under test.
    unsafe { libc::kill(planner as libc::pid_t, libc::SIGKILL) };
    wait_restarted(&stack, "cbrc-planner", planner);
    let t0 = Instant::now();
    let plan = loop {
        let plan = last_plan(&stack);
        // The status of the new planner (the old one's history goes with it).
        if plan["plan_id"] != 0 || t0.elapsed() > Duration::from_secs(5) {
            break plan;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(plan["plan_id"], 1, "the last plan after a planner restart: {plan}");
    assert_eq!((plan["feasible"].as_bool(), plan["duration_s"].as_f64()), (Some(true), Some(duration)), "{plan}");
    let text = String::from_utf8_lossy(&cbrc(&stack.args(&["status"])).stdout).into_owned();
    assert!(text.contains("last plan 1:"), "{text}");
}

/// Tester's finding (2026-12-24): a move sent while the planner was being restarted was lost and
/// `cbrc move` waited its whole 20 s ("no reply from cmd/planner"), the planner back in 0.5 s. A
/// command sent while no server runs, or taken by one that died, is now sent again to the next:
/// a reply (or an error saying the process is not running) comes well before the timeout. The
/// same for HAL commands (2 s).
#[test]
fn a_command_sent_while_its_server_restarts_is_answered_by_the_next() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = Stack::start("rs");
    json(&stack.args(&["reset", "--json"]));
    let planner = stack.pid_of("cbrc-planner");
    // SAFETY: killing the planner child of the stack under test.
    unsafe { libc::kill(planner as libc::pid_t, libc::SIGKILL) };
    let t0 = Instant::now();
    let out = cbrc(&stack.args(&["move", "--x", "0.1", "--y", "0.1", "--json"]));
    let took = t0.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("move right after the planner was killed: {took:?}, {}", err.trim());
    assert!(took < Duration::from_secs(10), "{took:?}: {err}");
    assert!(!err.contains("no reply"), "{err}");
    if !out.status.success() {
        // The restarted planner's answer (a refusal until its first estimates), or that it is not running.
        assert!(err.contains("move refused") || err.contains("cbrc-planner is not running"), "{err}");
    }

    let hal = stack.pid_of("cbrc-hal");
    // SAFETY: killing the HAL child of the stack under test.
    unsafe { libc::kill(hal as libc::pid_t, libc::SIGKILL) };
    let t0 = Instant::now();
    let out = cbrc(&stack.args(&["reset", "--json"]));
    let took = t0.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    eprintln!("reset right after the HAL was killed: {took:?}, {}", err.trim());
    assert!(took < Duration::from_secs(3), "{took:?}: {err}");
    assert!(!err.contains("no reply"), "{err}");
    if !out.status.success() {
        assert!(err.contains("cbrc-hal is not running"), "{err}");
    }
}

/// Tester's findings (2026-12-24): a refused `reset` printed its reply on stdout and again on
/// stderr; a reset while the HAL braked after a stop said "stop first"; `move --json` printed
/// nothing on stdout when refused (`stop`/`reset --json` print `{"accepted":false,...}`); and a
/// HAL killed during `move --wait` gave "plan 7 ended with the HAL fault". Now a refusal is said
/// once (stderr), a braking HAL says to wait for rest, `move --json` prints its refusal, and the
/// HAL's death is said as such.
#[test]
fn refusals_are_said_once_and_a_hal_death_during_a_move_is_named() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let stack = Stack::start("rf");
    json(&stack.args(&["reset", "--json"]));
    // A reset while moving: refused once, on stderr, exit 2.
    json(&stack.args(&["move", "--x", "0.3", "--y", "0.3", "--mode", "time-optimal", "--json"]));
    std::thread::sleep(Duration::from_millis(300));
    let out = cbrc(&stack.args(&["reset"]));
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert_eq!(out.status.code(), Some(2), "{stdout} / {stderr}");
    assert_eq!(stdout, "", "the refusal is not printed on stdout too");
    assert_eq!(stderr.matches("reset refused").count(), 1, "{stderr}");
    assert!(stderr.contains("the HAL is moving; stop first"), "{stderr}");
    // Stopped: a reset during the braking says to wait for rest.
    json(&stack.args(&["stop", "--json"]));
    let out = cbrc(&stack.args(&["reset", "--json"]));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    if v["accepted"] == false {
        let msg = v["message"].as_str().unwrap();
        assert!(msg.contains("stopping") && msg.contains("wait until") && !msg.contains("stop first"), "{v}");
        assert_eq!(out.status.code(), Some(2));
    } else {
        eprintln!("the braking had ended before the reset: {v}");
    }
    std::thread::sleep(Duration::from_secs(3)); // at rest
    json(&stack.args(&["reset", "--json"]));

    // A refused move with --json: one JSON object on stdout, exit 2.
    let out = cbrc(&stack.args(&["move", "--x", "0.1", "--y", "0.9", "--json"]));
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("not JSON ({e}): {:?}", String::from_utf8_lossy(&out.stdout)));
    assert_eq!(v["accepted"], false, "{v}");
    assert!(!v["message"].as_str().unwrap().is_empty(), "{v}");

    // The HAL killed during `move --wait`: said to have died and been restarted, unverified.
    let hal = stack.pid_of("cbrc-hal");
    let args: Vec<String> =
        stack.args(&["move", "--x", "-0.3", "--y", "-0.3", "--wait"]).iter().map(|s| s.to_string()).collect();
    let waiter = std::thread::spawn(move || {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        cbrc(&a)
    });
    std::thread::sleep(Duration::from_millis(800));
    // SAFETY: killing the HAL child of the stack under test.
    unsafe { libc::kill(hal as libc::pid_t, libc::SIGKILL) };
    let out = waiter.join().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains(&format!("the HAL (pid {hal}) died during it and was restarted")), "{err}");
    assert!(err.contains("POSITION_UNVERIFIED") && err.contains("cbrc reset"), "{err}");
    assert!(!err.contains("ended with the HAL"), "{err}");
}
