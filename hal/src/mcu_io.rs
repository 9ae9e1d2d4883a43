//! The serial I/O thread of the MCU link: owns the port and the protocol's host link
//! ([`cbrc_mcu_proto::link::HostLink`]), joined to its user (the control loop) by bounded
//! crossbeam channels so the user never blocks: it `try_send`s commands and `try_recv`s events.
//!
//! The thread submits the user's commands in order as the link's window and the MCU's free
//! queue slots allow, polls `GetStatus` and `GetPosition` (which also feed the watchdog and the
//! clock fit), and on a failed link or a vanished port closes the port, reopens it every
//! `reopen_interval_ms` (waiting `open_delay_ms` after each open: the UNO resets when its port
//! opens) and connects again. Every command it was given is either answered or reported
//! [`McuEvent::Lost`]; nothing is dropped silently.
//!
//! The thread prints one stderr line when the link connects (the first time, and "again" after
//! a loss, so "never connected" and "connected, then lost" differ) and one when it goes down
//! with a reason other than the last one printed ([`LinkDown::describe`]): a dead port retried
//! every 0.5 s says so once. These lines are the I/O thread's, off the control loop.

use cbrc_mcu_proto::clock::ClockSync;
use cbrc_mcu_proto::link::{FailCause, HostLink, LinkConfig, LinkEvent, LinkState};
use cbrc_mcu_proto::msg::{Command, IdentifyInfo, Response, StatusInfo, AXES};
use cbrc_mcu_proto::{CLOCK_HZ, PROTOCOL_VERSION, QUEUE_CAPACITY, WATCHDOG_MS};
use crossbeam_channel::{bounded, Receiver, Sender, TryRecvError, TrySendError};
use std::collections::VecDeque;
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// How the I/O thread runs.
#[derive(Debug, Clone)]
pub struct McuIoConfig {
    pub port: PathBuf,
    pub baud: u32,
    /// Wait after opening the port before talking (ms): 1500 for an UNO (reset on open), 0 for a pty.
    pub open_delay_ms: u64,
    /// Between two attempts to open the port (ms).
    pub reopen_interval_ms: u64,
    /// `GetStatus` and `GetPosition` period (ms), below half the MCU watchdog.
    pub poll_period_ms: u64,
    pub link: LinkConfig,
    /// The step mode the configuration drives the motors in (`Identify.step_mode`: 1 full,
    /// 2 half); an MCU that steps otherwise is refused. None: 1 or 2 is accepted.
    pub step_mode: Option<u8>,
}

impl McuIoConfig {
    /// Defaults for a port at `baud`.
    pub fn new(port: impl Into<PathBuf>, baud: u32) -> Self {
        Self {
            port: port.into(),
            baud,
            open_delay_ms: 0,
            reopen_interval_ms: 500,
            poll_period_ms: 20,
            link: LinkConfig::default(),
            step_mode: None,
        }
    }
}

/// A field of the MCU's `Identify` that the host checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdentifyField {
    ClockHz,
    QueueCapacity,
    WatchdogMs,
    StepMode,
    Axes,
}

impl IdentifyField {
    /// The field's name in `docs/protocol.md`.
    pub fn name(self) -> &'static str {
        match self {
            IdentifyField::ClockHz => "clock_hz",
            IdentifyField::QueueCapacity => "queue_capacity",
            IdentifyField::WatchdogMs => "watchdog_ms",
            IdentifyField::StepMode => "step_mode",
            IdentifyField::Axes => "axes",
        }
    }
}

fn step_mode_name(m: u32) -> &'static str {
    match m {
        1 => " (full steps)",
        2 => " (half steps)",
        _ => "",
    }
}

