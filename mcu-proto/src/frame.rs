//! Frames on the wire and the streaming decoder.
//!
//! Layout (both directions): `SYNC 0x7E | LEN | SEQ | PAYLOAD[n] | CRC_HI | CRC_LO`, where
//! `LEN` is the payload length `n` (0 to [`MAX_PAYLOAD`]) in bits 0–6 and an even-parity bit in
//! bit 7 (so a flipped length bit is always detected, not left to the CRC), and the
//! CRC-16/CCITT-FALSE covers `LEN`, `SEQ` and the payload. There is no byte stuffing: the decoder finds frames by the sync byte,
//! a plausible length and a matching CRC, and after any error rescans from the byte after the
//! sync that failed, so a frame hidden behind garbage (even garbage containing `0x7E`) is found.

use crate::crc::crc16;

/// The byte that starts every frame.
pub const SYNC: u8 = 0x7E;
/// The largest payload (bytes).
pub const MAX_PAYLOAD: usize = 24;
/// Bytes of a frame besides its payload: sync, length, sequence, two CRC bytes.
pub const FRAME_OVERHEAD: usize = 5;
/// The largest frame (bytes).
pub const MAX_FRAME: usize = MAX_PAYLOAD + FRAME_OVERHEAD;

/// An encoding error.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The payload does not fit a frame.
    #[error("payload of {len} bytes exceeds the frame limit of {max} bytes")]
    PayloadTooLong { len: usize, max: usize },
}

/// A frame rejected by the decoder (its bytes are rescanned for a later sync).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The length byte after a sync byte has a bad parity bit or is larger than the protocol allows.
    #[error("frame length byte {len:#04x}: not a payload length 0..={max} with even parity in bit 7")]
    BadLength { len: u8, max: u8 },
    /// The CRC does not match the bytes.
    #[error("frame CRC mismatch: received {received:#06x}, computed {computed:#06x}")]
    BadCrc { received: u16, computed: u16 },
}

/// A decoded frame: its sequence number and payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    pub seq: u8,
    len: u8,
    payload: [u8; MAX_PAYLOAD],
}

impl Frame {
    /// A frame from a sequence number and a payload.
    pub fn new(seq: u8, payload: &[u8]) -> Result<Self, EncodeError> {
        if payload.len() > MAX_PAYLOAD {
            return Err(EncodeError::PayloadTooLong { len: payload.len(), max: MAX_PAYLOAD });
        }
        let mut p = [0u8; MAX_PAYLOAD];
        p[..payload.len()].copy_from_slice(payload);
        Ok(Self { seq, len: payload.len() as u8, payload: p })
    }

    /// The payload bytes.
    pub fn payload(&self) -> &[u8] {
        &self.payload[..self.len as usize]
    }

    /// Writes the frame's bytes into `out` and returns their count (`out` must hold
    /// [`MAX_FRAME`] bytes).
    pub fn encode(&self, out: &mut [u8; MAX_FRAME]) -> usize {
        encode_into(self.seq, self.payload(), out)
    }

    /// The frame's bytes as a vector.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME];
        let n = self.encode(&mut buf);
        buf[..n].to_vec()
    }
}

/// Writes the frame `seq`, `payload` (at most [`MAX_PAYLOAD`] bytes, else truncated: use
/// [`Frame::new`] to check) into `out`; returns the frame's length.
fn encode_into(seq: u8, payload: &[u8], out: &mut [u8; MAX_FRAME]) -> usize {
    let n = payload.len().min(MAX_PAYLOAD);
    out[0] = SYNC;
    out[1] = len_byte(n);
    out[2] = seq;
    out[3..3 + n].copy_from_slice(&payload[..n]);
    let crc = crc16(&out[1..3 + n]);
    out[3 + n] = (crc >> 8) as u8;
    out[4 + n] = crc as u8;
    n + FRAME_OVERHEAD
}

/// The length byte of a payload of `n` bytes: `n` with even parity in bit 7.
pub fn len_byte(n: usize) -> u8 {
    let n = (n & 0x7F) as u8;
    n | (((n.count_ones() & 1) as u8) << 7)
}

/// The payload length a length byte carries, if its parity and range are good.
pub fn parse_len_byte(b: u8) -> Option<usize> {
    let n = (b & 0x7F) as usize;
    (b.count_ones() & 1 == 0 && n <= MAX_PAYLOAD).then_some(n)
}

/// Counters of the decoder.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Frames decoded.
    pub frames: u64,
    /// Bytes skipped while looking for a sync byte.
    pub skipped_bytes: u64,
    /// Rejected length bytes.
    pub bad_length: u64,
    /// Rejected CRCs.
    pub bad_crc: u64,
}

