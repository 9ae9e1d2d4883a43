//! End-to-end tests of the logs: a real stack records a run with commands and a parameter
//! change; the log is read back with `cbrc log info` (every topic, the expected counts and
//! rates), replayed through the estimator with `cbrc replay` (bit for bit the online
//! estimates, byte-identical output files), exported and plotted; a truncated copy is
//! recovered; foreign and corrupted files give clear errors.

mod common;
use common::{cbrc, json, Stack, ONE_AT_A_TIME};
use serde_json::Value;
use std::path::Path;
use std::time::Duration;

fn topic<'a>(info: &'a Value, suffix: &str) -> &'a Value {
    info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"].as_str().unwrap().ends_with(&format!("/{suffix}")))
        .unwrap_or_else(|| panic!("topic {suffix} missing from {info}"))
}

fn count(info: &Value, suffix: &str) -> u64 {
    topic(info, suffix)["count"].as_u64().unwrap()
}

fn rate(info: &Value, suffix: &str) -> f64 {
    topic(info, suffix)["rate_hz"].as_f64().unwrap()
}

/// Records a run: reset, one parameter change, two moves; returns the log's path.
fn record_run(dir: &Path) -> std::path::PathBuf {
    let log = dir.join("run.mcap");
    let log_s = log.display().to_string();
    let stack = Stack::start_with("log", &["--record", &log_s]);
    json(&stack.args(&["reset", "--json"]));
    let out = cbrc(&stack.args(&["param", "set", "planner.grid_steps", "36"]));
    assert!(out.status.success(), "param set: {}", String::from_utf8_lossy(&out.stderr));
    // An invalid value is refused, and the refusal is recorded too.
    let out = cbrc(&stack.args(&["param", "set", "planner.grid_steps", "-3"]));
    assert!(!out.status.success());
    for (x, y) in [("0.30", "0.25"), ("0.10", "0.10")] {
        let m = json(&stack.args(&["move", "--x", x, "--y", y, "--wait", "--json"]));
        assert_eq!(m["final_state"], "idle", "{m}");
    }
    std::thread::sleep(Duration::from_millis(300));
    drop(stack); // `cbrc down`: the recorder finishes the file last
    assert!(log.exists());
    log
}

