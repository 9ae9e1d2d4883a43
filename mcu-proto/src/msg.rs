//! The messages: host commands and MCU responses, each one frame's payload, little-endian.
//! The first payload byte is the message id (commands `0x01..`, responses `0x81..`); the byte
//! layout and units of every message are in `docs/protocol.md`.

use crate::frame::MAX_PAYLOAD;

/// Number of stepper axes.
pub const AXES: usize = 2;

/// A payload that does not decode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum MsgError {
    /// The payload is empty (every message has an id byte).
    #[error("empty payload: every message starts with its id byte")]
    Empty,
    /// No message has this id.
    #[error("unknown message id {id:#04x}")]
    UnknownId { id: u8 },
    /// The payload length does not match the message.
    #[error("message {id:#04x} needs {expected} payload bytes, got {got}")]
    BadLength { id: u8, expected: usize, got: usize },
    /// A field value is out of range.
    #[error("message {id:#04x}: field {field} = {value} out of range ({allowed})")]
    BadField { id: u8, field: &'static str, value: i64, allowed: &'static str },
}

/// Why the MCU refused a command (it was received and counted as executed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum RejectReason {
    /// The axis's segment queue is full.
    QueueFull = 1,
    /// The axis index is not 0 or 1.
    BadAxis = 2,
    /// Steps are refused while the motors are disabled.
    NotEnabled = 3,
    /// A fault (watchdog, e-stop) is latched: send Reset first.
    FaultLatched = 4,
    /// The command id is unknown to the firmware.
    UnknownCommand = 5,
    /// The payload length is wrong for the command.
    BadLength = 6,
    /// A field is out of range (interval 0, count 0, interval after adds ≤ 0).
    BadArgument = 7,
    /// The step clock can only be set while the axis is idle with an empty queue.
    Busy = 8,
}

impl RejectReason {
    /// The reason from its wire code.
    pub fn from_code(code: u8) -> Option<Self> {
        use RejectReason::*;
        Some(match code {
            1 => QueueFull,
            2 => BadAxis,
            3 => NotEnabled,
            4 => FaultLatched,
            5 => UnknownCommand,
            6 => BadLength,
            7 => BadArgument,
            8 => Busy,
            _ => return None,
        })
    }
}

/// Status flag bits (`Status::flags`).
pub mod flags {
    /// The motor coils are energized.
    pub const ENABLED: u8 = 1;
    /// Axis 0 is executing a segment.
    pub const AXIS0_MOVING: u8 = 2;
    /// Axis 1 is executing a segment.
    pub const AXIS1_MOVING: u8 = 4;
    /// The step counters were set by `SetPosition` since the MCU booted: they count in the
    /// host's frame (absolute steps), and a host that connects later may take them as the
    /// motors' position. Cleared only by a boot (a reset of the MCU zeroes the counters).
    pub const POSITION_SET: u8 = 8;
}

/// Latched fault bits (`Status::faults`), cleared by `Reset`.
pub mod faults {
    /// No valid command for the watchdog timeout while enabled: the motors were stopped.
    pub const WATCHDOG: u8 = 1;
    /// An e-stop was commanded.
    pub const ESTOP: u8 = 2;
    /// The UART receive buffer overflowed (bytes were lost).
    pub const RX_OVERFLOW: u8 = 4;
    /// A step ran later than the protocol's tolerance.
    pub const STEP_LATE: u8 = 8;
    /// A step came more than 1 ms late (steps faster than the firmware can run): the queues
    /// were cleared; Enable and QueueStep are refused until Reset.
    pub const OVERRUN: u8 = 16;
}

/// One step segment: `count` steps, the first `interval_ticks` after the axis's previous step
/// (or its step clock), each following interval `add_ticks` longer than the one before.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    pub axis: u8,
    /// `true`: steps count up.
    pub dir_positive: bool,
    pub interval_ticks: u32,
    pub count: u16,
    pub add_ticks: i16,
}

