//! `cbrc replay LOG`: runs a recorded log's sensor topics (`hal/steps` with the commanded drum
//! state, `hal/tension`) through the estimator library in lockstep — the same
//! [`StreamEstimator`] the `cbrc-estimator` process runs, fed in the order its processing rule
//! fixes — and compares the result with the estimates recorded in the log (bit for bit, and in
//! position) and with `sim/truth` where the log has it. Deterministic: the same log and
//! configuration give byte-identical output. `--realtime` republishes the sensor topics into
//! a running stack through iceoryx2 instead, at the log's pace times `--rate`.
//!
//! Alignment with the recorded run: the online filter started at the first step message it
//! received, which is the time of the first recorded estimate; a recorded estimate whose
//! sequence number goes back marks a restarted estimator process, and the replay restarts its
//! filter at the same step message.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use cbrc_estimator::model::EstimatorParams;
use cbrc_estimator::stream::StreamEstimator;
use cbrc_model::config::CraneConfig;
use cbrc_model::plant::PlantParams;
use cbrc_recorder::topics::TopicSpec;
use cbrc_recorder::wire::as_bytes;
use cbrc_recorder::{decode, for_each_message, read_log, LogWriter, Recordable, CDR_HEADER, META_CONFIG};
use cbrc_shm_schema::{topic, EstimatorState, HalSteps, HalTension, SimTruth};

use crate::cmd_log::{find_topic, progress};

/// Arguments of `cbrc replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The MCAP log to replay.
    pub log: PathBuf,
    /// Write the replayed estimates (with the sensor inputs) to this MCAP file (must not exist).
    #[arg(short = 'o', long = "out", value_name = "OUT.mcap")]
    pub out: Option<PathBuf>,
    /// Crane configuration to derive the estimator's parameters from, instead of the one
    /// recorded in the log.
    #[arg(long, value_name = "FILE")]
    pub estimator_config: Option<PathBuf>,
    /// Republish the sensor topics into a running stack (instance `--instance`) through
    /// iceoryx2 at the log's pace, instead of running the estimator here.
    #[arg(long)]
    pub realtime: bool,
    /// Pace of `--realtime` relative to the log (2 = twice as fast); 0.01 to 1000.
    #[arg(long, default_value_t = 1.0, requires = "realtime")]
    pub rate: f64,
    /// Instance to publish into with `--realtime`; default $CBRC_INSTANCE or crane0.
    #[arg(long, requires = "realtime")]
    pub instance: Option<String>,
    /// Print one JSON object (and no progress bar).
    #[arg(long)]
    pub json: bool,
}

impl ReplayArgs {
    /// A lockstep replay of `log` with the recorded configuration, no output file, quiet.
    fn lockstep_of(log: PathBuf) -> Self {
        Self { log, out: None, estimator_config: None, realtime: false, rate: 1.0, instance: None, json: true }
    }
}

/// A recorded estimate, reduced to what the comparison needs.
#[derive(Debug, Clone, Copy)]
struct RecordedState {
    t_ns: u64,
    seq: u64,
    hash: u64,
    load_pos_m: [f64; 2],
}

/// The inputs and references read from a log.
struct LogInputs {
    steps: Vec<HalSteps>,
    tension: Vec<HalTension>,
    truth: Vec<SimTruth>,
    recorded: Vec<RecordedState>,
    instance: String,
    log_s: f64,
}

