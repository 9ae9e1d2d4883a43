//! The `cbrc design` commands run as a user runs them: the real binary, its exit
//! codes, its stdout (one JSON object with --json) and its files.

use serde_json::Value;
use std::path::{Path, PathBuf};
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

/// A file path in its own scratch directory, removed when the value is dropped.
struct Scratch {
    _dir: tempfile::TempDir,
    path: PathBuf,
}

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.path
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.path
    }
}

fn tmp(name: &str) -> Scratch {
    let dir = tempfile::Builder::new().prefix("cbrc-design-cli-").tempdir().unwrap();
    let path = dir.path().join(name);
    Scratch { _dir: dir, path }
}

/// Bad input: exit code 2, one line on stderr naming the problem, nothing on stdout.
fn assert_input_error(args: &[&str], must_contain: &str) {
    let out = cbrc(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "cbrc {args:?}: {err}");
    assert!(err.contains(must_contain), "cbrc {args:?}: stderr {err:?} should name {must_contain:?}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(out.stdout.is_empty());
}

#[test]
fn ik_and_fk_round_trip_through_the_binary() {
    let ik = json_of(&["design", "ik", "--axis", "x", "--x", "-0.2", "--json"]);
    let alpha = ik["alpha_rad"].as_f64().unwrap();
    assert!((ik["l_l_m"].as_f64().unwrap() - 0.7).abs() < 1e-12);
    let fk = json_of(&["design", "fk", "--axis", "x", "--alpha", &alpha.to_string(), "--json"]);
    assert!((fk["x_m"].as_f64().unwrap() + 0.2).abs() < 1e-9);
    assert!((fk["dx_dalpha_m_per_rad"].as_f64().unwrap() - ik["dx_dalpha_m_per_rad"].as_f64().unwrap()).abs() < 1e-12);
    // The prototype's span end under P_b1 is about 63.5 rad (10 turns).
    let end = json_of(&["design", "ik", "--axis", "y", "--x", "-0.5", "--json"]);
    assert!((end["alpha_rad"].as_f64().unwrap() - 63.45).abs() < 0.05);
    // Both say whether the position is inside the working range (x in [-0.35, 0.35] m).
    assert_eq!(ik["in_working_range"], true);
    assert_eq!(fk["in_working_range"], true);
    assert_eq!(end["in_working_range"], false);
    let far =
        json_of(&["design", "fk", "--axis", "y", "--alpha", &end["alpha_rad"].as_f64().unwrap().to_string(), "--json"]);
    assert_eq!(far["in_working_range"], false);
}

#[test]
fn tension_reproduces_fig7_mid_span() {
    let v = json_of(&["design", "tension", "--d", "0.5", "--points", "101", "--json"]);
    let s = v["s"].as_array().unwrap();
    let t1 = v["t1"].as_array().unwrap();
    assert_eq!(s.len(), 101);
    assert_eq!(v["t2"].as_array().unwrap().len(), 101);
    let mid = t1[50].as_f64().unwrap();
    let theta = (0.5f64 / 0.5).atan();
    assert!((mid - 1.0 / (2.0 * theta.cos())).abs() < 1e-12);
    assert!((t1[0].as_f64().unwrap() - 1.0).abs() < 1e-12);
}

#[test]
fn tension_sweep_shows_the_jump_near_0_30_and_plots() {
    let plot = tmp("sweep.svg");
    let v = json_of(&[
        "design",
        "tension-sweep",
        "--d-min",
        "0.1",
        "--d-max",
        "0.6",
        "--steps",
        "51",
        "--json",
        "--plot",
        plot.to_str().unwrap(),
    ]);
    let d = v["d"].as_array().unwrap();
    let s = v["s_at_max"].as_array().unwrap();
    let jump = d.iter().zip(s).find(|(_, s)| s.as_f64().unwrap() == 0.0).map(|(d, _)| d.as_f64().unwrap()).unwrap();
    assert!((jump - 0.30).abs() <= 0.011, "jump at {jump}");
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("<svg") && svg.contains("T1max"));
}

