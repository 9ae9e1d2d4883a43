//! `cbrc replay LOG`: runs a recorded log's sensor topics (`hal/steps` with the commanded drum
//! state, `hal/tension`) through the estimator library in lockstep — the same
//! [`StreamEstimator`] the `cbrc-estimator` process runs, fed in the order its processing rule
//! fixes — and compares the result with the estimates recorded in the log (bit for bit, and in
//! position) and with `sim/truth` where the log has it: the truth of each estimate's step
//! message from the HAL's sim backend, the truth interpolated at the estimate's time on the
//! emulator's plant clock from `cbrc-mcu-emu` ([`TruthClock`]); where no estimate can be compared
//! it says why (`vs_truth_skipped`). Deterministic: the same log and
//! configuration give byte-identical output. `--realtime` republishes the sensor topics into
//! a running estimator through iceoryx2 instead, at the log's pace times `--rate` (not where a
//! HAL publishes them: the estimator would mix the two). A damaged log is
//! refused, naming its damaged parts and `cbrc log recover`; an unfinished one is replayed up
//! to its last chunk, with a warning on stderr (see [`crate::cmd_log`]). A log whose
//! configuration record (`cbrc-config`) is known to be lost — its summary's metadata index names
//! it, or it is a recovered copy of such a log — is refused unless `--estimator-config` gives
//! the configuration: the embedded prototype's parameters would replay another crane.
//!
//! Alignment with the recorded run: the online filter started at the first step message it
//! received, which is the time of the first recorded estimate; a recorded estimate whose
//! sequence number goes back marks a restarted estimator process, and the replay restarts its
//! filter at the same step message.
//!
//! # Three threads
//!
//! The lockstep replay is pipelined: a decoder thread reads the file (decompression, message
//! checks, the recorded estimates' hashes) and hands the inputs over in batches through a
//! bounded channel (the batches' buffers go back to it for reuse); the calling thread runs
//! the filter ([`StreamEstimator::on_steps_deferred`]) and pairs each estimate due with the
//! recorded estimate and the true state of its time; a reporting thread ([`Reporting`]) makes
//! the estimates' messages from what the filter copied out (the same bits, see
//! [`DueState::message`]), compares them and writes the output, in the filter's order. Each
//! topic is consumed in file order, and a step
//! message is only processed once everything its processing depends on has arrived: the next
//! tension sample after it, the recorded estimate and the true state of its time, and — for
//! the restarts — a recorded estimate later than it. That is the same computation as reading
//! the whole log first (what [`replay_buffered`] does) under three assumptions, which the
//! pipelined replay checks at the end: the topics it picked when their channels appeared are
//! the ones the whole log's summary picks, the recorded configuration it started with is the
//! log's last one, and the recorded estimates' times never go back. Should one fail (or
//! anything go wrong), the replay is done again buffered, whose result (or error) stands.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use cbrc_estimator::filter::Reporter;
use cbrc_estimator::model::EstimatorParams;
use cbrc_estimator::stream::{DueState, StreamEstimator};
use cbrc_model::config::CraneConfig;
use cbrc_model::plant::PlantParams;
use cbrc_recorder::topics::TopicSpec;
use cbrc_recorder::wire::as_bytes;
use cbrc_recorder::{
    decode, read_log, scan_log, LogSummary, LogVisitor, LogWriter, Recordable, RecordedMessage, CDR_HEADER, META_CONFIG,
};
use cbrc_shm_schema::{topic, EstimatorState, HalSteps, HalTension, SimTruth};

use crate::cmd_log::{find_topic, progress, refuse_damaged, warn_unfinished};
use crate::scratch::ScratchDir;

/// Arguments of `cbrc replay`.
#[derive(Debug, clap::Args)]
pub struct ReplayArgs {
    /// The MCAP log to replay.
    pub log: PathBuf,
    /// Write the replayed estimates (with the sensor inputs) to this MCAP file (must not exist).
    #[arg(short = 'o', long = "out", value_name = "OUT.mcap")]
    pub out: Option<PathBuf>,
    /// Crane configuration to derive the estimator's parameters from, instead of the one
    /// recorded in the log. Required for a log whose configuration record was lost (damaged,
    /// or a recovered copy of such a log): without it such a log is refused.
    #[arg(long, value_name = "FILE")]
    pub estimator_config: Option<PathBuf>,
    /// Republish the sensor topics into a running estimator (instance `--instance`, where no
    /// HAL publishes hal/steps) through iceoryx2 at the log's pace, instead of running the
    /// estimator here.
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

/// A true state, reduced to what the comparison needs.
#[derive(Debug, Clone, Copy)]
struct TruthPoint {
    /// Its stamp.
    t_ns: u64,
    seq: u64,
    /// The time of the state on the emulator's plant clock ([`TruthClock::Emulator`]: set as
    /// the truth is read, [`Inputs::take`]; unused on the steps' clock).
    at_ns: u64,
    load_pos_m: [f64; 2],
    swing_rad: [f64; 2],
}

impl TruthPoint {
    /// The state `w` of the way from `self` to `next` (0: `self`'s bits).
    fn lerp(&self, next: &TruthPoint, w: f64) -> TruthPoint {
        let l = |a: f64, b: f64| a + w * (b - a);
        TruthPoint {
            load_pos_m: [l(self.load_pos_m[0], next.load_pos_m[0]), l(self.load_pos_m[1], next.load_pos_m[1])],
            swing_rad: [l(self.swing_rad[0], next.swing_rad[0]), l(self.swing_rad[1], next.swing_rad[1])],
            ..*self
        }
    }
}

/// How a log's `sim/truth` is stamped, which decides the estimate each true state is compared
/// with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TruthClock {
    /// On the step messages' times: the HAL's sim backend publishes each period's truth with
    /// its step message's `t_ns` (`cbrc_hal::process`), so an estimate is compared with the
    /// truth of exactly its time.
    Steps,
    /// By `cbrc-mcu-emu`, which steps its plant in [`EMU_PLANT_DT_NS`] steps of its own clock
    /// (an `Instant`, `CLOCK_MONOTONIC` as the HAL's), numbers each step's truth (`seq` 1 the
    /// state at the end of its first step) and stamps it with the time it publishes it: up to a
    /// step before the state's time (the loop runs the plant up to a step ahead), and later after
    /// a stall of the emulator, when it catches up a burst of steps at once. The state's time is
    /// taken from the numbering: `origin + seq · dt`, where `origin + (seq − 1) · dt` is the
    /// earliest stamp any truth so far allows (the emulator's loop wakes every 0.2 ms, so within
    /// that of its start); a number that goes back starts the origin afresh (a restarted
    /// emulator). Each estimate is compared with the truth interpolated at its time between two
    /// consecutive steps (none across a lost truth message).
    Emulator,
}

impl TruthClock {
    fn name(self) -> &'static str {
        match self {
            Self::Steps => "hal/steps",
            Self::Emulator => "cbrc-mcu-emu",
        }
    }
}

/// The plant step of `cbrc-mcu-emu` (its `dt_s`, 1 ms), the time between two of its truth
/// messages' states.
const EMU_PLANT_DT_NS: u64 = 1_000_000;

/// Truth messages compared with the step messages' stamps without an equal one, after which the
/// truth is taken for the emulator's ([`TruthClock::Emulator`]); [`TRUTH_CLOCK_MATCHES`] equal
/// ones make it the steps' clock first. At start-up the recorder's subscriptions connect to the
/// HAL's publishers a few cycles apart, so the first truths of a sim-backend log can lack their
/// step messages: a second of them.
const TRUTH_CLOCK_WINDOW: u64 = 1000;

/// Truths with a step message's stamp that make the truth's clock the steps' (each of a
/// sim-backend log's truths has one; an emulator's stamp equals a step's to the nanosecond by
/// chance about once in a million).
const TRUTH_CLOCK_MATCHES: u64 = 10;

/// Step stamps kept for the comparison while the truth's clock is undecided (the oldest go).
const TRUTH_CLOCK_STEPS_KEPT: usize = 1 << 16;

/// A truth of the emulator stamped this much later than the state's time on its numbering means
/// the numbering is not the emulator's plant clock (a stall of the emulator delays its stamps by
/// its length, and the HAL catches up at most 1 s): its times are unknown, nothing is compared.
const EMU_MAX_LAG_NS: u64 = 10_000_000_000;

/// A hash of a message's bytes (every message is a whole number of 8-byte words): FNV-1a on
/// four interleaved lanes of words (a quarter of the dependent multiplications of one lane),
/// folded into one. Equal hashes of two estimates mean equal bits, short of a 2⁻⁶⁴ collision.
fn fnv1a(bytes: &[u8]) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut lanes = [0xcbf2_9ce4_8422_2325u64; 4];
    let mut words = bytes.chunks_exact(32);
    for block in &mut words {
        for (lane, w) in lanes.iter_mut().zip(block.chunks_exact(8)) {
            let mut word = [0u8; 8];
            word.copy_from_slice(w);
            *lane = (*lane ^ u64::from_le_bytes(word)).wrapping_mul(PRIME);
        }
    }
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for w in words.remainder().chunks(8).map(|w| {
        let mut word = [0u8; 8];
        word[..w.len()].copy_from_slice(w);
        u64::from_le_bytes(word)
    }) {
        h = (h ^ w).wrapping_mul(PRIME);
    }
    for lane in lanes {
        h = (h ^ lane).wrapping_mul(PRIME);
    }
    h
}

/// The message bytes of a record of `T` (after the CDR header), checked as [`decode`] checks
/// them.
fn body_of<T: Recordable>(data: &[u8]) -> Result<&[u8], cbrc_recorder::DecodeError> {
    match data.split_at_checked(CDR_HEADER.len()) {
        Some((header, body)) if header == CDR_HEADER && body.len() == T::SIZE => Ok(body),
        // Not a valid record: `decode` says why.
        _ => decode::<T>(data).map(|_| &data[CDR_HEADER.len()..]),
    }
}

/// The little-endian `u64` at byte `at` of a message (0 past its end).
fn u64_at(body: &[u8], at: usize) -> u64 {
    let mut w = [0u8; 8];
    if let Some(b) = body.get(at..at + 8) {
        w.copy_from_slice(b);
    }
    u64::from_le_bytes(w)
}

/// The `f64` at byte `at` of a message (0 past its end).
fn f64_at(body: &[u8], at: usize) -> f64 {
    f64::from_bits(u64_at(body, at))
}

/// The inputs a replay reads, by kind; `Other` is everything else.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Steps,
    Tension,
    State,
    Truth,
    Other,
}

/// The topic (suffix) of each kind, in `Kind` order.
const KIND_TOPICS: [(&str, Kind); 4] = [
    (topic::HAL_STEPS, Kind::Steps),
    (topic::HAL_TENSION, Kind::Tension),
    (topic::ESTIMATOR_STATE, Kind::State),
    (topic::SIM_TRUTH, Kind::Truth),
];

/// Whether `name` is `suffix` or ends with `/suffix` (the rule of [`LogSummary::topic`]).
fn has_suffix(name: &str, suffix: &str) -> bool {
    name == suffix
        || (name.len() > suffix.len()
            && name.ends_with(suffix)
            && name.as_bytes()[name.len() - suffix.len() - 1] == b'/')
}

/// Which channels a replay reads as which kind. Of several topics with a kind's suffix the
/// first in name order counts, as [`LogSummary::topic`] picks it: from a summary when the
/// whole log was read first ([`Router::fixed`]), else among the channels declared so far.
#[derive(Debug, Clone)]
struct Router {
    /// Per channel id.
    kinds: Vec<Kind>,
    /// The channels declared so far.
    channels: Vec<(u16, String)>,
    /// Per kind (in `KIND_TOPICS` order), the topic read.
    chosen: [Option<String>; 4],
    fixed: bool,
    /// Per kind, whether a message was read.
    routed: [bool; 4],
    /// A kind's topic changed after some of its messages were read (a pipelined replay is
    /// then not the buffered one).
    changed_late: bool,
}

