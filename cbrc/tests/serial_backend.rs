//! The HAL's serial backend against `cbrc-mcu-emu` over real pseudo-terminals: a ramp of steps
//! scheduled ahead is executed and read back without a fault; tensions come from the OpenScale
//! boards; an emulator stalled for longer than the lead starts segments late, says so, and the
//! schedule follows without a fault; the port vanishing and the MCU resetting mid-move raise
//! `MCU_LINK`.

use cbrc_hal::openscale::Calibration;
use cbrc_hal::serial_backend::{SerialBackend, SerialConfig};
use cbrc_hal::timing::monotonic_ns;
use cbrc_mcu_proto::BAUD;
use cbrc_shm_schema::fault;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command as Proc, Stdio};
use std::time::Duration;

struct Emu {
    child: Child,
    mcu: String,
    scales: Vec<String>,
}

impl Emu {
    fn start() -> Emu {
        let child = Proc::new(env!("CARGO_BIN_EXE_cbrc-mcu-emu"))
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start cbrc-mcu-emu");
        let mut e = Emu { mcu: String::new(), scales: vec![], child };
        let out = e.child.stdout.take().unwrap();
        for line in BufReader::new(out).lines() {
            let line = line.unwrap();
            if let Some(p) = line.strip_prefix("MCU ") {
                e.mcu = p.trim().into();
            } else if let Some(r) = line.strip_prefix("SCALE ") {
                e.scales.push(r.split_whitespace().nth(1).unwrap().into());
            } else if line == "READY" {
                break;
            }
        }
        e
    }
}

