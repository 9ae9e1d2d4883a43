//! `cbrc tune` and `cbrc bench tune` run as a user runs them: the real binary, its exit codes,
//! its one JSON object, the configuration it writes; and `cbrc calibrate swing`'s arguments
//! (the configuration it writes is what tune starts from).

use serde_json::Value;
use std::process::{Command, Output};

fn cbrc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cbrc")).args(args).output().expect("run cbrc")
}

fn json_of(args: &[&str]) -> Value {
    let out = cbrc(args);
    assert!(out.status.success(), "cbrc {args:?} failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.trim_end().lines().count(), 1, "one JSON line on stdout: {text}");
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

const PROTOTYPE: &str = include_str!("../../config/prototype.toml");

/// A deliberately poor planner: a swing bound so tight that long moves are slow or cannot be
/// planned, and a wide tension margin.
fn poor_config(dir: &std::path::Path) -> std::path::PathBuf {
    let p = dir.join("poor.toml");
    let text =
        format!("{PROTOTYPE}\n# Deliberately poor.\n[planner]\nswing_max_rad = 0.03 # rad\ntension_margin_n = 1.5\n");
    std::fs::write(&p, text).unwrap();
    p
}

fn two_moves(dir: &std::path::Path) -> std::path::PathBuf {
    let p = dir.join("moves.toml");
    std::fs::write(
        &p,
        "[[move]]\nname = \"long\"\nfrom = [-0.3, -0.3]\nto = [0.3, 0.25]\n\n[[move]]\nname = \"back\"\nto = [-0.1, 0.0]\n",
    )
    .unwrap();
    p
}

#[test]
fn tuning_a_poor_configuration_finds_better_parameters_and_writes_a_clean_config() {
    let dir = tempfile::tempdir().unwrap();
    let poor = poor_config(dir.path());
    let out = dir.path().join("tuned.toml");
    let plot = dir.path().join("tradeoff.svg");
    let j = json_of(&[
        "tune",
        "--config",
        poor.to_str().unwrap(),
        "--param",
        "swing_max_rad=0.03:0.3:4",
        "--param",
        "tension_margin_n=0:1.5:2",
        "--json",
        "--out",
        out.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
    ]);
    assert_eq!(j["evaluated"], 9, "{j}");
    let (d, b) = (&j["default"], &j["best"]);
    assert_eq!(d["params"]["swing_max_rad"], 0.03);
    assert!(b["feasible"].as_bool().unwrap(), "{b}");
    let (dt, bt) = (d["duration_s_mean"].as_f64().unwrap(), b["duration_s_mean"].as_f64().unwrap());
    // Better on the objective (mean duration), with no failed move.
    assert!(bt < 0.9 * dt || d["failures"].as_u64().unwrap() > 0, "{d} {b}");
    assert!(b["objective"].as_f64().unwrap() < d["objective"].as_f64().unwrap(), "{d} {b}");
    assert_eq!(b["failures"], 0);
    eprintln!(
        "poor -> tuned: duration {dt:.3} -> {bt:.3} s, failures {} -> 0, objective improvement {} %",
        d["failures"], j["objective_improvement_pct"]
    );
    // The Pareto front: no member dominated by another.
    let front = j["pareto"].as_array().unwrap();
    assert!(!front.is_empty());
    for a in front {
        for c in front {
            let (at, ar) = (a["duration_s_mean"].as_f64().unwrap(), a["residual_swing_m_max"].as_f64().unwrap());
            let (ct, cr) = (c["duration_s_mean"].as_f64().unwrap(), c["residual_swing_m_max"].as_f64().unwrap());
            assert!(!(ct <= at && cr <= ar && (ct < at || cr < ar)), "{c} dominates {a}");
        }
    }
    // The written configuration differs from the input only on the changed [planner] keys,
    // keeping the comment of the edited line.
    let input = std::fs::read_to_string(&poor).unwrap();
    let written = std::fs::read_to_string(&out).unwrap();
    let changed: Vec<(&str, &str)> = input.lines().zip(written.lines()).filter(|(a, b)| a != b).collect();
    assert_eq!(input.lines().count(), written.lines().count(), "no line added or removed:\n{written}");
    assert!(!changed.is_empty() && changed.len() <= 2, "{changed:?}");
    for (a, b) in &changed {
        assert!(
            a.starts_with("swing_max_rad") || a.starts_with("tension_margin_n"),
            "only tuned keys change: {a} -> {b}"
        );
    }
    if let Some((_, b)) = changed.iter().find(|(a, _)| a.starts_with("swing_max_rad")) {
        assert!(b.ends_with("# rad"), "comment kept: {b}");
    }
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("<svg") && svg.contains("Pareto front"));
    // The tuned file is a valid configuration for the rest of the CLI.
    let again = json_of(&[
        "tune",
        "--config",
        out.to_str().unwrap(),
        "--param",
        "swing_max_rad=0.03:0.3:2",
        "--search",
        "grid",
        "--json",
    ]);
    assert_eq!(again["default"]["params"], b["params"]);
}

#[test]
fn the_same_seed_gives_the_same_result() {
    let dir = tempfile::tempdir().unwrap();
    let moves = two_moves(dir.path());
    let args = [
        "tune",
        "--moves",
        moves.to_str().unwrap(),
        "--search",
        "random",
        "--budget",
        "4",
        "--seed",
        "5",
        "--param",
        "swing_max_rad=0.05:0.3",
        "--param",
        "residual_tol_m=5e-5:2e-3",
        "--jobs",
        "2",
        "--json",
    ];
    let a = json_of(&args);
    let b = json_of(&args);
    for k in ["evaluated", "default", "best", "pareto"] {
        assert_eq!(a[k], b[k], "{k}");
    }
    assert_eq!(a["evaluated"], 5);
    // Another seed draws other candidates.
    let mut other = args;
    other[8] = "6";
    let c = json_of(&other);
    assert_ne!(a["pareto"], c["pareto"]);
    // One job gives the same as two.
    let mut one = args;
    one[14] = "1";
    assert_eq!(json_of(&one)["best"], a["best"]);
}

#[test]
fn nelder_mead_and_robust_evaluation_run_within_the_budget() {
    let dir = tempfile::tempdir().unwrap();
    let moves = two_moves(dir.path());
    let j = json_of(&[
        "tune",
        "--moves",
        moves.to_str().unwrap(),
        "--search",
        "nelder-mead",
        "--budget",
        "7",
        "--param",
        "swing_max_rad=0.03:0.3",
        "--param",
        "tension_margin_n=0:1.5",
        "--robust",
        "10",
        "--objective",
        "weighted:time=1,swing=0.5",
        "--json",
    ]);
    let n = j["evaluated"].as_u64().unwrap();
    assert!((4..=8).contains(&n), "{n}");
    assert!(j["best"]["score"].as_f64().unwrap() <= j["default"]["score"].as_f64().unwrap());
}

#[test]
fn bad_input_is_refused_with_what_is_allowed() {
    let dir = tempfile::tempdir().unwrap();
    let check = |args: &[&str], want: &[&str]| {
        let out = cbrc(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        for w in want {
            assert!(err.contains(w), "{args:?}: {err} lacks {w}");
        }
        assert!(out.stdout.is_empty());
    };
    check(&["tune", "--param", "swing=0:1"], &["unknown parameter", "swing_max_rad", "tension_margin_n"]);
    check(&["tune", "--param", "swing_max_rad=0.1:0.9"], &["(0, 0.6]"]);
    check(
        &["tune", "--param", "grid_steps=10:20:9", "--param", "time_tol_s=0.01:0.1:9", "--budget", "10"],
        &["81 points"],
    );
    check(&["tune", "--objective", "fastest"], &["allowed time, swing"]);
    check(&["tune", "--search", "nelder-mead", "--budget", "2"], &["at least 4 evaluations for 3 parameters"]);
    check(&["tune", "--robust", "80"], &["(0, 50]"]);
    check(&["tune", "--mode", "zv"], &["swing-free, robust"]);
    for empty in ["weighted:", "weighted:,"] {
        check(&["tune", "--objective", empty], &["weight list", "is empty", "weighted:time=A,swing=B,margin=C"]);
    }
    // Output paths are checked before the run (which takes minutes), not after it.
    let t0 = std::time::Instant::now();
    check(&["tune", "--out", "/nonexistent-cbrc/o.toml"], &["--out /nonexistent-cbrc/o.toml", "does not exist"]);
    check(&["tune", "--plot", "/nonexistent-cbrc/p.svg"], &["--plot", "/nonexistent-cbrc", "does not exist"]);
    check(&["tune", "--out", dir.path().to_str().unwrap()], &["--out", "is a directory"]);
    let file = dir.path().join("file");
    std::fs::write(&file, "").unwrap();
    let under_file = file.join("o.toml");
    check(&["tune", "--out", under_file.to_str().unwrap()], &["--out", "is not a directory"]);
    assert!(t0.elapsed().as_secs_f64() < 20.0, "refused before the run");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[[move]]\nname = \"too far\"\nfrom = [0, 0]\nto = [0, 0.45]\n").unwrap();
    check(&["tune", "--moves", bad.to_str().unwrap()], &["\"too far\"", "y = 0.45", "[-0.35, 0.35]"]);
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, format!("{PROTOTYPE}\n[planner]\nswing_max = 0.1\n")).unwrap();
    check(&["tune", "--config", cfg.to_str().unwrap()], &["swing_max", "swing_max_rad"]);
}

