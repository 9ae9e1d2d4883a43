//! Lines to stderr that never block the thread that writes them.
//!
//! The HAL's control loop and its MCU I/O thread report rare events (state changes, faults,
//! the MCU link going up or down) on stderr; the estimator, the planner and the supervisor a
//! few more. `eprintln!` writes to the descriptor at once, and a write to a pipe nobody reads (a supervisor stopped in a debugger, `cbrc up 2>&1 | less` left
//! on its first page) blocks until the reader drains it: the loop stood still, the axes with it,
//! and the watchdogs fired. Here a line is formatted into a fixed buffer on the writer's stack
//! (no allocation), handed to a bounded, preallocated channel with `try_send` (no blocking), and
//! written by a thread of its own ([`StderrLogger`]), which may block as long as stderr wants.
//! A line that finds the channel full is dropped and counted; the logger says how many were
//! dropped when it can write again, so the reader knows lines are missing.
//!
//! The line's text is cut at [`LINE_BYTES`] (at a character boundary, marked with `…`).
//!
//! Stderr is one per process, and so is its logger: [`StderrLogger::start`] installs it for the
//! process, and [`say`] (the [`crate::say!`] macro) queues on it from any thread; before a
//! logger is installed (a library user, a test) `say` writes directly, as `eprintln!` would.

use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};
use std::fmt;
use std::io::Write;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

/// Bytes of one line's text (a line longer is cut, marked with `…`).
pub const LINE_BYTES: usize = 480;
/// Lines the channel holds while stderr is not being read (more are dropped and counted). A
/// state change or a fault is a line; a minute of an MCU link that keeps failing is a few.
pub const QUEUE_LINES: usize = 64;
/// The cut mark.
const CUT_MARK: &str = "…";

/// One line's text, formatted in place.
#[derive(Clone, Copy)]
pub struct Line {
    bytes: [u8; LINE_BYTES],
    len: usize,
    cut: bool,
}

impl Line {
    /// `args` formatted, cut at [`LINE_BYTES`] less the cut mark if longer.
    pub fn format(args: fmt::Arguments<'_>) -> Line {
        let mut l = Line { bytes: [0; LINE_BYTES], len: 0, cut: false };
        let _ = fmt::write(&mut l, args);
        if l.cut {
            let m = CUT_MARK.as_bytes();
            l.bytes[l.len..l.len + m.len()].copy_from_slice(m);
            l.len += m.len();
        }
        l
    }

    /// The text (whole characters only).
    pub fn text(&self) -> &str {
        std::str::from_utf8(&self.bytes[..self.len]).unwrap_or("")
    }
}

impl fmt::Write for Line {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        if self.cut {
            return Ok(());
        }
        let room = LINE_BYTES - CUT_MARK.len() - self.len;
        let mut n = s.len().min(room);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.bytes[self.len..self.len + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len += n;
        self.cut = n < s.len();
        Ok(())
    }
}

/// The writing end: cheap to clone, one per thread that reports.
#[derive(Clone)]
pub struct LogSender {
    tx: Sender<Line>,
    counts: Arc<Counts>,
}

/// What happened to the lines.
#[derive(Default)]
struct Counts {
    queued: AtomicU64,
    written: AtomicU64,
    dropped: AtomicU64,
}

impl LogSender {
    /// Queues `args` as a line (a newline is added), without allocating or blocking; a line
    /// that finds the queue full (or the logger gone) is counted as dropped.
    pub fn line(&self, args: fmt::Arguments<'_>) {
        // Counted before the send, so that a flush never sees more written than queued.
        self.counts.queued.fetch_add(1, Ordering::SeqCst);
        match self.tx.try_send(Line::format(args)) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {
                self.counts.queued.fetch_sub(1, Ordering::SeqCst);
                self.counts.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Lines dropped so far (the queue was full).
    pub fn dropped(&self) -> u64 {
        self.counts.dropped.load(Ordering::Relaxed)
    }
}

/// The process's logger, once [`StderrLogger::start`] has run.
static PROCESS_LOG: OnceLock<LogSender> = OnceLock::new();

/// Writes a line to stderr through the process's logger (queued, never blocking, counted when
/// dropped), or directly when no logger has been started.
pub fn say(args: fmt::Arguments<'_>) {
    match PROCESS_LOG.get() {
        Some(log) => log.line(args),
        None => {
            let _ = writeln!(std::io::stderr(), "{args}");
        }
    }
}

/// [`say`] with `format!` arguments: `say!("cbrc-hal: {} -> {}", a, b)`.
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::stderr_log::say(format_args!($($arg)*))
    };
}

