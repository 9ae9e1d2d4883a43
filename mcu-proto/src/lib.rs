//! The host ⇄ MCU protocol of cbrc, version [`PROTOCOL_VERSION`] (`docs/protocol.md` is the spec).
//!
//! - [`crc`] — CRC-16/CCITT-FALSE.
//! - [`frame`] — the frame layout and the streaming decoder that resynchronizes after garbage.
//! - [`msg`] — the commands and responses, their byte layouts.
//! - [`link`] — the host side: sequence numbers, window, acks, retransmission, connect.
//! - [`device`] — the MCU side of the link (sequence check, response cache), as the firmware does it.
//! - [`stepper`] — the MCU's step queues in ticks (Klipper's interval, count, add).
//! - [`clock`] — the host's estimate of the MCU clock (offset and drift).
//!
//! Everything here is pure logic: bytes in, bytes out, time passed in. No I/O, no threads.

pub mod clock;
pub mod crc;
pub mod device;
pub mod frame;
pub mod link;
pub mod msg;
pub mod stepper;

/// The protocol version carried by `Identify`.
pub const PROTOCOL_VERSION: u16 = 3;
/// The MCU clock the step times count in (Hz): Timer1 of a 16 MHz ATmega328P with prescaler 8.
pub const CLOCK_HZ: u32 = 2_000_000;
/// The UART's baud rate.
pub const BAUD: u32 = 250_000;
/// Unacknowledged frames the host may have in flight.
pub const WINDOW_FRAMES: usize = 4;
/// Unacknowledged bytes the host may have in flight: less than the MCU's 64-byte receive ring.
pub const WINDOW_BYTES: usize = 63;
/// The MCU's receive ring (bytes), as the UNO's.
pub const MCU_RX_BUFFER_BYTES: usize = 64;
/// Responses the MCU keeps for retransmitted commands (≥ [`WINDOW_FRAMES`]).
pub const RESPONSE_CACHE: usize = 8;
/// Segments each axis's queue holds.
pub const QUEUE_CAPACITY: u8 = 16;
/// Without a valid frame for this long while enabled, the MCU stops and disables the motors.
pub const WATCHDOG_MS: u16 = 250;
/// A step runs at most this many ticks (100 µs) after its scheduled time at rates up to the
/// documented maximum; later steps are counted as late.
pub const STEP_TOLERANCE_TICKS: u32 = 200;
/// A segment that reaches an idle axis after its first step was due by more than
/// [`STEP_TOLERANCE_TICKS`] starts this many ticks after the command instead (no burst of
/// catch-up steps); `Queued` reports the delay.
pub const LATE_START_TICKS: u32 = 48;
/// The shortest step interval the firmware accepts (ticks; 10 kHz per axis).
pub const MIN_INTERVAL_TICKS: u32 = 200;
