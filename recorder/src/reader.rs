//! Reading recorded logs back: [`read_log`] (per-topic counts, first and last log time,
//! schemas and encodings, and the damaged parts), [`for_each_message`] and [`scan_log`] (every
//! message, in file order), and [`recover`] (rewrites an unfinished or damaged file into a
//! finished one, with its summary and index, of everything that can be read).
//!
//! The reads are linear and streaming (memory scales with one chunk, not the file) and
//! lenient at the end: a file without its footer is read up to the last complete chunk, which
//! holds everything the recorder flushed before it died, and is reported as
//! [`LogEnd::Unfinished`]. A file that does not start with the MCAP magic is refused.
//!
//! Damage is detected, never read as data: each chunk's CRC (`uncompressed_crc`, when the
//! writer computed one, as the `mcap` writer does; in a file of cbrc-recorder, which always
//! does, a CRC field of 0 is damage) is checked after decompression, before any of its
//! messages is delivered, and so is the summary section's (the footer's
//! `summary_crc`). The data section's CRC is not: it would cost a pass over every byte of the
//! file for what the chunk CRCs already cover. A damaged part is skipped and the read goes on
//! after it ([`Damage`]): a chunk whose framing is intact but whose content is not is skipped
//! whole; bytes that are not records are skipped up to the next chunk that verifies (found by
//! scanning forward for a chunk record whose lengths agree and whose content decompresses,
//! frames and matches its CRC), or up to the summary section or footer of a finished file.
//! The summary section of a finished file is read first: the schemas and channels it repeats
//! declare the channels whose records were in a damaged part, and its chunk index says what was
//! lost. What a CRC cannot catch is damage too: a record where the chunk index has a chunk
//! that is not one (a changed opcode), a record of an unknown opcode in a file of
//! cbrc-recorder, a chunk whose records do not frame (checked before any is delivered, CRC or
//! not), a message on a channel declared nowhere, a message whose record does not have its
//! schema's size or CDR header ([`DamageKind::Message`]), a chunk of the chunk index that was
//! not read, and a metadata record of the metadata index that was not read
//! ([`DamageKind::Metadata`], named in [`LogSummary::lost_metadata`], which [`recover`] carries
//! into its output). [`read_log`] and [`recover`] read past damage and report it in
//! [`LogSummary::damage`]; [`for_each_message`] and [`scan_log`], whose callers consume the
//! data, stop at the first damaged part with [`ReadError::Damaged`].
//!
//! The framing is read here rather than through `mcap`'s streaming reader, for speed (a
//! replay reads hundreds of megabytes): a finished file (footer and end magic) mapped whole,
//! any other in large blocks into one buffer (see `map_finished` for why only finished files
//! are mapped), each zstd chunk decompressed at once into one reused buffer, message records
//! taken apart in place (no allocation per message), message indexes only checked for their
//! framing (they are only used to count what a damaged chunk held). Every other record is
//! parsed by `mcap::parse_record`, and chunks of other compressions go through `mcap`'s chunk
//! reader (which checks their CRC), all their records read before any is delivered.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{op, MessageHeader, Record};
use mcap::{McapError, WriteOptions, MAGIC};

use crate::damage::{
    indexed_messages, le_u32, le_u64, read_summary, Known, FOOTER_RECORD_BYTES, MESSAGE_INDEX_ENTRY_BYTES,
    OPCODE_LEN_BYTES,
};
pub use crate::damage::{Damage, DamageKind};
use crc32fast::hash as crc32;

/// Name of the metadata record [`recover`] writes: the source, how it ended, what was dropped.
pub const RECOVER_META: &str = "cbrc-recover";
/// Key of [`RECOVER_META`]: the names of the metadata records the source had lost, one a line.
pub const RECOVER_METADATA_LOST: &str = "metadata_lost";

/// Largest record the reader accepts when the file is smaller (a limit on allocations).
const MAX_RECORD_BYTES: u64 = 256 << 20;

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error (in the message, not a separate cause: printed once).
        error: std::io::Error,
    },
    /// The file is not MCAP (empty, too short, or without the magic at its start).
    #[error("{}: not an MCAP file ({reason})", path.display())]
    NotMcap {
        /// The file.
        path: PathBuf,
        /// What was found.
        reason: String,
    },
    /// The file is MCAP but inconsistent (e.g. a message on a channel never declared).
    #[error("{}: corrupt MCAP: {reason}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// Part of the file is damaged: [`for_each_message`] and [`scan_log`] stop at the first
    /// damaged part (the messages before it were delivered, none of it); [`LogSummary::check_intact`]
    /// lists every part [`read_log`] found.
    #[error("{}: damaged log: {}", path.display(), Damage::list(damage))]
    Damaged {
        /// The file.
        path: PathBuf,
        /// The damaged parts.
        damage: Vec<Damage>,
    },
    /// [`recover`] could not read a single message of a file that had some.
    #[error("{}: unrecoverable: no message could be read ({})", path.display(), Damage::list(damage))]
    Unrecoverable {
        /// The file.
        path: PathBuf,
        /// What was damaged.
        damage: Vec<Damage>,
    },
    /// Writing the recovered file failed.
    #[error("{}: writing recovered MCAP: {reason}", path.display())]
    Write {
        /// The output file.
        path: PathBuf,
        /// The error.
        reason: String,
    },
    /// The visitor given to [`for_each_message`] stopped the read.
    #[error("{0}")]
    Visitor(String),
}

/// How a log ends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LogEnd {
    /// Footer and end magic present: the recorder finished the file.
    Complete,
    /// The file stops early (the recorder was killed or the disk filled up): every message up
    /// to the last complete chunk was read.
    Unfinished {
        /// Where and why the read stopped.
        reason: String,
    },
}

/// One topic (channel) of a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSummary {
    /// The channel's topic (the service name, `cbrc/<instance>/<topic>`).
    pub topic: String,
    /// MCAP channel id.
    pub channel_id: u16,
    /// Schema name (`cbrc/HalSteps`, ...), empty when the channel has no schema.
    pub schema_name: String,
    /// Schema encoding (`ros2msg`).
    pub schema_encoding: String,
    /// Message encoding (`cdr`).
    pub message_encoding: String,
    /// Messages read.
    pub count: u64,
    /// Smallest log time (ns), `None` without messages.
    pub first_log_time: Option<u64>,
    /// Largest log time (ns).
    pub last_log_time: Option<u64>,
    /// Messages whose log time was smaller than the previous one of this topic.
    pub log_time_regressions: u64,
    /// Smallest publish time (ns), `None` without messages.
    pub first_publish_time: Option<u64>,
    /// Largest publish time (ns).
    pub last_publish_time: Option<u64>,
}

impl TopicSummary {
    /// The `(first, last)` receive times (ns) of the topic's messages in a log whose log times
    /// are `stamp`s ([`LogSummary::log_time_is_stamp`]: then the publish times are the receive
    /// times), else its log times.
    pub fn received(&self, stamp: bool) -> Option<(u64, u64)> {
        if stamp {
            self.first_publish_time.zip(self.last_publish_time)
        } else {
            self.first_log_time.zip(self.last_log_time)
        }
    }

    /// The `(first, last)` time stamps (ns) of the topic's messages (their `t_ns`, in a
    /// cbrc-recorder log): the other of the two times ([`Self::received`]).
    pub fn stamped(&self, stamp: bool) -> Option<(u64, u64)> {
        self.received(!stamp)
    }
}

/// What [`read_log`] found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LogSummary {
    /// The file.
    pub path: PathBuf,
    /// Whether the file was finished.
    pub end: LogEnd,
    /// The header's profile.
    pub profile: String,
    /// The header's library (writer) string.
    pub library: String,
    /// Per topic, by topic name.
    pub topics: BTreeMap<String, TopicSummary>,
    /// Metadata records by name (`cbrc-recorder`, `cbrc-recorder-stats`, ...).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Chunk index records of the summary section (0 for an unfinished file, or a damaged
    /// summary).
    pub indexed_chunks: u64,
    /// The message count of the file's summary statistics, when it has them (intact).
    pub summary_message_count: Option<u64>,
    /// The parts that could not be read, in file order (lost channels last); empty for an
    /// intact log. The counts and times above are of what was read.
    pub damage: Vec<Damage>,
    /// Names of the metadata records the file had and that were not read: those of
    /// [`DamageKind::Metadata`] parts, and, in a file [`recover`] wrote, those its source had
    /// lost (its `cbrc-recover` record's `metadata_lost`). A [`crate::META_CONFIG`] here means
    /// the configuration the stack ran with is unknown.
    pub lost_metadata: Vec<String>,
}

impl LogSummary {
    /// Messages read, all topics.
    pub fn message_count(&self) -> u64 {
        self.topics.values().map(|t| t.count).sum()
    }

    /// The topic whose name ends with `/<suffix>` (e.g. `hal/steps`), or is `suffix`.
    pub fn topic(&self, suffix: &str) -> Option<&TopicSummary> {
        self.topics.values().find(|t| t.topic == suffix || t.topic.ends_with(&format!("/{suffix}")))
    }

