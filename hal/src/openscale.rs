//! The OpenScale reader: parses the SparkFun OpenScale board's output (firmware 1.2, NOTES.md):
//! a banner ending in `Readings:`, then lines `millis,weight,unit,[raw,]localC,remoteC,` with
//! CRLF, every field comma-terminated, units `lbs` or `kg`. The weight becomes a tension with the
//! configured tare and scale. Malformed lines are counted and skipped; so is a reading whose
//! tension is not finite (a huge weight times the scale overflows to infinity). Every byte and
//! every line that is not a reading (banner lines included) is counted too, and the last such
//! line kept, shown safely ([`shown_line`]) with why it is no reading: a board that sends lines
//! in another format (its timestamp off, say) or bytes without line ends is told from a silent
//! one ([`EXPECTED_FORMAT`]). (Lines before the banner's `Readings:` counted as banner lines, so
//! a board powered before the HAL opened its port, its banner long gone, was reported silent.)
//!
//! The reader never writes to the board: a stray `x` opens its menu and stops the stream, so
//! [`OpenScaleReader`] opens the port and only reads. A port that fails (the board unplugged,
//! a pty closed) is closed and reopened by path every [`REOPEN_INTERVAL_MS`], as the MCU's I/O
//! thread does for its port: a board that comes back at the same path is read again, and the
//! reader's state ([`OpenScaleReader::port_open`], [`OpenScaleReader::port_failures`],
//! [`OpenScaleReader::malformed`]) says what happened to a board that went quiet.

use crossbeam_channel::{bounded, Receiver, Sender};
use std::io::{ErrorKind, Read};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// Newtons per kilogram-force.
pub const N_PER_KG: f64 = 9.80665;
/// Newtons per pound-force.
pub const N_PER_LB: f64 = 4.448_221_615_260_5;
/// The longest line accepted (bytes); longer ones are malformed.
pub const MAX_LINE: usize = 160;
/// Between two attempts to reopen a failed board's port (ms).
pub const REOPEN_INTERVAL_MS: u64 = 500;

/// The line format the reader takes, and the OpenScale settings that give it (for messages).
pub const EXPECTED_FORMAT: &str = "`millis,weight,unit,[raw,]localC,remoteC,` (OpenScale defaults: Timestamp on, kg \
    or lbs, 9600 baud; its menu: `x` from a terminal, cbrc-hal stopped)";

/// The most bytes of a line [`shown_line`] shows.
pub const SHOWN_LINE_BYTES: usize = 48;

/// `line` as a message may show it: printable ASCII as it is, other bytes as `\xNN`, cut after
/// [`SHOWN_LINE_BYTES`] bytes (marked `…`).
pub fn shown_line(line: &[u8]) -> String {
    let mut out = String::new();
    for &b in line.iter().take(SHOWN_LINE_BYTES) {
        match b {
            b' '..=b'~' => out.push(b as char),
            _ => out.push_str(&format!("\\x{b:02x}")),
        }
    }
    if line.len() > SHOWN_LINE_BYTES {
        out.push('…');
    }
    out
}

/// The unit the board prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    Kg,
    Lbs,
}

/// Calibration: `tension_n = (weight − tare) · scale_n_per_unit`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// The board's reading with the cable unloaded (board units).
    pub tare: f64,
    /// Newtons per board unit; `None`: the unit's weight (9.80665 N/kg, 4.4482 N/lb).
    pub scale_n_per_unit: Option<f64>,
}

impl Default for Calibration {
    fn default() -> Self {
        Self { tare: 0.0, scale_n_per_unit: None }
    }
}

/// A calibration that is not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("load-cell tare {0} is not finite")]
    Tare(f64),
    #[error("load-cell scale {0} N per unit out of range: allowed finite and non-zero")]
    Scale(f64),
}

impl LineError {
    /// Why the line is no reading, without the line itself.
    pub fn reason(&self) -> String {
        match self {
            LineError::FieldCount { line, fields } => {
                // `weight,unit,...`: the board prints no timestamp.
                let no_millis = matches!(line.split(',').nth(1).map(str::trim), Some("kg" | "lbs"));
                let hint = if no_millis { ", the weight first: its Timestamp is off?" } else { "" };
                format!("{fields} fields, expected 5 or 6{hint}")
            }
            LineError::Field { field, value, expected, .. } => {
                format!("field {field} = \"{}\" is not {expected}", shown_line(value.as_bytes()))
            }
            LineError::TooLong { max } => format!("longer than {max} bytes"),
        }
    }
}

