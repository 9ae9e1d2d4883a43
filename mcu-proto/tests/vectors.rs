//! The shared test vectors (`testdata/vectors.txt`): frames both sides must produce and accept
//! byte for byte. This test checks the Rust codec against them; `make -C firmware host-test`
//! checks the firmware's C codec against the same file. `CBRC_WRITE_VECTORS=1` rewrites the file
//! from the list below (then review the diff: the file is the contract).

use cbrc_mcu_proto::frame::{Decoder, Frame};
use cbrc_mcu_proto::msg::{Command, IdentifyInfo, Response, Segment, StatusInfo};

enum Msg {
    C(Command),
    R(Response),
}

fn list() -> Vec<(u8, Msg)> {
    use Msg::*;
    vec![
        (0, C(Command::Identify { resync: true })),
        (1, C(Command::GetClock)),
        (2, C(Command::GetStatus)),
        (3, C(Command::GetPosition)),
        (4, C(Command::Enable)),
        (5, C(Command::Disable)),
        (6, C(Command::EStop)),
        (0x7E, C(Command::Reset)),
        (8, C(Command::SetStepClock { axis: 1, clock_ticks: 0x1234_5678 })),
        (
            9,
            C(Command::QueueStep(Segment {
                axis: 0,
                dir_positive: true,
                interval_ticks: 2000,
                count: 100,
                add_ticks: -3,
            })),
        ),
        (
            255,
            C(Command::QueueStep(Segment {
                axis: 1,
                dir_positive: false,
                interval_ticks: 0x7E7E_7E7E,
                count: 65535,
                add_ticks: 0,
            })),
        ),
        (10, C(Command::SetPosition { steps: [1393, -70_000] })),
        (
            0,
            R(Response::Identify(IdentifyInfo {
                protocol_version: 3,
                build: 0xDEAD_BEEF,
                clock_hz: 2_000_000,
                queue_capacity: 16,
                watchdog_ms: 250,
                step_mode: 1,
                axes: 2,
            })),
        ),
        (4, R(Response::Done { clock_ticks: 123_456 })),
        (9, R(Response::Queued { axis: 0, free_slots: 15, start_delay_ticks: 0 })),
        (10, R(Response::Queued { axis: 1, free_slots: 3, start_delay_ticks: 0x0001_7E48 })),
        (1, R(Response::Clock { clock_ticks: u32::MAX })),
        (
            2,
            R(Response::Status(StatusInfo {
                clock_ticks: 42,
                flags: 3,
                faults: 1,
                queue_free: [16, 7],
                rx_errors: 2,
                late_steps: 0,
            })),
        ),
        (
            5,
            R(Response::Status(StatusInfo {
                clock_ticks: 7,
                flags: 9,
                faults: 0,
                queue_free: [16, 16],
                rx_errors: 0,
                late_steps: 0,
            })),
        ),
        (3, R(Response::Position { clock_ticks: 99, steps: [-1, 70_000] })),
        (12, R(Response::Nak { expected_seq: 12 })),
        (7, R(Response::Unsynced)),
        (8, R(Response::Rejected { command_id: 0x0A, reason: 3 })),
    ]
}

fn line(seq: u8, m: &Msg) -> String {
    let (payload, desc) = match m {
        Msg::C(c) => (c.to_payload(), format!("{c:?}")),
        Msg::R(r) => (r.to_payload(), format!("{r:?}")),
    };
    let bytes = Frame::new(seq, &payload).unwrap().to_bytes();
    let hex: Vec<String> = bytes.iter().map(|b| format!("{b:02x}")).collect();
    let dir = if matches!(m, Msg::C(_)) { "cmd" } else { "rsp" };
    format!("{} ; {dir} seq={seq} {desc}", hex.join(" "))
}

const PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/testdata/vectors.txt");

#[test]
fn vectors_file_matches_the_codec() {
    let header = "# cbrc protocol v3 test vectors: <frame bytes, hex> ; <cmd|rsp> seq=<n> <message>\n\
                  # Checked by mcu-proto/tests/vectors.rs (Rust) and `make -C firmware host-test` (C).\n";
    let want: String = header.to_string() + &list().iter().map(|(s, m)| line(*s, m) + "\n").collect::<String>();
    if std::env::var_os("CBRC_WRITE_VECTORS").is_some() {
        std::fs::write(PATH, &want).unwrap();
    }
    let have = std::fs::read_to_string(PATH).expect("testdata/vectors.txt");
    assert_eq!(have, want, "the vectors file and the codec disagree");
    // And each line decodes back to its message.
    for l in have.lines().filter(|l| !l.starts_with('#')) {
        let (hex, desc) = l.split_once(" ; ").unwrap();
        let bytes: Vec<u8> = hex.split(' ').map(|h| u8::from_str_radix(h, 16).unwrap()).collect();
        let frames = Decoder::new().feed_collect(&bytes);
        let [Ok(f)] = frames.as_slice() else { panic!("{l}: {frames:?}") };
        let text = if desc.starts_with("cmd") {
            format!("{:?}", Command::decode(f.payload()).unwrap())
        } else {
            format!("{:?}", Response::decode(f.payload()).unwrap())
        };
        assert!(desc.ends_with(&text), "{l}");
        assert!(desc.contains(&format!("seq={} ", f.seq)), "{l}");
    }
}
