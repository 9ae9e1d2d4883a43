//! The requirements of the [estimator] issue against the plant simulator, one test per scenario
//! (recommended placement: cells on `hmcm1.cable1` and `hmcm3.cable1`, 80 SPS). Each test prints
//! what it measured (`cargo test -p cbrc-estimator --release --test scenarios -- --nocapture`).
//! The position is the load's crane-frame position `(x, y)` (DESIGN.md §2: each in its
//! module frame, the swings not included; `pos_rmse_m`); the swings have their own target. The
//! 3-D position in space, both swings included (`pos_3d_rmse_m`), is also held to 1 mm where
//! the filter meets it (every scenario without a push), and the push scenario to its measured
//! 2.7 mm plus a margin, so that neither figure can slip back unseen.

use cbrc_estimator::eval::{run_scenario, scenario, ScenarioResult};
use cbrc_model::config::CraneConfig;

const POS_MAX_M: f64 = 1e-3;
const SWING_MAX_RAD: f64 = 0.0087;
const MASS_MAX_REL: f64 = 0.05;

fn run(name: &str) -> ScenarioResult {
    let (r, _, _) = run_scenario(&CraneConfig::prototype(), &scenario(name).unwrap(), false).unwrap();
    eprintln!(
        "{name}: crane-frame pos RMSE {:.3} mm (max {:.2} mm), 3-D pos RMSE {:.3} mm (max {:.2} mm), swing RMSE {:.3}° (ψ {:.3}°, φ {:.3}°), mass error {:.3} %, \
         step loss detected after {:?} ms (resolved {:?} ms, missed {}, false alarms {}), NEES {:.1} (95 % [{:.1}, {:.1}]), \
         gated {}, invalid {}, too old {}, rollbacks {}",
        r.pos_rmse_m * 1e3,
        r.pos_max_err_m * 1e3,
        r.pos_3d_rmse_m * 1e3,
        r.pos_3d_max_err_m * 1e3,
        r.swing_rmse_rad.to_degrees(),
        r.frame_swing_rmse_rad.to_degrees(),
        r.load_swing_rmse_rad.to_degrees(),
        r.mass_err_rel * 100.0,
        r.step_loss_detect_ms,
        r.step_loss_resolve_ms,
        r.slips_missed,
        r.false_alarms,
        r.nees.mean,
        r.nees.lower_95,
        r.nees.upper_95,
        r.counters.samples_gated,
        r.counters.samples_invalid,
        r.counters.samples_too_old,
        r.counters.rollbacks
    );
    r
}

/// The position target, and the same bound on the 3-D position (swings included).
fn position_within_1_mm(r: &ScenarioResult) {
    assert!(r.pos_rmse_m <= POS_MAX_M, "{}: crane-frame pos RMSE {} m", r.name, r.pos_rmse_m);
    assert!(r.pos_3d_rmse_m <= POS_MAX_M, "{}: 3-D pos RMSE {} m", r.name, r.pos_3d_rmse_m);
}

fn swing_and_mass(r: &ScenarioResult) {
    assert!(r.swing_rmse_rad <= SWING_MAX_RAD, "{}: swing RMSE {} rad", r.name, r.swing_rmse_rad);
    assert!(r.mass_err_rel <= MASS_MAX_REL, "{}: mass error {}", r.name, r.mass_err_rel);
}

#[test]
fn workspace_moves() {
    let r = run("workspace");
    position_within_1_mm(&r);
    swing_and_mass(&r);
    assert_eq!(r.false_alarms, 0);
    assert!(r.step_loss_detect_ms.is_none());
}

#[test]
fn moves_with_pushes_swing_and_mass() {
    let r = run("push");
    swing_and_mass(&r);
    assert_eq!(r.false_alarms, 0, "a push must not be taken for a slip");
}

/// The pushes move the load in space, not the crane: its crane-frame position stays within the
/// issue's 1 mm. In space (swings included) the first push, 0.6 N for 0.1 s on the load along
/// y, swings it by 23 mm, which HMCM 1's cell sees as at most 0.05 N (1 N/rad there) against
/// 0.037 N of noise and model error, 0.3 s into a hold while the step ringing still masks the
/// cells; the swing-jump test finds it 0.36 s after the error became large (an ideal matched
/// filter would need about 0.35 s of samples), and that push alone is 74 % of the squared 3-D
/// error: 2.70 mm RMS, held here below 3 mm.
#[test]
fn moves_with_pushes_position() {
    let r = run("push");
    assert!(r.pos_rmse_m <= POS_MAX_M, "crane-frame pos RMSE {} m", r.pos_rmse_m);
    assert!(r.pos_3d_rmse_m <= 3e-3, "3-D pos RMSE {} m", r.pos_3d_rmse_m);
    assert!(r.pos_3d_rmse_m > r.pos_rmse_m, "the swing is in the 3-D error only");
}

