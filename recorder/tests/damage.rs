//! Damaged logs: a log written by the recorder's writer (four topics, a few hundred messages
//! in two dozen chunks) is damaged the ways disks and copies damage files — bytes overwritten
//! inside a chunk, a run of garbage over the first chunk, the summary section hit, the end cut
//! off — and what `read_log`, `for_each_message` and `recover` make of it is checked against
//! the `mcap` crate's own reading of the intact file: exactly the messages of the intact chunks
//! are read, never one of a damaged chunk, and the damage is reported with its offset, time
//! range and message count.

use std::collections::BTreeMap;
use std::path::Path;

use cbrc_recorder::fields::Layout;
use cbrc_recorder::topics::TopicSpec;
use cbrc_recorder::{
    encode, for_each_message, read_log, recover, DamageKind, LogEnd, LogWriter, ReadError, META_CONFIG,
};
use cbrc_shm_schema::{topic, EstimatorState, HalSteps, HalTension, Message, SimTruth};

/// A message as both readers name it: topic, sequence, log time.
type Msg = (String, u32, u64);

/// An intact log and what the `mcap` crate reads of it: its chunk index records, each with the
/// messages of its chunk, in file order.
struct Log {
    bytes: Vec<u8>,
    chunks: Vec<(mcap::records::ChunkIndex, Vec<Msg>)>,
}

impl Log {
    fn all(&self) -> Vec<Msg> {
        self.chunks.iter().flat_map(|(_, m)| m.iter().cloned()).collect()
    }

    /// Every message but those of the chunks `lost` (indexes into `chunks`).
    fn without(&self, lost: &[usize]) -> Vec<Msg> {
        let keep = |k: &usize| !lost.contains(k);
        self.chunks.iter().enumerate().filter(|(k, _)| keep(k)).flat_map(|(_, (_, m))| m.iter().cloned()).collect()
    }

    /// The chunks whose record overlaps bytes `from..to`.
    fn chunks_hit(&self, from: u64, to: u64) -> Vec<usize> {
        let hit =
            |c: &mcap::records::ChunkIndex| c.chunk_start_offset < to && c.chunk_start_offset + c.chunk_length > from;
        (0..self.chunks.len()).filter(|&k| hit(&self.chunks[k].0)).collect()
    }

    /// The first chunk with messages (the first one holds the schemas and channels).
    fn first_data_chunk(&self) -> usize {
        self.chunks.iter().position(|(_, m)| !m.is_empty()).unwrap()
    }
}

/// Writes the log as the recorder does — one period of a 100 Hz loop: a step and a truth
/// message, an estimate, and a tension sample every other period — flushing (closing the chunk)
/// every 25 periods, and reads it back with the `mcap` crate.
fn write_log(path: &Path) -> Log {
    write_log_with(path, None)
}

/// [`write_log`], with a `cbrc-config` metadata record written after the start (as the recorder
/// writes the configuration the stack ran with) when `config` is given.
fn write_log_with(path: &Path, config: Option<&str>) -> Log {
    let specs = [
        TopicSpec::of::<HalSteps>(topic::HAL_STEPS),
        TopicSpec::of::<HalTension>(topic::HAL_TENSION),
        TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE),
        TopicSpec::of::<SimTruth>(topic::SIM_TRUTH),
    ];
    let mut w = LogWriter::create(path, false, "dmg", &specs, BTreeMap::new()).unwrap();
    if let Some(toml) = config {
        let meta = BTreeMap::from([("path".to_string(), "crane.toml".to_string()), ("toml".to_string(), toml.into())]);
        w.write_metadata(META_CONFIG, meta).unwrap();
    }
    for k in 1..=600u64 {
        let t = 1_000_000_000 + k * 10_000_000;
        let x = (k as f64 * 0.01).sin();
        let s = HalSteps { t_ns: t, seq: k, steps: [k as i64, -(k as i64)], ..Default::default() };
        w.write(0, k as u32, t, t + 1, &encode(&s)).unwrap();
        let truth = SimTruth { t_ns: t, seq: k, load_pos_m: [x, 0.5 * x, -1.0], ..Default::default() };
        w.write(3, k as u32, t, t + 2, &encode(&truth)).unwrap();
        let e = EstimatorState { t_ns: t, seq: k, load_pos_m: [x, 0.5 * x], load_mass_kg: 0.55, ..Default::default() };
        w.write(2, k as u32, t, t + 3, &encode(&e)).unwrap();
        if k % 2 == 0 {
            let h = HalTension { t_ns: t, seq: k / 2, tension_n: 4.0 + x, ..Default::default() };
            w.write(1, (k / 2) as u32, t, t + 4, &encode(&h)).unwrap();
        }
        if k % 25 == 0 {
            w.flush().unwrap();
        }
    }
    w.finish(BTreeMap::new()).unwrap();
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a finished log has a summary");
    let mut chunks = Vec::new();
    for ci in &summary.chunk_indexes {
        let msgs = summary
            .stream_chunk(&bytes, ci)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.topic.clone(), m.sequence, m.log_time)
            })
            .collect();
        chunks.push((ci.clone(), msgs));
    }
    let log = Log { bytes, chunks };
    assert!(log.chunks.len() >= 20, "{} chunks", log.chunks.len());
    assert_eq!(log.all().len(), 600 * 3 + 300);
    log
}

