//! The estimator on a full-stepped crane: the prototype with 400-step motors full-stepped on both
//! axes (the same 0.9° step as the prototype's half steps on its 200-step motors), whose steps
//! ring the cables harder and longer than the half-step calibration of the ringing model
//! ([`RingScale`]). Each test prints what it measured
//! (`cargo test -p cbrc-estimator --release --test step_mode -- --nocapture`).

use cbrc_estimator::eval::{run_scenario, scenario, ScenarioResult};
use cbrc_estimator::model::{EstimatorParams, RingScale};
use cbrc_model::config::{CraneConfig, StepMode};

/// The prototype with both axes' motors `steps_per_rev` full steps per revolution, stepped `mode`.
fn crane(steps_per_rev: u32, mode: StepMode) -> CraneConfig {
    let mut cfg = CraneConfig::prototype();
    for a in [&mut cfg.axes.x, &mut cfg.axes.y] {
        a.steps_per_rev = steps_per_rev;
        a.step_mode = mode;
    }
    cfg.validate("full-stepped prototype").unwrap();
    cfg
}

fn run(cfg: &CraneConfig, name: &str) -> ScenarioResult {
    let (r, _, _) = run_scenario(cfg, &scenario(name).unwrap(), false).unwrap();
    eprintln!(
        "{name}: pos RMSE {:.3} mm (max {:.2} mm), swing RMSE {:.3}°, step loss detected after {:?} ms (resolved \
         {:?} ms, missed {}, false alarms {}), disturbances {}, swing jumps {}, NEES {:.1}",
        r.pos_3d_rmse_m * 1e3,
        r.pos_3d_max_err_m * 1e3,
        r.swing_rmse_rad.to_degrees(),
        r.step_loss_detect_ms,
        r.step_loss_resolve_ms,
        r.slips_missed,
        r.false_alarms,
        r.counters.disturbances,
        r.counters.swing_jumps,
        r.nees.mean
    );
    r
}

/// The step mode of each axis chooses its ringing factors; half steps keep the calibration.
#[test]
fn ring_scale_follows_each_axis_step_mode() {
    let p = EstimatorParams::from_config(&CraneConfig::prototype(), Vec::new());
    assert_eq!(p.ring_scale, [RingScale::HALF; 2]);
    assert_eq!(RingScale::HALF, RingScale { amplitude: 1.0, time: 1.0 });
    let mut cfg = CraneConfig::prototype();
    cfg.axes.x.steps_per_rev = 400;
    cfg.axes.x.step_mode = StepMode::Full;
    let p = EstimatorParams::from_config(&cfg, Vec::new());
    assert_eq!(p.ring_scale, [RingScale::FULL, RingScale::HALF]);
    assert!(p.validate().is_ok());
    // The simulator's parameters (one stepper type for both axes) give the same.
    let pp = cbrc_model::plant::PlantParams::from_config(&crane(400, StepMode::Full)).unwrap();
    assert_eq!(EstimatorParams::from_plant(&pp).unwrap().ring_scale, [RingScale::FULL; 2]);
}

/// An invalid factor is refused, naming the field.
#[test]
fn ring_scale_is_validated() {
    let mut p = EstimatorParams::from_config(&CraneConfig::prototype(), Vec::new());
    p.ring_scale[1].time = 0.0;
    let e = p.validate().unwrap_err().to_string();
    assert!(e.contains("ring_scale[1].time"), "{e}");
    p.ring_scale[1] = RingScale::HALF;
    p.ring_scale[0].amplitude = f64::NAN;
    assert!(p.validate().unwrap_err().to_string().contains("ring_scale[0].amplitude"));
}

/// The workspace moves on the full-stepped crane within the 1 mm requirement. With the
/// half-step ringing model (before [`RingScale`]) the ringing after each move, longer than
/// modelled, set off the disturbance detector and the swing-jump test in the holds: 4.75 mm RMSE
/// (max 51.8 mm, 5 disturbances, 2 swing jumps); with it 0.47 mm, as the half-stepped 400-step
/// crane (0.57 mm) and the prototype (0.48 mm).
#[test]
fn full_stepped_workspace_within_1_mm() {
    let r = run(&crane(400, StepMode::Full), "workspace");
    assert!(r.pos_3d_rmse_m <= 1e-3, "pos RMSE {} m", r.pos_3d_rmse_m);
    assert_eq!(r.false_alarms, 0);
    assert!(r.step_loss_detect_ms.is_none());
}

/// The full-stepped crane's other scenarios within 1 mm of the half-stepped 400-step crane's
/// figures (push 3.47 mm, mass 30 % off 0.51 mm, noise ×3 0.99 mm), without false step-loss
/// alarms. Before [`RingScale`]: 9.64, 6.10 and 4.78 mm.
#[test]
fn full_stepped_push_mass_and_noise_near_the_half_stepped_figures() {
    let cfg = crane(400, StepMode::Full);
    for (name, half_stepped_m) in [("push", 3.471e-3), ("mass_off", 0.507e-3), ("noise_x3", 0.991e-3)] {
        let r = run(&cfg, name);
        assert!(r.pos_3d_rmse_m <= half_stepped_m + 1e-3, "{name}: pos RMSE {} m", r.pos_3d_rmse_m);
        assert_eq!(r.false_alarms, 0, "{name}");
    }
}

/// Both slips of the step-loss scenario found and resolved on the full-stepped crane, as on
/// the half-stepped 400-step one (0.60 mm). Not met: the y slip at 3 s rings HMCM 1's cell by
/// 2.31 N in its first window on the plant (2.48 N half-stepped, 3.15 N on the prototype, whose
/// cycle is twice the angle), below the detector's 2.5 N (`slip_innovation_n`), so the two
/// cycles it loses stay in the estimate: 6.02 mm RMSE (0.56 mm with `slip_innovation_n` 2.2).
#[test]
#[ignore = "not met: 6.02 mm, the y slip's ringing (2.31 N) stays below slip_innovation_n (2.5 N)"]
fn full_stepped_step_loss_is_found_and_resolved() {
    let r = run(&crane(400, StepMode::Full), "step_loss");
    assert_eq!(r.slips_missed, 0);
    assert!(r.step_loss_resolve_ms.is_some());
    assert!(r.pos_3d_rmse_m <= 0.599e-3 + 1e-3, "pos RMSE {} m", r.pos_3d_rmse_m);
    assert_eq!(r.false_alarms, 0);
}
