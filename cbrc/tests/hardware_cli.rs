//! The hardware path's command lines through the real binaries: bad arguments give one clear
//! line and exit code 2; `cbrc ports` lists the ports (as JSON with `--json`).

use serde_json::Value;
use std::process::Command;

fn run(bin: &str, args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin).args(args).output().expect("run");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn hal_serial_arguments_are_checked() {
    let hal = env!("CARGO_BIN_EXE_cbrc-hal");
    let (code, _, err) = run(hal, &["--backend", "serial", "--instance", "clitest1"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--backend serial needs --port PATH"), "{err}");
    let (code, _, err) = run(hal, &["--backend", "usb", "--instance", "clitest2"]);
    assert_eq!(code, 2);
    assert!(err.contains("allowed \"sim\" or \"serial\""), "{err}");
    let (code, _, err) = run(hal, &["--port", "/dev/null", "--instance", "clitest3"]);
    assert_eq!(code, 2);
    assert!(err.contains("--port and --load-cell are for --backend serial"), "{err}");
    let (code, _, err) =
        run(hal, &["--backend", "serial", "--port", "/dev/null", "--load-cell-scale", "0", "--instance", "clitest4"]);
    assert_eq!(code, 2);
    assert!(err.contains("load-cell scale 0 N per unit out of range"), "{err}");
}

#[test]
fn emulator_arguments_are_checked() {
    let emu = env!("CARGO_BIN_EXE_cbrc-mcu-emu");
    let (code, _, err) = run(emu, &["--unit", "g"]);
    assert_eq!(code, 2);
    assert!(err.contains("--unit \"g\": allowed kg or lbs"), "{err}");
    let (code, _, err) = run(emu, &["--drop", "2000"]);
    assert_eq!(code, 2);
    assert!(err.contains("--drop 2000: per mille, allowed 0 to 1000"), "{err}");
}

#[test]
fn ports_lists_as_json() {
    let (code, out, err) = run(env!("CARGO_BIN_EXE_cbrc"), &["ports", "--json"]);
    assert_eq!(code, 0, "{err}");
    let v: Value = serde_json::from_str(&out).expect("one JSON object");
    let ports = v["ports"].as_array().expect("a ports array");
    for p in ports {
        assert!(p["path"].is_string() && p["kind"].is_string(), "{p}");
    }
}
