//! `cbrc sim` and `cbrc bench sim` through the real binary.

use serde_json::Value;
use std::process::Command;

fn cbrc(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cbrc")).args(args).output().expect("run cbrc")
}

#[test]
fn naive_move_reports_every_key_and_swings() {
    let out = cbrc(&["sim", "--from", "-0.3,0", "--to", "0.3,0", "--observe-s", "3", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    for key in [
        "duration_s",
        "max_swing_rad",
        "residual_swing_m",
        "min_tension_n",
        "max_tension_n",
        "slack_events",
        "realtime_factor",
    ] {
        assert!(v[key].is_number(), "{key} missing in {v}");
    }
    assert!(v["steps_lost"]["x"].is_i64() && v["steps_lost"]["y"].is_i64());
    // An unshaped move along x leaves the frame swinging: millimetres at least.
    assert!(v["residual_swing_m"].as_f64().unwrap() > 1e-3);
    assert!(v["min_tension_n"].as_f64().unwrap() >= 0.0);
}

#[test]
fn bad_trajectory_files_exit_2_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("missing.csv", "t,alpha_x\n0,1\n", "alpha_y"),
        ("nan.csv", "t,alpha_x,alpha_y\n0,10,10\n0.1,NaN,10\n", "line 3"),
        ("backwards.csv", "t,alpha_x,alpha_y\n0,10,10\n0.2,10,10\n0.1,10,10\n", "line 4"),
    ];
    for (name, text, needle) in cases {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let out = cbrc(&["sim", path.to_str().unwrap(), "--json"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(needle), "{name}: {err}");
        assert!(out.stdout.is_empty());
    }
    let out = cbrc(&["sim", "--from", "0.9,0", "--to", "0,0"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn bench_sim_prints_json() {
    let out = cbrc(&["bench", "sim", "--seconds", "1", "--repeat", "1", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["realtime_factor_median"].as_f64().unwrap() > 0.0);
}