impl Router {
    fn new(chosen: [Option<String>; 4], fixed: bool) -> Self {
        Self {
            kinds: vec![Kind::Other; usize::from(u16::MAX) + 1],
            channels: Vec::new(),
            chosen,
            fixed,
            routed: [false; 4],
            changed_late: false,
        }
    }

    /// The topics of a whole log's summary.
    fn fixed(summary: &LogSummary) -> Self {
        Self::new(KIND_TOPICS.map(|(t, _)| summary.topic(t).map(|t| t.topic.clone())), true)
    }

    fn channel(&mut self, id: u16, name: &str) {
        self.channels.push((id, name.to_string()));
        if !self.fixed {
            for (k, (suffix, _)) in KIND_TOPICS.iter().enumerate() {
                if has_suffix(name, suffix) && self.chosen[k].as_deref().is_none_or(|c| name < c) {
                    self.changed_late |= self.routed[k];
                    self.chosen[k] = Some(name.to_string());
                }
            }
        }
        for (id, name) in &self.channels {
            let k = self.chosen.iter().position(|c| c.as_deref() == Some(name.as_str()));
            self.kinds[usize::from(*id)] = k.map_or(Kind::Other, |k| KIND_TOPICS[k].1);
        }
    }

    fn kind(&mut self, channel_id: u16) -> Kind {
        let k = self.kinds[usize::from(channel_id)];
        if let Some(i) = KIND_TOPICS.iter().position(|(_, kk)| *kk == k) {
            self.routed[i] = true;
        }
        k
    }

    fn steps_topic(&self) -> Option<&str> {
        self.chosen[0].as_deref()
    }
}

/// Inputs read from a stretch of the log, handed from the decoder to the filter.
#[derive(Default)]
struct Batch {
    steps: Vec<HalSteps>,
    tension: Vec<HalTension>,
    recorded: Vec<RecordedState>,
    truth: Vec<TruthPoint>,
    /// The whole true states, when asked for (`--realtime` republishes them).
    truth_full: Vec<SimTruth>,
    /// The `toml` of each configuration record (`None`: a record without one).
    configs: Vec<Option<String>>,
    /// The steps topic, when it was (re)chosen in this stretch.
    steps_topic: Option<String>,
    /// Bytes of the file read.
    offset: u64,
}

impl Batch {
    fn messages(&self) -> usize {
        self.steps.len() + self.tension.len() + self.recorded.len() + self.truth.len()
    }
}

/// Messages per batch (about 5 ms of a 1 kHz log's four topics... times a thousand).
const BATCH_MESSAGES: usize = 4096;

/// The scan's visitor: decodes the replayed topics into batches and hands each full one to
/// `sink`.
struct Decoder<S: FnMut(&mut Batch) -> Result<(), String>> {
    router: Router,
    batch: Batch,
    keep_full_truth: bool,
    sink: S,
}

impl<S: FnMut(&mut Batch) -> Result<(), String>> Decoder<S> {
    fn flush(&mut self) -> Result<(), String> {
        (self.sink)(&mut self.batch)
    }
}

impl<S: FnMut(&mut Batch) -> Result<(), String>> LogVisitor for Decoder<S> {
    fn channel(&mut self, id: u16, name: &str, _schema_name: &str) -> Result<(), String> {
        let before = self.router.steps_topic().map(str::to_string);
        self.router.channel(id, name);
        if self.router.steps_topic() != before.as_deref() {
            self.batch.steps_topic = self.router.steps_topic().map(str::to_string);
        }
        Ok(())
    }

    fn metadata(&mut self, name: &str, values: &BTreeMap<String, String>) -> Result<(), String> {
        if name == META_CONFIG {
            self.batch.configs.push(values.get("toml").cloned());
        }
        Ok(())
    }

    fn message(&mut self, m: &RecordedMessage<'_>) -> Result<(), String> {
        let bad = |e: cbrc_recorder::DecodeError| format!("{} message {}: {e}", m.topic, m.sequence);
        let b = &mut self.batch;
        match self.router.kind(m.channel_id) {
            Kind::Steps => b.steps.push(decode::<HalSteps>(m.data).map_err(bad)?),
            Kind::Tension => b.tension.push(decode::<HalTension>(m.data).map_err(bad)?),
            Kind::Truth if self.keep_full_truth => {
                let h = decode::<SimTruth>(m.data).map_err(bad)?;
                b.truth.push(TruthPoint {
                    t_ns: h.t_ns,
                    seq: h.seq,
                    at_ns: 0,
                    load_pos_m: [h.load_pos_m[0], h.load_pos_m[1]],
                    swing_rad: h.swing_rad,
                });
                b.truth_full.push(h);
            }
            // The fields compared, read in place (the whole messages are not needed).
            Kind::Truth => {
                let body = body_of::<SimTruth>(m.data).map_err(bad)?;
                let pos = std::mem::offset_of!(SimTruth, load_pos_m);
                let swing = std::mem::offset_of!(SimTruth, swing_rad);
                b.truth.push(TruthPoint {
                    t_ns: u64_at(body, std::mem::offset_of!(SimTruth, t_ns)),
                    seq: u64_at(body, std::mem::offset_of!(SimTruth, seq)),
                    at_ns: 0,
                    load_pos_m: [f64_at(body, pos), f64_at(body, pos + 8)],
                    swing_rad: [f64_at(body, swing), f64_at(body, swing + 8)],
                });
            }
            Kind::State => {
                let body = body_of::<EstimatorState>(m.data).map_err(bad)?;
                let pos = std::mem::offset_of!(EstimatorState, load_pos_m);
                b.recorded.push(RecordedState {
                    t_ns: u64_at(body, std::mem::offset_of!(EstimatorState, t_ns)),
                    seq: u64_at(body, std::mem::offset_of!(EstimatorState, seq)),
                    hash: fnv1a(body),
                    load_pos_m: [f64_at(body, pos), f64_at(body, pos + 8)],
                });
            }
            Kind::Other => {}
        }
        Ok(())
    }

    fn position(&mut self, offset: u64) -> Result<(), String> {
        self.batch.offset = offset;
        if self.batch.messages() >= BATCH_MESSAGES {
            self.flush()?;
        }
        Ok(())
    }
}

/// A first-in first-out queue of values that arrive in vectors: each vector is kept as it came
/// (no copy per value), and once consumed it is kept, emptied, to be handed back for reuse.
struct Fifo<T> {
    chunks: VecDeque<Vec<T>>,
    /// Values of the first chunk already taken.
    head: usize,
    /// Emptied vectors.
    spare: Vec<Vec<T>>,
}

impl<T> Default for Fifo<T> {
    fn default() -> Self {
        Self { chunks: VecDeque::new(), head: 0, spare: Vec::new() }
    }
}

impl<T: Copy> Fifo<T> {
    /// Appends the values of `v`, leaving a spare (empty) vector in its place.
    fn append(&mut self, v: &mut Vec<T>) {
        if !v.is_empty() {
            let spare = self.spare.pop().unwrap_or_default();
            self.chunks.push_back(std::mem::replace(v, spare));
        }
    }

    fn front(&self) -> Option<&T> {
        self.chunks.front().and_then(|c| c.get(self.head))
    }

    /// The value after the front one.
    fn second(&self) -> Option<&T> {
        let mut chunks = self.chunks.iter();
        let first = chunks.next()?;
        first.get(self.head + 1).or_else(|| chunks.next().and_then(|c| c.first()))
    }

    fn pop_front(&mut self) -> Option<T> {
        let chunk = self.chunks.front()?;
        let v = *chunk.get(self.head)?;
        self.head += 1;
        if self.head == chunk.len() {
            if let Some(mut done) = self.chunks.pop_front() {
                done.clear();
                self.spare.push(done);
            }
            self.head = 0;
        }
        Some(v)
    }

    fn is_empty(&self) -> bool {
        self.front().is_none()
    }

    fn len(&self) -> usize {
        self.chunks.iter().map(Vec::len).sum::<usize>() - self.head
    }

    /// The values, in order, as one vector.
    fn to_vec(&self) -> Vec<T> {
        let mut out = Vec::with_capacity(self.len());
        for (i, c) in self.chunks.iter().enumerate() {
            out.extend_from_slice(if i == 0 { &c[self.head..] } else { c });
        }
        out
    }
}

/// The replay's inputs as far as they have been read, each topic in file order.
#[derive(Default)]
struct Inputs {
    steps: Fifo<HalSteps>,
    tension: Fifo<HalTension>,
    recorded: Fifo<RecordedState>,
    truth: Fifo<TruthPoint>,
    /// Whole true states (`--realtime` only).
    truth_full: Vec<SimTruth>,
    /// Times of the recorded estimates whose sequence number went back (a restarted
    /// estimator), not yet reached.
    restarts: VecDeque<u64>,
    prev_seq: u64,
    first_recorded_t: Option<u64>,
    last_recorded_t: Option<u64>,
    recorded_total: u64,
    first_step_t: Option<u64>,
    last_step_t: u64,
    steps_total: u64,
    /// The configuration records read so far, last one last.
    configs: Vec<Option<String>>,
    steps_topic: Option<String>,
    /// The whole log has been read ([`Self::end`]).
    ended: bool,
    /// A recorded estimate's time went back.
    recorded_regressed: bool,
    offset: u64,
    /// The truth's clock, once known ([`Self::decide_clock`]).
    truth_clock: Option<TruthClock>,
    /// While it is not: the stamps of the step messages and of the truths not yet compared,
    /// and the truths compared without a step message of their stamp.
    clock_steps: VecDeque<u64>,
    clock_truth: VecDeque<u64>,
    clock_matched: u64,
    clock_unmatched: u64,
    /// The emulator's plant clock (see [`TruthClock::Emulator`]): the origin since the truth's
    /// numbering last started, and the last number.
    emu_origin: Option<u64>,
    truth_prev_seq: u64,
    /// The largest delay of a truth's stamp after its state's time on the emulator's clock.
    emu_max_lag_ns: u64,
    truth_total: u64,
    /// First and last truth stamp.
    truth_span: Option<(u64, u64)>,
}

impl Inputs {
    /// Takes over a batch's contents (its buffers stay with it, for reuse).
    fn take(&mut self, b: &mut Batch) {
        for s in &b.steps {
            self.first_step_t.get_or_insert(s.t_ns);
            self.last_step_t = s.t_ns;
            if self.truth_clock.is_none() {
                if self.clock_steps.len() == TRUTH_CLOCK_STEPS_KEPT {
                    self.clock_steps.pop_front();
                }
                self.clock_steps.push_back(s.t_ns);
            }
        }
        self.steps_total += b.steps.len() as u64;
        self.steps.append(&mut b.steps);
        self.tension.append(&mut b.tension);
        for r in &b.recorded {
            if r.seq <= self.prev_seq {
                self.restarts.push_back(r.t_ns);
            }
            self.prev_seq = r.seq;
            self.first_recorded_t.get_or_insert(r.t_ns);
            self.recorded_regressed |= self.last_recorded_t.is_some_and(|l| r.t_ns < l);
            self.last_recorded_t = Some(r.t_ns);
        }
        self.recorded_total += b.recorded.len() as u64;
        self.recorded.append(&mut b.recorded);
        for h in &mut b.truth {
            if h.seq <= self.truth_prev_seq {
                self.emu_origin = None;
            }
            self.truth_prev_seq = h.seq;
            let earliest = h.t_ns.saturating_sub(h.seq.saturating_sub(1).saturating_mul(EMU_PLANT_DT_NS));
            let origin = self.emu_origin.map_or(earliest, |o| o.min(earliest));
            self.emu_origin = Some(origin);
            h.at_ns = origin.saturating_add(h.seq.saturating_mul(EMU_PLANT_DT_NS));
            self.emu_max_lag_ns = self.emu_max_lag_ns.max(h.t_ns.saturating_sub(h.at_ns));
            self.truth_span = Some(self.truth_span.map_or((h.t_ns, h.t_ns), |(a, _)| (a, h.t_ns)));
            if self.truth_clock.is_none() {
                self.clock_truth.push_back(h.t_ns);
            }
        }
        self.truth_total += b.truth.len() as u64;
        self.decide_clock();
        self.truth.append(&mut b.truth);
        self.truth_full.append(&mut b.truth_full);
        self.configs.append(&mut b.configs);
        if let Some(t) = b.steps_topic.take() {
            self.steps_topic = Some(t);
        }
        self.offset = b.offset;
    }

