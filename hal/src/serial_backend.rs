//! The serial backend: the HAL drives the MCU (the UNO firmware, or `cbrc-mcu-emu`) through the
//! I/O thread of [`crate::mcu_io`] and reads the OpenScale boards through
//! [`crate::openscale::OpenScaleReader`]s. Everything the control loop calls here is
//! non-blocking and allocation-free (bounded channels, fixed rings).
//!
//! Scheduling: the control loop evaluates its targets `lead` ahead (110 ms: the queue is kept
//! at least 100 ms ahead, plus one window); every cycle's targets are kept, and every 10 ms
//! window turns each axis's steps into `QueueStep` segments in MCU ticks through the clock fit
//! ([`timed_segments`]): each step within the control cycle at which its target changed, as the
//! sim backend executes it, by one segment whose intervals change linearly (`add`), or two when
//! one cannot (typically a first step after a long interval) and the MCU's queue has room.
//! (Evenly spaced steps per window, [`window_segments`], now only the fallback, changed the
//! drums' speed in jumps every 10 ms, put steps up to 4.5 ms off the sim backend's times and
//! rang the cables up to 1.3 N lower.) About one segment per window and axis keeps the MCU's
//! 16-slot queue about 160 ms deep, more than the lead; a second segment is sent only while
//! fewer than 14 may be held: the queue never fills and the lead is kept.
//!
//! The executed position at any instant is predicted from the queued segments. A segment that
//! reaches an idle axis after its first step was due (the host, its I/O thread, the link or an
//! emulator stalled for longer than the lead) is started late by the MCU, whose `Queued`
//! answer gives the delay: that segment and every later one of the axis are moved by it in the
//! model (the following windows then catch up at most 1/7 faster than planned). The MCU's
//! polled positions are checked against the model made of the segments answered before the
//! position was read (answers come in the MCU's order of execution), so a segment whose late
//! start is not yet known is never counted.
//!
//! Faults: the link down, an MCU reset, a command lost or refused, a polled `Status` carrying
//! a latched MCU fault (WATCHDOG, ESTOP not commanded by this host, RX_OVERFLOW, OVERRUN, or
//! STEP_LATE for more than [`STEP_LATE_FAULT_STEPS`] late steps in a second beyond the late
//! starts already applied), or a position read back
//! that differs from the schedule by more than [`POSITION_TOLERANCE_STEPS`] raise `MCU_LINK`;
//! a load-cell board without a reading for a second raises `LOAD_CELL_LINK`. The MCU's own
//! watchdog stops the motors. [`SerialBackend::diagnosis`] says why in words (the link-down
//! reason, the MCU's fault names, the reset's position bound, which load cell and how) before
//! the counters. At start-up, a port that is missing, not a character device or cannot be
//! opened, and a baud rate out of range, are errors ([`SerialBackend::check_config`]), not a
//! link down.
//!
//! Position across a (re)connection. The MCU's step counters are the only record of where the
//! motors are, and an MCU reset (brown-out, its hardware watchdog, a USB reset) zeroes them.
//! The HAL then knows the executed position only as well as its model of the schedule: the MCU
//! executed the queued segments up to the reset, which came after the last answer it sent with
//! its clock (the 10 ms polls) and before the `Unsynced` answer that revealed it. The backend
//! takes the executed position over that window from the segments it queued ([`PositionLoss`]:
//! the lowest and highest the model allows, the segments the MCU had acknowledged and those it
//! may have taken), uses the middle as the rebased position (the reconnected MCU's zero) and
//! keeps the half-width as the bound, which the diagnosis names with the reset. (It used to
//! rebase on the *planned* position, the lead of 110 ms plus the braking ahead of the
//! executed one: the next move ended 52 steps, 7 mm, from its goal, reported done.) The bound
//! is the model's; it cannot see what happened while the coils were off (an UNO's pins float
//! after a reset): a drum back-driven by the load is not in it. A careful operator re-homes, or
//! at least checks the position against the load cells, before trusting a position whose bound
//! matters; the HAL faults (`MCU_LINK`, latched until `reset`) so nothing moves on it unseen,
//! and after `reset` it runs on the rebased position, as the controller does (the process
//! rebases the controller on [`SerialBackend::take_rebase`], so no jump is commanded to the old
//! plan). A link that went down without a known reset may have left the MCU running with its
//! counters: after the reconnection the counters read back are taken as they are when the MCU
//! says it kept them (`POSITION_SET`, below) and they lie within the model's bound, else the MCU
//! is taken to have reset.
//!
//! Every new session (a connection) first waits for a polled `Status` with both axes idle (the
//! MCU may still be running a previous session's queue: it executes it after its host died, up
//! to its 250 ms watchdog; one still moving after [`IDLE_WAIT_TICKS`] is stopped with
//! `Disable`), then reads the counters, decides the position and sets the MCU's counters to it
//! (`SetPosition`, protocol 3), so they count absolute steps in the HAL's frame from then on;
//! only then does the schedule start. The position: at the first connection of a HAL, where
//! the process was told (`--start`, or the previous HAL's last step counts); after a loss, as
//! above; and for a HAL restarted by the supervisor ([`SerialBackend::set_restarted`]) the
//! MCU's own counters when its status has `POSITION_SET` (it has not reset since a host set
//! them: they are where its motors are, after the queue the previous HAL left ran out), else
//! (it reset: they count from its boot) the previous HAL's last step counts, as before
//! ([`RestartPosition`]). The previous HAL's last published counts are the executed position
//! when it died, not where the MCU stopped: it went on executing its queue (the serial-emu
//! tester's restarted HAL was 53 to 313 steps off, unflagged).

use crate::fault_names::{mcu_fault_names, reject_reason_name};
use crate::mcu_io::{LinkDown, McuEvent, McuIo, McuIoConfig};
use crate::openscale::{Calibration, OpenError, OpenScaleReader, Reading};
use cbrc_mcu_proto::clock::ClockEstimate;
use cbrc_mcu_proto::msg::{faults as mcu_faults, Command, Response, Segment};
use cbrc_mcu_proto::{MIN_INTERVAL_TICKS, QUEUE_CAPACITY};
use cbrc_shm_schema::{fault, HalTension};
use std::path::{Path, PathBuf};

/// A command in words, for the lines people read ("QueueStep (axis 1, 3 steps up, interval
/// 500 ticks, add 0)", not its Debug form).
pub fn command_words(c: &Command) -> String {
    match *c {
        Command::Identify { resync: true } => "Identify (resync)".to_string(),
        Command::SetStepClock { axis, clock_ticks } => format!("SetStepClock (axis {axis}, clock {clock_ticks} ticks)"),
        Command::QueueStep(s) => format!(
            "QueueStep (axis {}, {} steps {}, interval {} ticks, add {})",
            s.axis,
            s.count,
            if s.dir_positive { "up" } else { "down" },
            s.interval_ticks,
            s.add_ticks
        ),
        _ => c.name().to_string(),
    }
}

/// Steps queued ahead of the executed position (ns).
pub const LEAD_NS: u64 = 110_000_000;
/// One scheduling window (ns).
pub const WINDOW_NS: u64 = 10_000_000;
/// Largest accepted difference between the schedule and the MCU's read-back position (steps).
/// The model is exact (segments in ticks, late starts applied from the MCU's answers, only
/// answered segments counted), so any difference is a step the MCU did not execute as
/// scheduled; the tolerance covers a step due within [`cbrc_mcu_proto::STEP_TOLERANCE_TICKS`]
/// of the read and one due within the late-start tolerance of its segment's arrival.
///
/// Fixed defect (protocol v1): the MCU started a late segment late without saying so, and its
/// 16-slot queue, filled at two segments per 10 ms window, held only about 77 ms of steps
/// (not the 100 ms lead): a stall of the emulator or the I/O thread over about 80 ms ran an
/// axis dry, the next segment started late, and the read-back was off the schedule by the
/// delay (3 to 160 steps) in about half of the serial-emu demo runs.
pub const POSITION_TOLERANCE_STEPS: i64 = 2;
/// The following windows run at most this much faster than planned (as intervals: 7/8 of the
/// planned one) to make up a late start's delay.
pub const CATCH_UP_INTERVAL: (u64, u64) = (7, 8);
/// Late steps (beyond the late starts the schedule follows) within one second of MCU time that
/// raise `MCU_LINK` for STEP_LATE. A step over 100 µs late is still executed, in order (the
/// read-back check would see a lost one; over 1 ms is OVERRUN, which faults at once): the real
/// firmware has a few when both axes step at the same tick, and a crane is not stopped for
/// them; a stream of them is a firmware that cannot keep up.
pub const STEP_LATE_FAULT_STEPS: u64 = 8;
/// A new session waits this long (MCU ticks, 1 s) for the MCU's axes to come to rest (the
/// previous session's queue running out) before it stops them with `Disable`.
pub const IDLE_WAIT_TICKS: u64 = cbrc_mcu_proto::CLOCK_HZ as u64;
/// How far ahead of the executed position a session's queue reaches at most (ns): the lead and
/// one window. A host that died left at most this much motion queued.
pub const QUEUED_AHEAD_NS: u64 = LEAD_NS + WINDOW_NS;
/// A load-cell board silent this long is a lost link (ns).
pub const LOAD_CELL_TIMEOUT_NS: u64 = 1_000_000_000;
const RING: usize = 256;

/// Where the serial backend talks.
#[derive(Debug, Clone)]
pub struct SerialConfig {
    pub port: PathBuf,
    pub baud: u32,
    /// Wait after opening the MCU port (ms): 1500 for an UNO (it resets on open).
    pub open_delay_ms: u64,
    /// One OpenScale port per configured load cell, in configuration order.
    pub load_cells: Vec<PathBuf>,
    pub load_cell_baud: u32,
    /// The calibration of each load cell's board, in configuration order (missing: the default).
    pub calibrations: Vec<Calibration>,
    /// `10 · module + cable` of each configured load cell, for `hal/tension`.
    pub cable_codes: Vec<u64>,
}

#[derive(Debug, Clone, Copy, Default)]
struct Seg {
    first_tick: u64,
    /// The segment's `interval_ticks` (before its first step); the interval before its step
    /// `k` (0-based) is `interval + k·add`.
    interval: u64,
    add: i64,
    count: u64,
    dir: i64,
    /// The axis's `QueueStep` number (the n-th sent since start): its answer is the n-th.
    id: u64,
}

impl Seg {
    /// Ticks from the segment's first step to its step `i` (0-based), as the MCU times it:
    /// `i·interval + add·i(i+1)/2` (every interval at least [`MIN_INTERVAL_TICKS`] at both
    /// ends of a valid segment, so all positive and the offsets increasing).
    fn offset(&self, i: u64) -> u64 {
        let i = i as i64;
        (i * self.interval as i64 + self.add * i * (i + 1) / 2).max(0) as u64
    }

    /// The tick of the segment's last step.
    fn end_tick(&self) -> u64 {
        self.first_tick + self.offset(self.count.saturating_sub(1))
    }

    /// Steps done by tick `t` (at or after the first step).
    fn done_by(&self, t: u64) -> u64 {
        if t < self.first_tick {
            return 0;
        }
        let dt = t - self.first_tick;
        if self.add == 0 {
            return (dt / self.interval.max(1) + 1).min(self.count);
        }
        // The largest i with offset(i) <= dt (offsets increase with i).
        let (mut lo, mut hi) = (0u64, self.count - 1);
        while lo < hi {
            let mid = (lo + hi).div_ceil(2);
            if self.offset(mid) <= dt {
                lo = mid;
            } else {
                hi = mid - 1;
            }
        }
        lo + 1
    }
}

#[derive(Debug, Clone, Copy)]
struct AxisPlan {
    /// Absolute step position planned up to the last window.
    planned: i64,
    /// MCU tick of the last planned step (None: set the step clock first).
    last_step_tick: Option<u64>,
    ring: [Seg; RING],
    head: usize,
    len: usize,
    /// Absolute position before the oldest segment in the ring.
    base_pos: i64,
}

impl AxisPlan {
    fn new(pos: i64) -> Self {
        Self { planned: pos, last_step_tick: None, ring: [Seg::default(); RING], head: 0, len: 0, base_pos: pos }
    }

    fn push(&mut self, s: Seg) {
        if self.len == RING {
            // Forget the oldest: fold it into the base.
            let o = self.ring[self.head];
            self.base_pos += o.dir * o.count as i64;
            self.head = (self.head + 1) % RING;
            self.len -= 1;
        }
        self.ring[(self.head + self.len) % RING] = s;
        self.len += 1;
    }

    /// The planned position at MCU tick `t`, counting the segments numbered below `until_id`.
    fn position_at(&self, t: u64, until_id: u64) -> i64 {
        let mut p = self.base_pos;
        for i in 0..self.len {
            let s = self.ring[(self.head + i) % RING];
            if t < s.first_tick || s.id >= until_id {
                break;
            }
            p += s.dir * s.done_by(t) as i64;
        }
        p
    }

    /// The MCU started segment `id` late by `delay` ticks: it and every later segment move.
    /// Returns whether the segment is in this plan (not one of a plan since rebased).
    fn delay_from(&mut self, id: u64, delay: u64) -> bool {
        let mut found = false;
        for i in 0..self.len {
            let s = &mut self.ring[(self.head + i) % RING];
            if s.id >= id {
                found |= s.id == id;
                s.first_tick += delay;
            }
        }
        if found {
            if let Some(t) = &mut self.last_step_tick {
                *t += delay;
            }
        }
        found
    }