/// Checks the MCU's `Identify` against the protocol (its version, the 2 MHz clock every step
/// time counts in, the 16-slot queues the scheduling fills, the 250 ms watchdog the polls feed,
/// 2 axes) and the configured step mode (`step_mode`, or 1 or 2 when None).
pub fn check_identify(info: &IdentifyInfo, step_mode: Option<u8>) -> Result<(), LinkDown> {
    if info.protocol_version != PROTOCOL_VERSION {
        return Err(LinkDown::Version { mcu: info.protocol_version, host: PROTOCOL_VERSION });
    }
    let bad = |field, value: u32, expected: u32| Err(LinkDown::Identify { field, value, expected });
    if info.clock_hz != CLOCK_HZ {
        return bad(IdentifyField::ClockHz, info.clock_hz, CLOCK_HZ);
    }
    if info.queue_capacity != QUEUE_CAPACITY {
        return bad(IdentifyField::QueueCapacity, info.queue_capacity.into(), QUEUE_CAPACITY.into());
    }
    if info.watchdog_ms != WATCHDOG_MS {
        return bad(IdentifyField::WatchdogMs, info.watchdog_ms.into(), WATCHDOG_MS.into());
    }
    if info.axes as usize != AXES {
        return bad(IdentifyField::Axes, info.axes.into(), AXES as u32);
    }
    match step_mode {
        Some(m) if info.step_mode != m => bad(IdentifyField::StepMode, info.step_mode.into(), m.into()),
        None if !(1..=2).contains(&info.step_mode) => bad(IdentifyField::StepMode, info.step_mode.into(), 0),
        _ => Ok(()),
    }
}

/// Why the link is down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkDown {
    /// The port could not be opened or failed (`ErrorKind` of the error).
    Port(ErrorKind),
    /// No answer within the retransmission limit.
    NoAnswer,
    /// Every frame was answered `Nak` through the retransmission limit (`naks` of them; the
    /// MCU expected sequence `expected_seq`): it heard the frames and refused them.
    Naked { naks: u32, expected_seq: u8 },
    /// The MCU answered the command `command` (a message name) with `answered` (another
    /// message's name), `count` times, through the retransmission limit.
    WrongAnswer { command: &'static str, answered: &'static str, count: u32 },
    /// The MCU speaks another protocol version.
    Version { mcu: u16, host: u16 },
    /// The MCU's `Identify` has `field` = `value` where the protocol or the configuration
    /// wants `expected` (step mode 0: 1 or 2): the link is refused.
    Identify { field: IdentifyField, value: u32, expected: u32 },
}

impl LinkDown {
    /// The reason in words, naming `port`; `was_connected`: the link had been up.
    pub fn describe(&self, port: &Path, was_connected: bool) -> String {
        let port = port.display();
        match *self {
            LinkDown::Version { mcu, host } => format!(
                "the MCU on {port} speaks protocol {mcu}, this host {host}: flash the firmware of this cbrc \
                 (firmware/, make flash) or run the cbrc that matches the MCU's"
            ),
            LinkDown::Identify { field, value, expected } => {
                let want = match field {
                    IdentifyField::ClockHz => format!(
                        "{expected} (protocol {PROTOCOL_VERSION}: Timer1 at clk/8 of a 16 MHz AVR; every step time is in \
                         these ticks)"
                    ),
                    IdentifyField::QueueCapacity => format!(
                        "{expected} (protocol {PROTOCOL_VERSION}: the host keeps 100 ms of steps in {expected} segments \
                         per axis)"
                    ),
                    IdentifyField::WatchdogMs => {
                        format!("{expected} (protocol {PROTOCOL_VERSION}: the host's polls keep it fed)")
                    }
                    IdentifyField::Axes => format!("{expected} (protocol {PROTOCOL_VERSION})"),
                    IdentifyField::StepMode if expected == 0 => "1 (full steps) or 2 (half steps)".to_string(),
                    IdentifyField::StepMode => {
                        format!("{expected}{}, as the configuration's step_mode", step_mode_name(expected))
                    }
                };
                let shown = if field == IdentifyField::StepMode { step_mode_name(value) } else { "" };
                format!(
                    "the MCU on {port} identifies with {} {value}{shown}, expected {want}: link refused (flash the \
                     firmware of this cbrc, or configure the crane as the MCU is built)",
                    field.name()
                )
            }
            LinkDown::Naked { naks, expected_seq } => format!(
                "the MCU on {port} refused every frame with Nak through {} retransmissions ({naks} Naks, the last \
                 expecting sequence {expected_seq}): it hears the host but does not take its sequence numbers \
                 (firmware fault or another host on the port)",
                LinkConfig::default().max_retransmits
            ),
            LinkDown::WrongAnswer { command, answered, count } => format!(
                "the MCU on {port} answered {command} with {answered} ({count} times, retried at the \
                 retransmission timeout {} times): it does not speak the cbrc protocol as this host does (firmware \
                 of another cbrc, or a faulty one)",
                LinkConfig::default().max_retransmits
            ),
            LinkDown::NoAnswer if was_connected => format!(
                "the MCU on {port} stopped answering (no answer after {} retransmissions)",
                LinkConfig::default().max_retransmits
            ),
            LinkDown::NoAnswer => format!(
                "no answer from {port} to Identify: nothing there speaks the cbrc protocol (wrong port, wrong baud \
                 rate, an MCU without the cbrc firmware, or one still in its bootloader)"
            ),
            LinkDown::Port(k) if was_connected => format!("the port {port} failed: {k}"),
            LinkDown::Port(k) => format!("cannot open or use the port {port}: {k}"),
        }
    }
}