/// FNV-1a over a message's 8-byte words (every message is a whole number of words): equal
/// hashes of two estimates mean equal bits, short of a 2⁻⁶⁴ collision.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for w in bytes.chunks(8) {
        let mut word = [0u8; 8];
        word[..w.len()].copy_from_slice(w);
        h ^= u64::from_le_bytes(word);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn read_inputs(path: &Path) -> Result<(LogInputs, Option<String>)> {
    let summary = read_log(path)?;
    let steps_topic = find_topic(&summary, topic::HAL_STEPS)?.topic.clone();
    let tension_topic = summary.topic(topic::HAL_TENSION).map(|t| t.topic.clone());
    let state_topic = summary.topic(topic::ESTIMATOR_STATE).map(|t| t.topic.clone());
    let truth_topic = summary.topic(topic::SIM_TRUTH).map(|t| t.topic.clone());
    let instance = steps_topic
        .strip_prefix("cbrc/")
        .and_then(|r| r.strip_suffix(&format!("/{}", topic::HAL_STEPS)))
        .unwrap_or(cbrc_shm_schema::DEFAULT_INSTANCE)
        .to_string();
    let config_toml = summary.metadata.get(META_CONFIG).and_then(|m| m.get("toml").cloned());
    let n = |t: &Option<String>| t.as_ref().and_then(|t| summary.topics.get(t)).map_or(0, |t| t.count as usize);
    let mut inputs = LogInputs {
        steps: Vec::with_capacity(summary.topics.get(&steps_topic).map_or(0, |t| t.count as usize)),
        tension: Vec::with_capacity(n(&tension_topic)),
        truth: Vec::with_capacity(n(&truth_topic)),
        recorded: Vec::with_capacity(n(&state_topic)),
        instance,
        log_s: 0.0,
    };
    let is = |t: &Option<String>, name: &str| t.as_deref() == Some(name);
    for_each_message(path, |m| {
        let bad = |e: cbrc_recorder::DecodeError| format!("{} message {}: {e}", m.topic, m.sequence);
        if m.topic == steps_topic {
            inputs.steps.push(decode::<HalSteps>(m.data).map_err(bad)?);
        } else if is(&tension_topic, m.topic) {
            inputs.tension.push(decode::<HalTension>(m.data).map_err(bad)?);
        } else if is(&truth_topic, m.topic) {
            inputs.truth.push(decode::<SimTruth>(m.data).map_err(bad)?);
        } else if is(&state_topic, m.topic) {
            let s = decode::<EstimatorState>(m.data).map_err(bad)?;
            inputs.recorded.push(RecordedState {
                t_ns: s.t_ns,
                seq: s.seq,
                hash: fnv1a(as_bytes(&s)),
                load_pos_m: s.load_pos_m,
            });
        }
        Ok(())
    })
    .with_context(|| format!("reading {}", path.display()))?;
    if inputs.steps.is_empty() {
        bail!("{}: no hal/steps messages: nothing to replay", path.display());
    }
    let (a, b) = (inputs.steps[0].t_ns, inputs.steps[inputs.steps.len() - 1].t_ns);
    inputs.log_s = b.saturating_sub(a) as f64 * 1e-9;
    Ok((inputs, config_toml))
}

/// The estimator parameters: from `--estimator-config`, else the configuration recorded in the
/// log, else the embedded prototype (what a stack without `--config` runs). Returns a label
/// saying which.
fn estimator_params(a: &ReplayArgs, recorded: Option<&str>) -> Result<(EstimatorParams, String)> {
    let (cfg, source) = match (&a.estimator_config, recorded) {
        (Some(p), _) => (crate::config_file::load(Some(p))?, p.display().to_string()),
        (None, Some(text)) => {
            (CraneConfig::from_toml(text, "the configuration recorded in the log")?, "recorded in the log".to_string())
        }
        (None, None) => (CraneConfig::prototype(), "embedded prototype".to_string()),
    };
    let plant = PlantParams::from_config(&cfg)?;
    let params = EstimatorParams::from_plant(&plant).map_err(|e| anyhow!("estimator parameters: {e}"))?;
    Ok((params, source))
}

/// Comparison accumulators.
#[derive(Default)]
struct Compare {
    compared: u64,
    identical: u64,
    pos_max_abs_m: f64,
    pos_sum_abs_m: f64,
    truth_n: u64,
    truth_pos_se: f64,
    truth_swing_se: f64,
}

/// What a replay measured.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ReplayReport {
    /// Input messages replayed (steps + tension).
    pub messages: u64,
    /// Wall time of the whole replay, reading included (s).
    pub wall_s: f64,
    /// Time span of the log's step messages (s).
    pub log_s: f64,
    /// `log_s / wall_s`.
    pub speedup: f64,
    /// Estimates produced.
    pub estimates: u64,
    /// Where the estimator's parameters came from.
    pub estimator_config: String,
}

struct Output {
    writer: LogWriter,
    buf: Vec<u8>,
}

const OUT_STEPS: usize = 0;
const OUT_TENSION: usize = 1;
const OUT_STATE: usize = 2;

