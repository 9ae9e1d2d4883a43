//! The cbrc recorder: subscribes to every publish-subscribe topic of an instance and writes
//! an MCAP log that standard tools open without this project's code (DESIGN.md §4 "Logs").
//!
//! - [`qos`]: the quality-of-service settings of every topic ([`qos_for`]), which every
//!   process must apply when it opens a service, and [`open_topic`] which does it.
//! - [`wire`]: the record format of one message (CDR encapsulation header followed by the
//!   struct's bytes) and [`decode`], its inverse.
//! - [`topics`]: the recorded topics and their schemas.
//! - [`recorder`]: the process's work ([`run`]): an iceoryx2 polling loop on the calling thread
//!   and an MCAP writer thread joined by a crossbeam channel.
//! - [`reader`]: [`read_log`] (counts, times, schemas; lenient with unfinished files, and
//!   reading past damaged parts, which it reports as [`Damage`]), [`for_each_message`],
//!   [`scan_log`] (channels, metadata and messages in one pass; they stop at damage), and
//!   [`recover`] (rewrites an unfinished or damaged file, with its summary, of every intact
//!   chunk). Chunk and summary CRCs are checked (a module of its own computes them).
//! - [`fields`]: the flat column layout of any message and its values (export, plot).
//! - [`signal`]: the SIGINT/SIGTERM flag the binary uses to stop, and [`signal::Parent`], which
//!   tells whether the supervisor that started the recorder is gone (the stop then waits for the
//!   HAL to exit: [`StopRequest::WhenHalGone`]).
//! - [`writer`]: [`LogWriter`], the MCAP side (also used by `cbrc replay`).
//!
//! Request-response services (`cmd/*`) cannot be observed by a third party in iceoryx2: the
//! servers publish what they handled (`hal/commands`, `planner/commands`, `planner/params`) and
//! those topics are recorded.

#![warn(missing_docs)]

mod damage;
pub mod fields;
pub mod qos;
pub mod reader;
pub mod recorder;
pub mod signal;
pub mod topics;
pub mod wire;
pub mod writer;

pub use qos::{open_topic, qos_for, Qos, QosError};
pub use reader::{
    for_each_message, read_log, recover, scan_log, Damage, DamageKind, LogEnd, LogSummary, LogVisitor, ReadError,
    RecordedMessage, TopicSummary,
};
pub use recorder::{run, HalWait, RecordError, RecorderConfig, RecorderStats, StopRequest, TopicStats};
pub use wire::{decode, encode, DecodeError, Recordable, CDR_HEADER};
pub use writer::{LogWriter, LOG_TIME_RECEIVED, META_CONFIG, META_LOG_TIME, META_START, META_STATS};