impl Calibration {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        if !self.tare.is_finite() {
            return Err(CalibrationError::Tare(self.tare));
        }
        if let Some(s) = self.scale_n_per_unit {
            if !s.is_finite() || s == 0.0 {
                return Err(CalibrationError::Scale(s));
            }
        }
        Ok(())
    }
}

/// One reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The board's clock (ms since its reset).
    pub millis: u64,
    pub weight: f64,
    pub unit: Unit,
    pub raw: Option<i64>,
    pub local_c: f64,
    pub remote_c: f64,
    /// The calibrated tension (N).
    pub tension_n: f64,
}

/// Why a line is not a reading.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LineError {
    #[error("OpenScale line {line:?}: {fields} comma-terminated fields, expected 5 or 6")]
    FieldCount { line: String, fields: usize },
    #[error("OpenScale line {line:?}: field {field} = {value:?} is not {expected}")]
    Field { line: String, field: &'static str, value: String, expected: &'static str },
    #[error("OpenScale line of more than {max} bytes")]
    TooLong { max: usize },
}

/// Parses one line (without CRLF) with the calibration.
pub fn parse_line(line: &str, cal: &Calibration) -> Result<Reading, LineError> {
    let Some(body) = line.strip_suffix(',') else {
        return Err(LineError::FieldCount { line: line.into(), fields: 0 });
    };
    let f: Vec<&str> = body.split(',').collect();
    if f.len() != 5 && f.len() != 6 {
        return Err(LineError::FieldCount { line: line.into(), fields: f.len() });
    }
    let bad = |field: &'static str, value: &str, expected: &'static str| LineError::Field {
        line: line.into(),
        field,
        value: value.into(),
        expected,
    };
    let num = |field: &'static str, v: &str| -> Result<f64, LineError> {
        v.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| bad(field, v, "a finite number"))
    };
    let millis = f[0].trim().parse::<u64>().map_err(|_| bad("millis", f[0], "a whole number of ms"))?;
    let weight = num("weight", f[1])?;
    let unit = match f[2].trim() {
        "kg" => Unit::Kg,
        "lbs" => Unit::Lbs,
        u => return Err(bad("unit", u, "kg or lbs")),
    };
    let (raw, t) = if f.len() == 6 {
        (Some(f[3].trim().parse::<i64>().map_err(|_| bad("raw", f[3], "an integer count"))?), 4)
    } else {
        (None, 3)
    };
    let local_c = num("localC", f[t])?;
    let remote_c = num("remoteC", f[t + 1])?;
    let scale = cal.scale_n_per_unit.unwrap_or(match unit {
        Unit::Kg => N_PER_KG,
        Unit::Lbs => N_PER_LB,
    });
    let tension_n = (weight - cal.tare) * scale;
    if !tension_n.is_finite() {
        return Err(bad("weight", f[1], "a weight whose calibrated tension is finite"));
    }
    Ok(Reading { millis, weight, unit, raw, local_c, remote_c, tension_n })
}

/// The streaming parser: bytes in, readings out.
#[derive(Debug, Clone)]
pub struct OpenScaleParser {
    cal: Calibration,
    line: Vec<u8>,
    overlong: bool,
    streaming: bool,
    /// Lines that were neither banner nor a reading.
    pub malformed: u64,
    /// Banner lines seen (before `Readings:`).
    pub banner_lines: u64,
    /// Readings parsed.
    pub readings: u64,
    /// Bytes fed.
    pub bytes: u64,
    /// Lines that were no reading, banner lines included.
    pub unparsed: u64,
    /// The last line that was no reading ([`shown_line`]) and why.
    pub last_unparsed: Option<(String, String)>,
}

impl OpenScaleParser {
    /// A parser with `cal`.
    pub fn new(cal: Calibration) -> Self {
        Self {
            cal,
            line: Vec::with_capacity(MAX_LINE),
            overlong: false,
            streaming: false,
            malformed: 0,
            banner_lines: 0,
            readings: 0,
            bytes: 0,
            unparsed: 0,
            last_unparsed: None,
        }
    }

