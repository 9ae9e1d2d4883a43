//! `cbrc plan` and `cbrc bench planner` through the real binary: the JSON keys of the
//! [planner] issue, the trajectory CSV against its own kinematics (second differences), the
//! plot, the low-tension warning, and bad requests.

mod common;

use common::{cbrc, json};
use serde_json::Value;

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64().unwrap_or_else(|| panic!("{} is not a number in {v}", path.join(".")))
}

#[test]
fn plan_json_has_every_key_and_a_swing_free_plan() {
    let v = json(&["plan", "--from", "-0.1,0.05", "--to", "0.15,0.2", "--json"]);
    assert_eq!(v["mode"], "swing-free");
    assert_eq!(v["feasible"], true);
    for key in [
        "duration_s",
        "solve_ms",
        "qp_solves",
        "max_swing_rad",
        "residual_swing_m",
        "min_tension_n",
        "max_tension_n",
        "min_tension_at_s",
    ] {
        num(&v, &[key]);
    }
    for axis in ["x", "y"] {
        assert!(num(&v, &["pendulum_lengths_m", axis]) > 0.0);
        for key in ["alpha_min_rad", "alpha_max_rad", "dalpha_max", "ddalpha_max", "jerk_max"] {
            num(&v, &["limits", axis, key]);
        }
        assert!(num(&v, &["limits", axis, "alpha_min_rad"]) < num(&v, &["limits", axis, "alpha_max_rad"]));
    }
    let cable = v["min_tension_cable"].as_str().expect("min_tension_cable");
    assert!(cable.len() == 12 && cable.starts_with("hmcm") && cable.contains(".cable"), "{cable}");
    let (t, to, zv, zvd) = (
        num(&v, &["duration_s"]),
        num(&v, &["baselines", "time_optimal_s"]),
        num(&v, &["baselines", "zv_s"]),
        num(&v, &["baselines", "zvd_s"]),
    );
    // Shaping adds half a swing period (ZV) and a whole one (ZVD) to the time-optimal move.
    assert!(to < zv && zv < zvd, "{v}");
    let half_period_s = std::f64::consts::PI * (num(&v, &["pendulum_lengths_m", "y"]) / 9.81).sqrt();
    assert!((zv - to - half_period_s).abs() < 0.1 * half_period_s, "ZV adds {} s against {half_period_s} s", zv - to);
    // Swing-free: longer than the time-optimal move, shorter than ZV, no residual swing to speak of.
    assert!(to <= t && t < zv, "{v}");
    assert!(num(&v, &["residual_swing_m"]) <= 1e-3, "{v}");
    assert!(num(&v, &["qp_solves"]) >= 1.0);
}

#[test]
fn trajectory_csv_matches_its_header_and_its_kinematics() {
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("plan.csv");
    let svg = dir.path().join("plan.svg");
    let dt = 0.002;
    let v = json(&[
        "plan",
        "--from",
        "0,0",
        "--to",
        "0.2,-0.1",
        "--json",
        "--trajectory-out",
        csv.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
        "--dt",
        &dt.to_string(),
    ]);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("t,alpha_x,alpha_y,dalpha_x,dalpha_y,ddalpha_x,ddalpha_y,x,y,ddx,ddy"));
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|f| f.parse().expect("a number")).collect()).collect();
    assert!(rows.iter().all(|r| r.len() == 11));
    let duration = num(&v, &["duration_s"]);
    assert!((rows.last().unwrap()[0] - duration).abs() <= dt, "ends at {} s", rows.last().unwrap()[0]);
    // From the start to the goal (the start is snapped to whole motor steps: well within 1 mm).
    let (first, last) = (&rows[0], rows.last().unwrap());
    assert!(first[7].abs() < 1e-3 && first[8].abs() < 1e-3, "{first:?}");
    assert!((last[7] - 0.2).abs() < 1e-3 && (last[8] + 0.1).abs() < 1e-3, "{last:?}");
    // The accelerations are those of the positions: second differences, away from the ends.
    let mut worst = 0.0f64;
    let peak = rows.iter().map(|r| r[9].abs().max(r[10].abs())).fold(0.0, f64::max);
    for w in rows.windows(3) {
        if (w[2][0] - w[1][0] - dt).abs() > 1e-9 || (w[1][0] - w[0][0] - dt).abs() > 1e-9 {
            continue;
        }
        for (p, a) in [(7, 9), (8, 10)] {
            let fd = (w[2][p] - 2.0 * w[1][p] + w[0][p]) / (dt * dt);
            worst = worst.max((fd - w[1][a]).abs());
        }
    }
    assert!(peak > 0.1, "peak acceleration {peak} m/s²");
    assert!(worst < 0.02 * peak, "second differences differ from ddx/ddy by {worst} m/s² (peak {peak})");
    let plot = std::fs::read_to_string(&svg).unwrap();
    assert!(plot.contains("<svg") && plot.contains("</svg>"));
}