/// Every message `for_each_message` delivers, and how it ends.
fn delivered(path: &Path) -> (Vec<Msg>, Result<cbrc_recorder::LogSummary, ReadError>) {
    let mut got = Vec::new();
    let r = for_each_message(path, |m| {
        got.push((m.topic.to_string(), m.sequence, m.log_time));
        Ok(())
    });
    (got, r)
}

/// What a recovered file holds: every message, read back (it must be complete and intact).
fn recovered(path: &Path) -> Vec<Msg> {
    let s = read_log(path).unwrap();
    assert_eq!(s.end, LogEnd::Complete);
    assert!(s.damage.is_empty(), "{:?}", s.damage);
    let (got, r) = delivered(path);
    r.unwrap();
    assert_eq!(s.message_count(), got.len() as u64);
    got
}

/// Deterministic bytes that are not MCAP.
fn garbage(n: usize, mut seed: u64) -> Vec<u8> {
    (0..n)
        .map(|_| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 24) as u8
        })
        .collect()
}

fn overwrite(bytes: &[u8], at: usize, with: &[u8]) -> Vec<u8> {
    let mut v = bytes.to_vec();
    v[at..at + with.len()].copy_from_slice(with);
    v
}

/// Eight bytes of 0xff in the middle of a chunk (the audit's `dd`), each chunk with messages in
/// turn: `read_log` reads every other chunk and reports that one (offset, length, time range
/// and message count from its index); `for_each_message` stops there with a clear error,
/// having delivered only what came before it; `recover` keeps every other chunk and records
/// what it dropped.
#[test]
fn a_damaged_chunk_is_reported_refused_and_dropped_by_recover() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(&dir.path().join("intact.mcap"));
    let total = log.all().len() as u64;
    let mut tried = 0;
    for (k, (ci, msgs)) in log.chunks.iter().enumerate().filter(|(_, (_, m))| !m.is_empty()) {
        let at = (ci.chunk_start_offset + ci.chunk_length / 2) as usize;
        let p = dir.path().join(format!("hit{k}.mcap"));
        std::fs::write(&p, overwrite(&log.bytes, at, &[0xff; 8])).unwrap();

        let s = read_log(&p).unwrap();
        assert_eq!(s.end, LogEnd::Complete, "chunk {k}");
        assert_eq!(s.damage.len(), 1, "chunk {k}: {:?}", s.damage);
        let d = &s.damage[0];
        assert_eq!((d.kind, d.offset, d.len), (DamageKind::Chunk, ci.chunk_start_offset, ci.chunk_length), "{d}");
        assert_eq!(d.messages, Some(msgs.len() as u64), "{d}");
        assert_eq!(d.log_time, Some((ci.message_start_time, ci.message_end_time)), "{d}");
        assert!(d.reason.contains("CRC mismatch") || d.reason.contains("decompress"), "{d}");
        assert_eq!(s.message_count(), total - msgs.len() as u64, "chunk {k}");
        assert_eq!(s.lost_messages(), Some(msgs.len() as u64));
        assert!(s.check_intact().is_err());

        let (got, r) = delivered(&p);
        let e = r.unwrap_err();
        assert!(matches!(e, ReadError::Damaged { .. }), "{e}");
        assert!(e.to_string().contains(&format!("chunk at byte {}", ci.chunk_start_offset)), "{e}");
        let before: Vec<Msg> = log.chunks[..k].iter().flat_map(|(_, m)| m.iter().cloned()).collect();
        assert_eq!(got, before, "chunk {k}: only the messages before the damage");

        let fixed = dir.path().join(format!("fixed{k}.mcap"));
        let from = recover(&p, &fixed).unwrap();
        assert_eq!(from.damage, s.damage);
        assert_eq!(recovered(&fixed), log.without(&[k]), "chunk {k}");
        let meta = &read_log(&fixed).unwrap().metadata["cbrc-recover"];
        assert!(meta["dropped"].contains(&format!("chunk at byte {}", ci.chunk_start_offset)), "{meta:?}");
        assert_eq!(meta["messages_lost"], msgs.len().to_string());
        tried += 1;
    }
    assert!(tried >= 20);
}

