//! Load-cell samples belong to the cell on their cable (`hal/tension`'s `cable_code`), not to a
//! position in a list: `cbrc replay --estimator-config` with the cells listed in the other
//! order gives the recorded estimates, and `cbrc calibrate swing` fits each cell's own cable,
//! takes the configuration recorded in the log by default, and refuses a configuration whose
//! cells are other cables than the log's.

mod common;
use cbrc_model::config::{CraneConfig, PROTOTYPE_TOML};
use cbrc_recorder::topics::TopicSpec;
use cbrc_recorder::wire::as_bytes;
use cbrc_recorder::{LogWriter, Recordable, CDR_HEADER, META_CONFIG};
use cbrc_shm_schema::{topic, EstimatorState, HalSteps, HalTension, SimTruth};
use common::{cbrc, json};
use std::collections::BTreeMap;
use std::path::Path;

const CELL_0: &str = "cable = \"hmcm1.cable1\"";
const CELL_1: &str = "cable = \"hmcm3.cable1\"";

/// The prototype with its two load cells' cables replaced.
fn with_cells(first: &str, second: &str) -> String {
    assert_eq!(PROTOTYPE_TOML.matches(CELL_0).count(), 1);
    assert_eq!(PROTOTYPE_TOML.matches(CELL_1).count(), 1);
    let text = PROTOTYPE_TOML
        .replace(CELL_0, "@0")
        .replace(CELL_1, "@1")
        .replace("@0", &format!("cable = \"{first}\""))
        .replace("@1", &format!("cable = \"{second}\""));
    CraneConfig::from_toml(&text, "test").unwrap();
    text
}

struct Log {
    writer: LogWriter,
    buf: Vec<u8>,
}

impl Log {
    fn create(path: &Path, config_toml: Option<&str>) -> Self {
        let specs = [
            TopicSpec::of::<HalSteps>(topic::HAL_STEPS),
            TopicSpec::of::<HalTension>(topic::HAL_TENSION),
            TopicSpec::of::<EstimatorState>(topic::ESTIMATOR_STATE),
            TopicSpec::of::<SimTruth>(topic::SIM_TRUTH),
        ];
        let mut writer = LogWriter::create(path, false, "crane0", &specs, BTreeMap::new()).unwrap();
        let mut meta = BTreeMap::new();
        match config_toml {
            Some(t) => {
                meta.insert("toml".to_string(), t.to_string());
                meta.insert("path".to_string(), "crane.toml".to_string());
            }
            None => {
                meta.insert("source".to_string(), "embedded prototype".to_string());
            }
        }
        writer.write_metadata(META_CONFIG, meta).unwrap();
        Self { writer, buf: Vec::new() }
    }

    fn write<T: Recordable>(&mut self, topic: usize, t_ns: u64, seq: u64, m: &T) {
        self.buf.clear();
        self.buf.extend_from_slice(&CDR_HEADER);
        self.buf.extend_from_slice(as_bytes(m));
        self.writer.write(topic, seq as u32, t_ns, t_ns, &self.buf).unwrap();
    }

    fn finish(self) {
        self.writer.finish(BTreeMap::new()).unwrap();
    }
}

/// A simulated run (the estimator evaluation's `workspace` moves, load cells on hmcm1.cable1
/// and hmcm3.cable1) as the stack would record it, with the online estimates.
fn simulated_log(path: &Path) {
    use cbrc_estimator::eval::{run_scenario, scenario};
    use cbrc_estimator::model::EstimatorParams;
    use cbrc_estimator::stream::StreamEstimator;
    use cbrc_hal::sim_backend::SimBackend;
    let cfg = CraneConfig::prototype();
    let (_, trace, rec) = run_scenario(&cfg, &scenario("workspace").unwrap(), true).unwrap();
    let plant = cbrc_model::plant::PlantParams::from_config(&cfg).unwrap();
    let mut online = StreamEstimator::new(EstimatorParams::from_plant(&plant).unwrap()).unwrap();
    let mut log = Log::create(path, Some(PROTOTYPE_TOML));
    let mut seq_t = 0;
    for (k, ((t_ns, counts, cmd, samples), row)) in rec.periods.iter().zip(&trace).enumerate() {
        for s in samples {
            seq_t += 1;
            let m = SimBackend::tension_msg(s, *t_ns, seq_t, s.t_ns);
            online.on_tension(&m);
            log.write(1, m.t_ns, m.seq, &m);
        }
        let steps = HalSteps {
            t_ns: *t_ns,
            seq: k as u64 + 1,
            steps: *counts,
            commanded_alpha_rad: cmd.alpha_rad,
            commanded_dalpha_rad_s: cmd.rate_rad_s,
            commanded_ddalpha_rad_s2: cmd.accel_rad_s2,
            hal_state: cbrc_shm_schema::HalState::Moving as u64,
            plan_id: 0,
        };
        log.write(0, steps.t_ns, steps.seq, &steps);
        let truth = SimBackend::truth_message(&row.truth, steps.t_ns, steps.seq);
        log.write(3, truth.t_ns, truth.seq, &truth);
        if let Some(state) = online.on_steps(&steps) {
            log.write(2, state.t_ns, state.seq, &state);
        }
    }
    assert_eq!(online.counters().samples_unknown_cable, 0);
    log.finish();
}