/// What the I/O thread reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum McuEvent {
    /// Connected (first time, after a reset or a reopen): the MCU's queues and positions are new.
    Connected(IdentifyInfo),
    /// The MCU reset (its queues and positions are gone); a reconnect follows.
    McuReset,
    /// The link is down; the thread keeps trying to reconnect.
    Down(LinkDown),
    /// A user command was answered (`mcu_ticks`: its answer's clock extended to 64 bits, if any).
    Answer { command: Command, response: Response },
    /// A user command will not be executed or its effect is gone.
    Lost(Command),
    /// A polled status, its clock extended to 64 bits.
    Status { status: StatusInfo, mcu_ticks: u64 },
    /// Polled step positions at MCU time `mcu_ticks` (extended).
    Position { steps: [i32; AXES], mcu_ticks: u64 },
}

/// The user's end of the I/O thread.
pub struct McuIo {
    tx: Sender<Command>,
    rx: Receiver<McuEvent>,
    stop: Arc<AtomicBool>,
    clock: Arc<std::sync::Mutex<ClockSync>>,
    longest_gap_ns: Arc<AtomicU64>,
    handle: Option<JoinHandle<()>>,
}

/// Commands the user may have queued for the thread.
pub const COMMAND_CHANNEL: usize = 512;
/// Events the thread may have queued for the user.
pub const EVENT_CHANNEL: usize = 4096;

impl McuIo {
    /// Starts the thread.
    pub fn start(cfg: McuIoConfig) -> std::io::Result<Self> {
        let (tx, cmd_rx) = bounded(COMMAND_CHANNEL);
        let (ev_tx, rx) = bounded(EVENT_CHANNEL);
        let stop = Arc::new(AtomicBool::new(false));
        let clock = Arc::new(std::sync::Mutex::new(ClockSync::new(CLOCK_HZ)));
        let longest_gap_ns = Arc::new(AtomicU64::new(0));
        let (s, c, g) = (stop.clone(), clock.clone(), longest_gap_ns.clone());
        let handle =
            std::thread::Builder::new().name("mcu-io".into()).spawn(move || run(cfg, cmd_rx, ev_tx, s, c, g))?;
        Ok(Self { tx, rx, stop, clock, longest_gap_ns, handle: Some(handle) })
    }

    /// Queues a command without blocking; gives it back if the channel is full or the thread has ended.
    pub fn send(&self, command: Command) -> Result<(), Command> {
        self.tx.try_send(command).map_err(|e| match e {
            TrySendError::Full(c) | TrySendError::Disconnected(c) => c,
        })
    }

