//! Property tests of the frame decoder, the messages and the link (host and MCU sides joined
//! by a faulty channel). The seed is fixed so a run is reproducible: the cases explore
//! arbitrary inputs, and a property that fails fails every time.

use cbrc_mcu_proto::device::{Action, McuLink};
use cbrc_mcu_proto::frame::{Decoder, Frame, FrameError, MAX_FRAME, MAX_PAYLOAD, SYNC};
use cbrc_mcu_proto::link::{FailCause, HostLink, LinkConfig, LinkEvent, LinkState};
use cbrc_mcu_proto::msg::{Command, IdentifyInfo, Response, Segment, StatusInfo};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

fn config(cases: u32) -> Config {
    Config { cases, rng_seed: RngSeed::Fixed(0xCB2C_0008), failure_persistence: None, ..Config::default() }
}

fn frame_strategy() -> impl Strategy<Value = Frame> {
    (any::<u8>(), proptest::collection::vec(any::<u8>(), 0..=MAX_PAYLOAD)).prop_map(|(s, p)| Frame::new(s, &p).unwrap())
}

fn segment() -> impl Strategy<Value = Segment> {
    (0u8..2, any::<bool>(), any::<u32>(), any::<u16>(), any::<i16>()).prop_map(|(axis, d, i, c, a)| Segment {
        axis,
        dir_positive: d,
        interval_ticks: i,
        count: c,
        add_ticks: a,
    })
}

fn command() -> impl Strategy<Value = Command> {
    prop_oneof![
        any::<bool>().prop_map(|resync| Command::Identify { resync }),
        Just(Command::GetClock),
        Just(Command::GetStatus),
        Just(Command::GetPosition),
        Just(Command::Enable),
        Just(Command::Disable),
        Just(Command::EStop),
        Just(Command::Reset),
        (any::<u8>(), any::<u32>()).prop_map(|(axis, clock_ticks)| Command::SetStepClock { axis, clock_ticks }),
        segment().prop_map(Command::QueueStep),
    ]
}

fn response() -> impl Strategy<Value = Response> {
    prop_oneof![
        (any::<u16>(), any::<u32>(), any::<u32>(), any::<u8>(), any::<u16>(), any::<u8>(), any::<u8>()).prop_map(
            |(v, b, c, q, w, s, a)| Response::Identify(IdentifyInfo {
                protocol_version: v,
                build: b,
                clock_hz: c,
                queue_capacity: q,
                watchdog_ms: w,
                step_mode: s,
                axes: a
            })
        ),
        any::<u32>().prop_map(|clock_ticks| Response::Done { clock_ticks }),
        (any::<u8>(), any::<u8>(), any::<u32>()).prop_map(|(axis, free_slots, start_delay_ticks)| Response::Queued {
            axis,
            free_slots,
            start_delay_ticks
        }),
        any::<u32>().prop_map(|clock_ticks| Response::Clock { clock_ticks }),
        (any::<u32>(), any::<[u8; 4]>(), any::<u16>(), any::<u16>()).prop_map(|(c, b, e, l)| Response::Status(
            StatusInfo {
                clock_ticks: c,
                flags: b[0],
                faults: b[1],
                queue_free: [b[2], b[3]],
                rx_errors: e,
                late_steps: l
            }
        )),
        (any::<u32>(), any::<[i32; 2]>()).prop_map(|(clock_ticks, steps)| Response::Position { clock_ticks, steps }),
        any::<u8>().prop_map(|expected_seq| Response::Nak { expected_seq }),
        Just(Response::Unsynced),
        (any::<u8>(), any::<u8>()).prop_map(|(command_id, reason)| Response::Rejected { command_id, reason }),
    ]
}