/// A host → MCU command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// Protocol version, build, clock; `resync` re-bases the sequence numbers (connect).
    Identify { resync: bool },
    /// The MCU clock now.
    GetClock,
    /// Flags, faults, free queue slots, error counters.
    GetStatus,
    /// Step positions of both axes.
    GetPosition,
    /// Energize the coils (refused while a fault is latched).
    Enable,
    /// Finish nothing: clears the queues and de-energizes the coils.
    Disable,
    /// Stop at once: clears the queues, de-energizes, latches `ESTOP`.
    EStop,
    /// Clears latched faults and the queues; motors stay disabled; positions kept.
    Reset,
    /// Sets an idle axis's step clock (the time the next segment's intervals count from).
    SetStepClock { axis: u8, clock_ticks: u32 },
    /// Queues a segment.
    QueueStep(Segment),
    /// Sets both axes' step counters (absolute steps, the host's frame) and the status flag
    /// `POSITION_SET`; refused (`Busy`) unless both axes are idle with empty queues.
    SetPosition { steps: [i32; AXES] },
}

/// Identification of the firmware.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IdentifyInfo {
    pub protocol_version: u16,
    pub build: u32,
    pub clock_hz: u32,
    pub queue_capacity: u8,
    pub watchdog_ms: u16,
    /// 1: full steps, 2: half steps.
    pub step_mode: u8,
    pub axes: u8,
}

/// The MCU's status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StatusInfo {
    pub clock_ticks: u32,
    pub flags: u8,
    pub faults: u8,
    pub queue_free: [u8; AXES],
    /// Frames rejected by the MCU's decoder (length or CRC), wrapping.
    pub rx_errors: u16,
    /// Steps executed later than the tolerance, wrapping.
    pub late_steps: u16,
}

/// An MCU → host response.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Response {
    Identify(IdentifyInfo),
    /// A command without data was executed at `clock_ticks`.
    Done {
        clock_ticks: u32,
    },
    /// A segment was queued; `free_slots` remain on its axis. `start_delay_ticks` is 0 unless
    /// the segment reached an idle axis after its first step was due by more than
    /// [`crate::STEP_TOLERANCE_TICKS`]: then its first step (and so every later step of the axis)
    /// was moved that many ticks later, to [`crate::LATE_START_TICKS`] after the command.
    Queued {
        axis: u8,
        free_slots: u8,
        start_delay_ticks: u32,
    },
    Clock {
        clock_ticks: u32,
    },
    Status(StatusInfo),
    Position {
        clock_ticks: u32,
        steps: [i32; AXES],
    },
    /// The frame's sequence number was not the next one; `expected_seq` is.
    Nak {
        expected_seq: u8,
    },
    /// The MCU has (re)started and waits for `Identify { resync: true }`.
    Unsynced,
    /// The command `command_id` was refused.
    Rejected {
        command_id: u8,
        reason: u8,
    },
}

struct W {
    buf: [u8; MAX_PAYLOAD],
    n: usize,
}

impl W {
    fn new(id: u8) -> Self {
        let mut buf = [0; MAX_PAYLOAD];
        buf[0] = id;
        Self { buf, n: 1 }
    }
    fn put(mut self, bytes: &[u8]) -> Self {
        self.buf[self.n..self.n + bytes.len()].copy_from_slice(bytes);
        self.n += bytes.len();
        self
    }
    fn done(self, out: &mut [u8; MAX_PAYLOAD]) -> usize {
        *out = self.buf;
        self.n
    }
}

struct R<'a> {
    p: &'a [u8],
    at: usize,
}

impl<'a> R<'a> {
    fn new(p: &'a [u8], expected: usize) -> Result<Self, MsgError> {
        if p.len() != expected {
            return Err(MsgError::BadLength { id: p[0], expected, got: p.len() });
        }
        Ok(Self { p, at: 1 })
    }
    fn u8(&mut self) -> u8 {
        self.at += 1;
        self.p[self.at - 1]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes([self.u8(), self.u8(), self.u8(), self.u8()])
    }
}

