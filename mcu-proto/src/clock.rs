//! The host's estimate of the MCU clock: a least-squares line `mcu_ticks = offset + rate · host_ns`
//! through timestamped replies (the host's send/receive midpoint against the MCU clock the reply
//! carries), over the last [`CLOCK_SAMPLES`] samples; retransmitted commands are not used
//! (Karn's rule: their timing is ambiguous). A sample's midpoint is off the true time of its
//! answer by at most half its round trip, so the fit uses only the samples whose round trip is
//! at most twice the shortest held plus [`RTT_SLACK_NS`]: a reply held up by a stalled host
//! thread, a stalled emulator or a slow USB frame (tens of ms) does not pull the line. The
//! 32-bit MCU clock is extended to 64 bits.

/// Samples kept for the fit.
pub const CLOCK_SAMPLES: usize = 32;
/// A sample is used when its round trip is at most twice the shortest held plus this (ns).
pub const RTT_SLACK_NS: u64 = 2_000_000;

/// The fitted relation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockEstimate {
    /// MCU ticks (extended) at host time `host_ref_ns`.
    pub ticks_at_ref: f64,
    pub host_ref_ns: u64,
    /// MCU ticks per host ns.
    pub ticks_per_ns: f64,
    /// Drift against the nominal rate (ppm).
    pub drift_ppm: f64,
    /// The shortest round trip among the samples (ns): the bound on the offset's error is half of it.
    pub min_rtt_ns: u64,
}

/// Host ↔ MCU clock synchronization.
#[derive(Debug, Clone)]
pub struct ClockSync {
    nominal_hz: f64,
    samples: [(u64, u64, u64); CLOCK_SAMPLES],
    n: usize,
    next: usize,
    last_ext: Option<u64>,
}

impl ClockSync {
    /// A synchronizer for an MCU clock of nominally `clock_hz`.
    pub fn new(clock_hz: u32) -> Self {
        Self { nominal_hz: clock_hz as f64, samples: [(0, 0, 0); CLOCK_SAMPLES], n: 0, next: 0, last_ext: None }
    }

    /// Forgets everything (after an MCU reset).
    pub fn reset(&mut self) {
        self.n = 0;
        self.next = 0;
        self.last_ext = None;
    }

    /// The 32-bit MCU clock extended to 64 bits, near the previous extension (wraps
    /// every 2³² ticks: 35 minutes at 2 MHz).
    pub fn extend(&mut self, ticks: u32) -> u64 {
        let ext = match self.last_ext {
            None => ticks as u64,
            Some(last) => (last as i64 + ticks.wrapping_sub(last as u32) as i32 as i64).max(0) as u64,
        };
        self.last_ext = Some(self.last_ext.map_or(ext, |l| l.max(ext)));
        ext
    }

    /// A reply carrying MCU clock `ticks`, to a command sent at `sent_ns` and answered at
    /// `received_ns` (host clock).
    pub fn add_sample(&mut self, sent_ns: u64, received_ns: u64, ticks: u32) {
        let ext = self.extend(ticks);
        let mid = sent_ns / 2 + received_ns / 2;
        let rtt = received_ns.saturating_sub(sent_ns);
        self.samples[self.next] = (mid, ext, rtt);
        self.next = (self.next + 1) % CLOCK_SAMPLES;
        self.n = (self.n + 1).min(CLOCK_SAMPLES);
    }

    /// Samples held.
    pub fn samples(&self) -> usize {
        self.n
    }