#[test]
fn replay_with_the_cells_listed_in_another_order_gives_the_recorded_estimates() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("sim.mcap");
    simulated_log(&log);
    let log_s = log.to_str().unwrap();
    let swapped = dir.path().join("swapped.toml");
    std::fs::write(&swapped, with_cells("hmcm3.cable1", "hmcm1.cable1")).unwrap();

    let recorded = json(&["replay", log_s, "--json"]);
    let other_order = json(&["replay", log_s, "--estimator-config", swapped.to_str().unwrap(), "--json"]);
    let rmse = |v: &serde_json::Value| v["vs_truth"]["pos_rmse_m"].as_f64().unwrap_or_else(|| panic!("{v}"));
    let (a, b) = (&recorded["vs_recorded"], &other_order["vs_recorded"]);
    assert_eq!(a["identical"], a["compared"], "{recorded}");
    assert!(a["compared"].as_u64().unwrap() > 1000, "{recorded}");
    // The same cells in another order: the same estimates up to rounding (was: 444 mm off).
    assert!(b["pos_max_abs_m"].as_f64().unwrap() < 1e-9, "{other_order}");
    assert!(rmse(&recorded) < 0.005, "{recorded}");
    assert!((rmse(&other_order) - rmse(&recorded)).abs() < 1e-9, "{recorded}\n{other_order}");
    assert_eq!(recorded["samples_unknown_cable"], 0, "{recorded}");
    // A cell on a cable the log has no samples of: those of hmcm1.cable1 are not used, counted
    // and warned about.
    let other = dir.path().join("other.toml");
    std::fs::write(&other, with_cells("hmcm2.cable1", "hmcm3.cable1")).unwrap();
    let out = cbrc(&["replay", log_s, "--estimator-config", other.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{out:?}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v["samples_unknown_cable"].as_u64().unwrap() > 100, "{v}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("tension samples not used: their cables have no load cell"), "{err}");
}

/// A synthetic free swing: mode x at `fx`, seen by the cell on hmcm3.cable1, mode y at `fy`,
/// seen by the cell on hmcm2.cable1, and the estimator's swing angles; at rest after t = 0.
fn free_swing_log(path: &Path, config_toml: Option<&str>, fx: f64, fy: f64) {
    let mut log = Log::create(path, config_toml);
    let t0_ns = 1_000_000_000u64;
    let mut seed = 12345u64;
    let mut noise = move || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let swing = |f: f64, t: f64| {
        let w = std::f64::consts::TAU * f;
        (-0.01 * w * t).exp() * (w * t).cos()
    };
    let (mut seq_t, mut seq_s, mut seq_e) = (0, 0, 0);
    for ms in 0..30_000u64 {
        let t_ns = t0_ns + ms * 1_000_000;
        let t = ms as f64 * 1e-3;
        if ms % 12 == 0 {
            // 80 Hz-ish per cell, HMCM 2's cell listed first by the HAL.
            for (cell, code, f, mean) in [(0u64, 21u64, fy, 5.0), (1, 31, fx, 3.0)] {
                seq_t += 1;
                let m = HalTension {
                    t_ns,
                    seq: seq_t,
                    sample_t_ns: t_ns,
                    cell_index: cell,
                    cable_code: code,
                    tension_n: mean + 0.3 * swing(f, t) + 0.02 * swing(f, t).powi(2) + 0.005 * noise(),
                    raw: 0.0,
                };
                log.write(1, t_ns, seq_t, &m);
            }
        }
        if ms % 10 == 0 {
            seq_s += 1;
            let moving = if ms == 0 { 1.0 } else { 0.0 };
            let s = HalSteps { t_ns, seq: seq_s, commanded_dalpha_rad_s: [moving, 0.0], ..HalSteps::default() };
            log.write(0, t_ns, seq_s, &s);
        }
        if ms % 5 == 0 {
            seq_e += 1;
            let e = EstimatorState {
                t_ns,
                seq: seq_e,
                swing_rad: [0.05 * swing(fx, t), 0.05 * swing(fy, t)],
                ..EstimatorState::default()
            };
            log.write(2, t_ns, seq_e, &e);
        }
    }
    log.finish();
}

#[test]
fn calibrate_matches_cells_by_cable_and_defaults_to_the_recorded_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let predicted = CraneConfig::prototype().predicted_swing_hz(cbrc_model::config::Axis::X);
    let (fx, fy) = (1.1 * predicted, 0.9 * predicted);
    let recorded_cfg = with_cells("hmcm2.cable1", "hmcm3.cable1");
    let log = dir.path().join("swing.mcap");
    free_swing_log(&log, Some(&recorded_cfg), fx, fy);
    let log_s = log.to_str().unwrap();
    let check = |v: &serde_json::Value| {
        for (mode, f, cable) in [("x", fx, "hmcm3.cable1"), ("y", fy, "hmcm2.cable1")] {
            let m = &v["modes"][mode];
            assert_eq!(m["source"], format!("load cell {cable}"), "mode {mode}: {v}");
            let got = m["frequency_hz"].as_f64().unwrap();
            assert!((got / f - 1.0).abs() < 1e-3, "mode {mode}: {got} Hz, made with {f} Hz: {v}");
            let cells = m["from_tension"].as_array().unwrap();
            assert_eq!(cells.len(), 1, "{m}");
            assert_eq!(cells[0]["cable"], cable, "{m}");
        }
    };

    // Without --config: the configuration recorded in the log, and the output says so.
    let v = json(&["calibrate", "swing", log_s, "--json"]);
    let said = v["config"].as_str().unwrap();
    assert!(said.contains("recorded in the log") && said.contains("crane.toml"), "{v}");
    check(&v);
    let text = cbrc(&["calibrate", "swing", log_s]);
    assert!(text.status.success(), "{}", String::from_utf8_lossy(&text.stderr));
    let first = String::from_utf8_lossy(&text.stdout).lines().next().unwrap_or_default().to_string();
    assert!(first.starts_with("configuration: the configuration recorded in the log"), "{first}");

    // --config overrides it; its cells listed in the other order fit the same cables.
    let swapped = dir.path().join("swapped.toml");
    std::fs::write(&swapped, with_cells("hmcm3.cable1", "hmcm2.cable1")).unwrap();
    let v = json(&["calibrate", "swing", log_s, "--config", swapped.to_str().unwrap(), "--json"]);
    assert!(v["config"].as_str().unwrap().ends_with("swapped.toml (--config)"), "{v}");
    check(&v);

    // Cells on other cables than the log's: refused, naming both lists.
    let proto = dir.path().join("proto.toml");
    std::fs::write(&proto, PROTOTYPE_TOML).unwrap();
    let out = cbrc(&["calibrate", "swing", log_s, "--config", proto.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "the load cells of {} (hmcm1.cable1, hmcm3.cable1) are not the cables of the hal/tension samples of the log \
             {log_s} (hmcm2.cable1, hmcm3.cable1)",
            proto.display()
        )),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "{}", String::from_utf8_lossy(&out.stdout));

    // A log whose stack ran the embedded prototype: the prototype, said so, and here refused
    // because the samples are of other cables.
    let log2 = dir.path().join("proto-swing.mcap");
    free_swing_log(&log2, None, fx, fy);
    let out = cbrc(&["calibrate", "swing", log2.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("the load cells of the embedded prototype (hmcm1.cable1, hmcm3.cable1)"), "{err}");
}
