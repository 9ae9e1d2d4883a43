//! End-to-end on the real stack (`cbrc up` and its processes, sim backend, recording): a
//! live planner parameter change takes effect with the next plan and shows in that plan's
//! published status (its parameter hash) and in the log; an invalid value is refused with
//! its range; a free swing left by an unshaped move is calibrated live and from the log.

use cbrc_planner::PlannerParams;
use cbrc_shm_schema::PlannerStatus;
use serde_json::Value;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn cbrc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cbrc")).args(args).output().expect("run cbrc")
}

fn json(args: &[&str]) -> Value {
    let out = cbrc(args);
    assert!(out.status.success(), "cbrc {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("cbrc {args:?}: not JSON: {e}"))
}

struct Stack {
    instance: String,
    up: Option<Child>,
}

impl Stack {
    fn args<'a>(&'a self, a: &[&'a str]) -> Vec<&'a str> {
        let mut v = a.to_vec();
        v.extend(["--instance", &self.instance]);
        v
    }

    fn down(&mut self) {
        let _ = cbrc(&["down", "--instance", &self.instance]);
        if let Some(mut c) = self.up.take() {
            let t0 = Instant::now();
            while t0.elapsed() < Duration::from_secs(30) {
                if let Ok(Some(_)) = c.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for Stack {
    fn drop(&mut self) {
        self.down();
    }
}

fn hash_of(v: &Value) -> String {
    v["last_plan"]["params_hash"].as_str().unwrap_or_default().to_string()
}

#[test]
fn a_live_parameter_change_shows_in_the_next_plan_and_the_log_and_a_free_swing_is_calibrated() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.mcap");
    let instance = format!("tune{}", std::process::id());
    let up = Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["up", "--quiet", "--instance", &instance, "--record", log.to_str().unwrap()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start cbrc up");
    let mut stack = Stack { instance, up: Some(up) };
    let t0 = Instant::now();
    loop {
        let out = cbrc(&stack.args(&["status", "--json"]));
        if out.status.success() && serde_json::from_slice::<Value>(&out.stdout).is_ok_and(|v| v["hal"].is_object()) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "stack did not come up");
        std::thread::sleep(Duration::from_millis(200));
    }
    std::thread::sleep(Duration::from_millis(500));
    json(&stack.args(&["reset", "--json"]));

    let default_hash = format!("{:016x}", PlannerParams::default().revision());
    json(&stack.args(&["move", "--x", "0.1", "--y", "-0.1", "--wait", "--json"]));
    std::thread::sleep(Duration::from_millis(250));
    assert_eq!(hash_of(&json(&stack.args(&["status", "--json"]))), default_hash);

    // A change is accepted and takes effect with the next plan, not before.
    let set = json(&stack.args(&["param", "set", "tension_margin_n", "0.3", "--json"]));
    assert!(set["message"].as_str().unwrap().contains("next plan"), "{set}");
    std::thread::sleep(Duration::from_millis(250));
    assert_eq!(hash_of(&json(&stack.args(&["status", "--json"]))), default_hash, "no plan yet");
    let changed = PlannerParams { tension_margin_n: 0.3, ..Default::default() };
    let changed_hash = format!("{:016x}", changed.revision());
    assert_ne!(changed_hash, default_hash);
    json(&stack.args(&["move", "--x", "-0.2", "--y", "0.15", "--wait", "--json"]));
    std::thread::sleep(Duration::from_millis(250));
    let st = json(&stack.args(&["status", "--json"]));
    assert_eq!(hash_of(&st), changed_hash, "{st}");
    assert_eq!(json(&stack.args(&["param", "get", "tension_margin_n", "--json"]))["value"], 0.3);

    // An invalid value is refused with its range, and changes nothing.
    let bad = cbrc(&stack.args(&["param", "set", "swing_max_rad", "5"]));
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("swing_max_rad") && err.contains("(0, 0.6]"), "{err}");

    // A free-swing test: an unshaped move leaves the load swinging; capture it live.
    json(&stack.args(&["move", "--x", "0.3", "--y", "-0.15", "--mode", "time-optimal", "--wait", "--json"]));
    let live = json(&stack.args(&["calibrate", "swing", "--live", "--duration", "20", "--json"]));
    stack.down();

    // The log has the plans' statuses with both parameter hashes, in that order.
    let mut hashes: Vec<u64> = Vec::new();
    let mut clocks: Vec<(u64, u64)> = Vec::new();
    cbrc_recorder::for_each_message(&log, |m| {
        if m.topic.ends_with("/hal/status") {
            let s: cbrc_shm_schema::HalStatus = cbrc_recorder::decode(m.data).map_err(|e| e.to_string())?;
            clocks.push((s.t_ns, s.sim_time_ns));
        }
        if m.topic.ends_with("/planner/status") {
            let s: PlannerStatus = cbrc_recorder::decode(m.data).map_err(|e| e.to_string())?;
            if s.plan_id > 0 && hashes.last() != Some(&s.params_hash) {
                hashes.push(s.params_hash);
            }
        }
        Ok(())
    })
    .unwrap();
    // How far the simulated crane's clock kept up with the HAL's (a HAL cycle later than 50 ms
    // is simulated as 50 ms): printed, it explains a swing that looks slower in the HAL's time.
    // Over the free swing (the last 20 s before the stack went down).
    let last = clocks.last().map(|c| c.0).unwrap_or(0);
    let window: Vec<&(u64, u64)> = clocks.iter().filter(|c| c.1 > 0 && c.0 + 20_000_000_000 >= last).collect();
    let clock_ratio = match (window.first(), window.last()) {
        (Some(a), Some(b)) if b.0 > a.0 => (b.1 - a.1) as f64 / (b.0 - a.0) as f64,
        _ => 1.0,
    };
    eprintln!("simulated time / HAL time over the free swing: {clock_ratio:.5}");
    assert_eq!(
        hashes.iter().map(|h| format!("{h:016x}")).collect::<Vec<_>>(),
        vec![default_hash.clone(), changed_hash.clone()],
        "the log shows the change at the second plan"
    );

    // Calibration, live and from the log: the plant is the configuration's, so the modes are
    // near the rope-length prediction (the static stretch lengthens the pendulums by 0.1 %),
    // in the simulated crane's time: on a loaded machine the sim backend's clock falls behind
    // the HAL's (cycles later than 50 ms are simulated as 50 ms), and the swing, timed by the
    // HAL's clock, is slower by that ratio. The bound is loose because the estimator's swing,
    // used where a load cell's tension does not show the swing above its noise, is pulled
    // towards its model's frequency.
    let cal_out = dir.path().join("calibrated.toml");
    let from_log = json(&["calibrate", "swing", log.to_str().unwrap(), "--out", cal_out.to_str().unwrap(), "--json"]);
    for (what, v) in [("live", &live), ("log", &from_log)] {
        for mode in ["x", "y"] {
            let m = &v["modes"][mode];
            let f = m["frequency_hz"].as_f64().unwrap_or_else(|| panic!("{what} mode {mode}: {m}"));
            let p = m["predicted_hz"].as_f64().unwrap() * clock_ratio;
            assert!((f / p - 1.0).abs() < 0.02, "{what} mode {mode}: {f} Hz vs {p} Hz: {m}");
            let z = m["damping_ratio"].as_f64().unwrap();
            // The plant's damping ratio is 0.002: over 20 s the swing decays by only 16 %, and the
            // two modes, at nearly the same frequency, exchange energy; so the damping of a short
            // live record is only bounded here (the accuracy test is the simulated one in
            // `calibrate`, with a damping the record resolves).
            // On a virtual machine whose CPU stalls for tens of ms (the clock ratio above), a
            // live record's damping has come out slightly negative (-0.008): only its size is
            // bounded.
            assert!(z.is_finite() && z.abs() < 0.05, "{what} mode {mode}: damping {z}: {m}");
            eprintln!("{what} mode {mode}: {f:.5} Hz (predicted {p:.5}), damping {z:.5}, from {}", m["source"]);
        }
    }
    let text = std::fs::read_to_string(&cal_out).unwrap();
    assert!(text.contains("[swing.x]") && text.contains("frequency_hz"), "{text}");
    let p = json(&["plan", "--config", cal_out.to_str().unwrap(), "--from", "0,0", "--to", "0.1,0.1", "--json"]);
    assert!(p.is_object());
}