proptest! {
    #![proptest_config(config(512))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut d = Decoder::new();
        let mut mcu = McuLink::new();
        let mut host = HostLink::new(LinkConfig::default(), 0, 0);
        for f in d.feed_collect(&bytes).into_iter().flatten() {
            let _ = Command::decode(f.payload());
            let _ = Response::decode(f.payload());
            let _ = mcu.on_frame(&f);
        }
        host.on_bytes(&bytes, 1);
        host.poll(u64::MAX / 2);
        let _ = Command::decode(&bytes);
        let _ = Response::decode(&bytes);
        prop_assert!(d.pending() < MAX_FRAME);
    }

    #[test]
    fn frame_round_trip(f in frame_strategy()) {
        let mut d = Decoder::new();
        prop_assert_eq!(d.feed_collect(&f.to_bytes()), vec![Ok(f)]);
    }

    #[test]
    fn message_round_trip(c in command(), r in response()) {
        prop_assert_eq!(Command::decode(&c.to_payload()), Ok(c));
        prop_assert_eq!(Response::decode(&r.to_payload()), Ok(r));
    }

    /// A flipped bit is always detected: in the length byte by its parity, elsewhere by the
    /// CRC-16 (which detects every single-bit error); a flipped sync hides the frame.
    #[test]
    fn single_bit_corruption_detected(f in frame_strategy(), pos in any::<prop::sample::Index>(), bit in 0u8..8) {
        let mut bytes = f.to_bytes();
        let i = pos.index(bytes.len());
        bytes[i] ^= 1 << bit;
        // Trailing idle bytes complete any frame a corrupted length made longer.
        bytes.extend([0u8; MAX_FRAME]);
        let mut d = Decoder::new();
        let ok: Vec<_> = d.feed_collect(&bytes).into_iter().filter_map(Result::ok).collect();
        prop_assert!(ok.is_empty(), "corruption at byte {} bit {} not detected: {:?}", i, bit, ok);
    }

    #[test]
    fn resync_after_leading_garbage(garbage in proptest::collection::vec(any::<u8>(), 0..200), f in frame_strategy()) {
        let mut bytes = garbage.clone();
        bytes.extend(f.to_bytes());
        // The garbage may end in a sync and a length that swallows the frame's bytes: idle
        // bytes complete that false frame, whose CRC fails, and the rescan finds the real one.
        bytes.extend([0u8; MAX_FRAME]);
        let mut d = Decoder::new();
        let ok: Vec<_> = d.feed_collect(&bytes).into_iter().filter_map(Result::ok).collect();
        prop_assert_eq!(ok.last(), Some(&f), "garbage {:?}", garbage);
    }
}

#[test]
fn length_byte_corruption_detected_exhaustively() {
    // Every single-bit flip of the length byte, over frames of every payload length.
    let mut undetected = 0;
    let mut total = 0;
    for len in 0..=MAX_PAYLOAD {
        for seq in [0u8, 0x7E, 0xFF] {
            let payload: Vec<u8> = (0..len as u8).map(|i| i.wrapping_mul(37).wrapping_add(seq)).collect();
            let f = Frame::new(seq, &payload).unwrap();
            for bit in 0..8 {
                let mut bytes = f.to_bytes();
                bytes[1] ^= 1 << bit;
                bytes.extend([0u8; MAX_FRAME]);
                total += 1;
                if Decoder::new().feed_collect(&bytes).iter().any(|r| r.is_ok()) {
                    undetected += 1;
                }
            }
        }
    }
    assert_eq!(undetected, 0, "{undetected} of {total} length-byte flips undetected");
}

#[test]
fn errors_carry_the_offending_values() {
    let r = Decoder::new().feed_collect(&[SYNC, 0xF0]);
    assert_eq!(r, vec![Err(FrameError::BadLength { len: 0xF0, max: MAX_PAYLOAD as u8 })]);
    assert_eq!(
        r[0].unwrap_err().to_string(),
        "frame length byte 0xf0: not a payload length 0..=24 with even parity in bit 7"
    );
    let e = cbrc_mcu_proto::msg::Command::decode(&[0x0A, 0]).unwrap_err();
    assert_eq!(e.to_string(), "message 0x0a needs 11 payload bytes, got 2");
    assert_eq!(Command::decode(&[0x55]).unwrap_err().to_string(), "unknown message id 0x55");
}

/// A deterministic faulty channel between the two link ends: per frame, drop, duplicate,
/// hold back behind the next frame (reorder) or flip a bit, with the given probabilities.
struct Channel {
    rng: u64,
    p_drop: u32,
    p_dup: u32,
    p_reorder: u32,
    p_corrupt: u32,
    held: Option<Vec<u8>>,
    decoder: Decoder,
}