    /// Whether the log's log times are its messages' own stamps (`t_ns`) and its publish times
    /// the receive times: a cbrc-recorder log written until 2026-12-24, whose start record
    /// ([`crate::META_START`], with the recorder's `recorder_version`) has no
    /// [`crate::META_LOG_TIME`]. Since then the recorder writes the receive time as the log time
    /// (MCAP's "time at which the message was recorded") and the stamp as the publish time.
    /// Other files are taken as MCAP defines the two.
    pub fn log_time_is_stamp(&self) -> bool {
        self.metadata
            .get(crate::META_START)
            .is_some_and(|m| m.contains_key("recorder_version") && !m.contains_key(crate::META_LOG_TIME))
    }

    /// Whether the metadata record `name` was lost (see [`Self::lost_metadata`]).
    pub fn metadata_lost(&self, name: &str) -> bool {
        self.lost_metadata.iter().any(|n| n == name)
    }

    /// Whether part of the file could not be read.
    pub fn is_damaged(&self) -> bool {
        !self.damage.is_empty()
    }

    /// Messages lost to damage: 0 for an intact log; the summary's count minus those read when
    /// the summary is intact; else the sum of the damaged parts' counts when all are known.
    pub fn lost_messages(&self) -> Option<u64> {
        if self.damage.is_empty() {
            return Some(0);
        }
        if let Some(total) = self.summary_message_count {
            return Some(total.saturating_sub(self.message_count()));
        }
        self.damage.iter().filter(|d| d.kind != DamageKind::Summary).map(|d| d.messages).sum()
    }

    /// `Ok` for a log without damage, else [`ReadError::Damaged`] listing every damaged part.
    pub fn check_intact(&self) -> Result<(), ReadError> {
        if self.damage.is_empty() {
            Ok(())
        } else {
            Err(ReadError::Damaged { path: self.path.clone(), damage: self.damage.clone() })
        }
    }
}

/// One message as read from a log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordedMessage<'a> {
    /// The channel's topic.
    pub topic: &'a str,
    /// The channel's schema name.
    pub schema_name: &'a str,
    /// The channel's id (stable for the file: callers may key per-topic state on it).
    pub channel_id: u16,
    /// MCAP sequence (the message's `seq`, low 32 bits).
    pub sequence: u32,
    /// Log time: in a cbrc-recorder log the recorder's receive time (`CLOCK_MONOTONIC` ns); in
    /// one written until 2026-12-24 the message's `t_ns` ([`LogSummary::log_time_is_stamp`]).
    pub log_time: u64,
    /// Publish time: in a cbrc-recorder log the message's `t_ns`; in one written until
    /// 2026-12-24 the receive time.
    pub publish_time: u64,
    /// The record: CDR header + struct bytes (see [`crate::decode`]).
    pub data: &'a [u8],
}

impl RecordedMessage<'_> {
    /// The message's own time stamp, its `t_ns`, which every recorded cbrc message begins with
    /// (`None` for a record too short to hold one): the time to plot or fit a message at, in a
    /// log of either time convention.
    pub fn t_ns(&self) -> Option<u64> {
        let at = crate::wire::CDR_HEADER.len();
        self.data.get(at..at + 8).map(|b| {
            let mut w = [0u8; 8];
            w.copy_from_slice(b);
            u64::from_le_bytes(w)
        })
    }
}

/// Record-level callbacks of a scan.
trait Visitor {
    fn schema(&mut self, _id: u16, _name: &str, _encoding: &str, _data: &[u8]) -> Result<(), ReadError> {
        Ok(())
    }
    fn channel(&mut self, _channel: &mcap::records::Channel, _schema_name: &str) -> Result<(), ReadError> {
        Ok(())
    }
    fn message(&mut self, _header: &MessageHeader, _m: &RecordedMessage<'_>) -> Result<(), ReadError> {
        Ok(())
    }
    fn metadata(&mut self, _metadata: &mcap::records::Metadata) -> Result<(), ReadError> {
        Ok(())
    }
    /// After each record of the file (a chunk with all its messages): the bytes read so far.
    fn position(&mut self, _offset: u64) -> Result<(), ReadError> {
        Ok(())
    }
}

struct Schema {
    name: String,
    encoding: String,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReadError + '_ {
    move |error| ReadError::Io { path: path.to_path_buf(), error }
}

/// What the last bytes of a file say: whether it ends with the MCAP magic, and whether a footer
/// record stands right before it (as a finished writer leaves them).
fn finished_tail(file: &mut File, len: u64) -> std::io::Result<(bool, bool)> {
    if len < (MAGIC.len() * 2) as u64 {
        return Ok((false, false));
    }
    let tail_len = (FOOTER_RECORD_BYTES + MAGIC.len()).min(len as usize);
    let mut tail = vec![0u8; tail_len];
    file.seek(SeekFrom::End(-(tail_len as i64)))?;
    file.read_exact(&mut tail)?;
    file.seek(SeekFrom::Start(0))?;
    let (rest, magic) = tail.split_at(tail_len - MAGIC.len());
    let magic = magic == MAGIC;
    let footer = magic
        && rest.len() == FOOTER_RECORD_BYTES
        && rest[0] == mcap::records::op::FOOTER
        && le_u64(rest, 1) == (FOOTER_RECORD_BYTES - OPCODE_LEN_BYTES) as u64;
    Ok((magic, footer))
}

/// Maps a finished file (footer and end magic present, see [`finished_tail`]) whole, for reading
/// without copies; `None` (read it instead) for any other file, or when mapping fails.
///
/// Only finished files are mapped, because a mapping cannot survive a truncation: reading a
/// page that the file no longer has kills the process with SIGBUS, where `read` would just
/// return less. A file still being written (a running recorder's, or a killed one's) has no
/// footer and is read; a finished file is not written again by the recorder or by `recover`
/// (which writes a new file). The length is checked again once mapped, so a file cut between
/// the check of its end and the mapping is read instead. What remains is another program
/// truncating a finished log while it is read — not something the stack does.
fn map_finished(file: &File, len: u64, footer: bool) -> Option<memmap2::Mmap> {
    if !footer || len == 0 {
        return None;
    }
    let map_len = usize::try_from(len).ok()?;
    // SAFETY: the mapping is only read, through bounds-checked slices, and lives in the
    // `Source` that owns the file. The file is a finished log (see above): nothing of the
    // stack writes or truncates it while it is read, and its length is checked after mapping.
    let map = unsafe { memmap2::MmapOptions::new().len(map_len).map(file) }.ok()?;
    if file.metadata().ok()?.len() != len {
        return None;
    }
    // Read ahead generously and drop the pages behind (a hint; its failure changes nothing).
    let _ = map.advise(memmap2::Advice::Sequential);
    Some(map)
}

/// Bytes asked of the file per read: few, large reads.
const READ_BYTES: usize = 1 << 20;
/// A message record's header: channel id, sequence, log time, publish time.
const MESSAGE_HEADER_BYTES: usize = 2 + 4 + 8 + 8;
/// A chunk record's fixed fields: start and end time, uncompressed size and CRC, the length of
/// the compression name, and (after the name) the compressed size.
const CHUNK_HEADER_BYTES: usize = 8 + 8 + 8 + 4 + 4 + 8;
/// Longest compression name of a chunk the reader looks for when resynchronising.
const MAX_COMPRESSION_NAME_BYTES: usize = 16;
/// Index of "no topic" in the channel table.
const NO_TOPIC: u32 = u32::MAX;

/// Where a [`Source`]'s bytes are.
enum Backing {
    /// The file, read in large blocks into one reused buffer.
    Read { file: File, buf: Vec<u8> },
    /// The whole file, mapped (finished files only: see [`map_finished`]).
    Mapped(memmap2::Mmap),
}

/// The file's bytes, read or mapped; records are borrowed from them.
struct Source {
    backing: Backing,
    start: usize,
    end: usize,
    /// Bytes read from the file so far (the whole file when mapped).
    read: u64,
}

impl Source {
    fn read(file: File) -> Self {
        Self { backing: Backing::Read { file, buf: Vec::new() }, start: 0, end: 0, read: 0 }
    }

    fn mapped(map: memmap2::Mmap) -> Self {
        let len = map.len();
        Self { backing: Backing::Mapped(map), start: 0, end: len, read: len as u64 }
    }

