//! Damaged logs: what the reader reports about the parts it could not read ([`Damage`]), and
//! what it reads first to get past them: the summary section of a finished file
//! ([`read_summary`]: the schemas and channels it repeats, its chunk index and statistics),
//! checked against its CRC, and each chunk's message counts from its message index records
//! ([`indexed_messages`]).

use std::collections::BTreeMap;
use std::fmt;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};

use mcap::records::{op, Channel, ChunkIndex, Record};

use crc32fast::hash as crc32;

/// Opcode and length in front of every record.
pub(crate) const OPCODE_LEN_BYTES: usize = 9;
/// A footer record: opcode, length, summary start, summary offset start, summary CRC.
pub(crate) const FOOTER_RECORD_BYTES: usize = OPCODE_LEN_BYTES + 8 + 8 + 4;
/// A data end record: opcode, length, data section CRC.
const DATA_END_RECORD_BYTES: usize = OPCODE_LEN_BYTES + 4;
/// A message index entry: log time and offset.
pub(crate) const MESSAGE_INDEX_ENTRY_BYTES: u64 = 16;
/// Largest summary section or set of message indexes read at once (a limit on allocations).
const MAX_INDEX_BYTES: u64 = 256 << 20;

pub(crate) fn le_u64(b: &[u8], at: usize) -> u64 {
    let mut w = [0u8; 8];
    w.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(w)
}

pub(crate) fn le_u32(b: &[u8], at: usize) -> u32 {
    let mut w = [0u8; 4];
    w.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(w)
}

/// What part of a log a [`Damage`] is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum DamageKind {
    /// The summary section (or the footer pointing at it): its CRC fails, or its records do not
    /// parse. Its index, statistics and repeated schemas and channels are not used; the data
    /// section is read as if the file had none.
    Summary,
    /// A chunk record whose framing is intact but whose content is not: its CRC fails, it does
    /// not decompress, or its records do not frame. Skipped whole.
    Chunk,
    /// Bytes that are not records, between two readable parts: skipped up to the next chunk
    /// that verifies, or to the summary section or footer of a finished file.
    Bytes,
    /// Messages on a channel whose channel (or schema) record was in a damaged part and which
    /// no intact summary repeats, or which is declared nowhere: their topic and schema are
    /// unknown, so they are not read.
    Channel,
    /// A metadata record that the summary's metadata index lists and that was not read (it was
    /// in a damaged part, or its record is not one): e.g. the configuration the stack ran with
    /// (`cbrc-config`). No messages are lost with it.
    Metadata,
    /// Messages of a topic whose records do not have their schema's size (or CDR header): in an
    /// intact chunk, but not what the writer wrote. Not read.
    Message,
}

/// A part of a log that could not be read. Nothing of it reaches a reader's visitor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// What it is.
    pub kind: DamageKind,
    /// File offset where it starts (a chunk's record, the first byte that is not a record, the
    /// summary section; for [`DamageKind::Channel`], the record of the first message lost).
    pub offset: u64,
    /// Bytes skipped from `offset` (0 for [`DamageKind::Channel`]).
    pub len: u64,
    /// What is wrong, with the values found.
    pub reason: String,
    /// Chunks lost (the summary's chunk index names those in skipped bytes), when known.
    pub chunks: Option<u64>,
    /// Log time range (ns) of the messages lost, when known (from a chunk's header or index).
    pub log_time: Option<(u64, u64)>,
    /// Messages lost, when known (from a chunk's message index records).
    pub messages: Option<u64>,
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let end = self.offset.saturating_add(self.len);
        match self.kind {
            DamageKind::Summary => write!(f, "summary section at byte {}: {}", self.offset, self.reason)?,
            DamageKind::Chunk => write!(f, "chunk at byte {} ({} bytes): {}", self.offset, self.len, self.reason)?,
            DamageKind::Bytes => write!(f, "bytes {}..{end}: {}", self.offset, self.reason)?,
            DamageKind::Channel | DamageKind::Message => write!(f, "{} (first at byte {})", self.reason, self.offset)?,
            DamageKind::Metadata => {
                write!(f, "metadata record at byte {} ({} bytes): {}; lost it", self.offset, self.len, self.reason)?
            }
        }
        if matches!(self.kind, DamageKind::Summary | DamageKind::Metadata) {
            return Ok(());
        }
        let mut lost = Vec::new();
        if let Some(c) = self.chunks.filter(|_| self.kind == DamageKind::Bytes) {
            lost.push(format!("{c} chunk{}", if c == 1 { "" } else { "s" }));
        }
        lost.push(match self.messages {
            Some(m) => format!("{m} messages"),
            None => "an unknown number of messages".to_string(),
        });
        if let Some((a, b)) = self.log_time {
            lost.push(format!("log time {a}..{b} ns"));
        }
        write!(f, "; lost {}", lost.join(", "))
    }
}

