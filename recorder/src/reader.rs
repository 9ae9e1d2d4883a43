//! Reading recorded logs back: [`read_log`] (per-topic counts, first and last log time,
//! schemas and encodings), [`for_each_message`] (every message, in file order), and
//! [`recover`] (rewrites an unfinished file — a killed recorder — into a finished one with its
//! summary and index).
//!
//! The reads are linear and streaming (memory scales with one chunk, not the file) and
//! lenient at the end: a file without its footer is read up to the last complete chunk, which
//! holds everything the recorder flushed before it died, and is reported as
//! [`LogEnd::Unfinished`]. A file that does not start with the MCAP magic is refused.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::{McapError, WriteOptions, MAGIC};

/// Largest record the reader accepts when the file is smaller (a limit on allocations).
const MAX_RECORD_BYTES: u64 = 256 << 20;

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    /// The file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        #[source]
        source: std::io::Error,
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
    /// Chunk index records of the summary section (0 for an unfinished file).
    pub indexed_chunks: u64,
    /// The message count of the file's summary statistics, when it has them.
    pub summary_message_count: Option<u64>,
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
}

/// One message as read from a log.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordedMessage<'a> {
    /// The channel's topic.
    pub topic: &'a str,
    /// The channel's schema name.
    pub schema_name: &'a str,
    /// MCAP sequence (the message's `seq`, low 32 bits).
    pub sequence: u32,
    /// Log time (the message's `t_ns`).
    pub log_time: u64,
    /// Publish time (the recorder's receive time).
    pub publish_time: u64,
    /// The record: CDR header + struct bytes (see [`crate::decode`]).
    pub data: &'a [u8],
}

/// Record-level callbacks of a scan.
trait Visitor {
    fn schema(&mut self, _id: u16, _name: &str, _encoding: &str, _data: &[u8]) -> Result<(), ReadError> {
        Ok(())
    }
    fn channel(&mut self, _channel: &mcap::records::Channel) -> Result<(), ReadError> {
        Ok(())
    }
    fn message(&mut self, _header: &MessageHeader, _m: &RecordedMessage<'_>) -> Result<(), ReadError> {
        Ok(())
    }
    fn metadata(&mut self, _metadata: &mcap::records::Metadata) -> Result<(), ReadError> {
        Ok(())
    }
}

struct Schema {
    name: String,
    encoding: String,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ReadError + '_ {
    move |source| ReadError::Io { path: path.to_path_buf(), source }
}

/// Whether the file ends with the MCAP magic (a footer then follows from a finished writer).
fn ends_with_magic(file: &mut File, len: u64) -> std::io::Result<bool> {
    if len < (MAGIC.len() * 2) as u64 {
        return Ok(false);
    }
    let mut tail = [0u8; 8];
    file.seek(SeekFrom::End(-(MAGIC.len() as i64)))?;
    file.read_exact(&mut tail)?;
    file.seek(SeekFrom::Start(0))?;
    Ok(tail[..] == MAGIC[..])
}

