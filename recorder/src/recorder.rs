//! The recorder's work: an iceoryx2 node `cbrc-recorder` subscribing to every recorded topic
//! of one instance, polled on the calling thread (iceoryx2 `ipc` ports are `!Send`), and an
//! MCAP writer thread fed through a bounded crossbeam channel.
//!
//! Each poll drains every subscriber; each sample is copied (CDR header + struct bytes) into
//! a buffer from a small pool and sent with its topic index and receive time. The writer
//! writes it with `log_time` = receive time (`CLOCK_MONOTONIC` ns), `publish_time = t_ns` (the
//! message's own stamp: MCAP's meanings, "recorded" and "published") and `sequence = seq`
//! (truncated to the 32 bits of MCAP), and flushes at least every `flush_every`. So the file's
//! log times are those of the recording, never earlier than its start, and in file order: a
//! message a restarted recorder receives again from a publisher's history (`planner/params`)
//! keeps its old stamp in `publish_time` and its payload. Until 2026-12-24 the two were the other
//! way round (such a file lacks the start record's [`crate::META_LOG_TIME`]).
//!
//! The caller's stop check ([`StopRequest`]) either lets the loop run, ends it at once, or asks
//! it to record on until the HAL has exited ([`StopRequest::WhenHalGone`]: no recorded `hal/*`
//! topic has a publisher left) or a grace period has passed. That is the recorder's stop when
//! its supervisor was killed and every process got SIGTERM at once: the HAL still brakes, and the
//! log must hold the braking.
//!
//! Losses are counted, never silent: a gap in a publisher's `seq` is a subscriber-buffer
//! overflow (safe overflow replaced the oldest samples); a full writer channel drops the
//! sample as "backlog". Both appear in [`RecorderStats`], the summary line and the file's
//! `cbrc-recorder-stats` metadata.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::thread;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender, TrySendError};
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ipc, NodeName, SignalHandlingMode, ZeroCopySend};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;

use cbrc_shm_schema::{
    topic, CommandRecord, EstimatorState, HalStatus, HalSteps, HalTension, ParamRecord, PlannerStatus, SimTruth,
    Trajectory, SCHEMA_VERSION,
};

use crate::qos::{open_topic, QosError};
use crate::topics::{recorded_topics, starts_with_time_and_seq, TopicSpec};
use crate::wire::{as_bytes, time_and_seq, Recordable, CDR_HEADER};
use crate::writer::LogWriter;

/// Name of the recorder's iceoryx2 node.
pub const NODE_NAME: &str = "cbrc-recorder";
/// Default flush period.
pub const DEFAULT_FLUSH: Duration = Duration::from_millis(100);
/// Default poll period of the subscribers.
pub const DEFAULT_POLL: Duration = Duration::from_millis(1);
/// Messages the writer channel holds before samples are dropped as backlog.
pub const WRITER_QUEUE: usize = 1 << 16;
/// Buffers kept for reuse.
const POOL_BUFFERS: usize = 4096;
/// Largest buffer returned to the pool (bigger ones, trajectories, are freed).
const POOL_MAX_CAPACITY: usize = 4096;

/// The topics whose publishers are the HAL's (`hal/steps`, `hal/tension`, `hal/status`,
/// `hal/commands`): none left means the HAL has exited.
pub const HAL_TOPIC_PREFIX: &str = "hal/";
/// How often, while waiting for the HAL to exit, the publishers are counted (after a cleanup of
/// the dead nodes, so that a HAL killed with SIGKILL counts as gone): 50 ms, a few polls.
const HAL_CHECK_EVERY: Duration = Duration::from_millis(50);

/// What the polling loop is asked to do, as the caller's stop check returns it at each poll.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopRequest {
    /// Keep recording.
    Run,
    /// Drain the subscribers once more and finish the file.
    Now,
    /// Keep recording until no recorded `hal/*` topic has a publisher (the HAL has exited: its
    /// last messages are then in the subscribers' buffers and are drained) or `grace` has
    /// passed since this was first returned, then finish as for [`StopRequest::Now`]. A
    /// [`StopRequest::Now`] returned later ends the wait.
    WhenHalGone {
        /// The longest wait.
        grace: Duration,
    },
}

