//! The serial backend: the HAL drives the MCU (the UNO firmware, or `cbrc-mcu-emu`) through the
//! I/O thread of [`crate::mcu_io`] and reads the OpenScale boards through
//! [`crate::openscale::OpenScaleReader`]s. Everything the control loop calls here is
//! non-blocking and allocation-free (bounded channels, fixed rings).
//!
//! Scheduling: the control loop evaluates its targets `lead` ahead (110 ms: the queue is kept
//! at least 100 ms ahead, plus one window) and every 10 ms window turns each axis's step delta
//! into `QueueStep` segments in MCU ticks through the clock fit ([`window_segments`]): one
//! segment of evenly spaced steps from the axis's previous step to the window's nominal last
//! step while the axis keeps moving, two (the first step at its exact time, then evenly spaced
//! steps) when it starts from rest. One segment per window and axis keeps the MCU's 16-slot
//! queue 160 ms deep, more than the lead: the queue never fills and the lead is kept.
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
//! Faults: the link down, an MCU reset, a command lost, or a position read back that differs
//! from the schedule by more than [`POSITION_TOLERANCE_STEPS`] raise `MCU_LINK`; a load-cell
//! board silent for a second raises `LOAD_CELL_LINK`. The MCU's own watchdog stops the motors.
//! At start-up, a port that is missing, not a character device or cannot be opened, and a
//! baud rate out of range, are errors ([`SerialBackend::check_config`]), not a link down.

use crate::mcu_io::{McuEvent, McuIo, McuIoConfig};
use crate::openscale::{Calibration, OpenError, OpenScaleReader, Reading};
use cbrc_mcu_proto::clock::ClockEstimate;
use cbrc_mcu_proto::msg::{Command, Response, Segment};
use cbrc_mcu_proto::MIN_INTERVAL_TICKS;
use cbrc_shm_schema::{fault, HalTension};
use std::path::{Path, PathBuf};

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
    interval: u64,
    count: u64,
    dir: i64,
    /// The axis's `QueueStep` number (the n-th sent since start): its answer is the n-th.
    id: u64,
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
            let done = ((t - s.first_tick) / s.interval.max(1) + 1).min(s.count);
            p += s.dir * done as i64;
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

    /// Folds segments that ended before `t` into the base.
    fn forget_before(&mut self, t: u64) {
        while self.len > 0 {
            let s = self.ring[self.head];
            if s.first_tick + s.interval * s.count.saturating_sub(1) >= t {
                break;
            }
            self.base_pos += s.dir * s.count as i64;
            self.head = (self.head + 1) % RING;
            self.len -= 1;
        }
    }
}