fn scan(path: &Path, visitor: &mut dyn Visitor) -> Result<LogSummary, ReadError> {
    let mut file = File::open(path).map_err(io_err(path))?;
    let len = file.metadata().map_err(io_err(path))?.len();
    if len < MAGIC.len() as u64 {
        return Err(ReadError::NotMcap { path: path.to_path_buf(), reason: format!("{len} bytes") });
    }
    let magic_at_end = ends_with_magic(&mut file, len).map_err(io_err(path))?;
    // Records inside chunks are decompressed and may be larger than the file: the limit only
    // stops a corrupt length (such as the placeholder of a chunk being written) from making
    // the reader allocate without bound.
    let limit = usize::try_from(len.max(MAX_RECORD_BYTES)).unwrap_or(usize::MAX);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default().with_skip_end_magic(true).with_record_length_limit(limit),
    );
    let mut summary = LogSummary {
        path: path.to_path_buf(),
        end: LogEnd::Complete,
        profile: String::new(),
        library: String::new(),
        topics: BTreeMap::new(),
        metadata: BTreeMap::new(),
        indexed_chunks: 0,
        summary_message_count: None,
    };
    let mut schemas: BTreeMap<u16, Schema> = BTreeMap::new();
    // channel id -> topic name (key of `summary.topics`)
    let mut channels: BTreeMap<u16, String> = BTreeMap::new();
    let mut offset: u64 = 0;
    let mut seen_header = false;
    let mut seen_footer = false;
    let mut in_summary = false;
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(e) => {
                if !seen_header {
                    let reason = match e {
                        McapError::BadMagic => "no MCAP magic at the start".to_string(),
                        other => other.to_string(),
                    };
                    return Err(ReadError::NotMcap { path: path.to_path_buf(), reason });
                }
                summary.end = LogEnd::Unfinished {
                    reason: format!("read stopped after {offset} of {len} bytes: {e} (the rest is a partly written chunk or record)"),
                };
                return Ok(summary);
            }
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let buf = reader.insert(need);
                let n = loop {
                    match file.read(buf) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(e) => return Err(io_err(path)(e)),
                    }
                };
                offset += n as u64;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { data, opcode } => {
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => {
                        return Err(ReadError::Corrupt {
                            path: path.to_path_buf(),
                            reason: format!("bad record 0x{opcode:02x}: {e}"),
                        })
                    }
                };
                match record {
                    Record::Header(h) => {
                        seen_header = true;
                        summary.profile = h.profile;
                        summary.library = h.library;
                    }
                    // The summary section repeats schemas and channels: the first ones count.
                    Record::Schema { header, data } if !in_summary && !schemas.contains_key(&header.id) => {
                        visitor.schema(header.id, &header.name, &header.encoding, &data)?;
                        schemas.insert(header.id, Schema { name: header.name, encoding: header.encoding });
                    }
                    Record::Channel(c) if !in_summary && !channels.contains_key(&c.id) => {
                        if c.schema_id != 0 && !schemas.contains_key(&c.schema_id) {
                            return Err(ReadError::Corrupt {
                                path: path.to_path_buf(),
                                reason: format!("channel {} ({}) names unknown schema {}", c.id, c.topic, c.schema_id),
                            });
                        }
                        visitor.channel(&c)?;
                        let schema = schemas.get(&c.schema_id);
                        summary.topics.insert(
                            c.topic.clone(),
                            TopicSummary {
                                topic: c.topic.clone(),
                                channel_id: c.id,
                                schema_name: schema.map(|s| s.name.clone()).unwrap_or_default(),
                                schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
                                message_encoding: c.message_encoding.clone(),
                                count: 0,
                                first_log_time: None,
                                last_log_time: None,
                                log_time_regressions: 0,
                            },
                        );
                        channels.insert(c.id, c.topic);
                    }
                    Record::Message { header, data } => {
                        let Some(topic) = channels.get(&header.channel_id) else {
                            return Err(ReadError::Corrupt {
                                path: path.to_path_buf(),
                                reason: format!("message on undeclared channel {}", header.channel_id),
                            });
                        };
                        let Some(t) = summary.topics.get_mut(topic) else {
                            return Err(ReadError::Corrupt {
                                path: path.to_path_buf(),
                                reason: "channel table".into(),
                            });
                        };
                        let m = RecordedMessage {
                            topic: &t.topic,
                            schema_name: &t.schema_name,
                            sequence: header.sequence,
                            log_time: header.log_time,
                            publish_time: header.publish_time,
                            data: &data,
                        };
                        visitor.message(&header, &m)?;
                        if t.last_log_time.is_some_and(|last| header.log_time < last) {
                            t.log_time_regressions += 1;
                        }
                        t.count += 1;
                        t.first_log_time = Some(t.first_log_time.map_or(header.log_time, |f| f.min(header.log_time)));
                        t.last_log_time = Some(header.log_time.max(t.last_log_time.unwrap_or(0)));
                    }
                    Record::Metadata(m) if !in_summary => {
                        visitor.metadata(&m)?;
                        summary.metadata.insert(m.name, m.metadata);
                    }
                    Record::ChunkIndex(_) => summary.indexed_chunks += 1,
                    Record::Statistics(s) => summary.summary_message_count = Some(s.message_count),
                    Record::DataEnd(_) => in_summary = true,
                    Record::Footer(_) => seen_footer = true,
                    _ => {}
                }
            }
        }
    }
    if !seen_header {
        return Err(ReadError::NotMcap { path: path.to_path_buf(), reason: "no header record".into() });
    }
    if !(seen_footer && magic_at_end) {
        summary.end = LogEnd::Unfinished {
            reason: if seen_footer {
                "footer present but no end magic".into()
            } else {
                format!("no footer after {offset} bytes: the writer did not finish (killed?)")
            },
        };
    }
    Ok(summary)
}