/// How a [`StopRequest::WhenHalGone`] wait ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HalWait {
    /// From the first `WhenHalGone` to the end of the recording's polling.
    pub waited: Duration,
    /// Whether the HAL's publishers were gone (else the grace period passed, or a
    /// [`StopRequest::Now`] came first).
    pub hal_exited: bool,
}

/// What to record and where.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// The instance (`cbrc/<instance>/...`).
    pub instance: String,
    /// The MCAP file to write.
    pub out: PathBuf,
    /// Replace an existing file instead of refusing.
    pub overwrite: bool,
    /// Longest time between two flushes of the file (what a kill can lose).
    pub flush_every: Duration,
    /// Poll period of the subscribers.
    pub poll_every: Duration,
    /// The crane configuration file the stack runs with, embedded in the log (metadata
    /// [`crate::META_CONFIG`]) so a replay uses the same; `None`: the embedded prototype.
    pub crane_config: Option<PathBuf>,
}

impl RecorderConfig {
    /// A configuration with the default periods.
    pub fn new(instance: impl Into<String>, out: impl Into<PathBuf>) -> Self {
        Self {
            instance: instance.into(),
            out: out.into(),
            overwrite: false,
            flush_every: DEFAULT_FLUSH,
            poll_every: DEFAULT_POLL,
            crane_config: None,
        }
    }
}

/// Why recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A bad configuration value.
    #[error("{0}")]
    Config(String),
    /// iceoryx2 failed (node creation, subscriber creation).
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// A topic's service could not be opened.
    #[error(transparent)]
    Qos(#[from] QosError),
    /// File I/O failed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error (in the message, not a separate cause: printed once).
        error: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{}: writing MCAP: {error}", path.display())]
    Mcap {
        /// The file.
        path: PathBuf,
        /// The error (in the message, not a separate cause: printed once).
        error: mcap::McapError,
    },
    /// The writer thread ended without a result.
    #[error("the MCAP writer thread panicked")]
    WriterPanicked,
}

/// Counters of one topic.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TopicStats {
    /// The topic (`hal/steps`, ...).
    pub topic: String,
    /// Samples received from iceoryx2.
    pub received: u64,
    /// Samples written to the file.
    pub written: u64,
    /// Samples lost to a full subscriber buffer (gaps in `seq` of one publisher).
    pub dropped_overflow: u64,
    /// Samples dropped because the writer channel was full.
    pub dropped_backlog: u64,
    /// Samples whose `seq` did not increase (publisher reset or reordering; recorded anyway).
    pub seq_regressions: u64,
    /// Failed `receive` calls.
    pub receive_errors: u64,
}

impl TopicStats {
    /// All samples lost on this topic.
    pub fn dropped(&self) -> u64 {
        self.dropped_overflow + self.dropped_backlog
    }
}

/// The outcome of a recording.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecorderStats {
    /// Per topic, in the order of [`recorded_topics`].
    pub topics: Vec<TopicStats>,
    /// Time from start to finish.
    pub duration: Duration,
    /// Flushes of the file.
    pub flushes: u64,
    /// Longest time between two flushes (the flush period plus scheduling and write delays):
    /// with the receive latency, what a kill could have lost at worst.
    pub longest_flush_interval: Duration,
    /// The first receive error, if any.
    pub first_receive_error: Option<String>,
    /// The wait for the HAL to exit, when the stop asked for one ([`StopRequest::WhenHalGone`]).
    pub hal_wait: Option<HalWait>,
}

impl RecorderStats {
    /// Messages written.
    pub fn written(&self) -> u64 {
        self.topics.iter().map(|t| t.written).sum()
    }

    /// Messages lost.
    pub fn dropped(&self) -> u64 {
        self.topics.iter().map(TopicStats::dropped).sum()
    }