#[test]
fn errors_report_compensation() {
    let v = json_of(&["design", "errors", "--axis", "y", "--points", "19", "--json"]);
    assert_eq!(v["lambda_x_m_per_n"].as_array().unwrap().len(), 19);
    let unc = v["max_error_uncompensated_m"].as_f64().unwrap();
    let comp = v["max_error_compensated_m"].as_f64().unwrap();
    assert!(unc > 1e-5 && comp < 1e-9, "{unc} {comp}");
    assert_eq!(v["compensation_unreachable"].as_array().unwrap().len(), 0, "{v}");
    // Cables so soft (EA = 1 N) that no drum angle puts the load near the span ends: those
    // points are reported as not reachable (a "compensated" error larger than the uncompensated
    // one was shown as the compensated error).
    let cfg = tmp("soft.toml");
    let proto = cbrc_model_proto();
    assert!(proto.contains("cable_ea_n = 13000.0"));
    std::fs::write(&cfg, proto.replace("cable_ea_n = 13000.0", "cable_ea_n = 1")).unwrap();
    let v = json_of(&["design", "errors", "--points", "5", "--json", "--config", cfg.to_str().unwrap()]);
    let unreachable = v["compensation_unreachable"].as_array().unwrap();
    assert!(!unreachable.is_empty() && unreachable.len() < 5, "{v}");
    assert!(unreachable[0]["why"].as_str().unwrap().contains("cannot reach"), "{v}");
    let comp = v["max_error_compensated_m"].as_f64().unwrap();
    assert!(comp < 1e-9, "the reachable points are compensated: {v}");
}

#[test]
fn bad_input_exits_2_with_one_line() {
    assert_input_error(&["design", "tension", "--d", "-1"], "--d = -1");
    assert_input_error(&["design", "ik", "--x", "0.7"], "outside the span");
    assert_input_error(&["design", "fk", "--alpha", "-3"], "alpha = -3");
    assert_input_error(&["design", "tension-sweep", "--d-min", "0.5", "--d-max", "0.2"], "--d-max");
    let cfg = tmp("unknown.toml");
    std::fs::write(&cfg, cbrc_model_proto().replace("mass_kg = 0.55", "mass_kg = 0.55\ncolour = \"red\"")).unwrap();
    assert_input_error(&["design", "ik", "--x", "0", "--config", cfg.to_str().unwrap()], "colour");
    let cfg = tmp("negative.toml");
    std::fs::write(&cfg, cbrc_model_proto().replacen("pulley_radius_m = 0.015", "pulley_radius_m = -0.015", 1))
        .unwrap();
    assert_input_error(&["design", "ik", "--x", "0", "--config", cfg.to_str().unwrap()], "modules.x.pulley_radius_m");
    assert_input_error(&["design", "ik", "--x", "0", "--config", "/nonexistent/crane.toml"], "/nonexistent/crane.toml");
    assert_input_error(&["design", "ik", "--x", "zero"], "zero");
}

