//! Tester's findings of 2026-12-24 on the logs (session 29): a serial-emu log's `sim/truth` was
//! never compared with the replayed estimates; `cbrc log info` gave a restarted recorder's log
//! the span of the old stamps it re-received; `cbrc calibrate swing` exited 1 for a missing log;
//! a log cut before its first chunk said "the log has " and nothing more.

mod common;
use common::{cbrc, json, Stack, ONE_AT_A_TIME};
use serde_json::Value;
use std::path::Path;
use std::time::{Duration, Instant};

fn topic<'a>(info: &'a Value, suffix: &str) -> &'a Value {
    info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"].as_str().unwrap().ends_with(&format!("/{suffix}")))
        .unwrap_or_else(|| panic!("topic {suffix} missing from {info}"))
}

fn stderr_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Finding A: `cbrc replay` of a log recorded with `--backend serial-emu` compares the estimates
/// with the emulator's `sim/truth` (stamped when the emulator publishes it, on its own plant
/// clock: never a step message's time, so the replay had compared nothing and said nothing:
/// `"vs_truth": null`).
#[test]
fn a_serial_emu_log_is_compared_with_the_emulator_s_truth() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("emu.mcap");
    let stack = Stack::start_with("lfa", &["--backend", "serial-emu", "--record", log.to_str().unwrap()]);
    json(&stack.args(&["reset", "--json"]));
    let m = json(&stack.args(&["move", "--x", "0.25", "--y", "0.20", "--wait", "--json"]));
    assert_eq!(m["final_state"], "idle", "{m}");
    std::thread::sleep(Duration::from_millis(500));
    drop(stack);
    let log_s = log.to_str().unwrap();
    let info = json(&["log", "info", log_s, "--json"]);
    assert!(topic(&info, "sim/truth")["count"].as_u64().unwrap() > 1000, "{info}");

    let out = cbrc(&["replay", log_s, "--json"]);
    assert!(out.status.success(), "{}", stderr_of(&out));
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    let vs = &r["vs_truth"];
    assert_eq!(vs["clock"], "cbrc-mcu-emu", "{r}");
    assert!(r["vs_truth_skipped"].is_null(), "{r}");
    let estimates = r["estimates"].as_u64().unwrap();
    let compared = vs["compared"].as_u64().unwrap();
    // All but those after the emulator stopped (it stops before the HAL's last messages).
    assert!(compared as f64 >= 0.95 * estimates as f64, "{compared} of {estimates} compared: {r}");
    assert_eq!(vs["without_truth"].as_u64().unwrap(), estimates - compared, "{r}");
    // The tester's log: 0.59 mm, 0.0008 rad (on the sim backend about 0.3 mm).
    assert!(vs["pos_rmse_m"].as_f64().unwrap() < 5e-3, "{r}");
    assert!(vs["swing_rmse_rad"].as_f64().unwrap() < 0.01, "{r}");
    assert!(!stderr_of(&out).contains("not compared"), "{}", stderr_of(&out));
    // The replay still reproduces the recorded estimates.
    assert_eq!(r["vs_recorded"]["identical"], r["vs_recorded"]["compared"], "{r}");
    let out = cbrc(&["replay", log_s]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("vs truth: load position RMSE") && text.contains("the emulator's truth"), "{text}");
}