    /// Makes `n` bytes available from `start`; `Ok(false)` when the file ends first.
    fn fill(&mut self, n: usize) -> std::io::Result<bool> {
        if self.end - self.start >= n {
            return Ok(true);
        }
        // A mapped file has all its bytes available already.
        let Backing::Read { file, buf } = &mut self.backing else {
            return Ok(false);
        };
        buf.copy_within(self.start..self.end, 0);
        self.end -= self.start;
        self.start = 0;
        let want = n.max(READ_BYTES);
        if buf.len() < want {
            buf.resize(want, 0);
        }
        while self.end < n {
            match file.read(&mut buf[self.end..]) {
                Ok(0) => return Ok(false),
                Ok(k) => {
                    self.end += k;
                    self.read += k as u64;
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        }
        Ok(true)
    }

    fn bytes(&self) -> &[u8] {
        match &self.backing {
            Backing::Read { buf, .. } => buf,
            Backing::Mapped(map) => map,
        }
    }

    fn available(&self) -> &[u8] {
        &self.bytes()[self.start..self.end]
    }

    fn take(&mut self, n: usize) -> &[u8] {
        let s = self.start;
        self.start += n;
        &self.bytes()[s..s + n]
    }

    /// Passes over `n` available bytes.
    fn skip(&mut self, n: usize) {
        self.start += n.min(self.end - self.start);
    }

    /// File offset of the next unread byte.
    fn offset(&self) -> u64 {
        self.read - (self.end - self.start) as u64
    }
}

/// Checks a message index record's body as `mcap::parse_record` would parse it (a channel id,
/// then entries of 16 bytes, as many as its byte length covers, rounded up), without building
/// it: the reader does not use the indexes, and a log has one per channel and chunk. Returns
/// the number of entries.
fn check_message_index(body: &[u8]) -> Result<u64, String> {
    if body.len() < 6 {
        return Err(format!("message index of {} bytes is shorter than its header", body.len()));
    }
    let entries_len = u64::from(le_u32(body, 2));
    let entries = entries_len.div_ceil(MESSAGE_INDEX_ENTRY_BYTES);
    if entries * MESSAGE_INDEX_ENTRY_BYTES > (body.len() - 6) as u64 {
        return Err(format!("message index entries of {entries_len} bytes overrun the record"));
    }
    Ok(entries)
}

/// Why a scan stopped reading records where it was.
enum Halt {
    /// The bytes stop making sense as records (a cut or partly written file, or damage): the
    /// scan resynchronises after them, or, when nothing readable follows, ends there and the
    /// file is reported unfinished (or not MCAP, before its header).
    Framing(String),
    /// A complete chunk record (its lengths agree) whose content is damaged: what is wrong,
    /// and the time range its header gives. The chunk is skipped.
    BadChunk(String, (u64, u64)),
    /// A record whose lengths fit but which is not what the writer writes there (an unknown
    /// opcode in a file of cbrc-recorder, or another record where the summary's chunk index
    /// has a chunk): skipped whole, as damage.
    BadRecord(String),
    /// An error the caller gets as it is.
    Fatal(ReadError),
}

impl From<ReadError> for Halt {
    fn from(e: ReadError) -> Self {
        Halt::Fatal(e)
    }
}

/// A chunk record's fields, borrowed from its body.
struct ChunkHead<'b> {
    log_time: (u64, u64),
    uncompressed: u64,
    crc: u32,
    compression: &'b [u8],
    data: &'b [u8],
    /// Whether the compressed data ends the record (as every writer leaves it).
    exact: bool,
}

/// Takes a chunk record's body apart; `Err` when its lengths do not agree with each other.
fn chunk_head(body: &[u8]) -> Result<ChunkHead<'_>, String> {
    if body.len() < CHUNK_HEADER_BYTES {
        return Err(format!("a chunk record of {} bytes is shorter than its header", body.len()));
    }
    let name_len = le_u32(body, 28) as usize;
    if name_len > body.len() - CHUNK_HEADER_BYTES {
        return Err(format!("a chunk's compression name of {name_len} bytes overruns it"));
    }
    let compressed = le_u64(body, 32 + name_len);
    let data_start = CHUNK_HEADER_BYTES + name_len;
    if compressed > (body.len() - data_start) as u64 {
        return Err(format!("a chunk's {compressed} compressed bytes overrun it"));
    }
    Ok(ChunkHead {
        log_time: (le_u64(body, 0), le_u64(body, 8)),
        uncompressed: le_u64(body, 16),
        crc: le_u32(body, 24),
        compression: &body[32..32 + name_len],
        data: &body[data_start..data_start + compressed as usize],
        exact: compressed == (body.len() - data_start) as u64,
    })
}

/// A chunk's records, checked.
enum ChunkRecords<'b> {
    /// Uncompressed or zstd: the records' bytes (framing checked).
    Bytes(&'b [u8]),
    /// Another compression, through `mcap`'s chunk reader.
    Parsed(Vec<Record<'static>>),
}

/// Checks the framing of a chunk's decompressed records, and parses those that are not
/// messages, so that delivering them cannot fail half-way.
fn check_records(records: &[u8]) -> Result<(), String> {
    let mut pos = 0;
    while pos < records.len() {
        if records.len() - pos < OPCODE_LEN_BYTES {
            return Err(format!("its records end inside a record header at their byte {pos}"));
        }
        let opcode = records[pos];
        let len = le_u64(records, pos + 1);
        let start = pos + OPCODE_LEN_BYTES;
        if len > (records.len() - start) as u64 {
            return Err(format!("its record 0x{opcode:02x} of {len} bytes at their byte {pos} overruns it"));
        }
        let body = &records[start..start + len as usize];
        if opcode == op::MESSAGE {
            if body.len() < MESSAGE_HEADER_BYTES {
                return Err(format!("its message record of {len} bytes at their byte {pos} is too short"));
            }
        } else if opcode != op::CHUNK {
            mcap::parse_record(opcode, body)
                .map_err(|e| format!("its record 0x{opcode:02x} at their byte {pos} does not parse: {e}"))?;
        }
        pos = start + len as usize;
    }
    Ok(())
}

/// Decompresses a chunk (zstd at once into `buf`, reused) and checks its CRC (when not 0) and
/// its records; `Err` says why its content cannot be read. `crc_written`: the writer always
/// writes chunk CRCs (cbrc-recorder's do), so a CRC field of 0 ("none", in MCAP) is damage
/// unless the content's CRC is 0 indeed.
fn decode_chunk<'b>(
    head: &ChunkHead<'b>,
    body: &'b [u8],
    crc_written: bool,
    limit: usize,
    zstd: &mut Option<zstd::bulk::Decompressor<'static>>,
    buf: &'b mut Vec<u8>,
) -> Result<ChunkRecords<'b>, String> {
    let records: &'b [u8] = match head.compression {
        b"" => {
            if head.uncompressed != head.data.len() as u64 {
                return Err(format!(
                    "an uncompressed chunk of {} bytes, its header says {}",
                    head.data.len(),
                    head.uncompressed
                ));
            }
            head.data
        }
        b"zstd" => {
            let size = usize::try_from(head.uncompressed)
                .ok()
                .filter(|&n| n <= limit)
                .ok_or_else(|| format!("it claims {} uncompressed bytes, more than the limit", head.uncompressed))?;
            if zstd.is_none() {
                *zstd = Some(zstd::bulk::Decompressor::new().map_err(|e| format!("zstd: {e}"))?);
            }
            let Some(dec) = zstd.as_mut() else {
                return Err("zstd decompressor unavailable".into());
            };
            buf.clear();
            buf.reserve(size);
            let n = dec.decompress_to_buffer(head.data, buf).map_err(|e| format!("it does not decompress: {e}"))?;
            if n != size {
                return Err(format!("it decompressed to {n} bytes, its header says {size}"));
            }
            buf
        }
        _ => {
            // Parsed again to own its header; `mcap`'s chunk reader checks the CRC.
            let Ok(Record::Chunk { header, data }) = mcap::parse_record(op::CHUNK, body) else {
                return Err("it does not parse".into());
            };
            let reader = mcap::read::ChunkReader::new(header, &data).map_err(|e| e.to_string())?;
            let records = reader.map(|r| r.map(Record::into_owned)).collect::<Result<Vec<_>, _>>();
            let records = records.map_err(|e| e.to_string())?;
            return Ok(ChunkRecords::Parsed(records));
        }
    };
    if head.crc == 0 && crc_written && crc32(records) != 0 {
        return Err(
            "its CRC field is 0 (none), but this writer always writes one: its content cannot be trusted".into()
        );
    }
    if head.crc != 0 {
        let crc = crc32(records);
        if crc != head.crc {
            return Err(format!("CRC mismatch: its records' CRC-32 is {crc:08x}, its header says {:08x}", head.crc));
        }
    }
    // The framing is checked before any record is delivered, CRC or not: a chunk whose CRC
    // matches can still hold records that do not frame (a writer's bug, or a crafted file), and
    // is then skipped whole as damage rather than delivered in part.
    check_records(records)?;
    Ok(ChunkRecords::Bytes(records))
}

/// Messages on a channel whose declaration was lost (see [`DamageKind::Channel`]).
struct Orphan {
    /// The channel's topic, when its channel record was read (and its schema lost).
    topic: Option<String>,
    count: u64,
    log_time: (u64, u64),
    /// Offset of the record (chunk) of the first one.
    first_at: u64,
    /// Declared nowhere: met in a file without damage, where no part could have held its
    /// channel record.
    nowhere: bool,
}

/// Messages of a topic whose records do not have their schema's size (see
/// [`DamageKind::Message`]).
struct BadMessages {
    count: u64,
    log_time: (u64, u64),
    first_at: u64,
    /// What is wrong with the first one.
    reason: String,
}

/// The expected record length (CDR header + message) of schema `schema_name`, when the
/// reader knows its layout.
fn record_len(schema_name: &str) -> Option<usize> {
    crate::fields::Layout::of(schema_name).ok().map(|l| crate::wire::CDR_HEADER.len() + l.size)
}