/// A huge number given is shown short (not in 300 digits), still naming the value and what is allowed.
#[test]
fn huge_numbers_are_shown_short_with_what_is_allowed() {
    for (args, want) in [
        (
            &["design", "fk", "--alpha", "1e300"][..],
            "alpha = 1e300 rad is outside [0, 63.45168272] rad, the drum angles of the span",
        ),
        (&["design", "ik", "--x", "-1e300"], "x = -1e300 m is outside the span [-0.5, 0.5] m"),
        (&["design", "tension", "--d", "-1e300"], "--d = -1e300 is out of range"),
        (&["design", "tension", "--d=-1e-300"], "--d = -1e-300 is out of range"),
        (
            &["design", "tension-sweep", "--d-min", "1e300", "--d-max", "1e299"],
            "--d-max = 1e299 is out of range: must be greater than --d-min = 1e300",
        ),
        (&["design", "resonance", "--max-rate", "1e300"], "--max-rate = 1e300 is out of range: allowed (0, 2000]"),
        (&["design", "observability", "--horizon-s", "1e300"], "--horizon-s 1e300: allowed 0.1 to 60 s"),
    ] {
        let out = cbrc(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_input_error(args, want);
        assert!(err.trim_end().len() < 200, "cbrc {args:?}: short: {err}");
    }
}

fn cbrc_model_proto() -> String {
    std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/prototype.toml")).unwrap()
}

#[test]
fn vrd_writes_every_format_and_round_trips() {
    for ext in ["csv", "dxf", "svg"] {
        let out = tmp(&format!("drum.{ext}"));
        let v =
            json_of(&["design", "vrd", "--axis", "x", "--out", out.to_str().unwrap(), "--points", "2000", "--json"]);
        assert_eq!(v["feasible"], Value::Bool(true));
        assert!(v["round_trip_max_rel_err"].as_f64().unwrap() <= 1e-6);
        assert!(v["alpha_max_rad"].as_f64().unwrap() > v["alpha_min_rad"].as_f64().unwrap());
        assert!(v["radius_min_m"].as_f64().unwrap() > 0.0);
        assert_eq!(v["points"].as_u64(), Some(2000));
        let text = std::fs::read_to_string(&out).unwrap();
        match ext {
            "csv" => {
                let mut lines = text.lines();
                assert_eq!(lines.next(), Some("x_m,y_m,z_m"));
                let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|f| f.parse().unwrap()).collect()).collect();
                assert_eq!(rows.len(), 2000);
                // A helix: z grows by the groove pitch per turn, monotonically.
                assert!(rows.windows(2).all(|w| w[1][2] > w[0][2]));
                let turns = v["turns"].as_f64().unwrap();
                let pitch = v["groove_pitch_m"].as_f64().unwrap();
                assert!(
                    (rows[1999][2] - turns * pitch).abs() < 0.05 * turns * pitch,
                    "{} vs {}",
                    rows[1999][2],
                    turns * pitch
                );
            }
            "dxf" => assert_eq!(text.matches("\nVERTEX\n").count(), 2000),
            _ => assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>")),
        }
    }
    let exact =
        json_of(&["design", "vrd", "--axis", "y", "--exact-arcs", "--out", tmp("y.svg").to_str().unwrap(), "--json"]);
    assert!(exact["round_trip_max_rel_err"].as_f64().unwrap() <= 1e-6);
    assert!(exact["arc_models_max_diff_m"].as_f64().unwrap() > 1e-3);
}

#[test]
fn vrd_refuses_an_impossible_drum_and_unknown_formats() {
    let cfg = tmp("wide-crd.toml");
    std::fs::write(&cfg, cbrc_model_proto().replacen("crd_radius_m = 0.010", "crd_radius_m = 0.2", 1)).unwrap();
    let out = tmp("never.svg");
    assert_input_error(
        &["design", "vrd", "--config", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()],
        "c_d = 0.5",
    );
    assert!(!out.exists());
    assert_input_error(&["design", "vrd", "--out", tmp("drum.step").to_str().unwrap()], ".csv, .dxf or .svg");
}

