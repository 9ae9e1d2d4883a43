//! Robustness cases of the [estimator] issue: late and out-of-order samples, a lost load cell,
//! outliers, NaN and absurd inputs, an unknown swing at start-up, determinism.

use cbrc_estimator::eval::{run_scenario, run_scenario_with, scenario};
use cbrc_estimator::filter::{Estimator, SampleOutcome, StepRejection};
use cbrc_estimator::model::{idx, Command, EstimatorParams, LoadCellSpec};
use cbrc_model::config::CraneConfig;
use cbrc_model::plant::CableId;

fn cfg() -> CraneConfig {
    CraneConfig::prototype()
}

#[test]
fn late_and_out_of_order_samples_give_the_in_time_result() {
    let (late, _, _) = run_scenario(&cfg(), &scenario("late_out_of_order").unwrap(), false).unwrap();
    let (base, _, _) = run_scenario(&cfg(), &scenario("workspace").unwrap(), false).unwrap();
    eprintln!(
        "late/out of order: pos {:.3} mm vs in time {:.3} mm; {} rollbacks, {} too old",
        late.pos_3d_rmse_m * 1e3,
        base.pos_3d_rmse_m * 1e3,
        late.counters.rollbacks,
        late.counters.samples_too_old
    );
    assert!(late.counters.rollbacks > 1000, "samples did arrive late");
    assert!(late.pos_3d_rmse_m <= 1e-3);
    assert!((late.pos_3d_rmse_m / base.pos_3d_rmse_m - 1.0).abs() < 0.05);
    assert!(late.swing_rmse_rad <= 0.0087);
}

#[test]
fn a_lost_cell_is_flagged_and_the_filter_goes_on() {
    let (r, tr, _) = run_scenario(&cfg(), &scenario("cell_lost").unwrap(), true).unwrap();
    let last = tr.last().unwrap().est;
    eprintln!("cell 1 lost at 6 s: pos {:.3} mm, flags {:?}", r.pos_3d_rmse_m * 1e3, last.flags);
    assert!(last.flags.cell_missing[1] && !last.flags.cell_missing[0] && !last.flags.open_loop);
    assert!(r.pos_3d_rmse_m <= 1e-3);
}

#[test]
fn all_cells_lost_runs_open_loop_with_growing_covariance() {
    let (r, tr, _) = run_scenario(&cfg(), &scenario("all_cells_lost").unwrap(), true).unwrap();
    // The same trajectory and seed with both cells delivering, for the same instants.
    let (_, with_cells, _) = run_scenario(&cfg(), &scenario("workspace").unwrap(), true).unwrap();
    let at = |t: f64| tr.iter().find(|row| row.t_s >= t).unwrap().est;
    let (before, after) = (at(5.9), tr.last().unwrap().est);
    let reference = with_cells.last().unwrap().est;
    eprintln!(
        "all cells lost at 6 s: pos {:.3} mm; σ(ψ, φ, m) before {:.2e} {:.2e} {:.2e}, at the end {:.2e} {:.2e} {:.2e} \
         (with the cells {:.2e} {:.2e} {:.2e})",
        r.pos_3d_rmse_m * 1e3,
        before.sigma[idx::PSI],
        before.sigma[idx::PHI],
        before.sigma[idx::MASS],
        after.sigma[idx::PSI],
        after.sigma[idx::PHI],
        after.sigma[idx::MASS],
        reference.sigma[idx::PSI],
        reference.sigma[idx::PHI],
        reference.sigma[idx::MASS]
    );
    assert!(after.flags.open_loop && !before.flags.open_loop);
    // Open loop the mass is never informed again: its σ grows from the loss on. The swings'
    // covariance rotates with the pendulum (and the lightly damped pendulum's σ settles at its
    // open-loop stationary value), so they are compared with the run that keeps its cells, at the
    // same instant of the same trajectory.
    assert!(after.sigma[idx::MASS] > before.sigma[idx::MASS], "the mass covariance grows open loop");
    for i in [idx::PSI, idx::PHI, idx::PSI_RATE, idx::PHI_RATE, idx::MASS] {
        assert!(after.sigma[i] > reference.sigma[i], "state {i}: open loop is less certain than with the cells");
    }
}