impl Drop for Emu {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

const START: [i64; 2] = [1000, -2000];

fn backend(emu: &Emu) -> SerialBackend {
    let cfg = SerialConfig {
        port: emu.mcu.clone().into(),
        baud: BAUD,
        open_delay_ms: 0,
        load_cells: emu.scales.iter().map(Into::into).collect(),
        load_cell_baud: 9600,
        calibrations: vec![Calibration::default(); 2],
        cable_codes: vec![11, 31],
    };
    SerialBackend::new(&cfg, START, monotonic_ns()).unwrap()
}

/// Runs a 1 kHz loop for `dur_s`: a ramp of `steps` steps per axis between 0.4 s and 0.9 s
/// (schedule time). Returns the faults raised and the tension messages seen.
fn run(b: &mut SerialBackend, dur_s: f64, steps: i64, mut at: impl FnMut(f64)) -> (u64, u64) {
    let t0 = monotonic_ns();
    let mut faults = 0;
    let mut tensions = 0;
    loop {
        let now = monotonic_ns();
        let t = (now - t0) as f64 * 1e-9;
        if t > dur_s {
            break;
        }
        at(t);
        b.poll(now);
        faults |= b.take_faults();
        b.set_enabled(true);
        let sched = SerialBackend::schedule_time(now);
        let ts = (sched - t0) as f64 * 1e-9;
        let f = ((ts - 0.4) / 0.5).clamp(0.0, 1.0);
        let d = (f * steps as f64).round() as i64;
        b.schedule(sched, [START[0] + d, START[1] - d]);
        b.tension_msgs(now, 0, |m| {
            assert!(m.tension_n.is_finite());
            tensions += 1;
        });
        std::thread::sleep(Duration::from_millis(1));
    }
    (faults, tensions)
}

#[test]
fn ramp_executes_and_reads_back_without_fault() {
    let emu = Emu::start();
    let mut b = backend(&emu);
    let (faults, tensions) = run(&mut b, 1.6, 400, |_| {});
    assert_eq!(faults, 0, "{}", b.diagnosis());
    assert_eq!(b.planned(), [START[0] + 400, START[1] - 400]);
    assert_eq!(b.steps(monotonic_ns()), b.planned(), "executed = planned once the queue ran");
    assert!(tensions > 100, "OpenScale tensions: {tensions} in 1.6 s from 2 boards at 80 Hz");
}

#[test]
fn stall_longer_than_the_lead_starts_late_and_the_schedule_follows() {
    let emu = Emu::start();
    let mut b = backend(&emu);
    let pid = emu.child.id() as libc::pid_t;
    let mut stopped: Option<f64> = None;
    let mut resumed = false;
    // Stopped for 180 ms mid-ramp (the queue holds about 110 ms): the axes run dry, the
    // segments that arrive after the stall start late and their answers say by how much.
    let (faults, _) = run(&mut b, 2.0, 400, |t| {
        // SAFETY: signalling our own child.
        if t > 0.55 && stopped.is_none() {
            unsafe { libc::kill(pid, libc::SIGSTOP) };
            stopped = Some(t);
        } else if stopped.is_some_and(|s| t > s + 0.18) && !resumed {
            unsafe { libc::kill(pid, libc::SIGCONT) };
            resumed = true;
        }
    });
    assert!(resumed);
    assert_eq!(faults, 0, "{}", b.diagnosis());
    assert!(b.late_starts >= 1, "no late start after a 180 ms stall: {}", b.diagnosis());
    assert_eq!(b.planned(), [START[0] + 400, START[1] - 400]);
    assert_eq!(b.steps(monotonic_ns()), b.planned(), "executed = planned once the queue ran");
}

#[test]
fn port_vanishing_mid_move_faults() {
    let mut emu = Emu::start();
    let mut b = backend(&emu);
    let mut killed = false;
    let (faults, _) = run(&mut b, 1.8, 400, |t| {
        if t > 0.6 && !killed {
            let _ = emu.child.kill();
            let _ = emu.child.wait();
            killed = true;
        }
    });
    assert_ne!(faults & fault::MCU_LINK, 0, "{}", b.diagnosis());
}

#[test]
fn mcu_reset_mid_move_faults() {
    let emu = Emu::start();
    let mut b = backend(&emu);
    let mut reset = false;
    let (faults, _) = run(&mut b, 1.8, 400, |t| {
        if t > 0.6 && !reset {
            unsafe { libc::kill(emu.child.id() as i32, libc::SIGUSR1) };
            reset = true;
        }
    });
    assert_ne!(faults & fault::MCU_LINK, 0, "{}", b.diagnosis());
    assert!(b.diagnosis().contains("MCU resets 1"), "{}", b.diagnosis());
}

#[test]
fn estop_mid_move_stops_and_reset_rebases_the_plan() {
    let emu = Emu::start();
    let mut b = backend(&emu);
    let t0 = monotonic_ns();
    let mut faults_after_reset = 0;
    let mut stopped_at = None;
    let mut reset_done = false;
    loop {
        let now = monotonic_ns();
        let t = (now - t0) as f64 * 1e-9;
        if t > 2.0 {
            break;
        }
        b.poll(now);
        let f = b.take_faults();
        if reset_done {
            faults_after_reset |= f;
        }
        let sched = SerialBackend::schedule_time(now);
        if t < 0.7 {
            b.set_enabled(true);
            let ts = (sched - t0) as f64 * 1e-9;
            let d = (((ts - 0.4) / 0.5).clamp(0.0, 1.0) * 400.0).round() as i64;
            b.schedule(sched, [START[0] + d, START[1] - d]);
        } else if t < 1.2 {
            b.estop();
            stopped_at.get_or_insert(now);
        } else {
            if !reset_done {
                b.reset_mcu();
                reset_done = true;
            }
            b.set_enabled(true);
            // The HAL holds where the crane is: the rebased plan.
            let hold = b.planned();
            b.schedule(sched, hold);
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let p = b.planned();
    // Stopped part-way through the ramp: fewer than 400 steps, more than none.
    let moved = p[0] - START[0];
    assert!(moved > 0 && moved < 400, "moved {moved} of 400 before the e-stop");
    // Both axes step at the same instants; the e-stop may fall between the two steps of one.
    assert!((p[1] - START[1] + moved).abs() <= 1, "both axes stopped together: {p:?}");
    assert_eq!(b.steps(monotonic_ns()), p, "the plan was rebased on the MCU's positions");
    assert_eq!(faults_after_reset, 0, "{}", b.diagnosis());
}