#[test]
fn taut_reports_each_positions_margin_the_box_and_the_plants_single_step() {
    let v = json_of(&["design", "taut", "--points", "15", "--plant", "--json"]);
    let t_min = v["tension_min_n"].as_f64().unwrap();
    let extra = v["tension_margin_n"].as_f64().unwrap();
    assert_eq!(t_min, 0.5);
    let boxes = &v["taut_box_m"];
    let swing_free = &boxes["swing_free"];
    let axes = v["axes"].as_array().unwrap();
    assert_eq!(axes.len(), 2);
    for (axis, name) in axes.iter().zip(["x", "y"]) {
        assert_eq!(axis["axis"], name);
        let points = axis["points"].as_array().unwrap();
        assert_eq!(points.len(), 15);
        let range = v["working_range_m"][name].as_array().unwrap();
        let pos = |p: &Value| p[format!("{name}_m")].as_f64().unwrap();
        assert_eq!(pos(&points[0]), range[0].as_f64().unwrap());
        assert_eq!(pos(&points[14]), range[1].as_f64().unwrap());
        let [lo, hi] = [0, 1].map(|i| swing_free[name][i].as_f64().unwrap());
        for p in points {
            let (st, rip, margin) =
                (p["static_n"].as_f64().unwrap(), p["ripple_n"].as_f64().unwrap(), p["margin_n"].as_f64().unwrap());
            assert!((margin - (st - rip - t_min)).abs() < 1e-9, "{p}");
            assert!(st > 0.0 && rip > 0.0, "{p}");
            assert!(p["cable"].as_str().unwrap().starts_with("hmcm"), "{p}");
            // The box is where every cable clears tension_min_n + tension_margin_n over its ripple:
            // the positions along the centre line inside it do.
            if (lo..=hi).contains(&pos(p)) {
                assert!(margin >= extra - 1e-9, "inside the box at {}: {p}", pos(p));
            }
            let plant = p["plant_lowest_n"].as_f64().unwrap();
            assert!((0.0..=st + 0.05).contains(&plant), "{p}");
            // Where the plant's cable stays taut, its drop is within the model's measured
            // accuracy (README, Designing a crane: 0.38-1.12 x over the span).
            if plant > 0.01 && p["plant_lowest_cable"] == p["cable"] {
                let ratio = (st - plant) / rip;
                assert!((0.35..=1.2).contains(&ratio), "plant drop / model ripple {ratio} at {p}");
            }
        }
    }
    // At the x span end one step from rest alone takes HMCM 3's cable below tension_min_n on
    // the plant (whatever the plan), and the box ends before it; at the centre it does not.
    let x_points = axes[0]["points"].as_array().unwrap();
    assert!(x_points[14]["plant_lowest_n"].as_f64().unwrap() < t_min, "{}", x_points[14]);
    assert!(x_points[14]["margin_n"].as_f64().unwrap() < 0.0);
    assert!(x_points[7]["plant_lowest_n"].as_f64().unwrap() > t_min + 1.0, "{}", x_points[7]);
    assert!(swing_free["x"][1].as_f64().unwrap() < 0.35);
    // Robust mode's box (the lighter load) lies within the swing-free one.
    assert!(boxes["robust"]["x"][1].as_f64().unwrap() <= swing_free["x"][1].as_f64().unwrap());
    let svg = tmp("taut.svg");
    let plotted = json_of(&["design", "taut", "--points", "5", "--json", "--plot", svg.to_str().unwrap()]);
    assert_eq!(plotted["axes"][0]["points"].as_array().unwrap().len(), 5);
    let drawing = std::fs::read_to_string(&*svg).unwrap();
    assert!(drawing.starts_with("<svg") && drawing.contains("tension_min_n"), "{}", &drawing[..200.min(drawing.len())]);
    // Without --plant: no plant columns; the text names the box.
    let quick = json_of(&["design", "taut", "--json"]);
    assert!(quick["axes"][0]["points"][0].get("plant_lowest_n").is_none());
    let out = cbrc(&["design", "taut", "--points", "3"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("Taut box") && text.contains("tension_min_n = 0.500 N"), "{text}");
    assert_input_error(&["design", "taut", "--points", "1"], "--points = 1 is out of range: allowed 2 to 10000");
}

/// The frequency (Hz) HMCM 3's cable 1 rings at after one x step from rest at the centre,
/// measured on the plant directly: the mean spacing of its tension minima over 0.3 s. The
/// independent figure the resonance sweep's deepest rate should match.
fn one_x_step_ringing_hz_at_centre() -> f64 {
    use cbrc_model::config::CraneConfig;
    use cbrc_model::plant::{self, Plant, Start};
    use cbrc_planner::plant_eval::plant_params;
    use cbrc_planner::{CraneState, Planner, PlannerParams};
    let cfg = CraneConfig::prototype();
    let pp = plant_params(&cfg).unwrap();
    let planner = Planner::new(&cfg, PlannerParams::default()).unwrap();
    let st = CraneState::at_rest(planner.model(), 0.0, 0.0).unwrap();
    let counts = [
        pp.steps_from_alpha(plant::Axis::X, st.alpha.x.alpha_rad),
        pp.steps_from_alpha(plant::Axis::Y, st.alpha.y.alpha_rad),
    ];
    let mut p = Plant::new(&pp, 0, Start::at_rest(counts)).unwrap();
    let dt = 1e-4;
    for _ in 0..20_000 {
        p.step(dt, counts).unwrap();
    }
    let settled = p.truth().tensions_n[4];
    let target = [counts[0] + 1, counts[1]];
    let trace: Vec<f64> = (0..3000)
        .map(|_| {
            p.step(dt, target).unwrap();
            p.truth().tensions_n[4] - settled
        })
        .collect();
    let minima: Vec<usize> = (1..trace.len() - 1)
        .filter(|&i| trace[i] < trace[i - 1] && trace[i] <= trace[i + 1] && trace[i] < -0.05)
        .collect();
    assert!(minima.len() >= 4, "minima at {minima:?}");
    let spacing_s = (minima[minima.len() - 1] - minima[0]) as f64 * dt / (minima.len() - 1) as f64;
    1.0 / spacing_s
}

#[test]
fn resonance_finds_the_step_rate_of_the_cables_ringing() {
    let v = json_of(&["design", "resonance", "--max-rate", "40", "--json"]);
    let t_min = v["tension_min_n"].as_f64().unwrap();
    let axes = v["axes"].as_array().unwrap();
    assert_eq!(axes.len(), 2);
    let x = &axes[0];
    assert_eq!(x["axis"], "x");
    let rows = x["rates"].as_array().unwrap();
    assert_eq!(rows.len(), 40);
    let spr = x["steps_per_rad"].as_f64().unwrap();
    for (i, r) in rows.iter().enumerate() {
        let rate = r["steps_per_s"].as_f64().unwrap();
        assert_eq!(rate, (i + 1) as f64);
        assert!((r["drum_rad_s"].as_f64().unwrap() - rate / spr).abs() < 1e-12, "{r}");
        assert!(r["lowest_n"].as_f64().unwrap() >= 0.0, "{r}");
    }
    let lowest = |rate: f64| rows[rate as usize - 1]["lowest_n"].as_f64().unwrap();
    // Steady stepping at the deepest rate between 15 and 35 steps/s pumps the cable below
    // tension_min_n, far below what one step does (slack reads 0 N, so several rates may tie).
    let deepest = (15..=35).map(f64::from).min_by(|&a, &b| lowest(a).total_cmp(&lowest(b))).unwrap();
    assert!(x["deepest"].as_array().unwrap().iter().any(|r| r.as_f64() == Some(deepest)), "{}", x["deepest"]);
    let one_step = x["one_step_lowest_n"].as_f64().unwrap();
    assert!(one_step > t_min + 1.0, "one step leaves {one_step} N");
    assert!(lowest(deepest) < t_min && lowest(deepest) < one_step - 1.0, "{} N at {deepest} steps/s", lowest(deepest));
    // The rates below tension_min_n around it are centred on the frequency one step rings the
    // cable at.
    let runs = x["below_tension_min_steps_per_s"].as_array().unwrap();
    let run = runs
        .iter()
        .map(|r| [r[0].as_f64().unwrap(), r[1].as_f64().unwrap()])
        .find(|[lo, hi]| (*lo..=*hi).contains(&deepest))
        .unwrap_or_else(|| panic!("{runs:?} should hold {deepest}"));
    let ring_hz = one_x_step_ringing_hz_at_centre();
    let centre = 0.5 * (run[0] + run[1]);
    assert!((centre - ring_hz).abs() <= 1.0, "slack at {run:?} steps/s, one step rings at {ring_hz:.2} Hz");
    // Off the resonance (35-40 steps/s) the cable stays taut.
    assert!((35..=40).all(|r| lowest(f64::from(r)) > t_min), "{rows:?}");

    // Text and plot.
    let svg = tmp("resonance.svg");
    let out = cbrc(&["design", "resonance", "--max-rate", "4", "--plot", svg.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("below tension_min_n at:") && text.contains("one step from rest leaves"), "{text}");
    let drawing = std::fs::read_to_string(&*svg).unwrap();
    assert!(drawing.starts_with("<svg") && drawing.contains("tension_min_n"));

    assert_input_error(&["design", "resonance", "--max-rate", "0"], "--max-rate = 0 is out of range");
    assert_input_error(&["design", "resonance", "--rate-step", "0"], "--rate-step = 0 is out of range");
    assert_input_error(&["design", "resonance", "--max-rate", "2000", "--rate-step", "0.1"], "at most 5000");
    assert_input_error(&["design", "resonance", "--x", "0.9"], "--x = 0.9 m is outside the working range");
}

/// The observability report of the estimator for a placement: the recommended one (the
/// configuration's two cells) leaves nothing unobservable; the prototype's single cell on
/// HMCM 1 cannot see HMCM 3's drum angle from the tensions; no cell sees no swing and no mass.
#[test]
fn observability_reports_what_each_placement_cannot_see() {
    let names = |v: &Value, key: &str| -> Vec<String> {
        v[key].as_array().unwrap().iter().map(|s| s.as_str().unwrap().to_string()).collect()
    };
    let both = json_of(&["design", "observability", "--json"]);
    assert_eq!(names(&both, "cables"), ["hmcm1.cable1", "hmcm3.cable1"], "{both}");
    assert!(names(&both, "unobservable").is_empty(), "{both}");
    let states = both["states"].as_array().unwrap();
    assert_eq!(states.len(), 11, "{both}");
    for s in states {
        let name = s["state"].as_str().unwrap();
        let verdict = s["verdict"].as_str().unwrap();
        let (sigma, accuracy) = (s["best_sigma"].as_f64().unwrap(), s["useful_accuracy"].as_f64().unwrap());
        assert_eq!(verdict == "observable", sigma <= accuracy, "{s}");
        if name.contains("swing") || name == "load_mass" {
            assert_eq!(verdict, "observable", "{s}");
        }
        assert_eq!(s["sigma_per_point"].as_array().unwrap().len(), 3, "{s}");
    }
    let one = json_of(&["design", "observability", "--cable", "hmcm1.cable1", "--json"]);
    assert_eq!(names(&one, "unobservable"), ["alpha_x"], "{one}");
    let none = json_of(&["design", "observability", "--no-cells", "--json"]);
    let blind = names(&none, "unobservable");
    for s in ["frame_swing_psi", "load_swing_phi", "load_mass"] {
        assert!(blind.iter().any(|b| b == s), "{s} in {none}");
    }
    let text = cbrc(&["design", "observability", "--cable", "hmcm3.cable1"]);
    assert!(text.status.success());
    assert!(String::from_utf8_lossy(&text.stdout).contains("unobservable: alpha_y, step_offset_y"));
    // Tester's finding (2026-12-25): the text ended with an empty line.
    let text = cbrc(&["design", "observability", "--cable", "hmcm1.cable1"]);
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(stdout.ends_with('\n') && !stdout.ends_with("\n\n"), "one newline at the end: {stdout:?}");

    assert_input_error(&["design", "observability", "--cable", "hmcm4.cable1"], "hmcm4.cable1");
    assert_input_error(&["design", "observability", "--cable", "hmcm1.cable1", "--cable", "hmcm1.cable1"], "twice");
    assert_input_error(
        &["design", "observability", "--cable", "hmcm1.cable1", "--cable", "hmcm2.cable1", "--cable", "hmcm3.cable1"],
        "at most 2",
    );
    assert_input_error(&["design", "observability", "--horizon-s", "0"], "--horizon-s 0");
}
