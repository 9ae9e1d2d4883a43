//! The MCU emulator: the firmware's behaviour (`firmware/src/main.c`) in Rust, for tests and for
//! `cbrc demo --backend serial-emu` where no simulator of the AVR is wanted.
//!
//! - [`Emulator`]: the link (via [`cbrc_mcu_proto::device::McuLink`]), the commands, the step
//!   queues ([`cbrc_mcu_proto::stepper`]), the watchdog; pure logic, time passed in (MCU ticks).
//! - [`pty`]: pseudo-terminals (openpty) for the binary.
//! - [`openscale`]: the OpenScale board's output (banner and CSV lines).
//! - [`cli`]: the `cbrc-mcu-emu` process (ptys, plant, OpenScale boards, signals).
//! - [`faults`]: per-frame link faults (drop, duplicate, corrupt) for fault-injection tests.
//!
//! A late segment (one reaching an idle axis after its first step was due) starts late, as on
//! the firmware, and its `Queued` answer says by how much ([`cbrc_mcu_proto::stepper::Steppers::push`]).
//! [`Emulator::set_tracing`] records every `QueueStep`'s arrival ([`QueueTrace`]) for diagnosis.

pub mod cli;
pub mod faults;
pub mod openscale;
pub mod pty;

use cbrc_mcu_proto::device::{Action, McuLink};
use cbrc_mcu_proto::frame::Decoder;
use cbrc_mcu_proto::msg::{faults as fault, flags, Command, IdentifyInfo, RejectReason, Response, StatusInfo};
use cbrc_mcu_proto::stepper::{validate, Steppers};
use cbrc_mcu_proto::{CLOCK_HZ, PROTOCOL_VERSION, QUEUE_CAPACITY, WATCHDOG_MS};

/// The build id the emulator reports (`0xE3E3E3E3`: not a firmware commit).
pub const EMULATOR_BUILD: u32 = 0xE3E3_E3E3;

/// The emulated MCU.
#[derive(Debug, Clone)]
pub struct Emulator {
    link: McuLink,
    decoder: Decoder,
    steppers: Steppers,
    enabled: bool,
    faults: u8,
    late_steps: u16,
    last_valid_ticks: u64,
    /// `Identify.step_mode`: 1 full, 2 half ([`Emulator::set_step_mode`]; default 1, the
    /// firmware's default build).
    step_mode: u8,
    /// What `SetPosition` added to the motors' own step counts: the counters the protocol
    /// reports are the motors' counts plus this ([`Self::positions`], [`Self::motor_steps`]).
    counter_offset: [i32; 2],
    /// `SetPosition` was executed since this MCU booted (the status flag `POSITION_SET`).
    position_set: bool,
    /// Steps executed so far, per axis (counted, for tests).
    pub steps_executed: [u64; 2],
    /// Segments that started late (counted, for tests and the exit line).
    pub late_starts: u64,
    trace: Option<Vec<QueueTrace>>,
}

/// A `QueueStep` as the emulated MCU took it (see [`Emulator::set_tracing`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct QueueTrace {
    /// When it was executed (MCU ticks).
    pub now_ticks: u64,
    pub axis: u8,
    /// Segments queued on the axis before it (not counting the running one).
    pub queued_before: usize,
    /// When the axis's last step before it was due (None: the axis was idle): its lead is this
    /// minus `now_ticks`.
    pub end_before: Option<u64>,
    /// What the answer said (0: on time).
    pub start_delay_ticks: u32,
}

impl Default for Emulator {
    fn default() -> Self {
        Self::new()
    }
}

impl Emulator {
    /// A freshly booted MCU (unsynced, disabled, positions 0).
    pub fn new() -> Self {
        Self {
            link: McuLink::new(),
            decoder: Decoder::new(),
            steppers: Steppers::default(),
            enabled: false,
            faults: 0,
            late_steps: 0,
            last_valid_ticks: 0,
            step_mode: 1,
            counter_offset: [0; 2],
            position_set: false,
            steps_executed: [0; 2],
            late_starts: 0,
            trace: None,
        }
    }

    /// The step mode the emulated MCU identifies with (1 full, 2 half): its crane's, which the
    /// HAL checks against the configuration's.
    pub fn set_step_mode(&mut self, step_mode: u8) {
        self.step_mode = step_mode;
    }

    /// Starts (or stops) recording every `QueueStep` taken.
    pub fn set_tracing(&mut self, on: bool) {
        self.trace = on.then(Vec::new);
    }

    /// The `QueueStep`s recorded since the last call.
    pub fn take_trace(&mut self) -> Vec<QueueTrace> {
        self.trace.as_mut().map(std::mem::take).unwrap_or_default()
    }