impl Output {
    fn create(path: &Path, instance: &str, source: &Path, config: &str) -> Result<Self> {
        let specs = [
            TopicSpec::of::<HalSteps>(topic::HAL_STEPS),
            TopicSpec::of::<HalTension>(topic::HAL_TENSION),
            TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE),
        ];
        // Nothing run-dependent (clock, pid, full paths): the same inputs give the same bytes.
        let mut meta = BTreeMap::new();
        meta.insert("source".to_string(), source.file_name().map_or(String::new(), |n| n.to_string_lossy().into()));
        meta.insert("estimator_config".to_string(), config.to_string());
        meta.insert("schema_version".to_string(), cbrc_shm_schema::SCHEMA_VERSION.to_string());
        let writer = LogWriter::create(path, false, instance, &specs, meta)
            .with_context(|| format!("creating {}", path.display()))?;
        Ok(Self { writer, buf: Vec::with_capacity(1024) })
    }

    fn write<T: Recordable>(&mut self, topic_index: usize, t_ns: u64, seq: u64, msg: &T) -> Result<()> {
        self.buf.clear();
        self.buf.extend_from_slice(&CDR_HEADER);
        self.buf.extend_from_slice(as_bytes(msg));
        self.writer.write(topic_index, seq as u32, t_ns, t_ns, &self.buf)?;
        Ok(())
    }
}

/// Runs `cbrc replay`.
pub fn run(a: &ReplayArgs) -> Result<()> {
    if !(a.rate.is_finite() && (0.01..=1000.0).contains(&a.rate)) {
        bail!("--rate must lie in [0.01, 1000], got {}", a.rate);
    }
    if let Some(o) = &a.out {
        if a.realtime {
            bail!("--out and --realtime exclude each other: a realtime replay's estimates come from the running stack");
        }
        if o.exists() {
            bail!("{} exists: choose another output file", o.display());
        }
    }
    let wall0 = Instant::now();
    let (inputs, recorded_config) = read_inputs(&a.log)?;
    if a.realtime {
        return realtime(a, &inputs, wall0);
    }
    let (params, source) = estimator_params(a, recorded_config.as_deref())?;
    let (report, cmp) = lockstep(a, &inputs, params, source, wall0)?;
    let vs_recorded = (cmp.compared > 0).then(|| {
        serde_json::json!({
            "pos_max_abs_m": cmp.pos_max_abs_m,
            "pos_mean_abs_m": cmp.pos_sum_abs_m / cmp.compared as f64,
            "compared": cmp.compared,
            "identical": cmp.identical,
            "recorded": inputs.recorded.len(),
        })
    });
    let vs_truth = (cmp.truth_n > 0).then(|| {
        serde_json::json!({
            "pos_rmse_m": (cmp.truth_pos_se / cmp.truth_n as f64).sqrt(),
            "swing_rmse_rad": (cmp.truth_swing_se / cmp.truth_n as f64).sqrt(),
            "compared": cmp.truth_n,
        })
    });
    if a.json {
        let mut v = serde_json::to_value(&report)?;
        v["vs_recorded"] = vs_recorded.unwrap_or(serde_json::Value::Null);
        v["vs_truth"] = vs_truth.unwrap_or(serde_json::Value::Null);
        v["out"] = a.out.as_ref().map_or(serde_json::Value::Null, |o| o.display().to_string().into());
        println!("{v}");
        return Ok(());
    }
    println!(
        "replayed {} messages ({:.1} s of log) in {:.3} s: {:.0}x real time; {} estimates (parameters: {})",
        report.messages, report.log_s, report.wall_s, report.speedup, report.estimates, report.estimator_config
    );
    match vs_recorded {
        Some(_) => println!(
            "vs recorded: {} of {} estimates bit-identical; load position max |Δ| {:.3e} m, mean {:.3e} m",
            cmp.identical,
            cmp.compared,
            cmp.pos_max_abs_m,
            cmp.pos_sum_abs_m / cmp.compared as f64
        ),
        None => println!("vs recorded: the log has no estimator/state"),
    }
    if cmp.truth_n > 0 {
        println!(
            "vs truth: load position RMSE {:.3} mm, swing RMSE {:.4} rad",
            (cmp.truth_pos_se / cmp.truth_n as f64).sqrt() * 1e3,
            (cmp.truth_swing_se / cmp.truth_n as f64).sqrt()
        );
    }
    if let Some(o) = &a.out {
        println!("replayed estimates -> {}", o.display());
    }
    Ok(())
}

