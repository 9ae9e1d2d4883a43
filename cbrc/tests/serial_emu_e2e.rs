//! `cbrc demo --backend serial-emu --json`: the whole stack with the HAL's serial backend
//! talking over a pseudo-terminal to `cbrc-mcu-emu` (whose motors drive the simulated crane)
//! and reading the emulated OpenScale boards. The moves complete without a serial backend
//! fault; their figures are held to the sim backend's bounds of `stack_e2e.rs`.
//!
//! A stall of this VM longer than the MCU queue's lead (110 ms; the VM stalls processes for
//! 30 to 160 ms) runs an axis dry: the motor stops at once and the next segment starts late.
//! The protocol reports the late start and the HAL's schedule follows it (no fault), but the
//! abrupt stop can make the simulated stepper slip. A run whose emulator reports a late start
//! is therefore printed, not judged, on move quality (as `stack_e2e.rs` does after a HAL loop
//! stall); it must still complete without a fault. On a loaded VM even that fails now and then
//! (a slack-cable fault after such a stop), so the test is ignored by default.

use serde_json::Value;
use std::process::Command;

/// The late starts `cbrc-mcu-emu` reports in its exit line.
fn late_starts(stderr: &str) -> Option<u64> {
    let line = stderr.lines().find(|l| l.starts_with("cbrc-mcu-emu: stopped"))?;
    let rest = &line[line.find("late starts ")? + "late starts ".len()..];
    rest.split(|c: char| !c.is_ascii_digit()).next()?.parse().ok()
}

#[test]
#[ignore = "flaky on a loaded VM: a HAL stall longer than the MCU queue's 110 ms lead (seen: up to \
            121 ms, and I/O-thread stalls up to 299 ms, past the MCU's 250 ms watchdog) stops a \
            motor abruptly; the swing then slackened a cable (fault 0x1) in one CI run of two. \
            Passes on a quiet machine; run with --ignored"]
fn demo_over_the_serial_backend_completes_swing_free() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["demo", "--backend", "serial-emu", "--json"])
        .current_dir(dir.path())
        .output()
        .expect("run cbrc demo");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "cbrc demo --backend serial-emu: {stderr}");
    assert!(stderr.contains("serial backend"), "the HAL ran the serial backend: {stderr}");
    assert!(!stderr.contains("serial backend fault"), "{stderr}");
    let late = late_starts(&stderr).expect("the emulator's exit line");
    let v: Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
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
        if late > 0 {
            continue;
        }
        // The sim backend's end-to-end bound (5 mm on a loaded 2-core machine; the demo's
        // target is 2 mm on a quiet one).
        assert!(residual <= 5e-3, "residual swing {residual} m");
        assert!(pos_error <= 3e-3, "position error {pos_error} m");
    }
    if late > 0 {
        eprintln!("{late} late starts (a stall longer than the queue's lead): move quality printed, not judged");
    }
}

#[test]
fn late_starts_are_read_from_the_emulator_line() {
    let s = "x\ncbrc-mcu-emu: stopped; steps executed [1, 2], late starts 13, link faults in [0]\n";
    assert_eq!(late_starts(s), Some(13));
    assert_eq!(late_starts("cbrc-hal: exiting"), None);
}
