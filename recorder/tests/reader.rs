//! The reader on files made by hand: foreign, empty and truncated files give clear errors or
//! an `Unfinished` summary, never a panic; records of the wrong size or header are refused.

use std::collections::BTreeMap;
use std::io::BufWriter;

use cbrc_recorder::{decode, encode, read_log, recover, DecodeError, LogEnd, ReadError};
use cbrc_shm_schema::{HalSteps, HalTension, Message};

/// Writes a small log the way the recorder does: 2 channels, `n` messages each, flushed
/// (chunk closed) every 50 messages.
fn write_log(path: &std::path::Path, n: u64) -> Vec<HalSteps> {
    let file = std::fs::File::create(path).unwrap();
    let mut w =
        mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)).create(BufWriter::new(file)).unwrap();
    let s1 = w.add_schema(HalSteps::SCHEMA_NAME, "ros2msg", HalSteps::ros2msg().as_bytes()).unwrap();
    let s2 = w.add_schema(HalTension::SCHEMA_NAME, "ros2msg", HalTension::ros2msg().as_bytes()).unwrap();
    let c1 = w.add_channel(s1, "cbrc/x/hal/steps", "cdr", &BTreeMap::new()).unwrap();
    let c2 = w.add_channel(s2, "cbrc/x/hal/tension", "cdr", &BTreeMap::new()).unwrap();
    let mut sent = Vec::new();
    for i in 1..=n {
        let m = HalSteps { t_ns: i * 1000, seq: i, steps: [i as i64, 0], ..Default::default() };
        let h = mcap::records::MessageHeader {
            channel_id: c1,
            sequence: i as u32,
            log_time: m.t_ns,
            publish_time: m.t_ns + 1,
        };
        w.write_to_known_channel(&h, &encode(&m)).unwrap();
        let t = HalTension { t_ns: i * 1000, seq: i, tension_n: i as f64, ..Default::default() };
        let h = mcap::records::MessageHeader { channel_id: c2, ..h };
        w.write_to_known_channel(&h, &encode(&t)).unwrap();
        sent.push(m);
        if i % 50 == 0 {
            w.flush().unwrap();
        }
    }
    w.finish().unwrap();
    sent
}

#[test]
fn complete_file_summary() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.mcap");
    write_log(&p, 300);
    let s = read_log(&p).unwrap();
    assert_eq!(s.end, LogEnd::Complete);
    assert_eq!(s.message_count(), 600);
    let t = s.topic("hal/steps").unwrap();
    assert_eq!((t.count, t.first_log_time, t.last_log_time), (300, Some(1000), Some(300_000)));
    assert_eq!(t.schema_name, "cbrc/HalSteps");
    assert_eq!(s.summary_message_count, Some(600));
    assert!(s.indexed_chunks >= 6);
}

#[test]
fn foreign_and_empty_files_are_refused_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let e = read_log(&empty).unwrap_err();
    assert!(matches!(e, ReadError::NotMcap { .. }), "{e}");
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, b"hello, this is not a log at all\n").unwrap();
    let e = read_log(&text).unwrap_err();
    assert!(e.to_string().contains("not an MCAP file"), "{e}");
    let e = read_log(dir.path().join("missing.mcap")).unwrap_err();
    assert!(matches!(e, ReadError::Io { .. }), "{e}");
    let magic_only = dir.path().join("magic.mcap");
    std::fs::write(&magic_only, mcap::MAGIC).unwrap();
    assert!(read_log(&magic_only).is_err());
}

#[test]
fn every_truncation_reads_a_prefix_without_panicking() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("full.mcap");
    let sent = write_log(&p, 300);
    let bytes = std::fs::read(&p).unwrap();
    let cut = dir.path().join("cut.mcap");
    let mut last_count = 0;
    let mut cuts = 0;
    for len in (0..bytes.len()).step_by(37).chain([bytes.len() - 1, bytes.len() - 8]) {
        std::fs::write(&cut, &bytes[..len]).unwrap();
        match read_log(&cut) {
            Ok(s) => {
                assert!(matches!(s.end, LogEnd::Unfinished { .. }), "cut at {len} of {} read as complete", bytes.len());
                let n = s.topic("hal/steps").map_or(0, |t| t.count);
                assert!(n >= last_count || len >= bytes.len() - 8, "count went down at cut {len}");
                last_count = last_count.max(n);
                // Recovered messages are a prefix of what was written.
                let mut got = Vec::new();
                cbrc_recorder::for_each_message(&cut, |m| {
                    if m.topic.ends_with("hal/steps") {
                        got.push(decode::<HalSteps>(m.data).map_err(|e| e.to_string())?);
                    }
                    Ok(())
                })
                .unwrap();
                assert_eq!(got[..], sent[..got.len()]);
                cuts += 1;
            }
            Err(e) => assert!(len < 64 && matches!(e, ReadError::NotMcap { .. }), "cut at {len}: {e}"),
        }
    }
    assert!(cuts > 100);
    // Everything before the summary section survives a cut inside it.
    assert_eq!(last_count, 300);

    // A cut file recovers into a complete one.
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let before = read_log(&cut).unwrap();
    let fixed = dir.path().join("fixed.mcap");
    recover(&cut, &fixed).unwrap();
    let after = read_log(&fixed).unwrap();
    assert_eq!(after.end, LogEnd::Complete);
    assert_eq!(after.message_count(), before.message_count());
    // recover refuses to overwrite.
    assert!(recover(&cut, &fixed).is_err());
}