    /// Whether the banner's `Readings:` (or a first good reading) has been seen.
    pub fn streaming(&self) -> bool {
        self.streaming
    }

    /// The port was reopened: a partial line is dropped and a banner is expected again (a board
    /// that comes back has rebooted); the counts are kept.
    pub fn restart(&mut self) {
        self.line.clear();
        self.overlong = false;
        self.streaming = false;
    }

    /// Feeds bytes; calls `out` for each reading.
    pub fn feed(&mut self, bytes: &[u8], mut out: impl FnMut(Reading)) {
        self.bytes += bytes.len() as u64;
        for &b in bytes {
            match b {
                b'\n' | b'\r' => {
                    if !self.line.is_empty() || self.overlong {
                        self.finish_line(&mut out);
                    }
                }
                _ if self.line.len() >= MAX_LINE => self.overlong = true,
                _ => self.line.push(b),
            }
        }
    }

    fn finish_line(&mut self, out: &mut impl FnMut(Reading)) {
        let overlong = std::mem::take(&mut self.overlong);
        let text = String::from_utf8_lossy(&self.line).into_owned();
        let shown = shown_line(&self.line);
        self.line.clear();
        if overlong {
            self.malformed += 1;
            self.unparsed += 1;
            self.last_unparsed = Some((shown, format!("longer than {MAX_LINE} bytes")));
            return;
        }
        if text.trim() == "Readings:" {
            self.streaming = true;
            self.banner_lines += 1;
            self.unparsed += 1;
            self.last_unparsed = Some((shown, "the banner's last line".into()));
            return;
        }
        match parse_line(text.trim(), &self.cal) {
            Ok(r) => {
                self.streaming = true;
                self.readings += 1;
                out(r)
            }
            Err(e) => {
                if self.streaming {
                    self.malformed += 1;
                } else {
                    self.banner_lines += 1;
                }
                self.unparsed += 1;
                self.last_unparsed = Some((shown, e.reason()));
            }
        }
    }
}

/// Reads a board on a serial port in its own thread; readings come through a bounded channel.
pub struct OpenScaleReader {
    rx: Receiver<Reading>,
    stop: Arc<AtomicBool>,
    shared: Arc<Shared>,
    port: PathBuf,
    handle: Option<JoinHandle<()>>,
}

/// What the reader thread tells its user.
#[derive(Debug, Default)]
struct Shared {
    malformed: AtomicU64,
    /// Bytes received, and lines that were no reading (the parser's counts).
    bytes: AtomicU64,
    unparsed: AtomicU64,
    /// The parser's last line that was no reading, and why (updated without ever blocking the
    /// reader: `try_lock`; read for messages only).
    last_unparsed: std::sync::Mutex<Option<(String, String)>>,
    /// Times the port failed (and was closed to be reopened).
    failures: AtomicU64,
    /// The port is closed after a failure, waiting to be reopened.
    closed: AtomicBool,
}

impl OpenScaleReader {
    /// Opens `port` at `baud` (the board's default is 9600) and starts reading.
    /// A port that is missing, not a character device or cannot be opened, and a baud rate
    /// outside [`crate::serial_backend::BAUD_MIN`] to [`crate::serial_backend::BAUD_MAX`], are
    /// errors.
    pub fn start(port: PathBuf, baud: u32, cal: Calibration) -> Result<Self, crate::openscale::OpenError> {
        cal.validate()?;
        if !(crate::serial_backend::BAUD_MIN..=crate::serial_backend::BAUD_MAX).contains(&baud) {
            return Err(OpenError::Baud { baud });
        }
        if let Err(e) = crate::serial_backend::check_port_path("load-cell", &port) {
            let reason = match e {
                crate::serial_backend::SerialError::Port { reason, .. } => reason,
                e => e.to_string(),
            };
            return Err(OpenError::Port { port, reason });
        }
        let p = serialport::new(port.to_string_lossy(), baud)
            .timeout(Duration::from_millis(20))
            .open()
            .map_err(|e| OpenError::Port { port: port.clone(), reason: e.to_string() })?;
        let (tx, rx) = bounded(1024);
        let stop = Arc::new(AtomicBool::new(false));
        let shared = Arc::new(Shared::default());
        let (s, m) = (stop.clone(), shared.clone());
        let path = port.clone();
        let handle = std::thread::Builder::new()
            .name("openscale".into())
            .spawn(move || read_loop(p, &path, baud, OpenScaleParser::new(cal), tx, s, m))
            .map_err(|e| OpenError::Port { port: port.clone(), reason: e.to_string() })?;
        Ok(Self { rx, stop, shared, port, handle: Some(handle) })
    }

