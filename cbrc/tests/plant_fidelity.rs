//! The plant follows what it is given: a plan written with coarse knots (`cbrc plan --dt`)
//! is simulated from its speed and acceleration columns as the plan itself, not a polyline
//! between the knots; a push gives the impulse F·duration, whatever its duration.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

fn cbrc(args: &[&str]) -> Value {
    let out = Command::new(env!("CARGO_BIN_EXE_cbrc")).args(args).output().expect("run cbrc");
    assert!(out.status.success(), "cbrc {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Plans the same move with knots every `dt` and simulates the CSV; returns the sim's JSON.
fn plan_then_sim(dir: &Path, dt: &str, keep_columns: Option<usize>) -> Value {
    let csv = dir.join(format!("plan_{dt}.csv"));
    let c = csv.to_str().unwrap();
    cbrc(&["plan", "--from", "0,0", "--to", "0.2,0.1", "--dt", dt, "--trajectory-out", c, "--json"]);
    if let Some(n) = keep_columns {
        let text = std::fs::read_to_string(&csv).unwrap();
        let cut: String = text.lines().map(|l| l.split(',').take(n).collect::<Vec<_>>().join(",") + "\n").collect();
        std::fs::write(&csv, cut).unwrap();
    }
    cbrc(&["sim", c, "--json"])
}

/// At 50 ms knots the plan's own figures (those of 1 ms knots) come back: no slack, the same
/// residual swing and least tension. Angles alone (linear interpolation) slacken a cable.
#[test]
fn coarse_plan_csv_is_simulated_as_the_plan() {
    let dir = tempfile::tempdir().unwrap();
    let fine = plan_then_sim(dir.path(), "0.001", None);
    let coarse = plan_then_sim(dir.path(), "0.05", None);
    let f = |v: &Value, k: &str| v[k].as_f64().unwrap();
    assert_eq!(coarse["slack_events"], 0, "{coarse}");
    assert!((f(&coarse, "residual_swing_m") - f(&fine, "residual_swing_m")).abs() < 2e-5, "{coarse} vs {fine}");
    assert!((f(&coarse, "min_tension_n") - f(&fine, "min_tension_n")).abs() < 0.05, "{coarse} vs {fine}");
    let linear = plan_then_sim(dir.path(), "0.05", Some(3));
    assert!(linear["slack_events"].as_u64().unwrap() > 0, "angles only, 50 ms: {linear}");
}

/// A trajectory CSV with a UTF-8 byte-order mark before the header is read.
#[test]
fn trajectory_csv_with_bom_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("plan.csv");
    let c = csv.to_str().unwrap();
    cbrc(&["plan", "--from", "0,0", "--to", "0.1,0", "--trajectory-out", c, "--json"]);
    let plain = cbrc(&["sim", c, "--json"]);
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, format!("\u{feff}{text}")).unwrap();
    let bom = cbrc(&["sim", c, "--json"]);
    assert_eq!(plain["residual_swing_m"], bom["residual_swing_m"]);
}

/// `sim --push`: the swing from rest is proportional to the push's duration, from far below a
/// physics sub-step (0.2 ms) to several.
#[test]
fn push_swing_is_proportional_to_duration() {
    let swing = |d: &str| {
        let push = format!("load,0.5,{d},0,2,0");
        cbrc(&["sim", "--from", "0,0", "--to", "0,0", "--push", &push, "--json"])["max_swing_rad"].as_f64().unwrap()
    };
    let reference = swing("0.001") / 1e-3;
    for (d, dur) in [("1e-6", 1e-6), ("0.0001", 1e-4), ("0.00015", 1.5e-4), ("0.0004", 4e-4)] {
        let per_s = swing(d) / dur;
        assert!((per_s / reference - 1.0).abs() < 0.01, "{d} s: {per_s} vs {reference} rad/s");
    }
}