fn lockstep(
    a: &ReplayArgs,
    inputs: &LogInputs,
    params: EstimatorParams,
    source: String,
    wall0: Instant,
) -> Result<(ReplayReport, Compare)> {
    let mut est = StreamEstimator::new(params).map_err(|e| anyhow!("estimator parameters: {e}"))?;
    let mut out = match &a.out {
        Some(p) => Some(Output::create(p, &inputs.instance, &a.log, &source)?),
        None => None,
    };
    // Where the online filter started and restarted: the first recorded estimate, and each
    // recorded estimate whose sequence number went back.
    let mut restarts: Vec<u64> = Vec::new();
    let mut prev_seq = 0u64;
    for r in &inputs.recorded {
        if r.seq <= prev_seq {
            restarts.push(r.t_ns);
        }
        prev_seq = r.seq;
    }
    let start_t = inputs.recorded.first().map_or(0, |r| r.t_ns);
    let mut next_restart = 0usize;
    let (mut ti, mut ri, mut hi) = (0usize, 0usize, 0usize);
    let mut cmp = Compare::default();
    let (mut messages, mut estimates) = (0u64, 0u64);
    let bar = progress(inputs.steps.len() as u64, "replay", a.json);
    for (k, s) in inputs.steps.iter().enumerate() {
        if k % 4096 == 0 {
            bar.set_position(k as u64);
        }
        // Samples published before this step message (stamped up to its cycle).
        while let Some(t) = inputs.tension.get(ti).filter(|t| t.t_ns <= s.t_ns) {
            ti += 1;
            if s.t_ns < start_t {
                continue;
            }
            est.on_tension(t);
            messages += 1;
            if let Some(o) = out.as_mut() {
                o.write(OUT_TENSION, t.t_ns, t.seq, t)?;
            }
        }
        if s.t_ns < start_t {
            continue;
        }
        if restarts.get(next_restart).is_some_and(|&r| s.t_ns >= r) {
            est.restart();
            next_restart += 1;
        }
        messages += 1;
        if let Some(o) = out.as_mut() {
            o.write(OUT_STEPS, s.t_ns, s.seq, s)?;
        }
        let Some(state) = est.on_steps(s) else { continue };
        estimates += 1;
        if let Some(o) = out.as_mut() {
            o.write(OUT_STATE, state.t_ns, state.seq, &state)?;
        }
        // The recorded estimate of the same time, if any.
        while inputs.recorded.get(ri).is_some_and(|r| r.t_ns < state.t_ns) {
            ri += 1;
        }
        if let Some(r) = inputs.recorded.get(ri).filter(|r| r.t_ns == state.t_ns) {
            cmp.compared += 1;
            cmp.identical += (r.hash == fnv1a(as_bytes(&state))) as u64;
            let d = (state.load_pos_m[0] - r.load_pos_m[0]).hypot(state.load_pos_m[1] - r.load_pos_m[1]);
            cmp.pos_max_abs_m = cmp.pos_max_abs_m.max(d);
            cmp.pos_sum_abs_m += d;
            ri += 1;
        }
        while inputs.truth.get(hi).is_some_and(|h| h.t_ns < state.t_ns) {
            hi += 1;
        }
        if let Some(h) = inputs.truth.get(hi).filter(|h| h.t_ns == state.t_ns) {
            cmp.truth_n += 1;
            cmp.truth_pos_se +=
                (state.load_pos_m[0] - h.load_pos_m[0]).powi(2) + (state.load_pos_m[1] - h.load_pos_m[1]).powi(2);
            cmp.truth_swing_se +=
                ((state.swing_rad[0] - h.swing_rad[0]).powi(2) + (state.swing_rad[1] - h.swing_rad[1]).powi(2)) / 2.0;
        }
    }
    bar.finish_and_clear();
    if let Some(o) = out {
        let mut stats = BTreeMap::new();
        stats.insert("estimates".to_string(), estimates.to_string());
        stats.insert("messages".to_string(), messages.to_string());
        o.writer.finish(stats)?;
    }
    let wall_s = wall0.elapsed().as_secs_f64();
    let report = ReplayReport {
        messages,
        wall_s,
        log_s: inputs.log_s,
        speedup: inputs.log_s / wall_s.max(1e-9),
        estimates,
        estimator_config: source,
    };
    Ok((report, cmp))
}