impl Command {
    /// The message's name, as in `docs/protocol.md`.
    pub fn name(&self) -> &'static str {
        match self {
            Command::Identify { .. } => "Identify",
            Command::GetClock => "GetClock",
            Command::GetStatus => "GetStatus",
            Command::GetPosition => "GetPosition",
            Command::Enable => "Enable",
            Command::Disable => "Disable",
            Command::EStop => "EStop",
            Command::Reset => "Reset",
            Command::SetStepClock { .. } => "SetStepClock",
            Command::QueueStep(_) => "QueueStep",
            Command::SetPosition { .. } => "SetPosition",
        }
    }

    /// The message id.
    pub fn id(&self) -> u8 {
        match self {
            Command::Identify { .. } => 0x01,
            Command::GetClock => 0x02,
            Command::GetStatus => 0x03,
            Command::GetPosition => 0x04,
            Command::Enable => 0x05,
            Command::Disable => 0x06,
            Command::EStop => 0x07,
            Command::Reset => 0x08,
            Command::SetStepClock { .. } => 0x09,
            Command::QueueStep(_) => 0x0A,
            Command::SetPosition { .. } => 0x0B,
        }
    }

    /// Writes the payload; returns its length.
    pub fn encode(&self, out: &mut [u8; MAX_PAYLOAD]) -> usize {
        let w = W::new(self.id());
        match *self {
            Command::Identify { resync } => w.put(&[resync as u8]),
            Command::SetStepClock { axis, clock_ticks } => w.put(&[axis]).put(&clock_ticks.to_le_bytes()),
            Command::QueueStep(s) => w
                .put(&[s.axis, s.dir_positive as u8])
                .put(&s.interval_ticks.to_le_bytes())
                .put(&s.count.to_le_bytes())
                .put(&s.add_ticks.to_le_bytes()),
            Command::SetPosition { steps } => w.put(&steps[0].to_le_bytes()).put(&steps[1].to_le_bytes()),
            _ => w,
        }
        .done(out)
    }

    /// The payload as a vector.
    pub fn to_payload(&self) -> Vec<u8> {
        let mut b = [0; MAX_PAYLOAD];
        let n = self.encode(&mut b);
        b[..n].to_vec()
    }

    /// Decodes a payload (the MCU side; field ranges are the MCU's to check and reject).
    pub fn decode(p: &[u8]) -> Result<Self, MsgError> {
        let id = *p.first().ok_or(MsgError::Empty)?;
        Ok(match id {
            0x01 => {
                let mut r = R::new(p, 2)?;
                let v = r.u8();
                if v > 1 {
                    return Err(MsgError::BadField { id, field: "resync", value: v as i64, allowed: "0 or 1" });
                }
                Command::Identify { resync: v == 1 }
            }
            0x02..=0x08 => {
                R::new(p, 1)?;
                match id {
                    0x02 => Command::GetClock,
                    0x03 => Command::GetStatus,
                    0x04 => Command::GetPosition,
                    0x05 => Command::Enable,
                    0x06 => Command::Disable,
                    0x07 => Command::EStop,
                    _ => Command::Reset,
                }
            }
            0x09 => {
                let mut r = R::new(p, 6)?;
                Command::SetStepClock { axis: r.u8(), clock_ticks: r.u32() }
            }
            0x0A => {
                let mut r = R::new(p, 11)?;
                let axis = r.u8();
                let dir = r.u8();
                if dir > 1 {
                    return Err(MsgError::BadField { id, field: "dir", value: dir as i64, allowed: "0 or 1" });
                }
                Command::QueueStep(Segment {
                    axis,
                    dir_positive: dir == 1,
                    interval_ticks: r.u32(),
                    count: r.u16(),
                    add_ticks: r.u16() as i16,
                })
            }
            0x0B => {
                let mut r = R::new(p, 9)?;
                Command::SetPosition { steps: [r.u32() as i32, r.u32() as i32] }
            }
            _ => return Err(MsgError::UnknownId { id }),
        })
    }
}

