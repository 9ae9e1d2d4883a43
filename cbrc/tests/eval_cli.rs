//! `cbrc eval estimator` through the real binary: the JSON of the [estimator] issue, a
//! configuration file, and bad arguments.

mod common;

use common::{cbrc, json};

#[test]
fn eval_json_has_the_issue_keys_and_a_detected_slip() {
    // Tester's finding (2026-12-25): the detection time read 38.000000000000256 ms; milliseconds
    // are rounded to 1e-6 ms in the JSON.
    let out = cbrc(&["eval", "estimator", "--scenario", "step_loss", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let key = "\"step_loss_detect_ms\":";
    let at = text.find(key).expect("step_loss_detect_ms") + key.len();
    let number: String = text[at..].chars().take_while(|c| c.is_ascii_digit() || *c == '.').collect();
    let decimals = number.split('.').nth(1).map_or(0, str::len);
    assert!(!number.is_empty() && decimals <= 6, "step_loss_detect_ms = {number}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let list = v["scenarios"].as_array().expect("scenarios");
    assert_eq!(list.len(), 1);
    let s = &list[0];
    assert_eq!(s["name"], "step_loss");
    for key in ["pos_rmse_m", "swing_rmse_rad", "mass_err_rel", "step_loss_detect_ms", "pos_3d_rmse_m"] {
        assert!(s[key].as_f64().is_some_and(f64::is_finite), "{key} in {s}");
    }
    // The scenario slips a whole electrical cycle while moving: found within the issue's 200 ms.
    let detect_ms = s["step_loss_detect_ms"].as_f64().unwrap();
    assert!(detect_ms > 0.0 && detect_ms <= 200.0, "{s}");
    assert_eq!((s["slips_missed"].as_u64(), s["slips_not_injected"].as_u64()), (Some(0), Some(0)), "{s}");
    assert!(s["pos_rmse_m"].as_f64().unwrap() < 5e-3, "{s}");
    // The crane-frame position leaves the swings out; the 3-D position has them.
    assert!(s["pos_3d_rmse_m"].as_f64().unwrap() >= s["pos_rmse_m"].as_f64().unwrap(), "{s}");
    assert!(v["updates_per_s"].as_f64().is_some_and(|u| u > 0.0), "{v}");
}

#[test]
fn eval_with_a_config_file_and_no_slip_reports_null_detection() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crane.toml");
    // The prototype with a heavier load: the filter's configured mass follows the file.
    let text = include_str!("../../config/prototype.toml").replace("mass_kg = 0.55", "mass_kg = 0.65");
    assert!(text.contains("mass_kg = 0.65"));
    std::fs::write(&path, text).unwrap();
    let v = json(&[
        "eval",
        "estimator",
        "--config",
        path.to_str().unwrap(),
        "--scenario",
        "workspace",
        "--json",
        "--no-bench",
    ]);
    let s = &v["scenarios"][0];
    assert_eq!(s["name"], "workspace");
    assert!(s["step_loss_detect_ms"].is_null(), "{s}");
    assert!(s["mass_err_rel"].as_f64().unwrap() < 0.05, "{s}");
    assert!(v["updates_per_s"].is_null());
    // The file was used: the same scenario with the embedded prototype's load differs.
    let d = json(&["eval", "estimator", "--scenario", "workspace", "--json", "--no-bench"]);
    assert_ne!(s["pos_rmse_m"], d["scenarios"][0]["pos_rmse_m"], "{s} / {d}");
}

#[test]
fn bad_scenarios_and_configs_exit_2_naming_what_is_wrong() {
    let out = cbrc(&["eval", "estimator", "--scenario", "nope", "--no-bench"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("\"nope\"") && err.contains("workspace") && err.contains("single_hmcm1"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, format!("{}\n[bogus]\nx = 1\n", include_str!("../../config/prototype.toml"))).unwrap();
    let out = cbrc(&["eval", "estimator", "--config", path.to_str().unwrap(), "--no-bench"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("bogus") && err.contains("expected one of"), "{err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn seeds_report_the_spread_of_the_position_rmse() {
    let v = json(&["eval", "estimator", "--scenario", "noise_x3", "--seeds", "3", "--json", "--no-bench"]);
    let s = &v["scenarios"][0];
    // The crane-frame position's spread and the 3-D one's.
    for (spread, own) in [("pos_rmse_m_over_seeds", "pos_rmse_m"), ("pos_3d_rmse_m_over_seeds", "pos_3d_rmse_m")] {
        let sp = &s[spread];
        let f = |k: &str| sp[k].as_f64().unwrap_or_else(|| panic!("{k} in {sp}"));
        assert_eq!(sp["seeds"], 3);
        assert!(f("min") <= f("median") && f("median") <= f("max"), "{sp}");
        assert!(f("min") < f("max"), "three seeds, one figure: {sp}");
        // The scenario's own seed is 1, one of the three.
        let own = s[own].as_f64().unwrap();
        assert!(f("min") <= own && own <= f("max"), "{own} outside {sp}");
        assert!(sp["within_1mm"].as_u64().unwrap() <= 3);
    }
    // Without --seeds there is no spread; out of range is refused.
    let v = json(&["eval", "estimator", "--scenario", "noise_x3", "--json", "--no-bench"]);
    assert!(v["scenarios"][0].get("pos_rmse_m_over_seeds").is_none());
    assert!(v["scenarios"][0].get("pos_3d_rmse_m_over_seeds").is_none());
    let out = cbrc(&["eval", "estimator", "--seeds", "0", "--no-bench"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("1..=100"));
}

/// With a single cell, as on the paper's prototype, the evaluation says what that placement
/// cannot observe; the recommended placement leaves nothing unobservable.
#[test]
fn single_cell_scenarios_name_what_their_placement_cannot_observe() {
    let v = json(&["eval", "estimator", "--scenario", "single_hmcm1", "--json", "--no-bench"]);
    let s = &v["scenarios"][0];
    assert_eq!(s["cells"], serde_json::json!(["hmcm1.cable1"]), "{s}");
    assert_eq!(s["unobservable"], serde_json::json!(["alpha_x"]), "{s}");
    assert!(s["nees_mean"].as_f64().is_some(), "{s}");
    let w = json(&["eval", "estimator", "--scenario", "workspace", "--json", "--no-bench"]);
    let s = &w["scenarios"][0];
    assert_eq!(s["cells"], serde_json::json!(["hmcm1.cable1", "hmcm3.cable1"]), "{s}");
    assert_eq!(s["unobservable"], serde_json::json!([]), "{s}");
}