    /// Decides the truth's clock as far as the stamps read allow: merges the step messages'
    /// stamps and the truths' (each in time order) until [`TRUTH_CLOCK_MATCHES`] truths had a step
    /// message's stamp ([`TruthClock::Steps`]) or [`TRUTH_CLOCK_WINDOW`] had none (the
    /// emulator's). A function of the log alone, however it was read in batches.
    fn decide_clock(&mut self) {
        while self.truth_clock.is_none() {
            let (Some(&s), Some(&h)) = (self.clock_steps.front(), self.clock_truth.front()) else { break };
            if s == h {
                self.clock_steps.pop_front();
                self.clock_truth.pop_front();
                self.clock_matched += 1;
                if self.clock_matched >= TRUTH_CLOCK_MATCHES {
                    self.truth_clock = Some(TruthClock::Steps);
                }
            } else if s < h {
                self.clock_steps.pop_front();
            } else {
                self.clock_truth.pop_front();
                self.clock_unmatched += 1;
                if self.clock_unmatched >= TRUTH_CLOCK_WINDOW {
                    self.truth_clock = Some(TruthClock::Emulator);
                }
            }
        }
        if self.truth_clock.is_some() {
            self.clock_steps = VecDeque::new();
            self.clock_truth = VecDeque::new();
        }
    }

    /// The whole log has been read: a truth not decided on (a short log) is the steps' if more
    /// of its truths had a step message's stamp than not, else the emulator's.
    fn end(&mut self) {
        self.ended = true;
        if self.truth_clock.is_none() && self.truth_total > 0 {
            let unmatched = self.clock_unmatched + self.clock_truth.len() as u64;
            self.truth_clock =
                Some(if self.clock_matched > unmatched { TruthClock::Steps } else { TruthClock::Emulator });
            self.clock_steps = VecDeque::new();
            self.clock_truth = VecDeque::new();
        }
    }

    /// The true state to compare the estimate of time `t` with, on the truth's clock (`Some(None)`:
    /// none; `None` when the inputs read do not reach far enough yet). Consumes the truths before.
    fn truth_at(&mut self, t: u64) -> Option<Option<TruthPoint>> {
        let more = !self.ended;
        match self.truth_clock {
            None if more => None,
            None => Some(None),
            Some(TruthClock::Steps) => {
                while self.truth.front().is_some_and(|h| h.t_ns < t) {
                    self.truth.pop_front();
                }
                if self.truth.is_empty() && more {
                    return None;
                }
                Some(self.truth.front().filter(|h| h.t_ns == t).copied())
            }
            Some(TruthClock::Emulator) => {
                // The last truth of a time at or before `t` first, the next one second.
                while self.truth.second().is_some_and(|h| h.at_ns <= t) {
                    self.truth.pop_front();
                }
                let (Some(lo), Some(hi)) = (self.truth.front(), self.truth.second()) else {
                    return if more { None } else { Some(None) };
                };
                // Before the truth begins, or across a lost truth message (the next at_ns is
                // later than `t`, so later than the first's).
                if lo.at_ns > t || hi.seq != lo.seq + 1 {
                    return Some(None);
                }
                let w = (t - lo.at_ns) as f64 / (hi.at_ns - lo.at_ns) as f64;
                Some(Some(lo.lerp(hi, w)))
            }
        }
    }

    /// Time span of the step messages (s).
    fn log_s(&self) -> f64 {
        self.last_step_t.saturating_sub(self.first_step_t.unwrap_or(0)) as f64 * 1e-9
    }

    /// The `toml` of the last configuration record read.
    fn config_toml(&self) -> Option<&str> {
        self.configs.last().and_then(|c| c.as_deref())
    }
}

/// The estimator parameters: from `--estimator-config`, else the configuration recorded in the
/// log, else the embedded prototype (what a stack without `--config` runs; a log whose
/// configuration record was lost is refused before: [`refuse_lost_config`]). Returns a label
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

/// Refuses a log whose configuration record is known to be lost (see
/// [`LogSummary::lost_metadata`]: its summary's metadata index lists it and it could not be
/// read, or the log is a recovered copy of such a log): replaying it with the embedded prototype
/// would compare the estimates of another crane with the recorded ones. `--estimator-config`
/// (the configuration the run used) replays it.
fn refuse_lost_config(s: &LogSummary) -> Result<()> {
    if s.metadata_lost(META_CONFIG) {
        bail!(
            "{}: the log's configuration record ({META_CONFIG}) was lost, so the estimator parameters the run \
             used are unknown (the embedded prototype's would not be the recorded run's): give \
             --estimator-config FILE, the configuration the stack ran with",
            s.path.display()
        );
    }
    Ok(())
}

/// The instance of a steps topic `cbrc/<instance>/hal/steps`.
fn instance_of(steps_topic: &str) -> String {
    steps_topic
        .strip_prefix("cbrc/")
        .and_then(|r| r.strip_suffix(&format!("/{}", topic::HAL_STEPS)))
        .unwrap_or(cbrc_shm_schema::DEFAULT_INSTANCE)
        .to_string()
}

/// Comparison accumulators, and the output's write failure.
#[derive(Default)]
struct Compare {
    /// The first failure to create or write `-o` (the replay goes on without the output, so
    /// its results are printed before the failure is reported).
    write_failure: Option<anyhow::Error>,
    compared: u64,
    identical: u64,
    pos_max_abs_m: f64,
    pos_sum_abs_m: f64,
    truth_n: u64,
    truth_pos_se: f64,
    truth_swing_se: f64,
    /// Recorded estimates in the log.
    recorded: u64,
    /// Time and sequence number of the first recorded estimate the replay does not reproduce
    /// bit for bit: where to look when a replay differs.
    first_difference: Option<(u64, u64)>,
    /// Time (ns) and sequence number of the first recorded estimate compared: number 1 when
    /// the log holds the recorded estimator's start (a log begun later, by a recorder started
    /// or restarted in a running stack, cannot be reproduced: the replay's filter starts there
    /// afresh).
    first_compared: Option<(u64, u64)>,
    /// The first and last estimate's time (ns).
    estimate_span: Option<(u64, u64)>,
    /// What the log's truth was, for the report ([`Compare::vs_truth_skipped`]).
    truth_clock: Option<TruthClock>,
    truth_messages: u64,
    truth_span: Option<(u64, u64)>,
    emu_max_lag_ns: u64,
}

impl Compare {
    /// Why the estimates were not compared with the truth (`None`: they were).
    fn vs_truth_skipped(&self) -> Option<String> {
        let span = |r: Option<(u64, u64)>| r.map_or("none".to_string(), |(a, b)| format!("{a} .. {b} ns"));
        if self.truth_messages == 0 {
            return Some("the log has no sim/truth messages".to_string());
        }
        if self.truth_clock == Some(TruthClock::Emulator) && self.emu_max_lag_ns > EMU_MAX_LAG_NS {
            return Some(format!(
                "the sim/truth messages are stamped up to {:.1} s after their states' times on the emulator's plant \
                 clock (their numbers at {} ms a step): the truth's times are unknown",
                self.emu_max_lag_ns as f64 * 1e-9,
                EMU_PLANT_DT_NS as f64 * 1e-6
            ));
        }
        if self.truth_n > 0 {
            return None;
        }
        Some(match self.truth_clock {
            Some(TruthClock::Steps) | None => format!(
                "no sim/truth message has the time of an estimate (truth stamped {}, estimates {})",
                span(self.truth_span),
                span(self.estimate_span)
            ),
            Some(TruthClock::Emulator) => format!(
                "no estimate lies between two consecutive sim/truth messages of the emulator's plant clock (truth \
                 stamped {}, estimates {})",
                span(self.truth_span),
                span(self.estimate_span)
            ),
        })
    }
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
    /// Tension samples not used: the estimator's parameters have no load cell on their cable.
    pub samples_unknown_cable: u64,
    /// Filter restarts after a gap in the step messages longer than the filter integrates (the
    /// recorded HAL stalled), as the online estimator made them.
    pub gap_resets: u64,
}

/// Where a lockstep replay's time went (s).
#[derive(Debug, Clone, Copy, Default)]
struct Timing {
    /// The decoder thread's work (reading, decompressing, decoding), waits excluded.
    decode_s: f64,
    /// The filter thread's work (the filter; in the buffered replay also the reporting),
    /// waits excluded.
    filter_s: f64,
    /// CPU time of the decoder's work (on a loaded machine less than `decode_s`).
    decode_cpu_s: f64,
    /// CPU time of the filter thread's work.
    filter_cpu_s: f64,
    /// CPU time of the reporting (making, comparing and writing the estimates), on its own
    /// thread in the pipelined replay, part of the filter thread's in the buffered one.
    report_cpu_s: f64,
    /// Whether the pipelined replay stood (else the buffered one ran).
    pipelined: bool,
}

/// CPU time of the calling thread (s); 0 where the system does not say.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable `timespec` for the duration of the call, and
    // CLOCK_THREAD_CPUTIME_ID is a clock every Linux kernel has; nothing else is touched.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
    } else {
        0.0
    }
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
            // The writer's error names the path.
            .context("-o: creating the replayed log")?;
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

/// A produced estimate waiting for the recorded estimate and the true state of its time.
struct Pending {
    due: DueState,
    /// The recorded estimate of its time, once looked for.
    recorded: Option<Option<RecordedState>>,
}

/// What the filter hands to the reporting side ([`Reporting`]), in the order of the output.
// `State` is the large variant and nearly every job: boxing it would allocate per estimate.
#[allow(clippy::large_enum_variant)]
enum Job {
    /// The parameters the filter started with (the reporting side builds its [`Reporter`] of
    /// them), and the output file (or why it could not be created).
    Start(Box<(EstimatorParams, Option<Result<Output>>)>),
    Tension(HalTension),
    Steps(HalSteps),
    /// An estimate due, with the recorded estimate and the true state of its time.
    State {
        due: DueState,
        recorded: Option<RecordedState>,
        truth: Option<TruthPoint>,
    },
}

/// The reporting side of a replay: makes the estimates' messages ([`DueState::message`]),
/// compares them with the recorded and true ones, writes the output. The pipelined replay
/// runs it on a thread of its own; what it computes depends only on the jobs' order. An output
/// that cannot be created or written is dropped, its failure kept ([`Compare::write_failure`]),
/// and the replay goes on.
#[derive(Default)]
struct Reporting {
    reporter: Option<Reporter>,
    out: Option<Output>,
    cmp: Compare,
}

impl Reporting {
    /// Runs (and empties) `jobs`, keeping their buffer for reuse.
    fn run(&mut self, jobs: &mut Vec<Job>) -> Result<()> {
        for job in jobs.drain(..) {
            match job {
                Job::Start(b) => {
                    let (params, out) = *b;
                    self.reporter = Some(Reporter::new(params).map_err(|e| anyhow!("estimator parameters: {e}"))?);
                    self.out = out.and_then(|o| self.written(o));
                }
                Job::Tension(t) => self.write(OUT_TENSION, t.t_ns, t.seq, &t),
                Job::Steps(st) => self.write(OUT_STEPS, st.t_ns, st.seq, &st),
                Job::State { due, recorded, truth } => {
                    let reporter = self.reporter.as_ref().ok_or_else(|| anyhow!("an estimate before the start"))?;
                    let state = due.message(reporter);
                    self.write(OUT_STATE, state.t_ns, state.seq, &state);
                    self.compare(&state, recorded.as_ref(), truth.as_ref());
                }
            }
        }
        Ok(())
    }

    /// The value of `result`; its error kept as the write failure (the first one only).
    fn written<T>(&mut self, result: Result<T>) -> Option<T> {
        match result {
            Ok(v) => Some(v),
            Err(e) => {
                self.cmp.write_failure.get_or_insert(e);
                None
            }
        }
    }