    /// The step counters, as `Position` reports them (executed steps since boot, or since the
    /// last `SetPosition` from the position it set).
    pub fn positions(&self) -> [i32; 2] {
        let m = self.motor_steps();
        [m[0].wrapping_add(self.counter_offset[0]), m[1].wrapping_add(self.counter_offset[1])]
    }

    /// The motors' executed steps since boot (what drives the crane; `SetPosition` does not
    /// change them).
    pub fn motor_steps(&self) -> [i32; 2] {
        [self.steppers.axes[0].position(), self.steppers.axes[1].position()]
    }

    /// Whether `SetPosition` was executed since boot (the status flag `POSITION_SET`).
    pub fn position_set(&self) -> bool {
        self.position_set
    }

    /// Whether the coils are energized.
    pub fn enabled(&self) -> bool {
        self.enabled
    }

    /// Latched faults.
    pub fn faults(&self) -> u8 {
        self.faults
    }

    /// Bytes from the host at MCU time `now_ticks`; answers are appended to `out`.
    pub fn receive(&mut self, bytes: &[u8], now_ticks: u64, out: &mut Vec<u8>) {
        let mut frames = Vec::new();
        self.decoder.feed(bytes, |r| {
            if let Ok(f) = r {
                frames.push(f);
            }
        });
        for f in frames {
            let action = self.link.on_frame(&f);
            if self.link.feeds_watchdog() {
                self.last_valid_ticks = now_ticks;
            }
            match action {
                Action::Execute { seq, command } => {
                    let r = self.execute(command, now_ticks);
                    let (b, n) = self.link.complete(seq, &r);
                    out.extend_from_slice(&b[..n]);
                }
                Action::Reply { bytes, len } => out.extend_from_slice(&bytes[..len]),
            }
        }
    }

    fn motors_off(&mut self) {
        self.steppers.clear();
        self.enabled = false;
    }

    fn execute(&mut self, c: Command, now: u64) -> Response {
        let clock_ticks = now as u32;
        let blocking = fault::WATCHDOG | fault::ESTOP | fault::OVERRUN;
        let reject = |reason: RejectReason| Response::Rejected { command_id: c.id(), reason: reason as u8 };
        match c {
            Command::Identify { .. } => Response::Identify(IdentifyInfo {
                protocol_version: PROTOCOL_VERSION,
                build: EMULATOR_BUILD,
                clock_hz: CLOCK_HZ,
                queue_capacity: QUEUE_CAPACITY,
                watchdog_ms: WATCHDOG_MS,
                step_mode: self.step_mode,
                axes: 2,
            }),
            Command::GetClock => Response::Clock { clock_ticks },
            Command::GetStatus => Response::Status(StatusInfo {
                clock_ticks,
                flags: (if self.enabled { flags::ENABLED } else { 0 })
                    | (if self.steppers.axes[0].moving() { flags::AXIS0_MOVING } else { 0 })
                    | (if self.steppers.axes[1].moving() { flags::AXIS1_MOVING } else { 0 })
                    | (if self.position_set { flags::POSITION_SET } else { 0 }),
                faults: self.faults,
                queue_free: [self.steppers.axes[0].free(), self.steppers.axes[1].free()],
                rx_errors: (self.decoder.stats().bad_crc + self.decoder.stats().bad_length).min(u16::MAX as u64) as u16,
                late_steps: self.late_steps,
            }),
            Command::GetPosition => Response::Position { clock_ticks, steps: self.positions() },
            Command::Enable => {
                if self.faults & blocking != 0 {
                    return reject(RejectReason::FaultLatched);
                }
                self.enabled = true;
                Response::Done { clock_ticks }
            }
            Command::Disable => {
                self.motors_off();
                Response::Done { clock_ticks }
            }
            Command::EStop => {
                self.motors_off();
                self.faults |= fault::ESTOP;
                Response::Done { clock_ticks }
            }
            Command::Reset => {
                self.motors_off();
                self.faults = 0;
                self.late_steps = 0;
                Response::Done { clock_ticks }
            }
            Command::SetStepClock { axis, clock_ticks: c32 } => {
                // The 32-bit clock near now.
                let ext = (now as i64 + c32.wrapping_sub(now as u32) as i32 as i64).max(0) as u64;
                match self.steppers.set_step_clock(axis, ext) {
                    Ok(()) => Response::Done { clock_ticks },
                    Err(r) => reject(r),
                }
            }
            Command::SetPosition { steps } => {
                if self.steppers.axes.iter().any(|a| a.moving() || a.queued() > 0) {
                    return reject(RejectReason::Busy);
                }
                let m = self.motor_steps();
                self.counter_offset = [steps[0].wrapping_sub(m[0]), steps[1].wrapping_sub(m[1])];
                self.position_set = true;
                Response::Done { clock_ticks }
            }
            Command::QueueStep(seg) => {
                if let Err(r) = validate(&seg) {
                    return reject(r);
                }
                if self.faults & blocking != 0 {
                    return reject(RejectReason::FaultLatched);
                }
                if !self.enabled {
                    return reject(RejectReason::NotEnabled);
                }
                let a = &self.steppers.axes[seg.axis as usize];
                let (queued_before, end_before) = (a.queued(), a.end_ticks());
                match self.steppers.push(seg, now) {
                    Ok(p) => {
                        if p.start_delay_ticks > 0 {
                            // Started late (as the firmware): counted, flagged and reported.
                            self.late_steps = self.late_steps.saturating_add(1);
                            self.faults |= fault::STEP_LATE;
                            self.late_starts += 1;
                        }
                        if let Some(t) = &mut self.trace {
                            t.push(QueueTrace {
                                now_ticks: now,
                                axis: seg.axis,
                                queued_before,
                                end_before,
                                start_delay_ticks: p.start_delay_ticks,
                            });
                        }
                        Response::Queued {
                            axis: seg.axis,
                            free_slots: p.free_slots,
                            start_delay_ticks: p.start_delay_ticks,
                        }
                    }
                    Err(r) => reject(r),
                }
            }
        }
    }