    /// The next event, without blocking.
    pub fn try_event(&self) -> Option<McuEvent> {
        self.rx.try_recv().ok()
    }

    /// The next event, waiting at most `timeout` (for tests and tools, not the control loop).
    pub fn event_timeout(&self, timeout: Duration) -> Option<McuEvent> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// The clock fit (host times are `CLOCK_MONOTONIC` ns, as [`crate::timing::monotonic_ns`]).
    pub fn clock_estimate(&self) -> Option<cbrc_mcu_proto::clock::ClockEstimate> {
        self.clock.lock().ok()?.estimate()
    }

    /// The longest time between two passes of the thread's loop so far (ns): a stalled thread
    /// (machine, scheduler) delays every command and answer by as much.
    pub fn longest_gap_ns(&self) -> u64 {
        self.longest_gap_ns.load(Ordering::Relaxed)
    }

    /// The clock fit if the I/O thread is not updating it right now (never blocks).
    pub fn try_clock_estimate(&self) -> Option<cbrc_mcu_proto::clock::ClockEstimate> {
        self.clock.try_lock().ok()?.estimate()
    }
}

impl Drop for McuIo {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn now_ns() -> u64 {
    crate::timing::monotonic_ns()
}

struct Session {
    port: Box<dyn serialport::SerialPort>,
    link: HostLink,
    /// Free MCU queue slots per axis, as last reported, and QueueSteps unanswered since.
    reported_free: [u8; AXES],
    queued_unanswered: [u8; AXES],
    next_poll_ns: u64,
    poll_toggle: bool,
}

fn open(cfg: &McuIoConfig, seq: u8) -> Result<Session, ErrorKind> {
    let port = serialport::new(cfg.port.to_string_lossy(), cfg.baud)
        .timeout(Duration::from_micros(250))
        .open()
        .map_err(|e| match e.kind {
            serialport::ErrorKind::Io(k) => k,
            serialport::ErrorKind::NoDevice => ErrorKind::NotFound,
            _ => ErrorKind::Other,
        })?;
    if cfg.open_delay_ms > 0 {
        std::thread::sleep(Duration::from_millis(cfg.open_delay_ms));
    }
    let _ = port.clear(serialport::ClearBuffer::All);
    Ok(Session {
        port,
        link: HostLink::new(cfg.link, seq, now_ns()),
        reported_free: [QUEUE_CAPACITY; AXES],
        queued_unanswered: [0; AXES],
        next_poll_ns: 0,
        poll_toggle: false,
    })
}

fn run(
    cfg: McuIoConfig,
    cmd_rx: Receiver<Command>,
    ev: Sender<McuEvent>,
    stop: Arc<AtomicBool>,
    clock: Arc<std::sync::Mutex<ClockSync>>,
    longest_gap_ns: Arc<AtomicU64>,
) {
    let mut last_pass_ns = now_ns();
    let mut pending: VecDeque<Command> = VecDeque::with_capacity(COMMAND_CHANNEL);
    let mut session: Option<Session> = None;
    let mut next_open = Instant::now();
    let mut seq_base: u8 = (now_ns() >> 10) as u8;
    let mut buf = [0u8; 512];
    let mut out = Vec::with_capacity(256);
    let mut disconnected = false;
    // What was last printed: the connections so far, the last down reason, whether the link is up.
    let mut connections = 0u64;
    let mut printed_down: Option<LinkDown> = None;
    let mut up = false;
    let say_down = |d: LinkDown, up: &mut bool, printed: &mut Option<LinkDown>| {
        if *printed != Some(d) || *up {
            cbrc_ipc::say!("cbrc-hal: MCU link down: {}", d.describe(&cfg.port, *up));
            *printed = Some(d);
        }
        *up = false;
    };
    // The user's commands pending are not sent while down; they are reported lost at a down
    // (the MCU state they assumed is gone).
    let lose_pending = |pending: &mut VecDeque<Command>, ev: &Sender<McuEvent>| {
        while let Some(c) = pending.pop_front() {
            let _ = ev.send(McuEvent::Lost(c));
        }
    };
    while !stop.load(Ordering::Relaxed) {
        loop {
            match cmd_rx.try_recv() {
                Ok(c) => pending.push_back(c),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    disconnected = true;
                    break;
                }
            }
        }
        if disconnected && pending.is_empty() {
            break;
        }
        let Some(s) = session.as_mut() else {
            lose_pending(&mut pending, &ev);
            if Instant::now() >= next_open {
                match open(&cfg, seq_base) {
                    Ok(s) => session = Some(s),
                    Err(k) => {
                        say_down(LinkDown::Port(k), &mut up, &mut printed_down);
                        let _ = ev.try_send(McuEvent::Down(LinkDown::Port(k)));
                        next_open = Instant::now() + Duration::from_millis(cfg.reopen_interval_ms);
                    }
                }
                seq_base = seq_base.wrapping_add(64);
            }
            std::thread::sleep(Duration::from_millis(2));
            last_pass_ns = now_ns();
            continue;
        };
        let mut down: Option<LinkDown> = None;
        // Receive.
        match s.port.read(&mut buf) {
            Ok(0) => {}
            Ok(n) => s.link.on_bytes(&buf[..n], now_ns()),
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => {}
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => down = Some(LinkDown::Port(e.kind())),
        }
        let now = now_ns();
        if now - last_pass_ns > longest_gap_ns.load(Ordering::Relaxed) {
            longest_gap_ns.store(now - last_pass_ns, Ordering::Relaxed);
        }
        last_pass_ns = now;
        s.link.poll(now);
        // Events.
        while let Some(e) = s.link.next_event() {
            match e {
                LinkEvent::Connected(info) => {
                    if let Ok(mut c) = clock.lock() {
                        c.reset();
                    }
                    s.reported_free = [info.queue_capacity; AXES];
                    s.queued_unanswered = [0; AXES];
                    if let Err(d) = check_identify(&info, cfg.step_mode) {
                        // Refused: no Connected (the user never sees an MCU it cannot drive).
                        down = Some(d);
                    } else {
                        connections += 1;
                        cbrc_ipc::say!(
                            "cbrc-hal: MCU link up{} on {} (protocol {}, firmware build {:#010x}, {} axes, queue {}, \
                             watchdog {} ms)",
                            if connections > 1 { " again" } else { "" },
                            cfg.port.display(),
                            info.protocol_version,
                            info.build,
                            info.axes,
                            info.queue_capacity,
                            info.watchdog_ms
                        );
                        up = true;
                        printed_down = None;
                        let _ = ev.send(McuEvent::Connected(info));
                    }
                }
                LinkEvent::McuReset => {
                    cbrc_ipc::say!(
                        "cbrc-hal: MCU on {} reset (it answered Unsynced): reconnecting",
                        cfg.port.display()
                    );
                    up = false;
                    lose_pending(&mut pending, &ev);
                    let _ = ev.send(McuEvent::McuReset);
                }
                LinkEvent::Lost { command, .. } => {
                    if let Command::QueueStep(q) = command {
                        let a = &mut s.queued_unanswered[q.axis as usize % AXES];
                        *a = a.saturating_sub(1);
                    }
                    if !is_poll(&command) {
                        let _ = ev.send(McuEvent::Lost(command));
                    }
                }
                LinkEvent::Failed { .. } => {
                    down = Some(match s.link.failure_cause() {
                        FailCause::Silent => LinkDown::NoAnswer,
                        FailCause::Naked { naks, expected_seq } => LinkDown::Naked { naks, expected_seq },
                        FailCause::WrongAnswer { command, response, count } => {
                            LinkDown::WrongAnswer { command: command.name(), answered: response.name(), count }
                        }
                    })
                }
                LinkEvent::Response { command, response, sent_ns, received_ns, retransmitted, .. } => {
                    let mut ext = 0;
                    if let (Some(t), Ok(mut c)) = (response.clock_ticks(), clock.lock()) {
                        if !retransmitted {
                            c.add_sample(sent_ns, received_ns, t);
                        }
                        ext = c.extend(t);
                    }
                    match (command, response) {
                        (Command::QueueStep(q), r) => {
                            let a = q.axis as usize % AXES;
                            s.queued_unanswered[a] = s.queued_unanswered[a].saturating_sub(1);
                            if let Response::Queued { axis, free_slots, .. } = r {
                                // An answer not believed: nothing more for the axis until the next
                                // Status says (the backend counts it).
                                let sane = queued_answer_is_consistent(q.axis, axis, free_slots);
                                s.reported_free[a] = if sane { free_slots } else { 0 };
                            }
                            let _ = ev.send(McuEvent::Answer { command, response });
                        }
                        (Command::GetStatus, Response::Status(st)) if is_poll(&command) => {
                            // Only the slots not taken by QueueSteps still unanswered are free.
                            s.reported_free = st.queue_free;
                            let _ = ev.send(McuEvent::Status { status: st, mcu_ticks: ext });
                        }
                        (Command::GetPosition, Response::Position { steps, .. }) => {
                            let _ = ev.send(McuEvent::Position { steps, mcu_ticks: ext });
                        }
                        _ => {
                            let _ = ev.send(McuEvent::Answer { command, response });
                        }
                    }
                }
            }
        }
        if down.is_none() && s.link.state() == LinkState::Ready {
            // Polls first when due (the watchdog and the positions), then the user's commands.
            if now >= s.next_poll_ns {
                let c = if s.poll_toggle { Command::GetPosition } else { Command::GetStatus };
                if s.link.submit(c, now).is_ok() {
                    s.poll_toggle = !s.poll_toggle;
                    s.next_poll_ns = now + cfg.poll_period_ms * 500_000;
                }
            }
            while let Some(c) = pending.front().copied() {
                if let Command::QueueStep(q) = c {
                    let a = q.axis as usize % AXES;
                    if s.reported_free[a] <= s.queued_unanswered[a] {
                        break;
                    }
                }
                if s.link.submit(c, now).is_err() {
                    break;
                }
                if let Command::QueueStep(q) = c {
                    s.queued_unanswered[q.axis as usize % AXES] += 1;
                }
                pending.pop_front();
            }
        }
        s.link.take_tx(&mut out);
        if !out.is_empty() {
            if let Err(e) = s.port.write_all(&out) {
                down = Some(LinkDown::Port(e.kind()));
            }
            out.clear();
        }
        if let Some(d) = down {
            // Report everything unanswered as lost, close, and reopen later.
            s.link.reconnect(now);
            while let Some(e) = s.link.next_event() {
                if let LinkEvent::Lost { command, .. } = e {
                    if !is_poll(&command) {
                        let _ = ev.send(McuEvent::Lost(command));
                    }
                }
            }
            lose_pending(&mut pending, &ev);
            say_down(d, &mut up, &mut printed_down);
            let _ = ev.send(McuEvent::Down(d));
            session = None;
            next_open = Instant::now() + Duration::from_millis(cfg.reopen_interval_ms);
        }
    }
}

