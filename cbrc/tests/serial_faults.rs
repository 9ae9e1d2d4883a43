//! The hardware path's faults against `cbrc-mcu-emu` over real pseudo-terminals: an MCU reset
//! mid-move rebases the HAL on the executed position (not the planned one, the lead ahead),
//! within the bound it states, so the next move ends at its goal; the HAL process disables the
//! MCU on its way out (no watchdog trip); an emulator whose trace file cannot be written fails
//! before it says READY.

use cbrc_hal::openscale::Calibration;
use cbrc_hal::serial_backend::{LossCause, SerialBackend, SerialConfig};
use cbrc_hal::timing::monotonic_ns;
use cbrc_mcu_proto::BAUD;
use cbrc_shm_schema::fault;
use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command as Proc, Stdio};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// One test at a time: each runs real-time-sensitive links (see `emu_link.rs`).
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|p| p.into_inner())
}

/// A child whose stderr lines are collected; SIGTERM, then SIGKILL, and reaped on drop.
struct Proc2 {
    child: Child,
    stderr: Arc<Mutex<Vec<String>>>,
}

impl Proc2 {
    fn spawn(cmd: &mut Proc) -> Proc2 {
        let mut child = cmd.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn");
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let (err, lines) = (child.stderr.take().unwrap(), stderr.clone());
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                lines.lock().unwrap().push(l);
            }
        });
        Proc2 { child, stderr }
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().join("\n")
    }

    fn wait_stderr(&self, what: &str, timeout: Duration) -> bool {
        let t = Instant::now();
        while t.elapsed() < timeout {
            if self.stderr().contains(what) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        false
    }

    fn signal(&self, sig: i32) {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.child.id() as i32, sig) };
    }

    /// SIGTERM and wait (at most 3 s) for the exit.
    fn stop(&mut self) -> Option<std::process::ExitStatus> {
        if let Ok(Some(s)) = self.child.try_wait() {
            return Some(s);
        }
        self.signal(libc::SIGTERM);
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(3) {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        self.child.wait().ok()
    }
}

