//! Link faults for tests: per frame, drop, duplicate, flip a bit, or hold back behind the next
//! frame (reorder), with probabilities in per mille, from a seeded generator (reproducible).

use cbrc_mcu_proto::frame::Decoder;

/// Fault rates (per mille of frames).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FaultRates {
    pub drop: u32,
    pub duplicate: u32,
    pub corrupt: u32,
    pub reorder: u32,
}

/// A faulty direction of the link.
pub struct FaultyPipe {
    rates: FaultRates,
    rng: u64,
    decoder: Decoder,
    held: Option<Vec<u8>>,
    /// Frames dropped, duplicated, corrupted, reordered so far.
    pub counts: [u64; 4],
}

impl FaultyPipe {
    /// A pipe with `rates`, seeded.
    pub fn new(rates: FaultRates, seed: u64) -> Self {
        Self { rates, rng: seed | 1, decoder: Decoder::new(), held: None, counts: [0; 4] }
    }

    fn roll(&mut self) -> u32 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        ((self.rng >> 33) % 1000) as u32
    }

    /// A frame held back for reordering goes out now (call when the link is idle, so a held
    /// frame is late, not lost).
    pub fn flush(&mut self, out: &mut Vec<u8>) {
        if let Some(h) = self.held.take() {
            out.extend_from_slice(&h);
        }
    }

    /// Bytes in, bytes out with the faults applied per frame (non-frame bytes pass as they are
    /// dropped by any decoder anyway, so they are not forwarded).
    pub fn pass(&mut self, bytes: &[u8], out: &mut Vec<u8>) {
        if self.rates == FaultRates::default() {
            out.extend_from_slice(bytes);
            return;
        }
        let mut frames = Vec::new();
        self.decoder.feed(bytes, |r| {
            if let Ok(f) = r {
                frames.push(f.to_bytes());
            }
        });
        for mut f in frames {
            if self.roll() < self.rates.drop {
                self.counts[0] += 1;
                continue;
            }
            if self.roll() < self.rates.corrupt {
                self.counts[2] += 1;
                let i = self.roll() as usize % f.len();
                f[i] ^= 1 << (self.roll() % 8);
            }
            if self.held.is_none() && self.roll() < self.rates.reorder {
                self.counts[3] += 1;
                self.held = Some(f);
                continue;
            }
            out.extend_from_slice(&f);
            if let Some(h) = self.held.take() {
                out.extend_from_slice(&h);
            }
            if self.roll() < self.rates.duplicate {
                self.counts[1] += 1;
                out.extend_from_slice(&f);
            }
        }
    }
}