/// What a scan has learnt so far.
struct ScanState<'p> {
    path: &'p Path,
    summary: LogSummary,
    schemas: BTreeMap<u16, Schema>,
    /// Channel id → index into `topics` (`NO_TOPIC` when undeclared).
    channel_topic: Vec<u32>,
    topics: Vec<TopicSummary>,
    /// Per entry of `topics`: the record length its schema has (`None`: not checked).
    topic_len: Vec<Option<usize>>,
    /// Messages whose length is not their schema's, by channel.
    bad_messages: BTreeMap<u16, BadMessages>,
    /// Offsets of the chunk records read (or found damaged).
    chunks_seen: BTreeSet<u64>,
    /// Topic name → index into `topics`.
    topic_index: BTreeMap<String, usize>,
    seen_header: bool,
    seen_footer: bool,
    in_summary: bool,
    /// Largest decompressed chunk accepted (a limit on allocations).
    limit: usize,
    /// The summary section, read first (finished files with an intact one).
    known: Option<Known>,
    /// Stop at the first damage ([`ReadError::Damaged`]) instead of reading past it.
    strict: bool,
    /// Channels whose declaration was lost, and their messages.
    orphans: BTreeMap<u16, Orphan>,
    /// The damaged chunk (index into `summary.damage`) whose message index records are being
    /// counted: those that follow it.
    counting: Option<usize>,
    /// Offset of the (outer) record being read.
    record_at: u64,
    /// Where the data section ends: the summary section's start when the footer points at it
    /// (the scan stops there), else the file's length.
    data_end: u64,
    /// Offset of the footer of a finished file.
    footer_at: Option<u64>,
    /// The file's length.
    file_len: u64,
}

impl ScanState<'_> {
    /// Whether the file's writer always writes chunk CRCs: cbrc-recorder, its `recover`
    /// included (the `mcap` writer's default).
    fn crc_written(&self) -> bool {
        self.summary.library.starts_with("cbrc-recorder")
    }

    fn corrupt(&self, reason: String) -> Halt {
        Halt::Fatal(ReadError::Corrupt { path: self.path.to_path_buf(), reason })
    }

    fn parse<'b>(&self, opcode: u8, body: &'b [u8]) -> Result<Record<'b>, Halt> {
        mcap::parse_record(opcode, body).map_err(|e| Halt::Framing(format!("bad record 0x{opcode:02x}: {e}")))
    }

    /// Records a damaged part; in a strict scan, the error that stops it.
    fn damaged(&mut self, damage: Damage) -> Result<usize, ReadError> {
        if self.strict {
            return Err(ReadError::Damaged { path: self.path.to_path_buf(), damage: vec![damage] });
        }
        self.summary.damage.push(damage);
        Ok(self.summary.damage.len() - 1)
    }

    /// One message (the hot path: no parsing beyond its fixed header, no allocation).
    fn message(&mut self, visitor: &mut dyn Visitor, header: MessageHeader, data: &[u8]) -> Result<(), Halt> {
        let index = self.channel_topic.get(usize::from(header.channel_id)).copied().unwrap_or(NO_TOPIC);
        if index == NO_TOPIC {
            return self.undeclared(visitor, header, data);
        }
        let index = index as usize;
        if let Some(n) = self.topic_len[index] {
            if data.len() != n || data[..crate::wire::CDR_HEADER.len()] != crate::wire::CDR_HEADER {
                return self.bad_message(index, header, data.len(), n);
            }
        }
        let t = &self.topics[index];
        let m = RecordedMessage {
            topic: &t.topic,
            schema_name: &t.schema_name,
            channel_id: header.channel_id,
            sequence: header.sequence,
            log_time: header.log_time,
            publish_time: header.publish_time,
            data,
        };
        visitor.message(&header, &m)?;
        let t = &mut self.topics[index];
        if t.last_log_time.is_some_and(|last| header.log_time < last) {
            t.log_time_regressions += 1;
        }
        t.count += 1;
        t.first_log_time = Some(t.first_log_time.map_or(header.log_time, |f| f.min(header.log_time)));
        t.last_log_time = Some(header.log_time.max(t.last_log_time.unwrap_or(0)));
        t.first_publish_time = Some(t.first_publish_time.map_or(header.publish_time, |f| f.min(header.publish_time)));
        t.last_publish_time = Some(header.publish_time.max(t.last_publish_time.unwrap_or(0)));
        Ok(())
    }

    /// A message whose record does not have its schema's length `n` or CDR header: counted as
    /// damage (a strict scan stops), not delivered.
    #[cold]
    fn bad_message(&mut self, index: usize, header: MessageHeader, got: usize, n: usize) -> Result<(), Halt> {
        let t = &self.topics[index];
        let what = if got == n {
            "does not start with the CDR header 00 01 00 00".to_string()
        } else {
            format!("is {got} bytes")
        };
        let reason = format!(
            "{} message {} (log time {} ns): its record {what}, its schema {} has {n} (4 header + message)",
            t.topic, header.sequence, header.log_time, t.schema_name
        );
        let at = self.record_at;
        if self.strict {
            let damage = Damage {
                kind: DamageKind::Message,
                offset: at,
                len: 0,
                reason,
                chunks: None,
                log_time: Some((header.log_time, header.log_time)),
                messages: Some(1),
            };
            return Err(Halt::Fatal(ReadError::Damaged { path: self.path.to_path_buf(), damage: vec![damage] }));
        }
        let b = self.bad_messages.entry(header.channel_id).or_insert(BadMessages {
            count: 0,
            log_time: (header.log_time, header.log_time),
            first_at: at,
            reason,
        });
        b.count += 1;
        b.log_time = (b.log_time.0.min(header.log_time), b.log_time.1.max(header.log_time));
        Ok(())
    }

    /// A message on a channel not declared (yet): declared from the summary section if it
    /// repeats it (its record was in a damaged part), counted as lost if its declaration was
    /// lost otherwise; in a file without damage, refused by a strict scan and counted as
    /// damage (declared nowhere) by the others.
    #[cold]
    fn undeclared(&mut self, visitor: &mut dyn Visitor, header: MessageHeader, data: &[u8]) -> Result<(), Halt> {
        let id = header.channel_id;
        if !self.orphans.contains_key(&id) && self.declare_known(visitor, id)? {
            return self.message(visitor, header, data);
        }
        let nowhere = self.summary.damage.is_empty();
        if nowhere && self.strict && !self.orphans.contains_key(&id) {
            return Err(self.corrupt(format!("message on undeclared channel {id}")));
        }
        let at = self.record_at;
        let o = self.orphans.entry(id).or_insert(Orphan {
            topic: None,
            count: 0,
            log_time: (header.log_time, header.log_time),
            first_at: at,
            nowhere,
        });
        o.count += 1;
        o.log_time = (o.log_time.0.min(header.log_time), o.log_time.1.max(header.log_time));
        Ok(())
    }

    /// Declares channel `id` (and its schema) from the summary section; `false` when the
    /// summary does not have them.
    fn declare_known(&mut self, visitor: &mut dyn Visitor, id: u16) -> Result<bool, Halt> {
        let Some(known) = &self.known else { return Ok(false) };
        let Some(c) = known.channels.get(&id).cloned() else { return Ok(false) };
        if c.schema_id != 0 && !self.schemas.contains_key(&c.schema_id) {
            let Some(s) = known.schemas.get(&c.schema_id) else { return Ok(false) };
            visitor.schema(c.schema_id, &s.name, &s.encoding, &s.data)?;
            self.schemas.insert(c.schema_id, Schema { name: s.name.clone(), encoding: s.encoding.clone() });
        }
        self.declare_channel(visitor, c)?;
        Ok(true)
    }

    /// A channel record of the data section (the first one of its id).
    fn declare_channel(&mut self, visitor: &mut dyn Visitor, c: mcap::records::Channel) -> Result<(), Halt> {
        if c.schema_id != 0 && !self.schemas.contains_key(&c.schema_id) {
            let known = self.known.as_ref().and_then(|k| k.schemas.get(&c.schema_id));
            if let Some(s) = known {
                visitor.schema(c.schema_id, &s.name, &s.encoding, &s.data)?;
                self.schemas.insert(c.schema_id, Schema { name: s.name.clone(), encoding: s.encoding.clone() });
            } else if !self.summary.damage.is_empty() {
                // Its schema was in a damaged part: its messages cannot be read.
                let at = self.record_at;
                self.orphans
                    .entry(c.id)
                    .or_insert(Orphan { topic: None, count: 0, log_time: (0, 0), first_at: at, nowhere: false })
                    .topic = Some(format!("{}, schema {}", c.topic, c.schema_id));
                return Ok(());
            } else {
                return Err(
                    self.corrupt(format!("channel {} ({}) names unknown schema {}", c.id, c.topic, c.schema_id))
                );
            }
        }
        let schema = self.schemas.get(&c.schema_id);
        let schema_name = schema.map(|s| s.name.clone()).unwrap_or_default();
        visitor.channel(&c, &schema_name)?;
        let expected_len = record_len(&schema_name);
        let t = TopicSummary {
            topic: c.topic.clone(),
            channel_id: c.id,
            schema_name,
            schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
            message_encoding: c.message_encoding.clone(),
            count: 0,
            first_log_time: None,
            last_log_time: None,
            log_time_regressions: 0,
            first_publish_time: None,
            last_publish_time: None,
        };
        // A second channel of the same topic starts the topic's summary afresh.
        let index = match self.topic_index.get(&c.topic) {
            Some(&i) => {
                self.topics[i] = t;
                i
            }
            None => {
                self.topics.push(t);
                self.topic_len.push(None);
                self.topic_index.insert(c.topic, self.topics.len() - 1);
                self.topics.len() - 1
            }
        };
        self.topic_len[index] = expected_len;
        self.channel_topic[usize::from(c.id)] = index as u32;
        Ok(())
    }

    /// A message record's body.
    fn message_record(&mut self, visitor: &mut dyn Visitor, body: &[u8]) -> Result<(), Halt> {
        if body.len() < MESSAGE_HEADER_BYTES {
            return Err(Halt::Framing(format!("a message record of {} bytes is too short", body.len())));
        }
        let header = MessageHeader {
            channel_id: u16::from_le_bytes([body[0], body[1]]),
            sequence: le_u32(body, 2),
            log_time: le_u64(body, 6),
            publish_time: le_u64(body, 14),
        };
        self.message(visitor, header, &body[MESSAGE_HEADER_BYTES..])
    }

    /// Any record but a chunk (a chunk inside a chunk is ignored, as the MCAP readers do).
    /// Returns whether the scan goes on (it stops after the footer).
    fn record(&mut self, visitor: &mut dyn Visitor, record: Record<'_>) -> Result<bool, Halt> {
        match record {
            Record::Header(h) => {
                self.seen_header = true;
                self.summary.profile = h.profile;
                self.summary.library = h.library;
            }
            // The summary section repeats schemas and channels: the first ones count.
            Record::Schema { header, data } if !self.in_summary && !self.schemas.contains_key(&header.id) => {
                visitor.schema(header.id, &header.name, &header.encoding, &data)?;
                self.schemas.insert(header.id, Schema { name: header.name, encoding: header.encoding });
            }
            Record::Channel(c)
                if !self.in_summary
                    && self.channel_topic[usize::from(c.id)] == NO_TOPIC
                    && !self.orphans.contains_key(&c.id) =>
            {
                self.declare_channel(visitor, c)?
            }
            Record::Message { header, data } => self.message(visitor, header, &data)?,
            Record::Metadata(m) if !self.in_summary => {
                if m.name == RECOVER_META {
                    // What the file's source had lost, carried into every recovered copy.
                    let lost = m.metadata.get(RECOVER_METADATA_LOST).map_or("", String::as_str);
                    for name in lost.split('\n').filter(|n| !n.is_empty()) {
                        if !self.summary.lost_metadata.iter().any(|l| l == name) {
                            self.summary.lost_metadata.push(name.to_string());
                        }
                    }
                }
                visitor.metadata(&m)?;
                self.summary.metadata.insert(m.name, m.metadata);
            }
            // Read here when the summary section was not read first.
            Record::ChunkIndex(_) if self.known.is_none() => self.summary.indexed_chunks += 1,
            Record::Statistics(s) if self.known.is_none() => self.summary.summary_message_count = Some(s.message_count),
            Record::DataEnd(_) => self.in_summary = true,
            Record::Footer(_) => {
                self.seen_footer = true;
                return Ok(false);
            }
            _ => {}
        }
        Ok(true)
    }

    /// The records of one chunk, decompressed and checked by [`check_records`].
    fn chunk_records(&mut self, visitor: &mut dyn Visitor, records: &[u8]) -> Result<(), Halt> {
        let mut pos = 0;
        while pos < records.len() {
            if records.len() - pos < OPCODE_LEN_BYTES {
                return Err(self.corrupt("a chunk ends inside a record's opcode and length".into()));
            }
            let opcode = records[pos];
            let len = le_u64(records, pos + 1);
            let start = pos + OPCODE_LEN_BYTES;
            if len > (records.len() - start) as u64 {
                return Err(self.corrupt(format!("a record of {len} bytes overruns its chunk")));
            }
            let body = &records[start..start + len as usize];
            pos = start + len as usize;
            if opcode == op::MESSAGE {
                self.message_record(visitor, body)?;
            } else if opcode != op::CHUNK {
                let record = self.parse(opcode, body)?;
                self.record(visitor, record)?;
            }
        }
        Ok(())
    }

    /// A chunk record's body: its records, once its CRC and framing are checked.
    fn chunk(
        &mut self,
        visitor: &mut dyn Visitor,
        body: &[u8],
        zstd: &mut Option<zstd::bulk::Decompressor<'static>>,
        buf: &mut Vec<u8>,
    ) -> Result<(), Halt> {
        let head = chunk_head(body).map_err(Halt::Framing)?;
        match decode_chunk(&head, body, self.crc_written(), self.limit, zstd, buf) {
            Ok(ChunkRecords::Bytes(records)) => self.chunk_records(visitor, records),
            Ok(ChunkRecords::Parsed(records)) => {
                for record in records {
                    if !matches!(record, Record::Chunk { .. }) {
                        self.record(visitor, record)?;
                    }
                }
                Ok(())
            }
            Err(reason) => Err(Halt::BadChunk(reason, head.log_time)),
        }
    }

    /// Whether a chunk record that verifies starts at `src`'s position and ends before `limit`:
    /// its lengths agree (exactly, as writers leave them), its compression is one the reader
    /// knows, and its content decompresses, matches its CRC and frames.
    fn probe_chunk(
        &self,
        src: &mut Source,
        limit: u64,
        zstd: &mut Option<zstd::bulk::Decompressor<'static>>,
        buf: &mut Vec<u8>,
    ) -> std::io::Result<bool> {
        let room = limit.saturating_sub(src.offset() + OPCODE_LEN_BYTES as u64).min(MAX_RECORD_BYTES);
        if !src.fill(OPCODE_LEN_BYTES + CHUNK_HEADER_BYTES)? {
            return Ok(false);
        }
        let a = src.available();
        let (rlen, name_len) = (le_u64(a, 1), le_u32(a, OPCODE_LEN_BYTES + 28) as usize);
        if a[0] != op::CHUNK
            || rlen > room
            || rlen < CHUNK_HEADER_BYTES as u64
            || name_len > MAX_COMPRESSION_NAME_BYTES
            || le_u64(a, OPCODE_LEN_BYTES) > le_u64(a, OPCODE_LEN_BYTES + 8)
        {
            return Ok(false);
        }
        if !src.fill(OPCODE_LEN_BYTES + CHUNK_HEADER_BYTES + name_len)? {
            return Ok(false);
        }
        let compressed = le_u64(src.available(), OPCODE_LEN_BYTES + 32 + name_len);
        if compressed != rlen - (CHUNK_HEADER_BYTES + name_len) as u64 {
            return Ok(false);
        }
        let total = OPCODE_LEN_BYTES + rlen as usize;
        if !src.fill(total)? {
            return Ok(false);
        }
        let body = &src.available()[OPCODE_LEN_BYTES..total];
        let Ok(head) = chunk_head(body) else { return Ok(false) };
        let known = matches!(head.compression, b"" | b"zstd" | b"lz4");
        Ok(known && head.exact && decode_chunk(&head, body, self.crc_written(), self.limit, zstd, buf).is_ok())
    }

    /// After bytes that are not a record (at `src`'s position): moves `src` to where records
    /// resume and returns its offset — the next chunk record that verifies
    /// ([`Self::probe_chunk`]), or the summary section or footer of a finished file, whichever
    /// comes first. `None`, with `src` at the end, when nothing readable follows: the unfinished
    /// tail of a file being written or cut short.
    fn resync(
        &self,
        src: &mut Source,
        zstd: &mut Option<zstd::bulk::Decompressor<'static>>,
        buf: &mut Vec<u8>,
    ) -> std::io::Result<Option<u64>> {
        let from = src.offset();
        let len = self.file_len;
        let bound = [Some(self.data_end).filter(|&e| e < len), self.footer_at]
            .into_iter()
            .flatten()
            .filter(|&b| b > from)
            .min();
        let limit = bound.unwrap_or(len);
        src.skip(1);
        loop {
            let off = src.offset();
            if off >= limit {
                return Ok(bound.filter(|_| off == limit));
            }
            let want = usize::try_from(limit - off).unwrap_or(usize::MAX).min(READ_BYTES);
            src.fill(want)?;
            let n = src.available().len().min(want);
            if n == 0 {
                return Ok(None);
            }
            match src.available()[..n].iter().position(|&b| b == op::CHUNK) {
                None => src.skip(n),
                Some(i) => {
                    src.skip(i);
                    if self.probe_chunk(src, limit, zstd, buf)? {
                        return Ok(Some(src.offset()));
                    }
                    src.skip(1);
                }
            }
        }
    }
}