    /// Writes `msg` to the output, if any; a failure drops the output.
    fn write<T: Recordable>(&mut self, topic_index: usize, t_ns: u64, seq: u64, msg: &T) {
        if let Some(mut o) = self.out.take() {
            let result = o.write(topic_index, t_ns, seq, msg);
            self.out = self.written(result).map(|()| o);
        }
    }

    fn compare(&mut self, state: &EstimatorState, recorded: Option<&RecordedState>, truth: Option<&TruthPoint>) {
        let c = &mut self.cmp;
        if let Some(r) = recorded {
            c.compared += 1;
            c.first_compared.get_or_insert((r.t_ns, r.seq));
            if r.hash == fnv1a(as_bytes(state)) {
                c.identical += 1;
            } else if c.first_difference.is_none() {
                c.first_difference = Some((r.t_ns, r.seq));
            }
            let d = (state.load_pos_m[0] - r.load_pos_m[0]).hypot(state.load_pos_m[1] - r.load_pos_m[1]);
            c.pos_max_abs_m = c.pos_max_abs_m.max(d);
            c.pos_sum_abs_m += d;
        }
        c.estimate_span = Some(c.estimate_span.map_or((state.t_ns, state.t_ns), |(a, _)| (a, state.t_ns)));
        if let Some(h) = truth {
            c.truth_n += 1;
            c.truth_pos_se +=
                (state.load_pos_m[0] - h.load_pos_m[0]).powi(2) + (state.load_pos_m[1] - h.load_pos_m[1]).powi(2);
            c.truth_swing_se +=
                ((state.swing_rad[0] - h.swing_rad[0]).powi(2) + (state.swing_rad[1] - h.swing_rad[1]).powi(2)) / 2.0;
        }
    }

    /// Finishes the output file with the replay's counts (a failure is kept as the others).
    fn finish(&mut self, estimates: u64, messages: u64) {
        if let Some(o) = self.out.take() {
            let mut stats = BTreeMap::new();
            stats.insert("estimates".to_string(), estimates.to_string());
            stats.insert("messages".to_string(), messages.to_string());
            let result = o.writer.finish(stats).map_err(anyhow::Error::from);
            self.written(result);
        }
    }
}

/// The lockstep replay: the filter fed from [`Inputs`] as far as they allow; what is to be
/// reported goes to `jobs`, for the caller to hand to a [`Reporting`].
struct Lockstep<'a> {
    args: &'a ReplayArgs,
    /// The parameters and their label, once the first step is processed.
    params_source: Option<String>,
    /// The configuration `toml` the parameters came from (`--estimator-config` aside).
    used_config: Option<Option<String>>,
    est: Option<StreamEstimator>,
    pending: Option<Pending>,
    jobs: Vec<Job>,
    /// An output file is written (the inputs go to the reporting side too).
    writes: bool,
    messages: u64,
    estimates: u64,
}

impl<'a> Lockstep<'a> {
    fn new(args: &'a ReplayArgs) -> Self {
        Self {
            args,
            params_source: None,
            used_config: None,
            est: None,
            pending: None,
            jobs: Vec::with_capacity(JOBS_PER_BATCH + 16),
            writes: false,
            messages: 0,
            estimates: 0,
        }
    }

    /// The estimator and the output file, from what has been read when the first step is due.
    fn start(&mut self, q: &Inputs) -> Result<()> {
        let recorded = q.config_toml();
        let (params, source) = estimator_params(self.args, recorded)?;
        self.used_config = Some(recorded.map(str::to_string));
        let est = StreamEstimator::new(params.clone()).map_err(|e| anyhow!("estimator parameters: {e}"))?;
        let out = match &self.args.out {
            Some(p) => {
                let instance = q.steps_topic.as_deref().map_or_else(|| instance_of(""), instance_of);
                Some(Output::create(p, &instance, &self.args.log, &source))
            }
            None => None,
        };
        self.writes = out.is_some();
        self.jobs.push(Job::Start(Box::new((params, out))));
        self.est = Some(est);
        self.params_source = Some(source);
        Ok(())
    }

    /// Pairs a produced estimate with the recorded estimate and the true state of its time
    /// and queues it for reporting; `false` when the inputs do not reach that far yet.
    fn pair(&mut self, q: &mut Inputs, p: &mut Pending) -> bool {
        let t = p.due.t_ns();
        if p.recorded.is_none() {
            while q.recorded.front().is_some_and(|r| r.t_ns < t) {
                q.recorded.pop_front();
            }
            if q.recorded.is_empty() && !q.ended {
                return false;
            }
            let r = q.recorded.front().filter(|r| r.t_ns == t).copied();
            if r.is_some() {
                q.recorded.pop_front();
            }
            p.recorded = Some(r);
        }
        let Some(truth) = q.truth_at(t) else { return false };
        self.jobs.push(Job::State { due: p.due, recorded: p.recorded.flatten(), truth });
        true
    }

    /// Processes the step messages whose inputs have all been read; returns when the inputs
    /// end (or run out before the whole log is read), or when a batch of jobs is full.
    fn advance(&mut self, q: &mut Inputs) -> Result<()> {
        loop {
            if let Some(mut p) = self.pending.take() {
                if !self.pair(q, &mut p) {
                    self.pending = Some(p);
                    return Ok(());
                }
            }
            if self.batch_full() {
                return Ok(());
            }
            let Some(&s) = q.steps.front() else { return Ok(()) };
            // The online filter started at the first recorded estimate.
            let Some(start_t) = q.first_recorded_t.or(q.ended.then_some(0)) else { return Ok(()) };
            if self.est.is_none() {
                self.start(q)?;
            }
            let Some(est) = self.est.as_mut() else { return Ok(()) };
            // Samples published before this step message (stamped up to its cycle).
            while let Some(t) = q.tension.front().filter(|t| t.t_ns <= s.t_ns) {
                let t = *t;
                q.tension.pop_front();
                if s.t_ns < start_t {
                    continue;
                }
                est.on_tension(&t);
                self.messages += 1;
                if self.writes {
                    self.jobs.push(Job::Tension(t));
                }
            }
            if q.tension.is_empty() && !q.ended {
                return Ok(());
            }
            if s.t_ns < start_t {
                q.steps.pop_front();
                continue;
            }
            // A restart not yet read could still lie at or before this step.
            if q.restarts.is_empty() && !q.ended && q.last_recorded_t.is_none_or(|l| l <= s.t_ns) {
                return Ok(());
            }
            q.steps.pop_front();
            if q.restarts.front().is_some_and(|&r| s.t_ns >= r) {
                est.restart();
                q.restarts.pop_front();
            }
            self.messages += 1;
            if self.writes {
                self.jobs.push(Job::Steps(s));
            }
            let Some(due) = est.on_steps_deferred(&s) else { continue };
            self.estimates += 1;
            self.pending = Some(Pending { due, recorded: None });
        }
    }

    /// Whether [`Self::advance`] stopped for a full batch of jobs (and can go on at once).
    fn batch_full(&self) -> bool {
        self.jobs.len() >= JOBS_PER_BATCH
    }

    /// Runs the filter as far as the inputs go, handing each batch of jobs to `hand_over`
    /// (which empties the batch or swaps it for an empty one).
    fn run(&mut self, q: &mut Inputs, mut hand_over: impl FnMut(&mut Vec<Job>) -> Result<()>) -> Result<()> {
        loop {
            self.advance(q)?;
            let more = self.batch_full();
            if !self.jobs.is_empty() {
                hand_over(&mut self.jobs)?;
            }
            if !more {
                return Ok(());
            }
        }
    }

    /// The report, with the comparison of `reporting` (which has run every job).
    fn finish(self, q: &Inputs, mut reporting: Reporting, wall0: Instant) -> Result<(ReplayReport, Compare)> {
        reporting.finish(self.estimates, self.messages);
        let wall_s = wall0.elapsed().as_secs_f64();
        let log_s = q.log_s();
        let source = match self.params_source {
            Some(s) => s,
            None => estimator_params(self.args, q.config_toml())?.1,
        };
        let samples_unknown_cable = self.est.as_ref().map_or(0, |e| e.counters().samples_unknown_cable);
        let gap_resets = self.est.as_ref().map_or(0, |e| e.counters().gap_resets);
        let report = ReplayReport {
            samples_unknown_cable,
            gap_resets,
            messages: self.messages,
            wall_s,
            log_s,
            speedup: log_s / wall_s.max(1e-9),
            estimates: self.estimates,
            estimator_config: source,
        };
        let mut cmp = reporting.cmp;
        cmp.recorded = q.recorded_total;
        cmp.truth_clock = q.truth_clock;
        cmp.truth_messages = q.truth_total;
        cmp.truth_span = q.truth_span;
        cmp.emu_max_lag_ns = q.emu_max_lag_ns;
        Ok((report, cmp))
    }
}

/// Jobs handed to the reporting side at once.
const JOBS_PER_BATCH: usize = 2048;

/// Reads the whole log (a summary pass, then the messages of the topics it names) without
/// running anything; `keep_full_truth` keeps the whole `sim/truth` messages.
fn read_buffered(path: &Path, keep_full_truth: bool, config_given: bool) -> Result<Inputs> {
    let summary = read_log(path)?;
    refuse_damaged(&summary)?;
    if !config_given {
        refuse_lost_config(&summary)?;
    }
    warn_unfinished(&summary);
    let steps_topic = find_topic(&summary, topic::HAL_STEPS)?.topic.clone();
    let mut q = Inputs::default();
    let mut dec = Decoder {
        router: Router::fixed(&summary),
        batch: Batch::default(),
        keep_full_truth,
        sink: |b: &mut Batch| {
            q.take(b);
            Ok(())
        },
    };
    let read =
        scan_log(path, &mut dec).and_then(|s| dec.flush().map(|()| s).map_err(cbrc_recorder::ReadError::Visitor));
    read.with_context(|| format!("reading {}", path.display()))?;
    drop(dec);
    q.end();
    q.steps_topic = Some(steps_topic);
    q.configs = vec![summary.metadata.get(META_CONFIG).and_then(|m| m.get("toml").cloned())];
    if q.steps_total == 0 {
        bail!("{}: no hal/steps messages: nothing to replay", path.display());
    }
    Ok(q)
}

/// The lockstep replay with the whole log read first.
fn replay_buffered(a: &ReplayArgs, wall0: Instant) -> Result<(ReplayReport, Compare, Timing)> {
    let cpu0 = thread_cpu_s();
    let mut q = read_buffered(&a.log, false, a.estimator_config.is_some())?;
    let decode_s = wall0.elapsed().as_secs_f64();
    let cpu1 = thread_cpu_s();
    let t1 = Instant::now();
    let mut ls = Lockstep::new(a);
    let mut reporting = Reporting::default();
    let bar = progress(q.steps.len() as u64, "replay", a.json);
    ls.run(&mut q, |jobs| {
        // One estimate per step message processed.
        bar.inc(jobs.iter().filter(|j| matches!(j, Job::State { .. })).count() as u64);
        reporting.run(jobs)
    })?;
    bar.finish_and_clear();
    let filter_s = t1.elapsed().as_secs_f64();
    let (report, cmp) = ls.finish(&q, reporting, wall0)?;
    let timing = Timing {
        decode_s,
        filter_s,
        decode_cpu_s: cpu1 - cpu0,
        filter_cpu_s: thread_cpu_s() - cpu1,
        report_cpu_s: 0.0,
        pipelined: false,
    };
    Ok((report, cmp, timing))
}

/// What the decoder thread hands over.
enum Feed {
    Batch(Batch),
    /// The end of the log: the summary (or the error that stopped the read), the final
    /// routing, and the decoder's working time and CPU time (s).
    End(Box<Result<LogSummary, cbrc_recorder::ReadError>>, Box<Router>, f64, f64),
}

/// Batches in flight between the threads.
const BATCHES_IN_FLIGHT: usize = 4;

