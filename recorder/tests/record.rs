//! End-to-end tests of the real `cbrc-recorder` binary: a test node publishes on an instance
//! of its own, the recorder child records it, and the MCAP file is read back — after a
//! SIGTERM (finished file, summary and index), after a SIGKILL (unfinished file, loss bounded
//! by the flush period) and after a stall (overflow losses counted).

mod common;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use cbrc_recorder::{decode, for_each_message, read_log, recover, LogEnd, LogSummary, Recordable};
use cbrc_shm_schema::{
    topic, EstimatorState, HalStatus, HalSteps, HalTension, Knot, PlannerStatus, SimTruth, Trajectory,
};
use common::*;

fn steps(seq: u64) -> HalSteps {
    let i = seq as i64;
    HalSteps {
        t_ns: now_ns(),
        seq,
        steps: [i, -2 * i],
        commanded_alpha_rad: [seq as f64 * 1e-3, -(seq as f64) * 2e-3],
        hal_state: 2,
        plan_id: 7,
        ..Default::default()
    }
}

fn tension(seq: u64) -> HalTension {
    HalTension {
        t_ns: now_ns(),
        seq,
        sample_t_ns: now_ns(),
        cell_index: seq % 3,
        cable_code: 31,
        tension_n: 10.0 + seq as f64 * 0.01,
        raw: 8_000_000.0 + seq as f64,
    }
}

fn hal_status(seq: u64) -> HalStatus {
    HalStatus { t_ns: now_ns(), seq, schema_version: 1, state: 1, cycles: seq * 100, pid: 42, ..Default::default() }
}

fn trajectory(seq: u64) -> Trajectory {
    let mut t = Trajectory {
        t_ns: now_ns(),
        seq,
        plan_id: seq,
        start_t_ns: now_ns() + 5_000_000,
        n_knots: 3,
        ..Default::default()
    };
    for k in 0..3 {
        t.knots[k] = Knot {
            t_s: k as f64 * 0.1,
            alpha_rad: [seq as f64, k as f64],
            dalpha_rad_s: [0.5, -0.5],
            ddalpha_rad_s2: [1.0, 2.0],
        };
    }
    t.knots[cbrc_shm_schema::MAX_KNOTS - 1].t_s = 99.0;
    t
}

fn planner_status(seq: u64) -> PlannerStatus {
    PlannerStatus {
        t_ns: now_ns(),
        seq,
        plan_id: seq,
        feasible: 1,
        solve_ms: 4.5,
        duration_s: 1.66,
        ..Default::default()
    }
}

fn estimate(seq: u64) -> EstimatorState {
    let mut e = EstimatorState { t_ns: now_ns(), seq, load_mass_kg: 0.5, outliers: seq / 10, ..Default::default() };
    e.cov_diag[11] = seq as f64;
    e.swing_rad = [0.01, -0.02];
    e
}

fn truth(seq: u64) -> SimTruth {
    SimTruth {
        t_ns: now_ns(),
        seq,
        tensions_n: [1.0, 2.0, 3.0, 4.0, 5.0, seq as f64],
        slack_mask: 0b10,
        ..Default::default()
    }
}

/// All the test's publishers.
struct Pubs {
    steps: Pub<HalSteps>,
    tension: Pub<HalTension>,
    status: Pub<HalStatus>,
    traj: Pub<Trajectory>,
    pstatus: Pub<PlannerStatus>,
    est: Pub<EstimatorState>,
    truth: Pub<SimTruth>,
}

impl Pubs {
    fn new(node: &iceoryx2::node::Node<iceoryx2::prelude::ipc::Service>, instance: &str) -> Self {
        Self {
            steps: Pub::new(node, instance, topic::HAL_STEPS),
            tension: Pub::new(node, instance, topic::HAL_TENSION),
            status: Pub::new(node, instance, topic::HAL_STATUS),
            traj: Pub::new(node, instance, topic::PLANNER_TRAJECTORY),
            pstatus: Pub::new(node, instance, topic::PLANNER_STATUS),
            est: Pub::new(node, instance, topic::ESTIMATOR_STATE),
            truth: Pub::new(node, instance, topic::SIM_TRUTH),
        }
    }

    fn subscribers(&self) -> [usize; 7] {
        [
            self.steps.subscribers(),
            self.tension.subscribers(),
            self.status.subscribers(),
            self.traj.subscribers(),
            self.pstatus.subscribers(),
            self.est.subscribers(),
            self.truth.subscribers(),
        ]
    }