fn scan(path: &Path, visitor: &mut dyn Visitor, strict: bool) -> Result<LogSummary, ReadError> {
    scan_with(path, visitor, true, strict)
}

/// [`scan`], mapping a finished file if `allow_map` (the tests compare both ways).
fn scan_with(path: &Path, visitor: &mut dyn Visitor, allow_map: bool, strict: bool) -> Result<LogSummary, ReadError> {
    let mut file = File::open(path).map_err(io_err(path))?;
    let len = file.metadata().map_err(io_err(path))?.len();
    if len < MAGIC.len() as u64 {
        return Err(ReadError::NotMcap { path: path.to_path_buf(), reason: format!("{len} bytes") });
    }
    let (magic_at_end, footer_at_end) = finished_tail(&mut file, len).map_err(io_err(path))?;
    let end = if footer_at_end { Some(read_summary(&mut file, len).map_err(io_err(path))?) } else { None };
    let mut src = match map_finished(&file, len, footer_at_end && allow_map) {
        Some(map) => Source::mapped(map),
        None => Source::read(file),
    };
    let mut st = ScanState {
        path,
        summary: LogSummary {
            path: path.to_path_buf(),
            end: LogEnd::Complete,
            profile: String::new(),
            library: String::new(),
            topics: BTreeMap::new(),
            metadata: BTreeMap::new(),
            indexed_chunks: 0,
            summary_message_count: None,
            damage: Vec::new(),
            lost_metadata: Vec::new(),
        },
        schemas: BTreeMap::new(),
        channel_topic: vec![NO_TOPIC; usize::from(u16::MAX) + 1],
        topics: Vec::new(),
        topic_len: Vec::new(),
        bad_messages: BTreeMap::new(),
        chunks_seen: BTreeSet::new(),
        topic_index: BTreeMap::new(),
        seen_header: false,
        seen_footer: false,
        in_summary: false,
        // Chunks are decompressed and may be larger than the file: the limit only stops a
        // corrupt length (such as the placeholder of a chunk being written) from making the
        // reader allocate without bound.
        limit: usize::try_from(len.max(MAX_RECORD_BYTES)).unwrap_or(usize::MAX),
        known: None,
        strict,
        orphans: BTreeMap::new(),
        counting: None,
        record_at: 0,
        data_end: len,
        footer_at: None,
        file_len: len,
    };
    if let Some(end) = end {
        st.footer_at = Some(end.footer_at);
        st.data_end = end.data_end.unwrap_or(len);
        if let Some(known) = &end.known {
            st.summary.indexed_chunks = known.chunks.len() as u64;
            st.summary.summary_message_count = known.message_count;
        }
        st.known = end.known;
        if let Some(d) = end.damage {
            st.damaged(d)?;
        }
    }
    if !src.fill(MAGIC.len()).map_err(io_err(path))? || src.take(MAGIC.len()) != MAGIC {
        return Err(ReadError::NotMcap { path: path.to_path_buf(), reason: "no MCAP magic at the start".into() });
    }
    let mut zstd = None;
    let mut chunk_buf = Vec::new();
    // Where the records stopped, when the rest of an unfinished file is not readable.
    let mut tail_at = None;
    let halt = loop {
        let offset = src.offset();
        st.record_at = offset;
        if offset >= st.data_end && st.data_end < len {
            // The summary section, read first.
            st.seen_footer = true;
            if let Err(e) = visitor.position(len) {
                break Some(Halt::Fatal(e));
            }
            break None;
        }
        let step = match src.fill(OPCODE_LEN_BYTES) {
            Ok(true) => st.next_record(visitor, &mut src, &mut zstd, &mut chunk_buf),
            Ok(false) if src.available().is_empty() => break None,
            Ok(false) => Err(Halt::Framing("the file ends inside a record's opcode and length".into())),
            Err(e) => break Some(Halt::Fatal(io_err(path)(e))),
        };
        match step {
            Ok(true) => {}
            Ok(false) => break None,
            Err(Halt::Fatal(e)) => break Some(Halt::Fatal(e)),
            Err(Halt::BadChunk(reason, log_time)) => {
                // Its lengths agree: skip it whole (the records after it are read as usual).
                let total = OPCODE_LEN_BYTES + le_u64(src.available(), 1) as usize;
                let damage = Damage {
                    kind: DamageKind::Chunk,
                    offset,
                    len: total as u64,
                    reason,
                    chunks: Some(1),
                    // A chunk without messages has times 0..0.
                    log_time: Some(log_time).filter(|&t| t != (0, 0)),
                    messages: None,
                };
                match st.damaged(damage) {
                    Ok(i) => st.counting = Some(i),
                    Err(e) => break Some(Halt::Fatal(e)),
                }
                src.skip(total);
            }
            Err(Halt::BadRecord(reason)) => {
                let total = OPCODE_LEN_BYTES + le_u64(src.available(), 1) as usize;
                let indexed = st.known.as_ref().and_then(|k| k.chunks.get(&offset));
                let damage = Damage {
                    kind: if indexed.is_some() { DamageKind::Chunk } else { DamageKind::Bytes },
                    offset,
                    len: total as u64,
                    reason,
                    chunks: Some(u64::from(indexed.is_some())),
                    log_time: indexed.map(|c| (c.message_start_time, c.message_end_time)),
                    messages: None,
                };
                match st.damaged(damage) {
                    Ok(i) => st.counting = Some(i),
                    Err(e) => break Some(Halt::Fatal(e)),
                }
                src.skip(total);
            }
            Err(Halt::Framing(reason)) if !st.seen_header => break Some(Halt::Framing(reason)),
            Err(Halt::Framing(reason)) => match st.resync(&mut src, &mut zstd, &mut chunk_buf) {
                Err(e) => break Some(Halt::Fatal(io_err(path)(e))),
                // Nothing readable after: the tail of an unfinished file.
                Ok(None) => {
                    tail_at = Some(offset);
                    break Some(Halt::Framing(reason));
                }
                Ok(Some(next)) => {
                    let damage = Damage {
                        kind: DamageKind::Bytes,
                        offset,
                        len: next - offset,
                        reason: format!("not records ({reason}) up to the next record that verifies"),
                        chunks: None,
                        log_time: None,
                        messages: None,
                    };
                    if let Err(e) = st.damaged(damage) {
                        break Some(Halt::Fatal(e));
                    }
                    st.counting = None;
                }
            },
        }
        if let Err(e) = visitor.position(src.offset()) {
            break Some(Halt::Fatal(e));
        }
    };
    let offset = tail_at.unwrap_or_else(|| src.offset());
    match halt {
        None => {}
        Some(Halt::Fatal(e)) => return Err(e),
        Some(Halt::Framing(reason)) if !st.seen_header => {
            return Err(ReadError::NotMcap { path: path.to_path_buf(), reason });
        }
        Some(Halt::Framing(reason) | Halt::BadChunk(reason, _) | Halt::BadRecord(reason)) => {
            st.summary.end = LogEnd::Unfinished {
                reason: format!(
                    "read stopped after {offset} of {len} bytes: {reason} (the rest is a partly written chunk or record)"
                ),
            };
        }
    }
    if !st.seen_header {
        return Err(ReadError::NotMcap { path: path.to_path_buf(), reason: "no header record".into() });
    }
    if matches!(st.summary.end, LogEnd::Complete) && !(st.seen_footer && magic_at_end) {
        st.summary.end = LogEnd::Unfinished {
            reason: if st.seen_footer {
                "footer present but no end magic".into()
            } else {
                format!("no footer after {offset} bytes: the writer did not finish (killed?)")
            },
        };
    }
    st.check_against_summary()?;
    st.account_for_damage(visitor)?;
    let mut summary = st.summary;
    for t in st.topics {
        summary.topics.insert(t.topic.clone(), t);
    }
    Ok(summary)
}