impl Channel {
    fn rand(&mut self) -> u32 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        (self.rng >> 32) as u32 % 1000
    }

    /// Bytes in → bytes delivered, split into frames to apply the faults per frame.
    fn pass(&mut self, bytes: &[u8], faults: bool) -> Vec<u8> {
        let mut frames = Vec::new();
        self.decoder.feed(bytes, |r| {
            if let Ok(f) = r {
                frames.push(f.to_bytes())
            }
        });
        let mut out = Vec::new();
        for mut f in frames {
            if !faults {
                if let Some(h) = self.held.take() {
                    out.extend(h);
                }
                out.extend(f);
                continue;
            }
            if self.rand() < self.p_drop {
                continue;
            }
            if self.rand() < self.p_corrupt {
                let i = self.rand() as usize % f.len();
                f[i] ^= 1 << (self.rand() % 8);
            }
            if self.rand() < self.p_reorder && self.held.is_none() {
                self.held = Some(f);
                continue;
            }
            out.extend(&f);
            if let Some(h) = self.held.take() {
                out.extend(h);
            }
            if self.rand() < self.p_dup {
                out.extend(&f);
            }
        }
        out
    }
}

fn channel(seed: u64, p: [u32; 4]) -> Channel {
    Channel {
        rng: seed | 1,
        p_drop: p[0],
        p_dup: p[1],
        p_reorder: p[2],
        p_corrupt: p[3],
        held: None,
        decoder: Decoder::new(),
    }
}

/// Runs `n` numbered commands through a faulty link; returns (executed by the MCU, answered at the host).
fn run_link(seed: u64, p: [u32; 4], n: u32) -> (Vec<u32>, Vec<u32>, Vec<LinkEvent>, u64) {
    let cfg = LinkConfig { retransmit_timeout_ns: 20_000_000, max_retransmits: 1000, nak_holdoff_ns: 5_000_000 };
    let mut host = HostLink::new(cfg, (seed >> 8) as u8, 0);
    let mut mcu = McuLink::new();
    let mut up = channel(seed, p);
    let mut down = channel(seed.rotate_left(17), p);
    let mut mcu_rx = Decoder::new();
    let mut executed = Vec::new();
    let mut answered = Vec::new();
    let mut other = Vec::new();
    let mut next = 0u32;
    let mut wire_up = Vec::new();
    let mut wire_down = Vec::new();
    for step in 0..200_000u64 {
        let now = step * 1_000_000;
        let faults = step < 3_000;
        while next < n && host.state() == LinkState::Ready {
            let c = Command::QueueStep(Segment {
                axis: 0,
                dir_positive: true,
                interval_ticks: next + 1,
                count: 1,
                add_ticks: 0,
            });
            if host.submit(c, now).is_err() {
                break;
            }
            next += 1;
        }
        let mut tx = Vec::new();
        host.take_tx(&mut tx);
        let delivered = up.pass(&std::mem::take(&mut wire_up), faults);
        wire_up = tx;
        for r in mcu_rx.feed_collect(&delivered) {
            let Ok(f) = r else { continue };
            match mcu.on_frame(&f) {
                Action::Execute { seq, command } => {
                    let resp = match command {
                        Command::QueueStep(s) => {
                            executed.push(s.interval_ticks - 1);
                            Response::Queued { axis: 0, free_slots: 16, start_delay_ticks: 0 }
                        }
                        Command::Identify { .. } => Response::Identify(IdentifyInfo {
                            protocol_version: cbrc_mcu_proto::PROTOCOL_VERSION,
                            build: 0,
                            clock_hz: 2_000_000,
                            queue_capacity: 16,
                            watchdog_ms: 250,
                            step_mode: 1,
                            axes: 2,
                        }),
                        _ => Response::Done { clock_ticks: 0 },
                    };
                    let (b, l) = mcu.complete(seq, &resp);
                    wire_down.extend_from_slice(&b[..l]);
                }
                Action::Reply { bytes, len } => wire_down.extend_from_slice(&bytes[..len]),
            }
        }
        let back = down.pass(&std::mem::take(&mut wire_down), faults);
        host.on_bytes(&back, now);
        host.poll(now);
        while let Some(e) = host.next_event() {
            match e {
                LinkEvent::Response { command: Command::QueueStep(s), .. } => answered.push(s.interval_ticks - 1),
                LinkEvent::Connected(_) => {}
                e => other.push(e),
            }
        }
        if !faults && answered.len() == n as usize && host.in_flight() == 0 {
            break;
        }
    }
    (executed, answered, other, host.stats().retransmitted_frames)
}

