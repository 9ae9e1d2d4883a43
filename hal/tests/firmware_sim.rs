//! The real firmware (`firmware/`, built with avr-gcc) running in simavr (`firmware/sim/`, its
//! UART on a pseudo-terminal), driven by the HAL's serial I/O thread over that pty. Checks that
//! queued segments give the expected step counts, read back from the MCU and counted on the
//! coil pins by the harness, at the expected MCU ticks within the protocol's tolerance; then
//! measures the firmware's maximum step rate and the link's command rate (printed).
//!
//! Needs gcc-avr, avr-libc, simavr, libsimavr-dev, libelf-dev (`.ci/run` installs them): a
//! missing tool fails the test, it is not skipped.

use cbrc_hal::mcu_io::{McuEvent, McuIo, McuIoConfig};
use cbrc_mcu_proto::msg::{faults, Command, Response, Segment, StatusInfo};
use cbrc_mcu_proto::stepper::step_offsets;
use cbrc_mcu_proto::{BAUD, CLOCK_HZ, STEP_TOLERANCE_TICKS};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command as Proc, Stdio};
use std::time::{Duration, Instant};

fn firmware_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware")
}

/// The tests run one at a time: they share `firmware/build` (one make at a time) and each paces
/// a simulator to the wall clock on a 2-core machine.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn build_firmware() {
    make(&[]);
}

