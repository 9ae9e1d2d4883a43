//! The MCAP side of the recorder: one schema per message type (`ros2msg`), one channel per
//! topic (`cdr`, topic = service name), zstd-compressed chunks, a flush (which closes the
//! current chunk) at a fixed period, and the summary and index on [`LogWriter::finish`].
//! Also used by `cbrc replay` and the replay benchmark to write logs of the same form.
//! The output depends only on what is written (no clock, no process id), so the same calls
//! give byte-identical files.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Compression, WriteOptions};

use crate::recorder::RecordError;
use crate::topics::{TopicSpec, MESSAGE_ENCODING, SCHEMA_ENCODING};

/// Name of the metadata record written when the file is opened.
pub const META_START: &str = "cbrc-recorder";
/// Key of the recorder's [`META_START`] record saying what its messages' log times are:
/// [`LOG_TIME_RECEIVED`]. A cbrc-recorder log without it is older (until 2026-12-24) and has them
/// the other way round: log time = the message's `t_ns`, publish time = its receive time
/// ([`crate::LogSummary::log_time_is_stamp`]).
pub const META_LOG_TIME: &str = "log_time";
/// The value of [`META_LOG_TIME`]: a message's log time is when the recorder received it, its
/// publish time the message's own `t_ns` (MCAP's meanings of the two).
pub const LOG_TIME_RECEIVED: &str = "received (CLOCK_MONOTONIC ns); publish_time = the message's t_ns";
/// Name of the metadata record with the configuration the stack ran with (`path` and `toml`,
/// or `source = "embedded prototype"`).
pub const META_CONFIG: &str = "cbrc-config";
/// Name of the metadata record with the recorder's counters, written by `finish`.
pub const META_STATS: &str = "cbrc-recorder-stats";

/// The zstd level of the chunks: -1 (`zstd --fast=1`), whose literals are stored raw rather
/// than Huffman-coded. The messages are mostly floating-point bits, which entropy coding
/// hardly shrinks: on the replay benchmark's chunks (75 kB of estimates, truth, steps and
/// tensions each) level 3 (the default) gives 1.63×, level -1 1.56× (the file 4 % larger),
/// while compressing 3.4× and decompressing 2.5× faster (`zstd -b`, 372 vs 110 and 1726 vs
/// 693 MB/s on this VM): less CPU for the recorder, and a replay's reading thread spends half
/// as long in zstd. The `mcap` crate takes the level as a `u32` and hands it to zstd as an
/// `i32`, so -1 is passed as its two's complement; a test checks that the chunks do come
/// out with raw literals.
pub const ZSTD_LEVEL_FAST_1: u32 = (-1i32) as u32;

/// Size of the file buffer in front of the MCAP writer.
const FILE_BUFFER_BYTES: usize = 256 * 1024;

/// An open MCAP log.
pub struct LogWriter {
    path: PathBuf,
    mcap: mcap::Writer<BufWriter<File>>,
    channels: Vec<u16>,
    /// Messages written since the last flush.
    unflushed: u64,
    /// Flushes done.
    pub flushes: u64,
}