/// The decoder thread: scans `path`, sending batches to `tx` (reusing those that come back on
/// `recycle`).
fn decoder_thread(path: &Path, tx: crossbeam_channel::Sender<Feed>, recycle: crossbeam_channel::Receiver<Batch>) {
    let t0 = Instant::now();
    let cpu0 = thread_cpu_s();
    let mut waited = Duration::ZERO;
    let mut dec = Decoder {
        router: Router::new(Default::default(), false),
        batch: Batch::default(),
        keep_full_truth: false,
        sink: |b: &mut Batch| {
            let next = recycle.try_recv().unwrap_or_default();
            let full = std::mem::replace(b, next);
            let w = Instant::now();
            let sent = tx.send(Feed::Batch(full)).map_err(|_| "the replay stopped".to_string());
            waited += w.elapsed();
            sent
        },
    };
    let res = scan_log(path, &mut dec).and_then(|s| dec.flush().map(|()| s).map_err(cbrc_recorder::ReadError::Visitor));
    let router = dec.router.clone();
    drop(dec);
    let work = t0.elapsed().saturating_sub(waited).as_secs_f64();
    let _ = tx.send(Feed::End(Box::new(res), Box::new(router), work, thread_cpu_s() - cpu0));
}

/// The reporting thread: runs the filter's batches of jobs in order, sending the emptied
/// buffers back for reuse; returns the reporting (or the first error) and its CPU time (s).
fn reporting_thread(
    rx: crossbeam_channel::Receiver<Vec<Job>>,
    back: crossbeam_channel::Sender<Vec<Job>>,
) -> (Result<Reporting>, f64) {
    let cpu0 = thread_cpu_s();
    let mut reporting = Reporting::default();
    let mut res = Ok(());
    for mut jobs in rx.iter() {
        if res.is_ok() {
            res = reporting.run(&mut jobs);
        }
        jobs.clear();
        let _ = back.try_send(jobs);
    }
    (res.map(|()| reporting), thread_cpu_s() - cpu0)
}

/// The pipelined lockstep replay; `None` when its result may differ from the buffered one's
/// (see the module documentation) or anything failed: the caller then replays buffered.
fn replay_pipelined(a: &ReplayArgs, wall0: Instant) -> Option<(ReplayReport, Compare, Timing)> {
    let file_len = std::fs::metadata(&a.log).ok()?.len();
    let cpu0 = thread_cpu_s();
    let result = std::thread::scope(|scope| {
        let (tx, rx) = crossbeam_channel::bounded::<Feed>(BATCHES_IN_FLIGHT);
        let (recycle_tx, recycle_rx) = crossbeam_channel::bounded::<Batch>(BATCHES_IN_FLIGHT + 2);
        let path = a.log.as_path();
        let (jobs_tx, jobs_rx) = crossbeam_channel::bounded::<Vec<Job>>(BATCHES_IN_FLIGHT);
        let (jobs_back_tx, jobs_back_rx) = crossbeam_channel::bounded::<Vec<Job>>(BATCHES_IN_FLIGHT + 2);
        let decoder = scope.spawn(move || decoder_thread(path, tx, recycle_rx));
        let reporting = scope.spawn(move || reporting_thread(jobs_rx, jobs_back_tx));
        let mut q = Inputs::default();
        let mut ls = Lockstep::new(a);
        let bar = progress(file_len, "replay", a.json);
        let mut waited = Duration::ZERO;
        // Runs the filter as far as the inputs go, sending each batch of jobs to the reporting
        // thread (the wait for room counts as waiting).
        let run_filter = |ls: &mut Lockstep<'_>, q: &mut Inputs, waited: &mut Duration| -> bool {
            ls.run(q, |jobs| {
                let next = jobs_back_rx.try_recv().unwrap_or_else(|_| Vec::with_capacity(JOBS_PER_BATCH + 16));
                let w = Instant::now();
                let sent = jobs_tx.send(std::mem::replace(jobs, next));
                *waited += w.elapsed();
                sent.map_err(|_| anyhow!("the reporting thread stopped"))
            })
            .is_ok()
        };
        let outcome = loop {
            let w = Instant::now();
            let feed = rx.recv();
            waited += w.elapsed();
            match feed {
                Ok(Feed::Batch(mut b)) => {
                    q.take(&mut b);
                    let _ = recycle_tx.try_send(b);
                    bar.set_position(q.offset);
                    if !run_filter(&mut ls, &mut q, &mut waited) {
                        break None;
                    }
                }
                Ok(Feed::End(res, router, decode_s, decode_cpu_s)) => {
                    q.end();
                    break Some((res, router, decode_s, decode_cpu_s));
                }
                Err(_) => break None,
            }
        };
        drop(rx);
        let ran = outcome.is_some() && run_filter(&mut ls, &mut q, &mut waited);
        drop(jobs_tx);
        let joined = decoder.join().is_ok();
        let (reported, report_cpu_s) = reporting.join().ok()?;
        let (res, router, decode_s, decode_cpu_s) = outcome.filter(|_| joined && ran)?;
        let summary = (*res).ok()?;
        let reporting = reported.ok()?;
        bar.finish_and_clear();
        // The assumptions of the pipelined replay, checked against the whole log.
        let same_topics = KIND_TOPICS
            .iter()
            .zip(&router.chosen)
            .all(|((t, _), c)| summary.topic(t).map(|t| t.topic.as_str()) == c.as_deref());
        let final_config = summary.metadata.get(META_CONFIG).and_then(|m| m.get("toml").cloned());
        let same_config = a.estimator_config.is_some() || ls.used_config.as_ref().is_none_or(|c| *c == final_config);
        // A log that lost its configuration is refused by the buffered replay (without
        // `--estimator-config`).
        let config_known = a.estimator_config.is_some() || !summary.metadata_lost(META_CONFIG);
        let exact = same_topics && same_config && config_known && !router.changed_late && !q.recorded_regressed;
        if !exact || q.steps_total == 0 || router.steps_topic().is_none() {
            return None;
        }
        let filter_s = wall0.elapsed().saturating_sub(waited).as_secs_f64();
        let (report, cmp) = ls.finish(&q, reporting, wall0).ok()?;
        let filter_cpu_s = thread_cpu_s() - cpu0;
        warn_unfinished(&summary);
        Some((report, cmp, Timing { decode_s, filter_s, decode_cpu_s, filter_cpu_s, report_cpu_s, pipelined: true }))
    });
    if result.is_none() {
        // The buffered replay writes the output afresh.
        if let Some(o) = &a.out {
            let _ = std::fs::remove_file(o);
        }
    }
    result
}

/// The lockstep replay: pipelined, or buffered when the pipelined one cannot stand.
fn replay_lockstep(a: &ReplayArgs) -> Result<(ReplayReport, Compare, Timing)> {
    let wall0 = Instant::now();
    match replay_pipelined(a, wall0) {
        Some(r) => Ok(r),
        None => replay_buffered(a, wall0),
    }
}

/// Runs `cbrc replay`.
pub fn run(a: &ReplayArgs) -> Result<()> {
    if !(a.rate.is_finite() && (0.01..=1000.0).contains(&a.rate)) {
        bail!("--rate must lie in [0.01, 1000], got {}", cbrc_model::num::Num(a.rate));
    }
    if let Some(o) = &a.out {
        if a.realtime {
            bail!("--out and --realtime exclude each other: a realtime replay's estimates come from the running stack");
        }
        if o.exists() {
            bail!("{} exists: choose another output file", o.display());
        }
    }
    if a.realtime {
        let wall0 = Instant::now();
        // The running estimator has its own configuration.
        let inputs = read_buffered(&a.log, true, true)?;
        return realtime(a, &inputs, wall0);
    }
    // A failed replay leaves no unfinished output (the output did not exist: checked above). A
    // replay whose output could not be written prints its results, then reports the output.
    let (report, cmp, failure) = match &a.out {
        Some(o) => {
            let mut replayed = None;
            let written = crate::outputs::write_output(o, || {
                let (report, mut cmp, _) = replay_lockstep(a)?;
                let failure = cmp.write_failure.take();
                replayed = Some((report, cmp));
                failure.map_or(Ok(()), Err)
            });
            match (replayed, written) {
                (Some((report, cmp)), written) => (report, cmp, written.err()),
                (None, written) => {
                    return Err(written.err().unwrap_or_else(|| anyhow!("the replay ended without a result")))
                }
            }
        }
        None => {
            let (report, cmp, _) = replay_lockstep(a)?;
            (report, cmp, None)
        }
    };
    let failure = failure.map(|e| crate::outputs::not_written("-o", e));
    if let Some((_, seq)) = cmp.first_compared.filter(|f| f.1 != 1) {
        eprintln!(
            "note: the log begins after the recorded estimator started (its first estimate here is number {seq}): \
             the replay's filter starts afresh there, so it cannot reproduce the recorded estimates"
        );
    }
    if report.samples_unknown_cable > 0 {
        eprintln!(
            "warning: {} tension samples not used: their cables have no load cell in the estimator's parameters ({}): \
             the log's load cells are other cables",
            report.samples_unknown_cable, report.estimator_config
        );
    }
    if report.gap_resets > 0 {
        eprintln!(
            "note: the filter started again {} time(s) after a gap in hal/steps longer than it integrates (the \
             HAL stalled), as the online estimator did: the swing is unresolved after each",
            report.gap_resets
        );
    }
    let vs_recorded = (cmp.compared > 0).then(|| {
        serde_json::json!({
            "pos_max_abs_m": cmp.pos_max_abs_m,
            "pos_mean_abs_m": cmp.pos_sum_abs_m / cmp.compared as f64,
            "compared": cmp.compared,
            "identical": cmp.identical,
            "recorded": cmp.recorded,
            "first_difference": cmp.first_difference.map(|(t_ns, seq)| serde_json::json!({
                "t_ns": t_ns,
                "seq": seq,
                "s_after_first_estimate": t_ns.saturating_sub(cmp.first_compared.map_or(t_ns, |f| f.0)) as f64 * 1e-9,
            })),
            "recorded_start_in_log": cmp.first_compared.map(|f| f.1 == 1),
        })
    });
    let truth_skipped = cmp.vs_truth_skipped();
    let truth_clock = cmp.truth_clock.map_or("none", TruthClock::name);
    let vs_truth = truth_skipped.is_none().then(|| {
        serde_json::json!({
            "pos_rmse_m": (cmp.truth_pos_se / cmp.truth_n as f64).sqrt(),
            "swing_rmse_rad": (cmp.truth_swing_se / cmp.truth_n as f64).sqrt(),
            "compared": cmp.truth_n,
            "without_truth": report.estimates.saturating_sub(cmp.truth_n),
            "clock": truth_clock,
        })
    });
    if let Some(why) = truth_skipped.as_ref().filter(|_| cmp.truth_messages > 0) {
        eprintln!(
            "warning: the estimates were not compared with the log's {} sim/truth messages: {why}",
            cmp.truth_messages
        );
    }
    if a.json {
        let mut v = serde_json::to_value(&report)?;
        v["vs_recorded"] = vs_recorded.unwrap_or(serde_json::Value::Null);
        v["vs_truth"] = vs_truth.unwrap_or(serde_json::Value::Null);
        v["vs_truth_skipped"] = truth_skipped.map_or(serde_json::Value::Null, serde_json::Value::from);
        v["out"] = a.out.as_ref().map_or(serde_json::Value::Null, |o| o.display().to_string().into());
        println!("{v}");
        return failure.map_or(Ok(()), Err);
    }
    println!(
        "replayed {} ({:.1} s of log) in {:.3} s: {:.0}x real time; {} (parameters: {})",
        cbrc_model::num::count(report.messages, "message"),
        report.log_s,
        report.wall_s,
        report.speedup,
        cbrc_model::num::count(report.estimates, "estimate"),
        report.estimator_config
    );
    match vs_recorded {
        Some(_) => println!(
            "vs recorded: {} of {} estimates bit-identical; load position max |Δ| {:.3e} m, mean {:.3e} m{}",
            cmp.identical,
            cmp.compared,
            cmp.pos_max_abs_m,
            cmp.pos_sum_abs_m / cmp.compared as f64,
            match (cmp.first_difference, cmp.first_compared) {
                (Some((t, seq)), Some((t0, _))) => format!(
                    "; the first that differs: seq {seq}, {:.3} s after the first estimate",
                    t.saturating_sub(t0) as f64 * 1e-9
                ),
                _ => String::new(),
            }
        ),
        None => println!("vs recorded: the log has no estimator/state"),
    }
    match &truth_skipped {
        None => println!(
            "vs truth: load position RMSE {:.3} mm, swing RMSE {:.4} rad over {} ({}){}",
            (cmp.truth_pos_se / cmp.truth_n as f64).sqrt() * 1e3,
            (cmp.truth_swing_se / cmp.truth_n as f64).sqrt(),
            cbrc_model::num::count(cmp.truth_n, "estimate"),
            match cmp.truth_clock {
                Some(TruthClock::Emulator) =>
                    "the emulator's truth, interpolated at each estimate's time on its plant clock",
                _ => "the truth of each estimate's step message",
            },
            match report.estimates.saturating_sub(cmp.truth_n) {
                0 => String::new(),
                n => format!("; {} without a truth of their time", cbrc_model::num::count(n, "estimate")),
            }
        ),
        Some(why) => println!("vs truth: not compared: {why}"),
    }
    if let Some(o) = a.out.as_ref().filter(|_| failure.is_none()) {
        println!("replayed estimates -> {}", o.display());
    }
    failure.map_or(Ok(()), Err)
}