/// A chunk whose bytes are changed without breaking its framing or its compression is caught
/// by its CRC alone: uncompressed chunks, one byte of one message's payload flipped.
#[test]
fn only_the_crc_catches_a_flipped_payload_byte() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("raw.mcap");
    let file = std::fs::File::create(&p).unwrap();
    let mut w = mcap::WriteOptions::new().compression(None).create(std::io::BufWriter::new(file)).unwrap();
    let schema = w.add_schema("cbrc/HalTension", "ros2msg", HalTension::ros2msg().as_bytes()).unwrap();
    let channel = w.add_channel(schema, "cbrc/raw/hal/tension", "cdr", &BTreeMap::new()).unwrap();
    for k in 1..=200u64 {
        let h = HalTension { t_ns: k * 1000, seq: k, tension_n: 1.0 + k as f64 * 1e-3, ..Default::default() };
        let header =
            mcap::records::MessageHeader { channel_id: channel, sequence: k as u32, log_time: h.t_ns, publish_time: 0 };
        w.write_to_known_channel(&header, &encode(&h)).unwrap();
        if k % 50 == 0 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
    drop(w);
    let bytes = std::fs::read(&p).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let ci = &summary.chunk_indexes[2];
    // The last 8 bytes of the chunk's last message: its tension.
    let at = (ci.chunk_start_offset + ci.chunk_length) as usize - 8;
    let mut flipped = bytes.clone();
    flipped[at] ^= 0x01;
    std::fs::write(&p, &flipped).unwrap();
    let s = read_log(&p).unwrap();
    assert_eq!(s.damage.len(), 1, "{:?}", s.damage);
    assert!(s.damage[0].reason.contains("CRC mismatch"), "{}", s.damage[0]);
    assert_eq!(s.damage[0].offset, ci.chunk_start_offset);
    assert_eq!(s.message_count(), 150);
    assert_eq!(s.damage[0].messages, Some(50));
}

/// A chunk whose CRC field is zeroed ("none") and whose payload is changed: in a file of
/// cbrc-recorder, which always writes chunk CRCs, it is damage (it was read as data); in a
/// file of another writer, which may write none, it is read.
#[test]
fn a_missing_crc_is_damage_in_a_cbrc_recorder_file() {
    let dir = tempfile::tempdir().unwrap();
    for (library, damaged) in [("cbrc-recorder 0.1.0", true), ("another writer", false)] {
        let p = dir.path().join("raw.mcap");
        let file = std::fs::File::create(&p).unwrap();
        let mut w =
            mcap::WriteOptions::new().compression(None).library(library).create(std::io::BufWriter::new(file)).unwrap();
        let schema = w.add_schema("cbrc/HalTension", "ros2msg", HalTension::ros2msg().as_bytes()).unwrap();
        let channel = w.add_channel(schema, "cbrc/raw/hal/tension", "cdr", &BTreeMap::new()).unwrap();
        for k in 1..=200u64 {
            let h = HalTension { t_ns: k * 1000, seq: k, tension_n: 1.0 + k as f64 * 1e-3, ..Default::default() };
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: k as u32,
                log_time: h.t_ns,
                publish_time: 0,
            };
            w.write_to_known_channel(&header, &encode(&h)).unwrap();
            if k % 50 == 0 {
                w.flush().unwrap();
            }
        }
        w.finish().unwrap();
        drop(w);
        let mut bytes = std::fs::read(&p).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let ci = &summary.chunk_indexes[2];
        // The chunk record: opcode, length, start and end times, uncompressed size, then the CRC.
        let crc_at = ci.chunk_start_offset as usize + 1 + 8 + 8 + 8 + 8;
        bytes[crc_at..crc_at + 4].copy_from_slice(&[0; 4]);
        let at = (ci.chunk_start_offset + ci.chunk_length) as usize - 8;
        bytes[at] ^= 0x01;
        std::fs::write(&p, &bytes).unwrap();
        let s = read_log(&p).unwrap();
        if damaged {
            assert_eq!(s.damage.len(), 1, "{:?}", s.damage);
            assert!(s.damage[0].reason.contains("CRC field is 0"), "{}", s.damage[0]);
            assert_eq!(s.message_count(), 150);
        } else {
            assert!(s.damage.is_empty(), "{:?}", s.damage);
            assert_eq!(s.message_count(), 200);
        }
    }
}

