//! The host side of the link, pure logic: commands in, bytes out; bytes in, events out; the
//! time is passed in (ns on any monotonic clock).
//!
//! - Sequence numbers: one per command frame, modulo 256. The MCU executes only the next
//!   expected one and answers every frame (see [`crate::device`]).
//! - Window: at most [`WINDOW_FRAMES`] sequence numbers from the oldest unanswered frame and
//!   [`WINDOW_BYTES`] bytes unacknowledged, so the MCU's 64-byte receive ring cannot overflow
//!   however slowly it drains, and the MCU's response cache still holds any answer the host lacks.
//! - Acks: a command is acknowledged by the response carrying its sequence number; a response
//!   of the wrong kind, or for a sequence not in flight (a duplicate, a stale frame), is counted
//!   and dropped. Responses are delivered in sequence order, the MCU's order of execution: one
//!   that arrives while an older command's answer is missing (lost on the way) is held until
//!   that answer comes (a retransmission), so the user sees, for instance, a queued segment's
//!   answer before the answer of a position read executed after it.
//! - Retransmission: go-back-N. When the oldest frame in flight is unanswered for the
//!   retransmit timeout, or a `Nak` arrives (at most once per hold-off), every frame in flight is
//!   sent again in order; the MCU answers duplicates from its cache without executing them.
//!   After `max_retransmits` rounds without progress the link has failed.
//! - Connect: the link starts by sending `Identify { resync: true }`; commands are refused until
//!   its response. An `Unsynced` answer means the MCU has reset: every command in flight is
//!   reported [`LinkEvent::Lost`] and the link connects again.

use crate::frame::{Decoder, Frame, MAX_FRAME, MAX_PAYLOAD};
use crate::msg::{Command, IdentifyInfo, Response};
use crate::{WINDOW_BYTES, WINDOW_FRAMES};
use std::collections::VecDeque;

/// Timing of the link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkConfig {
    /// The oldest frame unanswered this long is sent again (ns).
    pub retransmit_timeout_ns: u64,
    /// Go-back rounds without any progress before the link fails.
    pub max_retransmits: u32,
    /// Minimum time between two Nak-triggered go-backs (ns).
    pub nak_holdoff_ns: u64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self { retransmit_timeout_ns: 40_000_000, max_retransmits: 8, nak_holdoff_ns: 10_000_000 }
    }
}

/// Why a command was not accepted by the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    /// The window is full: wait for acknowledgements.
    #[error("link window full: {frames} frames / {bytes} bytes in flight (limits {max_frames} / {max_bytes})")]
    WindowFull { frames: usize, bytes: usize, max_frames: usize, max_bytes: usize },
    /// The link is connecting (after start or an MCU reset) or has failed.
    #[error("link not ready: {state:?}")]
    NotReady { state: LinkState },
}

/// The link's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkState {
    /// Waiting for the answer to `Identify { resync: true }`.
    Connecting,
    /// Commands flow.
    Ready,
    /// No progress after the retransmission limit; [`HostLink::reconnect`] starts again.
    Failed,
}

/// What the link tells its user.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkEvent {
    /// The MCU answered the connect.
    Connected(IdentifyInfo),
    /// A command was executed once and answered.
    Response {
        seq: u8,
        command: Command,
        response: Response,
        /// When the command was first sent and when its answer arrived (ns).
        sent_ns: u64,
        received_ns: u64,
        /// The command was sent more than once (its timing is ambiguous for clock sync).
        retransmitted: bool,
    },
    /// The MCU has reset (answered `Unsynced`): its queues and positions are gone.
    McuReset,
    /// A command whose execution is unknown or undone (MCU reset or link failure).
    Lost { seq: u8, command: Command },
    /// The link has failed after `rounds` go-back rounds without progress.
    Failed { rounds: u32 },
}

/// Why the link failed: what the MCU did during the rounds without progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailCause {
    /// Nothing that answered a frame in flight arrived.
    Silent,
    /// The MCU answered with `Nak` (`naks` of them; the last said it expected `expected_seq`):
    /// it heard the frames and refused their sequence numbers.
    Naked { naks: u32, expected_seq: u8 },
    /// The MCU answered `command` with a response of another kind (the last one: `response`),
    /// `count` times.
    WrongAnswer { command: Command, response: Response, count: u32 },
}

