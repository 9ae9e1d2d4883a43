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

/// The control periods a wake runs, counted on the deadlines' grid (see [`SlotCounter::wake`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DueSlots {
    /// Periods a stall skipped, to run first at their grid times `first_missed_ns + i · period`.
    pub missed: u64,
    /// The grid time of the first skipped period (ns; meaningless when `missed` is 0).
    pub first_missed_ns: u64,
}

/// Counts the control periods on the deadlines' grid: every grid slot runs exactly once, the
/// ones a stall skipped at the wake after it. Counting the gaps between wake times instead loses
/// a period whenever a wake is less late than the one before it (after a stall that ended
/// 0.9 periods late, a wake 0.05 periods late follows 1.15 periods later: one gap, two slots).
#[derive(Debug, Clone, Copy, Default)]
pub struct SlotCounter {
    /// Grid time of the next slot not yet run (ns); 0 before the first wake.
    next_slot_ns: u64,
}

impl SlotCounter {
    /// A wake at `woke_ns` for the deadline `scheduled_ns` (a grid time, `woke_ns ≥
    /// scheduled_ns`): the slots not yet run before the last one at or before `woke_ns`, which
    /// is the wake's own and runs at `woke_ns`. At most `max_missed` are returned (a longer
    /// stall drops the rest). Every returned grid time lies after the previous wake (whose slot
    /// ended after it) and at or before `woke_ns`.
    pub fn wake(&mut self, scheduled_ns: u64, woke_ns: u64, period_ns: u64, max_missed: u64) -> DueSlots {
        let period_ns = period_ns.max(1);
        let slot_now_ns = scheduled_ns + woke_ns.saturating_sub(scheduled_ns) / period_ns * period_ns;
        let first_missed_ns = self.next_slot_ns;
        let missed = if first_missed_ns == 0 {
            0
        } else {
            (slot_now_ns.saturating_sub(first_missed_ns) / period_ns).min(max_missed)
        };
        self.next_slot_ns = slot_now_ns + period_ns;
        DueSlots { missed, first_missed_ns }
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

    /// Wakes (scheduled, woke) in tenths of a ms on a 1 ms grid: the times of the periods run.
    fn run(wakes: &[(u64, u64)]) -> Vec<u64> {
        let ms = 1_000_000;
        let mut c = SlotCounter::default();
        let mut times = Vec::new();
        let mut last = 0;
        for &(sched, woke) in wakes {
            let d = c.wake(sched * ms / 10, woke * ms / 10, ms, 1000);
            for i in 0..d.missed {
                let t = d.first_missed_ns + i * ms;
                assert!(t > last && t <= woke * ms / 10, "caught-up slot at {t} after {last}");
                times.push(t);
                last = t;
            }
            assert!(woke * ms / 10 >= last);
            times.push(woke * ms / 10);
            last = woke * ms / 10;
        }
        times
    }

    #[test]
    fn every_grid_slot_runs_once_whatever_the_lateness() {
        // On time, a stall to 5.9 ms (slots 3, 4, 5), a wake 1.1 ms late for slot 6 that ran
        // into slot 7 (7.1 ms: slots 6 and 7), then on time.
        let times = run(&[(10, 10), (20, 20), (30, 59), (60, 71), (80, 80)]);
        assert_eq!(times.len(), 8, "{times:?}");
        // The wake-gap count loses slot 6 here: (7.1 - 5.9) / 1 - 1 = 0 caught up.
        // A stall whose wake is early in its slot is followed by a wake one slot on.
        let times = run(&[(10, 10), (20, 39), (40, 40), (50, 50)]);
        assert_eq!(times.len(), 5, "{times:?}");
        // A long stall is capped.
        let ms = 1_000_000;
        let mut c = SlotCounter::default();
        c.wake(ms, ms, ms, 10);
        assert_eq!(c.wake(2 * ms, 100 * ms, ms, 10).missed, 10);
        assert_eq!(c.wake(101 * ms, 101 * ms, ms, 10).missed, 0);
    }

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