proptest! {
    #![proptest_config(config(48))]

    /// Dropped, duplicated, reordered and corrupted frames in both directions: every command is
    /// executed exactly once, in order, and answered exactly once, in order.
    #[test]
    fn link_survives_faults(seed in any::<u64>(), drop in 0u32..250, dup in 0u32..250, reorder in 0u32..250, corrupt in 0u32..150) {
        let n = 300;
        let (executed, answered, other, retransmitted) = run_link(seed, [drop, dup, reorder, corrupt], n);
        prop_assert!(drop < 50 || retransmitted > 0, "drops without retransmission");
        let want: Vec<u32> = (0..n).collect();
        let missing: Vec<_> = want.iter().filter(|w| !executed.contains(w)).collect();
        let twice: Vec<_> = executed.windows(2).filter(|w| w[0] >= w[1]).collect();
        prop_assert_eq!(&executed, &want, "missing {:?}, out of order/twice {:?}, other events {:?}", missing, twice, other);
        let dup: Vec<_> = answered.windows(2).filter(|w| w[0] >= w[1]).collect();
        let unanswered: Vec<_> = want.iter().filter(|w| !answered.contains(w)).collect();
        prop_assert_eq!(&answered, &want, "answered twice or out of order {:?}, unanswered {:?}", dup, unanswered);
        prop_assert!(other.is_empty(), "{:?}", other);
    }
}

#[test]
fn clean_link_needs_no_retransmission() {
    let (executed, answered, other, retransmitted) = run_link(7, [0, 0, 0, 0], 100);
    assert_eq!(retransmitted, 0);
    assert_eq!(executed, (0..100).collect::<Vec<_>>());
    assert_eq!(answered, executed);
    assert!(other.is_empty());
}

#[test]
fn mcu_reset_reports_lost_commands_and_reconnects() {
    let mut host = HostLink::new(LinkConfig::default(), 10, 0);
    let mut mcu = McuLink::new();
    let ident = Response::Identify(IdentifyInfo {
        protocol_version: cbrc_mcu_proto::PROTOCOL_VERSION,
        build: 0,
        clock_hz: 2_000_000,
        queue_capacity: 16,
        watchdog_ms: 250,
        step_mode: 1,
        axes: 2,
    });
    let exchange = |host: &mut HostLink, mcu: &mut McuLink, now: u64, deliver: bool| {
        let mut tx = Vec::new();
        host.take_tx(&mut tx);
        let mut back = Vec::new();
        for f in Decoder::new().feed_collect(&tx).into_iter().flatten() {
            match mcu.on_frame(&f) {
                Action::Execute { seq, command } => {
                    let r = if matches!(command, Command::Identify { .. }) {
                        ident
                    } else {
                        Response::Done { clock_ticks: 1 }
                    };
                    let (b, l) = mcu.complete(seq, &r);
                    back.extend_from_slice(&b[..l]);
                }
                Action::Reply { bytes, len } => back.extend_from_slice(&bytes[..len]),
            }
        }
        if deliver {
            host.on_bytes(&back, now);
        }
    };
    exchange(&mut host, &mut mcu, 1, true);
    assert!(matches!(host.next_event(), Some(LinkEvent::Connected(_))));
    host.submit(Command::Enable, 2).unwrap();
    // The MCU resets before the command arrives: it answers Unsynced.
    mcu = McuLink::new();
    exchange(&mut host, &mut mcu, 3, true);
    assert_eq!(host.next_event(), Some(LinkEvent::McuReset));
    assert!(matches!(host.next_event(), Some(LinkEvent::Lost { command: Command::Enable, .. })));
    assert_eq!(host.state(), LinkState::Connecting);
    exchange(&mut host, &mut mcu, 4, true);
    assert!(matches!(host.next_event(), Some(LinkEvent::Connected(_))));
    assert_eq!(host.state(), LinkState::Ready);
    // An unanswered link fails after the retransmission limit and says so.
    host.submit(Command::GetStatus, 5).unwrap();
    let mut t = 5;
    for _ in 0..20 {
        t += 50_000_000;
        host.poll(t);
    }
    assert_eq!(host.state(), LinkState::Failed);
    let ev: Vec<_> = std::iter::from_fn(|| host.next_event()).collect();
    assert!(ev.contains(&LinkEvent::Lost { seq: 13, command: Command::GetStatus }), "{ev:?}");
    assert!(ev.iter().any(|e| matches!(e, LinkEvent::Failed { rounds: 8 })), "{ev:?}");
}