#[test]
fn a_recorded_run_reads_back_replays_bit_for_bit_and_exports() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let log = record_run(dir.path());
    let log_s = log.to_str().unwrap();

    // Every topic present with the expected count and rate.
    let info = json(&["log", "info", log_s, "--json"]);
    assert_eq!(info["complete"], true, "{info}");
    assert!(info["indexed_chunks"].as_u64().unwrap() > 0);
    assert_eq!(info["config"], "embedded prototype");
    let dur = info["duration_s"].as_f64().unwrap();
    assert!(dur > 4.0, "{info}");
    for t in info["topics"].as_array().unwrap() {
        assert_eq!(t["schema_encoding"], "ros2msg", "{t}");
        assert_eq!(t["message_encoding"], "cdr", "{t}");
        assert!(t["schema"].as_str().unwrap().starts_with("cbrc/"), "{t}");
    }
    let steps = count(&info, "hal/steps");
    // One step message per HAL cycle: between two recorded statuses, exactly as many as the
    // HAL's cycle counter advanced (the sim backend executes the periods a late loop missed).
    let (mut statuses, mut step_times) = (Vec::new(), Vec::new());
    cbrc_recorder::for_each_message(&log, |m| {
        if m.topic.ends_with("/hal/status") {
            statuses.push(cbrc_recorder::decode::<cbrc_shm_schema::HalStatus>(m.data).map_err(|e| e.to_string())?);
        } else if m.topic.ends_with("/hal/steps") {
            step_times.push(m.t_ns().unwrap());
        }
        Ok(())
    })
    .unwrap();
    let (first, last) = (statuses[0], statuses[statuses.len() - 1]);
    let between = step_times.iter().filter(|&&t| t > first.t_ns && t <= last.t_ns).count() as u64;
    assert_eq!(between, last.cycles - first.cycles, "step messages vs the HAL's cycle counter");
    let hal_rate = (last.cycles - first.cycles) as f64 / ((last.t_ns - first.t_ns) as f64 * 1e-9);
    assert!((rate(&info, "hal/steps") / hal_rate - 1.0).abs() < 0.02, "log rate vs HAL cycles: {info}");
    // The loop runs at 1 kHz, and the HAL runs every period a late loop missed (counted on the
    // deadlines' grid: `cbrc_hal::timing::SlotCounter`), so its cycles keep to the wall clock
    // whatever the host's stalls (the wake-gap count it replaced lost periods: 971.7 Hz in a
    // fresh-clone CI run). Only a stall beyond the 1 s catch-up cap would drop periods.
    assert!((990.0..=1010.0).contains(&hal_rate), "HAL rate {hal_rate} Hz");
    eprintln!("hal/steps: {steps} messages, {hal_rate:.1} Hz; {} HAL overruns", last.overruns - first.overruns);
    // Two cells at 80 samples/s.
    assert!((150.0..=170.0).contains(&rate(&info, "hal/tension")), "{info}");
    assert!((9.0..=12.0).contains(&rate(&info, "hal/status")), "{info}");
    // Truth goes out with every step message; the recorder's two subscriptions connect to the
    // HAL's publishers a few cycles apart at start-up.
    assert!(count(&info, "sim/truth").abs_diff(steps) <= 50, "{info}");
    // The estimator publishes one state per step message from its start.
    let states = count(&info, "estimator/state");
    assert!(states <= steps && states + 500 > steps, "{states} states for {steps} steps");
    assert_eq!(count(&info, "planner/trajectory"), 2);
    assert!(count(&info, "planner/status") as f64 >= 9.0 * dur);
    // reset on the HAL; set (accepted), set (refused), and two moves on the planner.
    assert_eq!(count(&info, "hal/commands"), 1);
    assert_eq!(count(&info, "planner/commands"), 4);
    let n_params = count(&info, "planner/params");
    assert!(n_params >= 2);

    // The parameter change is in the log: the accepted set with revision 1, both commands
    // with their replies.
    let params_csv = dir.path().join("params.csv");
    json(&["log", "export", log_s, "--topic", "planner/params", "-o", params_csv.to_str().unwrap(), "--json"]);
    let text = std::fs::read_to_string(&params_csv).unwrap();
    assert!(text.starts_with("t_ns,seq,revision,name,value\n"), "{text}");
    let changed: Vec<Vec<&str>> =
        text.lines().skip(1).map(|l| l.split(',').collect::<Vec<_>>()).filter(|f| f[2] == "1").collect();
    assert_eq!(changed.len(), 1, "{text}");
    assert_eq!(changed[0][3..], ["grid_steps", "36.0"], "{text}");
    let cmds_csv = dir.path().join("cmds.csv");
    json(&["log", "export", log_s, "--topic", "planner/commands", "-o", cmds_csv.to_str().unwrap(), "--json"]);
    let text = std::fs::read_to_string(&cmds_csv).unwrap();
    assert!(text.lines().next().unwrap().contains("request.kind,") && text.contains("reply.text"));
    assert!(text.contains("grid_steps = 36"), "{text}");
    // The move to x = 0.30 m (where one step from rest rings HMCM 3's cable 1 below
    // tension_min_n: `cbrc design taut`) planned with a warning; the one to 0.10 m without.
    let warned = text.lines().filter(|l| l.contains("warning: one motor step can ring HMCM 3 cable 1")).count();
    assert_eq!(warned, 1, "{text}");
    assert_eq!(text.lines().count(), 5, "{text}");

    // Replay: the same estimates, bit for bit, and the same output bytes twice.
    let out1 = dir.path().join("r1.mcap");
    let out2 = dir.path().join("r2.mcap");
    let r = json(&["replay", log_s, "--json", "-o", out1.to_str().unwrap()]);
    json(&["replay", log_s, "--json", "-o", out2.to_str().unwrap()]);
    let vs = &r["vs_recorded"];
    assert_eq!(vs["compared"].as_u64().unwrap(), states, "{r}");
    assert_eq!(vs["identical"], vs["compared"], "{r}");
    assert_eq!(vs["pos_max_abs_m"].as_f64().unwrap(), 0.0);
    assert!(vs["first_difference"].is_null(), "{r}");
    assert!(r["vs_truth"]["pos_rmse_m"].as_f64().unwrap() < 0.01, "{r}");
    assert!(r["speedup"].as_f64().unwrap() > 1.0, "{r}");
    assert_eq!(std::fs::read(&out1).unwrap(), std::fs::read(&out2).unwrap(), "replay output differs between runs");
    let rinfo = json(&["log", "info", out1.to_str().unwrap(), "--json"]);
    assert_eq!(count(&rinfo, "estimator/state"), states);
    // Another estimator configuration gives other estimates (the comparison can fail).
    let other = dir.path().join("heavier.toml");
    let proto = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/prototype.toml")).unwrap();
    assert!(proto.contains("[load]"));
    let heavier = edit_load_mass(&proto, 1.3);
    std::fs::write(&other, heavier).unwrap();
    let r2 = json(&["replay", log_s, "--json", "--estimator-config", other.to_str().unwrap()]);
    assert!(r2["vs_recorded"]["identical"].as_u64().unwrap() < states, "{r2}");
    // It names the first estimate that differs: the mass is in every estimate, so the first.
    let first = &r2["vs_recorded"]["first_difference"];
    assert_eq!(first["seq"].as_u64(), Some(1), "{r2}");
    assert_eq!(first["s_after_first_estimate"].as_f64(), Some(0.0), "{r2}");

    // Export and plot.
    let csv = dir.path().join("steps.csv");
    let e = json(&["log", "export", log_s, "--topic", "hal/steps", "-o", csv.to_str().unwrap(), "--json"]);
    assert_eq!(e["rows"].as_u64().unwrap(), steps);
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count() as u64, steps + 1);
    assert!(text.starts_with("t_ns,seq,steps[0],steps[1],commanded_alpha_rad[0]"));
    let svg = dir.path().join("pos.svg");
    let out = cbrc(&[
        "log",
        "plot",
        log_s,
        "--topic",
        "estimator/state",
        "--field",
        "load_pos_m",
        "-o",
        svg.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(std::fs::read_to_string(&svg).unwrap().contains("<svg"));
    let out = cbrc(&["log", "plot", log_s, "--topic", "estimator/state", "--field", "nope", "-o", "x.svg"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("allowed t_ns, seq"));

    // --realtime into a lone cbrc-estimator process: the process reproduces the recorded
    // estimates too (the same StreamEstimator, fed through iceoryx2).
    realtime_into_an_estimator_process(&log, states);

    // A truncated copy (a killed recorder) recovers into a complete, indexed file.
    let bytes = std::fs::read(&log).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let ci = json(&["log", "info", cut.to_str().unwrap(), "--json"]);
    assert_eq!(ci["complete"], false);
    let fixed = dir.path().join("fixed.mcap");
    let rec = json(&["log", "recover", cut.to_str().unwrap(), "-o", fixed.to_str().unwrap(), "--json"]);
    assert_eq!(rec["complete"], true);
    let fi = json(&["log", "info", fixed.to_str().unwrap(), "--json"]);
    assert_eq!(fi["complete"], true);
    assert!(fi["indexed_chunks"].as_u64().unwrap() > 0);
    assert_eq!(fi["messages"], ci["messages"]);
    // The recovered file replays too (its estimates are a prefix of the run's).
    let rr = json(&["replay", fixed.to_str().unwrap(), "--json"]);
    assert_eq!(rr["vs_recorded"]["identical"], rr["vs_recorded"]["compared"], "{rr}");
}

/// `text` with the `[load]` table's `mass_kg` scaled by `factor`.
fn edit_load_mass(text: &str, factor: f64) -> String {
    let mut in_load = false;
    let mut out = String::new();
    for line in text.lines() {
        if line.trim_start().starts_with('[') {
            in_load = line.trim() == "[load]";
        }
        match line.split_once('=') {
            Some((k, v)) if in_load && k.trim() == "mass_kg" => {
                let v: f64 = v.split('#').next().unwrap().trim().parse().unwrap();
                out.push_str(&format!("mass_kg = {}\n", v * factor));
            }
            _ => {
                out.push_str(line);
                out.push('\n');
            }
        }
    }
    out
}

#[test]
fn foreign_truncated_and_corrupted_files_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "this is not a log\n").unwrap();
    for args in [
        vec!["log", "info", text.to_str().unwrap()],
        vec!["replay", text.to_str().unwrap()],
        vec!["log", "export", text.to_str().unwrap(), "--topic", "hal/steps", "-o", "/dev/null"],
    ] {
        let out = cbrc(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("not an MCAP file"), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    let missing = dir.path().join("missing.mcap");
    for args in [vec!["log", "info", missing.to_str().unwrap()], vec!["replay", missing.to_str().unwrap()]] {
        let out = cbrc(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("missing.mcap"), "{args:?}: {err}");
        // The OS error once, not again as a cause.
        assert_eq!(err.matches("os error").count(), 1, "{args:?}: {err}");
    }

    // A log without hal/steps cannot be replayed, and says so.
    let empty = dir.path().join("empty.mcap");
    {
        let specs = [cbrc_recorder::topics::TopicSpec::of::<cbrc_shm_schema::HalStatus>("hal/status")];
        let w = cbrc_recorder::LogWriter::create(&empty, false, "t", &specs, Default::default()).unwrap();
        w.finish(Default::default()).unwrap();
    }
    let out = cbrc(&["replay", empty.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no topic \"hal/steps\""), "{out:?}");
    let out = cbrc(&["log", "export", empty.to_str().unwrap(), "--topic", "nope", "-o", "/dev/null"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("the log has cbrc/t/hal/status"), "{out:?}");
    let out = cbrc(&["replay", empty.to_str().unwrap(), "--rate", "5"]);
    assert_eq!(out.status.code(), Some(2), "--rate without --realtime");
    // --realtime into an instance where nothing runs (tester: it said "published 42550
    // messages ... into instance s24nostack"): refused.
    let no_steps = dir.path().join("no-steps.mcap");
    {
        let specs = [cbrc_recorder::topics::TopicSpec::of::<cbrc_shm_schema::HalSteps>("hal/steps")];
        let w = cbrc_recorder::LogWriter::create(&no_steps, false, "t", &specs, Default::default()).unwrap();
        w.finish(Default::default()).unwrap();
    }
    for realtime in [false, true] {
        let mut args = vec!["replay", no_steps.to_str().unwrap()];
        if realtime {
            args.push("--realtime");
        }
        let out = cbrc(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains("no hal/steps messages"), "{args:?}: {err}");
    }
    let nobody = format!("nostack{}", std::process::id());
    let log = dir.path().join("short.mcap");
    let out = cbrc(&["bench", "replay", "--minutes", "0.1", "--runs", "1", "--keep", log.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{out:?}");
    let out = cbrc(&["replay", log.to_str().unwrap(), "--realtime", "--rate", "1000", "--instance", &nobody]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("nothing subscribes to hal/steps on instance {nobody}: is the stack running")),
        "{err}"
    );
}

/// Tester's finding (2026-12-25): `replay --realtime` into a stack whose HAL runs published the
/// log's sensor data, old time stamps and all, into the live estimator (thousands of time
/// regressions in the stack's log). Refused, exit 2, naming the instance and the HAL.
#[test]
fn realtime_replay_refuses_an_instance_whose_hal_publishes_steps() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("short.mcap");
    json(&["bench", "replay", "--minutes", "0.1", "--runs", "1", "--keep", log.to_str().unwrap(), "--json"]);
    let stack = Stack::start("rthal");
    let node = cbrc_ipc::node(&format!("e2e-rthal-observer-{}", std::process::id())).unwrap();
    let steps = cbrc_ipc::publisher_count::<cbrc_shm_schema::HalSteps>(
        &node,
        &stack.instance,
        cbrc_shm_schema::topic::HAL_STEPS,
    )
    .unwrap();
    assert_eq!(steps, 1, "the HAL publishes hal/steps");
    drop(node);
    let args = stack.args(&["replay", log.to_str().unwrap(), "--realtime", "--rate", "1000"]);
    let out = cbrc(&args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("a HAL publishes hal/steps on instance {} (its stack is running)", stack.instance)),
        "{err}"
    );
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(out.stdout.is_empty());
}

/// Tester's finding (2026-12-25): `log info` gave `planner/params` (11 messages sent within
/// microseconds at start-up) a rate of 1461347.4 Hz. A rate is given for two messages or more
/// over 1 s or more; otherwise `-` in the text, null in the JSON.
#[test]
fn log_info_gives_a_rate_only_over_a_second_or_more() {
    use cbrc_recorder::topics::TopicSpec;
    use cbrc_shm_schema::{HalStatus, HalSteps};
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("rates.mcap");
    let specs = [
        TopicSpec::of::<HalSteps>("burst"),
        TopicSpec::of::<HalStatus>("steady"),
        TopicSpec::of::<HalStatus>("single"),
    ];
    let mut w = cbrc_recorder::LogWriter::create(&log, false, "t", &specs, Default::default()).unwrap();
    let data = |bytes: &[u8]| [&cbrc_recorder::CDR_HEADER[..], bytes].concat();
    let t0 = 1_000_000_000u64;
    for k in 0..11u64 {
        let s = HalSteps { t_ns: t0 + 700 * k, seq: k, ..Default::default() };
        w.write(0, k as u32, s.t_ns, s.t_ns, &data(cbrc_recorder::wire::as_bytes(&s))).unwrap();
    }
    for k in 0..21u64 {
        let t = t0 + 100_000_000 * k;
        w.write(1, k as u32, t, t, &data(cbrc_recorder::wire::as_bytes(&HalStatus::default()))).unwrap();
    }
    w.write(2, 0, t0, t0, &data(cbrc_recorder::wire::as_bytes(&HalStatus::default()))).unwrap();
    w.finish(Default::default()).unwrap();
    let log_s = log.to_str().unwrap();
    let info = json(&["log", "info", log_s, "--json"]);
    assert_eq!(count(&info, "burst"), 11, "{info}");
    assert!(topic(&info, "burst")["rate_hz"].is_null(), "{info}");
    assert!(topic(&info, "single")["rate_hz"].is_null(), "{info}");
    assert!((rate(&info, "steady") - 10.0).abs() < 1e-9, "{info}");
    let out = cbrc(&["log", "info", log_s]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let row = |name: &str| {
        text.lines().find(|l| l.split_whitespace().next() == Some(&format!("cbrc/t/{name}"))).unwrap_or("").to_string()
    };
    assert_eq!(row("burst").split_whitespace().nth(3), Some("-"), "{text}");
    assert_eq!(row("steady").split_whitespace().nth(3), Some("10.0"), "{text}");
}

/// `cbrc bench replay --keep` never replaces a file, and a run leaves no temporary directory.
#[test]
fn bench_replay_keeps_only_new_files_and_cleans_up() {
    let dir = tempfile::tempdir().unwrap();
    let precious = dir.path().join("precious.txt");
    std::fs::write(&precious, "keep me\n").unwrap();
    let out = cbrc(&["bench", "replay", "--minutes", "0.1", "--runs", "1", "--keep", precious.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("the file exists"), "{out:?}");
    assert_eq!(std::fs::read_to_string(&precious).unwrap(), "keep me\n");
    // A short run without --keep: its temporary directory (named after its pid) is gone after.
    let child = std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["bench", "replay", "--minutes", "0.1", "--runs", "1", "--json"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id();
    let status = child.wait_with_output().unwrap().status;
    assert!(status.success(), "{status:?}");
    let leftover = std::env::temp_dir().join(format!("cbrc-bench-replay-{pid}"));
    assert!(!leftover.exists(), "{} left behind", leftover.display());
}

/// Runs `cbrc replay --realtime` into a `cbrc-estimator` of its own instance and compares
/// the states it publishes with those recorded in `log`.
fn realtime_into_an_estimator_process(log: &Path, recorded_states: u64) {
    use cbrc_shm_schema::{topic, EstimatorState};
    use std::io::{BufRead, BufReader};
    let instance = format!("rt{}", std::process::id());
    let node = cbrc_ipc::node(&format!("e2e-replay-observer-{}", std::process::id())).unwrap();
    let sub = cbrc_ipc::subscriber::<EstimatorState>(&node, &instance, topic::ESTIMATOR_STATE).unwrap();
    let mut est = std::process::Command::new(env!("CARGO_BIN_EXE_cbrc-estimator"))
        .args(["--instance", &instance])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(est.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    assert!(line.contains("ready"), "{line}");
    let mut replay = std::process::Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["replay", log.to_str().unwrap(), "--realtime", "--rate", "20", "--instance", &instance, "--json"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Drain while it runs (the subscriber holds 4096 states).
    let mut got = Vec::new();
    let mut done_at: Option<std::time::Instant> = None;
    while done_at.is_none_or(|t| t.elapsed() < Duration::from_millis(500)) {
        while let Ok(Some(s)) = sub.receive() {
            got.push(*s);
        }
        if done_at.is_none() {
            if let Some(status) = replay.try_wait().unwrap() {
                assert!(status.success(), "replay --realtime failed: {status}");
                done_at = Some(std::time::Instant::now());
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = replay.wait();
    // SAFETY: stopping our own child.
    unsafe { libc::kill(est.id() as i32, libc::SIGTERM) };
    let _ = est.wait();
    drop(sub);
    drop(node);
    let mut recorded = Vec::new();
    cbrc_recorder::for_each_message(log, |m| {
        if m.topic.ends_with("/estimator/state") {
            recorded.push(cbrc_recorder::decode::<EstimatorState>(m.data).map_err(|e| e.to_string())?);
        }
        Ok(())
    })
    .unwrap();
    assert_eq!(recorded.len() as u64, recorded_states);
    assert!(
        got.len() as u64 + 5 >= recorded_states,
        "{} states from the process, {recorded_states} recorded",
        got.len()
    );
    let same = got.iter().zip(&recorded).filter(|(a, b)| a == b).count();
    assert_eq!(same, got.len().min(recorded.len()), "the process's states differ from the recorded ones");
    assert!(cbrc_ipc::services_of(&instance).is_empty() || std::thread::panicking());
}

/// The top-level chunk records of an MCAP file: (offset, length of the record).
fn chunk_records(bytes: &[u8]) -> Vec<(usize, usize)> {
    let le = |b: &[u8]| b.iter().rev().fold(0u64, |a, &x| (a << 8) | u64::from(x)) as usize;
    let (mut pos, mut chunks) = (8, Vec::new());
    while pos + 9 <= bytes.len() {
        let (op, len) = (bytes[pos], le(&bytes[pos + 1..pos + 9]));
        if op == 0x06 {
            chunks.push((pos, 9 + len));
        }
        pos += 9 + len;
    }
    chunks
}

/// A simulated log as `cbrc bench replay` writes it (the recorder's writer, four topics, a
/// chunk every 100 ms), damaged as disks and copies do: a chunk overwritten (`info` reports
/// it, `export`, `plot` and `replay` refuse it naming it and `cbrc log recover`, which drops
/// exactly that chunk), garbage over the first chunk (the summary's schemas and channels let
/// every other chunk be read; the configuration record with it, so replay asks for the
/// configuration), the end cut off (read with a warning, exit 0).
#[test]
fn damaged_and_unfinished_logs_are_reported_refused_and_recovered() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("sim.mcap");
    let log_s = log.to_str().unwrap();
    json(&["bench", "replay", "--minutes", "0.1", "--runs", "1", "--keep", log_s, "--json"]);
    let info = json(&["log", "info", log_s, "--json"]);
    assert_eq!((info["complete"].as_bool(), info["damaged"].as_bool()), (Some(true), Some(false)), "{info}");
    let total = info["messages"].as_u64().unwrap();
    let bytes = std::fs::read(&log).unwrap();
    let chunks = chunk_records(&bytes);
    assert!(chunks.len() > 20, "{} chunks", chunks.len());
    let p = |name: &str| dir.path().join(name).to_str().unwrap().to_string();

    // Eight bytes of 0xff in the middle of a chunk (the audit's dd).
    let (at, len) = chunks[chunks.len() / 2];
    let mut hit = bytes.clone();
    hit[at + len / 2..at + len / 2 + 8].copy_from_slice(&[0xff; 8]);
    let bad = p("bad.mcap");
    std::fs::write(&bad, &hit).unwrap();
    let bi = json(&["log", "info", &bad, "--json"]);
    assert_eq!((bi["complete"].as_bool(), bi["damaged"].as_bool()), (Some(true), Some(true)), "{bi}");
    let d = &bi["damage"][0];
    assert_eq!(
        (d["kind"].as_str(), d["offset"].as_u64(), d["len"].as_u64()),
        (Some("chunk"), Some(at as u64), Some(len as u64))
    );
    let lost = d["messages"].as_u64().unwrap();
    assert!(lost > 100 && d["start_ns"].as_u64().is_some(), "{d}");
    assert_eq!(bi["messages_lost"].as_u64(), Some(lost));
    assert_eq!(bi["messages"].as_u64(), Some(total - lost));
    let text = cbrc(&["log", "info", &bad]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(text.contains("complete but DAMAGED") && text.contains(&format!("chunk at byte {at}")), "{text}");
    let csv = p("bad.csv");
    for args in [
        vec!["log", "export", &bad, "--topic", "estimator/state", "-o", &csv],
        vec!["log", "plot", &bad, "--topic", "estimator/state", "--field", "load_pos_m", "-o", &p("bad.svg")],
        vec!["replay", &bad, "--json"],
    ] {
        let out = cbrc(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(&format!("chunk at byte {at}")) && err.contains("cbrc log recover"), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
    assert!(!Path::new(&csv).exists(), "no partial export");
    let fixed = p("bad-fixed.mcap");
    let rec = json(&["log", "recover", &bad, "-o", &fixed, "--json"]);
    assert_eq!((rec["input_damaged"].as_bool(), rec["complete"].as_bool()), (Some(true), Some(true)), "{rec}");
    assert_eq!(rec["messages"].as_u64(), Some(total - lost), "{rec}");
    assert_eq!(rec["messages_lost"].as_u64(), Some(lost));
    assert_eq!(rec["dropped"][0]["offset"].as_u64(), Some(at as u64));
    let fi = json(&["log", "info", &fixed, "--json"]);
    assert_eq!((fi["complete"].as_bool(), fi["damaged"].as_bool()), (Some(true), Some(false)), "{fi}");
    assert_eq!(fi["messages"].as_u64(), Some(total - lost));
    json(&["replay", &fixed, "--json"]);

    // 4000 bytes of garbage at byte 100: over the first chunk (every schema and channel).
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut head = bytes.clone();
    for b in &mut head[100..4100] {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        *b = (seed >> 24) as u8;
    }
    let lost_chunks: Vec<_> = chunks.iter().filter(|(a, l)| *a < 4100 && a + l > 100).collect();
    let headp = p("head.mcap");
    std::fs::write(&headp, &head).unwrap();
    let hi = json(&["log", "info", &headp, "--json"]);
    assert_eq!(hi["damaged"].as_bool(), Some(true), "{hi}");
    assert_eq!(hi["topics"].as_array().unwrap().len(), 4, "every topic, from the summary: {hi}");
    let lost = hi["messages_lost"].as_u64().unwrap();
    assert!(lost > 0 && lost < 600 * lost_chunks.len() as u64, "{hi}");
    assert_eq!(hi["messages"].as_u64(), Some(total - lost));
    let headf = p("head-fixed.mcap");
    let rec = json(&["log", "recover", &headp, "-o", &headf, "--json"]);
    assert_eq!(rec["messages"].as_u64(), Some(total - lost), "{rec}");
    // The first chunk held the configuration record: replay refuses to guess it, and replays
    // with the configuration given (the bench's stack ran the prototype).
    let refused = cbrc(&["replay", &headf, "--json"]);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && err.contains("configuration record") && err.contains("--estimator-config"),
        "{err}"
    );
    let proto = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/prototype.toml");
    let r = json(&["replay", &headf, "--json", "--estimator-config", proto]);
    assert!(r["estimates"].as_u64().unwrap() > 0, "{r}");

    // The end cut off: read with a one-line warning on stderr, exit 0.
    let cut = p("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let csv = p("cut.csv");
    for (args, complete) in [
        (vec!["log", "export", &cut, "--topic", "hal/steps", "-o", &csv, "--json"], false),
        (vec!["log", "plot", &cut, "--topic", "estimator/state", "--field", "load_pos_m", "-o", &p("cut.svg")], false),
        (vec!["replay", &cut, "--json"], false),
        (vec!["log", "export", log_s, "--topic", "hal/steps", "-o", &csv, "--json"], true),
        (vec!["replay", log_s, "--json"], true),
    ] {
        let out = cbrc(&args);
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        let err = String::from_utf8_lossy(&out.stderr);
        let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning:")).collect();
        if complete {
            assert!(warnings.is_empty(), "{args:?}: {err}");
        } else {
            assert_eq!(warnings.len(), 1, "{args:?}: {err}");
            assert!(
                warnings[0].contains("is unfinished (no summary/footer): read ")
                    && warnings[0].contains("cbrc log recover"),
                "{err}"
            );
        }
        if args[1] == "export" {
            let e: Value = serde_json::from_slice(&out.stdout).unwrap();
            assert_eq!(e["complete"].as_bool(), Some(complete), "{e}");
        }
    }
    // Tester's finding (2026-12-25): `calibrate swing` read an unfinished log without a word. It
    // warns as the others do (this log holds no free swing: the fit then fails, after the warning).
    for (log, complete) in [(cut.as_str(), false), (log_s, true)] {
        let out = cbrc(&["calibrate", "swing", log, "--json"]);
        let err = String::from_utf8_lossy(&out.stderr);
        let warnings: Vec<&str> = err.lines().filter(|l| l.starts_with("warning:")).collect();
        if complete {
            assert!(warnings.is_empty(), "{log}: {err}");
        } else {
            assert_eq!(warnings.len(), 1, "{log}: {err}");
            assert!(warnings[0].contains("is unfinished (no summary/footer): read "), "{err}");
        }
    }
}