impl Response {
    /// The message's name, as in `docs/protocol.md`.
    pub fn name(&self) -> &'static str {
        match self {
            Response::Identify(_) => "Identify",
            Response::Done { .. } => "Done",
            Response::Queued { .. } => "Queued",
            Response::Clock { .. } => "Clock",
            Response::Status(_) => "Status",
            Response::Position { .. } => "Position",
            Response::Nak { .. } => "Nak",
            Response::Unsynced => "Unsynced",
            Response::Rejected { .. } => "Rejected",
        }
    }

    /// The message id.
    pub fn id(&self) -> u8 {
        match self {
            Response::Identify(_) => 0x81,
            Response::Done { .. } => 0x82,
            Response::Queued { .. } => 0x83,
            Response::Clock { .. } => 0x84,
            Response::Status(_) => 0x85,
            Response::Position { .. } => 0x86,
            Response::Nak { .. } => 0x87,
            Response::Unsynced => 0x88,
            Response::Rejected { .. } => 0x89,
        }
    }

    /// The MCU clock the response was made at, where it carries one.
    pub fn clock_ticks(&self) -> Option<u32> {
        match *self {
            Response::Done { clock_ticks }
            | Response::Clock { clock_ticks }
            | Response::Position { clock_ticks, .. }
            | Response::Status(StatusInfo { clock_ticks, .. }) => Some(clock_ticks),
            _ => None,
        }
    }

    /// Writes the payload; returns its length.
    pub fn encode(&self, out: &mut [u8; MAX_PAYLOAD]) -> usize {
        let w = W::new(self.id());
        match *self {
            Response::Identify(i) => w
                .put(&i.protocol_version.to_le_bytes())
                .put(&i.build.to_le_bytes())
                .put(&i.clock_hz.to_le_bytes())
                .put(&[i.queue_capacity])
                .put(&i.watchdog_ms.to_le_bytes())
                .put(&[i.step_mode, i.axes]),
            Response::Done { clock_ticks } | Response::Clock { clock_ticks } => w.put(&clock_ticks.to_le_bytes()),
            Response::Queued { axis, free_slots, start_delay_ticks } => {
                w.put(&[axis, free_slots]).put(&start_delay_ticks.to_le_bytes())
            }
            Response::Status(s) => w
                .put(&s.clock_ticks.to_le_bytes())
                .put(&[s.flags, s.faults, s.queue_free[0], s.queue_free[1]])
                .put(&s.rx_errors.to_le_bytes())
                .put(&s.late_steps.to_le_bytes()),
            Response::Position { clock_ticks, steps } => {
                w.put(&clock_ticks.to_le_bytes()).put(&steps[0].to_le_bytes()).put(&steps[1].to_le_bytes())
            }
            Response::Nak { expected_seq } => w.put(&[expected_seq]),
            Response::Unsynced => w,
            Response::Rejected { command_id, reason } => w.put(&[command_id, reason]),
        }
        .done(out)
    }

    /// The payload as a vector.
    pub fn to_payload(&self) -> Vec<u8> {
        let mut b = [0; MAX_PAYLOAD];
        let n = self.encode(&mut b);
        b[..n].to_vec()
    }

    /// Decodes a payload.
    pub fn decode(p: &[u8]) -> Result<Self, MsgError> {
        let id = *p.first().ok_or(MsgError::Empty)?;
        Ok(match id {
            0x81 => {
                let mut r = R::new(p, 16)?;
                Response::Identify(IdentifyInfo {
                    protocol_version: r.u16(),
                    build: r.u32(),
                    clock_hz: r.u32(),
                    queue_capacity: r.u8(),
                    watchdog_ms: r.u16(),
                    step_mode: r.u8(),
                    axes: r.u8(),
                })
            }
            0x82 => Response::Done { clock_ticks: R::new(p, 5)?.u32() },
            0x83 => {
                let mut r = R::new(p, 7)?;
                Response::Queued { axis: r.u8(), free_slots: r.u8(), start_delay_ticks: r.u32() }
            }
            0x84 => Response::Clock { clock_ticks: R::new(p, 5)?.u32() },
            0x85 => {
                let mut r = R::new(p, 13)?;
                Response::Status(StatusInfo {
                    clock_ticks: r.u32(),
                    flags: r.u8(),
                    faults: r.u8(),
                    queue_free: [r.u8(), r.u8()],
                    rx_errors: r.u16(),
                    late_steps: r.u16(),
                })
            }
            0x86 => {
                let mut r = R::new(p, 13)?;
                Response::Position { clock_ticks: r.u32(), steps: [r.u32() as i32, r.u32() as i32] }
            }
            0x87 => Response::Nak { expected_seq: R::new(p, 2)?.u8() },
            0x88 => {
                R::new(p, 1)?;
                Response::Unsynced
            }
            0x89 => {
                let mut r = R::new(p, 3)?;
                Response::Rejected { command_id: r.u8(), reason: r.u8() }
            }
            _ => return Err(MsgError::UnknownId { id }),
        })
    }
}