    /// The next reading, without blocking.
    pub fn try_reading(&self) -> Option<Reading> {
        self.rx.try_recv().ok()
    }

    /// The next reading, waiting at most `timeout` (tests and tools).
    pub fn reading_timeout(&self, timeout: Duration) -> Option<Reading> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// Malformed lines so far.
    pub fn malformed(&self) -> u64 {
        self.shared.malformed.load(Ordering::Relaxed)
    }

    /// Bytes received so far.
    pub fn bytes(&self) -> u64 {
        self.shared.bytes.load(Ordering::Relaxed)
    }

    /// Lines that were no reading so far (banner lines included).
    pub fn unparsed(&self) -> u64 {
        self.shared.unparsed.load(Ordering::Relaxed)
    }

    /// The last line that was no reading, shown safely, and why (allocates: for messages).
    pub fn last_unparsed(&self) -> Option<(String, String)> {
        self.shared.last_unparsed.lock().ok()?.clone()
    }

    /// Whether the port is open (false: it failed and is being reopened).
    pub fn port_open(&self) -> bool {
        !self.shared.closed.load(Ordering::Relaxed)
    }

    /// How many times the port failed (and was closed to be reopened) so far.
    pub fn port_failures(&self) -> u64 {
        self.shared.failures.load(Ordering::Relaxed)
    }

    /// The board's port, as given.
    pub fn port(&self) -> &std::path::Path {
        &self.port
    }
}

impl Drop for OpenScaleReader {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// The reader could not start.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OpenError {
    #[error("cannot open the load-cell port {port}: {reason}")]
    Port { port: PathBuf, reason: String },
    #[error("load-cell baud rate {baud} is out of range: allowed {min} to {max}", min = crate::serial_backend::BAUD_MIN, max = crate::serial_backend::BAUD_MAX)]
    Baud { baud: u32 },
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
}