/// Counters of the link.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub commands_sent: u64,
    pub frames_sent: u64,
    pub retransmitted_frames: u64,
    pub responses: u64,
    pub duplicates_dropped: u64,
    pub mismatched_dropped: u64,
    pub naks: u64,
    pub bad_payloads: u64,
    pub mcu_resets: u64,
    pub lost: u64,
}

#[derive(Debug, Clone, Copy)]
struct InFlight {
    seq: u8,
    command: Command,
    frame: [u8; MAX_FRAME],
    len: usize,
    first_sent_ns: u64,
    last_sent_ns: u64,
    retransmitted: bool,
    /// The answer and when it arrived, held while an older frame is unanswered.
    answer: Option<(Response, u64)>,
}

/// The host side of the link.
#[derive(Debug)]
pub struct HostLink {
    cfg: LinkConfig,
    state: LinkState,
    next_seq: u8,
    in_flight: VecDeque<InFlight>,
    decoder: Decoder,
    tx: Vec<u8>,
    events: VecDeque<LinkEvent>,
    last_goback_ns: Option<u64>,
    rounds_without_progress: u32,
    /// Since the last progress: the Naks (and the last one's expected sequence) and the
    /// answers of the wrong kind (their count, the last command and answer).
    naks_since_progress: (u32, u8),
    mismatches_since_progress: Option<(u32, Command, Response)>,
    stats: LinkStats,
    rx_frames: Vec<Frame>,
}

/// Whether `response` answers `command` (a rejection answers anything).
pub fn answers(command: &Command, response: &Response) -> bool {
    matches!(
        (command, response),
        (_, Response::Rejected { .. })
            | (Command::Identify { .. }, Response::Identify(_))
            | (Command::GetClock, Response::Clock { .. })
            | (Command::GetStatus, Response::Status(_))
            | (Command::GetPosition, Response::Position { .. })
            | (
                Command::Enable
                    | Command::Disable
                    | Command::EStop
                    | Command::Reset
                    | Command::SetStepClock { .. }
                    | Command::SetPosition { .. },
                Response::Done { .. }
            )
            | (Command::QueueStep(_), Response::Queued { .. })
    )
}

fn frame_len(command: &Command) -> usize {
    let mut p = [0u8; MAX_PAYLOAD];
    command.encode(&mut p) + crate::frame::FRAME_OVERHEAD
}

impl HostLink {
    /// A link that starts connecting at `now_ns` with first sequence number `first_seq`.
    pub fn new(cfg: LinkConfig, first_seq: u8, now_ns: u64) -> Self {
        let mut l = Self {
            cfg,
            state: LinkState::Connecting,
            next_seq: first_seq,
            in_flight: VecDeque::with_capacity(WINDOW_FRAMES),
            decoder: Decoder::new(),
            tx: Vec::with_capacity(4 * MAX_FRAME),
            events: VecDeque::with_capacity(16),
            last_goback_ns: None,
            rounds_without_progress: 0,
            naks_since_progress: (0, 0),
            mismatches_since_progress: None,
            stats: LinkStats::default(),
            rx_frames: Vec::with_capacity(8),
        };
        l.start_connect(now_ns);
        l
    }

    /// The link's state.
    pub fn state(&self) -> LinkState {
        self.state
    }

    /// The counters.
    pub fn stats(&self) -> LinkStats {
        self.stats
    }

    /// The frame decoder's counters.
    pub fn decoder_stats(&self) -> crate::frame::DecoderStats {
        self.decoder.stats()
    }

    /// Frames in flight.
    pub fn in_flight(&self) -> usize {
        self.in_flight.len()
    }

    /// The oldest frame in flight: its sequence number and when it was first sent (ns).
    pub fn oldest_in_flight(&self) -> Option<(u8, u64)> {
        self.in_flight.front().map(|f| (f.seq, f.first_sent_ns))
    }

    fn bytes_in_flight(&self) -> usize {
        self.in_flight.iter().map(|f| f.len).sum()
    }