fn make(args: &[&str]) {
    let out =
        Proc::new("make").arg("-C").arg(firmware_dir()).args(args).output().expect("run make (is make installed?)");
    assert!(
        out.status.success(),
        "make -C firmware failed (gcc-avr, avr-libc, libsimavr-dev, libelf-dev installed?):\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A step seen on the coil pins: simulated cycle, axis, position, coil pattern.
type PinStep = (u64, usize, i64, u8);

/// The simavr harness as a child process; killed (SIGTERM, then SIGKILL) and reaped on drop.
struct Sim {
    child: Child,
    pty: String,
    log: PathBuf,
}

impl Sim {
    fn start(name: &str) -> Sim {
        Self::start_in("build", name)
    }

    fn start_in(build: &str, name: &str) -> Sim {
        let dir = firmware_dir().join(build);
        let log = std::env::temp_dir().join(format!("cbrc-sim-{}-{name}.log", std::process::id()));
        let mut child = Proc::new(dir.join("cbrc-sim"))
            .arg(dir.join("cbrc.elf"))
            .arg("--log")
            .arg(&log)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start firmware/build/cbrc-sim");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
        let pty = line.strip_prefix("PTY ").map(|s| s.trim().to_string()).unwrap_or_else(|| {
            let _ = child.kill();
            panic!("harness printed {line:?}, not PTY <path>")
        });
        Sim { child, pty, log }
    }

    /// Stops the harness and returns its log: the clock origin (cycle) and the steps.
    fn finish(mut self) -> (u64, Vec<PinStep>, String) {
        self.terminate();
        let mut stderr = String::new();
        if let Some(mut e) = self.child.stderr.take() {
            use std::io::Read;
            let _ = e.read_to_string(&mut stderr);
        }
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let mut clock0 = 0;
        let mut steps = Vec::new();
        for l in text.lines() {
            let f: Vec<&str> = l.split(' ').collect();
            match f.as_slice() {
                ["clock0", c] => clock0 = c.parse().unwrap(),
                [c, a, p, pat] => steps.push((
                    c.parse().unwrap(),
                    a.parse().unwrap(),
                    p.parse().unwrap(),
                    u8::from_str_radix(pat, 16).unwrap(),
                )),
                _ => panic!("bad log line {l:?}"),
            }
        }
        (clock0, steps, stderr)
    }

    fn terminate(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(3) {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        self.terminate();
        let _ = std::fs::remove_file(&self.log);
    }
}

/// Waits for the answer to the next user command (polls are skipped).
fn answer(io: &McuIo, what: &str) -> Response {
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(5) {
        match io.event_timeout(Duration::from_millis(100)) {
            Some(McuEvent::Answer { response, .. }) => return response,
            Some(e @ (McuEvent::Lost(_) | McuEvent::Down(_) | McuEvent::McuReset)) => panic!("{what}: {e:?}"),
            _ => {}
        }
    }
    panic!("{what}: no answer in 5 s");
}

fn connect(sim: &Sim) -> McuIo {
    let io = McuIo::start(McuIoConfig::new(&sim.pty, BAUD)).unwrap();
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(5) {
        if let Some(McuEvent::Connected(info)) = io.event_timeout(Duration::from_millis(100)) {
            assert_eq!(info.protocol_version, cbrc_mcu_proto::PROTOCOL_VERSION);
            assert_eq!(info.clock_hz, CLOCK_HZ);
            assert_eq!(info.axes, 2);
            return io;
        }
    }
    panic!("no connection to the firmware over {}", sim.pty);
}

fn mcu_clock(io: &McuIo) -> u32 {
    io.send(Command::GetClock).unwrap();
    match answer(io, "GetClock") {
        Response::Clock { clock_ticks } => clock_ticks,
        r => panic!("GetClock answered {r:?}"),
    }
}

fn wait_status(io: &McuIo, until: impl Fn(&StatusInfo) -> bool, timeout: Duration) -> StatusInfo {
    let t = Instant::now();
    let mut last = None;
    while t.elapsed() < timeout {
        if let Some(McuEvent::Status { status, .. }) = io.event_timeout(Duration::from_millis(50)) {
            if until(&status) {
                return status;
            }
            last = Some(status);
        }
    }
    panic!("status condition not reached in {timeout:?}; last {last:?}");
}

/// Fresh positions: events already queued are dropped, and the first position after that may
/// have been asked before, so the second one is taken.
fn read_positions(io: &McuIo) -> [i32; 2] {
    while io.try_event().is_some() {}
    let t = Instant::now();
    let mut seen = 0;
    while t.elapsed() < Duration::from_secs(3) {
        if let Some(McuEvent::Position { steps, .. }) = io.event_timeout(Duration::from_millis(50)) {
            seen += 1;
            if seen == 2 {
                return steps;
            }
        }
    }
    panic!("no position");
}

fn queue(io: &McuIo, s: Segment) {
    io.send(Command::QueueStep(s)).unwrap();
    match answer(io, "QueueStep") {
        Response::Queued { .. } => {}
        r => panic!("QueueStep {s:?} answered {r:?}"),
    }
}

#[test]
fn firmware_executes_queued_segments_on_time() {
    let _one = one_at_a_time();
    build_firmware();
    let sim = Sim::start("segments");
    let io = connect(&sim);
    io.send(Command::Enable).unwrap();
    assert!(matches!(answer(&io, "Enable"), Response::Done { .. }));
    let base = mcu_clock(&io).wrapping_add(CLOCK_HZ / 5); // 200 ms ahead
    let segs: [Segment; 5] = [
        Segment { axis: 0, dir_positive: true, interval_ticks: 2000, count: 200, add_ticks: -5 },
        Segment { axis: 0, dir_positive: true, interval_ticks: 1000, count: 300, add_ticks: 0 },
        Segment { axis: 0, dir_positive: false, interval_ticks: 1000, count: 150, add_ticks: 6 },
        Segment { axis: 1, dir_positive: false, interval_ticks: 3000, count: 250, add_ticks: 0 },
        Segment { axis: 1, dir_positive: true, interval_ticks: 400, count: 500, add_ticks: 1 },
    ];
    for axis in 0..2u8 {
        io.send(Command::SetStepClock { axis, clock_ticks: base }).unwrap();
        assert!(matches!(answer(&io, "SetStepClock"), Response::Done { .. }));
    }
    for s in segs {
        queue(&io, s);
    }
    // Expected step times (ticks) and positions per axis.
    let mut expected: [Vec<(u64, i64)>; 2] = [Vec::new(), Vec::new()];
    for (axis, exp) in expected.iter_mut().enumerate() {
        let (mut t, mut p) = (base as u64, 0i64);
        for s in segs.iter().filter(|s| s.axis as usize == axis) {
            let start = t;
            for off in step_offsets(s) {
                p += if s.dir_positive { 1 } else { -1 };
                t = start + off;
                exp.push((t, p));
            }
        }
    }
    let end_tick = base.wrapping_add(2 * CLOCK_HZ);
    let st = wait_status(
        &io,
        |s| s.flags & 0b110 == 0 && s.queue_free == [16, 16] && s.clock_ticks.wrapping_sub(end_tick) as i32 > 0,
        Duration::from_secs(10),
    );
    assert_eq!(st.late_steps, 0, "{st:?}");
    assert_eq!(st.faults, 0, "{st:?}");
    let pos = read_positions(&io);
    assert_eq!(pos, [350, 250], "positions read back from the MCU");
    drop(io);
    let (clock0, steps, stderr) = sim.finish();
    assert!(clock0 > 0, "no clock origin in the harness log; stderr {stderr}");
    for (axis, exp) in expected.iter().enumerate() {
        let got: Vec<_> = steps.iter().filter(|s| s.1 == axis).collect();
        assert_eq!(got.len(), exp.len(), "axis {axis}: steps on the coil pins; {stderr}");
        let mut worst = 0i64;
        for (g, e) in got.iter().zip(exp) {
            // The step's tick on the MCU clock, from the simulated cycle.
            let tick = (g.0 - clock0) as i64 / 8;
            let late = tick - e.0 as i64;
            assert!(
                (0..=STEP_TOLERANCE_TICKS as i64).contains(&late),
                "axis {axis} step at tick {tick}, scheduled {}, late {late} ticks (tolerance 0..={STEP_TOLERANCE_TICKS})",
                e.0
            );
            assert_eq!(g.2, e.1, "axis {axis}: position counted on the pins");
            worst = worst.max(late);
        }
        eprintln!("axis {axis}: {} steps, all within {worst} ticks ({} µs) of schedule", got.len(), worst / 2);
    }
}

#[test]
fn firmware_starts_a_late_segment_late_and_reports_the_delay() {
    let _one = one_at_a_time();
    build_firmware();
    let sim = Sim::start("late");
    let io = connect(&sim);
    io.send(Command::Enable).unwrap();
    assert!(matches!(answer(&io, "Enable"), Response::Done { .. }));
    // The step clock 100 ms in the past: the segment's first step is long overdue on arrival.
    let clock = mcu_clock(&io).wrapping_sub(CLOCK_HZ / 10);
    io.send(Command::SetStepClock { axis: 1, clock_ticks: clock }).unwrap();
    assert!(matches!(answer(&io, "SetStepClock"), Response::Done { .. }));
    let seg = Segment { axis: 1, dir_positive: true, interval_ticks: 1000, count: 20, add_ticks: 0 };
    io.send(Command::QueueStep(seg)).unwrap();
    let delay = match answer(&io, "QueueStep") {
        Response::Queued { axis: 1, start_delay_ticks, .. } => start_delay_ticks,
        r => panic!("QueueStep answered {r:?}"),
    };
    assert!(delay > CLOCK_HZ / 10, "a segment due 100 ms ago reported a start delay of {delay} ticks");
    // Behind it, a segment follows the late one: no delay of its own.
    io.send(Command::QueueStep(Segment { count: 5, ..seg })).unwrap();
    assert!(matches!(answer(&io, "QueueStep"), Response::Queued { start_delay_ticks: 0, .. }));
    let st = wait_status(&io, |s| s.flags & 0b100 == 0 && s.queue_free[1] == 16, Duration::from_secs(5));
    assert_eq!((st.late_steps, st.faults & faults::STEP_LATE), (1, faults::STEP_LATE), "{st:?}");
    assert_eq!(read_positions(&io)[1], 25);
    drop(io);
    let (clock0, steps, stderr) = sim.finish();
    let got: Vec<_> = steps.iter().filter(|s| s.1 == 1).collect();
    assert_eq!(got.len(), 25, "{stderr}");
    // Every step where the delay puts it: the first at clock + interval + delay (the 32-bit
    // MCU clock: `clock` wraps below zero when the test starts within 100 ms of boot).
    let first = clock.wrapping_add(1000).wrapping_add(delay);
    for (k, g) in got.iter().enumerate() {
        let tick = (g.0 - clock0) as i64 / 8;
        let late = (tick as u32).wrapping_sub(first.wrapping_add(1000 * k as u32)) as i32 as i64;
        assert!(
            (0..=STEP_TOLERANCE_TICKS as i64).contains(&late),
            "step {k} at tick {tick}, {late} ticks off the delayed schedule"
        );
    }
}

#[test]
fn firmware_watchdog_stops_motors_and_latches() {
    let _one = one_at_a_time();
    build_firmware();
    let sim = Sim::start("watchdog");
    let io = connect(&sim);
    io.send(Command::Enable).unwrap();
    assert!(matches!(answer(&io, "Enable"), Response::Done { .. }));
    let base = mcu_clock(&io).wrapping_add(CLOCK_HZ / 10);
    io.send(Command::SetStepClock { axis: 0, clock_ticks: base }).unwrap();
    answer(&io, "SetStepClock");
    // 10 s of steps queued; then the host goes silent (the I/O thread stops).
    queue(&io, Segment { axis: 0, dir_positive: true, interval_ticks: 2000, count: 10_000, add_ticks: 0 });
    std::thread::sleep(Duration::from_millis(300));
    drop(io);
    std::thread::sleep(Duration::from_millis(700));
    let io = connect(&sim);
    let st = wait_status(&io, |_| true, Duration::from_secs(3));
    assert_eq!(st.faults & faults::WATCHDOG, faults::WATCHDOG, "{st:?}");
    assert_eq!(st.flags, 0, "motors disabled, nothing moving: {st:?}");
    io.send(Command::Enable).unwrap();
    assert!(matches!(answer(&io, "Enable"), Response::Rejected { command_id: 0x05, reason: 4 }));
    let p = read_positions(&io)[0];
    // 300 ms of steps at 1 kHz after a 100 ms lead, plus the watchdog's 250 ms at most.
    assert!((100..=500).contains(&p), "steps before the watchdog stopped the axis: {p}");
    drop(io);
    let (_, steps, _) = sim.finish();
    assert_eq!(steps.len() as i32, p, "pins and MCU agree");
}

/// `SetPosition` (protocol 3) sets the counters of an idle MCU and flags `POSITION_SET`; it is
/// refused while an axis runs; a host that connects again (a restarted HAL) finds the counters
/// and the flag as the MCU left them: the counts it may take as the motors' position.
#[test]
fn firmware_sets_its_counters_and_keeps_them_for_the_next_host() {
    use cbrc_mcu_proto::msg::flags;
    let _one = one_at_a_time();
    build_firmware();
    let sim = Sim::start("setpos");
    let io = connect(&sim);
    let st = wait_status(&io, |_| true, Duration::from_secs(3));
    assert_eq!(st.flags & flags::POSITION_SET, 0, "not set at boot: {st:?}");
    io.send(Command::SetPosition { steps: [1393, -70_000] }).unwrap();
    assert!(matches!(answer(&io, "SetPosition"), Response::Done { .. }));
    assert_eq!(read_positions(&io), [1393, -70_000]);
    io.send(Command::Enable).unwrap();
    answer(&io, "Enable");
    let base = mcu_clock(&io).wrapping_add(CLOCK_HZ / 10);
    io.send(Command::SetStepClock { axis: 0, clock_ticks: base }).unwrap();
    answer(&io, "SetStepClock");
    queue(&io, Segment { axis: 0, dir_positive: false, interval_ticks: 2000, count: 300, add_ticks: 0 });
    io.send(Command::SetPosition { steps: [0, 0] }).unwrap();
    assert!(
        matches!(answer(&io, "SetPosition"), Response::Rejected { command_id: 0x0B, reason: 8 }),
        "refused (Busy) while axis 0 runs"
    );
    let st = wait_status(&io, |s| s.flags & flags::AXIS0_MOVING == 0 && s.queue_free[0] == 16, Duration::from_secs(5));
    assert_ne!(st.flags & flags::POSITION_SET, 0, "{st:?}");
    // The host goes (its I/O thread stops) and another connects.
    drop(io);
    let io = connect(&sim);
    let st = wait_status(&io, |_| true, Duration::from_secs(3));
    assert_ne!(st.flags & flags::POSITION_SET, 0, "kept for the next host: {st:?}");
    assert_eq!(read_positions(&io), [1393 - 300, -70_000]);
    drop(io);
    let (_, steps, _) = sim.finish();
    assert_eq!(steps.len(), 300, "pins and MCU agree");
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default().split(' ').take(3).collect::<Vec<_>>().join(" ")
}

/// One trial: `count` steps at `interval_ticks` on the given axes; the late steps the MCU counted.
fn step_trial(io: &McuIo, axes: &[u8], interval_ticks: u32, count: u16) -> Option<(u16, [i32; 2])> {
    for c in [Command::Reset, Command::Enable] {
        io.send(c).unwrap();
        assert!(matches!(answer(io, "Reset/Enable"), Response::Done { .. }));
    }
    let start = read_positions(io);
    let base = mcu_clock(io).wrapping_add(CLOCK_HZ / 20);
    for &axis in axes {
        io.send(Command::SetStepClock { axis, clock_ticks: base }).unwrap();
        answer(io, "SetStepClock");
        queue(io, Segment { axis, dir_positive: true, interval_ticks, count, add_ticks: 0 });
    }
    let end_tick = base.wrapping_add(interval_ticks * count as u32);
    eprintln!("trial {axes:?} interval {interval_ticks} base {base} end {end_tick}");
    let st = wait_status(
        io,
        |s| {
            s.flags & 0b110 == 0 && (s.clock_ticks.wrapping_sub(end_tick) as i32 > 0 || s.faults & faults::OVERRUN != 0)
        },
        Duration::from_secs(10),
    );
    let end = read_positions(io);
    if st.flags & 1 == 0 {
        // The MCU reset (its hardware watchdog: the step interrupt starved the main loop).
        return None;
    }
    Some((st.late_steps, [end[0] - start[0], end[1] - start[1]]))
}

/// Figures, printed (run with --nocapture): the firmware's maximum step rate in simavr (the
/// highest rate whose steps all came within the tolerance, by the MCU's own count), and the
/// link's command rate at 250000 baud. Only the step counts are asserted.
#[test]
fn firmware_step_rate_and_link_throughput_figures() {
    let _one = one_at_a_time();
    // The bench build has no step-rate limit, to find where the firmware really stops coping.
    make(&["B=build-bench", "MIN_INTERVAL_TICKS=1"]);
    let sim = Sim::start_in("build-bench", "figures");
    let io = connect(&sim);
    let mut report = Vec::new();
    for axes in [&[0u8][..], &[0, 1]] {
        let mut best = None;
        for interval in [400u32, 200, 160, 140, 120, 100, 90, 80, 70, 60, 50, 40, 30] {
            let Some((late, moved)) = step_trial(&io, axes, interval, 2000) else {
                // Reconnected after the reset: wait for it before the next series.
                let t = Instant::now();
                while t.elapsed() < Duration::from_secs(5) {
                    if let Some(McuEvent::Connected(_)) = io.event_timeout(Duration::from_millis(100)) {
                        break;
                    }
                }
                break;
            };
            if late == 0 {
                for &a in axes {
                    assert_eq!(moved[a as usize], 2000, "axis {a}: every queued step executed at interval {interval}");
                }
                best = Some(interval);
            } else {
                break;
            }
        }
        let hz = best.map_or(0.0, |i| CLOCK_HZ as f64 / i as f64);
        report.push(format!(
            "max step rate, {} axis(es) stepping: {hz:.0} steps/s each (interval {best:?} ticks)",
            axes.len()
        ));
    }
    // Link: QueueStep commands as fast as the window and the MCU's queue take them.
    for c in [Command::Reset, Command::Enable] {
        io.send(c).unwrap();
        answer(&io, "Reset/Enable");
    }
    let base = mcu_clock(&io).wrapping_add(CLOCK_HZ / 10);
    io.send(Command::SetStepClock { axis: 0, clock_ticks: base }).unwrap();
    answer(&io, "SetStepClock");
    let n = 1000;
    let t0 = Instant::now();
    let mut sent = 0;
    let mut answered = 0;
    while answered < n {
        while sent < n {
            let s = Segment { axis: 0, dir_positive: true, interval_ticks: 400, count: 1, add_ticks: 0 };
            if io.send(Command::QueueStep(s)).is_err() {
                break;
            }
            sent += 1;
        }
        match io.event_timeout(Duration::from_secs(5)) {
            Some(McuEvent::Answer { response: Response::Queued { .. }, .. }) => answered += 1,
            Some(McuEvent::Answer { response, .. }) => panic!("QueueStep answered {response:?}"),
            Some(e @ (McuEvent::Lost(_) | McuEvent::Down(_))) => panic!(
                "{e:?} after {answered} answers; next {:?}",
                std::iter::from_fn(|| io.try_event())
                    .filter(|e| !matches!(e, McuEvent::Lost(_)))
                    .take(5)
                    .collect::<Vec<_>>()
            ),
            Some(_) => {}
            None => panic!("no answer"),
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    report.push(format!(
        "link at {BAUD} baud: {:.0} QueueStep commands/s (16-byte frames, answers 8 bytes, with the I/O thread's polls), \
         i.e. a sustained {:.0} steps/s at one step per command",
        n as f64 / secs,
        n as f64 / secs
    ));
    let t0 = Instant::now();
    for _ in 0..200 {
        mcu_clock(&io);
    }
    report.push(format!("GetClock round trip: {:.2} ms", t0.elapsed().as_secs_f64() * 1e3 / 200.0));
    if let Some(e) = io.clock_estimate() {
        report.push(format!("clock fit: drift {:.1} ppm, min round trip {} µs", e.drift_ppm, e.min_rtt_ns / 1000));
    }
    report.push(format!("load average: {}", load_average()));
    drop(io);
    let (_, _, stderr) = sim.finish();
    report.push(format!("harness: {}", stderr.lines().last().unwrap_or("")));
    for l in &report {
        eprintln!("FIGURE {l}");
    }
}

/// The HAL's serial backend (scheduler, clock fit, read-back check) driving the real firmware:
/// a ramp of 400 steps per axis scheduled 110 ms ahead is executed, no fault is raised, and the
/// pins show exactly the planned steps.
#[test]
fn serial_backend_drives_the_firmware() {
    use cbrc_hal::serial_backend::{SerialBackend, SerialConfig};
    use cbrc_hal::timing::monotonic_ns;
    let _one = one_at_a_time();
    build_firmware();
    let sim = Sim::start("backend");
    let cfg = SerialConfig {
        port: sim.pty.clone().into(),
        baud: BAUD,
        open_delay_ms: 0,
        load_cells: vec![],
        load_cell_baud: 9600,
        calibrations: Vec::new(),
        cable_codes: vec![],
    };
    let start = [5000i64, 7000];
    let mut b = SerialBackend::new(&cfg, start, monotonic_ns()).unwrap();
    let t0 = monotonic_ns();
    let mut faults = 0;
    while monotonic_ns() - t0 < 2_000_000_000 {
        let now = monotonic_ns();
        b.poll(now);
        faults |= b.take_faults();
        b.set_enabled(true);
        let sched = SerialBackend::schedule_time(now);
        let f = (((sched - t0) as f64 * 1e-9 - 0.5) / 0.6).clamp(0.0, 1.0);
        let d = (f * 400.0).round() as i64;
        b.schedule(sched, [start[0] + d, start[1] - d]);
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(faults, 0, "{}", b.diagnosis());
    assert_eq!(b.planned(), [start[0] + 400, start[1] - 400]);
    assert_eq!(b.steps(monotonic_ns()), b.planned());
    drop(b);
    let (_, steps, stderr) = sim.finish();
    for (axis, want) in [(0usize, 400i64), (1, -400)] {
        let got: Vec<_> = steps.iter().filter(|s| s.1 == axis).collect();
        assert_eq!(got.len(), 400, "axis {axis} steps on the pins; {stderr}");
        assert_eq!(got.last().map(|s| s.2), Some(want), "axis {axis} position on the pins");
    }
}

/// The half-step build (`make HALF_STEP=1`): identifies as half-step, and a segment's steps are
/// half steps on the pins (the harness sees single-coil phases between the full-step ones).
#[test]
fn half_step_firmware_steps_half_steps() {
    let _one = one_at_a_time();
    make(&["B=build-half", "HALF_STEP=1"]);
    let sim = Sim::start_in("build-half", "half");
    let io = McuIo::start(McuIoConfig::new(&sim.pty, BAUD)).unwrap();
    let t = Instant::now();
    let info = loop {
        assert!(t.elapsed() < Duration::from_secs(5), "no connection");
        if let Some(McuEvent::Connected(info)) = io.event_timeout(Duration::from_millis(100)) {
            break info;
        }
    };
    assert_eq!(info.step_mode, 2, "half steps");
    io.send(Command::Enable).unwrap();
    answer(&io, "Enable");
    let base = mcu_clock(&io).wrapping_add(CLOCK_HZ / 10);
    io.send(Command::SetStepClock { axis: 1, clock_ticks: base }).unwrap();
    answer(&io, "SetStepClock");
    queue(&io, Segment { axis: 1, dir_positive: false, interval_ticks: 1000, count: 37, add_ticks: 0 });
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(read_positions(&io), [0, -37]);
    drop(io);
    let (_, steps, stderr) = sim.finish();
    let got: Vec<_> = steps.iter().filter(|s| s.1 == 1).collect();
    assert_eq!(got.len(), 37, "{stderr}");
    // Half steps alternate one and two energized coils.
    let ones = got.iter().filter(|s| s.3.count_ones() == 1).count();
    assert!((18..=19).contains(&ones), "{ones} single-coil phases of 37");
}