impl Drop for Proc2 {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The emulator: its ports from stdout up to READY.
struct Emu {
    p: Proc2,
    mcu: String,
    scales: Vec<String>,
}

fn emu(args: &[&str]) -> Emu {
    let mut p = Proc2::spawn(Proc::new(env!("CARGO_BIN_EXE_cbrc-mcu-emu")).args(args));
    let out = p.child.stdout.take().unwrap();
    let (mut mcu, mut scales) = (String::new(), vec![]);
    for line in BufReader::new(out).lines().map_while(Result::ok) {
        if let Some(x) = line.strip_prefix("MCU ") {
            mcu = x.trim().into();
        } else if let Some(r) = line.strip_prefix("SCALE ") {
            scales.push(r.split_whitespace().nth(1).unwrap().to_string());
        } else if line == "READY" {
            break;
        }
    }
    assert!(!mcu.is_empty(), "no MCU port from the emulator: {}", p.stderr());
    Emu { p, mcu, scales }
}

/// The step counters the emulator says its `n`-th reset (0-based) lost.
fn lost_counters(e: &Emu, n: usize) -> Option<[i64; 2]> {
    let s = e.p.stderr();
    let l = s.lines().filter(|l| l.contains("MCU reset; step counters were [")).nth(n)?;
    let inner = l.split('[').nth(1)?.trim_end_matches(']');
    let v: Vec<i64> = inner.split(',').map(|x| x.trim().parse().unwrap()).collect();
    Some([v[0], v[1]])
}

const START: [i64; 2] = [1000, -2000];

#[test]
fn an_mcu_reset_mid_move_rebases_on_the_executed_position_and_the_next_move_ends_at_its_goal() {
    let _one = one_at_a_time();
    let e = emu(&[]);
    let cfg = SerialConfig {
        port: e.mcu.clone().into(),
        baud: BAUD,
        open_delay_ms: 0,
        load_cells: e.scales.iter().map(Into::into).collect(),
        load_cell_baud: 9600,
        calibrations: vec![Calibration::default(); 2],
        cable_codes: vec![11, 31],
    };
    let mut b = SerialBackend::new(&cfg, START, monotonic_ns()).unwrap();
    let goal = [START[0] + 300, START[1] - 300];
    let t0 = monotonic_ns();
    let (mut reset_sent, mut rebased, mut operator_reset, mut second_reset) = (false, None, false, false);
    let (mut faults_before, mut faults_after_operator_reset) = (0, 0);
    let mut hold = START;
    let mut first_loss = None;
    loop {
        let now = monotonic_ns();
        let t = (now - t0) as f64 * 1e-9;
        if t > 3.2 {
            break;
        }
        b.poll(now);
        let f = b.take_faults();
        if !reset_sent {
            faults_before |= f;
        }
        if operator_reset && !second_reset {
            faults_after_operator_reset |= f;
        }
        if let Some(p) = b.take_rebase() {
            hold = p;
            if reset_sent && rebased.is_none() {
                rebased = Some(p);
                first_loss = b.position_loss();
            }
        }
        b.set_enabled(true);
        let sched = SerialBackend::schedule_time(now);
        let ts = (sched - t0) as f64 * 1e-9;
        let targets = if !reset_sent {
            // A ramp of 400 steps per axis between 0.4 s and 0.9 s; the MCU resets at 0.6 s.
            let d = (((ts - 0.4) / 0.5).clamp(0.0, 1.0) * 400.0).round() as i64;
            [START[0] + d, START[1] - d]
        } else if t < 1.5 {
            hold
        } else {
            // The next move: from the rebased position to the goal, between 1.5 s and 2.1 s.
            let from = rebased.expect("rebased after the reset");
            let f = ((ts - 1.5 - 0.11) / 0.6).clamp(0.0, 1.0);
            [0, 1].map(|i| from[i] + (f * (goal[i] - from[i]) as f64).round() as i64)
        };
        if t > 0.6 && !reset_sent {
            e.p.signal(libc::SIGUSR1);
            reset_sent = true;
        }
        if t > 1.2 && rebased.is_some() && !operator_reset {
            b.reset_mcu();
            operator_reset = true;
        }
        if t > 2.8 && !second_reset {
            e.p.signal(libc::SIGUSR1);
            second_reset = true;
        }
        b.schedule(sched, targets);
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_eq!(faults_before, 0, "{}", b.diagnosis());
    assert!(operator_reset, "never rebased after the reset: {}", b.diagnosis());
    assert_eq!(faults_after_operator_reset, 0, "the move after the reset: {}", b.diagnosis());

    // The first reset: what the MCU had executed (the emulator's counters, from the start) lies
    // within the HAL's bound of its estimate, and the estimate is not the plan's lead ahead.
    let c1 = lost_counters(&e, 0).expect("the emulator's first reset line");
    let r1 = rebased.unwrap();
    let truth1 = [START[0] + c1[0], START[1] + c1[1]];
    let diag = b.diagnosis();
    // The second reset (at rest, at the goal) replaced the loss; its bound is 0 and the MCU's
    // counters since the first reset say where the crane really is.
    let l2 = b.position_loss().unwrap();
    assert_eq!(l2.cause, LossCause::McuReset);
    assert_eq!((l2.estimate, l2.bound), (goal, [0, 0]), "{diag}");
    let c2 = lost_counters(&e, 1).expect("the emulator's second reset line");
    let truth2 = [truth1[0] + c2[0], truth1[1] + c2[1]];
    let l1 = first_loss.expect("the first loss");
    assert_eq!(l1.estimate, r1, "rebased on the estimate");
    for i in 0..2 {
        let err = (r1[i] - truth1[i]).abs();
        eprintln!(
            "axis {i}: executed {} at the reset, rebased on {} ± {} (error {err}; the plan was {} ahead)",
            truth1[i],
            r1[i],
            l1.bound[i],
            l1.planned[i] - truth1[i]
        );
        // Within the stated bound; both axes ran 800 steps/s and the reset window is about two
        // 10 ms polls (the plan was the lead, about 88 steps, ahead).
        assert!(err <= l1.bound[i] + 2 && l1.bound[i] <= 30, "axis {i}: executed {}, {l1:?}: {diag}", truth1[i]);
        // The next move ends at its goal but for the estimate's error: within the bound.
        assert_eq!(
            truth2[i] - goal[i],
            truth1[i] - r1[i],
            "axis {i}: the move after the reset ended at {} (goal {}): {diag}",
            truth2[i],
            goal[i]
        );
    }
    assert!(diag.contains("the MCU reset") && diag.contains("MCU resets 2"), "{diag}");
}

#[test]
fn an_mcu_reset_mid_move_states_the_bound_that_holds_the_executed_position() {
    let _one = one_at_a_time();
    let e = emu(&[]);
    let cfg = SerialConfig {
        port: e.mcu.clone().into(),
        baud: BAUD,
        open_delay_ms: 0,
        load_cells: vec![],
        load_cell_baud: 9600,
        calibrations: vec![],
        cable_codes: vec![11, 31],
    };
    let mut b = SerialBackend::new(&cfg, START, monotonic_ns()).unwrap();
    let t0 = monotonic_ns();
    let mut reset = false;
    let mut faults = 0;
    loop {
        let now = monotonic_ns();
        let t = (now - t0) as f64 * 1e-9;
        if t > 1.3 {
            break;
        }
        b.poll(now);
        faults |= b.take_faults();
        b.set_enabled(true);
        let sched = SerialBackend::schedule_time(now);
        let ts = (sched - t0) as f64 * 1e-9;
        let d = (((ts - 0.4) / 0.5).clamp(0.0, 1.0) * 400.0).round() as i64;
        if t > 0.7 && !reset {
            e.p.signal(libc::SIGUSR1);
            reset = true;
        }
        b.schedule(sched, [START[0] + d, START[1] - d]);
        std::thread::sleep(Duration::from_millis(1));
    }
    assert_ne!(faults & fault::MCU_LINK, 0, "{}", b.diagnosis());
    let l = b.position_loss().expect("a loss after the reset");
    let c = lost_counters(&e, 0).expect("the emulator's reset line");
    let truth = [START[0] + c[0], START[1] + c[1]];
    for i in 0..2 {
        assert!(
            (l.estimate[i] - truth[i]).abs() <= l.bound[i] + 2,
            "axis {i}: executed {} outside {} ± {}: {}",
            truth[i],
            l.estimate[i],
            l.bound[i],
            b.diagnosis()
        );
        assert!(l.bound[i] < 40, "a loose bound: {l:?}");
        // The old rebase took the plan, the lead (about 88 steps at 800 steps/s) ahead.
        assert!((l.planned[i] - truth[i]).abs() > l.bound[i], "{l:?}, executed {truth:?}");
    }
    assert!(b.diagnosis().contains(&format!("x {} ± {}", l.estimate[0], l.bound[0])), "{}", b.diagnosis());
}

#[test]
fn the_hal_process_disables_the_mcu_on_sigterm() {
    let _one = one_at_a_time();
    let instance = format!("sfault{}", std::process::id());
    let e = emu(&[]);
    let mut hal = Proc2::spawn(Proc::new(env!("CARGO_BIN_EXE_cbrc-hal")).args([
        "--instance",
        &instance,
        "--backend",
        "serial",
        "--port",
        &e.mcu,
        "--open-delay-ms",
        "0",
        "--rt-priority",
        "0",
    ]));
    assert!(hal.wait_stderr("MCU link up on", Duration::from_secs(10)), "{}", hal.stderr());
    assert!(hal.wait_stderr("state disabled", Duration::from_secs(10)), "{}", hal.stderr());
    // Enabled: the MCU's watchdog would trip if the HAL just went away. `cbrc reset` finds the
    // HAL through the instance's state file, written here as `cbrc up` would (this test stands
    // in for the supervisor) and removed on the way out.
    struct StateFile(std::path::PathBuf);
    impl Drop for StateFile {
        fn drop(&mut self) {
            let _ = std::fs::remove_file(&self.0);
        }
    }
    let state = StateFile(format!("/tmp/cbrc-{instance}.json").into());
    std::fs::write(
        &state.0,
        format!(
            r#"{{"supervisor_pid": {}, "instance": "{instance}", "processes": [{{"name":"cbrc-hal","pid":{},"restarts":0}}], "record": null}}"#,
            std::process::id(),
            hal.child.id()
        ),
    )
    .unwrap();
    let out =
        Proc::new(env!("CARGO_BIN_EXE_cbrc")).args(["reset", "--instance", &instance]).output().expect("cbrc reset");
    assert!(out.status.success(), "cbrc reset: {}", String::from_utf8_lossy(&out.stderr));
    assert!(hal.wait_stderr("-> idle", Duration::from_secs(5)), "{}", hal.stderr());
    std::thread::sleep(Duration::from_millis(300));
    let status = hal.stop().expect("the HAL exits");
    assert!(status.success(), "{status:?}: {}", hal.stderr());
    assert!(hal.stderr().contains("cbrc-hal: MCU disabled (coils off)"), "{}", hal.stderr());
    // Well past the MCU's 250 ms watchdog: it did not trip.
    std::thread::sleep(Duration::from_millis(600));
    assert!(!e.p.stderr().contains("watchdog"), "{}", e.p.stderr());
}

#[test]
fn an_emulator_whose_trace_cannot_be_written_fails_before_ready() {
    let mut c = Proc::new(env!("CARGO_BIN_EXE_cbrc-mcu-emu"))
        .args(["--trace", "/nonexistent/cbrc-trace/x"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = String::new();
    c.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    let mut err = String::new();
    c.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    let status = c.wait().unwrap();
    assert_eq!(status.code(), Some(2), "{out}{err}");
    assert!(!out.contains("READY"), "READY before the failure: {out}");
    assert!(err.contains("--trace /nonexistent/cbrc-trace/x"), "{err}");
}