    /// The lowest and highest executed position over MCU ticks `[t0, t1]`, counting either the
    /// segments numbered below `answered` (those the MCU had surely taken by `t0`) or every
    /// segment sent (it may have taken those whose answers it never sent). The position is
    /// monotonic within a segment, so its extremes lie at the window's ends or a segment's.
    fn range_between(&self, t0: u64, t1: u64, answered: u64) -> (i64, i64) {
        let (mut lo, mut hi) = (i64::MAX, i64::MIN);
        let mut at = |t: u64| {
            for until in [answered, u64::MAX] {
                let p = self.position_at(t, until);
                lo = lo.min(p);
                hi = hi.max(p);
            }
        };
        at(t0);
        at(t1);
        for i in 0..self.len {
            let s = self.ring[(self.head + i) % RING];
            for t in [s.first_tick.saturating_sub(1), s.end_tick()] {
                if (t0..=t1).contains(&t) {
                    at(t);
                }
            }
        }
        (lo, hi)
    }

    /// Folds segments that ended before `t` into the base.
    fn forget_before(&mut self, t: u64) {
        while self.len > 0 {
            let s = self.ring[self.head];
            if s.end_tick() >= t {
                break;
            }
            self.base_pos += s.dir * s.count as i64;
            self.head = (self.head + 1) % RING;
            self.len -= 1;
        }
    }
}

/// How the MCU's state was lost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LossCause {
    /// The MCU answered `Unsynced`: it reset, its counters restart from 0.
    McuReset,
    /// The link went down (no answer, the port failed): the MCU may or may not have reset.
    LinkDown,
}

/// The executed position when the MCU's state was lost, as the schedule's model has it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PositionLoss {
    pub cause: LossCause,
    /// The executed position taken (absolute steps): the middle of what the model allows.
    pub estimate: [i64; 2],
    /// The executed position was within `estimate ± bound` (steps), as far as the model knows.
    pub bound: [i64; 2],
    /// What the schedule had planned by then (the lead and any braking ahead of `estimate`).
    pub planned: [i64; 2],
    /// MCU ticks: the last the MCU was known to have reached, and when the loss was seen
    /// (`u64::MAX`: the queue may have run to its end).
    pub window_ticks: (u64, u64),
    /// After the reconnection: the MCU still had its counters (they lay within the bound of the
    /// old zero), so the position is exact again.
    pub counters_kept: bool,
}

/// Where a HAL restarted by the supervisor takes the crane to be, once the MCU has answered
/// ([`SerialBackend::restart_position`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RestartPosition {
    /// The MCU kept its step counters (`POSITION_SET`: no reset since a host set them): the
    /// crane is at `counts`, read once its axes were idle. `assumed`: what the HAL had been
    /// told (the previous HAL's last published counts, or `--start`).
    McuCounts { counts: [i64; 2], assumed: [i64; 2] },
    /// The MCU has reset since (its counters count from its boot): the crane is assumed at
    /// `assumed`, which the MCU's queue may have overrun by up to [`QUEUED_AHEAD_NS`] of motion.
    McuReset { assumed: [i64; 2] },
}

/// Where a new session is in taking the MCU's counters (module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sync {
    /// Waiting for a `Status` with both axes idle: since this MCU tick, and whether `Disable`
    /// was sent to stop them.
    AwaitIdle { since_ticks: Option<u64>, stopped: bool },
    /// The axes are idle: the next `Position` gives the counters (`position_set`: the
    /// status's `POSITION_SET`).
    AwaitCounts { position_set: bool },
    /// `SetPosition { pos }` sent (the counters read were `counts`): the plan is rebased on
    /// `pos` when it is answered.
    AwaitSet { pos: [i64; 2], counts: [i32; 2] },
    /// The session runs.
    Ready,
}

/// Why a load-cell board raised `LOAD_CELL_LINK`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellTrouble {
    /// The port failed (unplugged, closed); the reader reopens it.
    PortFailed,
    /// Lines come, but none is a reading (this many within the timeout; the board's last
    /// one is in the reader, [`OpenScaleReader::last_unparsed`]).
    Unparsed(u64),
    /// Bytes come (this many within the timeout) but no line ends.
    NoLineEnd(u64),
    /// Nothing comes.
    Silent,
}

/// The serial backend.
pub struct SerialBackend {
    io: McuIo,
    port: PathBuf,
    scales: Vec<OpenScaleReader>,
    cable_codes: Vec<u64>,
    last_reading_ns: Vec<u64>,
    /// Each board's byte and unparsed-line counts at its last reading or check.
    cell_counts_at: Vec<(u64, u64)>,
    /// The last load-cell trouble: cell index and what.
    cell_trouble: Option<(usize, CellTrouble)>,
    /// The last link-down reason, and whether the link had been connected when it went down.
    last_down: Option<(LinkDown, bool)>,
    /// The last MCU tick the MCU is known to have reached (a polled answer's clock) and the
    /// `QueueStep`s answered by then, per axis.
    alive: Option<(u64, [u64; 2])>,
    /// The last loss of the MCU's state and the position taken for it.
    loss: Option<PositionLoss>,
    /// Where the session is in taking the MCU's counters (the loss, if any, is applied at its end).
    sync: Sync,
    /// Restarted by the supervisor: the first session takes the MCU's counters if it kept them
    /// (false once decided).
    restarted: bool,
    restart_position: Option<RestartPosition>,
    /// The plan was rebased here (for the controller: [`Self::take_rebase`]).
    rebased: Option<[i64; 2]>,
    /// MCU fault bits seen in polled statuses since the last reset (the ones that fault).
    mcu_faults: u8,
    /// A `Reset` is on its way: statuses still show the faults it clears until it is answered.
    status_blind: bool,
    /// The previous status's late-step count and the MCU's late starts by then.
    prev_late: Option<(u16, u64)>,
    /// Every `Queued` with a start delay (the MCU counts each as a late step).
    mcu_late_starts: u64,
    /// Late steps the MCU counted beyond its late starts.
    late_steps: u64,
    /// The MCU tick a one-second window of late steps began at, and those steps.
    late_window: (u64, u64),
    readings: Vec<(usize, Reading)>,
    plan: [AxisPlan; 2],
    /// Absolute step position of MCU position 0.
    mcu_zero: [i64; 2],
    connected: bool,
    enabled_sent: Option<bool>,
    estop_sent: bool,
    /// The MCU's queues were cleared (disable, e-stop, reset): the plan is rebased on a
    /// read-back position instead of checked against it: the second one from now (the first
    /// may have been asked before the MCU cleared its queues). 0: none pending.
    resync_pending: u8,
    last_rejection: Option<(Command, Response)>,
    /// Answers that contradict their command (a `Queued` naming another axis, or more free
    /// slots than a queue has): counted, and the last one.
    pub protocol_errors: u64,
    last_protocol_error: Option<(Command, Response)>,
    /// Cycles that asked for motion while the MCU could not take it.
    no_mcu_motion: u64,
    /// Axis, planned and read-back positions (relative to the MCU's zero) and the MCU tick.
    last_mismatch: Option<(usize, i64, i32, u64)>,
    /// Per axis: `QueueStep`s sent to the I/O thread, and answered (or reported lost) since.
    queue_sent: [u64; 2],
    queue_answered: [u64; 2],
    /// Segments the MCU started late (applied to the plan), and the largest delay (ticks).
    pub late_starts: u64,
    pub max_start_delay_ticks: u64,
    clock: Option<ClockEstimate>,
    next_window_ns: u64,
    window_start_ns: u64,
    /// The window's control cycles so far: their scheduled time (ns) and targets.
    cycles: [(u64, [i64; 2]); MAX_WINDOW_CYCLES],
    n_cycles: usize,
    /// Windows whose steps were fitted by two segments on an axis, and that fell back to
    /// evenly spaced steps (diagnostics).
    pub two_segment_windows: u64,
    pub even_windows: u64,
    pending_faults: u64,
    /// Events seen (diagnostics): answers, lost commands, resets, downs, position mismatches.
    pub counts: [u64; 5],
    started_ns: u64,
}