    /// Starts connecting again (after a failure or a reopened port): commands in flight are lost.
    pub fn reconnect(&mut self, now_ns: u64) {
        self.lose_all();
        self.decoder.clear();
        // Jump the sequence far from anything the MCU may hold in its cache.
        self.next_seq = self.next_seq.wrapping_add(64);
        self.start_connect(now_ns);
    }

    fn lose_all(&mut self) {
        while let Some(f) = self.in_flight.pop_front() {
            self.stats.lost += 1;
            if !matches!(f.command, Command::Identify { resync: true }) {
                self.events.push_back(LinkEvent::Lost { seq: f.seq, command: f.command });
            }
        }
    }

    /// What the MCU did in the rounds without progress (why the link failed, after
    /// [`LinkEvent::Failed`]): answers of the wrong kind first, then Naks, else silence.
    pub fn failure_cause(&self) -> FailCause {
        match (self.mismatches_since_progress, self.naks_since_progress) {
            (Some((count, command, response)), _) => FailCause::WrongAnswer { command, response, count },
            (None, (naks, expected_seq)) if naks > 0 => FailCause::Naked { naks, expected_seq },
            _ => FailCause::Silent,
        }
    }

    fn start_connect(&mut self, now_ns: u64) {
        self.state = LinkState::Connecting;
        self.rounds_without_progress = 0;
        self.naks_since_progress = (0, 0);
        self.mismatches_since_progress = None;
        self.last_goback_ns = None;
        self.push(Command::Identify { resync: true }, now_ns);
    }

    fn push(&mut self, command: Command, now_ns: u64) -> u8 {
        self.push_frame(command, now_ns, true)
    }

    /// Puts `command` in flight with the next sequence number; its bytes go out now (`send`)
    /// or at the retransmit timer.
    fn push_frame(&mut self, command: Command, now_ns: u64, send: bool) -> u8 {
        let seq = self.next_seq;
        self.next_seq = seq.wrapping_add(1);
        let mut p = [0u8; MAX_PAYLOAD];
        let n = command.encode(&mut p);
        let mut frame = [0u8; MAX_FRAME];
        let len = Frame::new(seq, &p[..n]).map(|f| f.encode(&mut frame)).unwrap_or(0);
        self.stats.commands_sent += 1;
        if send {
            self.tx.extend_from_slice(&frame[..len]);
            self.stats.frames_sent += 1;
        }
        self.in_flight.push_back(InFlight {
            seq,
            command,
            frame,
            len,
            first_sent_ns: now_ns,
            last_sent_ns: now_ns,
            retransmitted: false,
            answer: None,
        });
        seq
    }

    /// Whether `command` fits the window now.
    pub fn can_submit(&self, command: &Command) -> Result<(), LinkError> {
        if self.state != LinkState::Ready {
            return Err(LinkError::NotReady { state: self.state });
        }
        // The window spans sequence numbers from the oldest unanswered frame, not only the
        // frames in flight: the MCU's response cache must still hold the oldest one's answer.
        let frames = self.in_flight.front().map_or(0, |f| self.next_seq.wrapping_sub(f.seq) as usize);
        let bytes = self.bytes_in_flight();
        if frames >= WINDOW_FRAMES || bytes + frame_len(command) > WINDOW_BYTES {
            return Err(LinkError::WindowFull { frames, bytes, max_frames: WINDOW_FRAMES, max_bytes: WINDOW_BYTES });
        }
        Ok(())
    }

    /// Sends `command` (its bytes go to [`Self::take_tx`]); returns its sequence number.
    pub fn submit(&mut self, command: Command, now_ns: u64) -> Result<u8, LinkError> {
        self.can_submit(&command)?;
        Ok(self.push(command, now_ns))
    }

    /// Moves the bytes to send into `out` (appended).
    pub fn take_tx(&mut self, out: &mut Vec<u8>) {
        out.append(&mut self.tx);
    }

    /// The next event, if any.
    pub fn next_event(&mut self) -> Option<LinkEvent> {
        self.events.pop_front()
    }

    fn go_back(&mut self, now_ns: u64) {
        self.last_goback_ns = Some(now_ns);
        for f in self.in_flight.iter_mut().filter(|f| f.answer.is_none()) {
            self.tx.extend_from_slice(&f.frame[..f.len]);
            f.last_sent_ns = now_ns;
            f.retransmitted = true;
            self.stats.frames_sent += 1;
            self.stats.retransmitted_frames += 1;
        }
    }