/// An MCU that answers every frame with `answer(seq)`: the host's frames sent and its events
/// over `ms` milliseconds (the answers arrive 1 ms after their frame).
fn against(answer: impl Fn(u8) -> Response, ms: u64) -> (HostLink, usize, Vec<LinkEvent>) {
    let mut host = HostLink::new(LinkConfig::default(), 7, 0);
    let (mut dec, mut frames, mut events) = (Decoder::new(), 0, Vec::new());
    let mut out = Vec::new();
    for t in 0..ms {
        let now = t * 1_000_000;
        host.poll(now);
        host.take_tx(&mut out);
        let mut back = Vec::new();
        for f in dec.feed_collect(&out).into_iter().flatten() {
            frames += 1;
            back.extend(Frame::new(f.seq, &answer(f.seq).to_payload()).unwrap().to_bytes());
        }
        out.clear();
        host.on_bytes(&back, now + 500_000);
        events.extend(std::iter::from_fn(|| host.next_event()));
        if host.state() == LinkState::Failed {
            break;
        }
    }
    (host, frames, events)
}

#[test]
fn an_mcu_answering_identify_wrongly_gets_paced_retries_then_a_failed_link_that_says_so() {
    // It answered every Identify with Done: the host sent one at once per answer (45069 in 3 s
    // on a pty, 150 kB/s on a 25 kB/s line) and never failed.
    let (host, frames, events) = against(|_| Response::Done { clock_ticks: 5 }, 3000);
    assert_eq!(host.state(), LinkState::Failed, "{events:?}");
    assert!(frames <= 10, "{frames} Identify frames: one per retransmit timeout, 9 at most");
    assert!(events.iter().any(|e| matches!(e, LinkEvent::Failed { rounds: 8 })), "{events:?}");
    assert_eq!(
        host.failure_cause(),
        FailCause::WrongAnswer {
            command: Command::Identify { resync: true },
            response: Response::Done { clock_ticks: 5 },
            count: frames as u32
        }
    );
    assert!(!events.iter().any(|e| matches!(e, LinkEvent::Connected(_))));
}

#[test]
fn a_link_whose_frames_are_all_naked_fails_naming_the_naks() {
    let identify = Response::Identify(IdentifyInfo {
        protocol_version: 2,
        build: 1,
        clock_hz: 2_000_000,
        queue_capacity: 16,
        watchdog_ms: 250,
        step_mode: 2,
        axes: 2,
    });
    let (mut host, _, events) = against(|_| identify, 2);
    assert!(matches!(events[..], [LinkEvent::Connected(_)]), "{events:?}");
    host.submit(Command::GetStatus, 2_000_000).unwrap();
    let (mut dec, mut out, mut naks) = (Decoder::new(), Vec::new(), 0);
    for t in 2..2000u64 {
        let now = t * 1_000_000;
        host.poll(now);
        host.take_tx(&mut out);
        for f in dec.feed_collect(&out).into_iter().flatten() {
            naks += 1;
            let b = Frame::new(f.seq, &Response::Nak { expected_seq: 99 }.to_payload()).unwrap().to_bytes();
            host.on_bytes(&b, now);
        }
        out.clear();
        if host.state() == LinkState::Failed {
            break;
        }
    }
    assert_eq!(host.state(), LinkState::Failed);
    assert_eq!(host.failure_cause(), FailCause::Naked { naks, expected_seq: 99 });
}