/// The backend could not start.
#[derive(Debug, thiserror::Error)]
pub enum SerialError {
    #[error("cannot start the MCU I/O thread: {0}")]
    Io(#[from] std::io::Error),
    #[error(transparent)]
    LoadCell(#[from] OpenError),
    #[error("{given} load-cell ports given but the configuration has {configured} load cells")]
    LoadCellCount { given: usize, configured: usize },
    #[error("{what} baud rate {baud} is out of range: allowed {BAUD_MIN} to {BAUD_MAX}")]
    Baud { what: &'static str, baud: u32 },
    #[error("cannot open the {what} port {port}: {reason}")]
    Port { what: &'static str, port: PathBuf, reason: String },
    #[error(
        "the {what} port {port} is the same device as the {other} port {other_port} ({device}): every port is \
         another device (the MCU on --port, each OpenScale board on its own --load-cell)"
    )]
    DuplicatePort { what: String, port: PathBuf, other: String, other_port: PathBuf, device: String },
}

/// The lowest baud rate the serial backend accepts (MCU and OpenScale ports).
pub const BAUD_MIN: u32 = 300;
/// The highest baud rate the serial backend accepts (the UNO's USB serial tops out at 2 Mbaud).
pub const BAUD_MAX: u32 = 2_000_000;

/// Checks that `port` is there and is a character device (a serial port or a pty).
pub fn check_port_path(what: &'static str, port: &Path) -> Result<(), SerialError> {
    use std::os::unix::fs::FileTypeExt;
    let bad = |reason: String| SerialError::Port { what, port: port.to_path_buf(), reason };
    let meta = std::fs::metadata(port).map_err(|e| bad(e.to_string()))?;
    let t = meta.file_type();
    if t.is_char_device() {
        return Ok(());
    }
    let kind = if t.is_dir() {
        "a directory"
    } else if t.is_file() {
        "a regular file"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_block_device() {
        "a block device"
    } else {
        "not a device"
    };
    Err(bad(format!(
        "it is {kind}, not a serial port (allowed: a character device such as /dev/ttyACM0, /dev/ttyUSB0 or a pty of \
         cbrc-mcu-emu)"
    )))
}

/// Checks that the MCU's port and the load-cell ports are all different devices: the paths
/// canonicalized (symbolic links such as `/dev/serial/by-id/...` resolved), and the device
/// numbers of character devices compared. (The MCU's port given again as a load-cell port
/// failed as "MCU link down: ... entity not found" and "Unable to acquire exclusive lock".)
pub fn check_distinct_ports(cfg: &SerialConfig) -> Result<(), SerialError> {
    use std::os::unix::fs::MetadataExt;
    let mut seen: Vec<(String, &Path, PathBuf, Option<u64>)> = Vec::new();
    let named = std::iter::once(("MCU".to_string(), cfg.port.as_path()))
        .chain(cfg.load_cells.iter().enumerate().map(|(i, p)| (format!("load-cell {i}"), p.as_path())));
    for (what, port) in named {
        let canonical = std::fs::canonicalize(port).unwrap_or_else(|_| port.to_path_buf());
        let rdev = std::fs::metadata(port).ok().filter(|m| m.rdev() != 0).map(|m| m.rdev());
        if let Some((other, other_port, c, _)) =
            seen.iter().find(|(_, _, c, d)| *c == canonical || (rdev.is_some() && *d == rdev))
        {
            return Err(SerialError::DuplicatePort {
                what,
                port: port.to_path_buf(),
                other: other.clone(),
                other_port: other_port.to_path_buf(),
                device: c.display().to_string(),
            });
        }
        seen.push((what, port, canonical, rdev));
    }
    Ok(())
}

/// Checks a baud rate against [`BAUD_MIN`] and [`BAUD_MAX`].
pub fn check_baud(what: &'static str, baud: u32) -> Result<(), SerialError> {
    if (BAUD_MIN..=BAUD_MAX).contains(&baud) {
        Ok(())
    } else {
        Err(SerialError::Baud { what, baud })
    }
}

/// Opens `port` at `baud` once and closes it: a port that cannot be opened is an error at
/// start-up, not a link that is down for ever.
fn try_open(what: &'static str, port: &Path, baud: u32) -> Result<(), SerialError> {
    serialport::new(port.to_string_lossy(), baud)
        .timeout(std::time::Duration::from_millis(20))
        .open()
        .map(drop)
        .map_err(|e| SerialError::Port {
            what,
            port: port.to_path_buf(),
            reason: format!("{e} (allowed: a serial port that is present and free, or a pty of cbrc-mcu-emu)"),
        })
}

impl SerialBackend {
    /// Checks what the backend needs at start-up: the baud rates in range, one port per
    /// configured load cell (or none), every port a character device that can be opened. The
    /// backend checks this itself; a process checks it first to fail before it changes its
    /// scheduling. A link that drops later is a fault ([`fault::MCU_LINK`]), not an error.
    pub fn check_config(cfg: &SerialConfig) -> Result<(), SerialError> {
        Self::check_ports(cfg)?;
        try_open("MCU", &cfg.port, cfg.baud)?;
        for p in &cfg.load_cells {
            try_open("load-cell", p, cfg.load_cell_baud)?;
        }
        Ok(())
    }

    /// What [`SerialBackend::check_config`] checks without opening a port: the baud rates,
    /// the number of load-cell ports, each port a character device.
    fn check_ports(cfg: &SerialConfig) -> Result<(), SerialError> {
        check_baud("MCU", cfg.baud)?;
        if !cfg.load_cells.is_empty() {
            check_baud("load-cell", cfg.load_cell_baud)?;
        }
        if !cfg.load_cells.is_empty() && cfg.load_cells.len() != cfg.cable_codes.len() {
            return Err(SerialError::LoadCellCount { given: cfg.load_cells.len(), configured: cfg.cable_codes.len() });
        }
        check_port_path("MCU", &cfg.port)?;
        for p in &cfg.load_cells {
            check_port_path("load-cell", p)?;
        }
        check_distinct_ports(cfg)
    }

    /// Starts the I/O threads; `start_steps` is where the crane is (absolute steps). Fails on
    /// a baud rate out of range or a port that is missing or not a device, without opening
    /// anything (the process runs [`SerialBackend::check_config`], which also opens each port
    /// once, before it changes its scheduling: not again here); the load-cell boards' ports
    /// are opened by their readers, which report a failure.
    pub fn new(cfg: &SerialConfig, start_steps: [i64; 2], now_ns: u64) -> Result<Self, SerialError> {
        Self::with_step_mode(cfg, None, start_steps, now_ns)
    }

    /// [`Self::new`], refusing an MCU whose `Identify.step_mode` is not `step_mode` (1 full,
    /// 2 half: the configuration's; None: 1 or 2 accepted).
    pub fn with_step_mode(
        cfg: &SerialConfig,
        step_mode: Option<u8>,
        start_steps: [i64; 2],
        now_ns: u64,
    ) -> Result<Self, SerialError> {
        Self::check_ports(cfg)?;
        let mut io_cfg = McuIoConfig::new(&cfg.port, cfg.baud);
        io_cfg.open_delay_ms = cfg.open_delay_ms;
        io_cfg.step_mode = step_mode;
        let io = McuIo::start(io_cfg)?;
        let scales: Vec<OpenScaleReader> = cfg
            .load_cells
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let cal = cfg.calibrations.get(i).copied().unwrap_or_default();
                OpenScaleReader::start(p.clone(), cfg.load_cell_baud, cal)
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self::with_io(io, cfg.port.clone(), scales, cfg.cable_codes.clone(), start_steps, now_ns))
    }

    fn with_io(
        io: McuIo,
        port: PathBuf,
        scales: Vec<OpenScaleReader>,
        cable_codes: Vec<u64>,
        start_steps: [i64; 2],
        now_ns: u64,
    ) -> Self {
        let n = scales.len();
        Self {
            io,
            port,
            scales,
            cable_codes,
            last_reading_ns: vec![now_ns; n],
            cell_counts_at: vec![(0, 0); n],
            cell_trouble: None,
            last_down: None,
            alive: None,
            loss: None,
            sync: Sync::Ready,
            restarted: false,
            restart_position: None,
            rebased: None,
            mcu_faults: 0,
            status_blind: false,
            prev_late: None,
            mcu_late_starts: 0,
            late_steps: 0,
            late_window: (0, 0),
            readings: Vec::with_capacity(64),
            plan: [AxisPlan::new(start_steps[0]), AxisPlan::new(start_steps[1])],
            mcu_zero: start_steps,
            connected: false,
            enabled_sent: None,
            estop_sent: false,
            resync_pending: 0,
            last_rejection: None,
            protocol_errors: 0,
            last_protocol_error: None,
            no_mcu_motion: 0,
            last_mismatch: None,
            queue_sent: [0; 2],
            queue_answered: [0; 2],
            late_starts: 0,
            max_start_delay_ticks: 0,
            clock: None,
            next_window_ns: 0,
            window_start_ns: 0,
            cycles: [(0, [0; 2]); MAX_WINDOW_CYCLES],
            n_cycles: 0,
            two_segment_windows: 0,
            even_windows: 0,
            pending_faults: 0,
            counts: [0; 5],
            started_ns: now_ns,
        }
    }

    /// Why the backend faulted, in words (empty when nothing is known): the link-down reason,
    /// the MCU's latched faults, an MCU reset and the bound of the position taken, the last
    /// refused command, which load cell and how. Off the hot path (it allocates).
    pub fn reasons(&self) -> String {
        use std::fmt::Write;
        let port = self.port.display();
        let mut r = String::new();
        let sep = |r: &mut String| {
            if !r.is_empty() {
                r.push_str("; ");
            }
        };
        if let Some((d, was_connected)) = self.last_down {
            sep(&mut r);
            r.push_str(&d.describe(&self.port, was_connected));
        }
        if let Some(l) = self.loss {
            sep(&mut r);
            let what = match l.cause {
                LossCause::McuReset => "the MCU reset (it answered Unsynced): its queues and step counters are gone",
                LossCause::LinkDown => "the MCU's state was lost with the link",
            };
            let _ = write!(r, "{what}; ");
            if l.counters_kept {
                let _ = write!(
                    r,
                    "it kept its step counters: the position is exact (x {}, y {} steps)",
                    l.estimate[0], l.estimate[1]
                );
            } else {
                let _ = write!(
                    r,
                    "executed position taken from the schedule: x {} ± {}, y {} ± {} steps (the schedule had planned x {}, \
                     y {}); the position is uncertain by up to that bound (more if a drum turned with the coils off): \
                     check it before trusting it",
                    l.estimate[0], l.bound[0], l.estimate[1], l.bound[1], l.planned[0], l.planned[1]
                );
            }
        }
        if self.mcu_faults != 0 {
            sep(&mut r);
            let _ = write!(r, "the MCU on {port} reports {} latched", mcu_fault_names(self.mcu_faults));
            if self.mcu_faults & mcu_faults::WATCHDOG != 0 {
                r.push_str(" (WATCHDOG: no valid frame for 250 ms while enabled: queues cleared, coils off)");
            }
            if self.mcu_faults & mcu_faults::OVERRUN != 0 {
                r.push_str(" (OVERRUN: a step over 1 ms late: queues cleared)");
            }
            if self.mcu_faults & mcu_faults::STEP_LATE != 0 {
                let _ = write!(r, " ({} late steps beyond its late starts)", self.late_steps);
            }
        }
        if let Some((c, Response::Rejected { reason, .. })) = self.last_rejection {
            sep(&mut r);
            let _ = write!(r, "the MCU refused {}: {}", command_words(&c), reject_reason_name(reason));
        }
        if let Some((Command::QueueStep(q), Response::Queued { axis, free_slots, .. })) = self.last_protocol_error {
            sep(&mut r);
            let _ = write!(
                r,
                "the MCU on {port} answered a QueueStep on axis {} with Queued naming axis {axis} and {free_slots} free \
                 slots (a queue holds {QUEUE_CAPACITY}): {} protocol error(s)",
                q.axis,
                self.protocol_errors
            );
            if axis != q.axis {
                r.push_str(
                    "; which axis holds the segment is unknown: the schedule's model of the MCU's queues is broken",
                );
            } else {
                r.push_str("; the free slots are not believed (the link waits for the next Status)");
            }
        }
        if let Some((i, t)) = self.cell_trouble {
            sep(&mut r);
            let p = self.scales.get(i).map(|s| s.port().display().to_string()).unwrap_or_default();
            let secs = LOAD_CELL_TIMEOUT_NS / 1_000_000_000;
            let _ = write!(r, "load cell {i} ({p}): no reading for {secs} s: ");
            match t {
                CellTrouble::PortFailed => {
                    r.push_str("its port failed (unplugged or closed); reopening it every 500 ms");
                }
                CellTrouble::Unparsed(n) => {
                    let _ = write!(r, "it sends lines that are no readings ({n} in {secs} s");
                    if let Some((line, why)) = self.scales.get(i).and_then(|s| s.last_unparsed()) {
                        let _ = write!(r, ", the last \"{line}\": {why}");
                    }
                    let _ = write!(r, "); expected {}", crate::openscale::EXPECTED_FORMAT);
                }
                CellTrouble::NoLineEnd(n) => {
                    let _ = write!(
                        r,
                        "it sends bytes ({n} in {secs} s) but no line ends within {} bytes (a wrong \
                         --load-cell-baud, or no OpenScale?); expected {}",
                        crate::openscale::MAX_LINE,
                        crate::openscale::EXPECTED_FORMAT
                    );
                }
                CellTrouble::Silent => {
                    r.push_str("the board is silent, not a byte (unpowered, wrong port, or its menu is open)")
                }
            }
        }
        r
    }

    /// The reasons ([`Self::reasons`]) and the counters as text (for the one stderr line of a
    /// fault, and at exit).
    pub fn diagnosis(&self) -> String {
        let c = self.counts;
        let reasons = self.reasons();
        let mismatch = match self.last_mismatch {
            Some((axis, planned, read, tick)) => {
                format!("last: axis {axis} planned {planned}, read back {read} steps at MCU tick {tick}")
            }
            None => "last: none".to_string(),
        };
        let rejection = match self.last_rejection {
            Some((c, Response::Rejected { reason, .. })) => {
                format!("{} ({})", command_words(&c), reject_reason_name(reason))
            }
            _ => "none".to_string(),
        };
        format!(
            "{reasons}{}answers {}, lost {}, MCU resets {}, link down {}, position mismatches {} ({mismatch}), \
             last rejection {rejection}, protocol errors {}, cycles of motion without a ready MCU {}, late starts {} (longest {} ticks), longest I/O thread stall {} ms",
            if reasons.is_empty() { "" } else { "; counters: " },
            c[0],
            c[1],
            c[2],
            c[3],
            c[4],
            self.protocol_errors,
            self.no_mcu_motion,
            self.late_starts,
            self.max_start_delay_ticks,
            self.io.longest_gap_ns() / 1_000_000
        )
    }

    /// The last loss of the MCU's state (reset or link down) and the position taken for it.
    pub fn position_loss(&self) -> Option<PositionLoss> {
        self.loss
    }

    /// The position the plan was rebased on since the last call (after a reconnection, a
    /// disable, an e-stop or a reset, from the MCU's read-back counters): the controller must
    /// hold there, not at what it commanded before.
    pub fn take_rebase(&mut self) -> Option<[i64; 2]> {
        self.rebased.take()
    }

    /// The MCU's state is lost (`cause`) at host time `now_ns`: the executed position from the
    /// model, over the window from the last tick the MCU is known to have reached.
    fn lose_position(&mut self, cause: LossCause, now_ns: u64) {
        if !self.connected || self.sync != Sync::Ready {
            // Down again before the last loss was applied: that one still stands.
            return;
        }
        let planned = self.planned();
        let mut l = PositionLoss {
            cause,
            estimate: planned,
            bound: [0; 2],
            planned,
            window_ticks: (0, 0),
            counters_kept: false,
        };
        if let Some(now) = self.ticks_at(now_ns) {
            let (t0, answered) = self.alive.unwrap_or((0, [0; 2]));
            let t1 = match cause {
                LossCause::McuReset => now.max(t0),
                LossCause::LinkDown => u64::MAX,
            };
            l.window_ticks = (t0, t1);
            for (i, p) in self.plan.iter().enumerate() {
                let (lo, hi) = p.range_between(t0, t1, answered[i]);
                l.estimate[i] = lo + (hi - lo) / 2;
                l.bound[i] = hi - l.estimate[i];
            }
        }
        self.loss = Some(l);
    }

    /// This HAL was restarted by the supervisor (`--restarted`): the first session takes the
    /// MCU's own counters if it kept them ([`RestartPosition`]). Call before the first poll.
    pub fn set_restarted(&mut self) {
        if self.loss.is_none() && self.restart_position.is_none() {
            self.restarted = true;
        }
    }

    /// After [`Self::set_restarted`]: where the crane is taken to be, once the MCU has answered.
    pub fn restart_position(&self) -> Option<RestartPosition> {
        self.restart_position
    }

    /// The session's counters `c`, read with both axes idle (`position_set`: the MCU kept
    /// counters a host set): decides the position (module doc) and sets the MCU's counters to it.
    fn take_counts(&mut self, c: [i32; 2], position_set: bool) {
        let planned = self.planned();
        let counts = c.map(|x| x as i64);
        let pos = match &mut self.loss {
            None if std::mem::take(&mut self.restarted) => {
                let (pos, r) = if position_set {
                    (counts, RestartPosition::McuCounts { counts, assumed: planned })
                } else {
                    (planned, RestartPosition::McuReset { assumed: planned })
                };
                self.restart_position = Some(r);
                pos
            }
            // The first connection: the crane is where the process was told.
            None => planned,
            Some(l) => {
                let kept = l.cause == LossCause::LinkDown
                    && position_set
                    && (0..2).all(|i| {
                        (self.mcu_zero[i] + counts[i] - l.estimate[i]).abs() <= l.bound[i] + POSITION_TOLERANCE_STEPS
                    });
                if kept {
                    let pos = [0, 1].map(|i| self.mcu_zero[i] + counts[i]);
                    l.counters_kept = true;
                    l.estimate = pos;
                    l.bound = [0; 2];
                    pos
                } else {
                    l.estimate
                }
            }
        };
        let fits = pos.iter().all(|&p| i32::try_from(p).is_ok());
        if pos == counts {
            self.finish_sync(pos, [0; 2]);
        } else if fits && self.io.send(Command::SetPosition { steps: pos.map(|p| p as i32) }).is_ok() {
            self.sync = Sync::AwaitSet { pos, counts: c };
        } else {
            // The counters stay as they are, offset (a later restart cannot take them).
            self.finish_sync(pos, [0, 1].map(|i| pos[i] - counts[i]));
        }
    }

    /// The session runs from `pos` (absolute steps), the MCU's counters offset by `zero`.
    fn finish_sync(&mut self, pos: [i64; 2], zero: [i64; 2]) {
        self.mcu_zero = zero;
        for (p, pos) in self.plan.iter_mut().zip(pos) {
            *p = AxisPlan::new(pos);
        }
        self.rebased = Some(pos);
        self.resync_pending = 0;
        self.sync = Sync::Ready;
    }

    /// Sends `Disable` and waits up to `timeout` for its answer (for the way out of the process,
    /// off the control loop: it blocks): the coils are switched off on purpose, and the MCU is
    /// not left to trip its watchdog. Returns whether the MCU confirmed.
    pub fn disable_and_wait(&mut self, timeout: std::time::Duration) -> bool {
        if !self.connected || self.io.send(Command::Disable).is_err() {
            return false;
        }
        self.enabled_sent = Some(false);
        let end = std::time::Instant::now() + timeout;
        loop {
            let left = end.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() {
                return false;
            }
            match self.io.event_timeout(left) {
                Some(McuEvent::Answer { command: Command::Disable, response }) => {
                    return matches!(response, Response::Done { .. })
                }
                Some(McuEvent::Lost(Command::Disable)) => return false,
                Some(ev) => self.on_event(ev, crate::timing::monotonic_ns()),
                None => return false,
            }
        }
    }

    /// Whether the MCU is connected and the clock fit is usable.
    pub fn ready(&self) -> bool {
        self.connected && self.clock.is_some()
    }

    fn ticks_at(&self, host_ns: u64) -> Option<u64> {
        Some(ticks_of(&self.clock?, host_ns))
    }

    /// Faults raised since the last call (fault bits of `cbrc_shm_schema::fault`).
    pub fn take_faults(&mut self) -> u64 {
        std::mem::take(&mut self.pending_faults)
    }

    /// Drains the I/O threads' events (call once a cycle).
    pub fn poll(&mut self, now_ns: u64) {
        if let Some(e) = self.io.try_clock_estimate() {
            self.clock = Some(e);
        }
        while let Some(ev) = self.io.try_event() {
            self.on_event(ev, now_ns);
        }
        self.readings.clear();
        for (i, s) in self.scales.iter().enumerate() {
            while let Some(r) = s.try_reading() {
                self.last_reading_ns[i] = now_ns;
                self.cell_counts_at[i] = (s.bytes(), s.unparsed());
                if self.readings.len() < self.readings.capacity() {
                    self.readings.push((i, r));
                }
            }
            if now_ns.saturating_sub(self.last_reading_ns[i].max(self.started_ns)) > LOAD_CELL_TIMEOUT_NS {
                self.pending_faults |= fault::LOAD_CELL_LINK;
                self.last_reading_ns[i] = now_ns;
                // Since the last reading or check: bytes that come are not silence.
                let (bytes0, unparsed0) = self.cell_counts_at[i];
                let (bytes, unparsed) = (s.bytes(), s.unparsed());
                self.cell_counts_at[i] = (bytes, unparsed);
                self.cell_trouble = Some((
                    i,
                    if !s.port_open() {
                        CellTrouble::PortFailed
                    } else if unparsed > unparsed0 {
                        CellTrouble::Unparsed(unparsed - unparsed0)
                    } else if bytes > bytes0 {
                        CellTrouble::NoLineEnd(bytes - bytes0)
                    } else {
                        CellTrouble::Silent
                    },
                ));
            }
        }
        if let Some(t) = self.ticks_at(now_ns) {
            for p in &mut self.plan {
                p.forget_before(t.saturating_sub(4_000_000));
            }
        }
    }

    /// One event of the I/O thread (allocation-free).
    fn on_event(&mut self, ev: McuEvent, now_ns: u64) {
        match ev {
            McuEvent::Connected(_) => {
                // A new session: the MCU's counters are taken once its axes are idle
                // ([`Self::take_counts`]); no step clock yet, no motion until then.
                self.connected = true;
                self.enabled_sent = None;
                self.sync = Sync::AwaitIdle { since_ticks: None, stopped: false };
                self.resync_pending = 1;
                self.last_down = None;
                self.prev_late = None;
                self.alive = None;
                for p in self.plan.iter_mut() {
                    *p = AxisPlan::new(p.planned);
                }
            }
            McuEvent::McuReset => {
                self.counts[2] += 1;
                self.lose_position(LossCause::McuReset, now_ns);
                self.connected = false;
                self.clock = None;
                self.pending_faults |= fault::MCU_LINK;
            }
            McuEvent::Down(d) => {
                self.counts[3] += 1;
                self.last_down = Some((d, self.connected));
                self.lose_position(LossCause::LinkDown, now_ns);
                self.connected = false;
                self.clock = None;
                self.pending_faults |= fault::MCU_LINK;
            }
            McuEvent::Lost(command) => {
                if let Command::QueueStep(q) = command {
                    self.queue_answered[q.axis as usize % 2] += 1;
                }
                if command == Command::Reset {
                    self.status_blind = false;
                }
                self.counts[1] += 1;
                self.pending_faults |= fault::MCU_LINK;
            }
            McuEvent::Answer { command, response } => {
                self.counts[0] += 1;
                if let Command::QueueStep(q) = command {
                    let a = q.axis as usize % 2;
                    let id = self.queue_answered[a];
                    self.queue_answered[a] += 1;
                    if let Response::Queued { axis, free_slots, .. } = response {
                        if !crate::mcu_io::queued_answer_is_consistent(q.axis, axis, free_slots) {
                            self.protocol_errors += 1;
                            self.last_protocol_error = Some((command, response));
                        }
                        if axis != q.axis {
                            // Which axis holds the segment is unknown: the schedule's model of
                            // both is broken (its start delay is not applied either).
                            self.pending_faults |= fault::MCU_LINK;
                        }
                    }
                    if let Response::Queued { start_delay_ticks, axis, .. } = response {
                        let d = if axis == q.axis { start_delay_ticks as u64 } else { 0 };
                        if d > 0 {
                            self.mcu_late_starts += 1;
                        }
                        if d > 0 && self.plan[a].delay_from(id, d) {
                            self.late_starts += 1;
                            self.max_start_delay_ticks = self.max_start_delay_ticks.max(d);
                        }
                    }
                }
                if let (Command::SetPosition { .. }, Sync::AwaitSet { pos, counts }) = (command, self.sync) {
                    let zero = match response {
                        Response::Done { .. } => [0; 2],
                        // Refused (faulted below): the counters stay, offset.
                        _ => [0, 1].map(|i| pos[i] - counts[i] as i64),
                    };
                    self.finish_sync(pos, zero);
                }
                if command == Command::Reset {
                    // Executed: the statuses from here on show what the reset left.
                    self.status_blind = false;
                    self.prev_late = None;
                    self.mcu_faults = 0;
                }
                if matches!(response, Response::Rejected { .. }) {
                    self.last_rejection = Some((command, response));
                    self.pending_faults |= fault::MCU_LINK;
                }
            }
            McuEvent::Position { steps, mcu_ticks } => {
                self.alive = Some((mcu_ticks, self.queue_answered));
                match self.sync {
                    Sync::Ready => {}
                    Sync::AwaitCounts { position_set } => return self.take_counts(steps, position_set),
                    Sync::AwaitIdle { .. } | Sync::AwaitSet { .. } => return,
                }
                if self.resync_pending > 0 {
                    self.resync_pending -= 1;
                    if self.resync_pending == 0 {
                        // Rebase: the executed steps are what the MCU says; new segments start
                        // from a new step clock.
                        let pos = [0, 1].map(|i| self.mcu_zero[i] + steps[i] as i64);
                        for (p, pos) in self.plan.iter_mut().zip(pos) {
                            *p = AxisPlan::new(pos);
                        }
                        self.rebased = Some(pos);
                    }
                    return;
                }
                for (i, p) in self.plan.iter().enumerate() {
                    // Answers come in the MCU's order: the segments answered so far are
                    // those it had taken when it read the position.
                    let want = p.position_at(mcu_ticks, self.queue_answered[i]);
                    if (want - (self.mcu_zero[i] + steps[i] as i64)).abs() > POSITION_TOLERANCE_STEPS {
                        self.counts[4] += 1;
                        self.last_mismatch = Some((i, want - self.mcu_zero[i], steps[i], mcu_ticks));
                        self.pending_faults |= fault::MCU_LINK;
                    }
                }
            }
            McuEvent::Status { status, mcu_ticks } => {
                self.alive = Some((mcu_ticks, self.queue_answered));
                if let Sync::AwaitIdle { since_ticks, stopped } = &mut self.sync {
                    use cbrc_mcu_proto::msg::flags;
                    if status.flags & (flags::AXIS0_MOVING | flags::AXIS1_MOVING) == 0 {
                        self.sync = Sync::AwaitCounts { position_set: status.flags & flags::POSITION_SET != 0 };
                    } else if !*stopped
                        && mcu_ticks.saturating_sub(*since_ticks.get_or_insert(mcu_ticks)) > IDLE_WAIT_TICKS
                    {
                        // Longer than any queue this HAL leaves: not ours to wait for.
                        if self.io.send(Command::Disable).is_ok() {
                            *stopped = true;
                            self.enabled_sent = Some(false);
                        }
                    }
                }
                if self.status_blind {
                    return;
                }
                let f = status.faults;
                let mut bad = f & (mcu_faults::WATCHDOG | mcu_faults::RX_OVERFLOW | mcu_faults::OVERRUN);
                if !self.estop_sent {
                    bad |= f & mcu_faults::ESTOP;
                }
                // STEP_LATE latches at a late start too, which the schedule follows (the
                // `Queued` answer said by how much), and at a step a little over 100 µs late
                // (the real firmware has a few when both axes step at once): only late steps
                // beyond the late starts, more than STEP_LATE_FAULT_STEPS within a second, fault.
                if let Some((prev, starts)) = self.prev_late {
                    let counted = status.late_steps.wrapping_sub(prev) as u64;
                    let explained = self.mcu_late_starts - starts;
                    if counted > explained {
                        self.late_steps += counted - explained;
                        if mcu_ticks.saturating_sub(self.late_window.0) > cbrc_mcu_proto::CLOCK_HZ as u64 {
                            self.late_window = (mcu_ticks, 0);
                        }
                        self.late_window.1 += counted - explained;
                        if self.late_window.1 > STEP_LATE_FAULT_STEPS {
                            bad |= mcu_faults::STEP_LATE;
                        }
                    }
                }
                self.prev_late = Some((status.late_steps, self.mcu_late_starts));
                if bad != 0 {
                    self.mcu_faults |= bad;
                    self.pending_faults |= fault::MCU_LINK;
                }
            }
        }
    }

    /// Keeps the MCU's coils as the lifecycle wants them.
    pub fn set_enabled(&mut self, on: bool) {
        if self.connected && self.enabled_sent != Some(on) {
            let c = if on { Command::Enable } else { Command::Disable };
            if self.io.send(c).is_ok() {
                if !on {
                    self.resync_pending = 2;
                }
                self.enabled_sent = Some(on);
            }
        }
    }

    /// After the operator's reset: clears the MCU's latched faults and queues; the coils are
    /// enabled again by [`Self::set_enabled`].
    pub fn reset_mcu(&mut self) {
        if self.io.send(Command::Reset).is_ok() {
            self.status_blind = true;
        }
        self.enabled_sent = None;
        self.estop_sent = false;
        self.resync_pending = self.resync_pending.max(2);
        self.cell_trouble = None;
        self.last_rejection = None;
    }

    /// Stops the motors at once (the MCU clears its queues).
    pub fn estop(&mut self) {
        if !self.estop_sent {
            let _ = self.io.send(Command::EStop);
            self.estop_sent = true;
            self.resync_pending = 2;
            self.enabled_sent = Some(false);
        }
    }

    /// The time the control loop should evaluate its targets for (`now + lead`).
    pub fn schedule_time(now_ns: u64) -> u64 {
        now_ns + LEAD_NS
    }

    /// Queues steps towards `targets` (absolute steps at `sched_ns = now + lead`): every cycle's
    /// targets are kept, and once a window the steps between them are queued at the times the
    /// cycles give them ([`timed_segments`]).
    pub fn schedule(&mut self, sched_ns: u64, targets: [i64; 2]) {
        if !self.ready() || self.enabled_sent != Some(true) || self.resync_pending > 0 {
            self.next_window_ns = 0;
            // Motion asked of an MCU that cannot take it is a fault, not a silent no-op.
            if targets != self.planned() {
                self.pending_faults |= fault::MCU_LINK;
                self.no_mcu_motion += 1;
            }
            return;
        }
        if self.next_window_ns == 0 {
            self.window_start_ns = sched_ns;
            self.next_window_ns = sched_ns + WINDOW_NS;
            self.n_cycles = 0;
            return;
        }
        // This cycle's targets (a window with more cycles than kept merges its last ones).
        if sched_ns > self.cycles[..self.n_cycles].last().map_or(self.window_start_ns, |c| c.0) {
            let i = self.n_cycles.min(MAX_WINDOW_CYCLES - 1);
            self.cycles[i] = (sched_ns, targets);
            self.n_cycles = i + 1;
        }
        if sched_ns < self.next_window_ns {
            return;
        }
        let (w0, w1) = (self.window_start_ns, sched_ns);
        self.window_start_ns = sched_ns;
        self.next_window_ns = sched_ns + WINDOW_NS;
        let n_cycles = std::mem::take(&mut self.n_cycles);
        let Some(t0) = self.ticks_at(w0) else { return };
        // Segments the MCU may still hold (running or queued) by the time these arrive: the
        // ones not ended a lead and a window before this window's end, counted generously.
        let held_from = self.ticks_at(w1.saturating_sub(LEAD_NS + WINDOW_NS)).unwrap_or(0);
        let mut ticks = [(0u64, 0i64); MAX_WINDOW_CYCLES];
        for (axis, p) in self.plan.iter_mut().enumerate() {
            let want = targets[axis] - p.planned;
            if want == 0 {
                continue;
            }
            for (k, &(ns, tg)) in self.cycles[..n_cycles].iter().enumerate() {
                ticks[k] = (self.clock.map_or(0, |e| ticks_of(&e, ns)), tg[axis]);
            }
            let held = (0..p.len).rev().take_while(|&i| p.ring[(p.head + i) % RING].end_tick() >= held_from).count();
            let two = held + 2 < QUEUE_CAPACITY as usize;
            let w = timed_segments(axis as u8, p.last_step_tick, t0, p.planned, &ticks[..n_cycles], two);
            if w.segments == 2 {
                self.two_segment_windows += 1;
            } else if w.even {
                self.even_windows += 1;
            }
            let dir = want.signum();
            // After a new step clock the segments count from it (also for an axis whose last
            // step is too long ago for an interval).
            let mut t = match w.commands[0] {
                Some(Command::SetStepClock { .. }) => w.step_clock,
                _ => p.last_step_tick.unwrap_or(w.step_clock),
            };
            for c in w.commands.into_iter().flatten() {
                if self.io.send(c).is_err() {
                    self.pending_faults |= fault::MCU_LINK;
                    continue;
                }
                if let Command::QueueStep(s) = c {
                    let first = t + s.interval_ticks as u64;
                    let id = self.queue_sent[axis];
                    self.queue_sent[axis] += 1;
                    let seg = Seg {
                        first_tick: first,
                        interval: s.interval_ticks as u64,
                        add: s.add_ticks as i64,
                        count: s.count as u64,
                        dir,
                        id,
                    };
                    p.push(seg);
                    t = seg.end_tick();
                }
            }
            p.last_step_tick = Some(t);
            p.planned += dir * w.steps as i64;
        }
    }

    /// The executed step position at `now_ns` (from the schedule; checked against the MCU).
    pub fn steps(&self, now_ns: u64) -> [i64; 2] {
        match self.ticks_at(now_ns) {
            Some(t) => [self.plan[0].position_at(t, u64::MAX), self.plan[1].position_at(t, u64::MAX)],
            None => [self.plan[0].base_pos, self.plan[1].base_pos],
        }
    }

    /// The position the schedule has reached (what the MCU will be at once its queue ran).
    pub fn planned(&self) -> [i64; 2] {
        [self.plan[0].planned, self.plan[1].planned]
    }

    /// This cycle's load-cell readings as `hal/tension` messages.
    pub fn tension_msgs(&self, now_ns: u64, mut seq: u64, mut out: impl FnMut(HalTension)) -> u64 {
        for &(cell, r) in &self.readings {
            seq += 1;
            out(HalTension {
                t_ns: now_ns,
                seq,
                sample_t_ns: now_ns,
                cell_index: cell as u64,
                cable_code: self.cable_codes.get(cell).copied().unwrap_or(0),
                tension_n: r.tension_n,
                raw: r.raw.map_or(r.weight, |x| x as f64),
            });
        }
        seq
    }
}

/// MCU ticks at host time `host_ns` through the clock fit.
fn ticks_of(e: &ClockEstimate, host_ns: u64) -> u64 {
    let v = e.ticks_at_ref + e.ticks_per_ns * (host_ns as f64 - e.host_ref_ns as f64);
    v.max(0.0) as u64
}

/// The most control cycles one window keeps (10 ms at the HAL's highest rate, 5 kHz, is 50).
pub const MAX_WINDOW_CYCLES: usize = 64;
/// The most steps of one window that [`timed_segments`] times one by one (10 ms at the MCU's
/// 10 kHz is 100); a window with more gets evenly spaced steps.
pub const MAX_TIMED_STEPS: usize = 128;
/// A window's steps are fitted by one segment when none of them lies outside its control
/// cycle's period by more than this (ticks: 50 µs), else by two when the MCU's queue has room.
pub const FIT_TOLERANCE_TICKS: u64 = 100;
/// A window whose steps cannot all come at their times with the minimum interval after the
/// previous step (behind after a late start) by more than this (ticks) is caught up with evenly
/// spaced steps ([`window_segments`]).
pub const BEHIND_TICKS: u64 = 1000;

/// One window's commands for one axis (see [`timed_segments`] and [`window_segments`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// In order; `SetStepClock` first when there is one.
    pub commands: [Option<Command>; 3],
    /// The step clock set (ticks), if `commands` sets one.
    pub step_clock: u64,
    /// Steps scheduled (at most one per minimum interval; the rest waits for the next window).
    pub steps: u64,
    /// `QueueStep`s in `commands`.
    pub segments: u8,
    /// Evenly spaced steps ([`window_segments`]), not fitted to their times.
    pub even: bool,
}

/// When one step of a window is due: its control cycle's period `(lo, hi]` (the step lies
/// between the cycle before the target changed and the one at which it had: what the cycles
/// know of it) and the sim backend's time for it, `mid` (the cycle's steps evenly spaced over
/// its period). Ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct StepTime {
    lo: u64,
    mid: u64,
    hi: u64,
}