/// Finding A, the other side: where the estimates cannot be compared with the truth the replay
/// says why, in the JSON (`vs_truth_skipped`) and, when the log has a truth, on stderr.
#[test]
fn a_truth_that_cannot_be_paired_is_said_so() {
    use cbrc_recorder::topics::TopicSpec;
    use cbrc_shm_schema::{topic as t, HalSteps, SimTruth};
    let dir = tempfile::tempdir().unwrap();
    let ms = 1_000_000u64;
    let write = |name: &str, truth_from_ns: Option<u64>| {
        let log = dir.path().join(name);
        let specs = [TopicSpec::of::<HalSteps>(t::HAL_STEPS), TopicSpec::of::<SimTruth>(t::SIM_TRUTH)];
        let mut w = cbrc_recorder::LogWriter::create(&log, false, "t", &specs, Default::default()).unwrap();
        for k in 1..=300u64 {
            let s = HalSteps { t_ns: k * ms + 333, seq: k, steps: [2900, 2900], ..Default::default() };
            w.write(0, k as u32, s.t_ns, s.t_ns, &cbrc_recorder::encode(&s)).unwrap();
        }
        if let Some(from) = truth_from_ns {
            for k in 1..=300u64 {
                let h = SimTruth { t_ns: from + k * ms + 40_000, seq: k, ..Default::default() };
                w.write(1, k as u32, h.t_ns, h.t_ns, &cbrc_recorder::encode(&h)).unwrap();
            }
        }
        w.finish(Default::default()).unwrap();
        log
    };
    // No truth: said in the JSON and the text, no warning.
    let none = write("none.mcap", None);
    let out = cbrc(&["replay", none.to_str().unwrap(), "--json"]);
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(r["vs_truth"].is_null(), "{r}");
    assert_eq!(r["vs_truth_skipped"], "the log has no sim/truth messages", "{r}");
    assert!(!stderr_of(&out).contains("warning"), "{}", stderr_of(&out));
    let out = cbrc(&["replay", none.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&out.stdout).contains("vs truth: not compared: the log has no sim/truth"));
    // A truth of another time (10 s after the estimates): warned about, with the reason.
    let later = write("later.mcap", Some(10_000 * ms));
    let out = cbrc(&["replay", later.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr_of(&out));
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(r["vs_truth"].is_null(), "{r}");
    let why = r["vs_truth_skipped"].as_str().unwrap();
    assert!(why.contains("no estimate lies between two consecutive sim/truth messages"), "{why}");
    let err = stderr_of(&out);
    assert!(err.contains("warning: the estimates were not compared with the log's 300 sim/truth messages"), "{err}");
}

/// Finding B: a recorder killed with SIGKILL and restarted re-receives `planner/params` from
/// the planner's history, stamped at the planner's start; `cbrc log info` gave its log the span
/// from those stamps (90.9 s for a recorder that ran 83.5 s). The recorder now writes the receive
/// time as the log time and the stamp as the publish time (MCAP's meanings), and `info` reports
/// the span of the recording, naming the topics stamped before it.
#[test]
fn a_restarted_recorder_s_log_spans_its_own_recording() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("run.mcap");
    let stack = Stack::start_with("lfb", &["--record", log.to_str().unwrap()]);
    json(&stack.args(&["param", "set", "tension_margin_n", "0.06", "--json"]));
    std::thread::sleep(Duration::from_millis(1000));
    let pid = stack.pid_of("cbrc-recorder");
    // SAFETY: killing a process of this test's stack.
    unsafe { libc::kill(pid as libc::pid_t, libc::SIGKILL) };
    let next = dir.path().join("run-restart1.mcap");
    let t0 = Instant::now();
    while !next.exists() {
        assert!(t0.elapsed() < Duration::from_secs(20), "no {} after the recorder was killed", next.display());
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(2000));
    drop(stack);
    let next_s = next.to_str().unwrap();
    let info = json(&["log", "info", next_s, "--json"]);
    assert_eq!(info["complete"], true, "{info}");
    assert_eq!(info["log_time"], "received", "{info}");
    let span_s = info["duration_s"].as_f64().unwrap();
    let recorded_s: f64 = info["recorder_stats"]["duration_s"].as_str().unwrap().parse().unwrap();
    // The messages were received while the recorder ran.
    assert!(span_s <= recorded_s + 1e-3 && span_s > recorded_s - 1.0, "{span_s} s of {recorded_s} s: {info}");
    // The parameters it received again keep their stamps of the planner's start: the span from
    // the stamps (what `info` said) is longer by the time before the recorder's restart.
    let params = topic(&info, "planner/params");
    let start = info["recording_start_ns"].as_u64().unwrap();
    assert!(start <= info["start_ns"].as_u64().unwrap(), "{info}");
    assert!(params["first_stamp_ns"].as_u64().unwrap() + 1_000_000_000 < start, "{params}");
    let stamps_s = (info["stamp_end_ns"].as_u64().unwrap() - info["stamp_start_ns"].as_u64().unwrap()) as f64 * 1e-9;
    assert!(stamps_s > span_s + 1.0, "stamps over {stamps_s} s, received over {span_s} s");
    let before = info["stamped_before_start"].as_array().unwrap();
    assert!(before.iter().any(|b| b["topic"].as_str().unwrap().ends_with("/planner/params")), "{info}");
    assert!(before.iter().all(|b| !b["topic"].as_str().unwrap().ends_with("/hal/steps")), "{info}");
    let out = cbrc(&["log", "info", next_s]);
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().find(|l| l.contains("stamped before the recording began")).unwrap_or("");
    assert!(line.contains("planner/params from"), "{text}");
    assert!(text.contains(&format!("over {span_s:.3} s (log time, received")), "{text}");
    // A sim-backend log's truth is still paired with the step messages' times.
    let r = json(&["replay", next_s, "--json"]);
    assert_eq!(r["vs_truth"]["clock"], "hal/steps", "{r}");
    assert!(r["vs_truth"]["pos_rmse_m"].as_f64().unwrap() < 0.01, "{r}");
}