    /// Runs the retransmit timer.
    pub fn poll(&mut self, now_ns: u64) {
        if self.state == LinkState::Failed {
            return;
        }
        let Some(oldest) = self.in_flight.front() else { return };
        if now_ns.saturating_sub(oldest.last_sent_ns) < self.cfg.retransmit_timeout_ns {
            return;
        }
        self.rounds_without_progress += 1;
        if self.rounds_without_progress > self.cfg.max_retransmits {
            self.state = LinkState::Failed;
            self.lose_all();
            self.events.push_back(LinkEvent::Failed { rounds: self.rounds_without_progress - 1 });
            return;
        }
        self.go_back(now_ns);
    }

    /// Feeds received bytes.
    pub fn on_bytes(&mut self, bytes: &[u8], now_ns: u64) {
        let mut frames = std::mem::take(&mut self.rx_frames);
        self.decoder.feed(bytes, |r| {
            if let Ok(f) = r {
                frames.push(f);
            }
        });
        for f in frames.drain(..) {
            self.on_frame(&f, now_ns);
        }
        self.rx_frames = frames;
    }

    fn on_frame(&mut self, frame: &Frame, now_ns: u64) {
        let response = match Response::decode(frame.payload()) {
            Ok(r) => r,
            Err(_) => {
                self.stats.bad_payloads += 1;
                return;
            }
        };
        match response {
            Response::Unsynced => {
                // Only an MCU that has booted since our connect says this.
                if self.state == LinkState::Ready {
                    self.stats.mcu_resets += 1;
                    self.events.push_back(LinkEvent::McuReset);
                    self.lose_all();
                    self.start_connect(now_ns);
                }
                return;
            }
            Response::Nak { expected_seq } => {
                self.stats.naks += 1;
                self.naks_since_progress = (self.naks_since_progress.0.saturating_add(1), expected_seq);
                let held = self.last_goback_ns.is_some_and(|t| now_ns.saturating_sub(t) < self.cfg.nak_holdoff_ns);
                if !held && !self.in_flight.is_empty() && self.state != LinkState::Failed {
                    self.go_back(now_ns);
                }
                return;
            }
            _ => {}
        }
        let Some(i) = self.in_flight.iter().position(|f| f.seq == frame.seq && f.answer.is_none()) else {
            self.stats.duplicates_dropped += 1;
            return;
        };
        let f = self.in_flight[i];
        if !answers(&f.command, &response) {
            // A cached answer to an older command with this sequence number (a host that
            // reconnected onto a stale number), or an MCU that answers wrongly: no progress.
            self.stats.mismatched_dropped += 1;
            let n = self.mismatches_since_progress.map_or(0, |m| m.0);
            self.mismatches_since_progress = Some((n.saturating_add(1), f.command, response));
            if self.state == LinkState::Connecting {
                // Connect again further on, but at the retransmit timer (a round without
                // progress), not at once: an MCU that answers every Identify with something
                // else would otherwise get one per answer, as fast as the line carries them,
                // and never fail the link.
                self.in_flight.clear();
                self.next_seq = self.next_seq.wrapping_add(32);
                self.push_frame(Command::Identify { resync: true }, now_ns, false);
            }
            return;
        }
        self.rounds_without_progress = 0;
        self.naks_since_progress = (0, 0);
        self.mismatches_since_progress = None;
        self.stats.responses += 1;
        if let (LinkState::Connecting, Response::Identify(info)) = (self.state, response) {
            self.in_flight.remove(i);
            self.state = LinkState::Ready;
            self.events.push_back(LinkEvent::Connected(info));
            return;
        }
        self.in_flight[i].answer = Some((response, now_ns));
        // Deliver in order: every answered frame at the front.
        while let Some(&InFlight { answer: Some((response, received_ns)), .. }) = self.in_flight.front() {
            let Some(f) = self.in_flight.pop_front() else { break };
            self.events.push_back(LinkEvent::Response {
                seq: f.seq,
                command: f.command,
                response,
                sent_ns: f.first_sent_ns,
                received_ns,
                retransmitted: f.retransmitted,
            });
        }
    }
}
