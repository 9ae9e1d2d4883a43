//! The control loop's clock: `CLOCK_MONOTONIC`, absolute-deadline sleeps
//! (`clock_nanosleep` with `TIMER_ABSTIME`, which neither drifts nor rounds to
//! milliseconds as iceoryx2's interval timer does) and period statistics in a
//! fixed histogram (no allocation in the loop).

/// Now on `CLOCK_MONOTONIC` (ns).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute `CLOCK_MONOTONIC` time `deadline_ns` (returns at once if past).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc =
            unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if rc != libc::EINTR {
            break;
        }
    }
}

/// Puts the calling thread under `SCHED_FIFO` at `priority` (1–99) and locks the process's
/// memory (`mlockall`), so the control loop wakes on time and never page-faults. The loop sleeps
/// between cycles, so a real-time priority does not starve the machine. Errors (no permission:
/// CAP_SYS_NICE / RLIMIT_RTPRIO) say which call failed; the caller may run on without.
pub fn request_realtime(priority: i32) -> Result<(), String> {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: `param` is a valid sched_param; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
        return Err(format!("sched_setscheduler(SCHED_FIFO, {priority}): {}", std::io::Error::last_os_error()));
    }
    // SAFETY: mlockall has no memory-safety preconditions.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
        return Err(format!("mlockall: {} (SCHED_FIFO is set)", std::io::Error::last_os_error()));
    }
    Ok(())
}

/// A periodic absolute deadline.
#[derive(Debug, Clone, Copy)]
pub struct Deadline {
    period_ns: u64,
    next_ns: u64,
}

/// What one wait found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// The deadline this cycle was scheduled for (ns).
    pub scheduled_ns: u64,
    /// When the wait returned (ns).
    pub woke_ns: u64,
    /// The previous cycle overran: the deadline had passed before the wait began.
    pub overrun: bool,
}

impl Deadline {
    /// A deadline every `period_ns`, the first one period from now.
    pub fn new(period_ns: u64) -> Self {
        let period_ns = period_ns.max(1);
        Self { period_ns, next_ns: monotonic_ns() + period_ns }
    }

    /// Sleeps until the next deadline. After an overrun the schedule skips the missed
    /// deadlines (it does not try to catch up with a burst of cycles).
    pub fn wait(&mut self) -> Tick {
        let scheduled = self.next_ns;
        let before = monotonic_ns();
        let overrun = before > scheduled;
        if !overrun {
            sleep_until_ns(scheduled);
        }
        let woke = monotonic_ns();
        self.next_ns = scheduled + self.period_ns;
        if self.next_ns <= woke {
            let missed = (woke - self.next_ns) / self.period_ns + 1;
            self.next_ns += missed * self.period_ns;
        }
        Tick { scheduled_ns: scheduled, woke_ns: woke, overrun }
    }
}

/// Histogram of loop periods with 1 µs bins up to 20 ms; fixed size, no allocation.
#[derive(Debug, Clone)]
pub struct PeriodStats {
    bins: [u32; 20_000],
    count: u64,
    max_ns: u64,
}

impl Default for PeriodStats {
    fn default() -> Self {
        Self { bins: [0; 20_000], count: 0, max_ns: 0 }
    }
}

impl PeriodStats {
    /// Records one period (ns).
    pub fn record(&mut self, period_ns: u64) {
        let bin = ((period_ns / 1000) as usize).min(self.bins.len() - 1);
        self.bins[bin] += 1;
        self.count += 1;
        self.max_ns = self.max_ns.max(period_ns);
    }

    /// Number of recorded periods.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// The `q`-quantile (0..=1) of the recorded periods (ns, bin resolution 1 µs).
    pub fn quantile_ns(&self, q: f64) -> u64 {
        if self.count == 0 {
            return 0;
        }
        let target = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += c as u64;
            if seen >= target {
                return i as u64 * 1000 + 500;
            }
        }
        self.max_ns
    }

    /// Largest recorded period (ns).
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// Forgets everything (start of a new interval).
    pub fn clear(&mut self) {
        self.bins.fill(0);
        self.count = 0;
        self.max_ns = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_clock_advances_and_sleep_reaches_its_deadline() {
        let t0 = monotonic_ns();
        sleep_until_ns(t0 + 2_000_000);
        let t1 = monotonic_ns();
        assert!(t1 >= t0 + 2_000_000, "woke early: {}", t1 - t0);
        sleep_until_ns(t0); // in the past: returns at once
    }

    #[test]
    fn deadlines_are_periodic_and_overruns_are_seen() {
        let mut d = Deadline::new(1_000_000);
        let a = d.wait();
        let b = d.wait();
        // On a loaded machine a late wake-up skips deadlines: the schedule stays on the grid.
        let gap = b.scheduled_ns - a.scheduled_ns;
        assert!(gap >= 1_000_000 && gap.is_multiple_of(1_000_000), "{gap}");
        assert!(b.woke_ns >= b.scheduled_ns);
        sleep_until_ns(monotonic_ns() + 3_500_000);
        let c = d.wait();
        assert!(c.overrun);
        let e = d.wait();
        assert!(e.scheduled_ns > c.scheduled_ns + 1_000_000, "missed deadlines are skipped");
    }

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut s = PeriodStats::default();
        for i in 0..1000u64 {
            s.record(1_000_000 + i * 100); // 1.0 ms .. 1.0999 ms
        }
        let p50 = s.quantile_ns(0.5);
        assert!((p50 as i64 - 1_050_000).abs() <= 1000, "{p50}");
        assert!(s.quantile_ns(0.99) >= 1_098_000);
        assert_eq!(s.max_ns(), 1_099_900);
        s.clear();
        assert_eq!(s.count(), 0);
    }
}