/// 4000 bytes of garbage at byte 100 of a finished log (over its first chunk, which holds
/// every schema and channel, and what follows): the summary section repeats the schemas and
/// channels, so every other chunk is read with its topics, and `recover` writes every message
/// of every intact chunk.
#[test]
fn a_damaged_first_chunk_loses_only_the_chunks_it_overlaps() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(&dir.path().join("intact.mcap"));
    let p = dir.path().join("head.mcap");
    std::fs::write(&p, overwrite(&log.bytes, 100, &garbage(4000, 7))).unwrap();
    let lost = log.chunks_hit(100, 4100);
    assert!(lost.contains(&0), "the definitions chunk is hit: {lost:?}");
    let expected = log.without(&lost);
    assert!(expected.len() > 1800, "{} messages left", expected.len());

    let s = read_log(&p).unwrap();
    assert_eq!(s.end, LogEnd::Complete);
    assert!(s.is_damaged());
    assert_eq!(s.topics.len(), 4, "every topic, from the summary: {:?}", s.topics.keys());
    for t in s.topics.values() {
        assert!(t.schema_name.starts_with("cbrc/") && t.count > 0, "{t:?}");
    }
    assert_eq!(s.message_count(), expected.len() as u64);
    assert_eq!(s.lost_messages(), Some((log.all().len() - expected.len()) as u64));
    // The damaged parts cover exactly the chunks hit, and say how many messages they held.
    assert!(s.damage[0].offset <= 100, "{:?}", s.damage);
    let counted: u64 = s.damage.iter().map(|d| d.messages.unwrap()).sum();
    assert_eq!(counted, s.lost_messages().unwrap(), "{:?}", s.damage);
    let chunks: u64 = s.damage.iter().filter(|d| d.kind != DamageKind::Metadata).map(|d| d.chunks.unwrap()).sum();
    assert_eq!(chunks, lost.len() as u64, "{:?}", s.damage);
    // The start metadata record, after the first chunk, was hit too: named, from the summary's
    // metadata index.
    assert_eq!(s.lost_metadata, ["cbrc-recorder"], "{:?}", s.damage);
    assert!(s.damage.iter().any(|d| d.kind == DamageKind::Metadata && d.to_string().contains("\"cbrc-recorder\"")));

    let fixed = dir.path().join("fixed.mcap");
    recover(&p, &fixed).unwrap();
    assert_eq!(recovered(&fixed), expected);
    let f = read_log(&fixed).unwrap();
    assert_eq!(f.topics.len(), 4);
    assert_eq!(f.topic("hal/steps").unwrap().schema_name, "cbrc/HalSteps");
}

/// The first chunk with messages destroyed (its header too) in a log cut short (no summary):
/// the reader scans forward to the next chunk that verifies and reads everything after it.
#[test]
fn a_cut_log_is_read_past_a_damaged_chunk_by_scanning() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(&dir.path().join("intact.mcap"));
    let first = log.first_data_chunk();
    let (ci, _) = &log.chunks[first];
    let last = log.chunks.len() - 1;
    let cut = (log.chunks[last].0.chunk_start_offset + log.chunks[last].0.chunk_length / 2) as usize;
    let start = ci.chunk_start_offset as usize;
    let mut bytes = overwrite(&log.bytes, start, &garbage(600, 11));
    bytes.truncate(cut);
    let p = dir.path().join("cut.mcap");
    std::fs::write(&p, &bytes).unwrap();
    let lost = log.chunks_hit(start as u64, start as u64 + 600);
    assert_eq!(lost, [first]);
    let mut expected = log.without(&[first, last]);
    assert!(expected.len() > 1800);

    let s = read_log(&p).unwrap();
    assert!(matches!(s.end, LogEnd::Unfinished { .. }), "{:?}", s.end);
    assert_eq!(s.damage.len(), 1, "{:?}", s.damage);
    let d = &s.damage[0];
    assert_eq!((d.kind, d.offset), (DamageKind::Bytes, ci.chunk_start_offset), "{d}");
    assert_eq!(d.offset + d.len, log.chunks[first + 1].0.chunk_start_offset, "skipped up to the next chunk: {d}");
    assert_eq!(s.message_count(), expected.len() as u64);
    // Unknown without a summary (and said so).
    assert_eq!(d.messages, None);
    assert!(d.to_string().contains("unknown number of messages"), "{d}");

    let fixed = dir.path().join("fixed.mcap");
    recover(&p, &fixed).unwrap();
    let got = recovered(&fixed);
    assert_eq!(got, expected);
    // Nothing after the cut, nothing of the damaged chunk.
    expected.retain(|m| log.chunks[first].1.contains(m));
    assert!(expected.is_empty());
}

/// The same garbage over the first chunk of a log cut short: no summary repeats the schemas
/// and channels, so no message can be attributed to a topic. The reader says which channels
/// were lost and how many messages they had; `recover` refuses (no output) instead of writing
/// an empty log.
#[test]
fn lost_channels_without_a_summary_are_reported_and_recover_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(&dir.path().join("intact.mcap"));
    let mut bytes = overwrite(&log.bytes, 100, &garbage(4000, 7));
    bytes.truncate(bytes.len() - 3000);
    let p = dir.path().join("headcut.mcap");
    std::fs::write(&p, &bytes).unwrap();

    let s = read_log(&p).unwrap();
    assert!(matches!(s.end, LogEnd::Unfinished { .. }));
    assert_eq!(s.message_count(), 0);
    let lost: Vec<_> = s.damage.iter().filter(|d| d.kind == DamageKind::Channel).collect();
    assert_eq!(lost.len(), 4, "{:?}", s.damage);
    assert!(lost.iter().all(|d| d.messages.unwrap() > 100 && d.reason.contains("channel record")), "{lost:?}");

    let fixed = dir.path().join("fixed.mcap");
    let e = recover(&p, &fixed).unwrap_err();
    assert!(matches!(e, ReadError::Unrecoverable { .. }), "{e}");
    assert!(e.to_string().contains("no message could be read"), "{e}");
    assert!(!fixed.exists());
}