impl ScanState<'_> {
    /// Reads the record at `src`'s position (its opcode and length available) and passes over
    /// it; on `Err`, `src` is still at its start. `Ok(false)` after the footer.
    fn next_record(
        &mut self,
        visitor: &mut dyn Visitor,
        src: &mut Source,
        zstd: &mut Option<zstd::bulk::Decompressor<'static>>,
        buf: &mut Vec<u8>,
    ) -> Result<bool, Halt> {
        let offset = src.offset();
        let head = src.available();
        let opcode = head[0];
        let rlen = le_u64(head, 1);
        // Records of the data section end where the summary section starts.
        let room = self.data_end.saturating_sub(offset + OPCODE_LEN_BYTES as u64);
        if opcode == 0 {
            return Err(Halt::Framing(format!("no record at offset {offset} (opcode 0x00)")));
        }
        if rlen > room {
            let end =
                if self.data_end < self.file_len { "the start of the summary section" } else { "the end of the file" };
            return Err(Halt::Framing(format!(
                "record 0x{opcode:02x} of {rlen} bytes at offset {offset} runs past {end}"
            )));
        }
        let total = OPCODE_LEN_BYTES + rlen as usize;
        match src.fill(total) {
            Ok(true) => {}
            Ok(false) => return Err(Halt::Framing("the file ends inside a record".into())),
            Err(e) => return Err(Halt::Fatal(io_err(self.path)(e))),
        }
        let indexed_chunk = self.known.as_ref().is_some_and(|k| k.chunks.contains_key(&offset));
        if opcode != op::CHUNK && indexed_chunk {
            return Err(Halt::BadRecord(format!(
                "a record of opcode 0x{opcode:02x} ({rlen} bytes) where the summary's chunk index has a chunk \
                 (opcode 0x06)"
            )));
        }
        if opcode > op::DATA_END && self.crc_written() {
            return Err(Halt::BadRecord(format!(
                "a record of unknown opcode 0x{opcode:02x} ({rlen} bytes), which this writer never writes"
            )));
        }
        let body = &src.available()[OPCODE_LEN_BYTES..total];
        let go = match opcode {
            op::CHUNK => {
                self.chunks_seen.insert(offset);
                self.counting = None;
                self.chunk(visitor, body, zstd, buf).map(|()| true)
            }
            op::MESSAGE_INDEX => {
                let entries = check_message_index(body).map_err(|e| Halt::Framing(format!("bad record 0x07: {e}")))?;
                // After a damaged chunk, its message indexes say how many messages it held.
                if let Some(d) = self.counting.and_then(|i| self.summary.damage.get_mut(i)) {
                    d.messages = Some(d.messages.unwrap_or(0) + entries);
                }
                Ok(true)
            }
            _ => {
                self.counting = None;
                if opcode == op::MESSAGE {
                    self.message_record(visitor, body).map(|()| true)
                } else {
                    let record = self.parse(opcode, body)?;
                    self.record(visitor, record)
                }
            }
        }?;
        src.skip(total);
        Ok(go)
    }

    /// At the end of a scan: turns the messages of the wrong size into damage, and checks what
    /// was read against the summary section's indexes — a chunk the chunk index has and that
    /// was not read (nor is within a damaged part), a metadata record the metadata index has and
    /// that was not read, are damage (a strict scan stops at the first).
    fn check_against_summary(&mut self) -> Result<(), ReadError> {
        for (id, b) in std::mem::take(&mut self.bad_messages) {
            let topic = self.channel_topic[usize::from(id)];
            let topic = self.topics.get(topic as usize).map_or("?", |t| t.topic.as_str());
            let damage = Damage {
                kind: DamageKind::Message,
                offset: b.first_at,
                len: 0,
                reason: format!(
                    "{} message{} of {topic} whose record{} not what its schema says (the first: {})",
                    b.count,
                    if b.count == 1 { "" } else { "s" },
                    if b.count == 1 { " is" } else { "s are" },
                    b.reason
                ),
                chunks: None,
                log_time: Some(b.log_time),
                messages: Some(b.count),
            };
            self.damaged(damage)?;
        }
        let Some(known) = &self.known else { return Ok(()) };
        let covered = |damage: &[Damage], at: u64| {
            damage.iter().any(|d| {
                matches!(d.kind, DamageKind::Chunk | DamageKind::Bytes) && (d.offset..d.offset + d.len).contains(&at)
            })
        };
        let mut found = Vec::new();
        for (&at, c) in &known.chunks {
            if !self.chunks_seen.contains(&at) && !covered(&self.summary.damage, at) {
                found.push(Damage {
                    kind: DamageKind::Chunk,
                    offset: at,
                    len: c.chunk_length,
                    reason: "the summary's chunk index has a chunk here, which was not read as one".into(),
                    chunks: Some(1),
                    log_time: Some((c.message_start_time, c.message_end_time)),
                    messages: None,
                });
            }
        }
        for (at, len, name) in &known.metadata {
            if !self.summary.metadata.contains_key(name) {
                found.push(Damage {
                    kind: DamageKind::Metadata,
                    offset: *at,
                    len: *len,
                    reason: format!("\"{name}\", which the summary's metadata index lists, could not be read"),
                    chunks: None,
                    log_time: None,
                    messages: Some(0),
                });
                if !self.summary.lost_metadata.contains(name) {
                    self.summary.lost_metadata.push(name.clone());
                }
            }
        }
        for d in found {
            self.damaged(d)?;
        }
        Ok(())
    }

    /// At the end of a scan that met damage: declares the channels the summary repeats that
    /// were not seen (their records were lost: the topics are listed, with no messages), turns
    /// the lost channels into damage, completes each damaged part with what the summary's chunk
    /// index says of it (chunks, times, message counts), and sorts them.
    fn account_for_damage(&mut self, visitor: &mut dyn Visitor) -> Result<(), ReadError> {
        if self.summary.damage.is_empty() && self.orphans.is_empty() {
            return Ok(());
        }
        let unseen: Vec<u16> = self.known.as_ref().map_or(Vec::new(), |k| {
            k.channels
                .keys()
                .copied()
                .filter(|&id| self.channel_topic[usize::from(id)] == NO_TOPIC && !self.orphans.contains_key(&id))
                .collect()
        });
        for id in unseen {
            match self.declare_known(visitor, id) {
                Ok(_) => {}
                Err(Halt::Fatal(e)) => return Err(e),
                Err(Halt::Framing(reason) | Halt::BadChunk(reason, _) | Halt::BadRecord(reason)) => {
                    return Err(ReadError::Corrupt { path: self.path.to_path_buf(), reason });
                }
            }
        }
        for (id, o) in std::mem::take(&mut self.orphans) {
            let reason = match &o.topic {
                Some(topic) => {
                    format!("channel {id} ({topic}): its schema record was in a damaged part and no intact summary repeats it")
                }
                None if o.nowhere => format!(
                    "channel {id}: declared nowhere (no channel record before its messages, none in the summary), its messages cannot be read"
                ),
                None => {
                    format!("channel {id}: its channel record was in a damaged part and no intact summary repeats it")
                }
            };
            self.summary.damage.push(Damage {
                kind: DamageKind::Channel,
                offset: o.first_at,
                len: 0,
                reason,
                chunks: None,
                log_time: (o.count > 0).then_some(o.log_time),
                messages: Some(o.count),
            });
        }
        if let Some(known) = &self.known {
            let mut file = File::open(self.path).ok();
            // A chunk without message index records has no messages, if the writer wrote them.
            let indexes_written = known.chunks.values().any(|c| !c.message_index_offsets.is_empty());
            for d in &mut self.summary.damage {
                if !matches!(d.kind, DamageKind::Chunk | DamageKind::Bytes) {
                    continue;
                }
                let lost: Vec<_> = known.chunks.range(d.offset..d.offset + d.len).map(|(_, c)| c).collect();
                if d.kind == DamageKind::Bytes {
                    d.chunks = Some(lost.len() as u64);
                }
                let counts: Vec<Option<u64>> = lost
                    .iter()
                    .map(|c| match file.as_mut() {
                        _ if c.message_index_offsets.is_empty() && indexes_written => Some(0),
                        Some(f) => indexed_messages(f, c),
                        None => None,
                    })
                    .collect();
                if d.messages.is_none() {
                    d.messages = counts.iter().copied().sum();
                }
                // The times of the chunks that had messages.
                let times: Vec<(u64, u64)> = lost
                    .iter()
                    .zip(&counts)
                    .filter(|(_, n)| **n != Some(0))
                    .map(|(c, _)| (c.message_start_time, c.message_end_time))
                    .collect();
                d.log_time = times.iter().map(|t| t.0).min().zip(times.iter().map(|t| t.1).max());
            }
            // With the statistics intact, the one part whose count is unknown lost the rest.
            let unknown: Vec<usize> = (0..self.summary.damage.len())
                .filter(|&i| {
                    self.summary.damage[i].kind != DamageKind::Summary && self.summary.damage[i].messages.is_none()
                })
                .collect();
            if let (Some(total), [i]) = (self.summary.summary_message_count, unknown.as_slice()) {
                let read: u64 = self.topics.iter().map(|t| t.count).sum();
                let counted: u64 = self.summary.damage.iter().filter_map(|d| d.messages).sum();
                self.summary.damage[*i].messages = total.checked_sub(read + counted);
            }
        }
        self.summary.damage.sort_by_key(|d| (d.kind == DamageKind::Channel, d.offset));
        Ok(())
    }
}