/// The streaming frame decoder: bytes in, frames and errors out. Never panics, allocates
/// nothing, holds at most one frame's bytes.
#[derive(Debug, Clone)]
pub struct Decoder {
    buf: [u8; MAX_FRAME],
    len: usize,
    stats: DecoderStats,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new()
    }
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self { buf: [0; MAX_FRAME], len: 0, stats: DecoderStats::default() }
    }

    /// The decoder's counters.
    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Bytes held of an incomplete frame.
    pub fn pending(&self) -> usize {
        self.len
    }

    /// Forgets an incomplete frame (e.g. after the port was reopened).
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Feeds `bytes`; calls `out` with each frame or error, in order.
    pub fn feed(&mut self, bytes: &[u8], mut out: impl FnMut(Result<Frame, FrameError>)) {
        for &b in bytes {
            self.push(b, &mut out);
        }
    }

    /// Feeds `bytes` and collects the results (convenience for tests and tools).
    pub fn feed_collect(&mut self, bytes: &[u8]) -> Vec<Result<Frame, FrameError>> {
        let mut v = Vec::new();
        self.feed(bytes, |r| v.push(r));
        v
    }

    /// Feeds one byte.
    pub fn push(&mut self, byte: u8, out: &mut impl FnMut(Result<Frame, FrameError>)) {
        // Bytes still to process, in order: the pushed byte, then (after an error) the
        // rejected frame's bytes after its sync. At most one frame's worth plus one.
        let mut queue = [0u8; MAX_FRAME + 1];
        let mut head = 0usize;
        let mut tail = 1usize;
        queue[0] = byte;
        while head < tail {
            let b = queue[head];
            head += 1;
            if let Some(result) = self.step(b) {
                let failed = result.is_err();
                out(result);
                if failed {
                    // Rescan: the bytes after the failed sync come before the rest of the queue.
                    let mut rescan = [0u8; MAX_FRAME + 1];
                    let tail_bytes = self.len.saturating_sub(1);
                    let rest = tail - head;
                    rescan[..tail_bytes].copy_from_slice(&self.buf[1..self.len]);
                    rescan[tail_bytes..tail_bytes + rest].copy_from_slice(&queue[head..tail]);
                    queue = rescan;
                    head = 0;
                    tail = tail_bytes + rest;
                    self.len = 0;
                }
            }
        }
    }

    /// One byte into the frame buffer; a complete frame or a rejection when one is decided.
    /// On an error the buffer still holds the rejected bytes (the caller rescans them).
    fn step(&mut self, b: u8) -> Option<Result<Frame, FrameError>> {
        if self.len == 0 {
            if b == SYNC {
                self.buf[0] = b;
                self.len = 1;
            } else {
                self.stats.skipped_bytes += 1;
            }
            return None;
        }
        self.buf[self.len] = b;
        self.len += 1;
        let Some(n) = parse_len_byte(self.buf[1]) else {
            self.stats.bad_length += 1;
            return Some(Err(FrameError::BadLength { len: self.buf[1], max: MAX_PAYLOAD as u8 }));
        };
        if self.len < n + FRAME_OVERHEAD {
            return None;
        }
        let computed = crc16(&self.buf[1..3 + n]);
        let received = ((self.buf[3 + n] as u16) << 8) | self.buf[4 + n] as u16;
        if computed != received {
            self.stats.bad_crc += 1;
            return Some(Err(FrameError::BadCrc { received, computed }));
        }
        let mut payload = [0u8; MAX_PAYLOAD];
        payload[..n].copy_from_slice(&self.buf[3..3 + n]);
        self.len = 0;
        self.stats.frames += 1;
        Some(Ok(Frame { seq: self.buf[2], len: n as u8, payload }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let f = Frame::new(7, &[1, 2, 3]).unwrap();
        let bytes = f.to_bytes();
        assert_eq!(bytes.len(), 8);
        let mut d = Decoder::new();
        assert_eq!(d.feed_collect(&bytes), vec![Ok(f)]);
        assert_eq!(
            Frame::new(0, &[0; MAX_PAYLOAD + 1]).unwrap_err(),
            EncodeError::PayloadTooLong { len: MAX_PAYLOAD + 1, max: MAX_PAYLOAD }
        );
        let mut bad = bytes.clone();
        bad[4] ^= 1;
        let r = d.feed_collect(&bad);
        assert!(matches!(r[0], Err(FrameError::BadCrc { .. })), "{r:?}");
        assert_eq!(d.feed_collect(&[SYNC, 100]), vec![Err(FrameError::BadLength { len: 100, max: 24 })]);
        assert_eq!(d.feed_collect(&[SYNC, 0x01]), vec![Err(FrameError::BadLength { len: 1, max: 24 })]);
        assert_eq!((len_byte(3), len_byte(1), parse_len_byte(0x81)), (3, 0x81, Some(1)));
        // A good frame right after a bad length byte is still found.
        assert_eq!(d.feed_collect(&bytes), vec![Ok(f)]);
    }

    #[test]
    fn frame_hidden_after_false_sync() {
        // A sync and a plausible length that swallow the start of a real frame.
        let f = Frame::new(1, &[9, 9]).unwrap();
        let mut stream = vec![SYNC, len_byte(3), 0x55];
        stream.extend(f.to_bytes());
        let mut d = Decoder::new();
        let r = d.feed_collect(&stream);
        assert_eq!(r.last(), Some(&Ok(f)), "{r:?}");
    }
}