    /// One line: duration, totals and each topic's count (with its losses when there are any).
    pub fn summary_line(&self) -> String {
        let mut line = format!(
            "cbrc-recorder: {:.2} s, {}, {} dropped, longest flush interval {:.0} ms:",
            self.duration.as_secs_f64(),
            match self.written() {
                1 => "1 message".to_string(),
                n => format!("{n} messages"),
            },
            self.dropped(),
            self.longest_flush_interval.as_secs_f64() * 1e3
        );
        for t in &self.topics {
            line.push_str(&format!(" {} {}", t.topic, t.written));
            let mut notes = Vec::new();
            if t.dropped_overflow > 0 {
                notes.push(format!("{} lost to overflow", t.dropped_overflow));
            }
            if t.dropped_backlog > 0 {
                notes.push(format!("{} lost to writer backlog", t.dropped_backlog));
            }
            if t.seq_regressions > 0 {
                notes.push(format!("{} seq regressions", t.seq_regressions));
            }
            if t.receive_errors > 0 {
                notes.push(format!("{} receive errors", t.receive_errors));
            }
            if !notes.is_empty() {
                line.push_str(&format!(" ({})", notes.join(", ")));
            }
            line.push(';');
        }
        line.pop();
        line
    }

    fn as_metadata(&self) -> BTreeMap<String, String> {
        let mut m = BTreeMap::new();
        for t in &self.topics {
            m.insert(format!("{}.received", t.topic), t.received.to_string());
            m.insert(format!("{}.written", t.topic), t.written.to_string());
            m.insert(format!("{}.dropped_overflow", t.topic), t.dropped_overflow.to_string());
            m.insert(format!("{}.dropped_backlog", t.topic), t.dropped_backlog.to_string());
            m.insert(format!("{}.seq_regressions", t.topic), t.seq_regressions.to_string());
            m.insert(format!("{}.receive_errors", t.topic), t.receive_errors.to_string());
        }
        m.insert("duration_s".into(), format!("{:.3}", self.duration.as_secs_f64()));
        m.insert("longest_flush_interval_ms".into(), format!("{:.1}", self.longest_flush_interval.as_secs_f64() * 1e3));
        if let Some(w) = &self.hal_wait {
            m.insert("hal_wait_s".into(), format!("{:.3}", w.waited.as_secs_f64()));
            m.insert("hal_exited".into(), w.hal_exited.to_string());
        }
        m
    }
}

/// `CLOCK_MONOTONIC` in nanoseconds (the clock of every `t_ns`).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    (ts.tv_sec as u64).wrapping_mul(1_000_000_000).wrapping_add(ts.tv_nsec as u64)
}

/// What the polling loop sends the writer.
enum ToWriter {
    Message { topic: usize, recv_ns: u64, data: Vec<u8> },
    Finish(Box<RecorderStats>),
}

/// What the writer thread hands back.
struct WriterReport {
    written: Vec<u64>,
    flushes: u64,
    longest_flush_interval: Duration,
}

/// The sending side: channel, buffer pool, and whether the writer went away.
struct Sink {
    tx: Sender<ToWriter>,
    pool: Receiver<Vec<u8>>,
    writer_gone: bool,
}

impl Sink {
    fn push(&mut self, topic: usize, recv_ns: u64, body: &[u8], stats: &mut TopicStats) {
        let mut data = self.pool.try_recv().unwrap_or_default();
        data.clear();
        data.extend_from_slice(&CDR_HEADER);
        data.extend_from_slice(body);
        match self.tx.try_send(ToWriter::Message { topic, recv_ns, data }) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => stats.dropped_backlog += 1,
            Err(TrySendError::Disconnected(_)) => self.writer_gone = true,
        }
    }
}

/// A subscriber of one topic, whatever its message type.
trait Drain {
    /// Receives everything available and passes it to the sink.
    fn drain(&mut self, sink: &mut Sink, stats: &mut TopicStats, first_error: &mut Option<String>);
    /// The publishers the topic's service has now (those of dead nodes until a cleanup).
    fn publishers(&self) -> usize;
}