    /// Runs the steps due at `now_ticks` (calling `on_step(axis, tick, position)`).
    pub fn advance(&mut self, now_ticks: u64, mut on_step: impl FnMut(usize, u64, i32)) {
        let counts = &mut self.steps_executed;
        self.steppers.advance_to(now_ticks, |a, t, p| {
            counts[a] += 1;
            on_step(a, t, p)
        });
    }

    /// The watchdog at `now_ticks`: call after [`Self::receive`] has taken every byte that
    /// arrived by then (the chip receives continuously; an emulator that stalled must not
    /// count its own stall as the host's silence).
    /// Returns the tick of the last valid frame when it trips.
    pub fn watchdog(&mut self, now_ticks: u64) -> Option<u64> {
        let watchdog_ticks = WATCHDOG_MS as u64 * (CLOCK_HZ as u64 / 1000);
        if self.enabled && now_ticks.saturating_sub(self.last_valid_ticks) > watchdog_ticks {
            self.motors_off();
            self.faults |= fault::WATCHDOG;
            return Some(self.last_valid_ticks);
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_mcu_proto::link::{HostLink, LinkConfig, LinkEvent};
    use cbrc_mcu_proto::msg::Segment;

    fn exchange(host: &mut HostLink, mcu: &mut Emulator, now_ticks: u64) {
        let mut tx = Vec::new();
        host.take_tx(&mut tx);
        let mut back = Vec::new();
        mcu.receive(&tx, now_ticks, &mut back);
        host.on_bytes(&back, now_ticks * 500);
    }

    #[test]
    fn executes_segments_and_watchdog_stops() {
        let mut host = HostLink::new(LinkConfig::default(), 3, 0);
        let mut mcu = Emulator::new();
        exchange(&mut host, &mut mcu, 10);
        assert!(matches!(host.next_event(), Some(LinkEvent::Connected(_))));
        host.submit(Command::Enable, 0).unwrap();
        host.submit(Command::SetStepClock { axis: 1, clock_ticks: 1000 }, 0).unwrap();
        exchange(&mut host, &mut mcu, 20);
        let s = Segment { axis: 1, dir_positive: false, interval_ticks: 500, count: 10, add_ticks: 0 };
        host.submit(Command::QueueStep(s), 0).unwrap();
        exchange(&mut host, &mut mcu, 30);
        let mut times = Vec::new();
        mcu.advance(1000 + 5000, |_, t, _| times.push(t));
        assert_eq!(times, (1..=10).map(|k| 1000 + 500 * k).collect::<Vec<u64>>());
        assert_eq!(mcu.positions(), [0, -10]);
        // No frames for longer than the watchdog: motors off, WATCHDOG latched, Enable refused.
        mcu.advance(30 + 600_000, |_, _, _| {});
        mcu.watchdog(30 + 600_000);
        assert!(!mcu.enabled());
        assert_eq!(mcu.faults() & fault::WATCHDOG, fault::WATCHDOG);
        while host.next_event().is_some() {}
        host.submit(Command::Enable, 0).unwrap();
        exchange(&mut host, &mut mcu, 600_100);
        let ev: Vec<_> = std::iter::from_fn(|| host.next_event()).collect();
        assert!(
            ev.iter().any(|e| matches!(e, LinkEvent::Response { response: Response::Rejected { reason: 4, .. }, .. })),
            "{ev:?}"
        );
    }

    #[test]
    fn set_position_sets_the_counters_not_the_motors_and_is_flagged_until_a_boot() {
        let mut host = HostLink::new(LinkConfig::default(), 5, 0);
        let mut mcu = Emulator::new();
        exchange(&mut host, &mut mcu, 10);
        host.submit(Command::Enable, 0).unwrap();
        host.submit(Command::SetStepClock { axis: 0, clock_ticks: 1000 }, 0).unwrap();
        host.submit(
            Command::QueueStep(Segment { axis: 0, dir_positive: true, interval_ticks: 500, count: 10, add_ticks: 0 }),
            0,
        )
        .unwrap();
        // Refused while an axis runs or holds a segment.
        host.submit(Command::SetPosition { steps: [1393, -5] }, 0).unwrap();
        exchange(&mut host, &mut mcu, 20);
        let ev: Vec<_> = std::iter::from_fn(|| host.next_event()).collect();
        assert!(
            ev.iter().any(|e| matches!(
                e,
                LinkEvent::Response { response: Response::Rejected { command_id: 0x0B, reason: 8 }, .. }
            )),
            "{ev:?}"
        );
        assert!(!mcu.position_set());
        mcu.advance(20_000, |_, _, _| {});
        host.submit(Command::SetPosition { steps: [1393, -5] }, 0).unwrap();
        host.submit(Command::GetStatus, 0).unwrap();
        exchange(&mut host, &mut mcu, 20_000);
        let ev: Vec<_> = std::iter::from_fn(|| host.next_event()).collect();
        assert!(
            ev.iter().any(|e| matches!(e, LinkEvent::Response { response: Response::Status(s), .. }
                if s.flags & flags::POSITION_SET != 0)),
            "{ev:?}"
        );
        assert_eq!((mcu.positions(), mcu.motor_steps()), ([1393, -5], [10, 0]));
        // Steps count on from the position set; Reset keeps the counters and the flag.
        host.submit(
            Command::QueueStep(Segment { axis: 0, dir_positive: false, interval_ticks: 500, count: 3, add_ticks: 0 }),
            0,
        )
        .unwrap();
        host.submit(Command::Reset, 0).unwrap();
        exchange(&mut host, &mut mcu, 20_100);
        assert_eq!(mcu.positions(), [1393, -5], "the reset cleared the queue before a step");
        assert!(mcu.position_set());
    }

    #[test]
    fn a_late_segment_starts_late_and_its_answer_says_by_how_much() {
        let mut host = HostLink::new(LinkConfig::default(), 9, 0);
        let mut mcu = Emulator::new();
        mcu.set_tracing(true);
        exchange(&mut host, &mut mcu, 10);
        host.submit(Command::Enable, 0).unwrap();
        host.submit(Command::SetStepClock { axis: 0, clock_ticks: 1000 }, 0).unwrap();
        exchange(&mut host, &mut mcu, 20);
        // First step due at 1500; the segment arrives at 9000.
        let s = Segment { axis: 0, dir_positive: true, interval_ticks: 500, count: 4, add_ticks: 0 };
        host.submit(Command::QueueStep(s), 0).unwrap();
        exchange(&mut host, &mut mcu, 9000);
        let start = 9000 + cbrc_mcu_proto::LATE_START_TICKS as u64;
        let delay = (start - 1500) as u32;
        let ev: Vec<_> = std::iter::from_fn(|| host.next_event()).collect();
        assert!(
            ev.iter().any(|e| matches!(e, LinkEvent::Response {
                response: Response::Queued { axis: 0, start_delay_ticks, .. }, ..
            } if *start_delay_ticks == delay)),
            "{ev:?}"
        );
        let mut times = Vec::new();
        mcu.advance(start + 5000, |_, t, _| times.push(t));
        assert_eq!(times, (0..4).map(|k| start + 500 * k).collect::<Vec<u64>>());
        assert_eq!((mcu.late_starts, mcu.faults() & fault::STEP_LATE), (1, fault::STEP_LATE));
        let t = mcu.take_trace();
        assert_eq!(t.len(), 1);
        assert_eq!((t[0].now_ticks, t[0].end_before, t[0].start_delay_ticks), (9000, None, delay));
    }
}