#[test]
fn outliers_are_rejected_and_counted() {
    let (r, _, _) = run_scenario(&cfg(), &scenario("outliers").unwrap(), false).unwrap();
    eprintln!(
        "outliers: {} invalid (NaN, 1e9 N), {} gated, {} false step-loss alarms, pos {:.3} mm, swing {:.3}°",
        r.counters.samples_invalid,
        r.counters.samples_gated,
        r.false_alarms,
        r.pos_3d_rmse_m * 1e3,
        r.swing_rmse_rad.to_degrees()
    );
    // Every 17th sample is corrupted; two in three of those are NaN or 1e9 N.
    assert!(r.counters.samples_invalid >= 180);
    assert!(r.counters.samples_gated > 0);
    assert!(r.mass_err_rel < 0.05);
    assert!(r.swing_rmse_rad <= 0.0087);
    // A 3 N spike while moving is as large as a slip's first innovation, but it does not ring on:
    // no step loss suspected, and the position stays within the requirement.
    assert_eq!(r.false_alarms, 0, "outliers taken for slips");
    assert!(r.pos_3d_rmse_m <= 1e-3, "pos RMSE {} m", r.pos_3d_rmse_m);
}

#[test]
fn unknown_start_swing_is_found() {
    let (r, tr, _) = run_scenario(&cfg(), &scenario("unknown_swing").unwrap(), true).unwrap();
    let last = tr.last().unwrap();
    let e = [last.est.swing_rad[0] - last.truth.frame_swing_rad, last.est.swing_rad[1] - last.truth.load_swing_rad];
    eprintln!("start swing (1.7°, −2.9°): pos {:.3} mm, final swing errors {:?} rad", r.pos_3d_rmse_m * 1e3, e);
    assert!(e[0].abs() < 0.002 && e[1].abs() < 0.002);
    assert!(r.pos_3d_rmse_m <= 1e-3);
}

fn estimator() -> Estimator {
    let cells = vec![LoadCellSpec { cable: CableId { module: 1, cable: 1 }, window_s: 0.0125, noise_sigma_n: 0.02 }];
    Estimator::new(EstimatorParams::from_config(&cfg(), cells), 0, [2000, 2000]).unwrap()
}

#[test]
fn nan_and_absurd_inputs_are_rejected_and_counted() {
    let mut e = estimator();
    let cmd = Command::hold([2000.0 * 0.0157, 2000.0 * 0.0157]);
    assert_eq!(e.step(1_000_000, [2000, 2000], cmd), Ok(()));
    let before = *e.state();
    assert_eq!(e.tension(900_000, 0, f64::NAN), SampleOutcome::Invalid);
    assert_eq!(e.tension(900_000, 0, f64::INFINITY), SampleOutcome::Invalid);
    assert_eq!(e.tension(900_000, 0, 1e9), SampleOutcome::Invalid);
    assert_eq!(e.tension(900_000, 7, 5.0), SampleOutcome::Invalid);
    assert_eq!(e.counters().samples_invalid, 4);
    assert_eq!(e.step(1_000_000, [2000, 2000], cmd), Err(StepRejection::TimeNotIncreasing));
    assert_eq!(e.step(500_000, [2000, 2000], cmd), Err(StepRejection::TimeNotIncreasing));
    let mut bad = cmd;
    bad.rate_rad_s[0] = f64::NAN;
    assert_eq!(e.step(2_000_000, [2000, 2000], bad), Err(StepRejection::BadCommand));
    assert_eq!(e.step(2_000_000, [2000, 9_000_000], cmd), Err(StepRejection::BadCounts));
    assert_eq!(e.step(2_000_000, [i64::MIN, i64::MAX], cmd), Err(StepRejection::BadCounts));
    assert_eq!(e.counters().steps_rejected, 5);
    assert_eq!(*e.state(), before, "rejected inputs leave the state alone");
    // A sample older than the history is dropped and counted, never a panic.
    for k in 2..400u64 {
        e.step(k * 1_000_000, [2000, 2000], cmd).unwrap();
    }
    assert_eq!(e.tension(1_000, 0, 5.0), SampleOutcome::TooOld);
    assert_eq!(e.counters().samples_too_old, 1);
    assert!(e.state().iter().all(|v| v.is_finite()));
}