/// Polls are the thread's own commands (a user's GetStatus is answered as an Answer too,
/// but the thread cannot tell them apart: all GetStatus/GetPosition are polls here).
/// Whether a `Queued` answer to a `QueueStep` on `queued_axis` can be true: it names that
/// axis and no more free slots than the queue has (all of them free is an answer: a late
/// segment leaves the queue at once).
pub(crate) fn queued_answer_is_consistent(queued_axis: u8, answer_axis: u8, free_slots: u8) -> bool {
    answer_axis == queued_axis && free_slots <= QUEUE_CAPACITY
}

fn is_poll(c: &Command) -> bool {
    matches!(c, Command::GetStatus | Command::GetPosition)
}

#[cfg(test)]
mod tests {
    use super::*;
    use cbrc_mcu_proto::frame::{Decoder, Frame};

    /// A misbehaving MCU on a pty: answers each frame's command with `answer`; counts the
    /// frames and bytes it received. Stopped and its pty closed on drop.
    struct FakeMcu {
        path: String,
        stop: Arc<AtomicBool>,
        frames: Arc<AtomicU64>,
        bytes: Arc<AtomicU64>,
        handle: Option<JoinHandle<()>>,
    }

    impl FakeMcu {
        fn start(mut answer: impl FnMut(Command) -> Response + Send + 'static) -> FakeMcu {
            use serialport::SerialPort;
            let (mut master, slave) = serialport::TTYPort::pair().expect("pty pair");
            let path = slave.name().expect("pty name");
            master.set_timeout(Duration::from_millis(2)).unwrap();
            let stop = Arc::new(AtomicBool::new(false));
            let frames = Arc::new(AtomicU64::new(0));
            let bytes = Arc::new(AtomicU64::new(0));
            let (st, fr, by) = (stop.clone(), frames.clone(), bytes.clone());
            let handle = std::thread::spawn(move || {
                let _slave = slave;
                let mut dec = Decoder::new();
                let mut buf = [0u8; 512];
                while !st.load(Ordering::Relaxed) {
                    let n = match master.read(&mut buf) {
                        Ok(n) => n,
                        Err(_) => continue,
                    };
                    by.fetch_add(n as u64, Ordering::Relaxed);
                    for f in dec.feed_collect(&buf[..n]).into_iter().flatten() {
                        fr.fetch_add(1, Ordering::Relaxed);
                        if let Ok(c) = Command::decode(f.payload()) {
                            let r = answer(c);
                            let _ = master.write_all(&Frame::new(f.seq, &r.to_payload()).unwrap().to_bytes());
                        }
                    }
                }
            });
            FakeMcu { path, stop, frames, bytes, handle: Some(handle) }
        }
    }