struct NoOp;
impl Visitor for NoOp {}

/// Reads a log: counts and times per topic, schemas and encodings, metadata, whether the file
/// was finished, and the parts that are damaged ([`LogSummary::damage`]: read past, not
/// counted). An unfinished file is read up to its last complete chunk.
pub fn read_log(path: impl AsRef<Path>) -> Result<LogSummary, ReadError> {
    scan(path.as_ref(), &mut NoOp, false)
}

struct Each<F>(F);
impl<F: FnMut(&RecordedMessage<'_>) -> Result<(), String>> Visitor for Each<F> {
    fn message(&mut self, _header: &MessageHeader, m: &RecordedMessage<'_>) -> Result<(), ReadError> {
        (self.0)(m).map_err(ReadError::Visitor)
    }
}

/// What [`scan_log`] reports to its caller, in file order. An `Err` from any method stops the
/// read with [`ReadError::Visitor`].
pub trait LogVisitor {
    /// A channel of the data section, declared before its first message: its id, topic and
    /// schema name (empty without a schema).
    fn channel(&mut self, _id: u16, _topic: &str, _schema_name: &str) -> Result<(), String> {
        Ok(())
    }
    /// A metadata record of the data section.
    fn metadata(&mut self, _name: &str, _values: &BTreeMap<String, String>) -> Result<(), String> {
        Ok(())
    }
    /// One message.
    fn message(&mut self, m: &RecordedMessage<'_>) -> Result<(), String>;
    /// After each record of the file (a chunk is one, with all its messages): the bytes of the
    /// file read so far.
    fn position(&mut self, _offset: u64) -> Result<(), String> {
        Ok(())
    }
}

struct Public<'v, V: ?Sized>(&'v mut V);
impl<V: LogVisitor + ?Sized> Visitor for Public<'_, V> {
    fn channel(&mut self, c: &mcap::records::Channel, schema_name: &str) -> Result<(), ReadError> {
        self.0.channel(c.id, &c.topic, schema_name).map_err(ReadError::Visitor)
    }
    fn message(&mut self, _header: &MessageHeader, m: &RecordedMessage<'_>) -> Result<(), ReadError> {
        self.0.message(m).map_err(ReadError::Visitor)
    }
    fn metadata(&mut self, metadata: &mcap::records::Metadata) -> Result<(), ReadError> {
        self.0.metadata(&metadata.name, &metadata.metadata).map_err(ReadError::Visitor)
    }
    fn position(&mut self, offset: u64) -> Result<(), ReadError> {
        self.0.position(offset).map_err(ReadError::Visitor)
    }
}

/// Reads the log once, telling `visitor` its channels, metadata and messages in file order,
/// and returns what [`read_log`] returns. Stops with [`ReadError::Damaged`] at the first
/// damaged part: nothing of it reaches `visitor`.
pub fn scan_log<V: LogVisitor + ?Sized>(path: impl AsRef<Path>, visitor: &mut V) -> Result<LogSummary, ReadError> {
    scan(path.as_ref(), &mut Public(visitor), true)
}