    fn wait_for_recorder(&self, rec: &mut RecorderChild) {
        wait_until("the recorder's subscribers", || {
            if let Some(status) = rec.exited() {
                panic!("recorder exited early ({status}): {}", rec.stderr());
            }
            self.subscribers().iter().all(|&n| n >= 1)
        });
    }
}

/// Decodes every message of topic `suffix` in `log` as `T`, checking log and publish times.
fn decoded<T: Recordable>(path: &std::path::Path, suffix: &str) -> Vec<T> {
    let mut out = Vec::new();
    let mut last_log = 0u64;
    for_each_message(path, |m| {
        if m.topic.ends_with(&format!("/{suffix}")) {
            let v = decode::<T>(m.data).map_err(|e| e.to_string())?;
            // Log time = receive time, in file order; publish time = the message's stamp.
            if m.log_time < last_log {
                return Err(format!("{suffix}: log time went back from {last_log} to {}", m.log_time));
            }
            if m.t_ns() != Some(m.publish_time) {
                return Err(format!("{suffix}: publish time {} is not the stamp {:?}", m.publish_time, m.t_ns()));
            }
            if m.log_time < m.publish_time {
                return Err(format!("{suffix}: received ({}) before published ({})", m.log_time, m.publish_time));
            }
            last_log = m.log_time;
            out.push(v);
        }
        Ok(())
    })
    .expect("read log");
    out
}

fn stats(summary: &LogSummary) -> &BTreeMap<String, String> {
    summary.metadata.get("cbrc-recorder-stats").expect("stats metadata")
}