/// `--realtime`: publishes the sensor topics (and `sim/truth`) into a running stack at the
/// log's pace, each cycle's samples before its step message as the HAL does.
fn realtime(a: &ReplayArgs, inputs: &LogInputs, wall0: Instant) -> Result<()> {
    let instance = cbrc_ipc::instance(a.instance.as_deref())?;
    let node = cbrc_ipc::node("cbrc-replay")?;
    let pub_steps = cbrc_ipc::publisher::<HalSteps>(&node, &instance, topic::HAL_STEPS)?;
    let pub_tension = cbrc_ipc::publisher::<HalTension>(&node, &instance, topic::HAL_TENSION)?;
    let pub_truth = cbrc_ipc::publisher::<SimTruth>(&node, &instance, topic::SIM_TRUTH)?;
    let terminating = cbrc_ipc::install_termination_flag();
    // Start where the recorded estimator started, so a fresh estimator fed this stream starts
    // at the same message (and reproduces the recorded estimates).
    let start_t = inputs.recorded.first().map_or(0, |r| r.t_ns);
    let first = inputs.steps.iter().position(|s| s.t_ns >= start_t).unwrap_or(0);
    let t_log0 = inputs.steps[first].t_ns;
    let start = Instant::now();
    let (mut ti, mut hi, mut messages) = (0usize, 0usize, 0u64);
    while inputs.tension.get(ti).is_some_and(|t| t.t_ns < t_log0) {
        ti += 1;
    }
    while inputs.truth.get(hi).is_some_and(|h| h.t_ns < t_log0) {
        hi += 1;
    }
    let bar = progress(inputs.steps.len() as u64, "replay --realtime", a.json);
    for (k, s) in inputs.steps.iter().enumerate().skip(first) {
        if terminating() {
            break;
        }
        let due = Duration::from_secs_f64(s.t_ns.saturating_sub(t_log0) as f64 * 1e-9 / a.rate);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        while let Some(t) = inputs.tension.get(ti).filter(|t| t.t_ns <= s.t_ns) {
            ti += 1;
            pub_tension.send_copy(*t).map_err(|e| anyhow!("publishing hal/tension: {e:?}"))?;
            messages += 1;
        }
        pub_steps.send_copy(*s).map_err(|e| anyhow!("publishing hal/steps: {e:?}"))?;
        messages += 1;
        while let Some(h) = inputs.truth.get(hi).filter(|h| h.t_ns <= s.t_ns) {
            hi += 1;
            pub_truth.send_copy(*h).map_err(|e| anyhow!("publishing sim/truth: {e:?}"))?;
        }
        if k % 256 == 0 {
            bar.set_position(k as u64);
        }
    }
    bar.finish_and_clear();
    let wall_s = wall0.elapsed().as_secs_f64();
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "messages": messages, "wall_s": wall_s, "log_s": inputs.log_s,
                "speedup": inputs.log_s / wall_s.max(1e-9), "instance": instance,
                "vs_recorded": null, "vs_truth": null,
            })
        );
    } else {
        println!(
            "published {messages} messages ({:.1} s of log) into instance {instance} in {wall_s:.1} s (rate {})",
            inputs.log_s, a.rate
        );
    }
    Ok(())
}