/// `--realtime`: publishes the sensor topics (and `sim/truth`) into a running estimator at the
/// log's pace, each cycle's samples before its step message as the HAL does. Refused where a
/// HAL publishes `hal/steps` (the live estimator would mix the log's messages, with their old
/// time stamps, into the HAL's) and where nothing subscribes to it.
fn realtime(a: &ReplayArgs, inputs: &Inputs, wall0: Instant) -> Result<()> {
    let instance = cbrc_ipc::instance(a.instance.as_deref())?;
    let node = cbrc_ipc::node("cbrc-replay")?;
    // A HAL publishing there: the estimator would take the log's old samples with the live ones.
    if cbrc_ipc::publisher_count::<HalSteps>(&node, &instance, topic::HAL_STEPS)? > 0 {
        bail!(
            "a HAL publishes {} on instance {instance} (its stack is running): the estimator there would take the \
             log's sensor data, with their old time stamps, among the live ones; replay into an instance of its own \
             with a lone estimator (cbrc-estimator --instance NAME)",
            topic::HAL_STEPS
        );
    }
    let pub_steps = cbrc_ipc::publisher::<HalSteps>(&node, &instance, topic::HAL_STEPS)?;
    let pub_tension = cbrc_ipc::publisher::<HalTension>(&node, &instance, topic::HAL_TENSION)?;
    let pub_truth = cbrc_ipc::publisher::<SimTruth>(&node, &instance, topic::SIM_TRUTH)?;
    // A mistyped instance, or no stack: nothing would receive the log (it said "published").
    if cbrc_ipc::subscriber_count::<HalSteps>(&node, &instance, topic::HAL_STEPS)? == 0 {
        bail!(
            "nothing subscribes to {} on instance {instance}: is the stack running (cbrc up --instance {instance})?",
            topic::HAL_STEPS
        );
    }
    let terminating = cbrc_ipc::install_termination_flag();
    // Start where the recorded estimator started, so a fresh estimator fed this stream starts
    // at the same message (and reproduces the recorded estimates).
    let start_t = inputs.first_recorded_t.unwrap_or(0);
    let (steps, tension) = (inputs.steps.to_vec(), inputs.tension.to_vec());
    let first = steps.iter().position(|s| s.t_ns >= start_t).unwrap_or(0);
    let t_log0 = steps[first].t_ns;
    let start = Instant::now();
    let (mut ti, mut hi, mut messages) = (0usize, 0usize, 0u64);
    while tension.get(ti).is_some_and(|t| t.t_ns < t_log0) {
        ti += 1;
    }
    while inputs.truth_full.get(hi).is_some_and(|h| h.t_ns < t_log0) {
        hi += 1;
    }
    let bar = progress(steps.len() as u64, "replay --realtime", a.json);
    let mut last_t_ns = t_log0;
    for (k, s) in steps.iter().enumerate().skip(first) {
        if terminating() {
            bar.finish_and_clear();
            bail!(
                "interrupted: published {}, {:.1} s of the log's {:.1} s, into instance {instance}",
                cbrc_model::num::count(messages, "message"),
                last_t_ns.saturating_sub(t_log0) as f64 * 1e-9,
                inputs.log_s()
            );
        }
        last_t_ns = s.t_ns;
        let due = Duration::from_secs_f64(s.t_ns.saturating_sub(t_log0) as f64 * 1e-9 / a.rate);
        if let Some(wait) = due.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        while let Some(t) = tension.get(ti).filter(|t| t.t_ns <= s.t_ns) {
            ti += 1;
            pub_tension.send_copy(*t).map_err(|e| anyhow!("publishing hal/tension: {e:?}"))?;
            messages += 1;
        }
        pub_steps.send_copy(*s).map_err(|e| anyhow!("publishing hal/steps: {e:?}"))?;
        messages += 1;
        while let Some(h) = inputs.truth_full.get(hi).filter(|h| h.t_ns <= s.t_ns) {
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
                "messages": messages, "wall_s": wall_s, "log_s": inputs.log_s(),
                "speedup": inputs.log_s() / wall_s.max(1e-9), "instance": instance,
                "vs_recorded": null, "vs_truth": null,
                "vs_truth_skipped": "a realtime replay compares nothing: the running estimator publishes the estimates",
            })
        );
    } else {
        println!(
            "published {} ({:.1} s of log) into instance {instance} in {wall_s:.1} s (rate {})",
            cbrc_model::num::count(messages, "message"),
            inputs.log_s(),
            cbrc_model::num::Num(a.rate)
        );
    }
    Ok(())
}