/// A step 1.5 s after the last (a HAL stopped for 2.5 s) is neither integrated nor refused:
/// the filter starts again there, at its counts and commanded rate, the swing unresolved, and
/// takes the steps after it. Refused, it kept its time before the gap and refused every later
/// step too (a tester's stack published no estimate again). Samples queued in the gap and one
/// from before it are dropped as too old; a sample after it is applied.
#[test]
fn a_gap_longer_than_the_filter_integrates_restarts_it() {
    let mut e = estimator();
    let rad = e.physics().p.rad_per_step;
    let hold = |c: [i64; 2]| Command::hold([c[0] as f64 * rad[0], c[1] as f64 * rad[1]]);
    for k in 1..=500u64 {
        e.step(k * 1_000_000, [2000, 2000], hold([2000, 2000])).unwrap();
    }
    assert!(!e.estimate().flags.swing_unresolved);
    assert_eq!(e.tension(700_000_000, 0, 5.0), SampleOutcome::Queued, "a sample in the gap");
    let (t_gap, counts) = (500_000_000 + 1_504_000_000, [2600, 1900]);
    let mut moving = hold(counts);
    moving.rate_rad_s = [3.0, -1.5];
    assert_eq!(e.step(t_gap, counts, moving), Ok(()));
    let est = e.estimate();
    assert_eq!(est.t_ns, t_gap);
    assert!(est.flags.swing_unresolved, "the swing is unknown after the gap");
    for a in 0..2 {
        assert!((est.alpha_rad[a] - counts[a] as f64 * rad[a]).abs() < 1e-9, "axis {a} at the new counts");
        assert_eq!(est.alpha_rate_rad_s[a], moving.rate_rad_s[a], "axis {a} at the commanded rate");
    }
    let c = e.counters();
    assert_eq!((c.gap_resets, c.steps_rejected, c.divergence_resets, c.samples_too_old), (1, 0, 0, 1));
    assert_eq!(e.tension(400_000_000, 0, 5.0), SampleOutcome::TooOld, "from before the gap");
    for k in 1..=300u64 {
        assert_eq!(e.step(t_gap + k * 1_000_000, counts, hold(counts)), Ok(()), "step {k} after the gap");
    }
    assert_eq!(e.time_ns(), t_gap + 300_000_000);
    assert_eq!(e.tension(t_gap + 299_000_000, 0, 5.0), SampleOutcome::Applied);
    assert!(e.state().iter().all(|v| v.is_finite()));
    assert_eq!(e.counters().gap_resets, 1);
}

proptest::proptest! {
    /// Whatever arrives, the filter neither panics nor produces non-finite numbers.
    #[test]
    fn arbitrary_inputs_never_panic(
        seq in proptest::collection::vec((0u64..3_000_000, -1e12f64..1e12, 0usize..3, -50i64..50), 1..200)
    ) {
        let mut e = estimator();
        let mut t = 0u64;
        let mut counts = [2000i64, 2000];
        for (dt, v, cell, dc) in seq {
            t += dt;
            counts[0] += dc;
            let cmd = Command::hold([counts[0] as f64 * 0.0157, 2000.0 * 0.0157]);
            let _ = e.tension(t.saturating_sub(dt / 2), cell, v);
            let _ = e.step(t, counts, cmd);
            proptest::prop_assert!(e.state().iter().all(|x| x.is_finite()));
            let est = e.estimate();
            proptest::prop_assert!(est.load_pos_m.iter().all(|x| x.is_finite()));
        }
    }
}

#[test]
fn runs_are_deterministic() {
    let s = scenario("late_out_of_order").unwrap();
    let (a, ta, _) = run_scenario(&cfg(), &s, true).unwrap();
    let (b, tb, _) = run_scenario(&cfg(), &s, true).unwrap();
    assert_eq!(a, b);
    for (x, y) in ta.iter().zip(&tb) {
        assert_eq!(x.est, y.est);
    }
}