/// Most publishers whose last `seq` is remembered per topic.
const TRACKED_PUBLISHERS: usize = 8;

struct Port<T: Recordable + ZeroCopySend> {
    index: usize,
    // Field order is drop order: the subscriber before its service.
    subscriber: Subscriber<ipc::Service, T, ()>,
    service: PortFactory<ipc::Service, T, ()>,
    last_seq: Vec<(iceoryx2::identifiers::UniquePublisherId, u64)>,
}

impl<T: Recordable + ZeroCopySend> Port<T> {
    fn open(
        node: &Node<ipc::Service>,
        instance: &str,
        index: usize,
        spec: &TopicSpec,
    ) -> Result<Box<dyn Drain>, RecordError> {
        if spec.schema_name != T::SCHEMA_NAME || !starts_with_time_and_seq::<T>() {
            return Err(RecordError::Config(format!("topic {} cannot be recorded as {}", spec.topic, T::SCHEMA_NAME)));
        }
        let service = open_topic::<T, ipc::Service>(node, instance, spec.topic)?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| RecordError::Ipc(format!("cannot subscribe to {}: {e:?}", spec.topic)))?;
        Ok(Box::new(Self { index, subscriber, service, last_seq: Vec::new() }))
    }

    fn track(&mut self, publisher: iceoryx2::identifiers::UniquePublisherId, seq: u64, stats: &mut TopicStats) {
        match self.last_seq.iter_mut().find(|(p, _)| *p == publisher) {
            Some((_, last)) => {
                if seq > *last {
                    stats.dropped_overflow += seq - *last - 1;
                } else {
                    stats.seq_regressions += 1;
                }
                *last = seq;
            }
            None => {
                if self.last_seq.len() >= TRACKED_PUBLISHERS {
                    self.last_seq.remove(0);
                }
                self.last_seq.push((publisher, seq));
            }
        }
    }
}

impl<T: Recordable + ZeroCopySend> Drain for Port<T> {
    fn drain(&mut self, sink: &mut Sink, stats: &mut TopicStats, first_error: &mut Option<String>) {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let recv_ns = monotonic_ns();
                    stats.received += 1;
                    let body = as_bytes::<T>(sample.payload());
                    let publisher = sample.header().publisher_id();
                    if let Some((_, seq)) = time_and_seq(body) {
                        self.track(publisher, seq, stats);
                    }
                    sink.push(self.index, recv_ns, body, stats);
                    if sink.writer_gone {
                        return;
                    }
                }
                Ok(None) => return,
                Err(e) => {
                    stats.receive_errors += 1;
                    first_error.get_or_insert_with(|| format!("{}: {e:?}", stats.topic));
                    return;
                }
            }
        }
    }

    fn publishers(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }
}

fn open_ports(
    node: &Node<ipc::Service>,
    instance: &str,
    specs: &[TopicSpec],
) -> Result<Vec<Box<dyn Drain>>, RecordError> {
    let mut ports = Vec::with_capacity(specs.len());
    for (index, spec) in specs.iter().enumerate() {
        let port = match spec.topic {
            topic::HAL_STEPS => Port::<HalSteps>::open(node, instance, index, spec)?,
            topic::HAL_TENSION => Port::<HalTension>::open(node, instance, index, spec)?,
            topic::HAL_STATUS => Port::<HalStatus>::open(node, instance, index, spec)?,
            topic::PLANNER_TRAJECTORY => Port::<Trajectory>::open(node, instance, index, spec)?,
            topic::PLANNER_STATUS => Port::<PlannerStatus>::open(node, instance, index, spec)?,
            topic::ESTIMATOR_STATE => Port::<EstimatorState>::open(node, instance, index, spec)?,
            topic::SIM_TRUTH => Port::<SimTruth>::open(node, instance, index, spec)?,
            topic::HAL_COMMANDS | topic::PLANNER_COMMANDS => Port::<CommandRecord>::open(node, instance, index, spec)?,
            topic::PLANNER_PARAMS => Port::<ParamRecord>::open(node, instance, index, spec)?,
            other => return Err(RecordError::Config(format!("no message type known for topic {other}"))),
        };
        ports.push(port);
    }
    Ok(ports)
}