/// Arguments of `cbrc bench replay`.
#[derive(Debug, clap::Args)]
pub struct BenchReplayArgs {
    /// Length of the simulated log (minutes); 0.1 to 120.
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Keep the generated log here instead of a temporary file.
    #[arg(long, value_name = "FILE.mcap")]
    pub keep: Option<PathBuf>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Writes a simulated log of at least `minutes`: the estimator evaluation's `workspace` moves,
/// repeated, on the plant with its load cells, published in the HAL's order (a cycle's samples,
/// then its steps and truth), with the estimates a `cbrc-estimator` would have published.
/// Returns the number of messages written.
fn write_simulated_log(path: &Path, minutes: f64) -> Result<u64> {
    use cbrc_estimator::eval::{run_scenario, scenario};
    let cfg = CraneConfig::prototype();
    let mut sc = scenario("workspace")?;
    let one = run_scenario(&cfg, &sc, false)?.2.periods.len() as f64 * 1e-3;
    let repeats = (minutes * 60.0 / one).ceil().max(1.0) as usize;
    let base = sc.waypoints.clone();
    sc.waypoints = (0..repeats).flat_map(|_| base.iter().copied()).collect();
    let (_, trace, rec) = run_scenario(&cfg, &sc, true)?;
    let (params, _) = estimator_params(&ReplayArgs::lockstep_of(PathBuf::new()), None)?;
    let mut online = StreamEstimator::new(params).map_err(|e| anyhow!("estimator parameters: {e}"))?;
    let specs = [
        TopicSpec::of::<HalSteps>(topic::HAL_STEPS),
        TopicSpec::of::<HalTension>(topic::HAL_TENSION),
        TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE),
        TopicSpec::of::<SimTruth>(topic::SIM_TRUTH),
    ];
    let mut meta = BTreeMap::new();
    meta.insert("generator".to_string(), "cbrc bench replay".to_string());
    let writer = LogWriter::create(path, true, "bench", &specs, meta)?;
    let mut out = Output { writer, buf: Vec::with_capacity(1024) };
    let mut config_meta = BTreeMap::new();
    config_meta.insert("source".to_string(), "embedded prototype".to_string());
    out.writer.write_metadata(META_CONFIG, config_meta)?;
    let (mut seq_t, mut n) = (0u64, 0u64);
    for (k, ((t_ns, counts, cmd, samples), row)) in rec.periods.iter().zip(&trace).enumerate() {
        for smp in samples {
            seq_t += 1;
            let m = cbrc_hal::sim_backend::SimBackend::tension_msg(smp, *t_ns, seq_t, smp.t_ns);
            online.on_tension(&m);
            out.write(OUT_TENSION, m.t_ns, m.seq, &m)?;
            n += 1;
        }
        let s = HalSteps {
            t_ns: *t_ns,
            seq: k as u64 + 1,
            steps: *counts,
            commanded_alpha_rad: cmd.alpha_rad,
            commanded_dalpha_rad_s: cmd.rate_rad_s,
            commanded_ddalpha_rad_s2: cmd.accel_rad_s2,
            hal_state: cbrc_shm_schema::HalState::Moving as u64,
            plan_id: 0,
        };
        out.write(OUT_STEPS, s.t_ns, s.seq, &s)?;
        let truth = cbrc_hal::sim_backend::SimBackend::truth_message(&row.truth, *t_ns, k as u64 + 1);
        out.write(3, truth.t_ns, truth.seq, &truth)?;
        n += 2;
        if let Some(state) = online.on_steps(&s) {
            out.write(OUT_STATE, state.t_ns, state.seq, &state)?;
            n += 1;
        }
        if k % 100 == 99 {
            out.writer.flush()?;
        }
    }
    out.writer.finish(BTreeMap::new())?;
    Ok(n)
}

/// `cbrc bench replay`: the replay of a simulated log (default 10 minutes), best of three.
pub fn bench(a: &BenchReplayArgs) -> Result<()> {
    if !(a.minutes.is_finite() && (0.1..=120.0).contains(&a.minutes)) {
        bail!("--minutes must lie in [0.1, 120], got {}", a.minutes);
    }
    let dir = tempfile_dir()?;
    let path = a.keep.clone().unwrap_or_else(|| dir.join("bench-replay.mcap"));
    let t0 = Instant::now();
    let written = write_simulated_log(&path, a.minutes)?;
    let gen_s = t0.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let args = ReplayArgs::lockstep_of(path.clone());
    let mut runs = Vec::new();
    let mut last = None;
    for _ in 0..3 {
        let wall0 = Instant::now();
        let (inputs, recorded) = read_inputs(&path)?;
        let read_s = wall0.elapsed().as_secs_f64();
        let (params, source) = estimator_params(&args, recorded.as_deref())?;
        let (report, cmp) = lockstep(&args, &inputs, params, source, wall0)?;
        runs.push((report.wall_s, read_s));
        last = Some((report, cmp));
    }
    if a.keep.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let (report, cmp) = last.expect("three runs");
    runs.sort_by(|x, y| x.0.total_cmp(&y.0));
    let (best_wall, best_read) = runs[0];
    let v = serde_json::json!({
        "log_s": report.log_s,
        "log_bytes": bytes,
        "log_messages": written,
        "replayed_messages": report.messages,
        "wall_s_best": best_wall,
        "wall_s_runs": runs.iter().map(|r| r.0).collect::<Vec<_>>(),
        "read_s_best": best_read,
        "messages_per_s": report.messages as f64 / best_wall,
        "speedup": report.log_s / best_wall,
        "identical_to_online": cmp.identical,
        "compared": cmp.compared,
        "generate_s": gen_s,
    });
    if a.json {
        println!("{v}");
    } else {
        println!(
            "replay of a {:.1}-minute simulated log ({} messages, {:.1} MB): {:.0}x real time, {:.2} M messages/s \
             (best of 3: {:.3} s, of which reading {:.3} s); {} of {} estimates identical to the online ones",
            report.log_s / 60.0,
            written,
            bytes as f64 / 1e6,
            report.log_s / best_wall,
            report.messages as f64 / best_wall / 1e6,
            best_wall,
            best_read,
            cmp.identical,
            cmp.compared
        );
    }
    Ok(())
}

fn tempfile_dir() -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("cbrc-bench-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}