impl LogWriter {
    /// Creates `path` (refusing an existing file unless `overwrite`), writes the schemas,
    /// channels and the start metadata, and flushes them so that even an early kill leaves a
    /// readable file.
    pub fn create(
        path: &Path,
        overwrite: bool,
        instance: &str,
        topics: &[TopicSpec],
        start_meta: BTreeMap<String, String>,
    ) -> Result<Self, RecordError> {
        let io_err = |error| RecordError::Io { path: path.to_path_buf(), error };
        let file = if overwrite { File::create(path) } else { File::options().write(true).create_new(true).open(path) }
            .map_err(io_err)?;
        let options = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .compression_level(ZSTD_LEVEL_FAST_1)
            // Compress on the writer thread only: keep the zstd worker pool off the control
            // machine's cores.
            .compression_threads(0)
            .library(concat!("cbrc-recorder ", env!("CARGO_PKG_VERSION")));
        let mcap = options.create(BufWriter::with_capacity(FILE_BUFFER_BYTES, file)).map_err(|e| mcap_err(path, e))?;
        let mut w = Self { path: path.to_path_buf(), mcap, channels: Vec::new(), unflushed: 0, flushes: 0 };
        for spec in topics {
            let text = (spec.ros2msg)();
            let schema = w.mcap.add_schema(spec.schema_name, SCHEMA_ENCODING, text.as_bytes()).map_err(|e| w.err(e))?;
            let name =
                cbrc_shm_schema::service_name(instance, spec.topic).map_err(|e| RecordError::Config(e.to_string()))?;
            let channel =
                w.mcap.add_channel(schema, &name, MESSAGE_ENCODING, &BTreeMap::new()).map_err(|e| w.err(e))?;
            w.channels.push(channel);
        }
        w.mcap.write_metadata(&Metadata { name: META_START.into(), metadata: start_meta }).map_err(|e| w.err(e))?;
        w.mcap.flush().map_err(|e| w.err(e))?;
        Ok(w)
    }

    /// Writes a metadata record `name` (e.g. the configuration the stack ran with).
    pub fn write_metadata(&mut self, name: &str, metadata: BTreeMap<String, String>) -> Result<(), RecordError> {
        self.mcap.write_metadata(&Metadata { name: name.into(), metadata }).map_err(|e| self.err(e))
    }

    fn err(&self, e: mcap::McapError) -> RecordError {
        mcap_err(&self.path, e)
    }

    /// Writes one record (`data` = CDR header + struct bytes) of topic index `topic`.
    pub fn write(
        &mut self,
        topic: usize,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let Some(&channel_id) = self.channels.get(topic) else {
            return Err(RecordError::Config(format!("no channel for topic index {topic}")));
        };
        let header = MessageHeader { channel_id, sequence, log_time, publish_time };
        self.mcap.write_to_known_channel(&header, data).map_err(|e| mcap_err(&self.path, e))?;
        self.unflushed += 1;
        Ok(())
    }

    /// Closes the current chunk and flushes the file, if anything was written since the last
    /// flush. What was flushed survives a kill of the process.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        if self.unflushed > 0 {
            self.mcap.flush().map_err(|e| mcap_err(&self.path, e))?;
            self.unflushed = 0;
            self.flushes += 1;
        }
        Ok(())
    }

    /// Writes the stats metadata, the summary, the index and the footer, and syncs the file.
    pub fn finish(mut self, stats: BTreeMap<String, String>) -> Result<(), RecordError> {
        self.mcap.write_metadata(&Metadata { name: META_STATS.into(), metadata: stats }).map_err(|e| self.err(e))?;
        self.mcap.finish().map_err(|e| self.err(e))?;
        let path = self.path.clone();
        let file = self
            .mcap
            .into_inner()
            .into_inner()
            .map_err(|e| RecordError::Io { path: path.clone(), error: e.into_error() })?;
        file.sync_all().map_err(|error| RecordError::Io { path, error })
    }
}