fn writer_loop(
    mut w: LogWriter,
    rx: Receiver<ToWriter>,
    pool: Sender<Vec<u8>>,
    flush_every: Duration,
    n_topics: usize,
) -> Result<WriterReport, RecordError> {
    let mut written = vec![0u64; n_topics];
    let mut last_flush = Instant::now();
    let mut next_flush = last_flush + flush_every;
    let mut longest = Duration::ZERO;
    loop {
        let stats = match rx.recv_deadline(next_flush) {
            Ok(ToWriter::Message { topic, recv_ns, data }) => {
                let (stamp, seq) = time_and_seq(&data[CDR_HEADER.len()..]).unwrap_or((recv_ns, 0));
                w.write(topic, seq as u32, recv_ns, stamp, &data)?;
                if let Some(n) = written.get_mut(topic) {
                    *n += 1;
                }
                if data.capacity() <= POOL_MAX_CAPACITY {
                    let _ = pool.try_send(data);
                }
                None
            }
            Ok(ToWriter::Finish(stats)) => Some(*stats),
            Err(RecvTimeoutError::Timeout) => None,
            // The polling loop ended without a Finish (it failed): close the file anyway.
            Err(RecvTimeoutError::Disconnected) => Some(RecorderStats::default()),
        };
        if let Some(mut stats) = stats {
            for (t, n) in stats.topics.iter_mut().zip(&written) {
                t.written = *n;
            }
            let flushes = w.flushes;
            stats.longest_flush_interval = longest;
            w.finish(stats.as_metadata())?;
            return Ok(WriterReport { written, flushes, longest_flush_interval: longest });
        }
        if Instant::now() >= next_flush {
            w.flush()?;
            let now = Instant::now();
            longest = longest.max(now - last_flush);
            last_flush = now;
            next_flush = now + flush_every;
        }
    }
}