impl Damage {
    /// `damage` as one line: its parts separated by `; `, the first ones only if there are many.
    pub fn list(damage: &[Damage]) -> String {
        const SHOWN: usize = 4;
        let mut parts: Vec<String> = damage.iter().take(SHOWN).map(|d| format!("[{d}]")).collect();
        if damage.len() > SHOWN {
            parts.push(format!("and {} more", damage.len() - SHOWN));
        }
        format!("{} damaged part{}: {}", damage.len(), if damage.len() == 1 { "" } else { "s" }, parts.join(" "))
    }
}

/// A schema the summary section repeats.
pub(crate) struct KnownSchema {
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// What an intact summary section says.
#[derive(Default)]
pub(crate) struct Known {
    pub schemas: BTreeMap<u16, KnownSchema>,
    pub channels: BTreeMap<u16, Channel>,
    /// Chunk index records by chunk offset.
    pub chunks: BTreeMap<u64, ChunkIndex>,
    /// The statistics record's message count.
    pub message_count: Option<u64>,
    /// The metadata index: offset, length and name of every metadata record of the data section.
    pub metadata: Vec<(u64, u64, String)>,
}

/// What the end of a finished file (footer and end magic) says.
pub(crate) struct FileEnd {
    /// Offset of the footer record.
    pub footer_at: u64,
    /// Where the data section ends (the summary section's start, right after a data end
    /// record), when the footer points at a summary there.
    pub data_end: Option<u64>,
    /// The summary section, when present and intact.
    pub known: Option<Known>,
    /// Why the summary section is not used, when it is damaged.
    pub damage: Option<Damage>,
}

fn read_at(file: &mut File, offset: u64, len: u64) -> std::io::Result<Vec<u8>> {
    let mut buf = vec![0u8; usize::try_from(len).map_err(std::io::Error::other)?];
    file.seek(SeekFrom::Start(offset))?;
    file.read_exact(&mut buf)?;
    Ok(buf)
}

/// Reads the footer of a finished file of `len` bytes (one that ends with a footer record and
/// the magic) and the summary section it points at, checking the section's CRC (when the writer
/// computed one) and parsing its records. Leaves the file at its start.
pub(crate) fn read_summary(file: &mut File, len: u64) -> std::io::Result<FileEnd> {
    let footer_at = len - (mcap::MAGIC.len() + FOOTER_RECORD_BYTES) as u64;
    let footer = read_at(file, footer_at, FOOTER_RECORD_BYTES as u64)?;
    let (summary_start, summary_crc) = (le_u64(&footer, 9), le_u32(&footer, 25));
    let mut end = FileEnd { footer_at, data_end: None, known: None, damage: None };
    let damage = |offset: u64, reason: String| Damage {
        kind: DamageKind::Summary,
        offset,
        len: footer_at.saturating_sub(offset),
        reason,
        chunks: None,
        log_time: None,
        messages: None,
    };
    if summary_start == 0 {
        // No summary section: the data section runs up to the footer.
        file.seek(SeekFrom::Start(0))?;
        return Ok(end);
    }
    let first = (mcap::MAGIC.len() + DATA_END_RECORD_BYTES) as u64;
    if summary_start < first || summary_start > footer_at {
        end.damage = Some(damage(
            footer_at,
            format!("the footer's summary start {summary_start} is not within bytes {first}..{footer_at}"),
        ));
        file.seek(SeekFrom::Start(0))?;
        return Ok(end);
    }
    let data_end = read_at(file, summary_start - DATA_END_RECORD_BYTES as u64, DATA_END_RECORD_BYTES as u64)?;
    if data_end[0] != op::DATA_END || le_u64(&data_end, 1) != 4 {
        end.damage = Some(damage(
            footer_at,
            format!("the footer's summary start {summary_start} does not follow a data end record"),
        ));
        file.seek(SeekFrom::Start(0))?;
        return Ok(end);
    }
    end.data_end = Some(summary_start);
    // The CRC covers the section and the footer up to its CRC field.
    let covered = footer_at + (OPCODE_LEN_BYTES + 16) as u64 - summary_start;
    if covered > MAX_INDEX_BYTES {
        end.damage = Some(damage(summary_start, format!("a summary section of {covered} bytes is not read")));
        file.seek(SeekFrom::Start(0))?;
        return Ok(end);
    }
    let bytes = read_at(file, summary_start, covered)?;
    file.seek(SeekFrom::Start(0))?;
    if summary_crc != 0 {
        let crc = crc32(&bytes);
        if crc != summary_crc {
            end.damage = Some(damage(
                summary_start,
                format!("CRC mismatch: the section's CRC-32 is {crc:08x}, the footer says {summary_crc:08x}"),
            ));
            return Ok(end);
        }
    }
    match parse_summary(&bytes[..(footer_at - summary_start) as usize]) {
        Ok(known) => end.known = Some(known),
        Err(reason) => end.damage = Some(damage(summary_start, reason)),
    }
    Ok(end)
}

fn parse_summary(mut b: &[u8]) -> Result<Known, String> {
    let mut known = Known::default();
    let mut at = 0u64;
    while !b.is_empty() {
        if b.len() < OPCODE_LEN_BYTES {
            return Err(format!("the section ends inside a record header at its byte {at}"));
        }
        let (opcode, len) = (b[0], le_u64(b, 1));
        if len > (b.len() - OPCODE_LEN_BYTES) as u64 {
            return Err(format!("record 0x{opcode:02x} of {len} bytes at its byte {at} overruns the section"));
        }
        let body = &b[OPCODE_LEN_BYTES..OPCODE_LEN_BYTES + len as usize];
        let record =
            mcap::parse_record(opcode, body).map_err(|e| format!("bad record 0x{opcode:02x} at its byte {at}: {e}"))?;
        match record {
            Record::Schema { header, data } => {
                known.schemas.insert(
                    header.id,
                    KnownSchema { name: header.name, encoding: header.encoding, data: data.into_owned() },
                );
            }
            Record::Channel(c) => {
                known.channels.insert(c.id, c);
            }
            Record::ChunkIndex(c) => {
                known.chunks.insert(c.chunk_start_offset, c);
            }
            Record::Statistics(s) => known.message_count = Some(s.message_count),
            Record::MetadataIndex(m) => known.metadata.push((m.offset, m.length, m.name)),
            _ => {}
        }
        at += OPCODE_LEN_BYTES as u64 + len;
        b = &b[OPCODE_LEN_BYTES + len as usize..];
    }
    Ok(known)
}

/// The number of messages of chunk `c`, from its message index records (right after the chunk,
/// where the index says); `None` when they are missing or do not match the index.
pub(crate) fn indexed_messages(file: &mut File, c: &ChunkIndex) -> Option<u64> {
    if c.message_index_offsets.is_empty() || c.message_index_length > MAX_INDEX_BYTES {
        return None;
    }
    let start = *c.message_index_offsets.values().min()?;
    let bytes = read_at(file, start, c.message_index_length).ok()?;
    let mut count = 0u64;
    for (&channel, &offset) in &c.message_index_offsets {
        let at = usize::try_from(offset.checked_sub(start)?).ok()?;
        let head = bytes.get(at..at.checked_add(OPCODE_LEN_BYTES + 6)?)?;
        if head[0] != op::MESSAGE_INDEX || u16::from_le_bytes([head[9], head[10]]) != channel {
            return None;
        }
        let len = le_u64(head, 1);
        let entries = u64::from(le_u32(head, 11));
        let fits = (at as u64).checked_add(OPCODE_LEN_BYTES as u64)?.checked_add(len)? <= bytes.len() as u64;
        if !fits || !entries.is_multiple_of(MESSAGE_INDEX_ENTRY_BYTES) || entries + 6 > len {
            return None;
        }
        count += entries / MESSAGE_INDEX_ENTRY_BYTES;
    }
    Some(count)
}