/// A byte of the summary section flipped: its CRC fails, its index and statistics are not
/// used, every message is still read, and `recover` rewrites them all.
#[test]
fn the_summary_crc_is_checked() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(&dir.path().join("intact.mcap"));
    let footer = mcap::read::footer(&log.bytes).unwrap();
    let at = footer.summary_start as usize + 40;
    let mut bytes = log.bytes.clone();
    bytes[at] ^= 0x10;
    let p = dir.path().join("summary.mcap");
    std::fs::write(&p, &bytes).unwrap();

    let s = read_log(&p).unwrap();
    assert_eq!(s.damage.len(), 1, "{:?}", s.damage);
    assert_eq!(s.damage[0].kind, DamageKind::Summary);
    assert!(s.damage[0].reason.contains("CRC mismatch"), "{}", s.damage[0]);
    assert_eq!((s.message_count(), s.indexed_chunks, s.summary_message_count), (log.all().len() as u64, 0, None));
    assert!(delivered(&p).1.is_err());
    let fixed = dir.path().join("fixed.mcap");
    recover(&p, &fixed).unwrap();
    assert_eq!(recovered(&fixed), log.all());
}

/// A log cut short without damage is unfinished, not damaged: every message up to the cut is
/// delivered and nothing is reported lost.
#[test]
fn a_cut_log_is_unfinished_not_damaged() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(&dir.path().join("intact.mcap"));
    let k = log.chunks.len() / 2;
    let cut = (log.chunks[k].0.chunk_start_offset + 100) as usize;
    let p = dir.path().join("cut.mcap");
    std::fs::write(&p, &log.bytes[..cut]).unwrap();
    let (got, r) = delivered(&p);
    let s = r.unwrap();
    let LogEnd::Unfinished { reason } = &s.end else { panic!("{:?}", s.end) };
    let at = log.chunks[k].0.chunk_start_offset;
    assert!(reason.starts_with(&format!("read stopped after {at} of {cut} bytes")), "{reason}");
    assert!(s.damage.is_empty(), "{:?}", s.damage);
    assert_eq!(got, log.chunks[..k].iter().flat_map(|(_, m)| m.iter().cloned()).collect::<Vec<_>>());
}

mod any_damage {
    //! Any run of changed bytes in the data section of a finished log loses exactly the chunks
    //! it changes, and `recover` keeps every other message; cut before its summary, the same
    //! unless the first chunk (every schema and channel) is hit, when nothing can be read and
    //! `recover` says so. (A chunk's two time fields are the only bytes of it no CRC covers:
    //! changing them alone loses nothing.)

    use super::*;
    use proptest::prelude::*;

    fn log() -> &'static (tempfile::TempDir, Log) {
        static LOG: std::sync::OnceLock<(tempfile::TempDir, Log)> = std::sync::OnceLock::new();
        LOG.get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let log = write_log(&dir.path().join("intact.mcap"));
            (dir, log)
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]
        #[test]
        fn exactly_the_changed_chunks_are_lost(at in 0.0..1.0f64, len in 1usize..6000, seed in 1u64..u64::MAX) {
            let (dir, log) = log();
            let summary_start = mcap::read::footer(&log.bytes).unwrap().summary_start as usize;
            // After the header, before the data end record.
            let (lo, hi) = (50, summary_start - 13);
            let len = len.min(hi - lo);
            let from = lo + ((hi - lo - len) as f64 * at) as usize;
            let mut bytes = log.bytes.clone();
            for (b, g) in bytes[from..from + len].iter_mut().zip(garbage(len, seed)) {
                *b ^= g | 1;
            }
            let p = dir.path().join(format!("any{seed}.mcap"));
            std::fs::write(&p, &bytes).unwrap();
            let (from, to) = (from as u64, (from + len) as u64);
            let lost: Vec<usize> = log.chunks_hit(from, to)
                .into_iter()
                .filter(|&k| {
                    let c = log.chunks[k].0.chunk_start_offset;
                    let times = (c + 9, c + 25);
                    !(from >= times.0 && to <= times.1)
                })
                .collect();
            let expected = log.without(&lost);
            let s = read_log(&p).unwrap();
            prop_assert_eq!(&s.end, &LogEnd::Complete);
            prop_assert!(s.is_damaged() || lost.is_empty(), "{:?}", s.damage);
            prop_assert_eq!(s.lost_messages(), Some((log.all().len() - expected.len()) as u64), "{:?}", s.damage);
            let fixed = dir.path().join(format!("any{seed}-fixed.mcap"));
            match recover(&p, &fixed) {
                Ok(_) => prop_assert_eq!(recovered(&fixed), expected.clone()),
                // Only when nothing was left.
                Err(e) => prop_assert!(expected.is_empty(), "{}", e),
            }
            let _ = std::fs::remove_file(&p);
            let _ = std::fs::remove_file(&fixed);

            // The same without the summary (cut before the data end record; read, not mapped):
            // the schemas and channels are only in the first chunk.
            std::fs::write(&p, &bytes[..summary_start - 13]).unwrap();
            let s = read_log(&p).unwrap();
            prop_assert!(matches!(s.end, LogEnd::Unfinished { .. }), "{:?}", s.end);
            let expected = if lost.contains(&0) { Vec::new() } else { expected };
            prop_assert_eq!(s.message_count(), expected.len() as u64, "{:?}", s.damage);
            match recover(&p, &fixed) {
                Ok(_) => prop_assert_eq!(recovered(&fixed), expected),
                Err(e) => prop_assert!(expected.is_empty() && matches!(e, ReadError::Unrecoverable { .. }), "{}", e),
            }
            let _ = std::fs::remove_file(&p);
            let _ = std::fs::remove_file(&fixed);
        }
    }
}