/// Records instance `config.instance` into `config.out` until `stop()` asks it to end (see
/// [`StopRequest`]), then drains the subscribers once more, finishes the file (summary and
/// index) and returns the counters.
///
/// Runs iceoryx2 on the calling thread; creates the node with
/// `SignalHandlingMode::Disabled` (the caller handles signals, see [`crate::signal`]).
/// `ready` is called once every subscriber exists.
pub fn run(
    config: &RecorderConfig,
    stop: &dyn Fn() -> StopRequest,
    ready: &mut dyn FnMut(),
) -> Result<RecorderStats, RecordError> {
    cbrc_shm_schema::check_instance(&config.instance).map_err(|e| RecordError::Config(e.to_string()))?;
    if config.flush_every.is_zero() || config.poll_every.is_zero() {
        return Err(RecordError::Config("the flush and poll periods must be positive".into()));
    }
    let start = Instant::now();
    let specs = recorded_topics();
    let node_name = NodeName::new(NODE_NAME).map_err(|e| RecordError::Ipc(format!("node name: {e:?}")))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| RecordError::Ipc(format!("cannot create node {NODE_NAME}: {e:?}")))?;

    // Subscribe first (no file is left behind when a service cannot be opened); samples wait
    // in the subscriber buffers until the first poll.
    let ports = open_ports(&node, &config.instance, &specs)?;

    let mut start_meta = BTreeMap::new();
    start_meta.insert("instance".to_string(), config.instance.clone());
    start_meta.insert("schema_version".to_string(), SCHEMA_VERSION.to_string());
    start_meta.insert("recorder_version".to_string(), env!("CARGO_PKG_VERSION").to_string());
    start_meta.insert("start_monotonic_ns".to_string(), monotonic_ns().to_string());
    start_meta.insert("pid".to_string(), std::process::id().to_string());
    start_meta.insert("flush_ms".to_string(), config.flush_every.as_millis().to_string());
    start_meta.insert(crate::META_LOG_TIME.to_string(), crate::LOG_TIME_RECEIVED.to_string());
    let mut config_meta = BTreeMap::new();
    match &config.crane_config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|error| RecordError::Io { path: p.to_path_buf(), error })?;
            config_meta.insert("path".to_string(), p.display().to_string());
            config_meta.insert("toml".to_string(), text);
        }
        None => {
            config_meta.insert("source".to_string(), "embedded prototype".to_string());
        }
    }
    let mut writer = LogWriter::create(&config.out, config.overwrite, &config.instance, &specs, start_meta)?;
    writer.write_metadata(crate::META_CONFIG, config_meta)?;

    let (tx, rx) = bounded::<ToWriter>(WRITER_QUEUE);
    let (pool_tx, pool_rx) = bounded::<Vec<u8>>(POOL_BUFFERS);
    let flush_every = config.flush_every;
    let n_topics = specs.len();
    let handle = thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || writer_loop(writer, rx, pool_tx, flush_every, n_topics))
        .map_err(|error| RecordError::Io { path: config.out.clone(), error })?;

    let mut stats = RecorderStats {
        topics: specs.iter().map(|s| TopicStats { topic: s.topic.to_string(), ..Default::default() }).collect(),
        ..Default::default()
    };
    let mut ports = ports;
    let mut sink = Sink { tx, pool: pool_rx, writer_gone: false };
    let hal_ports: Vec<usize> =
        specs.iter().enumerate().filter(|(_, s)| s.topic.starts_with(HAL_TOPIC_PREFIX)).map(|(i, _)| i).collect();
    // While waiting for the HAL: when the wait began and its deadline; when the publishers were
    // last counted.
    let mut waiting: Option<(Instant, Instant)> = None;
    let mut last_check: Option<Instant> = None;
    ready();
    loop {
        // Decided before the drain: a HAL whose publishers are gone now sent its last message
        // before, and that message is in a buffer the drain below empties.
        let stopping = match stop() {
            StopRequest::Run => false,
            StopRequest::Now => true,
            StopRequest::WhenHalGone { grace } => {
                let now = Instant::now();
                let (since, until) = *waiting.get_or_insert((now, now + grace));
                if now >= until {
                    stats.hal_wait = Some(HalWait { waited: now - since, hal_exited: false });
                    true
                } else if last_check.is_none_or(|t| now - t >= HAL_CHECK_EVERY) {
                    last_check = Some(now);
                    // A HAL killed with SIGKILL leaves its ports until someone cleans up.
                    let _ = node.try_cleanup_dead_nodes();
                    let gone = hal_ports.iter().filter_map(|&i| ports.get(i)).all(|p| p.publishers() == 0);
                    if gone {
                        stats.hal_wait = Some(HalWait { waited: now - since, hal_exited: true });
                    }
                    gone
                } else {
                    false
                }
            }
        };
        if stopping && stats.hal_wait.is_none() {
            if let Some((since, _)) = waiting {
                // A stop at once cut the wait short.
                stats.hal_wait = Some(HalWait { waited: since.elapsed(), hal_exited: false });
            }
        }
        for (port, topic_stats) in ports.iter_mut().zip(stats.topics.iter_mut()) {
            port.drain(&mut sink, topic_stats, &mut stats.first_receive_error);
        }
        if stopping || sink.writer_gone {
            break;
        }
        thread::sleep(config.poll_every);
    }
    drop(ports);
    drop(node);

    stats.duration = start.elapsed();
    let _ = sink.tx.send(ToWriter::Finish(Box::new(stats.clone())));
    drop(sink);
    let report = handle.join().map_err(|_| RecordError::WriterPanicked)??;
    for (t, n) in stats.topics.iter_mut().zip(&report.written) {
        t.written = *n;
    }
    stats.flushes = report.flushes;
    stats.longest_flush_interval = report.longest_flush_interval;
    stats.duration = start.elapsed();
    Ok(stats)
}
