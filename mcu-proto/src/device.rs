//! The MCU side of the link: the sequence check, the response cache and the resync on
//! `Identify { resync: true }`. The firmware (`firmware/src/main.c`) implements the same rules;
//! `cbrc-mcu-emu` and the tests use this one.
//!
//! For a valid frame with sequence `s`:
//! - `Identify { resync: true }`, unless `s` is one of the last [`RESPONSE_CACHE`] executed
//!   sequences (then it is a duplicate): executed, the next expected sequence becomes `s + 1`.
//! - not synced (just booted): answered `Unsynced`, not executed.
//! - `s` is the expected sequence: executed once, its response cached, the expected one advances.
//! - `s` is one of the last [`RESPONSE_CACHE`] executed: the cached response is sent again.
//! - otherwise (a gap, a stale frame): `Nak { expected_seq }`, not executed.

use crate::frame::{Frame, MAX_FRAME, MAX_PAYLOAD};
use crate::msg::{Command, MsgError, RejectReason, Response};
use crate::RESPONSE_CACHE;

/// What the MCU does with a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Execute the command, then answer with [`McuLink::complete`].
    Execute { seq: u8, command: Command },
    /// Send these bytes (a cached response, a Nak, Unsynced, or a rejection of a bad payload).
    Reply { bytes: [u8; MAX_FRAME], len: usize },
}

#[derive(Debug, Clone, Copy)]
struct Cached {
    seq: u8,
    valid: bool,
    bytes: [u8; MAX_FRAME],
    len: usize,
}

/// The MCU's link state.
#[derive(Debug, Clone)]
pub struct McuLink {
    synced: bool,
    expected: u8,
    cache: [Cached; RESPONSE_CACHE],
    /// Commands executed.
    pub executed: u64,
    /// Duplicates answered from the cache.
    pub duplicates: u64,
    /// Naks sent.
    pub naks: u64,
}

impl Default for McuLink {
    fn default() -> Self {
        Self::new()
    }
}

fn reply_bytes(seq: u8, r: &Response) -> ([u8; MAX_FRAME], usize) {
    let mut p = [0u8; MAX_PAYLOAD];
    let n = r.encode(&mut p);
    let mut bytes = [0u8; MAX_FRAME];
    // A response payload always fits: the largest is 16 bytes.
    let len = Frame::new(seq, &p[..n]).map(|f| f.encode(&mut bytes)).unwrap_or(0);
    (bytes, len)
}

fn reply(seq: u8, r: &Response) -> Action {
    let (bytes, len) = reply_bytes(seq, r);
    Action::Reply { bytes, len }
}

impl McuLink {
    /// The state after boot: not synced.
    pub fn new() -> Self {
        Self {
            synced: false,
            expected: 0,
            cache: [Cached { seq: 0, valid: false, bytes: [0; MAX_FRAME], len: 0 }; RESPONSE_CACHE],
            executed: 0,
            duplicates: 0,
            naks: 0,
        }
    }

    /// Whether a host has synced the sequence numbers since boot.
    pub fn synced(&self) -> bool {
        self.synced
    }

    fn recent(&self, seq: u8) -> Option<&Cached> {
        let back = self.expected.wrapping_sub(seq);
        if self.synced && back >= 1 && back as usize <= RESPONSE_CACHE {
            let c = &self.cache[seq as usize % RESPONSE_CACHE];
            if c.valid && c.seq == seq {
                return Some(c);
            }
        }
        None
    }

    /// Whether the frame is valid traffic that feeds the watchdog (any frame once synced).
    pub fn feeds_watchdog(&self) -> bool {
        self.synced
    }

    /// Decides what to do with a frame that passed the CRC.
    pub fn on_frame(&mut self, frame: &Frame) -> Action {
        let seq = frame.seq;
        if let Some(c) = self.recent(seq).copied() {
            self.duplicates += 1;
            return Action::Reply { bytes: c.bytes, len: c.len };
        }
        let decoded = Command::decode(frame.payload());
        let resync = matches!(decoded, Ok(Command::Identify { resync: true }));
        if resync {
            self.synced = true;
            self.expected = seq;
        }
        if !self.synced {
            return reply(seq, &Response::Unsynced);
        }
        if seq != self.expected {
            self.naks += 1;
            return reply(self.expected, &Response::Nak { expected_seq: self.expected });
        }
        match decoded {
            Ok(command) => Action::Execute { seq, command },
            Err(e) => {
                let id = frame.payload().first().copied().unwrap_or(0);
                let reason = match e {
                    MsgError::UnknownId { .. } | MsgError::Empty => RejectReason::UnknownCommand,
                    MsgError::BadLength { .. } => RejectReason::BadLength,
                    MsgError::BadField { .. } => RejectReason::BadArgument,
                };
                let a = self.complete(seq, &Response::Rejected { command_id: id, reason: reason as u8 });
                Action::Reply { bytes: a.0, len: a.1 }
            }
        }
    }

    /// Records the response of the executed command `seq` and returns its frame's bytes.
    pub fn complete(&mut self, seq: u8, response: &Response) -> ([u8; MAX_FRAME], usize) {
        let (bytes, len) = reply_bytes(seq, response);
        self.cache[seq as usize % RESPONSE_CACHE] = Cached { seq, valid: true, bytes, len };
        self.expected = seq.wrapping_add(1);
        self.executed += 1;
        (bytes, len)
    }
}