/// The writer's error: an I/O failure as one (its cause in the message, "No space left on
/// device", and a failure of the machine, exit 1), anything else as the MCAP writer's.
fn mcap_err(path: &Path, e: mcap::McapError) -> RecordError {
    match e {
        mcap::McapError::Io(error) => RecordError::Io { path: path.to_path_buf(), error },
        e => RecordError::Mcap { path: path.to_path_buf(), error: e },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::encode;
    use cbrc_shm_schema::{topic, EstimatorState};

    /// The literals section type of every compressed block of every zstd chunk of an MCAP file
    /// (0 raw, 1 RLE, 2 Huffman-coded, 3 Huffman with the previous table).
    fn literal_types(bytes: &[u8]) -> Vec<u8> {
        let le = |b: &[u8]| b.iter().rev().fold(0u64, |a, &x| (a << 8) | u64::from(x));
        let mut types = Vec::new();
        let mut pos = mcap::MAGIC.len();
        while pos + 9 <= bytes.len() {
            let (op, len) = (bytes[pos], le(&bytes[pos + 1..pos + 9]) as usize);
            let body = &bytes[pos + 9..pos + 9 + len];
            pos += 9 + len;
            if op != mcap::records::op::CHUNK {
                continue;
            }
            let name_len = le(&body[28..32]) as usize;
            assert_eq!(&body[32..32 + name_len], b"zstd");
            let size = le(&body[32 + name_len..40 + name_len]) as usize;
            let frame = &body[40 + name_len..40 + name_len + size];
            assert_eq!(le(&frame[..4]), 0xFD2F_B528, "a zstd frame");
            let fhd = frame[4];
            let single_segment = fhd & 0x20 != 0;
            let dict_id = [0, 1, 2, 4][usize::from(fhd & 3)];
            let fcs = match fhd >> 6 {
                0 => usize::from(single_segment),
                f => [0, 2, 4, 8][usize::from(f)],
            };
            let mut at = 5 + usize::from(!single_segment) + dict_id + fcs;
            loop {
                let header = le(&frame[at..at + 3]);
                let (last, kind, size) = (header & 1 != 0, (header >> 1) & 3, (header >> 3) as usize);
                at += 3;
                match kind {
                    // Compressed: the literals section comes first.
                    2 => {
                        types.push(frame[at] & 3);
                        at += size;
                    }
                    // RLE: one byte.
                    1 => at += 1,
                    _ => at += size,
                }
                if last {
                    break;
                }
            }
        }
        types
    }

    /// Estimates with a few repeated fields and noisy floats, as the recorder sees them.
    fn records() -> Vec<Vec<u8>> {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut noise = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        (1..=3000u64)
            .map(|k| {
                let mut s = EstimatorState { t_ns: k * 1_000_000, seq: k, load_mass_kg: 0.55, ..Default::default() };
                s.load_pos_m = [0.1 + 1e-3 * noise(), -0.2 + 1e-3 * noise()];
                s.alpha_rad = [20.0 + noise(), 30.0 + noise()];
                for c in s.cov_diag.iter_mut().take(13) {
                    *c = 1e-6 * noise();
                }
                encode(&s)
            })
            .collect()
    }

    /// The chunks are written at level -1, whose literals are stored raw (see
    /// [`ZSTD_LEVEL_FAST_1`]); the default level Huffman-codes them, so the check tells the two
    /// apart.
    #[test]
    fn chunks_store_their_literals_raw() {
        let dir = tempfile::tempdir().unwrap();
        let fast = dir.path().join("fast.mcap");
        let specs = [TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE)];
        let mut w = LogWriter::create(&fast, false, "t", &specs, BTreeMap::new()).unwrap();
        for (k, r) in records().iter().enumerate() {
            w.write(0, k as u32, k as u64, k as u64, r).unwrap();
            if k % 250 == 249 {
                w.flush().unwrap();
            }
        }
        w.finish(BTreeMap::new()).unwrap();
        let types = literal_types(&std::fs::read(&fast).unwrap());
        assert!(types.len() >= 12, "{types:?}");
        assert!(types.iter().all(|&t| t <= 1), "literals coded at level -1: {types:?}");

        let default = dir.path().join("default.mcap");
        let file = File::create(&default).unwrap();
        let mut m =
            WriteOptions::new().compression(Some(Compression::Zstd)).compression_threads(0).create(file).unwrap();
        let schema = m.add_schema("cbrc/EstimatorState", SCHEMA_ENCODING, b"").unwrap();
        let channel = m.add_channel(schema, "cbrc/t/estimator/state", MESSAGE_ENCODING, &BTreeMap::new()).unwrap();
        for (k, r) in records().iter().enumerate() {
            let header = MessageHeader { channel_id: channel, sequence: k as u32, log_time: 0, publish_time: 0 };
            m.write_to_known_channel(&header, r).unwrap();
            if k % 250 == 249 {
                m.flush().unwrap();
            }
        }
        m.finish().unwrap();
        drop(m);
        let types = literal_types(&std::fs::read(&default).unwrap());
        assert!(types.iter().any(|&t| t >= 2), "the default level codes literals: {types:?}");
    }
}