/// How long the load-swing error of the push scenario's first push (0.6 N on the load along y,
/// in a hold) stays large: from the first time after 6 s that the φ error exceeds 10 mm (at
/// `ℓ_l` = 0.5 m) to the start of the first 0.5 s in which it stays below 5 mm.
fn push_recovery_s(tune: impl FnOnce(&mut EstimatorParams)) -> (f64, u64) {
    let (r, tr, _) = run_scenario_with(&cfg(), &scenario("push").unwrap(), true, tune).unwrap();
    let err = |k: usize| (tr[k].est.swing_rad[1] - tr[k].truth.load_swing_rad).abs() * 0.5;
    let start = (0..tr.len()).find(|&k| tr[k].t_s > 6.0 && err(k) > 0.010).expect("the push swings the load");
    let quiet = (start..tr.len())
        .find(|&k| (k..tr.len()).take_while(|&j| tr[j].t_s < tr[k].t_s + 0.5).all(|j| err(j) < 0.005))
        .expect("the swing is re-acquired");
    (tr[quiet].t_s - tr[start].t_s, r.counters.swing_jumps)
}

/// The swing-jump test finds the push and corrects the swing: the error is gone about a second
/// sooner than with the NIS disturbance detector alone (the test off).
#[test]
fn a_push_is_found_by_the_swing_jump_test() {
    let (with, jumps) = push_recovery_s(|_| {});
    let (without, none) = push_recovery_s(|p| p.tuning.jump_threshold = 1e12);
    eprintln!("push: swing error large for {with:.3} s ({jumps} jumps), {without:.3} s without the test");
    assert!(jumps >= 1 && none == 0);
    // Measured: 0.36 s with the test; without it 16.6 s (the NIS detector, at its threshold of 50,
    // does not fire on this push).
    assert!(with <= 0.5 && with + 0.5 < without, "{with} s vs {without} s");
}

/// No swing jump is detected where there is no push (moves, noise ×3, mass 30 % off, slips).
#[test]
fn no_swing_jump_without_a_push() {
    for name in ["workspace", "noise_x3", "mass_off", "step_loss", "outliers", "late_out_of_order", "single_hmcm1"] {
        let (r, _, _) = run_scenario(&cfg(), &scenario(name).unwrap(), false).unwrap();
        assert_eq!(r.counters.swing_jumps, 0, "{name}");
    }
}