    /// The current fit (the nominal rate through one sample until there are two).
    pub fn estimate(&self) -> Option<ClockEstimate> {
        if self.n == 0 {
            return None;
        }
        let s = &self.samples[..self.n];
        let min_rtt_ns = s.iter().map(|x| x.2).min().unwrap_or(0);
        let limit = min_rtt_ns.saturating_mul(2).saturating_add(RTT_SLACK_NS);
        let used = || s.iter().filter(move |x| x.2 <= limit);
        let host_ref_ns = used().map(|x| x.0).min().unwrap_or(0);
        let tick_ref = used().map(|x| x.1).min().unwrap_or(0);
        let nominal = self.nominal_hz * 1e-9;
        let (mut sx, mut sy, mut sxx, mut sxy, mut count) = (0.0, 0.0, 0.0, 0.0, 0usize);
        for &(h, t, _) in used() {
            let x = (h - host_ref_ns) as f64;
            let y = (t - tick_ref) as f64;
            sx += x;
            sy += y;
            sxx += x * x;
            sxy += x * y;
            count += 1;
        }
        let n = count as f64;
        let var = sxx - sx * sx / n;
        // Below 10 ms of spread the slope is noise: keep the nominal rate.
        let slope = if count >= 2 && var > n * 1e14 { (sxy - sx * sy / n) / var } else { nominal };
        let intercept = sy / n - slope * sx / n;
        Some(ClockEstimate {
            ticks_at_ref: tick_ref as f64 + intercept,
            host_ref_ns,
            ticks_per_ns: slope,
            drift_ppm: (slope / nominal - 1.0) * 1e6,
            min_rtt_ns,
        })
    }

    /// The MCU clock (extended ticks) at host time `host_ns`.
    pub fn mcu_ticks_at(&self, host_ns: u64) -> Option<u64> {
        let e = self.estimate()?;
        let v = e.ticks_at_ref + e.ticks_per_ns * (host_ns as f64 - e.host_ref_ns as f64);
        Some(v.max(0.0).round() as u64)
    }

    /// The host time (ns) at MCU clock `ticks` (extended).
    pub fn host_ns_at(&self, ticks: u64) -> Option<u64> {
        let e = self.estimate()?;
        let v = e.host_ref_ns as f64 + (ticks as f64 - e.ticks_at_ref) / e.ticks_per_ns;
        Some(v.max(0.0).round() as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_offset_and_drift() {
        // MCU clock 2 MHz + 150 ppm, started 3 s before the host's zero; replies with jitter.
        let mut c = ClockSync::new(2_000_000);
        let rate = 2e-3 * (1.0 + 150e-6);
        for k in 0..40u64 {
            let sent = 1_000_000_000 + k * 50_000_000;
            let delay = 300_000 + (k % 3) * 100_000;
            let mcu_at = |h: u64| (6_000_000.0 + rate * h as f64) as u64;
            let ticks = mcu_at(sent + delay / 2) as u32;
            c.add_sample(sent, sent + delay, ticks);
        }
        let e = c.estimate().unwrap();
        assert!((e.drift_ppm - 150.0).abs() < 5.0, "{e:?}");
        let want = 6_000_000.0 + rate * 2.5e9;
        let got = c.mcu_ticks_at(2_500_000_000).unwrap() as f64;
        assert!((got - want).abs() < 200.0, "{got} vs {want}");
        let back = c.host_ns_at(got as u64).unwrap() as f64;
        assert!((back - 2.5e9).abs() < 1000.0, "{back}");
    }

    #[test]
    fn replies_held_up_by_a_stall_do_not_move_the_fit() {
        // A 1:1000 clock (2 MHz), replies within 1 ms; then four replies each held up 30 to
        // 120 ms (a stalled thread), answered at the end of the hold-up.
        let mut c = ClockSync::new(2_000_000);
        let rate = 2e-3;
        for k in 0..28u64 {
            let sent = 1_000_000_000 + k * 10_000_000;
            c.add_sample(sent, sent + 800_000, (rate * (sent + 400_000) as f64) as u32);
        }
        for k in 0..4u64 {
            let sent = 1_280_000_000 + k * 10_000_000;
            let answered_at = 1_400_000_000;
            c.add_sample(sent, answered_at, (rate * (answered_at - 100_000) as f64) as u32);
        }
        let got = c.mcu_ticks_at(1_500_000_000).unwrap() as f64;
        let want = rate * 1.5e9;
        // Within the good samples' half round trip (400 µs = 800 ticks); all samples: ~20 ms off.
        assert!((got - want).abs() < 800.0, "{got} vs {want}");
    }

    #[test]
    fn extends_across_wrap() {
        let mut c = ClockSync::new(2_000_000);
        assert_eq!(c.extend(u32::MAX - 5), (u32::MAX - 5) as u64);
        assert_eq!(c.extend(10), u32::MAX as u64 + 11);
        // A slightly older reply arriving late stays in the same epoch.
        assert_eq!(c.extend(u32::MAX - 1), (u32::MAX - 1) as u64);
    }
}