/// Reads the board; a failed port is closed and reopened by `path` every
/// [`REOPEN_INTERVAL_MS`] (sleeping in between: a dead port never spins this thread, which may
/// run under SCHED_FIFO).
fn read_loop(
    port: Box<dyn serialport::SerialPort>,
    path: &std::path::Path,
    baud: u32,
    mut parser: OpenScaleParser,
    tx: Sender<Reading>,
    stop: Arc<AtomicBool>,
    shared: Arc<Shared>,
) {
    let mut buf = [0u8; 256];
    let mut port = Some(port);
    let mut next_open = std::time::Instant::now();
    while !stop.load(Ordering::Relaxed) {
        let Some(p) = port.as_mut() else {
            if std::time::Instant::now() >= next_open {
                match serialport::new(path.to_string_lossy(), baud).timeout(Duration::from_millis(20)).open() {
                    Ok(p) => {
                        parser.restart();
                        port = Some(p);
                        shared.closed.store(false, Ordering::Relaxed);
                        continue;
                    }
                    Err(_) => next_open = std::time::Instant::now() + Duration::from_millis(REOPEN_INTERVAL_MS),
                }
            }
            std::thread::sleep(Duration::from_millis(20));
            continue;
        };
        match p.read(&mut buf) {
            Ok(n) => parser.feed(&buf[..n], |r| {
                let _ = tx.try_send(r);
            }),
            Err(e) if matches!(e.kind(), ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted) => {}
            Err(_) => {
                // Gone (unplugged, pty closed): close it and reopen it later.
                port = None;
                shared.failures.fetch_add(1, Ordering::Relaxed);
                shared.closed.store(true, Ordering::Relaxed);
                next_open = std::time::Instant::now() + Duration::from_millis(REOPEN_INTERVAL_MS);
            }
        }
        shared.malformed.store(parser.malformed, Ordering::Relaxed);
        shared.bytes.store(parser.bytes, Ordering::Relaxed);
        if shared.unparsed.load(Ordering::Relaxed) != parser.unparsed {
            if let Ok(mut l) = shared.last_unparsed.try_lock() {
                l.clone_from(&parser.last_unparsed);
                shared.unparsed.store(parser.unparsed, Ordering::Relaxed);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_lines_units_tare_and_scale() {
        let cal = Calibration::default();
        let r = parse_line("1234,1.500,kg,24.50,0.00,", &cal).unwrap();
        assert_eq!((r.millis, r.unit, r.raw), (1234, Unit::Kg, None));
        assert!((r.tension_n - 1.5 * N_PER_KG).abs() < 1e-9);
        let r = parse_line("9,2.000,lbs,8421804,24.50,0.00,", &cal).unwrap();
        assert_eq!(r.raw, Some(8421804));
        assert!((r.tension_n - 2.0 * N_PER_LB).abs() < 1e-9);
        let cal = Calibration { tare: 0.5, scale_n_per_unit: Some(10.0) };
        assert!((parse_line("1,2.5,kg,20.0,0.0,", &cal).unwrap().tension_n - 20.0).abs() < 1e-9);
        assert_eq!(
            parse_line("1,2.5,g,20.0,0.0,", &cal).unwrap_err().to_string(),
            "OpenScale line \"1,2.5,g,20.0,0.0,\": field unit = \"g\" is not kg or lbs"
        );
        assert!(matches!(parse_line("1,2.5,kg,20.0,0.0", &cal), Err(LineError::FieldCount { .. })));
        assert!(matches!(parse_line("1,nan,kg,20.0,0.0,", &cal), Err(LineError::Field { field: "weight", .. })));
        // A finite weight whose tension overflows is no reading (it was published as inf).
        let huge = parse_line("1,1e308,kg,24.50,0.00,", &Calibration::default()).unwrap_err();
        assert!(huge.to_string().contains("calibrated tension is finite"), "{huge}");
        let mut p = OpenScaleParser::new(Calibration::default());
        let mut got = 0;
        p.feed(b"Readings:\r\n1,1e308,kg,24.50,0.00,\r\n2,1.0,kg,24.50,0.00,\r\n", |_| got += 1);
        assert_eq!((got, p.malformed), (1, 1), "counted as malformed");
        assert_eq!(
            Calibration { tare: 0.0, scale_n_per_unit: Some(0.0) }.validate(),
            Err(CalibrationError::Scale(0.0))
        );
    }

    #[test]
    fn a_port_that_is_no_serial_port_or_a_bad_baud_rate_is_refused() {
        let cal = Calibration::default();
        let e = |p: &str, baud: u32| OpenScaleReader::start(p.into(), baud, cal).err().unwrap().to_string();
        assert!(e("/nonexistent/scale", 9600).starts_with("cannot open the load-cell port /nonexistent/scale: "));
        let file = std::env::current_exe().unwrap();
        assert!(e(file.to_str().unwrap(), 9600).contains("it is a regular file, not a serial port"));
        assert!(e("/dev/null", 9600).starts_with("cannot open the load-cell port /dev/null: "));
        assert_eq!(e("/dev/null", 0), "load-cell baud rate 0 is out of range: allowed 300 to 2000000");
    }

    #[test]
    fn stream_banner_malformed_and_split_lines() {
        let mut p = OpenScaleParser::new(Calibration::default());
        let mut got = Vec::new();
        let text = "\r\nSerial Load Cell Converter version 1.2\r\nBy SparkFun Electronics\r\nReadings:\r\n\
                    10,1.000,kg,24.50,0.00,\r\n11,garbage,kg,1,1,\r\n\x00\x7e\x7e\r\n12,1.2";
        p.feed(text.as_bytes(), |r| got.push(r));
        p.feed(b"50,kg,24.50,0.00,\r\n", |r| got.push(r));
        p.feed(&[b'9'; 400], |r| got.push(r));
        p.feed(b"\r\n13,1.000,kg,24.50,0.00,\r\n", |r| got.push(r));
        assert_eq!(got.iter().map(|r| r.millis).collect::<Vec<_>>(), vec![10, 12, 13]);
        assert!((got[1].weight - 1.25).abs() < 1e-12);
        assert_eq!(p.malformed, 3, "the garbage field, the binary line, the overlong line");
        assert_eq!(p.banner_lines, 3);
    }

    /// Lines in another format (the tester's board with its timestamp off, a line without its
    /// temperatures), and bytes without a line end, are counted and the last shown, before a
    /// banner as after it (they counted as banner lines: the board was called silent).
    #[test]
    fn lines_that_are_no_reading_are_counted_and_the_last_shown_banner_or_not() {
        let mut p = OpenScaleParser::new(Calibration::default());
        let mut got = 0;
        for _ in 0..3 {
            p.feed(b"0.551,kg,23.50,0.00,\r\n", |_| got += 1);
        }
        assert_eq!((got, p.unparsed, p.bytes), (0, 3, 66));
        let (line, why) = p.last_unparsed.clone().unwrap();
        assert_eq!(line, "0.551,kg,23.50,0.00,");
        assert_eq!(why, "4 fields, expected 5 or 6, the weight first: its Timestamp is off?");
        p.feed(b"1.234,kg,\r\n", |_| got += 1);
        assert_eq!(
            p.last_unparsed.clone().unwrap().1,
            "2 fields, expected 5 or 6, the weight first: its Timestamp is off?"
        );
        p.feed(b"1,x1.5,kg,24.5,0.0,\r\n", |_| got += 1);
        assert_eq!(p.last_unparsed.clone().unwrap().1, "field weight = \"x1.5\" is not a finite number");
        // No line end: bytes, no line.
        let mut q = OpenScaleParser::new(Calibration::default());
        q.feed(&[b'9'; 4000], |_| got += 1);
        assert_eq!((q.bytes, q.unparsed, q.last_unparsed.clone()), (4000, 0, None));
        // Shown safely: control and non-ASCII bytes escaped, cut.
        let mut r = OpenScaleParser::new(Calibration::default());
        r.feed(b"Readings:\r\n\x1b[2J\xff,kg,\r\n", |_| got += 1);
        assert_eq!(r.last_unparsed.clone().unwrap().0, "\\x1b[2J\\xff,kg,");
        assert_eq!(r.malformed, 1);
        let long = shown_line(&[b'a'; 100]);
        assert_eq!((long.chars().count(), long.ends_with('…')), (SHOWN_LINE_BYTES + 1, true));
        assert_eq!(got, 0);
    }

    /// A pty pair (the master plays the board); the slave's path.
    fn board() -> (serialport::TTYPort, serialport::TTYPort, String) {
        use serialport::SerialPort;
        let (master, slave) = serialport::TTYPort::pair().expect("pty pair");
        let path = slave.name().expect("pty name");
        // The slave end stays open beside the reader's own, as a board's port may.
        (master, slave, path)
    }

    #[test]
    fn a_board_that_vanishes_and_comes_back_at_its_path_is_read_again() {
        use std::io::Write;
        let dir = std::env::temp_dir().join(format!("cbrc-openscale-reopen-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let link = dir.join("scale0");
        let (mut m1, s1, p1) = board();
        std::os::unix::fs::symlink(&p1, &link).unwrap();
        let r = OpenScaleReader::start(link.clone(), 9600, Calibration::default()).unwrap();
        m1.write_all(b"Readings:\r\n1,1.0,kg,24.5,0.0,\r\n").unwrap();
        assert_eq!(r.reading_timeout(Duration::from_secs(2)).map(|x| x.millis), Some(1));
        assert!(r.port_open());
        // The board goes: its master end closes; the reader sees the port fail.
        drop(m1);
        let t = std::time::Instant::now();
        while r.port_open() && t.elapsed() < Duration::from_secs(3) {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(!r.port_open() && r.port_failures() >= 1, "the failed port was not closed");
        // It comes back at the same path (a new pty): read again within the reopen interval.
        let (mut m2, s2, p2) = board();
        std::fs::remove_file(&link).unwrap();
        std::os::unix::fs::symlink(&p2, &link).unwrap();
        let t = std::time::Instant::now();
        let mut got = None;
        while got.is_none() && t.elapsed() < Duration::from_secs(3) {
            let _ = m2.write_all(b"Readings:\r\n2,1.5,kg,24.5,0.0,\r\n");
            got = r.reading_timeout(Duration::from_millis(100));
        }
        assert_eq!(got.map(|x| x.millis), Some(2), "the board that came back is not read");
        assert!(r.port_open());
        drop((r, m2, s1, s2));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