/// A segment fitted to step times: its `interval_ticks` and `add_ticks`, how far its worst step
/// lies outside its cycle's period (`outside`) and off its sim time (`off`), ticks.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Fit {
    interval: u64,
    add: i64,
    outside: u64,
    off: u64,
}

impl Fit {
    /// What the fits minimize: steps outside their cycles first, then off their sim times.
    fn cost(&self) -> u64 {
        4 * self.outside + self.off
    }
}

/// The segment after a step at `last` whose steps best match `times` (increasing, after
/// `last`): its last step at that step's sim time (so the next window starts from where the
/// plan is), the rest as close to their cycles' periods, then to their sim times, as a
/// segment's intervals, linear in the step number, allow ([`Fit::cost`]). None when no valid
/// segment (every interval at least [`MIN_INTERVAL_TICKS`], `add` an i16) ends there.
fn fit(last: u64, times: &[StepTime]) -> Option<Fit> {
    let min = MIN_INTERVAL_TICKS as i64;
    let n = times.len() as i64;
    let total = times.last()?.mid as i64 - last as i64;
    if total < min * n {
        return None;
    }
    if n == 1 {
        return (total <= i32::MAX as i64).then_some(Fit { interval: total as u64, add: 0, outside: 0, off: 0 });
    }
    let pairs = n * (n - 1) / 2;
    // Step k (1-based) at last + k·interval + add·k(k−1)/2, the n-th at its time.
    let eval = |add: i64| -> Option<Fit> {
        let interval = (total - add * pairs + n / 2).div_euclid(n);
        if interval < min || interval > i32::MAX as i64 || interval + (n - 1) * add < min {
            return None;
        }
        let (mut outside, mut off) = (0u64, 0u64);
        for (k, st) in times.iter().enumerate() {
            let k = k as i64 + 1;
            let at = last as i64 + k * interval + add * k * (k - 1) / 2;
            off = off.max(at.abs_diff(st.mid as i64));
            outside = outside.max((st.lo as i64 - at).max(at - st.hi as i64).max(0) as u64);
        }
        Some(Fit { interval: interval as u64, add, outside, off })
    };
    // The valid adds: interval ≥ min and the last interval ≥ min (a margin for the rounding).
    let bound = (total - min * n - n).max(0) * 2 / (n * (n - 1));
    let (mut lo, mut hi) = ((-bound).max(i16::MIN as i64), bound.min(i16::MAX as i64));
    // The cost is convex in `add` (maxima of |linear| terms, up to the rounding): ternary
    // search, then the neighbours.
    let cost = |add: i64| eval(add).map_or(u64::MAX, |f| f.cost());
    while hi - lo > 4 {
        let m1 = lo + (hi - lo) / 3;
        let m2 = hi - (hi - lo) / 3;
        if cost(m1) <= cost(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    (lo..=hi).filter_map(eval).min_by_key(Fit::cost)
}

/// The segments of `axis` for the window from tick `t0` that move it from `start` through the
/// control cycles' targets `cycles` (their MCU ticks, increasing, the last one the window's
/// end, and each target, absolute steps), after its previous step at `last` (None: no step
/// yet; set the step clock).
///
/// Each step is due within the control cycle at which its target changed (the sim backend
/// executes it there, a cycle's steps evenly spaced over its period), so a window's speed
/// changes with each cycle's, not once a window: evenly spaced windows ([`window_segments`])
/// changed the drums' speed in jumps every 10 ms, their steps up to 4.5 ms off the sim
/// backend's, and rang the cables up to 1.3 N lower. One segment (`interval`, `add`: intervals
/// linear in the step number) fits them ([`fit`]), its last step at its sim time; when a step
/// of it would lie more than [`FIT_TOLERANCE_TICKS`] outside its cycle and `two_allowed` (the
/// MCU's queue has room), two segments do (typically a first step after a long interval, then
/// the rest). Windows it cannot time — an axis that turns within the window, more than
/// [`MAX_TIMED_STEPS`] steps, a schedule behind its times by more than [`BEHIND_TICKS`] (a
/// late start being caught up), or steps no valid segment can end on — get
/// [`window_segments`]'s evenly spaced steps.
pub fn timed_segments(
    axis: u8,
    last: Option<u64>,
    t0: u64,
    start: i64,
    cycles: &[(u64, i64)],
    two_allowed: bool,
) -> Window {
    let Some(&(t1, end)) = cycles.last() else {
        return Window { commands: [None; 3], step_clock: 0, steps: 0, segments: 0, even: false };
    };
    let want = end - start;
    let even = || window_segments(axis, last, t0, t1, want);
    let dir = want.signum();
    let n = want.unsigned_abs() as usize;
    let min = MIN_INTERVAL_TICKS as u64;
    if n == 0 || n > MAX_TIMED_STEPS || n as u64 > t1.saturating_sub(t0) / min {
        return even();
    }
    // The cycles' step times.
    let mut times = [StepTime::default(); MAX_TIMED_STEPS];
    let mut k = 0;
    let (mut from_t, mut from_p) = (t0, start);
    for &(t, p) in cycles {
        let d = p - from_p;
        if d * dir < 0 || t < from_t {
            return even();
        }
        let d = d.unsigned_abs();
        for i in 0..d {
            times[k] = StepTime { lo: from_t, mid: from_t + (2 * i + 1) * (t - from_t) / (2 * d), hi: t };
            k += 1;
        }
        (from_t, from_p) = (t, p);
    }
    let times = &mut times[..n];
    let mut commands = [None; 3];
    let mut c = 0;
    let (base, step_clock) = match last {
        Some(l) if times[0].mid.saturating_sub(l) < (1 << 30) => (l, 0),
        _ => {
            let iv = if n > 1 { (times[1].mid - times[0].mid).max(min) } else { 2000 };
            let clock = times[0].mid.saturating_sub(iv);
            commands[0] = Some(Command::SetStepClock { axis, clock_ticks: clock as u32 });
            c = 1;
            (clock, clock)
        }
    };
    // Behind the times (a late start): caught up without a burst.
    let mut prev = base;
    for t in times.iter_mut() {
        if t.mid < prev + min {
            if prev + min - t.mid > BEHIND_TICKS {
                return even();
            }
            t.mid = prev + min;
        }
        prev = t.mid;
    }
    let one = fit(base, times);
    let mut best: Option<(Fit, Option<(usize, Fit)>)> = one.map(|f| (f, None));
    if two_allowed && n > 1 && one.is_none_or(|f| f.outside > FIT_TOLERANCE_TICKS) {
        // Split after step s: the first steps, then the rest from the first part's last step
        // (on its time). The candidates: either end, and around the single fit's worst step.
        let worst = one.map_or(1, |f| {
            (0..n)
                .max_by_key(|&k| {
                    let k1 = k as i64 + 1;
                    let at = base as i64 + k1 * f.interval as i64 + f.add * k1 * (k1 - 1) / 2;
                    (times[k].lo as i64 - at).max(at - times[k].hi as i64)
                })
                .unwrap_or(0)
        });
        let total = |f: &Fit, two: &Option<(usize, Fit)>| two.map_or(f.cost(), |(_, g)| f.cost().max(g.cost()));
        for s in [1, 2, worst, worst + 1, n.saturating_sub(2), n - 1] {
            if s == 0 || s >= n {
                continue;
            }
            if let (Some(a), Some(b)) = (fit(base, &times[..s]), fit(times[s - 1].mid, &times[s..])) {
                let two = Some((s, b));
                if best.is_none_or(|(f, t)| total(&a, &two) < total(&f, &t)) {
                    best = Some((a, two));
                }
            }
        }
    }
    let Some((a, two)) = best else { return even() };
    let first_count = two.map_or(n, |(s, _)| s);
    commands[c] = Some(ramp(axis, dir, a.interval, first_count as u64, a.add));
    if let Some((s, b)) = two {
        commands[c + 1] = Some(ramp(axis, dir, b.interval, (n - s) as u64, b.add));
    }
    Window { commands, step_clock, steps: n as u64, segments: 1 + two.is_some() as u8, even: false }
}

/// The segments of `axis` for the window `[t0, t1]` (MCU ticks) that move it by `want`
/// steps, after its previous step at `last` (None: no step yet; set the step clock), evenly
/// spaced, half an interval from its ends (the fallback of [`timed_segments`]).
///
/// - Moving on (the previous step about one interval before the first nominal one): one
///   segment of evenly spaced steps from the previous step to the nominal last one (each step
///   within half an interval change of its nominal time). Behind the nominal times (after a
///   late start) its interval is at least [`CATCH_UP_INTERVAL`] of the nominal one (half for a
///   single step): the delay is made up over the following windows, not in a burst.
/// - Starting from rest (the previous step long before): the first step at its nominal time,
///   then the others evenly spaced.
/// - No previous step, or one more than 2³⁰ ticks ago: the step clock one interval before the
///   first nominal step, then one segment.
///
/// Every interval is at least [`MIN_INTERVAL_TICKS`].
pub fn window_segments(axis: u8, last: Option<u64>, t0: u64, t1: u64, want: i64) -> Window {
    let min = MIN_INTERVAL_TICKS as u64;
    let span = t1.saturating_sub(t0).max(1);
    let n = want.unsigned_abs().min(span / min).max(1);
    let dir = want.signum();
    let even = (span / n).max(min);
    let first_tick = t0 + even / 2;
    let last_nominal = first_tick + even * (n - 1);
    let commands = match last {
        Some(last) if first_tick.saturating_sub(last) < (1 << 30) => {
            let ideal = (last_nominal as i64 - last as i64 + n as i64 / 2).div_euclid(n as i64);
            if n > 1 && (ideal - even as i64) * (n as i64 - 1) > even as i64 / 2 {
                // From rest: the first step on time, then the rest.
                [Some(seg(axis, dir, first_tick - last, 1)), Some(seg(axis, dir, even, n - 1)), None]
            } else {
                let floor = if n > 1 { even * CATCH_UP_INTERVAL.0 / CATCH_UP_INTERVAL.1 } else { even / 2 };
                let iv = (ideal.max(0) as u64).max(floor).max(min);
                [Some(seg(axis, dir, iv, n)), None, None]
            }
        }
        _ => {
            let clock = first_tick - even;
            return Window {
                commands: [
                    Some(Command::SetStepClock { axis, clock_ticks: clock as u32 }),
                    Some(seg(axis, dir, even, n)),
                    None,
                ],
                step_clock: clock,
                steps: n,
                segments: 1,
                even: true,
            };
        }
    };
    let segments = commands.iter().flatten().count() as u8;
    Window { commands, step_clock: 0, steps: n, segments, even: true }
}

fn ramp(axis: u8, dir: i64, interval: u64, count: u64, add: i64) -> Command {
    Command::QueueStep(Segment {
        axis,
        dir_positive: dir > 0,
        interval_ticks: interval.min(i32::MAX as u64) as u32,
        count: count.min(u16::MAX as u64) as u16,
        add_ticks: add.clamp(i16::MIN as i64, i16::MAX as i64) as i16,
    })
}

fn seg(axis: u8, dir: i64, interval: u64, count: u64) -> Command {
    Command::QueueStep(Segment {
        axis,
        dir_positive: dir > 0,
        interval_ticks: interval.min(i32::MAX as u64) as u32,
        count: count.min(u16::MAX as u64) as u16,
        add_ticks: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_mcu_proto::msg::flags;
    use cbrc_mcu_proto::msg::IdentifyInfo;
    use std::time::Duration;

    fn segs(w: &Window) -> Vec<Segment> {
        w.commands
            .iter()
            .flatten()
            .filter_map(|c| match c {
                Command::QueueStep(s) => Some(*s),
                _ => None,
            })
            .collect()
    }

    /// The step times of a window's segments after the previous step at `last`.
    fn times(last: u64, w: &Window) -> Vec<u64> {
        let mut t = last;
        let mut v = Vec::new();
        for s in segs(w) {
            for _ in 0..s.count {
                t += s.interval_ticks as u64;
                v.push(t);
            }
        }
        v
    }

    #[test]
    fn a_moving_axis_gets_one_segment_per_window_near_the_nominal_times() {
        // 10 ms windows (20000 ticks); 10 steps after 8 (intervals 2000 after 2500).
        let (t0, t1) = (100_000u64, 120_000u64);
        let last = t0 - 1250;
        let w = window_segments(1, Some(last), t0, t1, -10);
        let s = segs(&w);
        assert_eq!(s.len(), 1, "{w:?}");
        assert_eq!((s[0].axis, s[0].dir_positive, s[0].count), (1, false, 10));
        for (k, t) in times(last, &w).into_iter().enumerate() {
            let nominal = t0 + 1000 + 2000 * k as u64;
            assert!(t.abs_diff(nominal) <= 1000, "step {k} at {t}, nominal {nominal}");
        }
        assert_eq!(w.steps, 10);
    }

    #[test]
    fn an_axis_at_rest_starts_on_time() {
        let (t0, t1) = (100_000u64, 120_000u64);
        let w = window_segments(0, Some(20_000), t0, t1, 4);
        assert_eq!(times(20_000, &w), vec![102_500, 107_500, 112_500, 117_500]);
        assert_eq!(segs(&w).len(), 2);
        // No step yet: the step clock one interval before the first step.
        let w = window_segments(0, None, t0, t1, 4);
        assert_eq!(w.commands[0], Some(Command::SetStepClock { axis: 0, clock_ticks: 97_500 }));
        assert_eq!(times(w.step_clock, &w), vec![102_500, 107_500, 112_500, 117_500]);
    }

    #[test]
    fn a_late_axis_catches_up_over_windows_without_a_burst() {
        // The previous step 30 ms late (a late start): every interval stays at least 7/8 of the
        // nominal 2000 ticks, and the delay shrinks window after window.
        let mut last = 100_000 + 60_000 - 1000;
        let mut delay = Vec::new();
        for k in 0..40u64 {
            let t0 = 100_000 + 20_000 * k;
            let w = window_segments(0, Some(last), t0, t0 + 20_000, 10);
            let s = segs(&w);
            assert_eq!(s.len(), 1);
            assert!(s[0].interval_ticks >= 1750, "{s:?}");
            last = *times(last, &w).last().unwrap();
            delay.push(last as i64 - (t0 + 19_000) as i64);
        }
        assert!(delay.windows(2).all(|d| d[1] <= d[0]), "{delay:?}");
        assert!(delay[0] > 50_000 && *delay.last().unwrap() <= 1000, "{delay:?}");
    }

    /// The step times of a window's commands, after the previous step at `last` (or its step clock).
    fn ramp_times(last: Option<u64>, w: &Window) -> Vec<u64> {
        let mut t = match w.commands[0] {
            Some(Command::SetStepClock { clock_ticks, .. }) => clock_ticks as u64,
            _ => last.unwrap(),
        };
        let mut v = Vec::new();
        for s in segs(w) {
            assert!(cbrc_mcu_proto::stepper::validate(&s).is_ok(), "{s:?}");
            for o in cbrc_mcu_proto::stepper::step_offsets(&s) {
                v.push(t + o);
            }
            t = *v.last().unwrap();
        }
        v
    }

    /// A drum accelerating from rest at `a` steps/s², sampled by 1 ms cycles (2000 ticks), the
    /// steps rounded as the controller does: the cycles of the window `[t0, t0 + 20000]`.
    fn accelerating(t0: u64, a: f64) -> Vec<(u64, i64)> {
        (1..=10u64)
            .map(|j| (t0 + 2000 * j, (0.5 * a * ((t0 + 2000 * j) as f64 * 5e-7).powi(2)).round() as i64))
            .collect()
    }

    #[test]
    fn timed_segments_put_every_step_in_its_cycle() {
        // Accelerating at 20000 steps/s²: windows from 1 to 19 steps; every step within its cycle.
        let mut last = None;
        let mut start = 0i64;
        let mut twos = 0;
        for k in 0..20u64 {
            let t0 = 20_000 * k;
            let cycles = accelerating(t0, 20_000.0);
            let w = timed_segments(0, last, t0, start, &cycles, true);
            let end = cycles.last().unwrap().1;
            if end == start {
                assert_eq!(w.steps, 0);
                continue;
            }
            assert!(!w.even, "window {k}: {w:?}");
            assert_eq!(w.steps as i64, end - start);
            twos += (w.segments == 2) as u32;
            let times = ramp_times(last, &w);
            let mut from = (t0, start);
            let mut i = 0;
            for &(t, p) in &cycles {
                for _ in from.1..p {
                    assert!(
                        times[i] + FIT_TOLERANCE_TICKS > from.0 && times[i] <= t + FIT_TOLERANCE_TICKS,
                        "window {k} step {i} at {} outside its cycle ({}, {t}]: {w:?}",
                        times[i],
                        from.0
                    );
                    i += 1;
                }
                from = (t, p);
            }
            last = times.last().copied();
            start = end;
        }
        assert!(twos <= 3, "{twos} windows needed two segments");
    }

    #[test]
    fn timed_segments_follow_the_speed_within_a_window_where_even_steps_do_not() {
        // Decelerating from 1200 to 400 steps/s within one window: the intervals grow.
        let t0 = 1_000_000u64;
        let v = |t: f64| 1200.0 * t - 40_000.0 * t * t; // steps after t0 (s)
        let cycles: Vec<(u64, i64)> = (1..=10u64).map(|j| (t0 + 2000 * j, v(j as f64 * 1e-3).round() as i64)).collect();
        let last = t0 - 800;
        let w = timed_segments(0, Some(last), t0, 0, &cycles, false);
        let s = segs(&w);
        assert_eq!((s.len(), w.steps), (1, 8), "{w:?}");
        assert!(s[0].add_ticks > 0, "{s:?}");
        let even = window_segments(0, Some(last), t0, t0 + 20_000, 8);
        assert_eq!(segs(&even)[0].add_ticks, 0);
        // The exact crossing times of the half steps, against each schedule.
        let exact: Vec<f64> = (0..8)
            .map(|k| {
                let x = k as f64 + 0.5;
                let t = (1200.0 - (1200.0f64 * 1200.0 - 4.0 * 40_000.0 * x).sqrt()) / 80_000.0;
                t0 as f64 + t * 2e6
            })
            .collect();
        let worst = |ts: &[u64]| ts.iter().zip(&exact).map(|(&a, &b)| (a as f64 - b).abs()).fold(0.0, f64::max);
        let (timed, evenly) = (worst(&ramp_times(Some(last), &w)), worst(&ramp_times(Some(last), &even)));
        assert!(timed < 1000.0 && evenly > 2.0 * timed, "timed {timed} ticks off, even {evenly}");
    }

    #[test]
    fn timed_segments_fall_back_to_even_steps() {
        let t0 = 100_000u64;
        // The axis turns within the window.
        let turn: Vec<(u64, i64)> =
            (1..=10u64).map(|j| (t0 + 2000 * j, [1, 2, 3, 2, 1, 0, -1, -2, -1, -1][j as usize - 1])).collect();
        let w = timed_segments(0, Some(t0 - 500), t0, 0, &turn, true);
        assert!(w.even && w.steps == 1, "{w:?}");
        // Behind its times (a late start 5 ms ago): caught up over windows as before.
        let cycles: Vec<(u64, i64)> = (1..=10u64).map(|j| (t0 + 2000 * j, j as i64)).collect();
        let w = timed_segments(0, Some(t0 + 10_000), t0, 0, &cycles, true);
        assert!(w.even, "{w:?}");
        assert_eq!(w, window_segments(0, Some(t0 + 10_000), t0, t0 + 20_000, 10));
        // No previous step: the step clock, then the steps at their times.
        let w = timed_segments(1, None, t0, 0, &cycles, true);
        assert!(matches!(w.commands[0], Some(Command::SetStepClock { axis: 1, .. })) && !w.even, "{w:?}");
        let times = ramp_times(None, &w);
        assert_eq!(times, (0..10).map(|k| t0 + 1000 + 2000 * k).collect::<Vec<_>>());
    }

    #[test]
    fn the_model_times_ramps_as_the_mcu() {
        let mut p = AxisPlan::new(0);
        let segs = [
            Segment { axis: 0, dir_positive: true, interval_ticks: 3000, count: 7, add_ticks: -211 },
            Segment { axis: 0, dir_positive: true, interval_ticks: 900, count: 12, add_ticks: 37 },
            Segment { axis: 0, dir_positive: true, interval_ticks: 5000, count: 1, add_ticks: 0 },
        ];
        let mut st = cbrc_mcu_proto::stepper::Steppers::default();
        st.set_step_clock(0, 10_000).unwrap();
        let mut t = 10_000;
        for (id, s) in segs.iter().enumerate() {
            st.push(*s, 0).unwrap();
            let first = t + s.interval_ticks as u64;
            let seg = Seg {
                first_tick: first,
                interval: s.interval_ticks as u64,
                add: s.add_ticks as i64,
                count: s.count as u64,
                dir: 1,
                id: id as u64,
            };
            p.push(seg);
            t = seg.end_tick();
        }
        let mut executed = Vec::new();
        st.advance_to(1 << 40, |_, t, _| executed.push(t));
        assert_eq!(*executed.last().unwrap(), t);
        for probe in (9_000..t + 2000).step_by(97) {
            let mcu = executed.iter().filter(|&&e| e <= probe).count() as i64;
            assert_eq!(p.position_at(probe, u64::MAX), mcu, "tick {probe}");
        }
    }

    #[test]
    fn every_interval_respects_the_minimum() {
        for want in [1i64, 2, 99, 100, 101, 1000, -1000] {
            for last in [None, Some(0u64), Some(99_000), Some(100_000), Some(130_000)] {
                let w = window_segments(0, last, 100_000, 120_000, want);
                assert!(segs(&w).iter().all(|s| cbrc_mcu_proto::stepper::validate(s).is_ok()), "{w:?}");
                assert_eq!(w.steps, want.unsigned_abs().min(100));
            }
        }
    }

    #[test]
    fn ports_and_baud_rates_are_checked_at_start_up() {
        let cfg = |port: &str, baud: u32| SerialConfig {
            port: port.into(),
            baud,
            open_delay_ms: 0,
            load_cells: vec![],
            load_cell_baud: 9600,
            calibrations: vec![],
            cable_codes: vec![],
        };
        let e = |c: &SerialConfig| SerialBackend::check_config(c).unwrap_err().to_string();
        let missing = e(&cfg("/nonexistent/tty", 250_000));
        assert!(missing.starts_with("cannot open the MCU port /nonexistent/tty: "), "{missing}");
        let file = std::env::current_exe().unwrap();
        let f = e(&cfg(file.to_str().unwrap(), 250_000));
        assert!(f.contains("it is a regular file, not a serial port"), "{f}");
        assert!(e(&cfg("/tmp", 250_000)).contains("it is a directory"));
        // A character device that is not a tty: it cannot be opened as a serial port.
        let null = e(&cfg("/dev/null", 250_000));
        assert!(null.starts_with("cannot open the MCU port /dev/null: "), "{null}");
        assert_eq!(e(&cfg("/dev/null", 0)), "MCU baud rate 0 is out of range: allowed 300 to 2000000");
        assert!(e(&cfg("/dev/null", 3_000_000)).contains("MCU baud rate 3000000 is out of range"));
        let mut c = cfg("/dev/null", 250_000);
        c.load_cells = vec!["/nonexistent/scale".into()];
        c.cable_codes = vec![11];
        c.load_cell_baud = 0;
        assert!(e(&c).contains("load-cell baud rate 0 is out of range"));
        c.load_cell_baud = 9600;
        let cell = e(&c);
        assert!(cell.starts_with("cannot open the load-cell port /nonexistent/scale: "), "{cell}");
        c.cable_codes = vec![11, 31];
        assert!(e(&c).contains("1 load-cell ports given but the configuration has 2"));
        assert!(SerialBackend::new(&cfg("/nonexistent/tty", 250_000), [0, 0], 0).is_err());
    }

    /// A board on a pty that streams lines in another format, or bytes without a line end, is
    /// not called silent (it was, until a banner had been seen: "the board is silent (unpowered,
    /// wrong port, or its menu is open)"); a silent one still is.
    #[test]
    fn a_board_sending_lines_that_are_no_readings_is_told_from_a_silent_one() {
        use std::io::Write;
        let cases: [(&[u8], &str); 4] = [
            (
                b"0.551,kg,23.50,0.00,\r\n",
                "it sends lines that are no readings (4 in 1 s, the last \"0.551,kg,23.50,0.00,\": 4 fields, expected \
                 5 or 6, the weight first: its Timestamp is off?); expected `millis,weight,unit,[raw,]localC,remoteC,`",
            ),
            (b"1.234,kg,\r\n", "the last \"1.234,kg,\": 2 fields, expected 5 or 6"),
            (&[b'9'; 1000], "it sends bytes (4000 in 1 s) but no line ends within 160 bytes"),
            (b"", "the board is silent, not a byte"),
        ];
        for (bytes, want) in cases {
            let (mut master, slave) = serialport::TTYPort::pair().expect("pty pair");
            let path = PathBuf::from(serialport::SerialPort::name(&slave).unwrap());
            let reader = OpenScaleReader::start(path, 9600, Calibration::default()).unwrap();
            let io = McuIo::start(McuIoConfig::new("/nonexistent/cbrc-unit-tty", cbrc_mcu_proto::BAUD)).unwrap();
            let mut b =
                SerialBackend::with_io(io, "/nonexistent/cbrc-unit-tty".into(), vec![reader], vec![11], [0; 2], 0);
            for _ in 0..4 {
                master.write_all(bytes).unwrap();
            }
            let t = std::time::Instant::now();
            while b.scales[0].bytes() < 4 * bytes.len() as u64 && t.elapsed() < Duration::from_secs(3) {
                std::thread::sleep(Duration::from_millis(10));
            }
            std::thread::sleep(Duration::from_millis(50));
            b.poll(LOAD_CELL_TIMEOUT_NS + 1);
            // (MCU_LINK too: this backend's MCU port does not exist.)
            assert_ne!(b.take_faults() & fault::LOAD_CELL_LINK, 0);
            let r = b.reasons();
            assert!(r.contains("no reading for 1 s: ") && r.contains(want), "{r}\nwanted: {want}");
            drop(slave);
        }
    }

    /// The MCU's port given again as a load-cell port (or one board's port twice, through a
    /// symbolic link) is refused up front, naming both (it failed as "MCU link down: cannot
    /// open or use the port /dev/pts/0: entity not found" and "Unable to acquire exclusive lock").
    #[test]
    fn the_mcu_and_load_cell_ports_must_be_different_devices() {
        use serialport::SerialPort;
        let (_m1, s1) = serialport::TTYPort::pair().expect("pty pair");
        let (_m2, s2) = serialport::TTYPort::pair().expect("pty pair");
        let (_m3, s3) = serialport::TTYPort::pair().expect("pty pair");
        let [a, b, c] = [&s1, &s2, &s3].map(|s| PathBuf::from(s.name().unwrap()));
        let cfg = |port: &Path, cells: &[&Path]| SerialConfig {
            port: port.into(),
            baud: 250_000,
            open_delay_ms: 0,
            load_cells: cells.iter().map(|p| p.to_path_buf()).collect(),
            load_cell_baud: 9600,
            calibrations: vec![],
            cable_codes: vec![11, 31],
        };
        let e = |c: &SerialConfig| SerialBackend::check_config(c).unwrap_err().to_string();
        let twice = e(&cfg(&a, &[&a, &a]));
        assert_eq!(
            twice,
            format!(
                "the load-cell 0 port {0} is the same device as the MCU port {0} ({0}): every port is another device \
                 (the MCU on --port, each OpenScale board on its own --load-cell)",
                a.display()
            )
        );
        let dir = std::env::temp_dir().join(format!("cbrc-dup-ports-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("scale1");
        std::os::unix::fs::symlink(&c, &link).unwrap();
        let linked = e(&cfg(&a, &[&c, &link]));
        assert!(
            linked.starts_with(&format!(
                "the load-cell 1 port {} is the same device as the load-cell 0 port {}",
                link.display(),
                c.display()
            )),
            "{linked}"
        );
        let _ = std::fs::remove_dir_all(&dir);
        // Three devices: checked, and opened.
        assert!(check_distinct_ports(&cfg(&a, &[&b, &c])).is_ok());
        SerialBackend::check_config(&cfg(&a, &[&b, &c])).unwrap();
    }

    #[test]
    fn a_late_start_moves_the_segment_and_the_later_ones_and_unanswered_ones_do_not_count() {
        let mut p = AxisPlan::new(0);
        p.push(Seg { first_tick: 1000, interval: 500, add: 0, count: 2, dir: 1, id: 0 });
        p.push(Seg { first_tick: 3000, interval: 500, add: 0, count: 2, dir: 1, id: 1 });
        p.push(Seg { first_tick: 4000, interval: 500, add: 0, count: 2, dir: 1, id: 2 });
        p.last_step_tick = Some(4500);
        assert_eq!(p.position_at(4600, u64::MAX), 6);
        assert_eq!(p.position_at(4600, 1), 2, "segments 1 and 2 unanswered");
        assert!(p.delay_from(1, 10_000));
        assert_eq!(p.position_at(4600, u64::MAX), 2);
        assert_eq!(p.position_at(13_000, u64::MAX), 3);
        assert_eq!(p.position_at(14_600, u64::MAX), 6);
        assert_eq!(p.last_step_tick, Some(14_500));
        assert!(!p.delay_from(7, 10), "not in this plan");
        assert_eq!(p.last_step_tick, Some(14_500));
    }

    /// A backend whose I/O thread has no port (its own events are never polled here): the
    /// tests feed it events as the thread would.
    fn bare(start: [i64; 2]) -> SerialBackend {
        let io = McuIo::start(McuIoConfig::new("/nonexistent/cbrc-unit-tty", cbrc_mcu_proto::BAUD)).unwrap();
        let mut b = SerialBackend::with_io(io, "/nonexistent/cbrc-unit-tty".into(), vec![], vec![], start, 0);
        // 2 MHz: tick = ns / 500.
        b.clock = Some(ClockEstimate {
            ticks_at_ref: 0.0,
            host_ref_ns: 0,
            ticks_per_ns: 0.002,
            drift_ppm: 0.0,
            min_rtt_ns: 0,
        });
        b
    }

    fn status(faults: u8, late_steps: u16) -> McuEvent {
        McuEvent::Status {
            status: cbrc_mcu_proto::msg::StatusInfo {
                clock_ticks: 0,
                flags: 1,
                faults,
                queue_free: [16; 2],
                rx_errors: 0,
                late_steps,
            },
            mcu_ticks: 0,
        }
    }

    fn info() -> cbrc_mcu_proto::msg::IdentifyInfo {
        cbrc_mcu_proto::msg::IdentifyInfo {
            protocol_version: cbrc_mcu_proto::PROTOCOL_VERSION,
            build: 0,
            clock_hz: 2_000_000,
            queue_capacity: 16,
            watchdog_ms: 250,
            step_mode: 1,
            axes: 2,
        }
    }

    /// A polled status with these flags (no faults).
    fn status_flags(flags: u8, mcu_ticks: u64) -> McuEvent {
        let McuEvent::Status { mut status, .. } = status(0, 0) else { unreachable!() };
        status.flags = flags;
        McuEvent::Status { status, mcu_ticks }
    }

    /// The session's counters read (`counts`, with both axes idle and `flags`), and the
    /// `SetPosition` the backend sends then answered: the rebased position.
    fn sync(b: &mut SerialBackend, counts: [i32; 2], flags: u8) -> [i64; 2] {
        b.on_event(status_flags(flags, 0), 0);
        b.on_event(McuEvent::Position { steps: counts, mcu_ticks: 0 }, 0);
        if let Sync::AwaitSet { pos, .. } = b.sync {
            assert!(b.take_rebase().is_none(), "no rebase before the MCU's counters are set");
            let command = Command::SetPosition { steps: pos.map(|p| p as i32) };
            b.on_event(McuEvent::Answer { command, response: Response::Done { clock_ticks: 0 } }, 0);
        }
        assert_eq!(b.sync, Sync::Ready);
        b.take_rebase().expect("rebased")
    }

    /// Connected, and the first read-back (`counts`) taken as the start.
    fn connect(b: &mut SerialBackend, counts: [i32; 2]) {
        b.on_event(McuEvent::Connected(info()), 0);
        sync(b, counts, 1);
    }

    /// Axis 0 runs 1000 steps, one every 100 ticks from tick 1000 (answered); axis 1 stands.
    fn ramp(b: &mut SerialBackend) {
        let p = &mut b.plan[0];
        p.push(Seg { first_tick: 1000, interval: 100, add: 0, count: 1000, dir: 1, id: 0 });
        p.planned += 1000;
        p.last_step_tick = Some(1000 + 100 * 999);
        b.queue_sent[0] = 1;
        b.queue_answered[0] = 1;
    }

    #[test]
    fn an_mcu_reset_rebases_on_the_executed_position_within_a_stated_bound() {
        let mut b = bare([1000, -2000]);
        connect(&mut b, [0, 0]);
        assert_eq!(b.mcu_zero, [0, 0], "the MCU's counters were set to the start");
        ramp(&mut b);
        // Alive at tick 20000 (191 steps executed), the reset seen at tick 40000 (391).
        b.on_event(McuEvent::Position { steps: [1191, -2000], mcu_ticks: 20_000 }, 0);
        assert_eq!(b.take_faults(), 0, "{}", b.diagnosis());
        b.on_event(McuEvent::McuReset, 40_000 * 500);
        assert_eq!(b.take_faults(), fault::MCU_LINK);
        let l = b.position_loss().unwrap();
        assert_eq!(l.cause, LossCause::McuReset);
        assert_eq!(l.planned, [2000, -2000], "the plan ran the lead ahead");
        assert_eq!((l.estimate, l.bound), ([1000 + 291, -2000], [100, 0]));
        let d = b.diagnosis();
        assert!(d.contains("the MCU reset") && d.contains("x 1291 ± 100, y -2000 ± 0 steps"), "{d}");
        assert!(d.contains("MCU resets 1"), "{d}");
        // The reconnected MCU (counters from 0, POSITION_SET clear) is set to the estimate; the
        // controller is told.
        b.on_event(McuEvent::Connected(info()), 0);
        assert!(!b.ready() || b.resync_pending > 0, "no motion before the rebase");
        assert_eq!(sync(&mut b, [0, 0], 1), [1291, -2000]);
        assert_eq!(b.planned(), [1291, -2000]);
        assert_eq!(b.mcu_zero, [0, 0]);
        // Read-backs at rest agree with the rebased plan.
        b.on_event(McuEvent::Position { steps: [1291, -2000], mcu_ticks: 200 }, 0);
        assert_eq!(b.take_faults(), 0, "{}", b.diagnosis());
    }

    #[test]
    fn a_link_down_whose_mcu_kept_its_counters_is_exact_again() {
        let mut b = bare([0, 0]);
        connect(&mut b, [5, 7]);
        assert_eq!(b.mcu_zero, [0, 0], "a previous session's counters are set to the start");
        ramp(&mut b);
        b.on_event(McuEvent::Position { steps: [191, 0], mcu_ticks: 20_000 }, 0);
        b.on_event(McuEvent::Down(LinkDown::NoAnswer), 30_000 * 500);
        let l = b.position_loss().unwrap();
        // Executed 191 to 1000 (the queue may have run to its end): the middle, and a bound covering both.
        assert_eq!((l.cause, l.estimate[0], l.bound[0]), (LossCause::LinkDown, 595, 405));
        assert!(b.diagnosis().contains("the MCU on /nonexistent/cbrc-unit-tty stopped answering"), "{}", b.diagnosis());
        // Reconnected: the MCU ran its queue to the end and kept its counters (POSITION_SET).
        let mut again = b;
        again.on_event(McuEvent::Connected(info()), 0);
        assert_eq!(sync(&mut again, [1000, 0], 1 | flags::POSITION_SET), [1000, 0]);
        assert!(again.position_loss().unwrap().counters_kept);
        assert!(again.diagnosis().contains("it kept its step counters"), "{}", again.diagnosis());
        // The same counts from an MCU that says it reset (no POSITION_SET): not taken.
        let mut b = bare([0, 0]);
        connect(&mut b, [5, 7]);
        ramp(&mut b);
        b.on_event(McuEvent::Position { steps: [191, 0], mcu_ticks: 20_000 }, 0);
        b.on_event(McuEvent::Down(LinkDown::NoAnswer), 30_000 * 500);
        b.on_event(McuEvent::Connected(info()), 0);
        assert_eq!(sync(&mut b, [1000, 0], 1), [595, 0], "the estimate, with its bound");
        assert!(!b.position_loss().unwrap().counters_kept);
    }

    /// A HAL restarted on an MCU that did not reset takes the MCU's counters, read once the
    /// queue the previous HAL left has run out (they were taken as the previous HAL's last
    /// published counts, 53 to 313 steps behind); on one that reset, the counts it was told.
    #[test]
    fn a_restarted_hal_takes_the_counters_of_an_mcu_that_kept_them_once_its_axes_are_idle() {
        let moving = 1 | flags::AXIS0_MOVING | flags::POSITION_SET;
        let idle = 1 | flags::POSITION_SET;
        let mut b = bare([1200, 1200]);
        b.set_restarted();
        b.on_event(McuEvent::Connected(info()), 0);
        // Still running the previous HAL's queue: neither the statuses nor the counters then count.
        b.on_event(status_flags(moving, 1000), 0);
        b.on_event(McuEvent::Position { steps: [1250, 1240], mcu_ticks: 2000 }, 0);
        assert_eq!((b.take_rebase(), b.restart_position()), (None, None));
        assert!(b.resync_pending > 0, "no motion before the rebase");
        b.on_event(status_flags(idle, 3000), 0);
        b.on_event(McuEvent::Position { steps: [1317, 1309], mcu_ticks: 4000 }, 0);
        // Already in the HAL's frame: no SetPosition, rebased at once.
        assert_eq!(b.sync, Sync::Ready);
        assert_eq!(b.take_rebase(), Some([1317, 1309]));
        assert_eq!(
            b.restart_position(),
            Some(RestartPosition::McuCounts { counts: [1317, 1309], assumed: [1200, 1200] })
        );
        assert_eq!((b.planned(), b.mcu_zero), ([1317, 1309], [0, 0]));
        // An MCU that reset (no POSITION_SET): the told counts, the counters set to them.
        let mut b = bare([1200, 1200]);
        b.set_restarted();
        b.on_event(McuEvent::Connected(info()), 0);
        assert_eq!(sync(&mut b, [117, 109], 1), [1200, 1200]);
        assert_eq!(b.restart_position(), Some(RestartPosition::McuReset { assumed: [1200, 1200] }));
        // Not restarted: the start, whatever the counters say.
        let mut b = bare([1200, 1200]);
        b.on_event(McuEvent::Connected(info()), 0);
        assert_eq!(sync(&mut b, [1317, 1309], idle), [1200, 1200]);
        assert_eq!(b.restart_position(), None);
    }

    #[test]
    fn an_mcu_still_moving_after_the_idle_wait_is_stopped() {
        let mut b = bare([0, 0]);
        b.on_event(McuEvent::Connected(info()), 0);
        let moving = 1 | flags::AXIS1_MOVING;
        b.on_event(status_flags(moving, 10_000), 0);
        b.on_event(status_flags(moving, 10_000 + IDLE_WAIT_TICKS), 0);
        assert_eq!(b.sync, Sync::AwaitIdle { since_ticks: Some(10_000), stopped: false });
        b.on_event(status_flags(moving, 10_001 + IDLE_WAIT_TICKS), 0);
        assert_eq!(b.sync, Sync::AwaitIdle { since_ticks: Some(10_000), stopped: true }, "Disable sent");
        assert_eq!(b.enabled_sent, Some(false));
        assert_eq!(sync(&mut b, [3, 4], 0), [0, 0]);
    }

    #[test]
    fn polled_mcu_faults_raise_the_hal_fault_and_are_named() {
        let mut b = bare([0, 0]);
        connect(&mut b, [0, 0]);
        b.on_event(status(0, 0), 0);
        assert_eq!(b.take_faults(), 0);
        b.on_event(status(cbrc_mcu_proto::msg::faults::WATCHDOG, 0), 0);
        assert_eq!(b.take_faults(), fault::MCU_LINK);
        let d = b.diagnosis();
        assert!(d.contains("reports WATCHDOG latched") && d.contains("coils off"), "{d}");
        // After the operator's reset the statuses still show it until the Reset is answered.
        b.reset_mcu();
        b.on_event(status(cbrc_mcu_proto::msg::faults::WATCHDOG, 0), 0);
        assert_eq!(b.take_faults(), 0);
        b.on_event(McuEvent::Answer { command: Command::Reset, response: Response::Done { clock_ticks: 0 } }, 0);
        b.on_event(status(0, 0), 0);
        assert_eq!(b.take_faults(), 0);
        assert!(!b.diagnosis().contains("WATCHDOG"), "{}", b.diagnosis());
        // Its own e-stop is no fault; one it did not send is.
        b.estop();
        b.on_event(status(cbrc_mcu_proto::msg::faults::ESTOP, 0), 0);
        assert_eq!(b.take_faults(), 0);
        for (bit, name) in [(2u8, "ESTOP"), (4, "RX_OVERFLOW"), (16, "OVERRUN")] {
            b.reset_mcu();
            b.on_event(McuEvent::Answer { command: Command::Reset, response: Response::Done { clock_ticks: 0 } }, 0);
            b.on_event(status(bit, 0), 0);
            assert_eq!(b.take_faults(), fault::MCU_LINK, "{name}");
            assert!(b.diagnosis().contains(&format!("reports {name} latched")), "{}", b.diagnosis());
        }
    }

    #[test]
    fn late_steps_beyond_the_late_starts_fault() {
        let mut b = bare([0, 0]);
        connect(&mut b, [0, 0]);
        b.on_event(status(0, 0), 0);
        // A late start: the MCU counts it and latches STEP_LATE; the schedule follows it.
        let q =
            Command::QueueStep(Segment { axis: 0, dir_positive: true, interval_ticks: 500, count: 2, add_ticks: 0 });
        b.queue_sent[0] = 1;
        b.on_event(
            McuEvent::Answer {
                command: q,
                response: Response::Queued { axis: 0, free_slots: 15, start_delay_ticks: 900 },
            },
            0,
        );
        b.on_event(status(cbrc_mcu_proto::msg::faults::STEP_LATE, 1), 0);
        assert_eq!(b.take_faults(), 0, "{}", b.diagnosis());
        // A few late steps: counted, no fault; a stream of them within a second: a fault.
        b.on_event(status(cbrc_mcu_proto::msg::faults::STEP_LATE, 3), 0);
        assert_eq!(b.take_faults(), 0, "{}", b.diagnosis());
        b.on_event(status(cbrc_mcu_proto::msg::faults::STEP_LATE, 3 + STEP_LATE_FAULT_STEPS as u16), 0);
        assert_eq!(b.take_faults(), fault::MCU_LINK);
        assert!(
            b.diagnosis().contains("STEP_LATE latched (10 late steps beyond its late starts)"),
            "{}",
            b.diagnosis()
        );
    }

    #[test]
    fn a_queued_answer_contradicting_its_queue_step_is_a_named_protocol_error() {
        let mut b = bare([0, 0]);
        connect(&mut b, [0, 0]);
        let q =
            Command::QueueStep(Segment { axis: 1, dir_positive: true, interval_ticks: 500, count: 3, add_ticks: 0 });
        b.queue_sent[1] = 2;
        // The right axis but 255 free slots: counted, named, no fault (the link does not believe it).
        let lie = Response::Queued { axis: 1, free_slots: 255, start_delay_ticks: 0 };
        b.on_event(McuEvent::Answer { command: q, response: lie }, 0);
        assert_eq!((b.take_faults(), b.protocol_errors), (0, 1));
        assert!(b.diagnosis().contains("with Queued naming axis 1 and 255 free slots"), "{}", b.diagnosis());
        // The other axis (what the tester's MCU answered during a move): accepted silently before.
        let wrong = Response::Queued { axis: 0, free_slots: 255, start_delay_ticks: 700 };
        b.on_event(McuEvent::Answer { command: q, response: wrong }, 0);
        assert_eq!(b.take_faults(), fault::MCU_LINK);
        assert_eq!((b.protocol_errors, b.late_starts), (2, 0), "its start delay is not applied");
        let d = b.diagnosis();
        assert!(
            d.contains("answered a QueueStep on axis 1 with Queued naming axis 0 and 255 free slots")
                && d.contains("2 protocol error(s)")
                && d.contains("the schedule's model of the MCU's queues is broken"),
            "{d}"
        );
    }

    #[test]
    fn link_down_reasons_are_named() {
        let mut b = bare([0, 0]);
        b.on_event(McuEvent::Down(LinkDown::NoAnswer), 0);
        assert!(b.diagnosis().contains("no answer from /nonexistent/cbrc-unit-tty to Identify"), "{}", b.diagnosis());
        b.on_event(McuEvent::Connected(IdentifyInfo { protocol_version: 1, ..info() }), 0);
        b.on_event(McuEvent::Down(LinkDown::Version { mcu: 1, host: 2 }), 0);
        let d = b.diagnosis();
        assert!(d.starts_with("the MCU on /nonexistent/cbrc-unit-tty speaks protocol 1, this host 2: flash"), "{d}");
        b.on_event(McuEvent::Down(LinkDown::Port(std::io::ErrorKind::NotFound)), 0);
        assert!(b.diagnosis().contains("cannot open or use the port /nonexistent/cbrc-unit-tty: entity not found"));
        b.on_event(
            McuEvent::Answer { command: Command::Enable, response: Response::Rejected { command_id: 5, reason: 4 } },
            0,
        );
        assert!(b.diagnosis().contains("the MCU refused Enable: FaultLatched"), "{}", b.diagnosis());
        // In words, not Debug ("last rejection Some((QueueStep(Segment { axis: 1, ...").
        let q =
            Command::QueueStep(Segment { axis: 1, dir_positive: false, interval_ticks: 500, count: 3, add_ticks: -2 });
        b.on_event(McuEvent::Answer { command: q, response: Response::Rejected { command_id: 10, reason: 1 } }, 0);
        b.last_mismatch = Some((1, 40, 37, 9000));
        let d = b.diagnosis();
        assert!(
            d.contains("the MCU refused QueueStep (axis 1, 3 steps down, interval 500 ticks, add -2): QueueFull")
                && d.contains(
                    "last rejection QueueStep (axis 1, 3 steps down, interval 500 ticks, add -2) (QueueFull)"
                )
                && d.contains("(last: axis 1 planned 40, read back 37 steps at MCU tick 9000)")
                && !d.contains("Some(")
                && !d.contains("Segment {"),
            "{d}"
        );
    }
}