#[test]
fn decode_checks_header_and_length() {
    let m = HalSteps { t_ns: 1, seq: 2, ..Default::default() };
    let b = encode(&m);
    assert_eq!(decode::<HalSteps>(&b).unwrap(), m);
    assert!(matches!(decode::<HalSteps>(&b[..b.len() - 1]), Err(DecodeError::Length { .. })));
    let mut long = b.clone();
    long.push(0);
    assert!(matches!(decode::<HalSteps>(&long), Err(DecodeError::Length { .. })));
    let mut be = b.clone();
    be[1] = 0x00; // CDR_BE
    let e = decode::<HalSteps>(&be).unwrap_err();
    assert!(e.to_string().contains("encapsulation"), "{e}");
    assert!(decode::<HalTension>(&b).is_err());
}

mod corrupted {
    //! Property test of the reader path: any corruption of a valid log (bytes overwritten,
    //! a range cut out, garbage spliced in) gives a summary or a `ReadError`, never a panic,
    //! and every message read decodes or is refused with a `DecodeError`.

    use super::*;
    use proptest::prelude::*;

    fn log_bytes() -> &'static [u8] {
        static BYTES: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
        BYTES.get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("valid.mcap");
            write_log(&p, 200);
            std::fs::read(&p).unwrap()
        })
    }

    #[derive(Debug, Clone)]
    enum Damage {
        Overwrite { at: usize, bytes: Vec<u8> },
        Cut { from: usize, len: usize },
        Splice { at: usize, bytes: Vec<u8> },
    }

    fn damage() -> impl Strategy<Value = Damage> {
        let n = log_bytes().len();
        prop_oneof![
            (0..n, proptest::collection::vec(any::<u8>(), 1..16))
                .prop_map(|(at, bytes)| Damage::Overwrite { at, bytes }),
            (0..n, 1..512usize).prop_map(|(from, len)| Damage::Cut { from, len }),
            (0..n, proptest::collection::vec(any::<u8>(), 1..64)).prop_map(|(at, bytes)| Damage::Splice { at, bytes }),
        ]
    }

    fn apply(d: &Damage) -> Vec<u8> {
        let mut v = log_bytes().to_vec();
        match d {
            Damage::Overwrite { at, bytes } => {
                for (i, b) in bytes.iter().enumerate() {
                    if let Some(x) = v.get_mut(at + i) {
                        *x = *b;
                    }
                }
            }
            Damage::Cut { from, len } => {
                let end = (from + len).min(v.len());
                v.drain(*from..end);
            }
            Damage::Splice { at, bytes } => {
                let tail = v.split_off(*at);
                v.extend_from_slice(bytes);
                v.extend_from_slice(&tail);
            }
        }
        v
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]
        #[test]
        fn damaged_logs_never_panic(d in damage()) {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("damaged.mcap");
            std::fs::write(&p, apply(&d)).unwrap();
            let _ = read_log(&p);
            let _ = cbrc_recorder::for_each_message(&p, |m| {
                // Either a message or a clear refusal; the layout reader likewise.
                let _ = decode::<HalSteps>(m.data);
                if let Ok(l) = cbrc_recorder::fields::Layout::of(m.schema_name) {
                    if let Ok(body) = l.body(m.data) {
                        for c in &l.columns {
                            let _ = cbrc_recorder::fields::read(c, body, 0);
                        }
                    }
                }
                Ok(())
            });
            let fixed = dir.path().join("fixed.mcap");
            if recover(&p, &fixed).is_ok() {
                // What recover writes is a complete file.
                let s = read_log(&fixed).unwrap();
                prop_assert_eq!(s.end, LogEnd::Complete);
            }
        }
    }
}