/// The chunk of `log` with messages in the middle of the file.
fn middle_chunk(log: &Log) -> usize {
    let with: Vec<usize> = (0..log.chunks.len()).filter(|&k| !log.chunks[k].1.is_empty()).collect();
    with[with.len() / 2]
}

/// One changed byte, the opcode of a chunk (0x06 → 0x99): its length still frames, so a reader
/// skipping unknown records (as MCAP allows) would pass over it in silence. The summary's chunk
/// index has a chunk there: reported as that chunk's damage (its offset, its messages), refused
/// by `for_each_message`, dropped by `recover`. Without the summary (an unfinished copy), the
/// unknown opcode in a file of cbrc-recorder is damage too.
#[test]
fn a_chunk_whose_opcode_is_changed_is_damage_not_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(&dir.path().join("intact.mcap"));
    let total = log.all().len() as u64;
    let k = middle_chunk(&log);
    let (ci, msgs) = &log.chunks[k];
    let p = dir.path().join("opcode.mcap");
    std::fs::write(&p, overwrite(&log.bytes, ci.chunk_start_offset as usize, &[0x99])).unwrap();

    let s = read_log(&p).unwrap();
    assert_eq!(s.damage.len(), 1, "{:?}", s.damage);
    let d = &s.damage[0];
    assert_eq!((d.kind, d.offset, d.len), (DamageKind::Chunk, ci.chunk_start_offset, ci.chunk_length), "{d}");
    assert_eq!(d.messages, Some(msgs.len() as u64), "{d}");
    assert!(d.reason.contains("0x99") && d.reason.contains("chunk index"), "{d}");
    assert_eq!(s.message_count(), total - msgs.len() as u64);
    assert_eq!(s.lost_messages(), Some(msgs.len() as u64));
    let (_, r) = delivered(&p);
    assert!(matches!(r, Err(ReadError::Damaged { .. })), "{r:?}");
    let fixed = dir.path().join("fixed.mcap");
    recover(&p, &fixed).unwrap();
    assert_eq!(recovered(&fixed), log.without(&[k]));

    // Without the summary: the unknown opcode alone.
    let cut = dir.path().join("cut.mcap");
    let end = log.chunks.last().unwrap().0.chunk_start_offset as usize;
    std::fs::write(&cut, &overwrite(&log.bytes, ci.chunk_start_offset as usize, &[0x99])[..end]).unwrap();
    let s = read_log(&cut).unwrap();
    assert_eq!(s.damage.len(), 1, "{:?}", s.damage);
    assert_eq!((s.damage[0].kind, s.damage[0].offset), (DamageKind::Bytes, ci.chunk_start_offset));
    assert!(s.damage[0].reason.contains("unknown opcode 0x99"), "{}", s.damage[0]);
    assert_eq!(s.damage[0].messages, Some(msgs.len() as u64), "its message indexes counted");
}