/// Arguments of `cbrc bench replay`.
#[derive(Debug, clap::Args)]
pub struct BenchReplayArgs {
    /// Length of the simulated log (minutes); 0.1 to 120, rounded up to whole repetitions of the
    /// estimator evaluation's move sequence (about half a minute; the output gives the length).
    #[arg(long, default_value_t = 10.0)]
    pub minutes: f64,
    /// Keep the generated log here instead of a temporary file (a new file: never overwritten).
    #[arg(long, value_name = "FILE.mcap")]
    pub keep: Option<PathBuf>,
    /// Timed replays (the median and the best are reported); 1 to 50.
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

/// Period `k` of a lockstep run's recording as the HAL publishes it: its load-cell samples
/// into `tension` (sequence numbers counted on from `seq_t`), and the step message returned.
fn period_messages(
    k: usize,
    (t_ns, counts, cmd, samples): &cbrc_estimator::eval::RecordedPeriod,
    seq_t: &mut u64,
    tension: &mut Vec<HalTension>,
) -> HalSteps {
    tension.clear();
    for smp in samples {
        *seq_t += 1;
        tension.push(cbrc_hal::sim_backend::SimBackend::tension_msg(smp, *t_ns, *seq_t, smp.t_ns));
    }
    HalSteps {
        t_ns: *t_ns,
        seq: k as u64 + 1,
        steps: *counts,
        commanded_alpha_rad: cmd.alpha_rad,
        commanded_dalpha_rad_s: cmd.rate_rad_s,
        commanded_ddalpha_rad_s2: cmd.accel_rad_s2,
        hal_state: cbrc_shm_schema::HalState::Moving as u64,
        plan_id: 0,
    }
}

/// Writes a simulated log of at least `minutes`: the estimator evaluation's `workspace` moves,
/// repeated, on the plant with its load cells, published in the HAL's order (a cycle's samples,
/// then its steps and truth), with the estimates a `cbrc-estimator` would have published.
/// Returns the number of messages written.
fn write_simulated_log(path: &Path, minutes: f64, terminating: fn() -> bool) -> Result<u64> {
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
    let mut tension = Vec::new();
    for (k, (period, row)) in rec.periods.iter().zip(&trace).enumerate() {
        if k % 4096 == 0 && terminating() {
            bail!("interrupted while writing the simulated log");
        }
        let s = period_messages(k, period, &mut seq_t, &mut tension);
        for m in &tension {
            online.on_tension(m);
            out.write(OUT_TENSION, m.t_ns, m.seq, m)?;
            n += 1;
        }
        out.write(OUT_STEPS, s.t_ns, s.seq, &s)?;
        let truth = cbrc_hal::sim_backend::SimBackend::truth_message(&row.truth, s.t_ns, s.seq);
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

/// The decoding alone, as the pipelined replay's decoder thread does it (s).
fn decode_only(path: &Path) -> Result<f64> {
    let t0 = Instant::now();
    let mut dec = Decoder {
        router: Router::new(Default::default(), false),
        batch: Batch::default(),
        keep_full_truth: false,
        sink: |b: &mut Batch| {
            b.steps.clear();
            b.tension.clear();
            b.recorded.clear();
            b.truth.clear();
            b.configs.clear();
            Ok(())
        },
    };
    scan_log(path, &mut dec).with_context(|| format!("reading {}", path.display()))?;
    Ok(t0.elapsed().as_secs_f64())
}

/// The 1-minute load average, if the system says.
fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg").ok()?.split_whitespace().next()?.parse().ok()
}

/// Median of `v` (NaN when empty).
pub(crate) fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// `cbrc bench replay`: the replay of a simulated log (default 10 minutes), `--runs` times.
pub fn bench(a: &BenchReplayArgs) -> Result<()> {
    if !(a.minutes.is_finite() && (0.1..=120.0).contains(&a.minutes)) {
        bail!("--minutes must lie in [0.1, 120], got {}", cbrc_model::num::Num(a.minutes));
    }
    if !(1..=50).contains(&a.runs) {
        bail!("--runs must lie in [1, 50], got {}", a.runs);
    }
    if let Some(k) = &a.keep {
        if k.exists() {
            bail!("--keep {}: the file exists; give a new file name (a kept log is never overwritten)", k.display());
        }
        crate::outputs::check_output_path("--keep", k)?;
    }
    // The temporary directory goes when this does, on every path out (errors included).
    let temp = if a.keep.is_none() { Some(ScratchDir::create("cbrc-bench-replay")?) } else { None };
    let path = match (&a.keep, &temp) {
        (Some(k), _) => k.clone(),
        (None, Some(t)) => t.path().join("bench-replay.mcap"),
        (None, None) => unreachable!("a temporary directory without --keep"),
    };
    // Ctrl-C ends the benchmark between its steps, through the guards above (the scratch
    // directory with its log of hundreds of MB; a half-written --keep file).
    let terminating = cbrc_ipc::install_termination_flag();
    let interrupted = || if terminating() { Err(anyhow!("interrupted")) } else { Ok(()) };
    let t0 = Instant::now();
    let written = match write_simulated_log(&path, a.minutes, terminating).and_then(|w| interrupted().map(|()| w)) {
        Ok(w) => w,
        Err(e) => {
            if a.keep.is_some() {
                let _ = std::fs::remove_file(&path);
            }
            return Err(e);
        }
    };
    let gen_s = t0.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let load_before = load_average();
    let read_s: Vec<f64> = (0..3).map(|_| decode_only(&path)).collect::<Result<_>>()?;
    let args = ReplayArgs::lockstep_of(path.clone());
    let mut runs = Vec::new();
    let mut last = None;
    for _ in 0..a.runs {
        interrupted()?;
        let (report, cmp, timing) = replay_lockstep(&args)?;
        runs.push((report.wall_s, timing));
        last = Some((report, cmp));
    }
    let load_after = load_average();
    drop(temp);
    let (report, cmp) = last.expect("at least one run");
    let walls: Vec<f64> = runs.iter().map(|r| r.0).collect();
    let best_wall = walls.iter().copied().fold(f64::INFINITY, f64::min);
    let median_wall = median(&walls);
    let decode_s = median(&runs.iter().map(|r| r.1.decode_s).collect::<Vec<_>>());
    let filter_s = median(&runs.iter().map(|r| r.1.filter_s).collect::<Vec<_>>());
    let decode_cpu_s = median(&runs.iter().map(|r| r.1.decode_cpu_s).collect::<Vec<_>>());
    let filter_cpu_s = median(&runs.iter().map(|r| r.1.filter_cpu_s).collect::<Vec<_>>());
    let report_cpu_s = median(&runs.iter().map(|r| r.1.report_cpu_s).collect::<Vec<_>>());
    // What two otherwise idle cores would take at least: the busiest thread's CPU time, or
    // half of the three threads' together.
    let busier_cpu_s = median(
        &runs
            .iter()
            .map(|r| {
                let t = &r.1;
                t.decode_cpu_s.max(t.filter_cpu_s).max(0.5 * (t.decode_cpu_s + t.filter_cpu_s + t.report_cpu_s))
            })
            .collect::<Vec<_>>(),
    );
    let best_read = read_s.iter().copied().fold(f64::INFINITY, f64::min);
    let v = serde_json::json!({
        "log_s": report.log_s,
        "log_bytes": bytes,
        "log_messages": written,
        "replayed_messages": report.messages,
        "wall_s_best": best_wall,
        "wall_s_median": median_wall,
        "wall_s_runs": walls,
        "read_s_best": best_read,
        "decode_s_median": decode_s,
        "filter_s_median": filter_s,
        "decode_cpu_s_median": decode_cpu_s,
        "filter_cpu_s_median": filter_cpu_s,
        "report_cpu_s_median": report_cpu_s,
        "busier_thread_cpu_s_median": busier_cpu_s,
        "speedup_on_idle_cores_median": report.log_s / busier_cpu_s,
        "pipelined": runs.iter().all(|r| r.1.pipelined),
        "messages_per_s": report.messages as f64 / best_wall,
        "messages_per_s_median": report.messages as f64 / median_wall,
        "speedup": report.log_s / best_wall,
        "speedup_median": report.log_s / median_wall,
        "identical_to_online": cmp.identical,
        "compared": cmp.compared,
        "generate_s": gen_s,
        "load_average_1m": [load_before, load_after],
    });
    if a.json {
        println!("{v}");
    } else {
        println!(
            "replay of a {:.1}-minute simulated log ({} messages, {:.1} MB): {:.0}x real time (median of {}; best \
             {:.0}x), {:.2} M messages/s (median {:.3} s: decoding {:.3} s and filter {:.3} s on two threads; \
             decoding alone {:.3} s); {} of {} estimates identical to the online ones; load average {}",
            report.log_s / 60.0,
            written,
            bytes as f64 / 1e6,
            report.log_s / median_wall,
            a.runs,
            report.log_s / best_wall,
            report.messages as f64 / median_wall / 1e6,
            median_wall,
            decode_s,
            filter_s,
            best_read,
            cmp.identical,
            cmp.compared,
            match (load_before, load_after) {
                (Some(b), Some(a)) => format!("{b:.2} before, {a:.2} after"),
                _ => "unknown".to_string(),
            }
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The replay's reporting thread makes each estimate from what the filter copied out
    /// ([`StreamEstimator::on_steps_deferred`], with a [`Reporter`] of its own): the online
    /// messages' bits, over the push scenario.
    #[test]
    fn deferred_messages_made_elsewhere_have_the_online_bits() {
        use cbrc_estimator::eval::{run_scenario, scenario};
        let cfg = CraneConfig::prototype();
        let (params, _) = estimator_params(&ReplayArgs::lockstep_of(PathBuf::new()), None).unwrap();
        let (_, _, rec) = run_scenario(&cfg, &scenario("push").unwrap(), false).unwrap();
        let mut online = StreamEstimator::new(params.clone()).unwrap();
        let mut deferred = StreamEstimator::new(params.clone()).unwrap();
        let reporter = Reporter::new(params).unwrap();
        let (mut seq_t, mut compared, mut tension) = (0u64, 0usize, Vec::new());
        for (k, period) in rec.periods.iter().enumerate() {
            let steps = period_messages(k, period, &mut seq_t, &mut tension);
            for m in &tension {
                online.on_tension(m);
                deferred.on_tension(m);
            }
            let a = online.on_steps(&steps);
            let b = deferred.on_steps_deferred(&steps).map(|d| d.message(&reporter));
            assert_eq!(
                a.as_ref().map(|s| as_bytes(s).to_vec()),
                b.as_ref().map(|s| as_bytes(s).to_vec()),
                "period {k}"
            );
            compared += a.is_some() as usize;
        }
        assert!(compared > 1000, "{compared} estimates compared");
    }

    fn same_compare(a: &Compare, b: &Compare) {
        assert_eq!((a.compared, a.identical, a.truth_n, a.recorded), (b.compared, b.identical, b.truth_n, b.recorded));
        assert_eq!(a.pos_max_abs_m.to_bits(), b.pos_max_abs_m.to_bits());
        assert_eq!(a.pos_sum_abs_m.to_bits(), b.pos_sum_abs_m.to_bits());
        assert_eq!(a.truth_pos_se.to_bits(), b.truth_pos_se.to_bits());
        assert_eq!(a.truth_swing_se.to_bits(), b.truth_swing_se.to_bits());
    }

    /// The pipelined replay is the buffered one: the same comparisons, bit for bit, and the same
    /// output file, byte for byte (and again on a second run).
    #[test]
    fn pipelined_and_buffered_replays_agree_byte_for_byte() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("sim.mcap");
        write_simulated_log(&log, 0.1, || false).unwrap();
        let out = |name: &str| dir.path().join(name);
        let mut a = ReplayArgs::lockstep_of(log.clone());
        a.out = Some(out("p1.mcap"));
        let (rp, cp, tp) = replay_pipelined(&a, Instant::now()).expect("the pipelined replay stands");
        assert!(tp.pipelined);
        a.out = Some(out("p2.mcap"));
        let (rp2, cp2, _) = replay_pipelined(&a, Instant::now()).expect("the pipelined replay stands");
        a.out = Some(out("b.mcap"));
        let (rb, cb, tb) = replay_buffered(&a, Instant::now()).unwrap();
        assert!(!tb.pipelined);
        for (r, c) in [(&rp, &cp), (&rp2, &cp2)] {
            assert_eq!(
                (r.messages, r.estimates, &r.estimator_config),
                (rb.messages, rb.estimates, &rb.estimator_config)
            );
            assert_eq!(r.log_s.to_bits(), rb.log_s.to_bits());
            same_compare(c, &cb);
        }
        // The log's estimates were made by the same filter: all reproduced.
        assert!(cb.compared > 20_000 && cb.identical == cb.compared && cb.recorded == cb.compared, "{}", cb.compared);
        let bytes = |n: &str| std::fs::read(out(n)).unwrap();
        assert_eq!(bytes("p1.mcap"), bytes("b.mcap"));
        assert_eq!(bytes("p2.mcap"), bytes("b.mcap"));
    }

    /// The simulated log's truth, stamped as `cbrc-mcu-emu` stamps it (a plant step before the
    /// state's time, plus up to 0.2 ms of its loop's delay), compares as the sim backend's does:
    /// on the emulator's plant clock each state falls on its estimate's time. The pipelined and
    /// the buffered replays of it agree bit for bit.
    #[test]
    fn truth_stamped_as_the_emulator_stamps_it_compares_as_the_sim_backend_s() {
        let dir = tempfile::tempdir().unwrap();
        let sim = dir.path().join("sim.mcap");
        write_simulated_log(&sim, 0.1, || false).unwrap();
        let emu = dir.path().join("emu.mcap");
        let specs = [
            TopicSpec::of::<HalSteps>(topic::HAL_STEPS),
            TopicSpec::of::<HalTension>(topic::HAL_TENSION),
            TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE),
            TopicSpec::of::<SimTruth>(topic::SIM_TRUTH),
        ];
        let mut w = LogWriter::create(&emu, false, "bench", &specs, BTreeMap::new()).unwrap();
        let ms = 1_000_000u64;
        cbrc_recorder::for_each_message(&sim, |m| {
            let index = specs.iter().position(|s| m.topic.ends_with(s.topic)).unwrap();
            if index == 3 {
                let mut h: SimTruth = decode(m.data).unwrap();
                // Number k holds the state of (k − 1) ms: the emulator's clock with its origin at -1 ms.
                if h.seq == 1 {
                    return Ok(());
                }
                h.t_ns = h.t_ns - ms + 1 + (h.seq % 5) * 50_000;
                w.write(3, m.sequence, h.t_ns, h.t_ns, &cbrc_recorder::encode(&h)).unwrap();
            } else {
                w.write(index, m.sequence, m.log_time, m.publish_time, m.data).unwrap();
            }
            Ok(())
        })
        .unwrap();
        w.finish(BTreeMap::new()).unwrap();
        let (_, cs, _) = replay_lockstep(&ReplayArgs::lockstep_of(sim)).unwrap();
        let a = ReplayArgs::lockstep_of(emu);
        let (_, cp, tp) = replay_pipelined(&a, Instant::now()).expect("the pipelined replay stands");
        assert!(tp.pipelined);
        let (_, cb, _) = replay_buffered(&a, Instant::now()).unwrap();
        same_compare(&cp, &cb);
        assert_eq!((cs.truth_clock, cb.truth_clock), (Some(TruthClock::Steps), Some(TruthClock::Emulator)));
        // Not the first two estimates: the states of 0 and 1 ms are taken for 1 ns later.
        assert!(cs.truth_n > 5000 && cb.truth_n + 2 == cs.truth_n, "{} of {}", cb.truth_n, cs.truth_n);
        let rmse = |c: &Compare| (c.truth_pos_se / c.truth_n as f64).sqrt();
        assert!((rmse(&cb) / rmse(&cs) - 1.0).abs() < 1e-3, "{} vs {} m", rmse(&cb), rmse(&cs));
        assert!(cb.vs_truth_skipped().is_none() && cs.vs_truth_skipped().is_none());
    }

    /// A log whose recorded estimates go back in time breaks an assumption of the pipelined
    /// replay: it declines, and the replay is the buffered one.
    #[test]
    fn recorded_times_going_back_fall_back_to_the_buffered_replay() {
        let dir = tempfile::tempdir().unwrap();
        let log = dir.path().join("back.mcap");
        let specs =
            [TopicSpec::of::<HalSteps>(topic::HAL_STEPS), TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE)];
        let mut w = LogWriter::create(&log, false, "t", &specs, BTreeMap::new()).unwrap();
        let ms = 1_000_000u64;
        let rec = |w: &mut LogWriter, i: usize, t_ns: u64, seq: u64, bytes: &[u8]| {
            let mut data = CDR_HEADER.to_vec();
            data.extend_from_slice(bytes);
            w.write(i, seq as u32, t_ns, t_ns, &data).unwrap();
        };
        for k in 1..=50u64 {
            let s = HalSteps { t_ns: k * ms, seq: k, steps: [2900, 2900], ..Default::default() };
            rec(&mut w, 0, s.t_ns, s.seq, as_bytes(&s));
        }
        for (t, seq) in [(1, 1), (5, 2), (3, 3), (20, 4)] {
            let e = EstimatorState { t_ns: t * ms, seq, ..Default::default() };
            rec(&mut w, 1, e.t_ns, e.seq, as_bytes(&e));
        }
        w.finish(BTreeMap::new()).unwrap();
        let a = ReplayArgs::lockstep_of(log);
        assert!(replay_pipelined(&a, Instant::now()).is_none());
        let (r, c, t) = replay_lockstep(&a).unwrap();
        assert!(!t.pipelined);
        let (rb, cb, _) = replay_buffered(&a, Instant::now()).unwrap();
        assert_eq!((r.messages, r.estimates), (rb.messages, rb.estimates));
        same_compare(&c, &cb);
    }

    /// A log whose configuration record was lost (its opcode changed: the summary's metadata
    /// index still names it) is refused by the replay, damaged or recovered, naming the loss and
    /// `--estimator-config`, rather than replayed with the embedded prototype; with
    /// `--estimator-config` it is replayed.
    #[test]
    fn a_log_that_lost_its_configuration_is_refused_without_estimator_config() {
        let dir = tempfile::tempdir().unwrap();
        let specs =
            [TopicSpec::of::<HalSteps>(topic::HAL_STEPS), TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE)];
        let log = dir.path().join("run.mcap");
        let toml_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/prototype.toml");
        let toml = std::fs::read_to_string(&toml_path).unwrap();
        let mut w = LogWriter::create(&log, false, "t", &specs, BTreeMap::new()).unwrap();
        let meta = BTreeMap::from([("path".to_string(), "c.toml".to_string()), ("toml".to_string(), toml)]);
        w.write_metadata(META_CONFIG, meta).unwrap();
        for k in 1..=20u64 {
            let s = HalSteps { t_ns: k * 1_000_000, seq: k, steps: [2900, 2900], ..Default::default() };
            w.write(0, k as u32, s.t_ns, s.t_ns, &cbrc_recorder::encode(&s)).unwrap();
        }
        w.finish(BTreeMap::new()).unwrap();
        let (r, _, _) = replay_lockstep(&ReplayArgs::lockstep_of(log.clone())).unwrap();
        assert_eq!(r.estimator_config, "recorded in the log");

        // The configuration record's opcode (0x0c) changed.
        let mut bytes = std::fs::read(&log).unwrap();
        let name = META_CONFIG.as_bytes();
        let at = (0..bytes.len() - name.len())
            .find(|&i| &bytes[i..i + name.len()] == name && bytes[i - 13] == 0x0c)
            .unwrap()
            - 13;
        bytes[at] = 0x42;
        let damaged = dir.path().join("damaged.mcap");
        std::fs::write(&damaged, &bytes).unwrap();
        let e = replay_lockstep(&ReplayArgs::lockstep_of(damaged.clone())).err().unwrap().to_string();
        assert!(e.contains("damaged log") && e.contains("\"cbrc-config\""), "{e}");

        let fixed = dir.path().join("fixed.mcap");
        cbrc_recorder::recover(&damaged, &fixed).unwrap();
        let e = replay_lockstep(&ReplayArgs::lockstep_of(fixed.clone())).err().unwrap().to_string();
        assert!(e.contains("configuration record (cbrc-config) was lost") && e.contains("--estimator-config"), "{e}");
        let mut a = ReplayArgs::lockstep_of(fixed);
        a.estimator_config = Some(toml_path.clone());
        let (r, _, _) = replay_lockstep(&a).unwrap();
        assert_eq!(r.estimator_config, toml_path.display().to_string());
    }

