//! The MCU's step queues, in MCU clock ticks, as the firmware executes them: each axis runs
//! its segments in order; a segment's first step comes `interval_ticks` after the axis's
//! previous step (or its step clock), and each following interval is `add_ticks` longer.
//! A segment reaching an idle axis after its first step was due starts late (see
//! [`Steppers::push`]), as the firmware does. Used by `cbrc-mcu-emu`; the host's model of the
//! schedule (`cbrc_hal::serial_backend`) follows the same rules.

use crate::msg::{RejectReason, Segment, AXES};
use crate::{LATE_START_TICKS, MIN_INTERVAL_TICKS, QUEUE_CAPACITY, STEP_TOLERANCE_TICKS};

/// Checks a segment's fields as the firmware does: axis 0 or 1, count ≥ 1, the first and the
/// last interval at least [`MIN_INTERVAL_TICKS`] (and the first below 2³¹).
pub fn validate(seg: &Segment) -> Result<(), RejectReason> {
    if seg.axis as usize >= AXES {
        return Err(RejectReason::BadAxis);
    }
    let min = MIN_INTERVAL_TICKS as i64;
    let last = seg.interval_ticks as i64 + (seg.count as i64 - 1) * seg.add_ticks as i64;
    if (seg.interval_ticks as i64) < min || seg.interval_ticks > i32::MAX as u32 || seg.count == 0 || last < min {
        return Err(RejectReason::BadArgument);
    }
    Ok(())
}

/// The step times (ticks after the base) of a segment, for checks: `t_i = Σ_{k≤i} (interval + k·add)`.
pub fn step_offsets(seg: &Segment) -> impl Iterator<Item = u64> + '_ {
    let mut t = 0u64;
    let mut iv = seg.interval_ticks as i64;
    (0..seg.count).map(move |_| {
        t += iv.max(1) as u64;
        iv += seg.add_ticks as i64;
        t
    })
}

#[derive(Debug, Clone, Copy)]
struct Running {
    remaining: u16,
    interval: i64,
    add: i64,
    dir: i32,
}

/// One axis: its queue, the running segment, its step clock and position.
#[derive(Debug, Clone)]
pub struct AxisQueue {
    queue: [Segment; QUEUE_CAPACITY as usize],
    head: usize,
    len: usize,
    running: Option<Running>,
    /// When the next step is due (ticks), while running.
    next_step_ticks: u64,
    /// The previous step's time or the step clock (ticks).
    last_step_ticks: u64,
    position: i32,
}

impl Default for AxisQueue {
    fn default() -> Self {
        Self {
            queue: [Segment { axis: 0, dir_positive: true, interval_ticks: 1, count: 1, add_ticks: 0 };
                QUEUE_CAPACITY as usize],
            head: 0,
            len: 0,
            running: None,
            next_step_ticks: 0,
            last_step_ticks: 0,
            position: 0,
        }
    }
}

impl AxisQueue {
    /// Free queue slots.
    pub fn free(&self) -> u8 {
        QUEUE_CAPACITY - self.len as u8
    }
    /// Executed step position.
    pub fn position(&self) -> i32 {
        self.position
    }
    /// Whether a segment runs.
    pub fn moving(&self) -> bool {
        self.running.is_some()
    }
    /// When the next step is due (ticks), while running.
    pub fn next_step_ticks(&self) -> Option<u64> {
        self.running.map(|_| self.next_step_ticks)
    }

    /// Queued segments, not counting the running one.
    pub fn queued(&self) -> usize {
        self.len
    }

    /// When the last step of the running and queued segments is due (ticks); `None` when idle.
    pub fn end_ticks(&self) -> Option<u64> {
        let r = self.running?;
        // The running segment's remaining steps from its next one, then the queued segments.
        let mut t = self.next_step_ticks;
        let mut iv = r.interval;
        for _ in 1..r.remaining {
            iv += r.add;
            t += iv.max(1) as u64;
        }
        for i in 0..self.len {
            let s = self.queue[(self.head + i) % QUEUE_CAPACITY as usize];
            t += step_offsets(&s).last().unwrap_or(0);
        }
        Some(t)
    }

    fn start_next(&mut self) {
        if self.len == 0 {
            self.running = None;
            return;
        }
        let s = self.queue[self.head];
        self.head = (self.head + 1) % QUEUE_CAPACITY as usize;
        self.len -= 1;
        let r = Running {
            remaining: s.count,
            interval: s.interval_ticks as i64,
            add: s.add_ticks as i64,
            dir: if s.dir_positive { 1 } else { -1 },
        };
        self.next_step_ticks = self.last_step_ticks + r.interval.max(1) as u64;
        self.running = Some(r);
    }
}

/// Both axes.
#[derive(Debug, Clone, Default)]
pub struct Steppers {
    pub axes: [AxisQueue; AXES],
}

/// What queueing a segment did (the fields of the `Queued` answer).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pushed {
    /// Free slots left on the axis.
    pub free_slots: u8,
    /// How much later than scheduled the segment's first step (and every later step of the
    /// axis) comes: 0, or the late start's delay.
    pub start_delay_ticks: u32,
}

