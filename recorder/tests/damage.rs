//! Damaged logs: a log written by the recorder's writer (four topics, a few hundred messages
//! in two dozen chunks) is damaged the ways disks and copies damage files — bytes overwritten
//! inside a chunk, a run of garbage over the first chunk, the summary section hit, the end cut
//! off — and what `read_log`, `for_each_message` and `recover` make of it is checked against
//! the `mcap` crate's own reading of the intact file: exactly the messages of the intact chunks
//! are read, never one of a damaged chunk, and the damage is reported with its offset, time
//! range and message count.

use std::collections::BTreeMap;
use std::path::Path;

use cbrc_recorder::topics::TopicSpec;
use cbrc_recorder::{encode, for_each_message, read_log, recover, DamageKind, LogEnd, LogWriter, ReadError};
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
    let specs = [
        TopicSpec::of::<HalSteps>(topic::HAL_STEPS),
        TopicSpec::of::<HalTension>(topic::HAL_TENSION),
        TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE),
        TopicSpec::of::<SimTruth>(topic::SIM_TRUTH),
    ];
    let mut w = LogWriter::create(path, false, "dmg", &specs, BTreeMap::new()).unwrap();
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
    let chunks: u64 = s.damage.iter().map(|d| d.chunks.unwrap()).sum();
    assert_eq!(chunks, lost.len() as u64, "{:?}", s.damage);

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