/// Slow drums (`dalpha_max_rad_s` = 2 on both axes, a tester's configuration): the slips were
/// injected only above a fixed 5 rad/s, so none was, the scenario's figures were the
/// workspace's bit for bit, and the two slips never injected were counted as missed. They are
/// injected in the moves of such a crane too; and a slip that cannot be injected (its time
/// after the last move) is reported as not injected, never as missed.
#[test]
fn slips_follow_the_configured_drum_speed_and_uninjected_ones_are_not_missed() {
    use cbrc_estimator::eval::run_scenario;
    use cbrc_model::plant::Axis;
    let mut slow = CraneConfig::prototype();
    slow.axes.x.dalpha_max_rad_s = 2.0;
    slow.axes.y.dalpha_max_rad_s = 2.0;
    let (ws, _, _) = run_scenario(&slow, &scenario("workspace").unwrap(), false).unwrap();
    let (sl, _, _) = run_scenario(&slow, &scenario("step_loss").unwrap(), false).unwrap();
    eprintln!(
        "slow drums: step_loss pos RMSE {:.3} mm (workspace {:.3}), detected after {:?} ms, missed {}, not injected {}",
        sl.pos_3d_rmse_m * 1e3,
        ws.pos_3d_rmse_m * 1e3,
        sl.step_loss_detect_ms,
        sl.slips_missed,
        sl.slips_not_injected
    );
    assert_eq!(sl.slips_not_injected, 0, "both slips injected in the slow moves");
    assert_ne!(sl.pos_3d_rmse_m.to_bits(), ws.pos_3d_rmse_m.to_bits(), "a slip happened: not the workspace's figures");
    assert_ne!(sl.counters, ws.counters, "a slip happened: the filter saw other tensions");
    // A slip after the last move cannot be injected: not the estimator's miss.
    let mut late = scenario("step_loss").unwrap();
    late.slips = vec![(Axis::Y, 3.0), (Axis::X, 1000.0)];
    let (r, _, _) = run_scenario(&CraneConfig::prototype(), &late, false).unwrap();
    assert_eq!((r.slips_missed, r.slips_not_injected), (0, 1), "{r:?}");
    assert!(r.step_loss_detect_ms.is_some(), "the slip on y was injected and detected");
}

/// The prototype with both axes' drums limited to `v_rad_s` (`dalpha_max_rad_s`).
fn drums_limited_to(v_rad_s: f64) -> CraneConfig {
    let mut cfg = CraneConfig::prototype();
    cfg.axes.x.dalpha_max_rad_s = v_rad_s;
    cfg.axes.y.dalpha_max_rad_s = v_rad_s;
    cfg
}

/// Drums limited to 5 rad/s: the step-loss detector watched an axis only above a fixed 5 rad/s,
/// which such a crane never exceeds, so both slips went unseen (7.39 mm 3-D RMSE, 21.3 mm at most).
/// It now watches from a quarter of the drum limit but at least 130 steps/s (2.04 rad/s here,
/// `EstimatorParams::slip_watch_rate_rad_s`). The y slip, in the first move's 5 rad/s, rings
/// HMCM 1's cell by 3.8 N and is flagged 75 ms after it: 1.39 mm (1.33 to 1.53 mm over seeds 1
/// to 8, always 75 ms). The x slip, injected at 2.5 to 3 rad/s, rings HMCM 3's cell by 2.2 N,
/// below the detector's 2.5 N (`slip_innovation_n`), and is still missed: its cycle stays in the
/// estimate to the end (1.4 to 2.5 mm RMS of x drum error per second after it), which is most of
/// the excess over the workspace scenario's 0.63 mm on this crane.
#[test]
fn slips_are_watched_for_on_a_crane_with_5_rad_s_drums() {
    let (r, _, _) = run_scenario(&drums_limited_to(5.0), &scenario("step_loss").unwrap(), false).unwrap();
    eprintln!(
        "5 rad/s drums: step_loss 3-D pos RMSE {:.3} mm (max {:.2} mm), crane frame {:.3} mm, detected after {:?} ms, \
         missed {}, false alarms {}",
        r.pos_3d_rmse_m * 1e3,
        r.pos_3d_max_err_m * 1e3,
        r.pos_rmse_m * 1e3,
        r.step_loss_detect_ms,
        r.slips_missed,
        r.false_alarms
    );
    assert_eq!(r.slips_not_injected, 0);
    assert!(r.slips_missed <= 1, "the y slip at 5 rad/s found: {r:?}");
    let d = r.step_loss_detect_ms.expect("a slip detected");
    assert!(d <= 200.0, "detected after {d} ms");
    assert!(r.pos_3d_rmse_m <= 1.5e-3, "3-D pos RMSE {} m", r.pos_3d_rmse_m);
    assert_eq!(r.false_alarms, 0);
}