/// The serial backend.
pub struct SerialBackend {
    io: McuIo,
    scales: Vec<OpenScaleReader>,
    cable_codes: Vec<u64>,
    last_reading_ns: Vec<u64>,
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
        Ok(())
    }

    /// Starts the I/O threads; `start_steps` is where the crane is (absolute steps). Fails on
    /// a baud rate out of range or a port that is missing or not a device, without opening
    /// anything (the process runs [`SerialBackend::check_config`], which also opens each port
    /// once, before it changes its scheduling: not again here); the load-cell boards' ports
    /// are opened by their readers, which report a failure.
    pub fn new(cfg: &SerialConfig, start_steps: [i64; 2], now_ns: u64) -> Result<Self, SerialError> {
        Self::check_ports(cfg)?;
        let mut io_cfg = McuIoConfig::new(&cfg.port, cfg.baud);
        io_cfg.open_delay_ms = cfg.open_delay_ms;
        let io = McuIo::start(io_cfg)?;
        let scales = cfg
            .load_cells
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let cal = cfg.calibrations.get(i).copied().unwrap_or_default();
                OpenScaleReader::start(p.clone(), cfg.load_cell_baud, cal)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let n = scales.len();
        Ok(Self {
            io,
            scales,
            cable_codes: cfg.cable_codes.clone(),
            last_reading_ns: vec![now_ns; n],
            readings: Vec::with_capacity(64),
            plan: [AxisPlan::new(start_steps[0]), AxisPlan::new(start_steps[1])],
            mcu_zero: start_steps,
            connected: false,
            enabled_sent: None,
            estop_sent: false,
            resync_pending: 0,
            last_rejection: None,
            no_mcu_motion: 0,
            last_mismatch: None,
            queue_sent: [0; 2],
            queue_answered: [0; 2],
            late_starts: 0,
            max_start_delay_ticks: 0,
            clock: None,
            next_window_ns: 0,
            window_start_ns: 0,
            pending_faults: 0,
            counts: [0; 5],
            started_ns: now_ns,
        })
    }

    /// The counters as text (for the one stderr line of a fault).
    pub fn diagnosis(&self) -> String {
        let c = self.counts;
        format!(
            "answers {}, lost {}, MCU resets {}, link down {}, position mismatches {} (last: axis, planned, read, tick {:?}), \
             last rejection {:?}, cycles of motion without a ready MCU {}, late starts {} (longest {} ticks), longest I/O thread stall {} ms",
            c[0],
            c[1],
            c[2],
            c[3],
            c[4],
            self.last_mismatch,
            self.last_rejection,
            self.no_mcu_motion,
            self.late_starts,
            self.max_start_delay_ticks,
            self.io.longest_gap_ns() / 1_000_000
        )
    }

    /// Whether the MCU is connected and the clock fit is usable.
    pub fn ready(&self) -> bool {
        self.connected && self.clock.is_some()
    }

    fn ticks_at(&self, host_ns: u64) -> Option<u64> {
        let e = self.clock?;
        let v = e.ticks_at_ref + e.ticks_per_ns * (host_ns as f64 - e.host_ref_ns as f64);
        Some(v.max(0.0) as u64)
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
            match ev {
                McuEvent::Connected(_) => {
                    // A fresh MCU: position 0 is where the crane is now (as planned), no step clock yet.
                    self.connected = true;
                    self.enabled_sent = None;
                    for (i, p) in self.plan.iter_mut().enumerate() {
                        self.mcu_zero[i] = p.planned;
                        *p = AxisPlan::new(p.planned);
                    }
                }
                McuEvent::McuReset => {
                    self.counts[2] += 1;
                    self.connected = false;
                    self.clock = None;
                    self.pending_faults |= fault::MCU_LINK;
                }
                McuEvent::Down(_) => {
                    self.counts[3] += 1;
                    self.connected = false;
                    self.clock = None;
                    self.pending_faults |= fault::MCU_LINK;
                }
                McuEvent::Lost(command) => {
                    if let Command::QueueStep(q) = command {
                        self.queue_answered[q.axis as usize % 2] += 1;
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
                        if let Response::Queued { start_delay_ticks, .. } = response {
                            let d = start_delay_ticks as u64;
                            if d > 0 && self.plan[a].delay_from(id, d) {
                                self.late_starts += 1;
                                self.max_start_delay_ticks = self.max_start_delay_ticks.max(d);
                            }
                        }
                    }
                    if matches!(response, Response::Rejected { .. }) {
                        self.last_rejection = Some((command, response));
                        self.pending_faults |= fault::MCU_LINK;
                    }
                }
                McuEvent::Position { steps, .. } if self.resync_pending > 0 => {
                    self.resync_pending -= 1;
                    if self.resync_pending == 0 {
                        // Rebase: the executed steps are what the MCU says; new segments start
                        // from a new step clock.
                        for (i, p) in self.plan.iter_mut().enumerate() {
                            *p = AxisPlan::new(self.mcu_zero[i] + steps[i] as i64);
                        }
                    }
                }
                McuEvent::Position { steps, mcu_ticks } => {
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
                McuEvent::Status { .. } => {}
            }
        }
        self.readings.clear();
        for (i, s) in self.scales.iter().enumerate() {
            while let Some(r) = s.try_reading() {
                self.last_reading_ns[i] = now_ns;
                if self.readings.len() < self.readings.capacity() {
                    self.readings.push((i, r));
                }
            }
            if now_ns.saturating_sub(self.last_reading_ns[i].max(self.started_ns)) > LOAD_CELL_TIMEOUT_NS {
                self.pending_faults |= fault::LOAD_CELL_LINK;
                self.last_reading_ns[i] = now_ns;
            }
        }
        if let Some(t) = self.ticks_at(now_ns) {
            for p in &mut self.plan {
                p.forget_before(t.saturating_sub(4_000_000));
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
        let _ = self.io.send(Command::Reset);
        self.enabled_sent = None;
        self.estop_sent = false;
        self.resync_pending = 2;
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

    /// Queues steps towards `targets` (absolute steps at `sched_ns = now + lead`) once a window.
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
            return;
        }
        if sched_ns < self.next_window_ns {
            return;
        }
        let (w0, w1) = (self.window_start_ns, sched_ns);
        self.window_start_ns = sched_ns;
        self.next_window_ns = sched_ns + WINDOW_NS;
        let (Some(t0), Some(t1)) = (self.ticks_at(w0), self.ticks_at(w1)) else { return };
        for (axis, (p, target)) in self.plan.iter_mut().zip(targets).enumerate() {
            let want = target - p.planned;
            if want == 0 {
                continue;
            }
            let w = window_segments(axis as u8, p.last_step_tick, t0, t1, want);
            let dir = want.signum();
            let mut t = p.last_step_tick.unwrap_or(w.step_clock);
            for c in w.commands.into_iter().flatten() {
                if self.io.send(c).is_err() {
                    self.pending_faults |= fault::MCU_LINK;
                    continue;
                }
                if let Command::QueueStep(s) = c {
                    let first = t + s.interval_ticks as u64;
                    let id = self.queue_sent[axis];
                    self.queue_sent[axis] += 1;
                    p.push(Seg {
                        first_tick: first,
                        interval: s.interval_ticks as u64,
                        count: s.count as u64,
                        dir,
                        id,
                    });
                    t = first + s.interval_ticks as u64 * (s.count as u64 - 1);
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

/// One window's commands for one axis (see [`window_segments`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// In order; `SetStepClock` first when there is one.
    pub commands: [Option<Command>; 2],
    /// The step clock set (ticks), if `commands` sets one.
    pub step_clock: u64,
    /// Steps scheduled (at most one per minimum interval; the rest waits for the next window).
    pub steps: u64,
}

/// The segments of `axis` for the window `[t0, t1]` (MCU ticks) that move it by `want`
/// steps, after its previous step at `last` (None: no step yet; set the step clock). The
/// window's nominal steps are evenly spaced, half an interval from its ends.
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
                [Some(seg(axis, dir, first_tick - last, 1)), Some(seg(axis, dir, even, n - 1))]
            } else {
                let floor = if n > 1 { even * CATCH_UP_INTERVAL.0 / CATCH_UP_INTERVAL.1 } else { even / 2 };
                let iv = (ideal.max(0) as u64).max(floor).max(min);
                [Some(seg(axis, dir, iv, n)), None]
            }
        }
        _ => {
            let clock = first_tick - even;
            return Window {
                commands: [
                    Some(Command::SetStepClock { axis, clock_ticks: clock as u32 }),
                    Some(seg(axis, dir, even, n)),
                ],
                step_clock: clock,
                steps: n,
            };
        }
    };
    Window { commands, step_clock: 0, steps: n }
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

    #[test]
    fn a_late_start_moves_the_segment_and_the_later_ones_and_unanswered_ones_do_not_count() {
        let mut p = AxisPlan::new(0);
        p.push(Seg { first_tick: 1000, interval: 500, count: 2, dir: 1, id: 0 });
        p.push(Seg { first_tick: 3000, interval: 500, count: 2, dir: 1, id: 1 });
        p.push(Seg { first_tick: 4000, interval: 500, count: 2, dir: 1, id: 2 });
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
}