    /// The comparison knows whether the log holds the recorded estimator's start (its first
    /// estimate is number 1) or begins later (a recorder started in a running stack).
    #[test]
    fn a_log_begun_after_the_estimators_start_is_recognized() {
        let dir = tempfile::tempdir().unwrap();
        let specs =
            [TopicSpec::of::<HalSteps>(topic::HAL_STEPS), TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE)];
        let ms = 1_000_000u64;
        let first_seq_compared = |first_seq: u64| {
            let log = dir.path().join(format!("from{first_seq}.mcap"));
            let mut w = LogWriter::create(&log, false, "t", &specs, BTreeMap::new()).unwrap();
            let rec = |w: &mut LogWriter, i: usize, t_ns: u64, seq: u64, bytes: &[u8]| {
                let mut data = CDR_HEADER.to_vec();
                data.extend_from_slice(bytes);
                w.write(i, seq as u32, t_ns, t_ns, &data).unwrap();
            };
            for k in 1..=20u64 {
                let s = HalSteps { t_ns: k * ms, seq: k + 100, steps: [2900, 2900], ..Default::default() };
                rec(&mut w, 0, s.t_ns, s.seq, as_bytes(&s));
                let e = EstimatorState { t_ns: k * ms, seq: first_seq + k - 1, ..Default::default() };
                rec(&mut w, 1, e.t_ns, e.seq, as_bytes(&e));
            }
            w.finish(BTreeMap::new()).unwrap();
            let (_, c, _) = replay_lockstep(&ReplayArgs::lockstep_of(log)).unwrap();
            assert_eq!(c.compared, 20);
            c.first_compared.map(|f| f.1)
        };
        assert_eq!(first_seq_compared(1), Some(1));
        assert_eq!(first_seq_compared(7), Some(7));
    }

    /// Feeds `steps` and `truth` to fresh [`Inputs`] in batches of `per_batch` of each (the
    /// pipelined replay's pieces), to the end if `end`.
    fn inputs_of(steps: &[HalSteps], truth: &[TruthPoint], per_batch: usize, end: bool) -> Inputs {
        let mut q = Inputs::default();
        let n = steps.len().max(truth.len()).div_ceil(per_batch);
        for i in 0..n {
            let part = |len: usize| (i * per_batch).min(len)..((i + 1) * per_batch).min(len);
            let mut b = Batch {
                steps: steps[part(steps.len())].to_vec(),
                truth: truth[part(truth.len())].to_vec(),
                ..Default::default()
            };
            q.take(&mut b);
        }
        if end {
            q.end();
        }
        q
    }

    /// Tester's finding (2026-12-24): `cbrc replay` of a serial-emu log compared nothing with its
    /// `sim/truth` (`"vs_truth": null`, no word): the emulator stamps its truth when it publishes
    /// it, never at a step message's time. Its truth is now taken on its plant clock (the
    /// numbering at 1 ms a step, [`TruthClock::Emulator`]) and interpolated at each estimate's
    /// time: within the emulator loop's 0.25 ms of the true state's time, also where a stall made
    /// it publish a burst of states at once (whose stamps are up to 12 ms late here). The sim
    /// backend's truth, stamped with its step messages' times, is still paired exactly, also when
    /// the first truths lack their step messages. Both decided alike however the log is read in
    /// batches.
    #[test]
    fn the_emulator_s_truth_is_paired_on_its_plant_clock_and_the_sim_backend_s_by_its_stamp() {
        let ms = 1_000_000u64;
        let origin = 5_000 * ms + 123_456;
        // The load moves at 1 m/s in x: the true x at a time.
        let x_at = |t: u64| (t as f64 - origin as f64) * 1e-9;
        let truth_of = |t_ns: u64, seq: u64, state_t: u64| TruthPoint {
            t_ns,
            seq,
            at_ns: 0,
            load_pos_m: [x_at(state_t), 0.5],
            swing_rad: [0.0, 0.01],
        };
        // Truth number k holds the state of origin + k ms; published a step before, plus the
        // loop's delay (20..250 µs), except for 300..=311, published at once after a stall.
        let mut emu = Vec::new();
        let mut last = 0u64;
        for k in 50..=1600u64 {
            let published = if (300..312).contains(&k) {
                origin + 311 * ms + 40_000 + (k - 300) * 2_000
            } else {
                origin + (k - 1) * ms + 20_000 + (k * 7919 % 231) * 1_000
            };
            last = published.max(last + 1_000);
            emu.push(truth_of(last, k, origin + k * ms));
        }
        // The HAL's steps, every ms at a phase of their own (no truth has a step's stamp).
        let steps: Vec<HalSteps> = (0..1500u64)
            .map(|j| HalSteps { t_ns: origin + 60 * ms + j * ms + 333_333, seq: j + 1, ..Default::default() })
            .collect();
        for per_batch in [1, 7, 100, 5000] {
            let mut q = inputs_of(&steps, &emu, per_batch, false);
            assert_eq!(q.truth_clock, Some(TruthClock::Emulator), "{per_batch} a batch");
            q.end();
            let mut worst = 0.0f64;
            for s in &steps {
                let h = q.truth_at(s.t_ns).expect("the whole log is read").expect("a truth of its time");
                worst = worst.max((h.load_pos_m[0] - x_at(s.t_ns)).abs());
                assert_eq!((h.load_pos_m[1], h.swing_rad[1]), (0.5, 0.01));
            }
            assert!(worst < 0.25e-3, "{per_batch} a batch: {worst} m off");
        }
        // Without the whole log read, the pairing waits for the truth after the estimate's time.
        let mut q = inputs_of(&steps, &emu[..1200], 100, false);
        assert!(q.truth_at(steps[1400].t_ns).is_none());
        // Stamped at the end of the plant's step rather than a step before it, the truth would be
        // paired a step late; by stamp alone, 12 ms late in the burst: what the numbering avoids.
        let by_stamp = |t: u64| emu.iter().rposition(|h| h.t_ns <= t).map(|i| emu[i].load_pos_m[0]);
        let t_burst = origin + 305 * ms + 500_000;
        assert!((by_stamp(t_burst).unwrap() - x_at(t_burst)).abs() > 5e-3);

        // The sim backend: each step message's truth has its stamp; the first 30 have no step
        // message (the recorder's subscriptions connected apart).
        let sim: Vec<TruthPoint> = steps.iter().map(|s| truth_of(s.t_ns, s.seq, s.t_ns)).collect();
        for per_batch in [1, 7, 5000] {
            let mut q = inputs_of(&steps[30..], &sim, per_batch, true);
            assert_eq!(q.truth_clock, Some(TruthClock::Steps), "{per_batch} a batch");
            for s in &steps[30..] {
                let h = q.truth_at(s.t_ns).unwrap().unwrap();
                assert_eq!((h.t_ns, h.load_pos_m[0].to_bits()), (s.t_ns, x_at(s.t_ns).to_bits()));
            }
        }
        // A restarted emulator numbers from 1 again on a new origin; no truth is interpolated
        // across the restart.
        let origin2 = origin + 1700 * ms + 77_000;
        let mut both = emu.clone();
        both.extend((1..=200u64).map(|k| truth_of(origin2 + (k - 1) * ms + 30_000, k, origin2 + k * ms)));
        let late: Vec<HalSteps> =
            (0..300u64).map(|j| HalSteps { t_ns: origin + 1500 * ms + j * ms + 1_000, ..Default::default() }).collect();
        let mut q = inputs_of(&late, &both, 64, true);
        assert_eq!(q.truth_clock, Some(TruthClock::Emulator));
        for s in &late {
            let h = q.truth_at(s.t_ns).unwrap();
            // After the first emulator's last state, before the second's first (1 ms and its
            // 30 µs delay after its start).
            let gap = s.t_ns > origin + 1600 * ms + 500_000 && s.t_ns < origin2 + ms + 30_000;
            assert_eq!(h.is_none(), gap, "at {}", s.t_ns);
            if let Some(h) = h {
                assert!((h.load_pos_m[0] - x_at(s.t_ns)).abs() < 0.25e-3);
            }
        }
    }

    #[test]
    fn topics_by_suffix_and_first_name() {
        assert!(has_suffix("cbrc/x/hal/steps", "hal/steps") && has_suffix("hal/steps", "hal/steps"));
        assert!(!has_suffix("cbrc/x/nothal/steps", "hal/steps") && !has_suffix("steps", "hal/steps"));
        let mut r = Router::new(Default::default(), false);
        r.channel(3, "cbrc/b/hal/steps");
        r.channel(4, "cbrc/b/hal/tension");
        assert_eq!((r.kind(3), r.kind(4), r.kind(5)), (Kind::Steps, Kind::Tension, Kind::Other));
        assert!(!r.changed_late);
        // A topic first in name order declared after messages were read: the choice changes.
        r.channel(5, "cbrc/a/hal/steps");
        assert_eq!((r.kind(3), r.kind(5)), (Kind::Other, Kind::Steps));
        assert!(r.changed_late);
        assert_eq!(instance_of("cbrc/a/hal/steps"), "a");
    }

    #[test]
    fn hash_sees_every_byte() {
        let a = EstimatorState { t_ns: 7, seq: 1, flags: 3, ..Default::default() };
        let mut b = a;
        assert_eq!(fnv1a(as_bytes(&a)), fnv1a(as_bytes(&b)));
        b.outliers = 1;
        assert_ne!(fnv1a(as_bytes(&a)), fnv1a(as_bytes(&b)));
        b = a;
        b.cov_diag[15] = f64::from_bits(1);
        assert_ne!(fnv1a(as_bytes(&a)), fnv1a(as_bytes(&b)));
        assert_ne!(fnv1a(&[1, 2, 3]), fnv1a(&[1, 2, 4]));
    }
}