/// Drums limited to 2 rad/s: the step-loss detector cannot tell a slip there from the steps, and
/// does not watch (its 130 steps/s floor, 2.04 rad/s, lies above their top speed), as with the
/// fixed 5 rad/s of before. Its slips, at 1.6 to 2 rad/s, ring the cells by 0.8 N (y) and 1.7 N
/// (x), no more than the steps do at those speeds (1.7 to 1.9 N); lowering the detector's 2.5 N
/// until it found them (1 to 1.5 N) raised 3 to 5 false alarms in every scenario. And watching
/// from a quarter of the limit without the floor (0.5 rad/s) found nothing either, while the
/// outliers scenario's 3 N spikes, confirmed by the step ringing, raised 3 false alarms: checked
/// here, so that the floor is not lowered unnoticed.
#[test]
fn drums_limited_to_2_rad_s_are_not_watched_where_a_slip_rings_no_more_than_the_steps() {
    use cbrc_estimator::eval::run_scenario_with;
    let slow = drums_limited_to(2.0);
    let outliers = scenario("outliers").unwrap();
    let (r, _, _) = run_scenario(&slow, &outliers, false).unwrap();
    assert_eq!(r.false_alarms, 0, "{r:?}");
    let (no_floor, _, _) =
        run_scenario_with(&slow, &outliers, false, |p| p.tuning.slip_min_step_rate_hz = 0.0).unwrap();
    eprintln!(
        "2 rad/s drums, outliers: false alarms {} with the floor, {} without",
        r.false_alarms, no_floor.false_alarms
    );
    assert!(no_floor.false_alarms > 0, "watched from 0.5 rad/s: {no_floor:?}");
}

#[test]
fn step_loss_is_detected_within_200_ms() {
    let r = run("step_loss");
    assert_eq!((r.slips_missed, r.slips_not_injected), (0, 0));
    let d = r.step_loss_detect_ms.expect("slips happened");
    assert!(d <= 200.0, "detected after {d} ms");
    assert!(r.step_loss_resolve_ms.is_some(), "the offsets were resolved to whole cycles");
    // The slip on x (at 17 s) rings HMCM 1's cell too while y moves: not a slip on y.
    assert_eq!(r.false_alarms, 0, "a slip attributed to the axis that did not slip");
    swing_and_mass(&r);
}

#[test]
fn step_loss_position() {
    let r = run("step_loss");
    position_within_1_mm(&r);
}

#[test]
fn load_cell_noise_x3_swing_and_mass() {
    let r = run("noise_x3");
    swing_and_mass(&r);
}

#[test]
fn load_cell_noise_x3_position() {
    let r = run("noise_x3");
    position_within_1_mm(&r);
}

#[test]
fn load_mass_30_percent_off() {
    let r = run("mass_off");
    position_within_1_mm(&r);
    swing_and_mass(&r);
    let r = run("mass_light");
    position_within_1_mm(&r);
    swing_and_mass(&r);
}

/// A filter running from the start of a scenario never flags its swing unresolved (the flag
/// is for a start in motion, which the planner refuses to plan from): in every evaluation
/// scenario the swing's σ stays below the threshold (largest 0.026 rad against 0.04, at an
/// e-stop at speed and when the push detector reopens the swing).
#[test]
fn no_scenario_flags_the_swing_unresolved() {
    let cfg = CraneConfig::prototype();
    for s in cbrc_estimator::eval::all_scenarios() {
        let (_, trace, _) = cbrc_estimator::eval::run_scenario(&cfg, &s, true).unwrap();
        let n = trace.iter().filter(|r| r.est.flags.swing_unresolved).count();
        assert_eq!(n, 0, "{}: {n} estimates flag the swing unresolved", s.name);
    }
}