/// The configuration record (`cbrc-config`) damaged: its length made huge, its opcode changed, or
/// run over by garbage with the first chunk. No message is lost, but the configuration is: the
/// summary's metadata index names it, `read_log` reports it (a `Metadata` part, and in
/// `lost_metadata`), and `recover` says so in its output, whose `lost_metadata` has it too.
#[test]
fn a_lost_configuration_record_is_reported_and_carried_by_recover() {
    let dir = tempfile::tempdir().unwrap();
    let toml = "[crane]\nname = \"custom\"\n".repeat(20);
    let log = write_log_with(&dir.path().join("intact.mcap"), Some(&toml));
    let intact = read_log(dir.path().join("intact.mcap")).unwrap();
    assert!(intact.damage.is_empty() && intact.lost_metadata.is_empty(), "{:?}", intact.damage);
    assert_eq!(intact.metadata[META_CONFIG]["toml"], toml);
    let summary = mcap::Summary::read(&log.bytes).unwrap().unwrap();
    let mi = summary.metadata_indexes.iter().find(|m| m.name == META_CONFIG).unwrap();
    let at = mi.offset as usize;
    let first = &log.chunks[0].0;
    let cases = [
        ("len", overwrite(&log.bytes, at + 1, &(1u64 << 40).to_le_bytes())),
        ("opcode", overwrite(&log.bytes, at, &[0x42])),
        (
            "garbage",
            overwrite(
                &log.bytes,
                first.chunk_start_offset as usize + 30,
                &garbage(at + 20 - 30 - first.chunk_start_offset as usize, 3),
            ),
        ),
    ];
    for (name, bytes) in cases {
        let p = dir.path().join(format!("{name}.mcap"));
        std::fs::write(&p, bytes).unwrap();
        let s = read_log(&p).unwrap();
        assert!(s.metadata_lost(META_CONFIG), "{name}: {:?}", s.damage);
        assert!(!s.metadata.contains_key(META_CONFIG), "{name}");
        let d = s.damage.iter().find(|d| d.kind == DamageKind::Metadata && d.offset == mi.offset);
        let d = d.unwrap_or_else(|| panic!("{name}: {:?}", s.damage));
        assert!(d.to_string().contains("\"cbrc-config\""), "{name}: {d}");
        let fixed = dir.path().join(format!("{name}-fixed.mcap"));
        let from = recover(&p, &fixed).unwrap();
        assert!(from.metadata_lost(META_CONFIG), "{name}");
        let after = read_log(&fixed).unwrap();
        assert!(after.damage.is_empty(), "{name}: {:?}", after.damage);
        assert!(after.metadata_lost(META_CONFIG), "{name}: the recovered file says the configuration was lost");
        let lost = &after.metadata["cbrc-recover"]["metadata_lost"];
        assert!(lost.lines().any(|l| l == META_CONFIG), "{name}: {lost}");
        // A copy of the copy still says so.
        let again = dir.path().join(format!("{name}-again.mcap"));
        recover(&fixed, &again).unwrap();
        assert!(read_log(&again).unwrap().metadata_lost(META_CONFIG), "{name}");
    }
}

/// The log up to its last chunk's records (no summary, footer: as the crafted files are) with
/// chunk `k`'s records changed by `edit` and the chunk written again, its CRC valid.
fn rewrite_chunk(log: &Log, k: usize, edit: impl FnOnce(&mut Vec<u8>)) -> Vec<u8> {
    let le = |b: &[u8]| b.iter().rev().fold(0u64, |a, &x| (a << 8) | u64::from(x));
    let ci = &log.chunks[k].0;
    let (start, len) = (ci.chunk_start_offset as usize, ci.chunk_length as usize);
    let body = &log.bytes[start + 9..start + len];
    let name_len = le(&body[28..32]) as usize;
    assert_eq!(&body[32..32 + name_len], b"zstd");
    let data = &body[40 + name_len..];
    let mut records = zstd::bulk::decompress(data, le(&body[16..24]) as usize).unwrap();
    edit(&mut records);
    let packed = zstd::bulk::compress(&records, 1).unwrap();
    let mut chunk = body[..16].to_vec();
    chunk.extend((records.len() as u64).to_le_bytes());
    chunk.extend(crc32fast::hash(&records).to_le_bytes());
    chunk.extend((name_len as u32).to_le_bytes());
    chunk.extend(b"zstd");
    chunk.extend((packed.len() as u64).to_le_bytes());
    chunk.extend(&packed);
    let mut out = log.bytes[..start].to_vec();
    out.push(0x06);
    out.extend((chunk.len() as u64).to_le_bytes());
    out.extend(&chunk);
    let end = &log.chunks.last().unwrap().0;
    out.extend(&log.bytes[start + len..(end.chunk_start_offset + end.chunk_length) as usize]);
    out
}

/// The byte offsets of the message records in a chunk's records.
fn message_records(records: &[u8]) -> Vec<usize> {
    let le = |b: &[u8]| b.iter().rev().fold(0u64, |a, &x| (a << 8) | u64::from(x));
    let (mut pos, mut found) = (0, Vec::new());
    while pos < records.len() {
        if records[pos] == 0x05 {
            found.push(pos);
        }
        pos += 9 + le(&records[pos + 1..pos + 9]) as usize;
    }
    found
}