/// The longest wait at exit for the logger to write its last lines (a stderr that is not being
/// read loses them instead of holding the exit).
pub const EXIT_FLUSH: Duration = Duration::from_secs(2);

/// Runs a process's `main` with its stderr logger (started before, flushed after for at most
/// [`EXIT_FLUSH`]), so that every line the process says goes through it, in order.
pub fn with_logger<T>(name: &'static str, main: impl FnOnce() -> T) -> T {
    let logger = StderrLogger::start(name);
    if let Err(e) = &logger {
        let _ = writeln!(std::io::stderr(), "{name}: cannot start the stderr logger ({e}): lines are written directly");
    }
    let out = main();
    if let Ok(l) = logger {
        let _ = l.flush(EXIT_FLUSH);
    }
    out
}

/// The thread that writes the queued lines to stderr.
pub struct StderrLogger {
    sender: LogSender,
}

impl StderrLogger {
    /// Starts the writing thread and makes it the process's ([`say`]); `name` prefixes its own
    /// line about dropped lines. A second logger in one process is refused.
    pub fn start(name: &'static str) -> std::io::Result<StderrLogger> {
        if PROCESS_LOG.get().is_some() {
            return Err(std::io::Error::other("a stderr logger already runs in this process"));
        }
        let (tx, rx) = bounded::<Line>(QUEUE_LINES);
        let counts = Arc::new(Counts::default());
        let c = counts.clone();
        std::thread::Builder::new().name(format!("{name}-stderr")).spawn(move || write_lines(name, &rx, &c))?;
        let sender = LogSender { tx, counts };
        let _ = PROCESS_LOG.set(sender.clone());
        Ok(StderrLogger { sender })
    }

    /// Waits at most `timeout` for the thread to have written what is queued so far. `false`
    /// when it did not in time (stderr is still not being read): the lines left are lost at exit.
    pub fn flush(&self, timeout: Duration) -> bool {
        let c = &self.sender.counts;
        let t0 = std::time::Instant::now();
        while c.written.load(Ordering::SeqCst) < c.queued.load(Ordering::SeqCst) {
            if t0.elapsed() >= timeout {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        true
    }
}

/// The logger thread: writes each line as it comes, then (once it can write again) how many
/// were dropped meanwhile.
fn write_lines(name: &str, rx: &Receiver<Line>, c: &Counts) {
    let mut reported = 0u64;
    for line in rx.iter() {
        let mut err = std::io::stderr().lock();
        let _ = writeln!(err, "{}", line.text());
        let dropped = c.dropped.load(Ordering::Relaxed);
        if dropped > reported {
            let _ = writeln!(err, "{name}: {} stderr line(s) dropped: stderr was not being read", dropped - reported);
            reported = dropped;
        }
        drop(err);
        c.written.fetch_add(1, Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_line_is_cut_at_a_character_boundary_and_marked() {
        let long = "é".repeat(LINE_BYTES);
        let l = Line::format(format_args!("x{long}"));
        assert!(l.text().len() <= LINE_BYTES);
        assert!(l.text().ends_with(CUT_MARK), "{}", l.text());
        assert!(l.text().starts_with("xé"));
        let short = Line::format(format_args!("a {} b", 3));
        assert_eq!(short.text(), "a 3 b");
    }

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_blocking() {
        // A sender whose receiver is never drained: the queue fills, then lines are dropped.
        let (tx, _rx) = bounded::<Line>(QUEUE_LINES);
        let s = LogSender { tx, counts: Arc::new(Counts::default()) };
        for i in 0..QUEUE_LINES + 10 {
            s.line(format_args!("line {i}"));
        }
        assert_eq!(s.dropped(), 10);
    }
}
