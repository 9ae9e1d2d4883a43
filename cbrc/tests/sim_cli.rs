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

/// `a` then `b`.
fn cat<'a>(a: &[&'a str], b: &[&'a str]) -> Vec<&'a str> {
    a.iter().chain(b).copied().collect()
}

const NAIVE: [&str; 5] = ["sim", "--from", "0,0", "--to", "0.1,0"];

/// Runs `cbrc` expecting exit code 2, one line on stderr containing every `want`, none of
/// `unwanted` (internal field names), and nothing on stdout.
fn refused(args: &[&str], want: &[&str], unwanted: &[&str]) {
    let out = cbrc(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: one line: {err}");
    for w in want {
        assert!(err.contains(w), "{args:?}: {err} lacks {w:?}");
    }
    for u in unwanted {
        assert!(!err.contains(u), "{args:?}: {err} names {u:?}");
    }
    assert!(out.stdout.is_empty(), "{args:?}: {}", String::from_utf8_lossy(&out.stdout));
}

#[test]
fn trajectories_longer_than_the_cap_are_refused_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.csv");
    std::fs::write(&path, "t,alpha_x,alpha_y\n0,30,30\n1e9,30,30\n").unwrap();
    let p = path.to_str().unwrap();
    let t0 = std::time::Instant::now();
    refused(&["sim", p, "--json"], &[&format!("trajectory {p}:"), "lasts 1e9 s", "at most 3600 s"], &[]);
    // Just over the cap is refused too; the cap itself is the limit, not a rounding of it.
    std::fs::write(&path, "t,alpha_x,alpha_y\n0,30,30\n3600.5,30,30\n").unwrap();
    refused(&["sim", p], &["3600.5 s", "at most 3600 s"], &[]);
    // A naive move made that long by a tiny speed limit, before it is sampled.
    refused(
        &["sim", "--from", "0,0", "--to", "0.1,0", "--v-max", "1e-3"],
        &["naive move would last", "at most 3600 s", "--v-max"],
        &[],
    );
    assert!(t0.elapsed().as_secs_f64() < 30.0, "refused without running");
}

#[test]
fn pushes_that_would_never_act_are_refused() {
    let with = |extra: &[&'static str]| cat(&NAIVE, extra);
    // The run is the motion (0.847 s) and --observe-s (5 s by default).
    refused(
        &with(&["--push", "load,100,0.1,1,0,0"]),
        &["--push load,100,0.1,1,0,0", "T = 100 s", "end of the run at 5.847 s", "--observe-s 5 s", "before 5.847 s"],
        &[],
    );
    refused(&with(&["--push", "frame,1,0.1,1,0,0", "--observe-s", "0.1"]), &["end of the run at 0.947 s"], &[]);
    refused(&with(&["--push", "load,1,0,1,0,0"]), &["--push", "duration 0 s", "(0, 3600] s"], &[]);
    refused(&with(&["--push", "load,1,-2,1,0,0"]), &["--push", "duration -2 s", "(0, 3600] s"], &[]);
    refused(&with(&["--push", "load,-1,1,1,0,0"]), &["--push", "0 s or later"], &[]);
    // A push inside the run acts: the load swings more than without it.
    let swing = |extra: &[&'static str]| -> f64 {
        let args: Vec<&str> = with(&[&["--json"][..], extra].concat());
        let out = cbrc(&args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: Value = serde_json::from_slice(&out.stdout).unwrap();
        v["max_swing_rad"].as_f64().unwrap()
    };
    let (quiet, pushed) = (swing(&[]), swing(&["--push", "load,5,0.1,0,3,0"]));
    assert!(pushed > quiet + 1e-3, "{quiet} -> {pushed}");
}

#[test]
fn the_residual_swing_names_the_window_it_was_measured_in() {
    let run = |observe: &str| -> String {
        let out = cbrc(&["sim", "--from", "0,0", "--to", "0.1,0", "--observe-s", observe]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    let five = run("5");
    assert!(five.contains("then 5.0 s observed") && five.contains("mm in the 5 s after the motion"), "{five}");
    let short = run("0.25");
    assert!(short.contains("then 0.25 s observed") && short.contains("mm in the 0.25 s after the motion"), "{short}");
    // Longer than 5 s: the residual still uses the first 5 s.
    let long = run("7");
    assert!(long.contains("then 7.0 s observed") && long.contains("mm in the 5 s after the motion"), "{long}");
    // No window, no residual swing.
    for bad in ["0", "-1", "3601", "nan"] {
        refused(
            &["sim", "--from", "0,0", "--to", "0.1,0", &format!("--observe-s={bad}")],
            &["--observe-s", "allowed (0, 3600] s"],
            &["observe_s", "invalid run option"],
        );
    }
}

#[test]
fn errors_name_the_option_and_what_is_allowed() {
    let nav = |extra: &[&'static str]| cat(&NAIVE, extra);
    refused(&nav(&["--v-max", "0"]), &["--v-max 0", "speed", "(0, 10000]"], &["v_max_rad_s", "--a-max"]);
    refused(&nav(&["--a-max", "-1"]), &["--a-max -1", "acceleration"], &["a_max_rad_s2"]);
    refused(&nav(&["--j-max", "inf"]), &["--j-max inf", "jerk"], &["j_max_rad_s3"]);
    refused(
        &["sim", "--from", "0,0", "--to", "9,0"],
        &["--to 9,0", "x = 9 m", "span [-0.45, 0.45] m", "working range"],
        &[],
    );
    // The naive move's limits do not apply to a trajectory file.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.csv");
    std::fs::write(&path, "t,alpha_x,alpha_y\n0,30,30\n1,30,70\n").unwrap();
    let p = path.to_str().unwrap();
    refused(&["sim", p, "--v-max", "1"], &["--v-max", "TRAJECTORY.csv"], &[]);
    // A value out of range in a file names the file like the other CSV errors.
    refused(&["sim", p], &[&format!("trajectory {p}: line 3"), "alpha_y"], &[]);
    // Without a source, the usage names both.
    refused(&["sim"], &["TRAJECTORY.csv", "--from"], &[]);
    // bench sim: one range, in the option's name.
    refused(&["bench", "sim", "--seconds", "0", "--repeat", "1"], &["--seconds", "(0, 3600]"], &["simulated_s"]);
    let out = cbrc(&["bench", "sim", "--seconds", "0.5", "--repeat", "1", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

#[test]
fn output_paths_are_checked_before_the_run_and_results_survive_a_failed_write() {
    let with = |extra: &[&'static str]| cat(&NAIVE, extra);
    refused(&with(&["--plot", "/nonexistent-cbrc/p.svg"]), &["--plot", "/nonexistent-cbrc", "does not exist"], &[]);
    refused(&with(&["--trace", "/nonexistent-cbrc/t.csv"]), &["--trace", "does not exist"], &[]);
    let dir = tempfile::tempdir().unwrap();
    refused(&cat(&NAIVE, &["--trace", dir.path().to_str().unwrap()]), &["--trace", "is a directory"], &[]);
    // A directory that exists but takes no files: the results are printed, then exit 1.
    if std::path::Path::new("/proc/self").is_dir() {
        let out = cbrc(&with(&["--json", "--trace", "/proc/cbrc-sim-test.csv"]));
        assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
        let v: Value = serde_json::from_slice(&out.stdout).expect("the results on stdout");
        assert!(v["max_swing_rad"].is_number());
        assert!(String::from_utf8_lossy(&out.stderr).contains("--trace not written"));
        let out = cbrc(&with(&["--plot", "/proc/cbrc-sim-test.svg"]));
        assert_eq!(out.status.code(), Some(1));
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("residual") && !text.contains("plot:"), "{text}");
    }
}

/// A trajectory the simulated crane will not follow as written is run, with a warning on stderr
/// naming what: a drum speed above the configured limit (a tester's 1800 rad/s against 20 ran
/// with no word), knots too far apart for a faithful replay. A plan's own CSV gets none.
#[test]
fn trajectories_past_the_drum_limits_or_too_coarse_are_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let fast = dir.path().join("fast.csv");
    std::fs::write(&fast, "t,alpha_x,alpha_y\n0,21.88,21.88\n0.01,22.5,21.88\n").unwrap();
    let out = cbrc(&["sim", fast.to_str().unwrap(), "--observe-s", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("warning") && err.contains("drum speed up to 62 rad/s on axis x") && err.contains("20 rad/s"),
        "{err}"
    );
    let coarse = dir.path().join("coarse.csv");
    std::fs::write(&coarse, "t,alpha_x,alpha_y\n0,21.88,21.88\n1,22.88,21.88\n").unwrap();
    let out = cbrc(&["sim", coarse.to_str().unwrap(), "--observe-s", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.contains("knots up to 1 s apart"), "{err}");
    assert!(!err.contains("drum speed"), "{err}");
    let planned = dir.path().join("plan.csv");
    let out = cbrc(&["plan", "--from", "-0.2,0", "--to", "0.2,0.1", "--trajectory-out", planned.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = cbrc(&["sim", planned.to_str().unwrap(), "--observe-s", "1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !err.contains("warning"), "{err}");
}
