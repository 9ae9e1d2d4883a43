//! `cbrc demo --backend serial-emu --json`: the whole stack with the HAL's serial backend
//! talking over a pseudo-terminal to `cbrc-mcu-emu` (whose motors drive the simulated crane)
//! and reading the emulated OpenScale boards. The moves complete without a serial backend
//! fault; their figures are held to the sim backend's bounds of `stack_e2e.rs`.
//!
//! The HAL's control loop and its serial I/O threads run under SCHED_FIFO, and `cbrc up`
//! starts the emulator under SCHED_FIFO too (where permitted, as here as root), so a busy
//! machine does not starve them. A stall of the VM itself (seen: 30 to 160 ms, and kernel tty
//! work blocking a pty for up to 1.7 s) can still outlast the MCU queue's lead (110 ms): an
//! axis runs dry, the motor stops at once and the next segment starts late, which the
//! emulator counts and reports. That is a link fault of the machine's making, and the stack
//! must handle it as the issue asks of one: finish the moves, or raise `Fault` and say so
//! (a slack cable after the abrupt stop), never hang or panic. Such a run is checked for that
//! and not judged on move quality; the demo is run again, up to [`ATTEMPTS`] times in all,
//! until one run had neither a late start nor an I/O-thread stall as long as the lead, and
//! that run must complete without a fault and meet the sim backend's bounds. Three disturbed
//! runs in a row fail the test.

use serde_json::Value;
use std::process::Command;

/// Runs of the demo before the test gives up on an undisturbed one.
const ATTEMPTS: usize = 3;

/// The whole number right after `key` in `line`.
fn number_after(line: &str, key: &str) -> Option<u64> {
    let rest = &line[line.find(key)? + key.len()..];
    rest.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

/// The late starts `cbrc-mcu-emu` reports in its exit line.
fn late_starts(stderr: &str) -> Option<u64> {
    number_after(stderr.lines().find(|l| l.starts_with("cbrc-mcu-emu: stopped"))?, "late starts ")
}

/// The longest stall of the HAL's MCU I/O thread (ms) its serial backend reported, at a
/// fault or at exit.
fn io_stall_ms(stderr: &str) -> Option<u64> {
    stderr
        .lines()
        .filter(|l| l.starts_with("cbrc-hal: serial backend"))
        .filter_map(|l| number_after(l, "longest I/O thread stall "))
        .max()
}

/// The MCU queue's lead (ms): a stall at least this long runs an axis dry (or, from 250 ms,
/// trips the MCU's watchdog).
const LEAD_MS: u64 = cbrc_hal::serial_backend::LEAD_NS / 1_000_000;

/// One `cbrc demo --backend serial-emu --json` in a fresh directory: (exit success, stdout, stderr).
fn run_demo() -> (bool, Vec<u8>, String) {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["demo", "--backend", "serial-emu", "--json"])
        .current_dir(dir.path())
        .output()
        .expect("run cbrc demo");
    (out.status.success(), out.stdout, String::from_utf8_lossy(&out.stderr).into_owned())
}

/// A run the machine disturbed (late starts): it completed, or it ended on a fault the HAL
/// raised and the demo reported. Anything else (a panic, a hang, a lost stack) fails.
fn check_disturbed_run(ok: bool, stderr: &str, late: u64, stall_ms: u64) {
    assert!(!stderr.contains("panicked"), "a panic in a disturbed run: {stderr}");
    if !ok {
        assert!(
            stderr.contains("ended with the HAL in state fault"),
            "a disturbed run ({late} late starts, I/O stall {stall_ms} ms) must complete or end on a reported \
             HAL fault: {stderr}"
        );
    }
    eprintln!(
        "disturbed run: {late} late starts, I/O thread stall {stall_ms} ms (the queue's lead is {LEAD_MS} ms), {}; \
         not judged on quality",
        if ok { "completed" } else { "ended on a reported HAL fault" }
    );
}

/// An undisturbed run: no fault, and the sim backend's bounds of `stack_e2e.rs`.
fn check_undisturbed_run(ok: bool, stdout: &[u8], stderr: &str) {
    assert!(ok, "cbrc demo --backend serial-emu: {stderr}");
    assert!(!stderr.contains("serial backend fault"), "{stderr}");
    let v: Value = serde_json::from_slice(stdout).expect("one JSON object");
    let moves = v["moves"].as_array().unwrap();
    assert_eq!(moves.len(), 5);
    for m in moves {
        let residual = m["residual_swing_m"].as_f64().unwrap();
        let pos_error = m["pos_error_m"].as_f64().unwrap();
        eprintln!(
            "goal {:?}: residual swing {:.2} mm, position error {:.2} mm",
            m["goal_m"],
            residual * 1e3,
            pos_error * 1e3
        );
        // The sim backend's end-to-end bound (5 mm on a loaded 2-core machine; the demo's
        // target is 2 mm on a quiet one).
        assert!(residual <= 5e-3, "residual swing {residual} m");
        assert!(pos_error <= 3e-3, "position error {pos_error} m");
    }
}

#[test]
fn demo_over_the_serial_backend_completes_swing_free() {
    for attempt in 1..=ATTEMPTS {
        let (ok, stdout, stderr) = run_demo();
        assert!(stderr.contains("serial backend"), "the HAL ran the serial backend: {stderr}");
        let late = late_starts(&stderr).unwrap_or_else(|| panic!("the emulator's exit line: {stderr}"));
        let stall_ms = io_stall_ms(&stderr).unwrap_or_else(|| panic!("the serial backend's exit line: {stderr}"));
        if late == 0 && stall_ms < LEAD_MS {
            check_undisturbed_run(ok, &stdout, &stderr);
            return;
        }
        eprint!("attempt {attempt} of {ATTEMPTS}: ");
        check_disturbed_run(ok, &stderr, late, stall_ms);
    }
    panic!("every one of {ATTEMPTS} runs had a link stall at least the queue's lead: the machine stalled it each time");
}

#[test]
fn late_starts_are_read_from_the_emulator_line() {
    let s = "x\ncbrc-mcu-emu: stopped; steps executed [1, 2], late starts 13, link faults in [0]\n";
    assert_eq!(late_starts(s), Some(13));
    assert_eq!(late_starts("cbrc-hal: exiting"), None);
}

#[test]
fn io_stalls_are_read_from_the_serial_backend_lines() {
    let s = "cbrc-hal: serial backend fault 0x10 (answers 571, late starts 0 (longest 0 ticks), longest I/O thread \
             stall 402 ms)\ncbrc-hal: serial backend at exit: answers 9, longest I/O thread stall 7 ms\n";
    assert_eq!(io_stall_ms(s), Some(402));
    assert_eq!(io_stall_ms("cbrc-mcu-emu: longest I/O thread stall 9 ms"), None);
}