#[test]
fn sigterm_finishes_a_complete_indexed_file_with_every_message() {
    let instance = unique_instance();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("log.mcap");
    // The recorder creates the services; the test opens them afterwards.
    let mut rec = RecorderChild::start(&instance, &out, 100, dir.path());
    let node = test_node();
    let mut p = Pubs::new(&node, &instance);
    p.wait_for_recorder(&mut rec);

    const N: u64 = 2000;
    for i in 1..=N {
        p.steps.send(steps(i));
        p.est.send(estimate(i));
        p.truth.send(truth(i));
        if i % 10 == 0 {
            let s = p.tension.sent.len() as u64 + 1;
            p.tension.send(tension(s));
        }
        if i % 40 == 0 {
            let s = p.status.sent.len() as u64 + 1;
            p.status.send(hal_status(s));
        }
        if i % 200 == 0 {
            let s = p.traj.sent.len() as u64 + 1;
            p.traj.send(trajectory(s));
            p.pstatus.send(planner_status(s));
        }
        if i % 4 == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    rec.signal(libc::SIGTERM);
    let status = rec.wait(Duration::from_secs(20));
    let stderr = rec.stderr();
    assert!(status.success(), "recorder failed ({status}): {stderr}");
    let summary_line = stderr.lines().find(|l| l.contains(" messages, ")).expect("summary line");
    eprintln!("{summary_line}");
    assert!(summary_line.contains(&format!("hal/steps {N}")), "{summary_line}");
    assert!(summary_line.contains(" 0 dropped"), "{summary_line}");

    // To inspect the log with other tools: CBRC_KEEP_LOG=/path/to/copy.mcap.
    if let Some(keep) = std::env::var_os("CBRC_KEEP_LOG") {
        std::fs::copy(&out, keep).unwrap();
    }

    // Our reader: complete, counts, schemas, encodings, metadata.
    let log = read_log(&out).unwrap();
    assert_eq!(log.end, LogEnd::Complete);
    let expected = [
        (topic::HAL_STEPS, N, "cbrc/HalSteps"),
        (topic::HAL_TENSION, N / 10, "cbrc/HalTension"),
        (topic::HAL_STATUS, N / 40, "cbrc/HalStatus"),
        (topic::PLANNER_TRAJECTORY, N / 200, "cbrc/Trajectory"),
        (topic::PLANNER_STATUS, N / 200, "cbrc/PlannerStatus"),
        (topic::ESTIMATOR_STATE, N, "cbrc/EstimatorState"),
        (topic::SIM_TRUTH, N, "cbrc/SimTruth"),
    ];
    for (t, n, schema) in expected {
        let ts = log.topic(t).unwrap_or_else(|| panic!("no channel for {t}"));
        assert_eq!(ts.topic, format!("cbrc/{instance}/{t}"));
        assert_eq!(ts.count, n, "{t}");
        assert_eq!(ts.schema_name, schema);
        assert_eq!(ts.schema_encoding, "ros2msg");
        assert_eq!(ts.message_encoding, "cdr");
        assert_eq!(ts.log_time_regressions, 0, "{t}");
        assert!(ts.first_log_time <= ts.last_log_time);
        assert_eq!(stats(&log)[&format!("{t}.written")], n.to_string());
        assert_eq!(stats(&log)[&format!("{t}.dropped_overflow")], "0");
    }
    assert_eq!(log.metadata["cbrc-recorder"]["instance"], instance);
    let total: u64 = expected.iter().map(|e| e.1).sum();
    assert_eq!(log.summary_message_count, Some(total));
    assert!(log.indexed_chunks >= 1);

    // Every message decodes back to exactly what was sent, in order.
    assert_eq!(decoded::<HalSteps>(&out, topic::HAL_STEPS), p.steps.sent);
    assert_eq!(decoded::<HalTension>(&out, topic::HAL_TENSION), p.tension.sent);
    assert_eq!(decoded::<HalStatus>(&out, topic::HAL_STATUS), p.status.sent);
    assert_eq!(decoded::<Trajectory>(&out, topic::PLANNER_TRAJECTORY), p.traj.sent);
    assert_eq!(decoded::<PlannerStatus>(&out, topic::PLANNER_STATUS), p.pstatus.sent);
    assert_eq!(decoded::<EstimatorState>(&out, topic::ESTIMATOR_STATE), p.est.sent);
    assert_eq!(decoded::<SimTruth>(&out, topic::SIM_TRUTH), p.truth.sent);

    // The reference reader: strict linear read, summary, and indexed (per-chunk) reads.
    let bytes = std::fs::read(&out).unwrap();
    let strict: Vec<_> = mcap::MessageStream::new(&bytes).unwrap().collect::<Result<_, _>>().unwrap();
    assert_eq!(strict.len() as u64, total);
    let summary = mcap::Summary::read(&bytes).unwrap().expect("summary section");
    let st = summary.stats.as_ref().expect("statistics");
    assert_eq!(st.message_count, total);
    let topics = cbrc_recorder::topics::recorded_topics();
    assert_eq!(st.channel_count as usize, topics.len());
    let schemas: std::collections::BTreeSet<&str> = topics.iter().map(|t| t.schema_name).collect();
    assert_eq!(st.schema_count as usize, schemas.len());
    assert!(!summary.chunk_indexes.is_empty());
    let mut indexed = 0u64;
    let mut indexed_entries = 0u64;
    for ci in &summary.chunk_indexes {
        assert_eq!(ci.compression, "zstd");
        for m in summary.stream_chunk(&bytes, ci).unwrap() {
            let m = m.unwrap();
            assert_eq!(&m.data[..4], &[0, 1, 0, 0]);
            indexed += 1;
        }
        // Message indexes of the chunk, by channel (the first chunk holds only the schemas
        // and channels, and has none).
        if !ci.message_index_offsets.is_empty() {
            let idx = summary.read_message_indexes(&bytes, ci).unwrap();
            indexed_entries += idx.values().map(|v| v.len() as u64).sum::<u64>();
        }
    }
    assert_eq!(indexed_entries, total);
    assert_eq!(indexed, total);
    let steps_channel = summary.channels.values().find(|c| c.topic.ends_with("/hal/steps")).unwrap();
    assert_eq!(st.channel_message_counts[&steps_channel.id], N);
    let schema = steps_channel.schema.as_ref().unwrap();
    assert_eq!(schema.encoding, "ros2msg");
    assert!(std::str::from_utf8(&schema.data).unwrap().starts_with("uint64 t_ns\nuint64 seq\nint64[2] steps\n"));

    let recorder_pid = rec.pid();
    drop(rec);
    drop(p);
    drop(node);
    assert_instance_gone(&instance, recorder_pid);
}

#[test]
fn sigkill_loses_at_most_the_last_flush_period() {
    let instance = unique_instance();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed.mcap");
    // This time the test creates the services and the recorder opens them.
    let node = test_node();
    let mut p = Pubs::new(&node, &instance);
    let mut rec = RecorderChild::start(&instance, &out, 100, dir.path());
    p.wait_for_recorder(&mut rec);
    let recorder_pid = rec.pid();

    // About 1 kHz for 1.5 s, as the HAL would.
    let start = Instant::now();
    let mut sent_at = Vec::new();
    let period = Duration::from_millis(1);
    let mut next = Instant::now();
    let mut i = 0u64;
    while start.elapsed() < Duration::from_millis(1500) {
        i += 1;
        p.steps.send(steps(i));
        p.truth.send(truth(i));
        sent_at.push(Instant::now());
        if i.is_multiple_of(100) {
            p.status.send(hal_status(i / 100));
        }
        next += period;
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
    }
    rec.signal(libc::SIGKILL);
    let killed_at = Instant::now();
    let killed_ns = now_ns();
    let status = rec.wait(Duration::from_secs(10));
    assert!(!status.success());

    let log = read_log(&out).unwrap();
    let LogEnd::Unfinished { reason } = &log.end else { panic!("a killed recorder cannot have finished the file") };
    eprintln!("unfinished file: {reason}");
    // Nothing for indexed readers: no summary.
    let bytes = std::fs::read(&out).unwrap();
    assert!(!matches!(mcap::Summary::read(&bytes), Ok(Some(_))));

    // What is there is an exact prefix of what was sent.
    let got = decoded::<HalSteps>(&out, topic::HAL_STEPS);
    assert!(!got.is_empty(), "nothing recovered");
    assert_eq!(got[..], p.steps.sent[..got.len()]);
    let got_truth = decoded::<SimTruth>(&out, topic::SIM_TRUTH);
    assert_eq!(got_truth[..], p.truth.sent[..got_truth.len()]);

    // The reference reader with skip-end-magic recovers the same messages.
    let mut reference = 0u64;
    let file = std::io::BufReader::new(std::fs::File::open(&out).unwrap());
    let opts = mcap::sans_io::LinearReaderOptions::default().with_skip_end_magic(true);
    for m in mcap::io::MessageReader::new_with_options(file, opts) {
        match m {
            Ok(_) => reference += 1,
            Err(e) => {
                eprintln!("reference reader stopped: {e}");
                break;
            }
        }
    }
    assert_eq!(reference, log.message_count());

    // The recorder's side: receive time of the last message that reached the disk.
    let mut last_recv = 0u64;
    for_each_message(&out, |m| {
        last_recv = last_recv.max(m.log_time);
        Ok(())
    })
    .unwrap();
    eprintln!(
        "SIGKILL: last message on disk was received {:.1} ms before the kill",
        (killed_ns - last_recv) as f64 * 1e-6
    );
    let sent = p.steps.sent.len();
    let last = got.len() - 1;
    let lost = sent - got.len();
    let window = killed_at.duration_since(sent_at[last]);
    eprintln!(
        "SIGKILL: sent {sent} hal/steps, recovered {}, lost {lost} = the last {:.1} ms before the kill (flush 100 ms)",
        got.len(),
        window.as_secs_f64() * 1e3
    );
    assert!(window <= Duration::from_millis(200), "lost the last {window:?} (> 200 ms)");

    // `recover` rewrites it into a complete, indexed file with the same messages.
    let fixed = dir.path().join("recovered.mcap");
    let from = recover(&out, &fixed).unwrap();
    assert_eq!(from.message_count(), log.message_count());
    let again = read_log(&fixed).unwrap();
    assert_eq!(again.end, LogEnd::Complete);
    assert_eq!(again.message_count(), log.message_count());
    assert_eq!(again.topic(topic::HAL_STEPS).unwrap().count, got.len() as u64);
    assert!(again.metadata.contains_key("cbrc-recorder"));
    assert!(again.metadata.contains_key("cbrc-recover"));
    let fixed_bytes = std::fs::read(&fixed).unwrap();
    let s = mcap::Summary::read(&fixed_bytes).unwrap().expect("summary");
    assert_eq!(s.stats.unwrap().message_count, log.message_count());
    assert_eq!(decoded::<HalSteps>(&fixed, topic::HAL_STEPS), got);

    // The dead recorder's resources go with a cleanup of dead nodes. iceoryx2 skips a dead node
    // that another process of the instance is cleaning up at that moment (seen once in a
    // fresh-clone CI run under load: `failed_cleanups: 1`); then this one waits for it, and
    // the node must be gone once no cleanup is left to fail (the instance's files are checked
    // below). Nor does it find the node when another node has cleaned it up already: iceoryx2
    // cleans up dead nodes when a node is created, and this binary's other tests create theirs
    // in parallel (seen once in a fresh-clone CI run: `cleanups: 0, failed_cleanups: 0`); the
    // instance's files, checked below, show whether it is gone.
    let cleaned = node.blocking_cleanup_dead_nodes(Duration::from_secs(5));
    if cleaned.cleanups == 0 && cleaned.failed_cleanups > 0 {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let again = node.blocking_cleanup_dead_nodes(Duration::from_secs(1));
            if again.failed_cleanups == 0 {
                break;
            }
            assert!(Instant::now() < deadline, "the dead recorder is never cleaned up: {again:?}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    drop(rec);
    drop(p);
    drop(node);
    assert_instance_gone(&instance, recorder_pid);
}

#[test]
fn overflow_while_stalled_is_counted_not_silent() {
    let instance = unique_instance();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stall.mcap");
    let mut rec = RecorderChild::start(&instance, &out, 100, dir.path());
    let node = test_node();
    let mut p = Pubs::new(&node, &instance);
    p.wait_for_recorder(&mut rec);

    // One trajectory the recorder sees, then 100 more while it is stopped: its buffer
    // (TRAJECTORY_BUFFER) keeps the newest ones and the publisher never blocks.
    p.traj.send(trajectory(1));
    std::thread::sleep(Duration::from_millis(300));
    rec.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(50));
    for s in 2..=101 {
        p.traj.send(trajectory(s));
    }
    rec.signal(libc::SIGCONT);
    std::thread::sleep(Duration::from_millis(300));
    rec.signal(libc::SIGTERM);
    let status = rec.wait(Duration::from_secs(20));
    let stderr = rec.stderr();
    assert!(status.success(), "{stderr}");
    let buffer = cbrc_recorder::qos::TRAJECTORY_BUFFER as u64;
    let lost = 100 - buffer;
    assert!(stderr.contains(&format!("planner/trajectory {} ({lost} lost to overflow)", buffer + 1)), "{stderr}");

    let log = read_log(&out).unwrap();
    assert_eq!(log.end, LogEnd::Complete);
    assert_eq!(stats(&log)["planner/trajectory.dropped_overflow"], lost.to_string());
    let got = decoded::<Trajectory>(&out, topic::PLANNER_TRAJECTORY);
    let seqs: Vec<u64> = got.iter().map(|t| t.seq).collect();
    let mut want = vec![1];
    want.extend(102 - buffer..=101);
    assert_eq!(seqs, want);

    let recorder_pid = rec.pid();
    drop(rec);
    drop(p);
    drop(node);
    assert_instance_gone(&instance, recorder_pid);
}

#[test]
fn bad_arguments_and_unwritable_output_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_cbrc-recorder");
    let run = |args: &[&str]| std::process::Command::new(bin).args(args).current_dir(dir.path()).output().unwrap();
    let o = run(&["--instance", "a/b", "--out", "x.mcap"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not allowed"));
    let o = run(&["--instance", "ok", "--out", "x.mcap", "--flush-ms", "0"]);
    assert!(!o.status.success());
    let missing = dir.path().join("no/such/dir/x.mcap");
    let o = run(&["--instance", &unique_instance(), "--out", missing.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("No such file"), "{}", String::from_utf8_lossy(&o.stderr));
    let existing = dir.path().join("exists.mcap");
    std::fs::write(&existing, b"keep me").unwrap();
    let o = run(&["--instance", &unique_instance(), "--out", existing.to_str().unwrap()]);
    assert!(!o.status.success());
    assert_eq!(std::fs::read(&existing).unwrap(), b"keep me");
}

#[test]
fn a_service_created_with_other_qos_is_refused_clearly() {
    use iceoryx2::prelude::ServiceName;
    let instance = unique_instance();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.mcap");
    let node = test_node();
    // Created without the shared QoS: the config defaults (subscriber buffer 2, history 0).
    let name = cbrc_shm_schema::service_name(&instance, topic::HAL_STEPS).unwrap();
    let service = node
        .service_builder(&ServiceName::new(&name).unwrap())
        .publish_subscribe::<HalSteps>()
        .open_or_create()
        .unwrap();
    let mut rec = RecorderChild::start(&instance, &out, 100, dir.path());
    let status = rec.wait(Duration::from_secs(20));
    let stderr = rec.stderr();
    assert!(!status.success(), "{stderr}");
    assert!(stderr.contains(&format!("cannot open or create service {name}")), "{stderr}");
    assert!(stderr.contains("DoesNotSupportRequestedMinBufferSize"), "{stderr}");
    assert!(!out.exists(), "no file is left when subscribing fails");
    let recorder_pid = rec.pid();
    drop(rec);
    drop(service);
    drop(node);
    assert_instance_gone(&instance, recorder_pid);
}