/// Finding B, a log of the former convention (log time = the message's stamp, publish time =
/// receive time; its start record has no `log_time`) reads as the one of today: the span of
/// the receive times, the old stamps named.
#[test]
fn both_time_conventions_give_the_span_of_the_recording() {
    use cbrc_recorder::topics::TopicSpec;
    use cbrc_shm_schema::{HalSteps, ParamRecord};
    let dir = tempfile::tempdir().unwrap();
    let s = 1_000_000_000u64;
    let write = |name: &str, received_as_log_time: bool| {
        let log = dir.path().join(name);
        let specs = [TopicSpec::of::<HalSteps>("hal/steps"), TopicSpec::of::<ParamRecord>("planner/params")];
        let mut meta = std::collections::BTreeMap::from([("recorder_version".to_string(), "0.1.0".to_string())]);
        if received_as_log_time {
            meta.insert(cbrc_recorder::META_LOG_TIME.to_string(), cbrc_recorder::LOG_TIME_RECEIVED.to_string());
        }
        let mut w = cbrc_recorder::LogWriter::create(&log, false, "t", &specs, meta).unwrap();
        let mut put = |topic: usize, seq: u64, stamp: u64, received: u64, data: &[u8]| {
            let (log_time, publish_time) = if received_as_log_time { (received, stamp) } else { (stamp, received) };
            w.write(topic, seq as u32, log_time, publish_time, data).unwrap();
        };
        // Two parameters from the planner's history, stamped at 2 s, received at 10 s.
        for k in 1..=2u64 {
            let p = ParamRecord { t_ns: 2 * s + k, seq: k, ..Default::default() };
            put(1, k, p.t_ns, 10 * s + k, &cbrc_recorder::encode(&p));
        }
        for k in 0..=2000u64 {
            let m = HalSteps { t_ns: 10 * s + k * 1_000_000, seq: k + 1, ..Default::default() };
            put(0, k + 1, m.t_ns, m.t_ns + 50_000, &cbrc_recorder::encode(&m));
        }
        w.finish(Default::default()).unwrap();
        log
    };
    for (name, received) in [("old.mcap", false), ("new.mcap", true)] {
        let log = write(name, received);
        let info = json(&["log", "info", log.to_str().unwrap(), "--json"]);
        assert_eq!(info["log_time"], if received { "received" } else { "stamp" }, "{info}");
        assert!((info["duration_s"].as_f64().unwrap() - 2.00005).abs() < 1e-6, "{name}: {info}");
        assert_eq!(info["stamp_start_ns"].as_u64(), Some(2 * s + 1), "{name}: {info}");
        let before = &info["stamped_before_start"][0];
        assert_eq!(before["topic"], "cbrc/t/planner/params", "{name}: {info}");
        assert!((before["s_before"].as_f64().unwrap() - 8.0).abs() < 1e-3, "{name}: {info}");
        assert!((topic(&info, "hal/steps")["rate_hz"].as_f64().unwrap() - 1000.0).abs() < 0.5, "{name}: {info}");
    }
}