/// Chunks whose CRC is valid but whose content is not what a writer writes (crafted): a message
/// on a channel declared nowhere, a message record whose length overruns its chunk, a `HalSteps`
/// record 20 bytes short, one whose CDR header is 0xff. `read_log` reports each (what, where,
/// how many) instead of failing on the whole file; `recover` drops just that, keeps every other
/// message, and writes a file every message of which has its schema's size.
#[test]
fn malformed_records_in_a_valid_chunk_are_dropped_and_named() {
    let dir = tempfile::tempdir().unwrap();
    let log = write_log(&dir.path().join("intact.mcap"));
    let k = middle_chunk(&log);
    let msgs = &log.chunks[k].1;
    let all_but_k = log.without(&[k]);
    let le = |b: &[u8]| b.iter().rev().fold(0u64, |a, &x| (a << 8) | u64::from(x));
    // The first hal/steps message of the chunk.
    let summary = mcap::Summary::read(&log.bytes).unwrap().unwrap();
    let steps = summary.channels.values().find(|c| c.topic.ends_with("hal/steps")).unwrap().id;
    let steps_at = |r: &[u8]| *message_records(r).iter().find(|&&p| le(&r[p + 9..p + 11]) == u64::from(steps)).unwrap();
    let first_steps = msgs.iter().position(|m| m.0.ends_with("hal/steps")).unwrap();
    let mut one_less = all_but_k.clone();
    let before: usize = log.chunks[..k].iter().map(|(_, m)| m.len()).sum();
    one_less.splice(before..before, msgs.iter().enumerate().filter(|(i, _)| *i != first_steps).map(|(_, m)| m.clone()));
    /// A crafted file: its name, bytes, the damage expected (kind and text) and the messages kept.
    type Case = (&'static str, Vec<u8>, DamageKind, &'static str, Vec<Msg>);
    let mut cases: Vec<Case> = Vec::new();
    cases.push((
        "channel",
        rewrite_chunk(&log, k, |r| {
            let p = steps_at(r);
            r[p + 9..p + 11].copy_from_slice(&999u16.to_le_bytes());
        }),
        DamageKind::Channel,
        "channel 999: declared nowhere",
        one_less.clone(),
    ));
    cases.push((
        "overrun",
        rewrite_chunk(&log, k, |r| {
            let p = message_records(r)[3];
            let n = r.len() as u64;
            r[p + 1..p + 9].copy_from_slice(&n.to_le_bytes());
        }),
        DamageKind::Chunk,
        "overruns",
        all_but_k.clone(),
    ));
    cases.push((
        "short",
        rewrite_chunk(&log, k, |r| {
            let p = steps_at(r);
            let n = le(&r[p + 1..p + 9]);
            r[p + 1..p + 9].copy_from_slice(&(n - 20).to_le_bytes());
            let end = p + 9 + n as usize;
            r.drain(end - 20..end);
        }),
        DamageKind::Message,
        "its record is 80 bytes, its schema cbrc/HalSteps has 100",
        one_less.clone(),
    ));
    cases.push((
        "header",
        rewrite_chunk(&log, k, |r| {
            let p = steps_at(r);
            r[p + 9 + 22..p + 9 + 26].copy_from_slice(&[0xff; 4]);
        }),
        DamageKind::Message,
        "does not start with the CDR header",
        one_less.clone(),
    ));
    for (name, bytes, kind, says, kept) in cases {
        let p = dir.path().join(format!("{name}.mcap"));
        std::fs::write(&p, bytes).unwrap();
        let s = read_log(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(s.damage.len(), 1, "{name}: {:?}", s.damage);
        let d = &s.damage[0];
        assert_eq!(d.kind, kind, "{name}: {d}");
        assert!(d.to_string().contains(says), "{name}: {d}");
        let lost = (log.all().len() - kept.len()) as u64;
        assert_eq!(d.messages, Some(lost), "{name}: {d}");
        assert_eq!(s.lost_messages(), Some(lost), "{name}");
        let (_, r) = delivered(&p);
        assert!(r.is_err(), "{name}: a reader of the messages stops");

        let fixed = dir.path().join(format!("{name}-fixed.mcap"));
        let from = recover(&p, &fixed).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(from.damage, s.damage, "{name}");
        assert_eq!(recovered(&fixed), kept, "{name}");
        let meta = &read_log(&fixed).unwrap().metadata["cbrc-recover"];
        assert_eq!(meta["messages_lost"], lost.to_string(), "{name}");
        // Every message of the output has its schema's size (what `cbrc log export` checks).
        for_each_message(&fixed, |m| {
            Layout::of(m.schema_name).unwrap().body(m.data).map(|_| ()).map_err(|e| e.to_string())
        })
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

/// A record of a message's size whose CDR header is wrong is told apart from a record of the
/// wrong size (both were "record of N bytes, expected N").
#[test]
fn a_wrong_cdr_header_is_named_as_such() {
    let layout = Layout::of("cbrc/HalSteps").unwrap();
    let mut r = encode(&HalSteps::default());
    r[..4].copy_from_slice(&[0xff; 4]);
    let e = layout.body(&r).unwrap_err().to_string();
    assert!(e.contains("does not start with the CDR header") && e.contains("ff ff ff ff"), "{e}");
    let e = layout.body(&r[..80]).unwrap_err().to_string();
    assert!(e.contains("record of 80 bytes, expected 100"), "{e}");
}