/// Calls `f` with every message of the log in file order (as [`read_log`], which it returns);
/// an `Err` from `f` stops the read with [`ReadError::Visitor`], the first damaged part with
/// [`ReadError::Damaged`].
pub fn for_each_message<F>(path: impl AsRef<Path>, f: F) -> Result<LogSummary, ReadError>
where
    F: FnMut(&RecordedMessage<'_>) -> Result<(), String>,
{
    scan(path.as_ref(), &mut Each(f), true)
}

struct Rewrite {
    out: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
}

impl Rewrite {
    fn err(&self, e: McapError) -> ReadError {
        let reason = match e {
            McapError::Io(io) => io.to_string(),
            e => e.to_string(),
        };
        ReadError::Write { path: self.out.clone(), reason }
    }
}

impl Visitor for Rewrite {
    fn schema(&mut self, id: u16, name: &str, encoding: &str, data: &[u8]) -> Result<(), ReadError> {
        if id == 0 {
            return Ok(());
        }
        self.w.add_schema_with_id(id, name, encoding, data).map(|_| ()).map_err(|e| self.err(e))
    }
    fn channel(&mut self, c: &mcap::records::Channel, _schema_name: &str) -> Result<(), ReadError> {
        self.w
            .add_channel_with_id(c.id, c.schema_id, &c.topic, &c.message_encoding, &c.metadata)
            .map(|_| ())
            .map_err(|e| self.err(e))
    }
    fn message(&mut self, header: &MessageHeader, m: &RecordedMessage<'_>) -> Result<(), ReadError> {
        self.w.write_to_known_channel(header, m.data).map_err(|e| self.err(e))
    }
    fn metadata(&mut self, metadata: &mcap::records::Metadata) -> Result<(), ReadError> {
        self.w.write_metadata(metadata).map_err(|e| self.err(e))
    }
}

/// Rewrites the log `src` (unfinished or damaged) into `dst` (which must not exist) with every
/// message that can be read — every message of every intact chunk — its schemas, channels
/// and metadata, and a summary and index; returns what was read from `src`, whose
/// [`LogSummary::damage`] says what was dropped (also recorded in `dst`'s `cbrc-recover`
/// metadata). `dst` then opens with indexed readers. A damaged file of which no message can be
/// read gives [`ReadError::Unrecoverable`], and no `dst`.
pub fn recover(src: impl AsRef<Path>, dst: impl AsRef<Path>) -> Result<LogSummary, ReadError> {
    let (src, dst) = (src.as_ref(), dst.as_ref());
    let file = File::options().write(true).create_new(true).open(dst).map_err(io_err(dst))?;
    let w = WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(crate::writer::ZSTD_LEVEL_FAST_1)
        .compression_threads(0)
        .library(concat!("cbrc-recorder recover ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(|e| ReadError::Write { path: dst.to_path_buf(), reason: e.to_string() })?;
    let mut rewrite = Rewrite { out: dst.to_path_buf(), w };
    let fail = |rewrite: Rewrite, e: ReadError| {
        drop(rewrite);
        let _ = std::fs::remove_file(dst);
        Err(e)
    };
    let summary = match scan(src, &mut rewrite, false) {
        Ok(s) => s,
        Err(e) => return fail(rewrite, e),
    };
    let had_messages = summary.is_damaged() || summary.summary_message_count.is_some_and(|n| n > 0);
    if summary.message_count() == 0 && had_messages {
        let e = ReadError::Unrecoverable { path: src.to_path_buf(), damage: summary.damage.clone() };
        return fail(rewrite, e);
    }
    let mut meta = BTreeMap::new();
    meta.insert("source".to_string(), src.display().to_string());
    meta.insert(
        "source_end".to_string(),
        match &summary.end {
            LogEnd::Complete => "complete".to_string(),
            LogEnd::Unfinished { reason } => reason.clone(),
        },
    );
    if !summary.lost_metadata.is_empty() {
        meta.insert(RECOVER_METADATA_LOST.to_string(), summary.lost_metadata.join("\n"));
    }
    if summary.is_damaged() {
        let parts: Vec<String> = summary.damage.iter().map(|d| d.to_string()).collect();
        meta.insert("dropped".to_string(), parts.join("\n"));
        meta.insert(
            "messages_lost".to_string(),
            summary.lost_messages().map_or("unknown".to_string(), |n| n.to_string()),
        );
    }
    rewrite.metadata(&mcap::records::Metadata { name: RECOVER_META.into(), metadata: meta })?;
    rewrite.w.finish().map_err(|e| rewrite.err(e))?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::topics::TopicSpec;
    use crate::wire::encode;
    use crate::LogWriter;
    use cbrc_shm_schema::{topic, HalSteps, HalTension};
    use proptest::prelude::*;

    /// Every message and channel of a scan, as text.
    #[derive(Default)]
    struct Trace(Vec<String>);
    impl Visitor for Trace {
        fn channel(&mut self, c: &mcap::records::Channel, schema_name: &str) -> Result<(), ReadError> {
            self.0.push(format!("channel {} {} {schema_name}", c.id, c.topic));
            Ok(())
        }
        fn message(&mut self, h: &MessageHeader, m: &RecordedMessage<'_>) -> Result<(), ReadError> {
            self.0.push(format!("{} {} {} {} {:?}", h.channel_id, h.sequence, h.log_time, m.topic, m.data));
            Ok(())
        }
        fn metadata(&mut self, m: &mcap::records::Metadata) -> Result<(), ReadError> {
            self.0.push(format!("metadata {} {:?}", m.name, m.metadata));
            Ok(())
        }
        fn position(&mut self, offset: u64) -> Result<(), ReadError> {
            self.0.push(format!("at {offset}"));
            Ok(())
        }
    }

    fn write_log(path: &Path, n: u64, finish: bool) {
        let specs = [TopicSpec::of::<HalSteps>(topic::HAL_STEPS), TopicSpec::of::<HalTension>(topic::HAL_TENSION)];
        let mut w = LogWriter::create(path, false, "t", &specs, BTreeMap::new()).unwrap();
        for i in 1..=n {
            let s = HalSteps { t_ns: i * 1000, seq: i, steps: [i as i64, 3], ..Default::default() };
            w.write(0, i as u32, s.t_ns, s.t_ns, &encode(&s)).unwrap();
            let t = HalTension { t_ns: i * 1000, seq: i, tension_n: i as f64 * 0.1, ..Default::default() };
            w.write(1, i as u32, t.t_ns, t.t_ns, &encode(&t)).unwrap();
            if i % 40 == 0 {
                w.flush().unwrap();
            }
        }
        if finish {
            w.finish(BTreeMap::new()).unwrap();
        } else {
            // As a killed recorder leaves it: what was flushed, and no summary or footer (a
            // dropped writer would finish the file).
            w.flush().unwrap();
            std::mem::forget(w);
        }
    }

    fn trace(path: &Path, allow_map: bool) -> (String, Vec<String>) {
        let mut t = Trace::default();
        let s = scan_with(path, &mut t, allow_map, false);
        (format!("{s:?}"), t.0)
    }

    /// A finished file is mapped and reads exactly as when read; an unfinished one (no footer)
    /// is never mapped.
    #[test]
    fn mapped_and_read_scans_agree() {
        let dir = tempfile::tempdir().unwrap();
        let done = dir.path().join("done.mcap");
        write_log(&done, 500, true);
        let mut file = File::open(&done).unwrap();
        let len = file.metadata().unwrap().len();
        assert_eq!(finished_tail(&mut file, len).unwrap(), (true, true));
        assert!(map_finished(&file, len, true).is_some());
        let (mapped, read) = (trace(&done, true), trace(&done, false));
        assert!(mapped.0.contains("Complete") && mapped.1.len() > 1000, "{}", mapped.0);
        assert_eq!(mapped, read);

        let open = dir.path().join("open.mcap");
        write_log(&open, 500, false);
        let mut file = File::open(&open).unwrap();
        let len = file.metadata().unwrap().len();
        assert_eq!(finished_tail(&mut file, len).unwrap(), (false, false));
        assert_eq!(trace(&open, true), trace(&open, false));
        // Cut just before the end magic, or inside the footer: read, not mapped.
        let bytes = std::fs::read(&done).unwrap();
        for cut in [8, 9, FOOTER_RECORD_BYTES + 8] {
            let p = dir.path().join(format!("cut{cut}.mcap"));
            std::fs::write(&p, &bytes[..bytes.len() - cut]).unwrap();
            let mut file = File::open(&p).unwrap();
            let len = file.metadata().unwrap().len();
            assert!(!finished_tail(&mut file, len).unwrap().1, "cut {cut}");
            let (summary, _) = trace(&p, true);
            assert!(summary.contains("Unfinished"), "{summary}");
        }
    }

    proptest! {
        /// The message index check accepts exactly what `mcap::parse_record` parses.
        #[test]
        fn message_index_check_is_the_parsers(
            body in proptest::collection::vec(any::<u8>(), 0..80),
            len in proptest::option::of(0u32..90),
        ) {
            let mut body = body;
            if let (Some(len), true) = (len, body.len() >= 6) {
                body[2..6].copy_from_slice(&len.to_le_bytes());
            }
            let parsed = mcap::parse_record(mcap::records::op::MESSAGE_INDEX, &body).is_ok();
            prop_assert_eq!(check_message_index(&body).is_ok(), parsed, "{:?}", body);
        }
    }
}
