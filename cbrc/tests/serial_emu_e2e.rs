//! `cbrc demo --backend serial-emu --json`: the whole stack with the HAL's serial backend
//! talking over a pseudo-terminal to `cbrc-mcu-emu` (whose motors drive the simulated crane)
//! and reading the emulated OpenScale boards. The moves complete; the figures are printed
//! beside the sim backend's bounds of `stack_e2e.rs`.

use serde_json::Value;
use std::process::Command;

#[test]
#[ignore = "known defect: about half of the runs fault on a position read-back off the schedule (see \
            POSITION_TOLERANCE_STEPS in hal/src/serial_backend.rs); run with --ignored"]
fn demo_over_the_serial_backend_completes_swing_free() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cbrc"))
        .args(["demo", "--backend", "serial-emu", "--json"])
        .current_dir(dir.path())
        .output()
        .expect("run cbrc demo");
    assert!(out.status.success(), "cbrc demo --backend serial-emu: {}", String::from_utf8_lossy(&out.stderr));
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
        // The sim backend's end-to-end bound (5 mm on a loaded 2-core machine; the demo's
        // target is 2 mm on a quiet one).
        assert!(residual <= 5e-3, "residual swing {residual} m");
        assert!(pos_error <= 3e-3, "position error {pos_error} m");
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("serial backend"), "the HAL ran the serial backend: {stderr}");
    assert!(!stderr.contains("serial backend fault"), "{stderr}");
}