    impl Drop for FakeMcu {
        fn drop(&mut self) {
            self.stop.store(true, Ordering::Relaxed);
            if let Some(h) = self.handle.take() {
                let _ = h.join();
            }
        }
    }

    /// The I/O thread's events against `mcu` for `for_ms`.
    fn events(mcu: &FakeMcu, cfg: impl FnOnce(&mut McuIoConfig), for_ms: u64) -> Vec<McuEvent> {
        let mut c = McuIoConfig::new(&mcu.path, cbrc_mcu_proto::BAUD);
        cfg(&mut c);
        let io = McuIo::start(c).unwrap();
        let end = Instant::now() + Duration::from_millis(for_ms);
        let mut ev = Vec::new();
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            if let Some(e) = io.event_timeout(left) {
                ev.push(e);
            }
        }
        ev
    }

    pub(crate) fn identify() -> IdentifyInfo {
        IdentifyInfo {
            protocol_version: PROTOCOL_VERSION,
            build: 1,
            clock_hz: CLOCK_HZ,
            queue_capacity: QUEUE_CAPACITY,
            watchdog_ms: cbrc_mcu_proto::WATCHDOG_MS,
            step_mode: 2,
            axes: AXES as u8,
        }
    }

    #[test]
    fn an_mcu_answering_identify_wrongly_is_retried_paced_and_the_link_goes_down_saying_so() {
        // It answered every Identify with Done: the thread sent 45069 Identify frames in 3 s
        // (150 kB/s on a 25 kB/s line), never went down and never faulted.
        let mcu = FakeMcu::start(|_| Response::Done { clock_ticks: 0 });
        let ev = events(&mcu, |_| {}, 2000);
        let (frames, bytes) = (mcu.frames.load(Ordering::Relaxed), mcu.bytes.load(Ordering::Relaxed));
        // One Identify per 40 ms retransmit timeout, 9 per attempt, an attempt per ~0.86 s.
        assert!(frames <= 40, "{frames} frames ({bytes} bytes) in 2 s");
        assert!(bytes < 2 * 25_000 / 10, "{bytes} bytes in 2 s: over a tenth of the line");
        assert!(!ev.iter().any(|e| matches!(e, McuEvent::Connected(_))), "{ev:?}");
        let down = ev.iter().find_map(|e| match e {
            McuEvent::Down(d) => Some(*d),
            _ => None,
        });
        let Some(d @ LinkDown::WrongAnswer { command: "Identify", answered: "Done", .. }) = down else {
            panic!("no link down naming the wrong answer: {ev:?}")
        };
        let text = d.describe(Path::new(&mcu.path), false);
        assert!(text.contains("answered Identify with Done"), "{text}");
    }

    #[test]
    fn an_identify_contradicting_the_protocol_or_the_configuration_refuses_the_link_naming_the_field() {
        // It was taken: "MCU link up ... queue 0", and the HAL went on.
        type Change = fn(&mut IdentifyInfo);
        let cases: [(Change, &str); 5] = [
            (|i| i.clock_hz = 16_000_000, "identifies with clock_hz 16000000, expected 2000000 (protocol 3"),
            (|i| i.queue_capacity = 0, "identifies with queue_capacity 0, expected 16 (protocol 3"),
            (
                |i| i.step_mode = 1,
                "identifies with step_mode 1 (full steps), expected 2 (half steps), as the configuration's",
            ),
            (|i| i.axes = 3, "identifies with axes 3, expected 2 (protocol 3)"),
            (|i| i.watchdog_ms = 0, "identifies with watchdog_ms 0, expected 250"),
        ];
        for (change, want) in cases {
            let mut info = identify();
            change(&mut info);
            let mcu = FakeMcu::start(move |c| match c {
                Command::Identify { .. } => Response::Identify(info),
                _ => Response::Done { clock_ticks: 0 },
            });
            let ev = events(&mcu, |c| c.step_mode = Some(2), 300);
            assert!(!ev.iter().any(|e| matches!(e, McuEvent::Connected(_))), "{want}: {ev:?}");
            let Some(McuEvent::Down(d @ LinkDown::Identify { .. })) = ev.first() else { panic!("{want}: {ev:?}") };
            let text = d.describe(Path::new(&mcu.path), false);
            assert!(text.contains(want) && text.contains("link refused"), "{text}");
        }
        // Unconfigured step mode: 1 and 2 are taken, others not.
        let mut i = identify();
        assert_eq!(check_identify(&i, None), Ok(()));
        i.step_mode = 1;
        assert_eq!(check_identify(&i, None), Ok(()));
        i.step_mode = 4;
        let d = check_identify(&i, None).unwrap_err();
        assert!(d.describe(Path::new("/p"), false).contains("step_mode 4, expected 1 (full steps) or 2 (half steps)"));
        // A valid one connects.
        let mcu = FakeMcu::start(|c| match c {
            Command::Identify { .. } => Response::Identify(identify()),
            _ => Response::Done { clock_ticks: 0 },
        });
        let ev = events(&mcu, |c| c.step_mode = Some(2), 200);
        assert!(matches!(ev.first(), Some(McuEvent::Connected(_))), "{ev:?}");
    }

    #[test]
    fn an_mcu_that_naks_every_frame_is_said_to_refuse_them() {
        let mut synced = false;
        let mcu = FakeMcu::start(move |c| match c {
            Command::Identify { .. } if !synced => {
                synced = true;
                Response::Identify(identify())
            }
            _ => Response::Nak { expected_seq: 3 },
        });
        let ev = events(&mcu, |_| {}, 1200);
        let down = ev.iter().find_map(|e| match e {
            McuEvent::Down(d) => Some(*d),
            _ => None,
        });
        let Some(d @ LinkDown::Naked { expected_seq: 3, .. }) = down else { panic!("{ev:?}") };
        let text = d.describe(Path::new(&mcu.path), true);
        assert!(text.contains("refused every frame with Nak") && !text.contains("no answer"), "{text}");
    }
}