impl Steppers {
    /// Queues a checked segment at MCU time `now_ticks` (call [`Self::advance_to`] up to
    /// `now_ticks` first). On an idle axis whose step clock puts the segment's first step more
    /// than [`STEP_TOLERANCE_TICKS`] in the past, the first step comes [`LATE_START_TICKS`]
    /// after now instead of a burst of catch-up steps, and the delay is returned.
    pub fn push(&mut self, seg: Segment, now_ticks: u64) -> Result<Pushed, RejectReason> {
        validate(&seg)?;
        let a = &mut self.axes[seg.axis as usize];
        if a.len == QUEUE_CAPACITY as usize {
            return Err(RejectReason::QueueFull);
        }
        let i = (a.head + a.len) % QUEUE_CAPACITY as usize;
        a.queue[i] = seg;
        a.len += 1;
        let mut start_delay_ticks = 0;
        if a.running.is_none() {
            a.start_next();
            let due = a.next_step_ticks;
            if due + (STEP_TOLERANCE_TICKS as u64) < now_ticks {
                let at = now_ticks + LATE_START_TICKS as u64;
                // The delay fits: the first interval is below 2³¹ ticks, the clock is 64 bits.
                start_delay_ticks = (at - due).min(u32::MAX as u64) as u32;
                a.next_step_ticks = at;
            }
        }
        Ok(Pushed { free_slots: a.free(), start_delay_ticks })
    }

    /// Sets an idle axis's step clock.
    pub fn set_step_clock(&mut self, axis: u8, clock_ticks: u64) -> Result<(), RejectReason> {
        let a = self.axes.get_mut(axis as usize).ok_or(RejectReason::BadAxis)?;
        if a.running.is_some() || a.len > 0 {
            return Err(RejectReason::Busy);
        }
        a.last_step_ticks = clock_ticks;
        Ok(())
    }

    /// Empties the queues and stops (positions kept).
    pub fn clear(&mut self) {
        for a in &mut self.axes {
            a.len = 0;
            a.running = None;
        }
    }

    /// The time of the next due step on any axis.
    pub fn next_due(&self) -> Option<u64> {
        self.axes.iter().filter(|a| a.running.is_some()).map(|a| a.next_step_ticks).min()
    }

    /// Executes every step due at or before `now_ticks`, calling `on_step(axis, step_ticks, position)`.
    pub fn advance_to(&mut self, now_ticks: u64, mut on_step: impl FnMut(usize, u64, i32)) {
        for (i, a) in self.axes.iter_mut().enumerate() {
            while let Some(mut r) = a.running {
                if a.next_step_ticks > now_ticks {
                    break;
                }
                a.position = a.position.wrapping_add(r.dir);
                a.last_step_ticks = a.next_step_ticks;
                on_step(i, a.last_step_ticks, a.position);
                r.remaining -= 1;
                if r.remaining == 0 {
                    a.running = None;
                    a.start_next();
                } else {
                    r.interval += r.add;
                    a.next_step_ticks = a.last_step_ticks + r.interval.max(1) as u64;
                    a.running = Some(r);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn klipper_times() {
        let seg = Segment { axis: 0, dir_positive: false, interval_ticks: 300, count: 4, add_ticks: -10 };
        assert_eq!(step_offsets(&seg).collect::<Vec<_>>(), vec![300, 590, 870, 1140]);
        let mut s = Steppers::default();
        s.set_step_clock(0, 1000).unwrap();
        let on_time = Pushed { free_slots: QUEUE_CAPACITY, start_delay_ticks: 0 };
        assert_eq!(s.push(seg, 1000), Ok(on_time));
        assert_eq!(s.axes[0].end_ticks(), Some(2140));
        let mut times = Vec::new();
        s.advance_to(1870, |_, t, _| times.push(t));
        assert_eq!(times, vec![1300, 1590, 1870]);
        assert_eq!(s.set_step_clock(0, 0), Err(RejectReason::Busy));
        s.advance_to(10_000, |_, t, _| times.push(t));
        assert_eq!(times, vec![1300, 1590, 1870, 2140]);
        assert_eq!(s.axes[0].position(), -4);
        assert!(!s.axes[0].moving());
        let bad = Segment { axis: 0, dir_positive: true, interval_ticks: 210, count: 3, add_ticks: -6 };
        assert_eq!(s.push(bad, 10_000), Err(RejectReason::BadArgument));
        assert_eq!(s.push(Segment { interval_ticks: 199, count: 1, ..bad }, 10_000), Err(RejectReason::BadArgument));
        let ok = Segment { interval_ticks: 200, count: 1, ..bad };
        assert_eq!(s.push(ok, 10_000).map(|p| p.free_slots), Ok(QUEUE_CAPACITY));
        assert_eq!(s.push(Segment { axis: 2, ..seg }, 10_000), Err(RejectReason::BadAxis));
    }

    #[test]
    fn late_segment_on_an_idle_axis_starts_late_and_says_by_how_much() {
        let seg = Segment { axis: 1, dir_positive: true, interval_ticks: 1000, count: 3, add_ticks: 0 };
        let mut s = Steppers::default();
        s.set_step_clock(1, 5000).unwrap();
        // Due at 6000: within the tolerance at 6200, on time.
        assert_eq!(s.push(seg, 6200), Ok(Pushed { free_slots: QUEUE_CAPACITY, start_delay_ticks: 0 }));
        let mut times = Vec::new();
        s.advance_to(6200, |_, t, _| times.push(t));
        assert_eq!(times, vec![6000]);
        s.advance_to(100_000, |_, t, _| times.push(t));
        assert_eq!(times, vec![6000, 7000, 8000]);
        // Idle since 8000; the next segment's first step was due at 9000; it arrives at 20000.
        let p = s.push(seg, 20_000).unwrap();
        let at = 20_000 + LATE_START_TICKS as u64;
        assert_eq!(p.start_delay_ticks as u64, at - 9000);
        // Queued behind a running segment: no delay of its own, it follows the shifted steps.
        assert_eq!(s.push(seg, 20_000).unwrap().start_delay_ticks, 0);
        assert_eq!(s.axes[1].end_ticks(), Some(at + 5000));
        times.clear();
        s.advance_to(1_000_000, |_, t, _| times.push(t));
        assert_eq!(times, (0..6).map(|k| at + 1000 * k).collect::<Vec<_>>());
        assert_eq!(s.axes[1].position(), 9);
    }
}