#[test]
fn a_cable_below_the_margin_on_the_plant_is_warned_of() {
    // Corner to corner: near x's span end one motor step rings HMCM 3's cables slack (README).
    let args = ["plan", "--from", "-0.3,-0.3", "--to", "0.3,0.3"];
    let text = cbrc(&args);
    assert!(text.status.success());
    let err = String::from_utf8_lossy(&text.stderr);
    assert!(err.contains("warning: on the plant, cable hmcm3.cable"), "{err}");
    assert!(err.contains("step_ripple_factor") && err.contains("x in ["), "{err}");
    // With --json too (tester, 2026-12-25: it was dropped), on stderr: stdout is the JSON alone.
    let out = cbrc(&[&args[..], &["--json"]].concat());
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("warning: on the plant, cable hmcm3.cable"), "--json: {err}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.trim_end().lines().count(), 1, "{stdout}");
    let v: Value = serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("not JSON: {e}: {stdout}"));
    assert!(num(&v, &["min_tension_n"]) < 0.5, "{v}");
    assert!(v["min_tension_cable"].as_str().unwrap().starts_with("hmcm3"));
    // And only then: a move whose cables stay above the margin prints nothing on stderr.
    let args = ["plan", "--from", "0,0", "--to", "0.1,0.1"];
    let v = json(&[&args[..], &["--json"]].concat());
    let quiet = cbrc(&args);
    let err = String::from_utf8_lossy(&quiet.stderr);
    assert_eq!(err.contains("warning:"), num(&v, &["min_tension_n"]) < 0.5, "{err} / {v}");
}

#[test]
fn bad_requests_exit_2_naming_what_is_wrong() {
    let cases: [(&[&str], &str); 5] = [
        (&["plan", "--from", "0.9,0", "--to", "0,0"], "outside the working range"),
        (&["plan", "--from", "0,0", "--to", "abc"], "is not X,Y"),
        (&["plan", "--from", "0,0", "--to", "0.1,NaN"], "--to"),
        (&["plan", "--from", "0,0", "--to", "0.1,0.1", "--dt", "0"], "allowed 1e-4 to 1 s"),
        (&["plan", "--from", "0,0", "--to", "0.1,0.1", "--mode", "fastest"], "swing-free"),
    ];
    for (args, needle) in cases {
        let out = cbrc(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(out.stdout.is_empty(), "{args:?}");
    }
}

/// A huge position or time step given is shown short, naming it and what is allowed.
#[test]
fn huge_numbers_in_a_request_are_shown_short() {
    let cases: [(&[&str], &str); 4] = [
        (
            &["plan", "--from", "1e300,0", "--to", "0,0"],
            "start x = 1e300 m is outside the working range [-0.35, 0.35] m",
        ),
        (
            &["plan", "--from", "0,0", "--to", "0,-1e300"],
            "goal y = -1e300 m is outside the working range [-0.35, 0.35] m",
        ),
        (
            &["plan", "--from", "0,0", "--to", "0.1,0.1", "--dt", "1e300"],
            "--dt = 1e300 is out of range: allowed 1e-4 to 1 s",
        ),
        (&["plan", "--from", "0,0", "--to", "0.1,0.1", "--dt", "1e-300"], "--dt = 1e-300 is out of range"),
    ];
    for (args, needle) in cases {
        let out = cbrc(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(err.trim_end().len() < 200, "{args:?}: short: {err}");
    }
}

#[test]
fn bench_planner_reports_both_modes() {
    let v = json(&["bench", "planner", "--json"]);
    assert!(num(&v, &["moves"]) >= 20.0);
    for mode in ["swing_free", "robust"] {
        for key in [
            "plan_ms_p50",
            "plan_ms_p99",
            "duration_ratio_to_time_optimal",
            "duration_ratio_to_zv",
            "residual_swing_m_max",
            "min_tension_margin_n",
        ] {
            num(&v, &[mode, key]);
        }
        assert!(num(&v, &[mode, "plan_ms_p50"]) <= num(&v, &[mode, "plan_ms_p99"]));
        assert!(num(&v, &[mode, "duration_ratio_to_time_optimal"]) >= 1.0);
        // The ZV move within the drum limits lasts at least the ZV baseline: a move within 0.9 of
        // the baseline is within 0.9 of it.
        assert!(
            num(&v, &[mode, "fraction_within_0_9_zv_within_limits"]) >= num(&v, &[mode, "fraction_within_0_9_zv"]),
            "{v}"
        );
    }
    num(&v, &["robust", "duration_ratio_to_zvd"]);
    // Swing-free plans leave no residual swing to speak of on the plant; robust ones beat ZVD.
    assert!(num(&v, &["swing_free", "residual_swing_m_max"]) <= 1e-3, "{v}");
    assert!(num(&v, &["robust", "duration_ratio_to_zvd"]) <= 1.0, "{v}");
}

/// A move from a point to itself is the empty plan, and the text says why (it was a 0.27 s
/// move in every mode that turned back below its start).
#[test]
fn a_move_to_the_start_itself_says_the_drums_are_there() {
    for mode in ["swing-free", "zv"] {
        let out = cbrc(&["plan", "--from", "0,0", "--to", "0,0", "--mode", mode]);
        assert!(out.status.success(), "{out:?}");
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(text.contains("within half a motor step") && text.contains("holds them"), "{mode}: {text}");
        let v = json(&["plan", "--from", "0,0", "--to", "0,0", "--mode", mode, "--json"]);
        assert!(num(&v, &["duration_s"]) <= 1e-3, "{mode}: {v}");
    }
}