/// The largest position error (m) of a traced run between `from_s` and `to_s`.
fn max_error_m(tr: &[cbrc_estimator::eval::TraceRow], from_s: f64, to_s: f64) -> f64 {
    tr.iter()
        .filter(|r| r.t_s >= from_s && r.t_s < to_s)
        .map(|r| (0..3).map(|i| (r.est.load_pos_m[i] - r.truth.load_pos_m[i]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max)
}

/// An e-stop in a move (the HAL halts the command within a period and reports rate 0): the
/// halt's swing is applied to the estimate as an impulse. Without it the filter saw the frame
/// stop and the load hang still, about 30 mm off, until the swing-jump test found the swing.
#[test]
fn an_estop_halt_swings_the_estimate_too() {
    let s = scenario("estop_in_move").unwrap();
    let (with, tr, _) = run_scenario(&cfg(), &s, true).unwrap();
    let (without, tr_off, _) = run_scenario_with(&cfg(), &s, true, |p| p.tuning.command_jump_min_rad_s = 1e3).unwrap();
    // The halt is half way through the first move (1.5 s + half its duration, about 4 s); the
    // hold after it lasts 3 s.
    let (halt_with, halt_without) = (max_error_m(&tr, 3.5, 7.0), max_error_m(&tr_off, 3.5, 7.0));
    eprintln!(
        "e-stop: pos RMSE {:.3} mm (without the impulse {:.3} mm); largest error in the halt's hold {:.2} mm \
         ({:.2} mm without); {} command jumps",
        with.pos_3d_rmse_m * 1e3,
        without.pos_3d_rmse_m * 1e3,
        halt_with * 1e3,
        halt_without * 1e3,
        with.counters.command_jumps
    );
    assert_eq!(with.counters.command_jumps, 1, "one halt; the moves themselves are smooth");
    assert_eq!(without.counters.command_jumps, 0);
    // Measured: 2.2 mm against 31.6 mm; RMSE over the run 2.25 mm against 4.18 mm.
    assert!(halt_with < 3e-3 && halt_without > 5.0 * halt_with, "{halt_with} vs {halt_without}");
    assert!(with.pos_3d_rmse_m < 0.7 * without.pos_3d_rmse_m);
    for name in ["workspace", "step_loss", "push", "late_out_of_order"] {
        let (r, _, _) = run_scenario(&cfg(), &scenario(name).unwrap(), false).unwrap();
        assert_eq!(r.counters.command_jumps, 0, "{name}: smooth commands are no impulses");
    }
}

/// An e-stop at the planner's drum speed: the rotors of HMCMs 1/2 overshoot the held field
/// and land three cycles ahead. The step-loss detector does not watch an axis at rest, so the
/// halt raises the suspicion itself; the tensions at rest find the offset and it snaps to the
/// whole cycles lost. Without that the estimate kept the counts, 23 steps (about 5 mm) off.
#[test]
fn an_estop_at_speed_finds_the_steps_it_lost() {
    let s = scenario("estop_at_speed").unwrap();
    let (with, tr, _) = run_scenario(&cfg(), &s, true).unwrap();
    let (without, _, _) = run_scenario_with(&cfg(), &s, false, |p| p.tuning.halt_sigma_cycles_per_rad_s = 0.0).unwrap();
    let last = tr.last().unwrap();
    let lost_rad = last.true_offset_rad[1];
    eprintln!(
        "e-stop at 20 rad/s: y lost {:.4} rad, estimated {:.4} rad; pos RMSE {:.3} mm ({:.3} mm without the halt's \
         suspicion); flags {:?}",
        lost_rad,
        last.est.step_offset_rad[1],
        with.pos_3d_rmse_m * 1e3,
        without.pos_3d_rmse_m * 1e3,
        last.est.flags
    );
    let cycle_rad = 8.0 * std::f64::consts::TAU / 400.0;
    assert!(lost_rad > 2.5 * cycle_rad, "the halt loses cycles on the plant: {lost_rad}");
    assert!((last.est.step_offset_rad[1] - lost_rad).abs() < 0.25 * cycle_rad);
    assert!(last.est.flags.step_loss[1] && !last.est.flags.step_loss_suspected[1]);
    assert!(with.counters.step_loss_confirmed >= 1);
    // Measured: 2.76 mm against 21.3 mm.
    assert!(with.pos_3d_rmse_m < 4e-3 && without.pos_3d_rmse_m > 4.0 * with.pos_3d_rmse_m);
}

/// A suspicion that no cell can resolve (the halt's, with every cell lost before it) ends after
/// `suspicion_max_s` unresolved: the planner is no longer held back, and the flag says the offset
/// is the estimate's, not a confirmed whole number of cycles. Without the limit it never ends
/// (the live stack refused every move for minutes after an e-stop at x = 0.2 m).
#[test]
fn a_suspicion_no_cell_can_resolve_ends_unresolved() {
    use cbrc_estimator::eval::Fault;
    let mut s = scenario("estop_at_speed").unwrap();
    s.fault = Fault::CellLost { cell: usize::MAX, from_s: 0.5 };
    let suspected = |row: &cbrc_estimator::eval::TraceRow| row.est.flags.step_loss_suspected.iter().any(|&b| b);
    let (r, tr, _) = run_scenario(&cfg(), &s, true).unwrap();
    let first = tr.iter().position(suspected).expect("the halt raises a suspicion");
    let t_raised = tr[first].t_s;
    let ended = tr[first..].iter().find(|row| !suspected(row)).map(|row| row.t_s);
    let last = tr.last().unwrap();
    eprintln!(
        "suspicion raised at {t_raised:.3} s, ended at {ended:?} s; end of run {:.1} s, flags {:?}, offsets {:?} rad",
        last.t_s, last.est.flags, last.est.step_offset_rad
    );
    assert!(last.t_s - t_raised > 12.0, "the run lasts past the suspicion's limit");
    assert!(last.est.flags.open_loop, "no cell delivers");
    let max_s = cbrc_estimator::model::Tuning::default().suspicion_max_s;
    let ended = ended.expect("the suspicion ends");
    assert!(ended - t_raised >= max_s && ended - t_raised < max_s + 0.5, "ended {:.3} s after", ended - t_raised);
    assert!(!suspected(last) && last.est.flags.step_loss_unresolved.iter().any(|&b| b), "{:?}", last.est.flags);
    assert!(r.counters.step_loss_unresolved >= 1);
    let (_, tr, _) = run_scenario_with(&cfg(), &s, true, |p| p.tuning.suspicion_max_s = 1e6).unwrap();
    assert!(suspected(tr.last().unwrap()), "without the limit the suspicion never ends");
}