/// Finding C: every command that reads a file the user names says a missing one is bad input
/// (exit 2), `calibrate swing` too (it said exit 1: "log ... not found").
#[test]
fn a_missing_input_file_is_exit_2_for_every_command_that_reads_one() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.mcap");
    let missing = missing.to_str().unwrap();
    let toml = dir.path().join("missing.toml");
    let toml = toml.to_str().unwrap();
    let d = dir.path().to_str().unwrap();
    let svg = dir.path().join("p.svg");
    let svg = svg.to_str().unwrap();
    let log = dir.path().join("tiny.mcap");
    {
        use cbrc_recorder::topics::TopicSpec;
        let specs = [TopicSpec::of::<cbrc_shm_schema::HalSteps>("hal/steps")];
        let w = cbrc_recorder::LogWriter::create(&log, false, "t", &specs, Default::default()).unwrap();
        w.finish(Default::default()).unwrap();
    }
    let log = log.to_str().unwrap();
    let cases: Vec<Vec<&str>> = vec![
        vec!["calibrate", "swing", missing],
        vec!["calibrate", "swing", missing, "--json"],
        vec!["calibrate", "swing", d],
        vec!["calibrate", "swing", log, "--config", toml],
        vec!["log", "plot", missing, "--topic", "hal/steps", "--field", "steps", "-o", svg],
        vec!["log", "info", missing],
        vec!["log", "export", missing, "--topic", "hal/steps", "-o", "/dev/null"],
        vec!["replay", missing],
        vec!["replay", log, "--estimator-config", toml],
        vec!["tune", "--moves", toml],
        vec!["tune", "--config", toml],
        vec!["eval", "estimator", "--config", toml],
        vec!["design", "taut", "--config", toml],
    ];
    for args in cases {
        let out = cbrc(&args);
        let err = stderr_of(&out);
        assert_eq!(out.status.code(), Some(2), "cbrc {args:?}: {err}");
        assert!(err.contains(dir.path().to_str().unwrap()), "cbrc {args:?} names the path: {err}");
    }
}

/// Finding D: a log cut before its first chunk (which declares the channels) was complete says
/// it has no channels at all, suspects a truncated file and names `cbrc log recover` (which
/// cannot restore them: its copy of such a file has none either, and says that nothing was
/// recorded in it); it said "no topic "hal/steps": the log has " and nothing more.
#[test]
fn a_log_cut_before_its_channels_says_it_has_none() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("whole.mcap");
    let stack = Stack::start_with("lfd", &["--record", log.to_str().unwrap()]);
    std::thread::sleep(Duration::from_millis(500));
    drop(stack);
    let bytes = std::fs::read(&log).unwrap();
    assert!(bytes.len() > 10_000);
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..100]).unwrap();
    let recovered = dir.path().join("recovered.mcap");
    let rec = cbrc(&["log", "recover", cut.to_str().unwrap(), "-o", recovered.to_str().unwrap()]);
    assert!(rec.status.success(), "{}", stderr_of(&rec));
    let check = |path: &Path, words: &[&str]| {
        let p = path.to_str().unwrap();
        let csv = dir.path().join("x.csv");
        let svg = dir.path().join("x.svg");
        let commands: Vec<Vec<&str>> = vec![
            vec!["log", "export", p, "--topic", "hal/steps", "-o", csv.to_str().unwrap()],
            vec!["log", "plot", p, "--topic", "hal/steps", "--field", "steps", "-o", svg.to_str().unwrap()],
            vec!["replay", p],
            vec!["calibrate", "swing", p],
        ];
        for args in commands {
            let out = cbrc(&args);
            let err = stderr_of(&out);
            assert_eq!(out.status.code(), Some(2), "cbrc {args:?}: {err}");
            let line = err.lines().find(|l| l.starts_with("error: ")).unwrap_or("");
            assert!(line.contains("the log has no channels (no topics) at all"), "cbrc {args:?}: {err}");
            for w in words {
                assert!(line.contains(w), "cbrc {args:?}: {w:?} in {err}");
            }
            assert!(!line.ends_with("the log has "), "{line}");
        }
        let info = json(&["log", "info", p, "--json"]);
        let why = info["no_channels"].as_str().unwrap_or_else(|| panic!("{info}"));
        for w in words {
            assert!(why.contains(w), "{w:?} in {why}");
        }
        let out = cbrc(&["log", "info", p]);
        assert!(String::from_utf8_lossy(&out.stdout).contains("no channels (no topics) at all"));
    };
    check(&cut, &["unfinished", "truncated", "cbrc log recover"]);
    check(&recovered, &["nothing was recorded in it"]);
}