#[test]
fn a_failed_final_write_still_prints_the_results() {
    if !std::path::Path::new("/proc/self").is_dir() {
        return;
    }
    // /proc exists and is a directory, but takes no new files: the check before the run passes
    // and the write after it fails.
    let dir = tempfile::tempdir().unwrap();
    let moves = two_moves(dir.path());
    let args = [
        "tune",
        "--moves",
        moves.to_str().unwrap(),
        "--param",
        "swing_max_rad=0.05:0.3:2",
        "--out",
        "/proc/cbrc-tune-test.toml",
    ];
    let out = cbrc(&[&args[..], &["--json"]].concat());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("--out not written") && err.contains("/proc/cbrc-tune-test.toml"), "{err}");
    let j: Value = serde_json::from_slice(&out.stdout).expect("the results, one JSON object on stdout");
    assert_eq!(j["evaluated"], 3, "{j}");
    assert!(j["best"]["params"]["swing_max_rad"].is_number());
    // The text output too, without claiming the file was written.
    let out = cbrc(&args);
    assert_eq!(out.status.code(), Some(1));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("best (#") && !text.contains("wrote"), "{text}");
}

#[test]
fn calibrate_swing_refuses_options_of_the_other_source() {
    let check = |args: &[&str], want: &[&str]| {
        let out = cbrc(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        for w in want {
            assert!(err.contains(w), "{args:?}: {err} lacks {w}");
        }
        assert!(out.stdout.is_empty());
    };
    check(&["calibrate", "swing"], &["<LOG|--live>"]);
    check(&["calibrate", "swing", "run.mcap", "--duration", "10"], &["--duration", "LOG"]);
    check(&["calibrate", "swing", "run.mcap", "--instance", "crane7"], &["--instance", "LOG"]);
    check(&["calibrate", "swing", "run.mcap", "--live"], &["--live", "LOG"]);
    check(&["calibrate", "swing", "--live", "--duration", "2"], &["--duration 2", "[5, 600]"]);
    check(&["calibrate", "swing", "--live", "--out", "/nonexistent-cbrc/c.toml"], &["--out", "does not exist"]);
}

#[test]
fn bench_tune_reports_candidates_per_second() {
    let j = json_of(&["bench", "tune", "--candidates", "2", "--json"]);
    assert!(j["candidates_per_s"].as_f64().unwrap() > 0.0);
    assert_eq!(j["moves"], 8);
    assert!(j["simulated_s_per_candidate"].as_f64().unwrap() > 40.0, "{j}");
}