struct NoOp;
impl Visitor for NoOp {}

/// Reads a log: counts and times per topic, schemas and encodings, metadata, and whether the
/// file was finished. An unfinished file is read up to its last complete chunk.
pub fn read_log(path: impl AsRef<Path>) -> Result<LogSummary, ReadError> {
    scan(path.as_ref(), &mut NoOp)
}

struct Each<F>(F);
impl<F: FnMut(&RecordedMessage<'_>) -> Result<(), String>> Visitor for Each<F> {
    fn message(&mut self, _header: &MessageHeader, m: &RecordedMessage<'_>) -> Result<(), ReadError> {
        (self.0)(m).map_err(ReadError::Visitor)
    }
}

/// Calls `f` with every message of the log in file order (as [`read_log`], which it returns);
/// an `Err` from `f` stops the read with [`ReadError::Visitor`].
pub fn for_each_message<F>(path: impl AsRef<Path>, f: F) -> Result<LogSummary, ReadError>
where
    F: FnMut(&RecordedMessage<'_>) -> Result<(), String>,
{
    scan(path.as_ref(), &mut Each(f))
}

struct Rewrite {
    out: PathBuf,
    w: mcap::Writer<BufWriter<File>>,
}

impl Rewrite {
    fn err(&self, e: McapError) -> ReadError {
        ReadError::Write { path: self.out.clone(), reason: e.to_string() }
    }
}

impl Visitor for Rewrite {
    fn schema(&mut self, id: u16, name: &str, encoding: &str, data: &[u8]) -> Result<(), ReadError> {
        if id == 0 {
            return Ok(());
        }
        self.w.add_schema_with_id(id, name, encoding, data).map(|_| ()).map_err(|e| self.err(e))
    }
    fn channel(&mut self, c: &mcap::records::Channel) -> Result<(), ReadError> {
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

/// Rewrites the log `src` (typically unfinished) into `dst` (which must not exist) with every
/// message that can be read, its schemas, channels and metadata, and a summary and index;
/// returns what was read from `src`. `dst` then opens with indexed readers.
pub fn recover(src: impl AsRef<Path>, dst: impl AsRef<Path>) -> Result<LogSummary, ReadError> {
    let (src, dst) = (src.as_ref(), dst.as_ref());
    let file = File::options().write(true).create_new(true).open(dst).map_err(io_err(dst))?;
    let w = WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .library(concat!("cbrc-recorder recover ", env!("CARGO_PKG_VERSION")))
        .create(BufWriter::new(file))
        .map_err(|e| ReadError::Write { path: dst.to_path_buf(), reason: e.to_string() })?;
    let mut rewrite = Rewrite { out: dst.to_path_buf(), w };
    let result = scan(src, &mut rewrite);
    let summary = match result {
        Ok(s) => s,
        Err(e) => {
            drop(rewrite);
            let _ = std::fs::remove_file(dst);
            return Err(e);
        }
    };
    let mut meta = BTreeMap::new();
    meta.insert("source".to_string(), src.display().to_string());
    meta.insert(
        "source_end".to_string(),
        match &summary.end {
            LogEnd::Complete => "complete".to_string(),
            LogEnd::Unfinished { reason } => reason.clone(),
        },
    );
    rewrite.metadata(&mcap::records::Metadata { name: "cbrc-recover".into(), metadata: meta })?;
    rewrite.w.finish().map_err(|e| rewrite.err(e))?;
    Ok(summary)
}
